"""Benchmark: simulated seconds per wall second of the grip stage's simulation loop (goal >= 20x).

Builds the stage's own scene (Shadow Hand + a test cup on the table, tests/candidates_fixtures.py)
and runs its per-physics-step loop (mocap update + mj_step) with the per-tick contact state
(mj_contactForce + nearest-vertex F*) at grip.control_rate_hz. Prints the median of 3 runs.
Run: python tests/benchmarks/bench_grip.py
"""

import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests")]
warnings.filterwarnings("ignore")

import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

import candidates_fixtures as cf  # noqa: E402
from stages import grip, shadow_hand as sh  # noqa: E402


def main(sim_seconds: float = 2.0) -> None:
    import mujoco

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
    print(f"grip loop (hand + cup on table, {model.ngeom} geoms): median {statistics.median(rates):.1f}x real time "
          f"(runs: {', '.join(f'{r:.1f}' for r in rates)}); goal >= 20x")


if __name__ == "__main__":
    main()
