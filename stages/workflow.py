"""The workflow core: stage declarations, cache keys and the cached runner.

A stage is a module in ``stages/`` with a ``STAGE = Stage(...)`` declaration and a
``run(ctx) -> dict`` function, and optionally ``check(cfg)``: its settings checked (UserError) on
the same config view ``run`` gets. The runner calls every check before any stage computes, so a
bad setting of the last stage fails at once, not after minutes of the others. Its cache key is the hash of exactly what it declares (DESIGN §1):

    sha256(name, code_version, canonical JSON of the config values it reads,
           content hashes of the upstream artifacts it reads, content hashes of the user's files)

A user file (a mesh, an image, a mask) is keyed by its bytes, not its path, and an upstream stage
that reruns but writes identical bytes leaves the keys downstream unchanged (early cut-off).
This module knows nothing about grasps or cups; the pipeline order lives in ``stages/pipeline.py``.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from omegaconf import DictConfig, OmegaConf

from .errors import UserError
from .store import KEY_HEX_CHARS, Artifact, ArtifactStore, sha256_file, sha256_json

log = logging.getLogger(__name__)

_MISSING = object()
# Packages whose versions each manifest records.
RECORDED_PACKAGES = ("numpy", "scipy", "trimesh", "embreex", "coacd", "opencv-python-headless",
                     "usd-core", "mujoco", "gymnasium-robotics", "torch", "pytorch-kinematics",
                     "hydra-core", "omegaconf", "mcap", "pandas")


@dataclass(frozen=True)
class Stage:
    """What a stage reads and writes; the cache key is built from exactly these.

    name:          the artifact folder's name, ``ROOT/<name>/<key>/``
    reads:         upstream stages whose artifacts it opens
    config:        dotted config keys it reads (a node includes everything under it)
    code_version:  bumped when the stage's semantics change
    writes:        files it promises (checked after ``run``)
    user_files:    dotted config keys holding paths of user files; keyed by their bytes, and left
                   out of the config hash (a path is not content)
    run_only:      dotted config keys the stage sees but that cannot change what it writes
                   (a progress bar); given to ``run``, left out of the key
    model_files:   a function returning {name: path} of installed files the output depends on
                   (the robot hand's MJCF and meshes); keyed by their bytes like user files
    """

    name: str
    reads: tuple[str, ...]
    config: tuple[str, ...]
    code_version: int
    writes: tuple[str, ...] = ()
    user_files: tuple[str, ...] = ()
    run_only: tuple[str, ...] = ()
    model_files: Callable[[], dict[str, Path]] | None = None


@dataclass
class Context:
    """What a stage's ``run`` gets: its own config view, its upstream folders and an output folder."""

    stage: Stage
    cfg: DictConfig
    out: Path
    upstream: dict[str, Path]
    user_paths: dict[str, Path]
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("graspsense"))

    def input(self, stage: str, name: str) -> Path:
        """Path of file ``name`` in upstream artifact ``stage``."""
        if stage not in self.upstream:
            raise KeyError(f"stage {self.stage.name!r} does not declare that it reads {stage!r}")
        return self.upstream[stage] / name

    def user_file(self, key: str) -> Path | None:
        return self.user_paths.get(key)


def load_stage(module: str | ModuleType) -> tuple[Stage, ModuleType]:
    """(STAGE, module) for a stage module or its name in stages/."""
    if isinstance(module, str):
        module = importlib.import_module(f"stages.{module}")
    return module.STAGE, module


def select_config(cfg: DictConfig, keys: tuple[str, ...]) -> dict:
    """The nested dict holding only ``keys`` (dotted) of cfg; absent keys are recorded as None."""
    view: dict = {}
    for dotted in keys:
        value = OmegaConf.select(cfg, dotted, default=_MISSING)
        plain = None if value is _MISSING else (
            OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value)
        node = view
        *parents, leaf = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = plain
    return view


def _drop_path(view: dict, dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    node = view
    for part in parents:
        node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            return
    if isinstance(node, dict):
        node.pop(leaf, None)


def user_file_paths(stage: Stage, cfg: DictConfig) -> dict[str, Path]:
    """The user files a stage reads, resolved and checked to exist."""
    paths = {}
    for dotted in stage.user_files:
        value = OmegaConf.select(cfg, dotted, default=None)
        if value in (None, ""):
            continue
        path = Path(str(value)).expanduser().resolve()
        if path.is_dir():
            raise UserError(f"{dotted}={value}: a folder (expected a file)")
        if not path.is_file():
            raise UserError(f"{dotted}={value}: no such file (expected a readable file)")
        if not os.access(path, os.R_OK):
            raise UserError(f"{dotted}={value}: not readable by this user (expected a readable file)")
        paths[dotted] = path
    return paths


def stage_key(stage: Stage, cfg: DictConfig, upstream: dict[str, Artifact],
              user_paths: dict[str, Path]) -> tuple[str, dict, dict]:
    """(key, config view, inputs) for a stage given its resolved upstream artifacts."""
    view = select_config(cfg, stage.config)
    for dotted in stage.user_files:
        _drop_path(view, dotted)
    inputs = {name: art.content_hash for name, art in upstream.items()}
    inputs.update({f"file:{k}": sha256_file(p) for k, p in user_paths.items()})
    if stage.model_files is not None:
        inputs.update({f"model:{k}": sha256_file(p) for k, p in sorted(stage.model_files().items())})
    key = sha256_json({"stage": stage.name, "code_version": stage.code_version,
                       "config": view, "inputs": inputs})[:KEY_HEX_CHARS]
    return key, view, inputs


def package_versions() -> dict[str, str]:
    versions = {}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def platform_record() -> dict:
    """The machine a stage ran on: CPU model and its widest vector extension, the pinned kernel
    settings (``stages.PINNED_KERNELS``), the SIMD targets numpy's loops run (``numpy_simd``) and
    torch's vectorised-kernel level where the stage loaded torch. The candidates' optimisation is
    chaotic in its floating point: the same commit and config gave other grasps on another machine
    (README, "Reproducibility across machines")."""
    from . import cpu_vector_extension, cpuinfo_field, kernel_settings

    record = {"machine": platform.machine(), "python": platform.python_version(),
              "cpu": cpuinfo_field("model name") or platform.processor() or "unknown",
              "cpu_vector_extension": cpu_vector_extension(), "kernels": kernel_settings()}
    simd = numpy_simd_targets()
    if simd is not None:
        record["numpy_simd"] = simd
    torch = sys.modules.get("torch")
    if torch is not None:
        record["torch_cpu_capability"] = str(torch.backends.cpu.get_cpu_capability())
    return record


def numpy_simd_targets() -> list[str] | None:
    """The SIMD targets of numpy's dispatched loops that run on this machine (e.g. ``["X86_V3"]``
    with the pin on an AVX-512 CPU, ``["X86_V3", "X86_V4", "AVX512_ICL"]`` without it); None where
    numpy is not loaded or does not say."""
    numpy = sys.modules.get("numpy")
    umath = getattr(getattr(numpy, "_core", None), "_multiarray_umath", None)
    dispatch = getattr(umath, "__cpu_dispatch__", None)
    features = getattr(umath, "__cpu_features__", None)
    if dispatch is None or features is None:
        return None
    return [name for name in dispatch if features.get(name)]


@dataclass
class StageRecord:
    """One stage's line in run.json."""

    name: str
    key: str | None
    status: str  # computed | reused | would-compute | would-reuse | pending
    seconds: float
    compute_seconds: float | None
    dir: str | None
    result: Any = None

    def as_json(self) -> dict:
        return {"name": self.name, "key": self.key, "status": self.status,
                "seconds": round(self.seconds, 4),
                "compute_seconds": None if self.compute_seconds is None else round(self.compute_seconds, 4),
                "dir": self.dir}


def run_pipeline(cfg: DictConfig, stage_modules: list[str | ModuleType], store: ArtifactStore,
                 until: str | None = None, dry_run: bool = False) -> list[StageRecord]:
    """Run (or, with dry_run, only report) the stages in order, reusing every valid artifact."""
    names = [m if isinstance(m, str) else m.STAGE.name for m in stage_modules]  # module name = stage name
    if until is not None and until not in names:
        raise UserError(f"until={until}: unknown stage (expected one of: {', '.join(names)})")
    check_stages(cfg, stage_modules[:names.index(until) + 1] if until is not None else stage_modules)
    done: dict[str, Artifact] = {}
    records: list[StageRecord] = []
    for module_name in stage_modules:
        stage, module = load_stage(module_name)
        started = time.perf_counter()
        if any(r not in done for r in stage.reads):
            records.append(StageRecord(stage.name, None, "pending", 0.0, None, None))
        else:
            upstream = {r: done[r] for r in stage.reads}
            user_paths = user_file_paths(stage, cfg)
            key, view, inputs = stage_key(stage, cfg, upstream, user_paths)
            if dry_run:
                found = store.lookup(stage.name, key, discard=False)   # a dry run changes nothing
                if found is not None:
                    done[stage.name] = found
                status = "would-reuse" if found else "would-compute"
                records.append(StageRecord(stage.name, key, status, 0.0, None,
                                           str(store.folder(stage.name, key))))
            else:
                artifact, computed = store.build(
                    stage.name, key,
                    lambda tmp: _compute(stage, module, cfg, view, inputs, tmp, upstream, user_paths))
                done[stage.name] = artifact
                result = _read_result(artifact)
                records.append(StageRecord(
                    stage.name, key, "computed" if computed else "reused",
                    time.perf_counter() - started, artifact.manifest.get("seconds"),
                    str(artifact.path), result))
                log.info("%-10s %-8s %s (%.2f s)", stage.name, records[-1].status, key,
                         records[-1].seconds)
        if stage.name == until:
            break
    return records


def check_stages(cfg: DictConfig, stage_modules: list[str | ModuleType]) -> None:
    """Each stage's ``check`` (where its module has one) on its config view: UserError before any
    stage runs."""
    for module_name in stage_modules:
        stage, module = load_stage(module_name)
        check = getattr(module, "check", None)
        if check is not None:
            check(stage_config(stage, cfg))


def stage_config(stage: Stage, cfg: DictConfig) -> DictConfig:
    """The read-only config a stage sees: only the keys it declares (and its run-only ones)."""
    view = OmegaConf.create(select_config(cfg, stage.config + stage.run_only))
    OmegaConf.set_readonly(view, True)
    return view


RESULT_FILE = "result.json"


def _compute(stage: Stage, module: ModuleType, cfg: DictConfig, view: dict, inputs: dict,
             tmp: Path, upstream: dict[str, Artifact], user_paths: dict[str, Path]) -> dict:
    started = time.perf_counter()
    ctx = Context(stage=stage, cfg=stage_config(stage, cfg), out=tmp,
                  upstream={n: a.path for n, a in upstream.items()}, user_paths=user_paths)
    result = module.run(ctx)
    missing = [name for name in stage.writes if not (tmp / name).exists()]
    if missing:
        raise RuntimeError(f"stage {stage.name} did not write {', '.join(missing)}")
    result = dict(result or {})
    # Timings vary run to run: kept in the manifest, out of the hashed files (early cut-off).
    timings = {k: result.pop(k) for k in list(result) if k.startswith("seconds")}
    (tmp / RESULT_FILE).write_text(json.dumps(result, indent=2, sort_keys=True, default=float))
    return {"code_version": stage.code_version, "config": view, "inputs": inputs,
            "seconds": time.perf_counter() - started, "timings": timings,
            "versions": package_versions(), "platform": platform_record()}


def _read_result(artifact: Artifact):
    path = artifact.file(RESULT_FILE)
    if not path.is_file():
        return None
    return {**json.loads(path.read_text()), **artifact.manifest.get("timings", {})}
