"""Remove artifact versions no longer reachable.

    python -m stages.clean                      # artifacts/ : remove what no configuration uses
    python -m stages.clean --root PATH --max-age-days 30 --dry-run

Reachable = named by the latest run of some configuration (``ROOT/.refs/``, written by every run).
A configuration's older versions (before a code_version bump, an edited mesh file, …) become
unreachable and are removed; so are interrupted builds (``*.tmp-*`` whose key no process holds
locked: a build in progress is left alone) and ``.trash``. A run records its references when it
ends, so clean refuses to start (exit 2) while a pipeline run holds the store
(:meth:`ArtifactStore.in_use`), and a run started during a clean-up waits for it.
``--max-age-days`` also forgets configurations not run for that long.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from .store import ArtifactStore

SECONDS_PER_DAY = 86400.0


def unreachable(store: ArtifactStore, max_age_s: float | None) -> list[Path]:
    """Folders to delete: unreferenced versions and interrupted builds."""
    keep = store.reachable(max_age_s)
    doomed = [folder for stage, key, folder in store.artifact_folders()
              if (".tmp-" in key and not store.building(stage, key.split(".tmp-", 1)[0]))
              or (".tmp-" not in key and (stage, key) not in keep)]
    trash = store.root / ".trash"
    return doomed + ([trash] if trash.is_dir() else [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stages.clean", description=__doc__.split("\n")[0])
    parser.add_argument("--root", default="artifacts", help="artifact store root (default: artifacts)")
    parser.add_argument("--max-age-days", type=float, default=None,
                        help="also forget configurations whose latest run is older than this")
    parser.add_argument("--dry-run", action="store_true", help="list what would be removed")
    args = parser.parse_args(argv)
    store = ArtifactStore(args.root)
    if not store.root.is_dir():
        print(f"error: --root {args.root}: no such artifact store", file=sys.stderr)
        return 2
    max_age_s = None if args.max_age_days is None else args.max_age_days * SECONDS_PER_DAY
    with store.exclusive() as alone:
        if not alone:
            print(f"error: --root {args.root}: the artifact store is in use by a running pipeline "
                  "(expected no run; clean when it ends)", file=sys.stderr)
            return 2
        doomed = unreachable(store, max_age_s)
        for folder in doomed:
            print(("would remove " if args.dry_run else "removed ") + str(folder))
            if not args.dry_run:
                shutil.rmtree(folder, ignore_errors=True)
        if not args.dry_run and max_age_s is not None:
            store.forget_refs(max_age_s)
    print(f"{len(doomed)} folder(s) {'to remove' if args.dry_run else 'removed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
