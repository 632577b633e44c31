# (geometry filled in by the perceive stage's owner)
defaults:
  - /material@_global_.material: soda_lime_glass   # the object's own material; `material=` on the command line wins

name: glass_goblet
