# An upright side view + mask (or prompt point): python run.py object=image object.image=cup.png object.mask=mask.png
# One image shows neither scale nor wall thickness: both come from the priors below.
defaults:
  - /material@_global_.material: pet   # the object's own material; `material=` on the command line wins

name: image
kind: image                  # parametric | mesh | image
image: null                  # RGB side view (orthographic-ish, object upright); keyed by its bytes
mask: null                   # binary mask of the same size, white = object (e.g. from SAM)
prompt_point: null           # [u, v] = [column, row] of a pixel inside the object, segmented with GrabCut when no mask
height_m: 0.092              # the object's real height: the scale
wall_thickness_m: 0.0004     # prior: wall thickness along the normal
bottom_thickness_m: 0.0004   # prior: lowest possible inner floor above the base
hollow: true                 # a vessel open at the top; false: a solid body of revolution
cavity_min_radius: 0.3       # the cavity spans the heights, down from the rim, whose radius is at least this × the largest
zones: {}                    # {label: [z_min_m, z_max_m]}, optional
