# Parameters of stages/symmetry.py: the object frame (paper §III-C.1, DESIGN §6) -- z the symmetry
# axis through the body, towards the open end, x the in-plane direction of largest spread. Found by
# perceive on a user's mesh and again by forcemap on perceive's surface, with these same settings.
axis:                        # the axis refined by circle fits to the side walls in height slices
  iterations: 2              # refits of the axis line through the robust slice centres
  slices: 16                 # height slices for the circle fits and their roundness
  min_points: 12             # faces a slice needs for a circle fit
  lateral_max_cos: 0.5       # faces with |normal · axis| >= this (within 60°) are caps, not side walls
  outlier_radius_fraction: 0.15   # points farther than this × radius off the circle (a handle) are refit without
  trim_iterations: 3         # refits per slice without those outliers
  sectors: 16                # angular sectors for a slice's out-of-roundness (max-min)/mean outer radius
  rounder_factor: 0.5        # another principal axis overrules the apart moment when the side walls'
                             #   out-of-roundness about it is below this × (a handle can tilt the moments)
open_end:                    # which end of the axis is up: the open one (axial probe rays)
  rays: 64                   # rays parallel to the axis from each end
  probe_radius: 0.3          # within this × the largest radius of the axis
  start_margin: 0.01         # rays start this × the height outside the object
  min_depth: 0.05            # the two ends' first-hit depths must differ by this × the height, else
                             #   the input's own up sense is kept
isotropic_spread: 0.05       # in-plane spread anisotropy below this: round, x from the input's axes
