"""Benchmark of the candidates stage (issue 5): wall time for K grasps incl. validation, validated
grasps per second, and the pass rate against the iteration count, per built-in object (the
iteration count changes only the optimised fingertip grasps; a heavy object's enveloping ones are
seated in MuJoCo, candidates.seat_wraps).

    python tests/benchmarks/bench_candidates.py [--objects paper_cup,plastic_cup,glass_goblet]
        [--iterations 0,200,800] [--k 50] [--repeats 1] [--root /tmp/bench_candidates_art]

Upstream artifacts (perceive, asset) are built with run.py into --root first. Prints one line per
(object, iterations) with the median over repeats, and the range of the total over them (this
kind of machine is shared: the same run has taken 70-91 s on one of them within ten minutes).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)
from _pipeline import print_machine, run_record  # noqa: E402


def upstream(obj: str, root: str) -> tuple[Path, Path]:
    """The perceive and asset artifact folders of ``obj``, from the run record of run.py until=asset
    (the newest folder on disk may belong to another object)."""
    record = run_record(f"object={obj}", "until=asset", f"artifacts.root={root}")
    dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
    return dirs["perceive"], dirs["asset"]


def main() -> None:
    import trimesh
    from omegaconf import OmegaConf

    from stages import candidates as C

    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default="paper_cup,plastic_cup,glass_goblet")
    ap.add_argument("--iterations", default="0,200,800")
    ap.add_argument("--k", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--root", default="/tmp/bench_candidates_art")
    args = ap.parse_args()
    print_machine()
    print(f"{'object':14s} {'iters':>5s} {'K':>3s} {'optimise_s':>10s} {'validate_s':>10s} {'total_s':>8s} "
          f"{'pass_rate':>9s} {'validated':>9s} {'valid/s':>7s} {'E_median':>8s} {'total_range_s':>13s}")
    for obj in args.objects.split(","):
        perceive, asset = upstream(obj, args.root)
        info = json.loads((perceive / "object.json").read_text())
        physics = json.loads((asset / "physics.json").read_text())
        mesh = trimesh.load(perceive / "object.glb", force="mesh")
        for iterations in [int(i) for i in args.iterations.split(",")]:
            cfg = OmegaConf.create({"candidates": OmegaConf.load(REPO / "conf/candidates/default.yaml"),
                                    "hand": OmegaConf.load(REPO / "conf/hand/shadow.yaml")})
            cfg.candidates.num_candidates = args.k
            cfg.candidates.optimiser.iterations = iterations
            rows = []
            for _ in range(args.repeats):
                problem = C.build_problem(mesh, info, asset / "collision.xml", physics, cfg.hand, cfg.candidates)
                t0 = time.perf_counter()
                grasps = C.synthesise(problem, C.initial_grasps(problem, mesh, cfg.candidates), cfg.candidates)
                t1 = time.perf_counter()
                outcome = C.validate(problem, grasps, cfg.candidates.validation)
                t2 = time.perf_counter()
                rows.append((t1 - t0, t2 - t1, outcome["passed"].mean(), int(outcome["passed"].sum()),
                             float(statistics.median(grasps["energy"]))))
            opt, val, rate, n, e = (statistics.median(r[i] for r in rows) for i in range(5))
            totals = [r[0] + r[1] for r in rows]
            print(f"{obj:14s} {iterations:5d} {args.k:3d} {opt:10.1f} {val:10.1f} {opt + val:8.1f} "
                  f"{rate:9.2f} {n:9.0f} {n / (opt + val):7.2f} {e:8.2f} {min(totals):6.1f}-{max(totals):.1f}",
                  flush=True)


if __name__ == "__main__":
    main()
