"""Benchmark: simulated seconds per wall second of the grip stage's simulation loop (goal >= 20x).

Builds the stage's own scene (Shadow Hand + a test cup on the table, tests/candidates_fixtures.py)
and times (a) bare physics: mocap update + mj_step, with the per-tick contact state (mj_contactForce
+ nearest-vertex F*) at grip.control_rate_hz, and (b) the stage's whole episode ``grip.simulate``
(approach PD, guarded closing with the per-physics-step touch check, impedance + IK per finger,
lift, hold) on a side grasp of the cup; then (c) the stage's episode on the real scene of each
run record given (``--runs``: run.json files of ``python run.py object=...``: their pick, collider
and force map, e.g. the 625 ring boxes of the paper cup). Prints medians of 3 runs.
Run: python tests/benchmarks/bench_grip.py [--runs outputs/DAY/TIME/run.json ...]
"""

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)

warnings.filterwarnings("ignore")

import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

import candidates_fixtures as cf  # noqa: E402
from _pipeline import print_machine  # noqa: E402
from stages import grip, shadow_hand as sh  # noqa: E402


def main(sim_seconds: float = 2.0) -> None:
    import mujoco

    print_machine()

    cfg = OmegaConf.load(REPO / "conf" / "grip" / "default.yaml")
    hand_cfg = OmegaConf.load(REPO / "conf" / "hand" / "shadow.yaml")
    folder = Path(tempfile.mkdtemp())
    cf.write_cup_mesh(folder)
    xml = cf.write_cup_collision(folder)
    physics = json.loads((folder / "physics.json").read_text())
    model, data, index = grip.build_scene(xml, physics, hand_cfg, cfg)
    import trimesh
    mesh = trimesh.load(folder / "object.glb", force="mesh")
    fmap = grip.ForceMap.from_arrays(mesh.vertices, mesh.faces, np.full(len(mesh.vertices), 0.3))
    sub = int(round(1.0 / (float(cfg.control_rate_hz) * model.opt.timestep)))
    rates = []
    for _ in range(3):
        mujoco.mj_resetData(model, data)
        pose = sh.pose_matrix([0.0, -0.12, 0.06], [1, 0, 0, 0, 0, 1])
        grip.place(model, data, index, pose, np.zeros(24))
        bound = grip.object_bound_fn(data, index, fmap)
        start = time.perf_counter()
        for step in range(0, int(sim_seconds / model.opt.timestep), sub):
            grip.contact_state(model, data, index, bound, 1e-4)
            for _ in range(sub):
                data.mocap_pos[index.root_mocap] = pose[:3, 3]
                mujoco.mj_step(model, data)
        rates.append(sim_seconds / (time.perf_counter() - start))
    print(f"bare physics + contact state (hand + cup on table, {model.ngeom} geoms): median "
          f"{statistics.median(rates):.1f}x real time (runs: {', '.join(f'{r:.1f}' for r in rates)})")
    grasp = grip.Grasp(pose, np.zeros(24), data.site_xpos[index.tip_site].copy(),
                       data.site_xpos[index.tip_site] + [0.0, 0.005, 0.0], np.tile([0.0, 1.0, 0.0], (5, 1)),
                       np.array([True, True, True, False, False]), np.array([0.3, 0.3, 0.3, np.nan, np.nan]), 0)
    approach = grip.plan_approach(model, index, grasp, hand_cfg, cfg)
    targets = grip.grip_targets("adaptive", 0.7, grasp, 0.3, np.full(5, 10.0), {"f_hold_n": 0.01}, cfg)
    episode = []
    for _ in range(3):
        start = time.perf_counter()
        trace = grip.simulate(model, data, index, grasp, approach, targets, fmap, cfg)
        episode.append((trace.t_s[-1] + trace.control_dt_s) / (time.perf_counter() - start))
    print(f"whole episode grip.simulate ({trace.t_s[-1] + trace.control_dt_s:.2f} s simulated): median "
          f"{statistics.median(episode):.1f}x real time (runs: {', '.join(f'{r:.1f}' for r in episode)}); "
          "goal >= 20x")


def run_record_episode(run_json: Path, repeats: int = 3) -> None:
    """(c): grip.simulate on the episode grip.run would build from a run record's artifacts."""
    from stages import workflow

    record = json.loads(Path(run_json).read_text())
    cfg = OmegaConf.load(Path(run_json).parent / ".hydra" / "config.yaml")
    cfg.task = OmegaConf.create(record["task"])
    upstream = {s["name"]: Path(s["dir"]) for s in record["stages"]}
    ctx = workflow.Context(grip.STAGE, cfg, Path(tempfile.mkdtemp()), upstream, {})
    lam = grip.check_config(cfg.grip, cfg.task)
    selection = json.loads(ctx.input("select", "selection.json").read_text())
    physics = json.loads(ctx.input("asset", "physics.json").read_text())
    episode = grip.prepare_episode(ctx, selection, physics, lam)
    if isinstance(episode, str):
        print(f"{run_json}: no episode ({episode})")
        return
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        trace = grip.simulate(episode.model, episode.data, episode.index, episode.grasp, episode.approach,
                              episode.targets, episode.forcemap, cfg.grip)
        simulated = trace.t_s[-1] + trace.control_dt_s
        rates.append(simulated / (time.perf_counter() - start))
    print(f"{record['task']['object']} ({episode.model.ngeom} geoms, {cfg.grip.condition}, "
          f"{simulated:.2f} s simulated): median {statistics.median(rates):.1f}x real time "
          f"(runs: {', '.join(f'{r:.1f}' for r in rates)}); goal >= 20x")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", nargs="*", default=[], help="run.json files whose grip episode to time")
    args = parser.parse_args()
    main()
    for path in args.runs:
        run_record_episode(Path(path))
