"""Benchmark: the select stage on a dense cup (~130k faces) with K candidates.

    python tests/benchmarks/bench_select.py [--k 50] [--repeats 5]

Prints the medians of the whole ``select.run`` (USD read, contacts, Ferrari-Canny, filters, files)
and of its two heaviest steps: the closest-point projection and the K Ferrari-Canny hulls.
The grasps are hand-placed fingertips without a hand posture, so ``select.approach_check`` is off
here; its cost (the grip planner on the first ~5-9 grasps by U) shows in the select stage's own
seconds in a run record: ``python run.py object=... until=select`` with the check on and off.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(TESTS.parent), str(TESTS)]

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)
import numpy as np  # noqa: E402

from _timing import time_runs  # noqa: E402  (tests/benchmarks/_timing.py)

import test_select as fx  # noqa: E402  (the test's input builders)
from stages import objects, select  # noqa: E402


def dense_cup(step_m: float = 0.0005, segments: int = 150):
    outer = objects.resample_polyline(np.array([[fx.R0, 0.0], [fx.R1, fx.H]]), step_m)
    return objects.revolve(objects.vessel_meridian(outer, fx.WALL, fx.FLOOR), segments)


def random_grasps(k: int, rng):
    grasps = []
    for _ in range(k):
        z = rng.uniform(0.005, fx.H - 0.002, 5)
        phi = rng.uniform(-0.6, 0.6, 5) + np.array([np.pi, 0, 0, 0, 0])
        grasps.append(fx.grasp([(fx.outer_radius(zi) + fx.TIP_OFFSET, zi, p) for zi, p in zip(z, phi)]))
    return grasps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    import trimesh

    rng = np.random.default_rng(0)
    grasps = random_grasps(args.k, rng)
    vertices, faces = dense_cup()
    tmp = Path(tempfile.mkdtemp(prefix="bench_select_"))
    fx.cup_mesh = lambda: (vertices, faces)
    ctx = fx.make_ctx(tmp, grasps, [True] * args.k)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    tips = np.array([g[2] for g in grasps])
    contacts = select.locate_contacts(mesh, tips, 0.012)
    center = mesh.center_mass

    t_run = time_runs(lambda: select.run(ctx), args.repeats).median_s
    t_proj = time_runs(lambda: select.locate_contacts(trimesh.Trimesh(vertices, faces, process=False),
                                                     tips, 0.012), args.repeats).median_s
    t_fc = time_runs(lambda: [select.ferrari_canny_epsilon(contacts.point_m[i], -contacts.normal_out[i],
                                                          center, 0.05, 0.5, 8)
                             for i in range(args.k)], args.repeats).median_s
    print(f"faces {len(faces)}, K {args.k}")
    print(f"select.run            median {t_run * 1e3:8.1f} ms")
    print(f"closest-point + bary  median {t_proj * 1e3:8.1f} ms (incl. the rtree build)")
    print(f"Ferrari-Canny x K     median {t_fc * 1e3:8.1f} ms ({t_fc / args.k * 1e3:.2f} ms each)")


if __name__ == "__main__":
    main()
