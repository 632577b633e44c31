"""The artifact store: one verified folder per (stage, key).

Layout (DESIGN §2)::

    ROOT/<stage>/<key>/            the stage's files + manifest.json
    ROOT/<stage>/<key>.tmp-<id>/   a build in progress (never read)
    ROOT/.locks/<stage>-<key>.lock one flock per key, so racing processes build once
    ROOT/.locks/store.lock         shared by every running pipeline, exclusive for `clean`
    ROOT/.refs/<run-config>.json   the keys the latest run of each configuration used (for `clean`)

A folder is complete only once it holds a manifest whose file hashes match; it appears by one
atomic ``rename`` of its temporary sibling, so a crash leaves nothing that reads as complete.
This module knows nothing about grasps or cups.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
_CHUNK = 1 << 20
#: Hex digits of a cache key (of its sha256).
KEY_HEX_CHARS = 16


def short_id() -> str:
    """8 random hex digits: names a temporary file or folder uniquely among concurrent writers."""
    return uuid.uuid4().hex[:8]


def write_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` a sibling temporary file, then rename it onto ``path`` in one step, so a
    reader sees the old file or the whole new one; the temporary file never outlives a failure."""
    tmp = path.with_name(f".{path.name}.{short_id()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(_CHUNK), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_json(value) -> str:
    """Hex sha256 of the canonical JSON of a value (sorted keys, no whitespace)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class Artifact:
    """A complete, verified artifact folder."""

    stage: str
    key: str
    path: Path
    manifest: dict

    @property
    def content_hash(self) -> str:
        """Hash of the files' contents only: equal bytes give an equal hash (early cut-off)."""
        return sha256_json(self.manifest["files"])

    def file(self, name: str) -> Path:
        return self.path / name


class ArtifactStore:
    """Versioned, verified, race-safe artifact folders under ``root``."""

    def __init__(self, root: Path | str):
        self.root = Path(root).resolve()

    def folder(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    # -- reading ---------------------------------------------------------------------------
    def lookup(self, stage: str, key: str, discard: bool = True) -> Artifact | None:
        """The verified artifact for (stage, key), or None. A damaged one is discarded, with a
        warning (``discard=False``, a dry run: only the warning)."""
        path = self.folder(stage, key)
        if not path.is_dir():
            return None
        problem = _verify(path)
        if problem is None:
            return Artifact(stage, key, path, json.loads((path / MANIFEST).read_text()))
        log.warning("artifact %s/%s is stale (%s): %s", stage, key, problem,
                    "recomputing" if discard else "a run would recompute it")
        if discard:
            self._discard(path)
        return None

    # -- writing ---------------------------------------------------------------------------
    def build(self, stage: str, key: str, write: Callable[[Path], dict]) -> tuple[Artifact, bool]:
        """Return (artifact, computed). ``write(tmp_dir)`` fills a temporary folder and returns the
        manifest fields it adds; the folder is hashed, given its manifest and renamed into place.

        Holding the key's lock, a process that finds the artifact already built reuses it, so
        several processes racing for one key compute it once and all succeed.
        """
        with self._lock(stage, key):
            existing = self.lookup(stage, key)
            if existing is not None:
                return existing, False
            final = self.folder(stage, key)
            tmp = final.parent / f"{key}.tmp-{os.getpid()}-{short_id()}"
            _make_build_dir(tmp)
            try:
                extra = write(tmp)
                files = {
                    p.relative_to(tmp).as_posix(): sha256_file(p)
                    for p in sorted(tmp.rglob("*"))
                    if p.is_file()
                }
                manifest = {"stage": stage, "key": key, "files": files, "created": time.time(), **extra}
                _write_json_durably(tmp / MANIFEST, manifest)
                _rename_into_place(tmp, final)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                with contextlib.suppress(OSError):   # the stage's folder, unless it holds others
                    final.parent.rmdir()
                raise
            return Artifact(stage, key, final, manifest), True

    def _lock_path(self, stage: str, key: str) -> Path:
        return self.root / ".locks" / f"{stage}-{key}.lock"

    @contextlib.contextmanager
    def _lock(self, stage: str, key: str) -> Iterator[None]:
        with _flock(self._lock_path(stage, key), fcntl.LOCK_EX):
            yield

    @contextlib.contextmanager
    def in_use(self) -> Iterator[None]:
        """Held (shared) by a pipeline run from its first lookup to its references, so that
        ``stages.clean`` cannot remove what the run has built but not yet recorded."""
        with _flock(self.root / ".locks" / "store.lock", fcntl.LOCK_SH):
            yield

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[bool]:
        """Yields True with the store to itself (no pipeline is running), else False at once."""
        with _flock(self.root / ".locks" / "store.lock", fcntl.LOCK_EX | fcntl.LOCK_NB) as held:
            yield held

    def _discard(self, path: Path) -> None:
        trash = self.root / ".trash" / f"{path.parent.name}-{path.name}-{short_id()}"
        trash.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            path.rename(trash)
        shutil.rmtree(trash, ignore_errors=True)

    # -- references, for clean-up -------------------------------------------------------------
    def record_refs(self, run_config_hash: str, keys: dict[str, str]) -> None:
        """Remember which keys the latest run of one configuration used, per stage: a stage this
        run did not reach (``until=``) keeps the key its last run recorded, so a short run does
        not leave the configuration's later stages to ``stages.clean``."""
        refs = self.root / ".refs"
        refs.mkdir(parents=True, exist_ok=True)
        final = refs / f"{run_config_hash}.json"
        with self._lock(".refs", run_config_hash):
            previous = {}
            with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
                previous = dict(json.loads(final.read_text())["keys"])
            text = json.dumps({"keys": {**previous, **keys}, "time": time.time()}, sort_keys=True)
            write_atomically(final, lambda tmp: tmp.write_text(text))

    def building(self, stage: str, key: str) -> bool:
        """Whether a process holds (stage, key)'s lock now (an artifact being built)."""
        lock = self._lock_path(stage, key)
        if not lock.exists():
            return False
        with _flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB) as free:
            return not free

    def reachable(self, max_age_s: float | None = None) -> set[tuple[str, str]]:
        """(stage, key) pairs named by a configuration's latest run (younger than max_age_s)."""
        keep = set()
        for _, refs in self._refs(max_age_s):
            keep.update((refs or {}).items())
        return keep

    def forget_refs(self, max_age_s: float) -> None:
        """Delete the references of configurations not run for max_age_s, and unreadable ones."""
        for path, refs in self._refs(max_age_s):
            if refs is None:
                path.unlink(missing_ok=True)

    def _refs(self, max_age_s: float | None) -> Iterator[tuple[Path, dict | None]]:
        """(ref file, its {stage: key}) per configuration; None for one that is unreadable or
        whose latest run is older than max_age_s."""
        now = time.time()
        for path in sorted((self.root / ".refs").glob("*.json")):
            try:
                data = json.loads(path.read_text())
                fresh = max_age_s is None or now - float(data["time"]) <= max_age_s
                yield path, dict(data["keys"]) if fresh else None
            except (OSError, ValueError, KeyError, TypeError):
                yield path, None

    def artifact_folders(self) -> Iterator[tuple[str, str, Path]]:
        """Every (stage, key, folder) on disk, complete or not, bookkeeping folders excluded."""
        if not self.root.is_dir():
            return
        for stage_dir in sorted(self.root.iterdir()):
            if stage_dir.is_dir() and not stage_dir.name.startswith("."):
                for folder in sorted(stage_dir.iterdir()):
                    if folder.is_dir():
                        yield stage_dir.name, folder.name, folder


@contextlib.contextmanager
def _flock(path: Path, operation: int) -> Iterator[bool]:
    """flock ``path`` (created if need be) for the block; yields False, holding nothing, where a
    non-blocking ``operation`` (LOCK_NB) finds it taken. The kernel releases it even on SIGKILL."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
            fcntl.flock(handle, operation)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _verify(path: Path) -> str | None:
    """None when every file listed in the manifest is present and unaltered, else the reason."""
    try:
        manifest = json.loads((path / MANIFEST).read_text())
        files = manifest["files"]
    except (OSError, ValueError, KeyError):
        return "no readable manifest"
    for name, digest in files.items():
        target = path / name
        if not target.is_file():
            return f"{name} is missing"
        if sha256_file(target) != digest:
            return f"{name} was altered"
    return None


def _write_json_durably(path: Path, value: dict) -> None:
    with open(path, "w") as handle:
        json.dump(value, handle, indent=2, sort_keys=True)
        handle.flush()
        os.fsync(handle.fileno())


def _make_build_dir(tmp: Path, tries: int = 5) -> None:
    """mkdir ``tmp`` and its stage folder; a failed build of another key removes an empty stage
    folder (``build``), possibly between the two mkdirs, so try again."""
    for attempt in range(tries):
        try:
            tmp.mkdir(parents=True)
            return
        except FileNotFoundError:
            if attempt == tries - 1:
                raise


def _rename_into_place(tmp: Path, final: Path) -> None:
    """Atomically publish ``tmp`` as ``final``; a leftover incomplete ``final`` is replaced."""
    if final.exists():  # only an unverifiable leftover reaches here: lookup() already ran
        shutil.rmtree(final, ignore_errors=True)
    os.rename(tmp, final)
