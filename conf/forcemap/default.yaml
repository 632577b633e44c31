# Parameters of stages/forcemap.py (paper §III-C, DESIGN §5-6). Material constants (strength_pa,
# brittle, safety_factor, k_m, poisson_ratio) come from material.*; everything else is here.

# -- cylindrical discretisation (paper §III-C.2) ----------------------------------------------
layers: 64                  # L: height layers over the object's extent along its axis e_h
angles: 128                 # A: angular bins around e_h
probes_per_layer: 4         # height sub-samples (stratified, jittered) per cell of an inner layer

# -- edge refinement (paper §III-C.3): the layers at both ends of the object ---------------------
edge:
  layers: 3                 # layers at each end that are refined
  sublayers: 8              # height sub-samples per refined cell (extra sub-layers: a 0.3 mm base
                            #   disc or a rim bead is hit even when it is thinner than a layer)
  angle_factor: 2           # angular probes per refined cell (doubled angular resolution)

# -- rays (DESIGN §5: embree via trimesh + embreex) ------------------------------------------------
ray_offset_rel: 1.0e-5      # rays start this far off the surface they leave, × the mesh's bounding
                            #   diagonal (DESIGN §5: ≥ 1e-5 × scale avoids self-hits)
ray_margin_rel: 0.05        # outer ray origins lie this far (× diagonal) outside the largest radius
occluder_radius_tol: 0.15   # a first hit whose radius differs from the running median of its row by
                            #   more than this fraction is something in front of the body (a handle)
                            #   or seen through a hole: discarded, then completed from neighbours

# -- sections: thickness along the surface normal ------------------------------------------------
section:
  max_skins: 2              # material layers along one normal chord joined into one section
  gap_max_m: 0.004          # largest air gap inside one section (the hollow of a rolled bead);
                            #   the far wall of a vessel is much farther and never joins
solid_thickness_cap_m: 0.01 # a chord through solid material (stem, foot, base disc seen edge-on)
                            #   counts at most this: beyond a fingertip's contact patch (~1 cm) a
                            #   lateral load no longer bends the section, the plate model stops

# -- completion and smoothing of the raw map into the field T ----------------------------------
smoothing:
  angle_median_bins: 9      # circular median window along angle: features of ≤ 4 bins (a handle's
                            #   shadow, debris inside, a hole) are rejected, axisymmetric ones kept
  height_fill_layers: 1     # dips this many layers thin, between thicker layers on both sides, are
                            #   filled (missed rays, small holes); the ends are never filled, so a
                            #   genuinely thin edge stays thin

# -- admissible force (paper §III-C.4, DESIGN §6) ---------------------------------------------------
plate_coefficient: 1.0      # C in F_base = C·σ_eff·t² (Roark's patch-loaded plate, C ≈ 1)
reinforcement:
  ratio: 2.0                # a band of layers is reinforced where its per-layer force (the angular
                            #   median) is ≥ ratio × the median over all layers (the typical wall)
  plateau_tol: 0.05         # layers within this fraction of a band's peak form its core
  gain: 1.0                 # right next to a band a wall carries at most (1 + gain) × its own plate
                            #   force: held like a clamped instead of a free plate edge (Roark's
                            #   patch-loaded plate gains ~1.5-2× from a clamped edge)
  width_factor: 1.0         # Gaussian σ = width_factor × the neighbour's shell bending length
                            #   sqrt(R·t) / (3(1-ν²))^¼ (how far a ring stiffener supports a shell)
f_clamp_n: 1000.0           # F_clamp: hard ceiling on any admissible force (the plate model is not
                            #   trusted beyond it; far above what a hand can push, ~15 N a finger)

# -- frame (paper §III-C.1, DESIGN §6) ----------------------------------------------------------------
# The frame is stages/symmetry.py's, with perceive's settings: conf/symmetry/default.yaml.

# -- outputs ----------------------------------------------------------------------------------------------
picture:
  dpi: 100                  # forcemap.png resolution
  view_pixels: 320          # side of the square rendering of the coloured mesh (rays, one a pixel)
  view_elevation_deg: 20.0  # the rendering looks down at the object by this angle
colormap: RdYlBu            # matplotlib colormap for force (red low, blue high), log scale
