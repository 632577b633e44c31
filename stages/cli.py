"""The command line around the pipeline: argument checks, task resolution, run.json.

``run.py`` stays a thin ``@hydra.main``; this module turns a composed config into a run:

1. ``check_overrides`` (before Hydra) turns an unknown group option such as ``object=banana`` into
   one line naming the valid choices, instead of Hydra's multi-line report.
2. ``run_job`` resolves the task tuple (stages/task.py), recomposing the config when a command
   picks other groups, runs the stages of stages/pipeline.py through the artifact store, and writes
   ``run.json`` into Hydra's run folder (DESIGN §3).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
import uuid
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from . import task as task_mod
from .errors import UserError
from .pipeline import PIPELINE
from .store import ArtifactStore, sha256_json

log = logging.getLogger("graspsense")

# Run-level switches that change what a run does, not what it computes.
RUN_ONLY_KEYS = ("until", "dry_run", "debug", "progress", "artifacts", "hydra")
_UID_ENV = "GRASPSENSE_RUN_UID"


def register_resolvers() -> None:
    """``${gs_uid:}``: a short id per launch (shared with launcher workers through the env), so
    runs started in the same second get different folders."""
    os.environ.setdefault(_UID_ENV, uuid.uuid4().hex[:6])
    if not OmegaConf.has_resolver("gs_uid"):
        OmegaConf.register_new_resolver("gs_uid", lambda: os.environ[_UID_ENV])


def launch_id() -> str | None:
    """The id of this launch (``${gs_uid:}``), shared by every job of one multirun."""
    return os.environ.get(_UID_ENV)


# -- 1. argument checks ------------------------------------------------------------------------
def check_overrides(argv: list[str], conf_dir: Path) -> str | None:
    """The one-line error for the first override naming an unknown group option or key, else None."""
    groups = {p.name for p in conf_dir.iterdir() if p.is_dir()}
    top_keys = set(OmegaConf.load(conf_dir / "config.yaml").keys()) | groups
    for arg in argv:
        if arg.startswith("-") or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        if key.startswith(("+", "~")) or key.startswith("hydra"):
            continue
        group = key.split("@", 1)[0]
        if group in groups:
            options = sorted(p.stem for p in (conf_dir / group).glob("*.yaml"))
            for choice in _sweep_values(value):
                if choice not in options:
                    return f"{group}={choice}: unknown {group} (expected one of: {', '.join(options)})"
        elif key.split(".", 1)[0] not in top_keys:
            return f"{key}: unknown setting (expected a group {sorted(groups)} or a key of conf/config.yaml)"
    return None


def _sweep_values(value: str) -> list[str]:
    """The choices of a (multirun) override value: ``a,b,c`` → [a, b, c]."""
    return [v.strip() for v in value.split(",") if v.strip()]


def exit_on_bad_overrides(argv: list[str], conf_dir: Path) -> None:
    problem = check_overrides(argv, conf_dir)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)


# -- 2. one job -----------------------------------------------------------------------------------
def run_job(cfg: DictConfig) -> dict | None:
    """Hydra's task function: resolve, run, record. Bad input → one line on stderr, exit 2 (with
    ``debug=true`` its traceback first).

    In a multirun a failing job does not stop the sweep: its error goes into its run.json and one
    line naming its overrides is printed, the other jobs finish, and stages.multirun.SweepFailures
    (a Hydra callback) lists the failures at the end and exits non-zero.
    """
    _configure_logging()
    try:
        return _run(cfg)
    except Exception as err:  # noqa: BLE001 - a multirun records every kind of failure
        if _is_multirun():
            return _record_failure(cfg, err)
        if isinstance(err, UserError):
            if cfg.get("debug"):
                import traceback

                traceback.print_exception(err, file=sys.stderr)
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)
        raise


def _run(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    cfg = resolve_config(cfg, list(hydra_cfg.overrides.task))
    store = ArtifactStore(Path(str(cfg.artifacts.root)).expanduser())
    from .workflow import run_pipeline

    started = time.perf_counter()
    if not isinstance(cfg.dry_run, bool):
        raise UserError(f"dry_run={cfg.dry_run}: expected true or false")
    records = run_pipeline(cfg, PIPELINE, store, until=cfg.get("until"), dry_run=cfg.dry_run)
    if cfg.dry_run:
        for r in records:
            print(f"{r.name:<11} {r.status:<14} {r.key or '-'}")
        return {"dry_run": [r.as_json() for r in records]}
    store.record_refs(run_config_hash(cfg), {r.name: r.key for r in records if r.key})
    record = {
        "task": OmegaConf.to_container(cfg.task),
        "overrides": list(hydra_cfg.overrides.task),
        "launch": launch_id(),
        "artifacts_root": str(store.root),
        "stages": [r.as_json() for r in records],
        "result": {r.name: r.result for r in records if r.result is not None},
        "seconds": round(time.perf_counter() - started, 4),
    }
    out_dir = _write_record(record)
    for r in records:
        print(f"{r.name:<11} {r.status:<9} {r.seconds:7.2f} s  {r.dir}")
    print(f"run record: {out_dir / 'run.json'}")
    return record


def _write_record(record: dict) -> Path:
    """Write run.json into this job's Hydra output folder (atomically: a sweep summary may be
    reading the folder meanwhile) and return the folder."""
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".run.json.{uuid.uuid4().hex[:8]}"
    tmp.write_text(json.dumps(record, indent=2, default=float))
    os.replace(tmp, out_dir / "run.json")
    return out_dir


def _record_failure(cfg: DictConfig, err: Exception) -> dict:
    """A failed multirun job: run.json with an ``error`` field, one line naming the job's overrides."""
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    overrides = list(hydra_cfg.overrides.task)
    message = str(err) if isinstance(err, UserError) else f"{type(err).__name__}: {err}"
    record = {
        "task": _task_or_none(cfg),
        "overrides": overrides,
        "launch": launch_id(),
        "artifacts_root": str(cfg.get("artifacts", {}).get("root", "")),
        "stages": [],
        "result": {},
        "error": {"type": type(err).__name__, "message": message,
                  "user_error": isinstance(err, UserError)},
    }
    out_dir = _write_record(record)
    print(f"error: job {hydra_cfg.job.num} ({' '.join(overrides) or 'no overrides'}): {message}"
          f" [{out_dir / 'run.json'}]", file=sys.stderr)
    if cfg.get("debug"):
        import traceback

        traceback.print_exception(err, file=sys.stderr)
    return record


def _task_or_none(cfg: DictConfig) -> dict | None:
    """The job's task tuple as far as it can be resolved (None when that is what failed)."""
    try:
        return task_mod.task_tuple(cfg)
    except Exception:  # noqa: BLE001 - the failure itself is recorded by the caller
        return None


def resolve_config(cfg: DictConfig, explicit_overrides: list[str]) -> DictConfig:
    """The config with its task tuple resolved; recomposed when a command picks other groups."""
    parsed = task_mod.parse(cfg)
    if parsed is not None:
        extra = task_mod.command_overrides(parsed, explicit_overrides)
        if any(cfg[g].name != o.split("=", 1)[1] for g, o in zip(task_mod.TASK_GROUPS, extra)):
            from hydra import compose

            cfg = compose(config_name="config", overrides=explicit_overrides + extra)
    task = task_mod.task_tuple(cfg)
    with open_dict(cfg):
        cfg.task = task
    return cfg


def run_config_hash(cfg: DictConfig) -> str:
    """Hash of what a run computes (run-only switches excluded): one reference file per configuration."""
    data = OmegaConf.to_container(cfg, resolve=False)
    for key in RUN_ONLY_KEYS:
        data.pop(key, None)
    return sha256_json(data)[:16]


def _is_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.get().mode == RunMode.MULTIRUN


def _configure_logging() -> None:
    logging.getLogger("graspsense").setLevel(logging.INFO)

