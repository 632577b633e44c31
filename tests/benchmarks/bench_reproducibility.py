"""Cross-machine reproducibility check: where does this machine's pipeline first differ from the
reference machine's, byte for byte?

Runs ``run.py`` (by default the README's main command: the built-in default object, seed 0; or the
run.py overrides given after ``--``) into a fresh artifacts root and hashes every stage's output
files, then compares each hash with the reference recorded for the same overrides on another
machine (``reproducibility_reference.json`` beside this script: per set of overrides, that
machine's ``platform`` record, package versions and hashes). The candidates' optimisation is
chaotic in its floating point (README, "Reproducibility across machines"), so the first stage that
differs says where the machine enters: perceive, asset or forcemap (numpy, embree, trimesh),
candidates (torch's kernels, MuJoCo), select or grip (MuJoCo).

    python tests/benchmarks/bench_reproducibility.py [--root DIR] [--write] [--against NAME] [-- run.py overrides]

``--write`` records this machine's hashes as the reference for these overrides (the others are
kept); ``--against default`` compares a run with overrides with the plain run's reference. Files
that are not byte-stable across reruns on one machine (pictures, MCAP logs, manifests and
result.json, which hold timings) are not compared. Prints one line per file, then the
verdict; exits 0 either way (a difference is a measurement, not a failure).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from _pipeline import print_machine, run_record  # noqa: E402

REFERENCE = Path(__file__).with_name("reproducibility_reference.json")
#: Files written with timings, timestamps or rendered pixels: not byte-stable on one machine.
UNSTABLE_SUFFIXES = (".png", ".mcap")
UNSTABLE_NAMES = ("manifest.json", "result.json")


def stage_hashes(stages: list[dict]) -> dict[str, str]:
    """{"<stage>/<file>": sha256 hex} of every compared file of every stage, in pipeline order."""
    hashes = {}
    for stage in stages:
        for path in sorted(Path(stage["dir"]).iterdir()):
            if path.is_file() and path.name not in UNSTABLE_NAMES and not path.name.endswith(UNSTABLE_SUFFIXES):
                hashes[f"{stage['name']}/{path.name}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return hashes


def machine_record(stages: list[dict]) -> dict:
    """The candidates stage's platform (with torch's kernel level) and package versions, from its
    manifest: what a difference would be traced to."""
    stage = next(s for s in stages if s["name"] == "candidates")
    manifest = json.loads((Path(stage["dir"]) / "manifest.json").read_text())
    return {"platform": manifest["platform"], "versions": manifest["versions"]}


def compare(hashes: dict[str, str], reference: dict[str, str]) -> tuple[list[tuple[str, str]], str | None]:
    """Per file (name, "same" | "DIFFERENT" | "new" | "missing"), and the stage of the first
    difference in pipeline order (None where every shared file is the same)."""
    rows, first = [], None
    for name in list(reference) + [n for n in hashes if n not in reference]:   # the reference's pipeline order
        if name not in reference:
            verdict = "new"
        elif name not in hashes:
            verdict = "missing"
        else:
            verdict = "same" if hashes[name] == reference[name] else "DIFFERENT"
        if verdict in ("DIFFERENT", "missing") and first is None:
            first = name.split("/")[0]
        rows.append((name, verdict))
    return rows, first


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", help="artifacts root (default: a fresh temporary folder)")
    ap.add_argument("--write", action="store_true", help="record this machine's hashes as the reference")
    ap.add_argument("--against", help="compare with the reference recorded for these overrides instead "
                    "(e.g. 'default': does an override that should not matter leave every byte alone?)")
    ap.add_argument("overrides", nargs="*", help="run.py overrides (default: none, the README's main command)")
    args = ap.parse_args()
    print_machine()
    run_name = " ".join(args.overrides) or "default"
    compared = args.against or run_name
    references = json.loads(REFERENCE.read_text()) if REFERENCE.exists() else {}
    if not args.write and compared not in references:
        print(f"no reference for '{compared}' (recorded: {', '.join(sorted(references)) or 'none'}); --write records one")
        return
    with tempfile.TemporaryDirectory() as tmp:
        stages = run_record(*args.overrides, f"artifacts.root={args.root or tmp}")["stages"]
        hashes, record = stage_hashes(stages), machine_record(stages)
    if args.write:
        references[run_name] = record | {"files": hashes}   # files in pipeline order: not sorted
        REFERENCE.write_text(json.dumps(references, indent=2) + "\n")
        print(f"wrote {len(hashes)} hashes for '{run_name}' to {REFERENCE.relative_to(REPO)}")
        return
    reference = references[compared]
    print(f"reference machine ('{compared}'): {reference['platform']}")
    for package in sorted(set(record["versions"]) | set(reference["versions"])):
        here, there = record["versions"].get(package), reference["versions"].get(package)
        if here != there:
            print(f"  package {package}: {here} here, {there} on the reference machine")
    rows, first = compare(hashes, reference["files"])
    for name, verdict in rows:
        print(f"  {name:34s} {hashes.get(name, '-')[:16]:16s} {verdict}")
    same = sum(v == "same" for _, v in rows)
    print(f"{same} of {len(rows)} files byte-identical; "
          + (f"the first stage that differs: {first}" if first else "no stage differs"))


if __name__ == "__main__":
    main()
