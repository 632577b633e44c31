# Parameters of stages/perceive.py: the object model in the object frame (paper §III-B).
# A hand-held object: its largest extent (height or width, metres) must lie in this range, checked
# before a model is revolved or a mesh scaled (object.height_m / object.scale set it; an absurd
# one would otherwise build a mesh that exhausts memory).
min_size_m: 0.005            # 5 mm: below this no two fingertips can pinch it
max_size_m: 0.5              # 0.5 m: above this the Shadow Hand can neither hold nor wrap it
revolve:                     # built-in models and image reconstructions (stages/objects.py)
  segments: 192              # angular divisions: chord sag r(1-cos(pi/192)) = 5 µm at r = 40 mm, smooth to a ray caster
  meridian_step_m: 0.001     # largest spacing of meridian points along walls (a ring of vertices per step)
  arc_segments: 24           # points on a rim bead, curl or fillet arc
  profile_step_m: 0.001      # height spacing of object.json's radius profile

mesh:                        # user meshes (object=mesh)
  merge_tolerance: 1.0e-6    # vertices closer than this × the bounding-box diagonal are one vertex
  min_component_area: 0.02   # components with less area than this × the largest one's are slivers / debris: dropped
  max_hole_size: 0.25        # boundary loops whose box diagonal is below this × the mesh's are filled (scan holes);
                             # larger openings (a single-sheet cup's rim) stay open: object.wall_thickness_m solidifies them
  min_thickness: 1.0e-3      # smallest / largest principal spread below this: a flat mesh, no volume
  min_volume: 1.0e-6         # enclosed volume below this × the bounding box's: no volume
  # Unit rule (object.scale unset): the unit below that brings the mesh's largest extent (its
  # height or its width, whichever is larger; not the height alone) closest, on a log scale, to
  # typical_size_m. Largest extent 16 units -> cm (0.16 m); 95 units -> mm (0.095 m); 0.12 -> m.
  # Ambiguous sizes (about 30 units: 30 cm or 30 mm) resolve to the nearer; pass object.scale to be
  # sure: a number (file units -> m) or one of the unit names below (object.scale=mm).
  units: {m: 1.0, cm: 0.01, mm: 0.001}
  typical_size_m: 0.1        # a hand-held object
  wall_volume_tolerance: 0.5 # object.wall_thickness_m on an open mesh: the solidified wall's volume within this
                             # share of area × thickness, else the inner copy folded through the axis (too thick)
  roundness_max: 0.02        # axisymmetric: true when the side walls' out-of-roundness (max-min)/mean outer radius over sectors is below this
  # the object frame (symmetry axis, open end, in-plane x): conf/symmetry/default.yaml

image:                       # image + mask / prompt point (object=image)
  median_rows: 5             # median filter over rows of the radius profile (removes ragged mask rows);
                             # a silhouette fewer rows tall is refused
  smoothing_sigma_rows: 1.5  # then a Gaussian over rows (removes the 1-px staircase of a binary mask)
  grabcut_iterations: 5      # cv2.grabCut iterations with a prompt point
  grabcut_max_side_px: 1024  # GrabCut runs on the image scaled down to this longer side (its cost grows with
                             # the pixels: 6000×6000 took 114 s, 7.4 GB at full size); the mask is scaled back.
                             # prompt_radius_px, flood_blur_px and border_px are in these pixels
  prompt_radius_px: 5        # foreground seed disc around the prompt point
  flood_tolerance: 40       # colour distance (per channel, 0-255) of the flood fill that seeds GrabCut's object model
  flood_blur_px: 5           # odd Gaussian kernel (px) smoothing the image before the flood fill (pixel noise)
  border_px: 2               # image border seeded as background
  rival_region_share: 0.8    # a mask without a prompt point keeps its largest region; a warning when another
                             # has at least this share of its area (two objects: pass object.prompt_point)
  seed: 0                    # OpenCV RNG seed: GrabCut's GMM initialisation is random
