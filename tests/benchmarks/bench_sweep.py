#!/usr/bin/env python
"""Benchmark: wall time of the full 3 objects × 3 modes sweep, cold and warm, serial and joblib.

    python tests/benchmarks/bench_sweep.py [--launchers basic,joblib] [--warm-repeats 3]
                                           [--objects-inner] [--root DIR] [OVERRIDE ...]

For each launcher (basic = serial; joblib = hydra-joblib-launcher with 2 workers) the sweep
``python run.py -m object=paper_cup,plastic_cup,glass_goblet mode=gently,default,firmly`` runs
once on an empty artifact root (cold: 3 × perceive..candidates, 9 × select + grip) and then
``--warm-repeats`` times on the same root (warm: everything reused). Prints the medians, the
joblib / serial ratios, and per stage how many jobs computed it (from the run records: 3 and 9
are the sweep's caching claim) with the summed compute seconds.

``--objects-inner`` orders the sweep ``mode=... object=...`` (Hydra's first override varies
slowest), so that jobs running side by side under joblib are different objects: with objects
outermost, two workers start on the same object and one waits on the other's candidates lock.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SWEEP = ["object=paper_cup,plastic_cup,glass_goblet", "mode=gently,default,firmly"]
LAUNCHERS = {"basic": [], "joblib": ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]}


def run_sweep(root: Path, sweep_dir: Path, launcher: str, overrides: list[str],
              objects_inner: bool = False) -> float:
    """Wall seconds of one sweep; raises when the sweep fails."""
    sweep = SWEEP[::-1] if objects_inner else SWEEP
    command = [sys.executable, str(REPO / "run.py"), "-m", *sweep, *LAUNCHERS[launcher], *overrides,
               f"artifacts.root={root}", f"hydra.sweep.dir={sweep_dir}", "progress=false"]
    started = time.perf_counter()
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f"sweep failed ({result.returncode}):\n{result.stderr[-3000:]}")
    return seconds


def stage_counts(sweep_dir: Path) -> tuple[Counter, dict]:
    """Per stage: the number of jobs that computed it and their summed compute seconds."""
    counts, seconds = Counter(), defaultdict(float)
    for path in sweep_dir.rglob("run.json"):
        for stage in json.loads(path.read_text())["stages"]:
            if stage["status"] == "computed":
                counts[stage["name"]] += 1
                seconds[stage["name"]] += stage["compute_seconds"] or 0.0
    return counts, dict(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--launchers", default="basic,joblib")
    parser.add_argument("--warm-repeats", type=int, default=3)
    parser.add_argument("--objects-inner", action="store_true", help="sweep mode=... object=...")
    parser.add_argument("--root", type=Path, default=None, help="scratch folder (default: a temp dir)")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for every job")
    args = parser.parse_args()
    scratch = args.root or Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    results = {}
    for launcher in args.launchers.split(","):
        root = scratch / launcher / "artifacts"
        shutil.rmtree(root, ignore_errors=True)
        cold_dir = scratch / launcher / "cold"
        shutil.rmtree(cold_dir, ignore_errors=True)
        cold = run_sweep(root, cold_dir, launcher, args.overrides, args.objects_inner)
        counts, seconds = stage_counts(cold_dir)
        warm = []
        for i in range(args.warm_repeats):
            warm_dir = scratch / launcher / f"warm{i}"
            shutil.rmtree(warm_dir, ignore_errors=True)
            warm.append(run_sweep(root, warm_dir, launcher, args.overrides, args.objects_inner))
            assert not stage_counts(warm_dir)[0], "a warm sweep recomputed a stage"
        results[launcher] = {"cold_s": cold, "warm_s": statistics.median(warm)}
        print(f"{launcher:<7} cold {cold:8.1f} s   warm (median of {len(warm)}) "
              f"{statistics.median(warm):6.2f} s")
        for stage, n in counts.items():
            print(f"        {stage:<11} computed by {n} jobs, {seconds[stage]:7.1f} s compute in all")
    if {"basic", "joblib"} <= results.keys():
        for kind in ("cold_s", "warm_s"):
            ratio = results["joblib"][kind] / results["basic"][kind]
            print(f"joblib / serial, {kind[:-2]}: {ratio:.2f}")
    print(f"scratch folder: {scratch}")


if __name__ == "__main__":
    main()
