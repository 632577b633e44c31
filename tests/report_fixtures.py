"""A small stand-in sweep for the report and viewer tests (issue 8).

``make_sweep(root)`` writes, for the three built-in objects, tiny artifacts in the formats of
stages/README.md — a revolved surface in forcemap.usda (force primvar + displayColor), forcemap.npz,
zones.json, selection.json with both picks, grip.json and grip.mcap (the grip stage's
``/grip/fingers`` JSON channel) — and the run records of the report sweep's three parts
(stages/report.py SWEEP_PARTS): modes/0..8, execution/0..5, conditions/0..3, each with the
``.hydra/config.yaml`` that Hydra saves (the real hand node, for the viewer's hand).

Forces come from a formula of height (``zone_force``), not from the paper, so the tables have
differences to explain; ``FORCES`` gives what a test may compare against.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
OBJECTS = {  # height_m, bottom radius_m, top radius_m, zones {label: [z_min, z_max]}
    "paper_cup": (0.092, 0.028, 0.040, {"rim": [0.087, 0.092], "wall": [0.0104, 0.087],
                                        "base": [0.0, 0.0104]}),
    "plastic_cup": (0.080, 0.023, 0.035, {"rim": [0.077, 0.080], "wall": [0.002, 0.077],
                                          "base": [0.0, 0.002]}),
    "glass_goblet": (0.175, 0.038, 0.042, {"foot": [0.0, 0.005], "stem": [0.005, 0.070],
                                           "bowl": [0.070, 0.175]}),
}
#: zone -> admissible force [N] of the stand-in maps (the plastic cup's wall equals the paper's 0.3)
FORCES = {"paper_cup": {"rim": 30.0, "wall": 3.0, "base": 60.0},
          "plastic_cup": {"rim": 5.0, "wall": 0.3, "base": 6.0},
          "glass_goblet": {"foot": 900.0, "stem": 500.0, "bowl": 50.0}}
MODES = {"gently": 0.3, "default": 0.7, "firmly": 1.0}
WEAK = {"paper_cup": "wall", "plastic_cup": "wall", "glass_goblet": "bowl"}
STRONG = {"paper_cup": "rim", "plastic_cup": "rim", "glass_goblet": "stem"}
FINGERS = ["th", "ff", "mf", "rf", "lf"]
RINGS, SEGMENTS, LAYERS, ANGLES = 24, 32, 16, 24


def zone_of(z: float, zones: dict) -> str:
    return next(label for label, (lo, hi) in zones.items() if lo <= z <= hi)


def surface(obj: str):
    """(points (V, 3), faces (F, 3), force_n (V,)) of a revolved frustum with the zone forces."""
    height, r0, r1, zones = OBJECTS[obj]
    z = np.linspace(0.0, height, RINGS)
    a = np.linspace(0.0, 2 * np.pi, SEGMENTS, endpoint=False)
    r = r0 + (r1 - r0) * z / height
    points = np.stack([np.outer(r, np.cos(a)), np.outer(r, np.sin(a)),
                       np.repeat(z[:, None], SEGMENTS, axis=1)], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(RINGS - 1):
        for j in range(SEGMENTS):
            p, q = i * SEGMENTS + j, i * SEGMENTS + (j + 1) % SEGMENTS
            faces += [[p, q, q + SEGMENTS], [p, q + SEGMENTS, p + SEGMENTS]]
    force = np.array([FORCES[obj][zone_of(float(v), zones)] for v in points[:, 2]])
    return points, np.asarray(faces), force


def write_usda(path: Path, points, faces, force) -> None:
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    root = UsdGeom.Xform.Define(stage, "/Object")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Object/Geom")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces.reshape(-1).tolist()))
    api = UsdGeom.PrimvarsAPI(mesh.GetPrim())
    api.CreatePrimvar("graspsense:admissible_force_n", Sdf.ValueTypeNames.FloatArray,
                      UsdGeom.Tokens.vertex).Set(Vt.FloatArray.FromNumpy(force.astype(np.float32)))
    unit = (np.log10(force) - np.log10(force.min())) / max(np.ptp(np.log10(force)), 1e-9)
    colors = np.stack([1 - unit, 0.2 * np.ones_like(unit), unit], axis=1)   # red low, blue high
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(
        Vt.Vec3fArray.FromNumpy(colors.astype(np.float32)))
    stage.GetRootLayer().Save()


def write_forcemap(folder: Path, obj: str) -> dict:
    """forcemap.usda, forcemap.npz, zones.json; returns result.forcemap."""
    folder.mkdir(parents=True)
    points, faces, force = surface(obj)
    write_usda(folder / "forcemap.usda", points, faces, force)
    height, r0, r1, zones = OBJECTS[obj]
    height_m = np.linspace(0.0, height, LAYERS)
    angle_rad = np.linspace(0.0, 2 * np.pi, ANGLES, endpoint=False)
    layer_force = np.array([FORCES[obj][zone_of(float(z), zones)] for z in height_m])
    force_n = np.repeat(layer_force[:, None], ANGLES, axis=1)
    thickness_m = np.sqrt(force_n / 30e6)        # C σ t² with σ = 30 MPa
    np.savez(folder / "forcemap.npz", thickness_m=thickness_m, force_n=force_n,
             height_m=height_m, angle_rad=angle_rad)
    table = {"zones": {label: {"force_n": FORCES[obj][label], "min_n": 0.9 * FORCES[obj][label],
                               "max_n": 1.1 * FORCES[obj][label], "z_min_m": lo, "z_max_m": hi}
                       for label, (lo, hi) in zones.items()},
             "f_max_n": float(force.max())}
    (folder / "zones.json").write_text(json.dumps(table))
    return {"zones": {k: {x: v[x] for x in ("force_n", "min_n", "max_n")}
                      for k, v in table["zones"].items()}, "f_max_n": table["f_max_n"]}


def pick(obj: str, zone: str) -> dict:
    """A pick of selection.json: five fingertips around the object at the zone's mid-height."""
    height, r0, r1, zones = OBJECTS[obj]
    lo, hi = zones[zone]
    z = 0.5 * (lo + hi)
    r = r0 + (r1 - r0) * z / height
    angles = np.radians([180.0, -30.0, 0.0, 30.0, 60.0])
    contact = [[float(r * np.cos(t)), float(r * np.sin(t)), z] for t in angles]
    tips = [[1.1 * x, 1.1 * y, z] for x, y, _ in contact]
    return {"index": 3, "zone": zone, "f_min_n": FORCES[obj][zone], "weakest_contact": "th",
            "weakest_point_m": contact[0], "fingers": FINGERS, "contact_force_n": [FORCES[obj][zone]] * 5,
            "contact_zones": [zone] * 5, "contact_point_m": contact, "tip_pos_m": tips,
            "t_m": [r + 0.09, 0.0, z], "r6d": [0.0, 0.0, -1.0, 0.0, 1.0, 0.0],
            "theta_rad": [0.0] * 24}


def write_select(folder: Path, obj: str) -> dict:
    folder.mkdir(parents=True)
    picks = {"baseline": pick(obj, WEAK[obj]), "ours": pick(obj, STRONG[obj])}
    (folder / "selection.json").write_text(json.dumps({"ok": True, "error": None, **picks}))
    return {"ok": True, "baseline": {k: picks["baseline"][k] for k in ("index", "zone", "f_min_n")},
            "ours": {k: picks["ours"][k] for k in ("index", "zone", "f_min_n")}}


def write_grip(folder: Path, grasp: str, condition: str, lam: float, bound_n: float,
               peak_n: float, held: bool) -> dict:
    """grip.mcap (/grip/fingers, JSON, 100 Hz for 2 s: a ramp to ``peak_n``) and grip.json."""
    from mcap.writer import Writer

    folder.mkdir(parents=True)
    t_s = np.arange(0.0, 2.0, 0.01)
    with open(folder / "grip.mcap", "wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("graspsense.GripFingers", "jsonschema", b"{}")
        channel = writer.register_channel("/grip/fingers", "json", schema)
        for t in t_s:
            force = [peak_n * min(1.0, t / 0.5) * (1.0 - 0.05 * k) for k in range(5)]
            phase = "squeeze" if t < 0.8 else "hold"
            message = {"t_s": float(t), "phase": phase, "fingers": FINGERS, "force_n": force,
                       "bound_n": [bound_n] * 5, "ratio": [f / bound_n for f in force]}
            ns = int(round(t * 1e9))
            writer.add_message(channel, log_time=ns, publish_time=ns,
                               data=json.dumps(message).encode())
        writer.finish()
    peaks = [peak_n * (1.0 - 0.05 * k) for k in range(5)]
    violations = sum(p > bound_n for p in peaks)
    result = {"grasp": grasp, "condition": condition, "lambda": lam, "finger_peak_force_n": peaks,
              "finger_bound_n": [bound_n] * 5, "f_hold_n": 0.01, "margin": bound_n / max(peaks),
              "violations": violations, "held": held, "success": held and violations == 0,
              "feasible": True, "saturated": False}
    (folder / "grip.json").write_text(json.dumps(result))
    return result


def hand_config_yaml() -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml({"hand": OmegaConf.load(REPO / "conf" / "hand" / "shadow.yaml")})


def write_run(run_dir: Path, obj: str, mode: str, overrides: list[str], dirs: dict, result: dict,
              statuses: dict) -> None:
    run_dir.mkdir(parents=True)
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text(hand_config_yaml())
    record = {"task": {"object": obj, "action": "pick_up", "mode": mode, "lambda": MODES[mode],
                       "command": None, "parser": "rules"},
              "overrides": overrides, "launch": "test",
              "stages": [{"name": s, "key": s[:4], "status": statuses.get(s, "reused"),
                          "seconds": 0.01, "compute_seconds": 0.5, "dir": str(d)}
                         for s, d in dirs.items()],
              "result": result, "seconds": 0.1}
    (run_dir / "run.json").write_text(json.dumps(record, indent=2))


def make_sweep(root: Path) -> Path:
    """The stand-in report sweep under ``root/sweep`` (artifacts under ``root/art``)."""
    art, sweep = root / "art", root / "sweep"
    maps = {obj: write_forcemap(art / "forcemap" / obj, obj) for obj in OBJECTS}
    picks = {obj: write_select(art / "select" / obj, obj) for obj in OBJECTS}
    n = {"modes": 0, "execution": 0, "conditions": 0}

    def add(part, obj, mode, grasp, condition, peak_n, held, overrides):
        bound = FORCES[obj][STRONG[obj] if grasp == "ours" else WEAK[obj]]
        name = f"{obj}-{mode}-{grasp}-{condition}"
        grip = write_grip(art / "grip" / name, grasp, condition, MODES[mode], bound, peak_n, held)
        dirs = {"forcemap": art / "forcemap" / obj, "select": art / "select" / obj,
                "grip": art / "grip" / name}
        first = n["modes"] < 3 and part == "modes" and mode == "gently"
        write_run(sweep / part / str(n[part]), obj, mode, overrides, dirs,
                  {"forcemap": maps[obj], "select": picks[obj], "grip": grip,
                   "candidates": {"validated": 20, "validated_by_zone": {STRONG[obj]: 12, WEAK[obj]: 8}}},
                  {"forcemap": "computed" if first else "reused", "select": "computed",
                   "grip": "computed"})
        n[part] += 1

    for obj in OBJECTS:
        for mode, lam in MODES.items():
            bound = FORCES[obj][STRONG[obj]]
            add("modes", obj, mode, "ours", "adaptive", 0.95 * lam * bound, True,
                [f"object={obj}", f"mode={mode}"])
    for obj in OBJECTS:
        for grasp in ("baseline", "ours"):
            add("execution", obj, "default", grasp, "nominal", 0.5, True,
                [f"object={obj}", f"grip.grasp={grasp}", "grip.condition=nominal"])
    for grasp in ("ours", "baseline"):
        for condition, peak in (("under", 0.08), ("over", 1.2)):
            add("conditions", "plastic_cup", "default", grasp, condition, peak, True,
                ["object=plastic_cup", f"grip.grasp={grasp}", f"grip.condition={condition}"])
    return sweep
