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
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from . import task as task_mod
from .errors import UserError, check_bool
from .pipeline import PIPELINE
from .multirun import RUN_RECORD
from .store import KEY_HEX_CHARS, ArtifactStore, sha256_json, short_id, write_atomically

log = logging.getLogger("graspsense")

# Run-level switches that change what a run does, not what it computes.
RUN_ONLY_KEYS = ("until", "dry_run", "debug", "progress", "artifacts", "hydra")
_UID_ENV = "GRASPSENSE_RUN_UID"


def register_resolvers() -> None:
    """``${gs_uid:}``: a short id per launch (shared with launcher workers through the env), so
    runs started in the same second get different folders."""
    os.environ.setdefault(_UID_ENV, short_id())
    if not OmegaConf.has_resolver("gs_uid"):
        OmegaConf.register_new_resolver("gs_uid", lambda: os.environ[_UID_ENV])


def launch_id() -> str | None:
    """The id of this launch (``${gs_uid:}``), shared by every job of one multirun."""
    return os.environ.get(_UID_ENV)


# -- 1. argument checks ------------------------------------------------------------------------
def check_overrides(argv: list[str], conf_dir: Path) -> str | None:
    """The one-line error for the first override naming an unknown group option or key, else None.

    Overrides are read with Hydra's own parser, so its sweep grammar (``a,b``, ``choice(a,b)``,
    ``glob(*cup)``, ``range(...)``) is understood. Group options are checked against the files of
    ``conf/<group>/``; dotted keys (``mode.lambda=``) against the config composed with the first
    value of every sweep, which is what the jobs will compose.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    groups = {p.name for p in conf_dir.iterdir() if p.is_dir()}
    top_keys = set(OmegaConf.load(conf_dir / "config.yaml").keys()) | groups
    lines = [a for a in argv if not a.startswith("-") and "=" in a]
    try:
        overrides = OverridesParser.create().parse_overrides(lines)
    except HydraException as err:
        return f"{_first_line(err)} (expected key=value overrides in Hydra's grammar)"
    firsts, nested = [], []
    for override, line in zip(overrides, lines):
        if override.is_hydra_override():
            continue
        name, adds = override.key_or_group, override.is_add() or override.is_force_add()
        values = _choices(override, conf_dir / name)
        if name in groups and override.package is None and not override.is_delete():
            options = sorted(p.stem for p in (conf_dir / name).glob("*.yaml"))
            if not values:
                return f"{line}: matches no {name} (expected one of: {', '.join(options)})"
            for choice in values:
                if choice not in options:
                    return f"{name}={choice}: unknown {name} (expected one of: {', '.join(options)})"
        elif not adds and name.split(".", 1)[0] not in top_keys:
            return f"{name}: unknown setting (expected a group {sorted(groups)} or a key of conf/config.yaml)"
        if "." in name and not adds:
            nested.append((name, _typed_values(override)))
        firsts.append(line if not override.is_sweep_override()
                      else f"{line.split('=', 1)[0]}={values[0] if values else ''}")
    return _check_nested_keys(nested, firsts, conf_dir) if nested else None


def _choices(override, group_dir: Path) -> list[str]:
    """The values an override takes, as strings: one, or every value of its sweep."""
    from hydra.core.override_parser.types import Glob

    value = override.value()
    if isinstance(value, Glob):
        return list(value.filter(sorted(p.stem for p in group_dir.glob("*.yaml"))))
    if override.is_sweep_override():
        return list(override.sweep_string_iterator())
    return [] if value is None else [str(value)]


def _typed_values(override) -> list:
    """The values an override takes as Hydra parsed them (every value of a sweep), quotes removed."""
    def plain(v):
        if hasattr(v, "quote") and hasattr(v, "text"):      # Hydra's QuotedString
            return v.text
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    if override.is_sweep_override():
        return [plain(v) for v in override.sweep_iterator()]
    return [plain(override.value())]


def _check_nested_keys(nested: list[tuple[str, list]], firsts: list[str], conf_dir: Path) -> str | None:
    """Compose the config as the first job would; name the first nested key that does not exist,
    or a value of it (any of a sweep's) not of its default's kind (:func:`_kind_problem`)."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    register_resolvers()
    groups_only = [line for line in firsts if "." not in line.split("=", 1)[0]]
    try:
        with initialize_config_dir(config_dir=str(conf_dir.resolve()), version_base="1.3"):
            composed = compose(config_name="config", overrides=firsts)
            defaults = compose(config_name="config", overrides=groups_only)
    except HydraException as err:
        for key, _ in nested:
            if f"'{key}'" in str(err):
                group = key.split(".", 1)[0]
                return (f"{key}: unknown setting (no such key under {group}; "
                        f"`+{key}=...` adds a new one)")
        return _first_line(err)
    for key, values in nested:
        default = OmegaConf.select(defaults, key, throw_on_resolution_failure=False)
        for value in values:
            problem = _kind_problem(value, default)
            if problem:
                shown = f'"{value}"' if isinstance(value, str) else value   # a string "false" as such
                return f"{key}={shown}: expected {problem}"
    return None


def _kind_problem(value, default) -> str | None:
    """What a setting must be when its default is a bool, a number or a list of numbers, and the
    override is not (a quoted "false" read as true by bool(), "abc" where a length goes), else None.
    Strings, null (a setting may mean "off" or "derived" by it) and settings without a default are
    the stages' to check."""
    number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    is_list = lambda v: isinstance(v, (list, tuple)) or OmegaConf.is_list(v)
    is_dict = lambda v: isinstance(v, dict) or OmegaConf.is_dict(v)
    if value is None or (isinstance(value, str) and value.startswith("${")):   # null, interpolation
        return None
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "true or false"
    if number(default):
        return None if number(value) else "a number"
    if is_list(default):
        if not is_list(value):
            return "a list [..]"
        if len(default) and all(number(v) for v in default) and not all(number(v) for v in value):
            return "a list of numbers"
    if is_dict(default) and not is_dict(value):
        return "a mapping {..}"
    return None


def _first_line(err: Exception) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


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
            _print_error(f"error: {err}", err, cfg.get("debug"))
            sys.exit(2)
        raise


def _run(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    cfg = resolve_config(cfg, list(hydra_cfg.overrides.task))
    store = ArtifactStore(Path(str(cfg.artifacts.root)).expanduser())
    from .workflow import run_pipeline

    started = time.perf_counter()
    check_bool("dry_run", cfg.dry_run)
    with store.in_use():
        records = run_pipeline(cfg, PIPELINE, store, until=cfg.get("until"), dry_run=cfg.dry_run)
        if not cfg.dry_run:
            store.record_refs(run_config_hash(cfg), {r.name: r.key for r in records if r.key})
    if cfg.dry_run:
        for r in records:
            print(f"{r.name:<11} {r.status:<14} {r.key or '-'}")
        return {"dry_run": [r.as_json() for r in records]}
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
    text = json.dumps(record, indent=2, default=float)
    write_atomically(out_dir / RUN_RECORD, lambda tmp: tmp.write_text(text))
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
    _print_error(f"error: job {hydra_cfg.job.num} ({' '.join(overrides) or 'no overrides'}): {message}"
                 f" [{out_dir / RUN_RECORD}]", err, cfg.get("debug"))
    return record


def _print_error(line: str, err: Exception, debug: bool) -> None:
    """The one error line on stderr; with ``debug=true`` the traceback before it (README)."""
    if debug:
        import traceback

        traceback.print_exception(err, file=sys.stderr)
    print(line, file=sys.stderr)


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
    return sha256_json(data)[:KEY_HEX_CHARS]


def _is_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.get().mode == RunMode.MULTIRUN


def _configure_logging() -> None:
    logging.getLogger("graspsense").setLevel(logging.INFO)

