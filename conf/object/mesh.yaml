# (geometry filled in by the perceive stage's owner)
defaults:
  - /material@_global_.material: pet   # the object's own material; `material=` on the command line wins

name: mesh
