# Parameters of stages/asset.py: GLB -> USD physics asset + MuJoCo collision model (paper §III-B.3).

# --- USD (DESIGN §5) ---------------------------------------------------------------------------
sdf_resolution: 256            # physxSDFMeshCollision:sdfResolution, voxels along the longest side (Isaac default 256)
table_height_m: 0.0            # z of the table plane in scene.usda (world frame = table frame)
table_size_m: 1.0              # side of the square table plane, metres
placement_clearance_m: 1.0e-4  # gap left between the object's lowest point and the table (tiny, > 0: no contact at t=0)
placement_tolerance_m: 1.0e-6  # slack allowed by the placement check (float32 points in USD)

# --- MuJoCo collision model (DESIGN §5: a mesh geom collides as its convex hull) ----------------
collision_kind: auto           # auto | rings | coacd. auto = rings when object.json says axisymmetric or the slicing test finds it
collision_thickness_m: 0.002   # least collision wall thickness, grown inward from the outer surface (DESIGN §5: a 0.1 mm box let fingertips through; 2 mm with solref >= 2 dt)
ring_segments: 24              # boxes per ring (around the axis); outer-face corners stand off the true circle by r(1/cos(pi/N) - 1)
band_length_m: 0.004           # largest extent of one ring band along the wall (slant length), metres
profile_step_m: 1.0e-4         # height step of the radial profile sampling (catches 0.3 mm bottoms), metres
core_radius_step_m: 5.0e-4     # a solid part (stem, foot, base) becomes one cylinder while its radius varies less than this
bead:                          # a rolled rim collides as a ring of capsules (a torus), not as faceted boxes
  enabled: true
  max_radius_m: 0.004          # a fitted rim circle larger than this is a wall, not a bead (cups: 1-1.5 mm)
  fit_tolerance_m: 2.0e-5      # RMS distance of the top heights' outer radius from the fitted circle (the cut of the box rings at the bead allows max(this, profile step))
  min_arc_deg: 120.0           # the fitted heights must cover this much of the circle (a rounded-off wall top does not)
  segments: 72                 # capsules round the axis; a chord stands r(1 - cos(pi/N)) inside the circle (0.04 mm on an 80 mm cup)
geom_friction: [0.005, 0.0001] # MuJoCo torsional and rolling friction of the collision geoms, metres (lengths: torque per newton of normal force); sliding = material.friction_static
geom_group: 3                  # MuJoCo visual group of the collision geoms (3 = collision by convention)

# --- revolved-object detection by slicing ---------------------------------------------------------
axisymmetry_meridians: 8             # meridian planes compared around the axis
axisymmetry_tolerance_m: 5.0e-4      # the meridians' wall radii may differ by this much at one height
axisymmetry_min_agreement: 0.97      # fraction of heights at which all meridians must agree

# --- convex decomposition for arbitrary meshes (PyPI coacd; ~7 s, cached in the artifact) --------
coacd:
  threshold: 0.05              # concavity threshold (DESIGN §5: 0.02-0.05; lower = more, tighter hulls)
  max_convex_hull: -1          # cap on the number of hulls (-1 = no cap)
  preprocess_resolution: 50    # voxel resolution of the manifold pre-processing
  resolution: 2000             # sampling resolution of the concavity metric
  mcts_iterations: 150         # Monte-Carlo tree search iterations per cut
  mcts_nodes: 20               # MCTS child nodes
  mcts_max_depth: 3            # MCTS search depth
  max_ch_vertex: 256           # largest vertex count of one hull
  seed: 0                      # fixed seed: identical input -> identical hulls (deterministic artifact)
