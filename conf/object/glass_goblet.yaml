# 155 g wine goblet (DESIGN §6: bowl Ø85 × 105 mm, 1.5 mm wall, 4 mm bowl bottom,
# solid stem Ø10 × 65 mm, foot Ø76 × 5 mm, 175 mm tall). Built by stages/objects.py:goblet_meridian.
defaults:
  - /material@_global_.material: soda_lime_glass   # the object's own material; `material=` on the command line wins

name: glass_goblet
kind: parametric             # parametric | mesh | image
model: goblet                # stages/objects.py PARAMETRIC_MODELS
foot_diameter_m: 0.076
foot_thickness_m: 0.005
stem_diameter_m: 0.010       # solid glass
stem_height_m: 0.065         # foot top to the bowl's lowest point
stem_fillet_radius_m: 0.004  # where the stem flares into the foot
bowl_wall_thickness_m: 0.0015      # along the wall normal
bowl_bottom_thickness_m: 0.004     # glass between the stem top and the bowl's inner floor
bowl_profile:                # [height above the stem top, outer radius] (m), a monotone cubic through them
  - [0.000, 0.0050]          # starts at the stem radius
  - [0.006, 0.0150]
  - [0.018, 0.0270]
  - [0.035, 0.0360]
  - [0.055, 0.0412]
  - [0.075, 0.0425]          # widest: Ø85
  - [0.092, 0.0415]
  - [0.105, 0.0395]          # rim (175 mm total height)
zones:                       # [z_min_m, z_max_m]; labels only aggregate and name (DESIGN §4)
  foot: [0.0, 0.005]
  stem: [0.005, 0.070]
  bowl: [0.070, 0.175]
