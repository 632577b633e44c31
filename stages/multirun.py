"""Multirun bookkeeping: the Hydra callback that closes a sweep (DESIGN §3, issue 8).

A failing job of a multirun does not stop the others: ``cli.run_job`` writes its ``run.json`` with
an ``error`` field and prints one line naming the job's overrides. When every job has returned,
:class:`SweepFailures` (registered under ``hydra.callbacks`` in conf/config.yaml) runs in the
launching process, with any launcher (basic, joblib, submitit):

1. writes the sweep summary (``summary.csv`` and ``summary.parquet``, stages/report.py) into the
   sweep folder;
2. lists this launch's failed jobs, one line each with their overrides, and exits non-zero
   (2 when every failure is bad input, as a single run does; 1 otherwise).

Only this launch's jobs count (``run.json`` field ``launch``, the id that ``${gs_uid:}`` puts into
folder names), so rerunning a sweep into the same folder does not report old failures.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

RUN_RECORD = "run.json"
EXIT_BAD_INPUT = 2   # the single-run exit status for bad input (README)
EXIT_JOB_FAILED = 1  # any other failure


def launch_records(sweep_dir: Path, launch: str | None) -> list[tuple[Path, dict]]:
    """(path, record) of every readable run.json under ``sweep_dir`` written by launch ``launch``."""
    found = []
    for path in sorted(Path(sweep_dir).rglob(RUN_RECORD)):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if launch is None or record.get("launch") == launch:
            found.append((path, record))
    return found


def failure_lines(records: list[tuple[Path, dict]]) -> list[str]:
    """One line per failed job: its overrides and its error message."""
    return [f"  {' '.join(r.get('overrides') or []) or '(no overrides)'}: {r['error']['message']}"
            for _, r in records if r.get("error")]


class SweepFailures(Callback):
    """Writes the sweep summary and turns failed jobs into one report and a non-zero exit."""

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        from .cli import launch_id

        sweep_dir = Path(str(config.hydra.sweep.dir))
        records = launch_records(sweep_dir, launch_id())
        if not records:
            return
        from . import report

        try:
            csv_path, _ = report.write_summary(sweep_dir)
            print(f"sweep summary: {csv_path} ({len(records)} jobs)")
        except Exception as err:  # noqa: BLE001 - a summary problem must not hide the jobs' status
            print(f"warning: no sweep summary for {sweep_dir}: {err}", file=sys.stderr)
        failed = [r for _, r in records if r.get("error")]
        if not failed:
            return
        print(f"error: {len(failed)} of {len(records)} jobs failed:", file=sys.stderr)
        print("\n".join(failure_lines(records)), file=sys.stderr)
        bad_input_only = all(r["error"].get("user_error") for r in failed)
        sys.exit(EXIT_BAD_INPUT if bad_input_only else EXIT_JOB_FAILED)
