"""Diagnostic figures: how stiff the Shadow Hand's fingertips are, and how often its servos run out
of range, at the grasps of a candidates artifact (issue 5: why the goblet's grasps fail).

The hand's fingers are position servos with kp = 1 N m/rad (the wrist 5), so a fingertip is a
spring: its Cartesian compliance is C = sum_j J_j J_j^T / kp_j over the finger's servoed joints
(J0 following J1 through its tendon; the wrist held), and its stiffness along a direction u is
1 / (u^T C u). For every candidate of a run record this prints, per finger, the stiffness along its
two most compliant directions (medians over the candidates), the protocol's disturbance (the
object's weight) over the summed softest stiffness of the grasp's active fingers -- the smallest
deflection that disturbance can cause even when every contact holds -- and the share of grasps
whose squeeze (candidates.squeeze_plan: servo targets offset by J^T F / kp) asks a finger actuator
for a target beyond its ctrlrange, where the target is clamped and the finger presses less than
planned (or not at all).
Run: python tests/benchmarks/bench_hand_stiffness.py outputs/DAY/TIME/run.json [...]
"""

import argparse
import json
import statistics
import sys
import warnings
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO)]

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)
warnings.filterwarnings("ignore")

import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from stages import candidates, shadow_hand as sh  # noqa: E402


def tip_stiffness(model, data, hand_cfg, site: int) -> np.ndarray:
    """(3,) N/m: a fingertip's stiffness along the principal directions of its servo compliance,
    softest first (data at the grasp posture, mj_comPos done)."""
    import mujoco

    kp = sh.servo_gains(model)
    j0, j1, ratio = sh.coupled_indices(hand_cfg)
    dof = np.array([model.jnt_dofadr[model.joint(n).id] for n in sh.JOINT_NAMES])
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, site)
    j = jac[:, dof].copy()                    # (3,24), JOINT_NAMES order
    j[:, j1] += ratio * j[:, j0]
    j[:, j0] = 0.0
    finger = [i for i in range(2, len(sh.JOINT_NAMES)) if kp[i] > 0]  # the wrist holds
    compliance = sum(np.outer(j[:, i], j[:, i]) / kp[i] for i in finger)
    return 1.0 / np.clip(np.linalg.eigvalsh(compliance)[::-1], 1e-12, None)


def main(run_json: Path) -> None:
    import mujoco
    import trimesh

    record = json.loads(run_json.read_text())
    cfg = OmegaConf.load(run_json.parent / ".hydra" / "config.yaml")
    dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
    physics = json.loads((dirs["asset"] / "physics.json").read_text())
    info = json.loads((dirs["perceive"] / "object.json").read_text())
    mesh = trimesh.load(dirs["perceive"] / "object.glb", force="mesh")
    problem = candidates.build_problem(mesh, info, dirs["asset"] / "collision.xml", physics, cfg.hand,
                                       cfg.candidates)
    npz = np.load(dirs["candidates"] / "candidates.npz")
    k = len(npz["t_m"])
    grasps = {name: npz[name] for name in npz.files if npz[name].shape[:1] == (k,)}
    plan = candidates.squeeze_plan(problem, grasps, cfg.candidates.validation)
    model, data = problem.model_hold, mujoco.MjData(problem.model_hold)
    sites = [model.site(sh.TIP_SITES[f]).id for f in sh.FINGERS]
    stiff = np.zeros((k, len(sh.FINGERS), 3))
    for i in range(k):
        sh.set_grasp(model, data, grasps["t_m"][i], grasps["r6d"][i], grasps["theta_rad"][i])
        mujoco.mj_comPos(model, data)
        stiff[i] = [tip_stiffness(model, data, cfg.hand, s) for s in sites]
    weight_n = physics["mass_kg"] * float(cfg.candidates.validation.gravity_m_s2)
    floor_m = [weight_n / stiff[i, plan["active"][i], 0].sum() for i in range(k)]
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    finger_of = {a: next((f for f in sh.FINGERS if model.actuator(a).name.split(":")[-1][2:].lower().startswith(f)), None)
                 for a in range(model.nu)}
    clamped, hits = 0, Counter()
    for i in range(k):
        target = sh.actuator_targets(model, plan["reach"][i])
        at = [a for a in range(model.nu) if finger_of[a] and plan["active"][i][sh.FINGERS.index(finger_of[a])]
              and (target[a] <= lo[a] + 1e-6 or target[a] >= hi[a] - 1e-6)]
        clamped += bool(at)
        hits.update(model.actuator(a).name.split(":")[-1] for a in at)
    passed = np.asarray(grasps["passed"], bool) if "passed" in grasps else np.zeros(k, bool)
    print(f"{record['task']['object']}: {k} candidates, {int(passed.sum())} validated, "
          f"mass {physics['mass_kg'] * 1e3:.0f} g (disturbance {weight_n:.2f} N)")
    for f, name in enumerate(sh.FINGERS):
        print(f"  {name}: fingertip stiffness, softest direction median {np.median(stiff[:, f, 0]):.0f} N/m "
              f"(10-90% {np.percentile(stiff[:, f, 0], 10):.0f}-{np.percentile(stiff[:, f, 0], 90):.0f}), "
              f"next {np.median(stiff[:, f, 1]):.0f} N/m")
    print(f"  disturbance / summed softest stiffness of the active fingers: median "
          f"{statistics.median(floor_m) * 1e3:.1f} mm (bar {float(cfg.candidates.validation.max_displacement_m) * 1e2:.0f} cm)")
    print(f"  grasps whose squeeze clamps an active finger's servo target at its ctrlrange: {clamped}/{k} "
          f"(most often: {', '.join(f'{n} {c}' for n, c in hits.most_common(4))})")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path, help="run.json files with a candidates stage")
    for path in parser.parse_args().runs:
        main(path)
