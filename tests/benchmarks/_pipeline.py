"""Running the pipeline from the benchmark scripts: one run.py call, its run record back; and the
machine line that every machine-dependent benchmark prints first.

    from _pipeline import print_machine, run_record
    print_machine()
    record = run_record("object=paper_cup", "until=asset", "artifacts.root=/tmp/art")
    dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def run_record(*overrides: str) -> dict:
    """Run ``python run.py *overrides progress=false`` from the repository root in a temporary Hydra
    run folder and return its run.json. If the run fails, the benchmark stops (SystemExit) with the
    command and run.py's own last line of error (a bad override names itself there)."""
    with tempfile.TemporaryDirectory() as run_dir:
        run = subprocess.run([sys.executable, "run.py", *overrides, "progress=false", f"hydra.run.dir={run_dir}"],
                             cwd=REPO, capture_output=True, text=True)
        if run.returncode != 0:
            lines = (run.stderr or run.stdout).strip().splitlines() or ["(no output)"]
            raise SystemExit(f"run.py {' '.join(overrides)} failed (exit {run.returncode}): {lines[-1]}")
        return json.loads((Path(run_dir) / "run.json").read_text())


def print_machine() -> None:
    """Print the machine (``stages.workflow.platform_record``): a benchmark's figures and the
    candidates themselves depend on it (README, "Reproducibility across machines"); the calling
    script has the repository on sys.path."""
    from stages.workflow import platform_record

    print(f"machine: {platform_record()}")
