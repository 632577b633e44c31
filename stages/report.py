"""Sweep reports: the summary table of a sweep, the paper's four tables, the report notebooks.

Reads   every ``run.json`` under a sweep folder (DESIGN §3) and, through each record's
        ``stages[].dir``, the artifacts the notebooks plot (forcemap.npz, zones.json,
        selection.json, grip.json, grip.mcap)
Writes  ``<sweep>/summary.csv`` and ``<sweep>/summary.parquet`` (one row per run.json);
        ``<sweep>/report/NN_*.ipynb`` (executed) and ``NN_*.html``; ``view.html`` beside each
        run.json (stages/viewer.py)
Config  none: a report reads run records, it computes nothing that a stage should

Commands::

    python -m stages.report sweep [--out DIR] [--launcher basic|joblib|submitit_local] [OVERRIDE ...]
        # the report sweep (SWEEP_PARTS: 19 jobs), its summary, the viewer pages and the notebooks
    python -m stages.report summary SWEEP_DIR     # summary.csv + summary.parquet
    python -m stages.report render SWEEP_DIR      # the notebooks, executed, to HTML
    python -m stages.report tables SWEEP_DIR      # the four tables beside the paper's, with notes

The tables compare with the paper's numbers (PAPER_*) and say, per difference, what causes it;
they are targets for the shape of the results, never something tuned towards (DEVELOPERS.md).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

from .multirun import RUN_RECORD
from .store import write_atomically

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO / "notebooks"
SUMMARY_CSV = "summary.csv"
SUMMARY_PARQUET = "summary.parquet"
REPORT_DIR = "report"
DEFAULT_SWEEP_DIR = Path("multirun") / "report"
NOTEBOOK_TIMEOUT_S = 600     # per notebook cell (papermill); the notebooks only read artifacts
KERNEL = "python3"           # ipykernel's kernel, installed into the venv by `pip install`
CLOSE_REL = 0.10             # a value within 10% of the paper's counts as matching it
FINGERS = 5                  # the Shadow Hand's fingertips: violations are out of 5
TRACK_REL = 0.15             # Table IV: a margin further than this from 1/lambda is noted as untracked

OBJECTS = ("paper_cup", "plastic_cup", "glass_goblet")
MODES = ("gently", "default", "firmly")
# The report sweep: one Hydra multirun per part, each into <out>/<part>; the stage cache makes
# every part after the first reuse perceive..candidates (and select where λ repeats).
SWEEP_PARTS: dict[str, list[str]] = {
    # Tables I and IV and the "ours" rows of Table III: 3 objects × 3 modes, adaptive grip
    "modes": [f"object={','.join(OBJECTS)}", f"mode={','.join(MODES)}"],
    # Table II: both picks under the same force-map-blind controller (issue 6)
    "execution": [f"object={','.join(OBJECTS)}", "grip.grasp=baseline,ours",
                  "grip.condition=nominal"],
    # Table III: the plastic cup under / over stiffness (ours as in the paper; baseline too)
    "conditions": ["object=plastic_cup", "grip.grasp=ours,baseline", "grip.condition=under,over"],
}
LAUNCHERS: dict[str, list[str]] = {
    "basic": [],
    "joblib": ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
    "submitit_local": ["hydra/launcher=submitit_local"],
}

# -- the paper's numbers (../shared/paper/graspsense.tex) --------------------------------------
#: Table I: admissible lateral force per zone [N].
PAPER_TABLE_I: dict[str, dict[str, float]] = {
    "paper_cup": {"rim": 41.2, "wall": 4.8, "base": 88.8},
    "plastic_cup": {"rim": 3.7, "wall": 0.3, "base": 8.0},
    "glass_goblet": {"bowl": 69.0, "stem": 565.0, "foot": 989.0},  # the paper's "base" column
}
#: Table II: (object, method) -> zone, F*_min [N], margin, violations (of 5).
PAPER_TABLE_II: dict[tuple[str, str], dict] = {
    ("paper_cup", "baseline"): {"zone": "wall", "f_min_n": 4.8, "margin": 1.4, "violations": 1},
    ("paper_cup", "ours"): {"zone": "rim", "f_min_n": 41.2, "margin": 7.8, "violations": 0},
    ("plastic_cup", "baseline"): {"zone": "wall", "f_min_n": 0.3, "margin": 1.2, "violations": 2},
    ("plastic_cup", "ours"): {"zone": "rim", "f_min_n": 3.7, "margin": 5.9, "violations": 0},
    ("glass_goblet", "baseline"): {"zone": "bowl", "f_min_n": 69.0, "margin": 2.1, "violations": 1},
    ("glass_goblet", "ours"): {"zone": "stem", "f_min_n": 565.0, "margin": 12.4, "violations": 0},
}
#: Table III (plastic cup, the force-map-selected grasp): condition -> f_max [N], margin, violations, success.
PAPER_TABLE_III: dict[str, dict] = {
    "under": {"f_max_n": 0.08, "margin": None, "violations": 0, "success": False},
    "over": {"f_max_n": 0.74, "margin": 0.41, "violations": 4, "success": False},
    "adaptive": {"f_max_n": 0.21, "margin": 1.43, "violations": 0, "success": True},
}
PAPER_TABLE_III_OBJECT = "plastic_cup"
PAPER_TABLE_III_LAMBDA = 0.7
#: Table IV (plastic cup, adaptive): mode -> λ, f_max [N], margin, success.
PAPER_TABLE_IV: dict[str, dict] = {
    "gently": {"lambda": 0.3, "f_max_n": 0.09, "margin": 3.33, "success": True},
    "default": {"lambda": 0.7, "f_max_n": 0.21, "margin": 1.43, "success": True},
    "firmly": {"lambda": 1.0, "f_max_n": 0.29, "margin": 1.03, "success": True},
}


# -- 1. the summary table ----------------------------------------------------------------------
def find_run_records(sweep_dir: Path) -> list[Path]:
    """Every run.json under ``sweep_dir``, in natural order of their folders (2 before 10)."""
    sweep_dir = Path(sweep_dir)
    paths = [p for p in sweep_dir.rglob(RUN_RECORD) if REPORT_DIR not in p.relative_to(sweep_dir).parts]
    return sorted(paths, key=lambda p: _natural_key(p.parent.relative_to(sweep_dir)))


def _natural_key(rel: Path) -> tuple:
    return tuple((0, int(part), "") if part.isdigit() else (1, 0, part) for part in rel.parts)


def flatten(value, prefix: str = "") -> dict:
    """Nested dicts as one level of dotted keys; lists become JSON text (one cell each)."""
    flat: dict = {}
    if isinstance(value, dict):
        for key, item in value.items():
            flat.update(flatten(item, f"{prefix}{key}."))
    elif isinstance(value, (list, tuple)):
        flat[prefix[:-1]] = json.dumps(value)
    else:
        flat[prefix[:-1]] = value
    return flat


def summary_row(record: dict, job: str, run_dir: Path) -> dict:
    """One row of the summary: the job, its task, each stage's status and folder, its results.

    Columns: ``job`` (folder relative to the sweep), ``run_dir``, ``overrides``, ``error``, the task
    (``object``, ``action``, ``mode``, ``lambda``, ``command``, ``parser``), ``computed`` /
    ``reused`` (stage counts), ``status.<stage>``, ``seconds.<stage>``, ``dir.<stage>``,
    ``seconds``, every scalar of ``result`` as ``<stage>.<key>...`` (lists as JSON text), and
    ``grip.f_max_n`` = the largest per-finger peak force (N).
    """
    task = record.get("task") or {}
    stages = record.get("stages") or []
    error = record.get("error")
    row = {"job": job, "run_dir": str(run_dir), "overrides": " ".join(record.get("overrides") or []),
           "error": None if not error else error.get("message"),
           **{k: task.get(k) for k in ("object", "action", "mode", "lambda", "command", "parser")},
           "computed": sum(s.get("status") == "computed" for s in stages),
           "reused": sum(s.get("status") == "reused" for s in stages),
           "seconds": record.get("seconds")}
    for s in stages:
        row[f"status.{s['name']}"] = s.get("status")
        row[f"seconds.{s['name']}"] = s.get("seconds")
        row[f"dir.{s['name']}"] = s.get("dir")
    row.update(flatten(record.get("result") or {}))
    peaks = (record.get("result") or {}).get("grip", {}).get("finger_peak_force_n")
    peaks = [float(p) for p in peaks or [] if p is not None]
    if peaks:
        row["grip.f_max_n"] = max(peaks)
    return row


def sweep_summary(sweep_dir: Path):
    """The summary DataFrame of a sweep folder: one row per run.json (unreadable ones skipped)."""
    import pandas as pd

    sweep_dir = Path(sweep_dir)
    rows = []
    for path in find_run_records(sweep_dir):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        rows.append(summary_row(record, path.parent.relative_to(sweep_dir).as_posix(), path.parent))
    return pd.DataFrame(rows)


def write_summary(sweep_dir: Path) -> tuple[Path, Path]:
    """Write summary.csv and summary.parquet into the sweep folder; return their paths."""
    sweep_dir = Path(sweep_dir)
    table = sweep_summary(sweep_dir)
    csv_path, parquet_path = sweep_dir / SUMMARY_CSV, sweep_dir / SUMMARY_PARQUET
    write_atomically(csv_path, lambda tmp: table.to_csv(tmp, index=False))
    write_atomically(parquet_path, lambda tmp: _arrow_safe(table).to_parquet(tmp, index=False))
    return csv_path, parquet_path


def _arrow_safe(table):
    """Columns mixing kinds (text and numbers) become text, so that parquet can type them."""
    table = table.copy()
    for column in table.columns[table.dtypes == object]:
        kinds = {type(v) for v in table[column] if v is not None and not _is_nan(v)}
        if len(kinds) > 1 and not kinds <= {int, float, bool}:
            table[column] = [None if v is None or _is_nan(v) else str(v) for v in table[column]]
    return table


def _is_nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)


# -- 2. reading artifacts of a row ---------------------------------------------------------------
def artifact(row, stage: str, name: str) -> Path | None:
    """Path of file ``name`` of ``stage``'s artifact used by a summary row, or None."""
    folder = row.get(f"dir.{stage}") if hasattr(row, "get") else None
    if not isinstance(folder, str) or not folder:
        return None
    path = Path(folder) / name
    return path if path.is_file() else None


def read_json(row, stage: str, name: str) -> dict | None:
    path = artifact(row, stage, name)
    return None if path is None else json.loads(path.read_text())


def _value(row, column):
    value = row.get(column) if hasattr(row, "get") else None
    return None if value is None or _is_nan(value) else value


def _prefixed(row, prefix: str) -> dict:
    """{suffix: value} of a summary row's flattened columns ``prefix.<suffix>`` (NaN dropped),
    e.g. ``candidates.validated_by_zone`` -> {"rim": 3, "wall": 21}."""
    keys = row.keys() if hasattr(row, "keys") else []
    out = {}
    for key in keys:
        if str(key).startswith(prefix + "."):
            value = _value(row, key)
            if value is not None:
                out[str(key)[len(prefix) + 1:]] = int(value) if float(value).is_integer() else value
    return out


def ok_rows(table):
    """Rows of jobs that did not fail."""
    if table.empty:
        return table
    return table[table["error"].isna()] if "error" in table else table


def one_per_object(table, needed_column: str) -> dict:
    """{object: the first row that has ``needed_column``}: e.g. one force map per object."""
    rows = {}
    for _, row in ok_rows(table).iterrows():
        if row.get("object") not in rows and _value(row, needed_column) is not None:
            rows[row["object"]] = row
    return rows


def grip_rows(table, *, grasp: str | None = None, condition: str | None = None,
              obj: str | None = None):
    """Rows whose grip result has this grasp, condition and object."""
    table = ok_rows(table)
    if table.empty or "grip.condition" not in table:
        return table.iloc[0:0]
    keep = table["grip.condition"].notna()
    if grasp is not None:
        keep &= table.get("grip.grasp") == grasp
    if condition is not None:
        keep &= table["grip.condition"] == condition
    if obj is not None:
        keep &= table["object"] == obj
    return table[keep]


def zone_thickness_mm(row, zone: str) -> float | None:
    """Median wall thickness (mm) of the force map's field T (measured, then smoothed and
    completed) over the cells of one zone: the cells its force in Table I aggregates."""
    import numpy as np

    from .forcemap import zone_layers
    from .zones import band_m

    npz, zones = artifact(row, "forcemap", "forcemap.npz"), read_json(row, "forcemap", "zones.json")
    if npz is None or not zones or zone not in zones.get("zones", {}):
        return None
    z = zones["zones"][zone]
    with np.load(npz) as data:
        height, thickness = data["height_m"], data["thickness_m"]
    cells = thickness[zone_layers(height, *band_m(z))]
    cells = cells[np.isfinite(cells) & (cells > 0)]
    return None if cells.size == 0 else float(np.median(cells) * 1e3)


# -- 3. the paper's tables beside ours ---------------------------------------------------------
def _ratio(ours, paper) -> float | None:
    if ours is None or paper in (None, 0) or _is_nan(ours):
        return None
    return float(ours) / float(paper)


def _close(ours, paper) -> bool:
    ratio = _ratio(ours, paper)
    return ratio is not None and abs(ratio - 1.0) <= CLOSE_REL


def fmt(value, digits: int = 3) -> str:
    """A table cell as text: 3 significant digits, yes/no, '–' for missing."""
    if value is None or _is_nan(value):
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def table_i(table):
    """Table I: admissible force per zone (median, min, max over the zone's cells) beside the paper's.

    Returns (DataFrame with one row per (object, zone), notes: list[str]).
    """
    import pandas as pd

    rows, notes = [], []
    for obj, row in one_per_object(table, "forcemap.f_max_n").items():
        paper = PAPER_TABLE_I.get(obj, {})
        weak = min(paper, key=paper.get) if paper else None
        for zone in paper or _zones_of(row):
            ours = _value(row, f"forcemap.zones.{zone}.force_n")
            rows.append({"object": obj, "zone": zone, "ours_n": ours,
                         "min_n": _value(row, f"forcemap.zones.{zone}.min_n"),
                         "max_n": _value(row, f"forcemap.zones.{zone}.max_n"),
                         "paper_n": paper.get(zone), "ratio": _ratio(ours, paper.get(zone)),
                         "thickness_mm": zone_thickness_mm(row, zone)})
        ours_rows = {r["zone"]: r for r in rows if r["object"] == obj}
        notes += _notes_table_i(obj, ours_rows, weak, _value(row, "forcemap.f_max_n"))
    return pd.DataFrame(rows), notes


def _zones_of(row) -> list[str]:
    return sorted({c.split(".")[2] for c in row.index if c.startswith("forcemap.zones.")
                   and c.endswith(".force_n") and _value(row, c) is not None})


def _notes_table_i(obj: str, rows: dict, weak: str | None, f_max_n: float | None) -> list[str]:
    notes = []
    weak_row = rows.get(weak) if weak else None
    for zone, r in rows.items():
        if r["paper_n"] is None or r["ours_n"] is None:
            if r["paper_n"] is not None:
                notes.append(f"{obj} {zone}: no value in our map (the zone has no map cells).")
            continue
        if _close(r["ours_n"], r["paper_n"]):
            continue
        t = f"{r['thickness_mm']:.3g} mm" if r["thickness_mm"] else "unmeasured"
        if zone == weak:
            notes.append(
                f"{obj} {zone}: {r['ours_n']:.3g} N vs the paper's {r['paper_n']:g} N "
                f"({r['ratio']:.2f}×) — ours is the plate-bending limit C·σ·t² of the measured "
                f"thickness ({t}) and the material's strength (conf/material), with no per-object "
                f"constant; the paper does not publish its C, σ or k_m, so the two calibrations differ.")
        else:
            ours_x = r["ours_n"] / weak_row["ours_n"] if weak_row and weak_row["ours_n"] else None
            paper_x = r["paper_n"] / PAPER_TABLE_I[obj][weak]
            ceiling = (f" — at the map's largest force F_max = {f_max_n:.4g} N (the ceiling "
                       f"forcemap.f_clamp_n where it equals it; the zone's thickness is {t}),"
                       if f_max_n and r["ours_n"] >= (1 - 1e-6) * f_max_n else
                       f" — a reinforced zone (measured thickness {t}): its force comes from the "
                       f"thickness there and the reinforcement bonus of conf/forcemap,")
            notes.append(
                f"{obj} {zone}: {r['ours_n']:.3g} N vs {r['paper_n']:g} N ({r['ratio']:.2f}×){ceiling} giving "
                f"{fmt(ours_x)}× the {weak} against the paper's {paper_x:.3g}×"
                + (" and inheriting the weak zone's calibration difference." if weak_row else "."))
    return notes


def table_ii(table):
    """Table II: baseline vs ours (zone, F*_min, margin, violations, success) under the nominal
    controller, beside the paper's. Returns (DataFrame, notes)."""
    import pandas as pd

    rows, notes = [], []
    for obj in OBJECTS:
        for method in ("baseline", "ours"):
            paper = PAPER_TABLE_II[(obj, method)]
            runs = grip_rows(table, grasp=method, condition="nominal", obj=obj)
            run = runs.iloc[0] if len(runs) else None
            pick = run if run is not None else _default_mode_row(table, obj)
            row = {"object": obj, "method": method,
                   "zone": None if pick is None else _value(pick, f"select.{method}.zone"),
                   "f_min_n": None if pick is None else _value(pick, f"select.{method}.f_min_n"),
                   "f_max_n": None if run is None else _value(run, "grip.f_max_n"),
                   "margin": None if run is None else _value(run, "grip.margin"),
                   "violations": None if run is None else _value(run, "grip.violations"),
                   "success": None if run is None else _value(run, "grip.success"),
                   "paper_zone": paper["zone"], "paper_f_min_n": paper["f_min_n"],
                   "paper_margin": paper["margin"], "paper_violations": paper["violations"]}
            rows.append(row)
            notes += _notes_table_ii(row, pick, run)
    return pd.DataFrame(rows), notes


def _default_mode_row(table, obj: str):
    """The first successful row of ``obj`` at mode=default (the paper's λ 0.7), or None."""
    rows = ok_rows(table)
    if rows.empty or "object" not in rows:
        return None
    rows = rows[(rows["object"] == obj) & (rows["mode"] == "default")]
    if "select.ok" in rows:
        rows = rows[rows["select.ok"].notna()]
    return rows.iloc[0] if len(rows) else None


def _ordinal(n) -> str:
    n = int(n)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _notes_table_ii(r: dict, pick, run) -> list[str]:
    name, notes = f"{r['object']} {r['method']}", []
    if pick is None:
        return [f"{name}: no run of this object in the sweep."]
    if r["zone"] is None:
        return [f"{name}: no pick — {_value(pick, 'select.error') or 'the select stage found none'}."]
    if r["zone"] != r["paper_zone"]:
        by_zone = _value(pick, "candidates.validated_by_zone") or _prefixed(pick, "candidates.validated_by_zone")
        why = ("U carries no force-map information, so the baseline lands wherever the "
               "highest-utility validated grasp is" if r["method"] == "baseline" else
               "S_F picks the strongest weakest contact among the top M by U")
        ranks = _prefixed(pick, "select.best_rank_by_zone")
        rank = ranks.get(r["paper_zone"])
        last = _value(pick, "select.counts.pool_last_rank")   # the pool's lowest rank by U
        among = (f", and S_F chooses among the top M down to the {_ordinal(last)}"
                 if r["method"] == "ours" and last else "")
        where = (f"the best-ranked grasp whose weakest contact is on the {r['paper_zone']} ranks "
                 f"{_ordinal(rank)} by U{among}"
                 if rank else f"no eligible grasp has its weakest contact on the {r['paper_zone']}")
        tip_rank = _prefixed(pick, "select.best_rank_by_fingertip_zone").get(r["paper_zone"])
        if tip_rank and (not rank or tip_rank < rank):
            where += (f"; by its fingertips alone (the issue's contacts) one ranks {_ordinal(tip_rank)}, "
                      f"but in the validation's squeeze another contact of it pressed a weaker zone "
                      f"(select.contacts.include_squeeze)")
        notes.append(f"{name}: zone {r['zone']} vs the paper's {r['paper_zone']} — {why}; "
                     f"our validated candidates by zone: {by_zone or 'unknown'}; {where}.")
    if r["f_min_n"] is not None and not _close(r["f_min_n"], r["paper_f_min_n"]):
        median = _value(pick, f"forcemap.zones.{r['zone']}.force_n")
        where = ("equals our zone median, so the difference is Table I's" if _close(r["f_min_n"], median)
                 else f"is read at one contact point, not the zone median ({fmt(median)} N)")
        notes.append(f"{name}: F*_min {r['f_min_n']:.3g} N vs {r['paper_f_min_n']:g} N — the force "
                     f"at the weakest contact on our force map; it {where}.")
    if run is None:
        notes.append(f"{name}: no grip.condition=nominal run of this pick in the sweep "
                     f"(the margin and violation columns need `grip.grasp={r['method']} "
                     f"grip.condition=nominal`).")
        return notes
    approach = (_grip_record(run) or {}).get("approach") or {}
    if approach.get("collision_free") is False:
        notes.append(f"{name}: the approach planner found no collision-free path "
                     f"({approach.get('tried')} tried; the best one starts "
                     f"{-1e3 * float(approach.get('min_distance_m') or 0.0):.1f} mm inside the object), so its "
                     "peak force is the contact impulse of a hand placed in the object.")
    if r["margin"] is not None and not _close(r["margin"], r["paper_margin"]):
        paper_f = r["paper_f_min_n"] / r["paper_margin"]
        notes.append(f"{name}: margin {r['margin']:.3g} vs {r['paper_margin']:g} — margin = "
                     f"F*_min / f_max; our nominal controller (one force-map-blind setpoint for "
                     f"every object) peaked at {fmt(r['f_max_n'])} N where the paper's implies "
                     f"{paper_f:.3g} N, and F*_min differs as above.")
    if r["violations"] is not None and int(r["violations"]) != r["paper_violations"]:
        record = _grip_record(run) or {}
        touched = [b for b, v in zip(record.get("finger_bound_n") or [], record.get("finger_violated") or [])
                   if v and b is not None]
        where = (f"; the violating fingers pressed where the map gives {fmt(min(touched))} N (a patch's "
                 f"effective F*), below the "
                 f"planned contacts' F*_min: in the episode a pad or phalanx touched the object off "
                 f"its planned contact" if touched and r["f_min_n"] is not None
                 and min(touched) < r["f_min_n"] else "")
        notes.append(f"{name}: {int(r['violations'])}/{FINGERS} violations vs {r['paper_violations']}/{FINGERS} — a "
                     f"violation is a finger whose window-averaged force exceeded its own bound; "
                     f"with f_max {fmt(r['f_max_n'])} N against F*_min {fmt(r['f_min_n'])} N that is "
                     + ("what the simulation gives" if r['f_max_n'] is not None else "unmeasured")
                     + f"{where}.")
    return notes


def _grip_record(run) -> dict | None:
    """The grip.json of a summary row (its ``dir.grip``), or None."""
    folder = _value(run, "dir.grip")
    path = Path(folder) / "grip.json" if isinstance(folder, str) else None
    return json.loads(path.read_text()) if path is not None and path.exists() else None


def table_iii(table):
    """Table III: the plastic cup under / over / adaptive (λ 0.7), for ours (the paper's setting)
    and, where run, the baseline grasp. Returns (DataFrame, notes)."""
    import pandas as pd

    rows, notes = [], []
    for grasp in ("ours", "baseline"):
        for condition, paper in PAPER_TABLE_III.items():
            runs = grip_rows(table, grasp=grasp, condition=condition, obj=PAPER_TABLE_III_OBJECT)
            if condition == "adaptive" and len(runs):
                runs = runs[(runs["grip.lambda"] - PAPER_TABLE_III_LAMBDA).abs() < 1e-9]
            if not len(runs):
                if grasp == "ours":
                    notes.append(f"{grasp} {condition}: not in the sweep.")
                continue
            run = runs.iloc[0]
            row = {"grasp": grasp, "condition": condition, "f_max_n": _value(run, "grip.f_max_n"),
                   "margin": _value(run, "grip.margin"),
                   "violations": _value(run, "grip.violations"),
                   "held": _value(run, "grip.held"), "success": _value(run, "grip.success"),
                   "f_hold_n": _value(run, "grip.f_hold_n"),
                   "paper_f_max_n": paper["f_max_n"], "paper_margin": paper["margin"],
                   "paper_violations": paper["violations"], "paper_success": paper["success"],
                   "dir.grip": _value(run, "dir.grip")}
            rows.append(row)
            notes += _notes_table_iii(row, run)
    return pd.DataFrame(rows), notes


def _notes_table_iii(r: dict, run) -> list[str]:
    name, notes = f"{r['grasp']} {r['condition']}", []
    f_star = _value(run, f"select.{r['grasp']}.f_min_n")
    if r["f_max_n"] is not None and not _close(r["f_max_n"], r["paper_f_max_n"]):
        notes.append(f"{name}: f_max {r['f_max_n']:.3g} N vs {r['paper_f_max_n']:g} N — the peak "
                     f"follows our K_base (conf/grip) and the contacts' F* (F*_min {fmt(f_star)} N "
                     f"here; the paper's caption uses F*_wall = 0.3 N although its grasp is the "
                     f"force-map-selected one).")
    if r["success"] is not None and bool(r["success"]) != r["paper_success"]:
        held, f_hold = r["held"], r["f_hold_n"]
        if held and not r["violations"] and r["paper_violations"]:
            why = (f"no finger crossed its bound: f_max {fmt(r['f_max_n'])} N stays under this "
                   f"grasp's F*_min {fmt(f_star)} N (the paper's row is bounded by the wall's 0.3 N)")
        elif held and not r["paper_success"] and not r["violations"]:
            why = (f"the object was held and no bound was crossed: friction carries the cup "
                   f"once each finger presses more than f_hold = {fmt(f_hold)} N, which "
                   f"f_max {fmt(r['f_max_n'])} N does (the paper's slip does not survive honest "
                   f"friction, DESIGN §6)")
        elif not held:
            why = (f"the object was not held: f_max {fmt(r['f_max_n'])} N against f_hold "
                   f"{fmt(f_hold)} N per finger")
        else:
            why = f"{int(r['violations'] or 0)} finger(s) exceeded their bound (F*_min {fmt(f_star)} N)"
        notes.append(f"{name}: success {fmt(bool(r['success']))} vs the paper's "
                     f"{fmt(r['paper_success'])} — {why}.")
    if r["violations"] is not None and int(r["violations"]) != r["paper_violations"]:
        notes.append(f"{name}: {int(r['violations'])}/{FINGERS} violations vs {r['paper_violations']}/{FINGERS} — "
                     f"f_max {fmt(r['f_max_n'])} N against this grasp's F*_min {fmt(f_star)} N.")
    if r["margin"] is not None and r["paper_margin"] is not None and \
            not _close(r["margin"], r["paper_margin"]):
        notes.append(f"{name}: margin {r['margin']:.3g} vs {r['paper_margin']:g} — F*_min / f_max "
                     f"with this grasp's own F* ({fmt(f_star)} N).")
    return notes


def table_iv(table):
    """Table IV: the adaptive controller at λ 0.3 / 0.7 / 1.0 on every object (the paper: the
    plastic cup), margin beside 1/λ. Returns (DataFrame, notes)."""
    import pandas as pd

    rows, notes = [], []
    for obj in OBJECTS:
        for mode, paper in PAPER_TABLE_IV.items():
            runs = grip_rows(table, grasp="ours", condition="adaptive", obj=obj)
            runs = runs[runs["mode"] == mode] if len(runs) else runs
            if not len(runs):
                continue
            run = runs.iloc[0]
            lam = _value(run, "lambda")
            row = {"object": obj, "mode": mode, "lambda": lam, "f_max_n": _value(run, "grip.f_max_n"),
                   "margin": _value(run, "grip.margin"), "one_over_lambda": 1.0 / lam if lam else None,
                   "success": _value(run, "grip.success"), "feasible": _value(run, "grip.feasible"),
                   "saturated": _value(run, "grip.saturated"),
                   "f_star_min_n": _value(run, "select.ours.f_min_fingertips_n")
                   or _value(run, "select.ours.f_min_n")}   # grip targets the fingertip contacts' F*
            if obj == PAPER_TABLE_III_OBJECT:
                row.update({"paper_f_max_n": paper["f_max_n"], "paper_margin": paper["margin"],
                            "paper_success": paper["success"]})
            rows.append(row)
            notes += _notes_table_iv(row, paper, run)
    return pd.DataFrame(rows), notes


def _notes_table_iv(r: dict, paper: dict, run=None) -> list[str]:
    name, notes = f"{r['object']} {r['mode']}", []
    if r.get("saturated"):
        notes.append(f"{name}: saturated — λ·F* ({fmt(r['f_star_min_n'])} N at the weakest contact) "
                     f"exceeds what a Shadow Hand fingertip can push, so the balanced targets are "
                     f"scaled down until the first finger reaches the hand's limit"
                     + _saturated_margin(r, run))
    elif r["margin"] is not None and r["one_over_lambda"] and \
            abs(r["margin"] * r["lambda"] - 1.0) > TRACK_REL:
        notes.append(f"{name}: margin {r['margin']:.3g} vs 1/λ = {r['one_over_lambda']:.3g} — the "
                     f"controller's target λ·F*_k was not tracked within {TRACK_REL:.0%} (contact dynamics).")
    error = _value(run, "grip.error") if run is not None else None
    if r["feasible"] is not None and not bool(r["feasible"]) and not error:
        notes.append(f"{name}: not feasible — λ·F* is below the force that holds the object.")
    if "paper_f_max_n" not in r:
        return notes
    if r["f_max_n"] is not None and not _close(r["f_max_n"], paper["f_max_n"]):
        notes.append(f"{name}: f_max {r['f_max_n']:.3g} N vs {paper['f_max_n']:g} N — ours targets λ·F* "
                     f"of the selected grasp's own contacts (F*_min {fmt(r['f_star_min_n'])} N); the "
                     f"paper's f_max = λ·0.3 N is the wall's bound although its grasp is on the rim.")
    if r["margin"] is not None and not _close(r["margin"], paper["margin"]):
        notes.append(f"{name}: margin {r['margin']:.3g} vs {paper['margin']:g}.")
    if r["success"] is not None and bool(r["success"]) != paper["success"]:
        why = (f"no grasp to execute: {error}" if error else
               "see grip.json (held, violations, feasible) of this run")
        notes.append(f"{name}: success {fmt(bool(r['success']))} vs the paper's yes — {why}.")
    return notes


def _saturated_margin(r: dict, run=None) -> str:
    """The end of a saturated row's note: its margin beside 1/λ, and where it is below, the
    weakest F* a finger pressed at its worst tick (grip.json's ``finger_bound_n``) if that is under
    the weakest planned contact's -- a pad that moved onto a weaker surface."""
    margin, one_over = r.get("margin"), r.get("one_over_lambda")
    if margin is None or not one_over or margin >= one_over:
        return f", and the margin ({fmt(margin)}) exceeds 1/λ."
    bounds = _value(run, "grip.finger_bound_n") if run is not None else None
    if isinstance(bounds, str):                      # a summary row keeps lists as JSON text
        bounds = json.loads(bounds)
    seen = [float(b) for b in (bounds if isinstance(bounds, (list, tuple)) else []) if b is not None
            and math.isfinite(float(b))]
    planned = r.get("f_star_min_n")
    if seen and planned is not None and min(seen) < float(planned):
        where = (f": at its worst tick a finger pressed a spot of F* {fmt(min(seen))} N, under the "
                 f"weakest planned contact's {fmt(planned)} N (its pad moved onto a weaker surface)")
    else:
        where = " (contact dynamics: a force peak over the balanced target)"
    return f"; yet the margin ({fmt(margin)}) is below 1/λ = {one_over:.3g}{where}."


def print_table(frame, notes: list[str], title: str) -> None:
    """Print a table and its notes (one sentence per difference from the paper)."""
    import pandas as pd

    print(title)
    with pd.option_context("display.max_columns", None, "display.width", 200,
                           "display.float_format", lambda v: f"{v:.3g}"):
        print(frame.drop(columns=[c for c in frame.columns if c.startswith("dir.")]).to_string(index=False)
              if len(frame) else "(no rows)")
    if notes:
        print("Differences from the paper:")
    elif len(frame):
        print(f"No difference from the paper beyond {CLOSE_REL:.0%}.")
    for note in notes:
        print(f"- {note}")
    print()


# -- 4. grip logs --------------------------------------------------------------------------------
def read_mcap_series(path: Path) -> dict[str, list[tuple[float, dict]]]:
    """Every JSON-encoded message of an MCAP file: {topic: [(time_s, message), ...]} in log time.

    Foxglove schemas written by foxglove-sdk are JSON-encoded; channels with another encoding are
    skipped (the force-vs-time plot needs only the force channel).
    """
    from mcap.reader import make_reader

    series: dict[str, list] = {}
    with open(path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=True):
            if channel.message_encoding != "json":
                continue
            series.setdefault(channel.topic, []).append(
                (message.log_time * 1e-9, json.loads(message.data)))
    return series


# -- 5. running the report sweep and rendering the notebooks -----------------------------------
def sweep_commands(out_dir: Path, launcher: str, overrides: list[str]) -> list[list[str]]:
    """The ``python run.py -m ...`` command of each SWEEP_PARTS entry, into ``out_dir/<part>``."""
    if launcher not in LAUNCHERS:
        from .errors import UserError

        raise UserError(f"--launcher={launcher}: unknown launcher (expected one of: "
                        f"{', '.join(LAUNCHERS)})")
    return [[sys.executable, str(REPO / "run.py"), "-m", *args, *LAUNCHERS[launcher], *overrides,
             f"hydra.sweep.dir={Path(out_dir).resolve() / part}"]
            for part, args in SWEEP_PARTS.items()]


def run_sweep(out_dir: Path, launcher: str = "basic", overrides: list[str] | None = None) -> int:
    """Run every part of the report sweep; the parts after a failing one still run. Returns the
    worst exit status."""
    status = 0
    for command in sweep_commands(out_dir, launcher, list(overrides or [])):
        print("$", " ".join(command[1:]), flush=True)
        status = max(status, subprocess.call(command, cwd=REPO))
    return status


def notebooks(names: list[str] | None = None) -> list[Path]:
    """The report notebooks (jupytext percent format), optionally only those whose name starts
    with one of ``names`` (e.g. ``["01", "03"]``)."""
    found = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.py"))
    return [p for p in found if not names or any(p.stem.startswith(n) for n in names)]


def render_notebook(source: Path, sweep_dir: Path, out_dir: Path) -> Path:
    """Convert one jupytext notebook to .ipynb, execute it with papermill against ``sweep_dir``
    (its ``SWEEP_DIR`` parameter) and export the executed notebook to HTML. Returns the HTML path.
    A failing cell raises papermill's PapermillExecutionError (the executed notebook is kept)."""
    import jupytext
    import nbformat
    import papermill
    from nbconvert import HTMLExporter

    out_dir.mkdir(parents=True, exist_ok=True)
    plain = out_dir / f"{source.stem}.source.ipynb"
    executed = out_dir / f"{source.stem}.ipynb"
    jupytext.write(jupytext.read(source), plain)
    try:
        papermill.execute_notebook(str(plain), str(executed), kernel_name=KERNEL,
                                   parameters={"SWEEP_DIR": str(Path(sweep_dir).resolve())},
                                   cwd=str(REPO), progress_bar=False,
                                   execution_timeout=NOTEBOOK_TIMEOUT_S)
    finally:
        plain.unlink(missing_ok=True)
    html, _ = HTMLExporter().from_notebook_node(nbformat.read(executed, as_version=4))
    target = out_dir / f"{source.stem}.html"
    target.write_text(html)
    return target


def render_all(sweep_dir: Path, names: list[str] | None = None) -> list[Path]:
    """Render every report notebook against a sweep into ``<sweep>/report/``."""
    out_dir = Path(sweep_dir) / REPORT_DIR
    return [render_notebook(nb, sweep_dir, out_dir) for nb in notebooks(names)]


def report(sweep_dir: Path, names: list[str] | None = None) -> list[Path]:
    """Summary, viewer pages and notebooks of a finished sweep."""
    from . import viewer

    csv_path, _ = write_summary(sweep_dir)
    print(f"summary: {csv_path}")
    pages = viewer.write_pages(sweep_dir)
    print(f"viewer: {len(pages)} pages (view.html beside each run.json)")
    html = render_all(sweep_dir, names)
    for path in html:
        print(f"notebook: {path}")
    return html


def print_tables(sweep_dir: Path) -> None:
    table = sweep_summary(sweep_dir)
    for builder, title in ((table_i, "Table I — admissible force per zone [N]"),
                           (table_ii, "Table II — grasp selection (nominal controller)"),
                           (table_iii, "Table III — grip conditions, plastic cup"),
                           (table_iv, "Table IV — interaction mode λ (adaptive)")):
        print_table(*builder(table), title)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stages.report", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("sweep", help="run the report sweep, then summary, viewer pages, notebooks")
    run.add_argument("--out", type=Path, default=DEFAULT_SWEEP_DIR, help="sweep folder")
    run.add_argument("--launcher", default="basic", help=f"one of {', '.join(LAUNCHERS)}")
    run.add_argument("overrides", nargs="*", help="extra Hydra overrides for every job")
    for name, text in (("summary", "write summary.csv/.parquet"), ("render", "render the notebooks"),
                       ("tables", "print the tables beside the paper's")):
        p = sub.add_parser(name, help=text)
        p.add_argument("sweep_dir", type=Path)
        if name == "render":
            p.add_argument("--notebooks", default="", help="comma-separated prefixes, e.g. 01,03")
    args = parser.parse_args(argv)
    from .errors import UserError

    try:
        if args.command == "sweep":
            status = run_sweep(args.out, args.launcher, args.overrides)
            report(args.out)
            return status
        if not args.sweep_dir.is_dir():
            raise UserError(f"sweep_dir={args.sweep_dir}: no such folder (expected a sweep folder "
                            "holding run.json files)")
        if args.command == "summary":
            print(write_summary(args.sweep_dir)[0])
        elif args.command == "render":
            for path in render_all(args.sweep_dir, [n for n in args.notebooks.split(",") if n]):
                print(path)
        else:
            print_tables(args.sweep_dir)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
