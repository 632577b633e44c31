# 200 ml disposable thin-wall cup (DESIGN §6: 70/46/80 mm, mean wall ≈0.1 mm, rolled rim).
# Built by stages/objects.py:cup_meridian; mass = material density × the solid's volume (asset stage).
defaults:
  - /material@_global_.material: pet   # the object's own material; `material=` on the command line wins

name: plastic_cup
kind: parametric             # parametric | mesh | image
model: cup                   # stages/objects.py PARAMETRIC_MODELS
height_m: 0.080              # bottom to the top of the rim bead
top_diameter_m: 0.070        # outer diameter across the rim bead
bottom_diameter_m: 0.046     # outer diameter of the bottom
wall_thickness_bottom_m: 0.00010   # thermoformed wall along its normal: ≈0.1 mm near the bottom ...
wall_thickness_top_m: 0.00007      # ... drawn thinner towards the rim
rim_bead: curl               # solid | curl: the thermoformed wall rolled outward into a hollow lip
rim_bead_diameter_m: 0.002   # outer diameter of the lip
curl_angle_deg: 270.0        # how far the wall is rolled
base_recess_m: 0.0           # flat bottom
bottom_thickness_m: 0.00012  # the bottom sheet
skirt_thickness_m: 0.00010   # unused with a flat bottom (no skirt)
zones:                       # [z_min_m, z_max_m]; labels only aggregate and name (DESIGN §4)
  rim: [0.077, 0.080]        # the bead and the band just under it
  wall: [0.002, 0.077]
  base: [0.0, 0.002]         # the bottom sheet and the bottom corner
