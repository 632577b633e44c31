# A user's mesh file: python run.py object=mesh object.path=cup.glb material=pet
defaults:
  - /material@_global_.material: pet   # the object's own material; `material=` on the command line wins

name: mesh
kind: mesh                   # parametric | mesh | image
path: null                   # any file trimesh reads (glb, gltf, obj, stl, ply, off); keyed by its bytes
scale: null                  # file units -> metres (0.001, or a unit name: m | cm | mm); null: detected (perceive.mesh.units)
up: null                     # the file's axis pointing up (x, y, z, -x, -y, -z); null: the symmetry axis, open end up
wall_thickness_m: null       # an open single-surface mesh gets a wall this thick (inward); null: an open mesh is an error
zones: {}                    # {label: [z_min_m, z_max_m]} in the object frame, optional
