"""Benchmark: wall time of a fully cached rerun of the whole pipeline, and of ``dry_run=true``.

    python tests/benchmarks/bench_workflow.py [--repeats 7] [--root /tmp/bench_art] [overrides…]

The first run computes what is missing (not timed); then each timed run is a fresh
``python run.py`` process that finds every artifact cached. Also reports which heavy modules a
cached rerun imported (the goal: none of torch, mujoco, trimesh, pxr).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "mujoco", "trimesh", "pxr", "pytorch_kinematics", "matplotlib", "scipy")


def timed_run(args: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, str(REPO / "run.py"), *args], cwd=REPO, check=True,
                   capture_output=True, text=True)
    return time.perf_counter() - started


def heavy_imports(args: list[str]) -> list[str]:
    probe = ("import runpy, sys; sys.argv = ['run.py'] + %r\n"
             "try:\n    runpy.run_path(%r, run_name='__main__')\n"
             "except SystemExit:\n    pass\n"
             "print('MODULES', sorted({m.split('.')[0] for m in sys.modules}))") % (args, str(REPO / "run.py"))
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout
    modules = eval(out.split("MODULES", 1)[1].strip())
    return [m for m in HEAVY if m in modules]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--root", default=None)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    root = args.root or tempfile.mkdtemp(prefix="bench_art_")
    runs = tempfile.mkdtemp(prefix="bench_runs_")
    base = [f"artifacts.root={root}", *args.overrides]
    cold = timed_run(base + [f"hydra.run.dir={runs}/cold"])
    cached = [timed_run(base + [f"hydra.run.dir={runs}/warm{i}"]) for i in range(args.repeats)]
    record = json.loads(Path(f"{runs}/warm0/run.json").read_text())
    dry = [timed_run(base + ["dry_run=true", f"hydra.run.dir={runs}/dry{i}"]) for i in range(args.repeats)]
    print(f"first run (computes what is missing): {cold:.2f} s")
    print(f"fully cached rerun: median {statistics.median(cached):.3f} s "
          f"(min {min(cached):.3f}, max {max(cached):.3f}, n={len(cached)})")
    print(f"dry_run=true:       median {statistics.median(dry):.3f} s "
          f"(min {min(dry):.3f}, max {max(dry):.3f}, n={len(dry)})")
    print("statuses of a cached rerun:", {s['name']: s['status'] for s in record['stages']})
    print("heavy modules imported by a cached rerun:", heavy_imports(base + [f"hydra.run.dir={runs}/probe"]) or "none")


if __name__ == "__main__":
    main()
