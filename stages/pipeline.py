"""The pipeline order, declared in one place (paper Fig. 2, DESIGN §1).

Each entry is a module in ``stages/`` holding ``STAGE = Stage(...)`` and ``run(ctx) -> dict``.
"""

PIPELINE: list[str] = [
    "perceive",    # object spec -> object.glb, object.json (mask.png for images)       §III-B
    "asset",       # object.glb + material -> object.usda, scene.usda, collision model  §III-B.3
    "forcemap",    # geometry + material -> forcemap.npz, zones.json, forcemap.usda      §III-C
    "candidates",  # hand + collision model -> K validated Shadow Hand grasps            §III-D.1-2
    "select",      # candidates + force primvar + task -> baseline pick and ours         §III-D.3-4
    "grip",        # selection + force primvar -> impedance grip in MuJoCo, grip.mcap    §III-E
]
