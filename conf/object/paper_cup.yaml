# 8 oz paper coffee cup (DESIGN §6: 80/56/92 mm top Ø / bottom Ø / height, ≈3 mm rolled rim).
# Built by stages/objects.py:cup_meridian; mass = material density × the solid's volume (asset stage).
defaults:
  - /material@_global_.material: paperboard   # the object's own material; `material=` on the command line wins

name: paper_cup
kind: parametric             # parametric | mesh | image
model: cup                   # stages/objects.py PARAMETRIC_MODELS
height_m: 0.092              # standing ring to the top of the rim bead
top_diameter_m: 0.080        # outer diameter across the rim bead
bottom_diameter_m: 0.056     # outer diameter of the standing ring
wall_thickness_bottom_m: 0.00045   # cupstock board, along the wall normal, at the bottom ...
wall_thickness_top_m: 0.00035      # ... tapering to the rim (0.28-0.45 mm board)
rim_bead: solid              # solid | curl: board rolled 2-3 turns is nearly solid
rim_bead_diameter_m: 0.003   # rolled rim
curl_angle_deg: 270.0        # unused with a solid bead
base_recess_m: 0.012         # the bottom disc sits this far above the standing ring
bottom_thickness_m: 0.00040  # the bottom disc
skirt_thickness_m: 0.00135   # wall below the disc: side wall + disc flange + fold-back (3 layers)
zones:                       # [z_min_m, z_max_m]; labels only aggregate and name (DESIGN §4)
  rim: [0.087, 0.092]        # the bead and the band just under it
  wall: [0.0124, 0.087]      # above the bottom disc
  base: [0.0, 0.0124]        # standing ring, skirt and bottom disc
