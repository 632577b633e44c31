"""Benchmark: does U's stability criterion predict what the grip stage holds?

For each (object, candidates.seed) the pipeline is run up to select (cached artifacts are reused),
then every validated candidate is executed by the grip stage's own episode (grip.prepare_episode,
grip.simulate, grip.summarize) under the force-map-blind nominal controller, the controller of
Table II. Prints per run:

* how many grasps the grip could approach and how many it held (and their violations), and per
  zone of the grasp (select's: its weakest contact's) how many it held and how many succeeded
  (held with 0 violations): whether any grasp of a strong zone can meet Table II under nominal;
  and where the touching fingers of the held ones ended: against at least half the grasp's planned
  F*_min (kept), against less (slid onto a weaker surface), or off the object;
* the correlation of "held" with each epsilon of rankings.csv: the planned contacts' of the fingers
  the grip presses (epsilon_planned) and the validation's squeeze contacts' (epsilon_squeeze);
* for each choice of ``select.utility.stability.contacts`` (executed, planned, squeeze): U
  recomputed from rankings.csv's sigmas with that epsilon, select's own ``decide`` on it with the
  grip's feasibility as the approach check, how much of the top M held, and whether the baseline
  and ours held (and with how many force-bound violations: Table II wants none for ours). For the configured choice the script first reproduces select's epsilon, U,
  baseline, ours and pool from rankings.csv, and stops if it cannot.

On the cups every grasp is a fingertip grasp, so there executed = planned; on the goblet every
one is enveloping, so there executed = squeeze.

    python tests/benchmarks/bench_stability_vs_grip.py [--objects paper_cup,plastic_cup]
        [--seeds 0,1,2] [--top-m 5] [--override KEY=VALUE ...] [--csv PATH]

``--override`` passes run.py overrides to every run (a what-if: ``material.friction_static=0.35``,
``object.rim_bead_diameter_m=0.003``); the cached artifacts of the plain runs stay as they are.
``--csv PATH`` also writes one row per validated grasp of every run (object, seed, index, zone,
f_min_n, rank_U, epsilon, feasible, held, violations, success), for questions the summary does not
answer (which rim claws hold, by F*_min or by rank).

Roughly 2-3 s of simulation per validated grasp on 2 cores (about a minute per run).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)

import numpy as np  # noqa: E402
from _pipeline import print_machine, run_record  # noqa: E402


#: rankings.csv columns and grip outcomes written per validated grasp by ``--csv``.
PER_GRASP_COLUMNS = ("index", "zone", "f_min_n", "rank_U", "epsilon", "feasible", "held", "violations",
                     "success")


def run_until_select(obj: str, seed: int, overrides: list[str]) -> dict:
    """The run record of run.py object=obj candidates.seed=seed until=select (plus overrides)."""
    return run_record(f"object={obj}", f"candidates.seed={seed}", "until=select", *overrides)


def grip_outcomes(record: dict, cfg) -> dict[int, dict]:
    """{candidate index: {"feasible", "held", "violations", "success"}} of every validated candidate
    under the nominal controller (the grip stage's episode, its files not written; the run's force
    map read once)."""
    from stages import grip as G
    from stages import select as S
    from stages.errors import UserError
    from stages.workflow import Context

    dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
    physics = json.loads((dirs["asset"] / "physics.json").read_text())
    cand = S.load_candidates(dirs["candidates"] / "candidates.npz")
    lam = G.check_config(cfg.grip, cfg.task)
    forcemap = G.ForceMap.from_usda(dirs["forcemap"] / "forcemap.usda")
    out = {}
    with tempfile.TemporaryDirectory() as scratch:
        ctx = Context(stage=G.STAGE, cfg=cfg, out=Path(scratch), user_paths={},
                      upstream={k: dirs[k] for k in ("perceive", "asset", "forcemap", "candidates", "select")})
        for i in np.flatnonzero(cand["passed"]):
            out[int(i)] = grip_one(ctx, G, UserError, cand, int(i), physics, lam, cfg, forcemap)
    return out


def grip_one(ctx, G, UserError, cand, i: int, physics: dict, lam: float, cfg, forcemap) -> dict:
    """One candidate through the grip stage's episode; infeasible where the stage would refuse it
    (no approach, or ``UserError``, which select's approach check also counts as blocked)."""
    # the pick's grasp only: its planned contacts come from candidates.npz by its index
    pick = {"index": i, "t_m": cand["t_m"][i].tolist(), "r6d": cand["r6d"][i].tolist(),
            "theta_rad": cand["theta_rad"][i].tolist(), "tip_pos_m": cand["tip_pos_m"][i].tolist()}
    try:
        episode = G.prepare_episode(ctx, {"ok": True, "ours": pick, "baseline": pick}, physics, lam, forcemap)
    except UserError:
        return {"feasible": False, "held": False, "violations": None, "success": False}
    if isinstance(episode, str):                          # the grip could not run it (no approach)
        return {"feasible": False, "held": False, "violations": None, "success": False}
    trace = G.simulate(episode.model, episode.data, episode.index, episode.grasp, episode.approach,
                       episode.targets, episode.forcemap, cfg.grip)
    summary = G.summarize(trace, cfg.grip)
    return {"feasible": True, "held": bool(summary["held"]), "violations": int(summary["violations"]),
            "success": bool(summary["success"]), "end_bound_n": end_bounds(trace, summary)}


def end_bounds(trace, summary) -> list[float]:
    """The admissible force (N) each finger that touched the object pressed against at the end of
    the hold (nan: it had lost contact); the fingers that never touched are left out."""
    last = np.asarray(trace.bound_n[-1], float)
    in_contact = np.asarray(trace.in_contact[-1], bool)
    return [float(last[k]) if in_contact[k] else float("nan")
            for k in np.flatnonzero(np.asarray(summary["finger_touched"], bool))]


def where_fingers_ended(group) -> str:
    """Over a zone's held grasps: how many touching fingers ended against at least half the grasp's
    planned F*_min (still on its zone), how many against less (slid onto a weaker surface: a rim
    claw's pad in the notch between bead and wall), how many off the object."""
    kept = slid = lost = 0
    for f_min, bounds in zip(group["f_min_n"], group["end_bound_n"]):
        b = np.asarray(bounds, float)
        kept += int((b >= 0.5 * f_min).sum())
        slid += int((b < 0.5 * f_min).sum())
        lost += int(np.isnan(b).sum())
    return f"fingers at the end kept {kept}, slid {slid}, off {lost}"


def utility_with(rows, eps: np.ndarray, cfg) -> np.ndarray:
    """(K,) U of rankings.csv rows with the stability sigma of eps (conf select.utility.stability)."""
    from stages import select as S

    st = cfg.select.utility.stability
    sigma = {"stability": S.logistic((eps - float(st.offset)) / float(st.scale)),
             "reachability": rows["sigma_reachability"].to_numpy(float),
             "collision": rows["sigma_collision"].to_numpy(float),
             "functional": rows["sigma_functional"].to_numpy(float)}
    return S.grace_utility({"sigma": sigma, "levels": S.UTILITY_LEVELS})


def check_against_select(obj, seed, rows, enveloping, cfg, top_m, passed, has_contacts, delicate_ok) -> None:
    """Stop unless this script reproduces select's own epsilon, U and picks from rankings.csv (its
    configured stability choice, its approach check's discards)."""
    from stages import select as S

    sel = cfg.select
    eps = S.stability_epsilon(str(sel.utility.stability.contacts), rows["epsilon_planned"].to_numpy(float),
                              rows["epsilon_squeeze"].to_numpy(float), enveloping)
    u = utility_with(rows, eps, cfg)
    reasons = rows["discard_reason"].fillna("")
    refused = reasons.str.startswith("no approach") | reasons.str.startswith("grip cannot run it")
    table = S.decide(passed, has_contacts, rows["p_functional"].to_numpy(float), float(sel.functional.tau),
                     delicate_ok, u, rows["S_F"].fillna(-np.inf).to_numpy(float), top_m,
                     lambda i: reasons[i] if refused[i] else None)
    flag = lambda column: set(np.flatnonzero(rows[column].astype(str).str.lower() == "true"))
    same = (np.allclose(eps, rows["epsilon"].to_numpy(float), rtol=1e-4, atol=1e-9, equal_nan=True)
            and np.allclose(u, rows["U"].to_numpy(float), rtol=1e-4)
            and {table["baseline"]} - {None} == flag("baseline") and {table["ours"]} - {None} == flag("ours")
            and set(table["pool"]) == flag("in_pool"))
    if not same:
        raise SystemExit(f"{obj} seed {seed}: epsilon, U or the picks recomputed from rankings.csv differ from select's")


def compare_choices(obj: str, seed: int, rows, enveloping: np.ndarray, cfg, top_m: int) -> list[dict]:
    """Print one run's line and, per stability choice, the pool and picks select.decide forms
    with U recomputed from that epsilon (the grip's feasibility as the approach check). Returns
    the pooled records."""
    from stages import select as S

    sel = cfg.select
    passed = rows["passed"].astype(bool).to_numpy()
    has_contacts = (rows["n_contacts"] >= int(sel.contacts.min_count)).to_numpy()
    delicate_ok = ~rows["discard_reason"].fillna("").str.startswith("interaction mode").to_numpy()
    feasible, held = rows["feasible"].to_numpy(bool), rows["held"].to_numpy(bool)
    violations = rows["violations"].to_numpy(int)
    functional = (rows["p_functional"] >= float(sel.functional.tau)).to_numpy()
    eligible = passed & has_contacts & functional & feasible
    if not eligible.any():
        print(f"{obj:12s} seed {seed}: no eligible grasp")
        return []
    check_against_select(obj, seed, rows, enveloping, cfg, top_m, passed, has_contacts, delicate_ok)
    run = rows[eligible]
    ok = run["held"].astype(float)
    corr = {k: float(np.corrcoef(run[k], ok)[0, 1]) if ok.std() > 0 and run[k].std() > 0 else float("nan")
            for k in ("epsilon_planned", "epsilon_squeeze")}
    print(f"{obj:12s} seed {seed}: approachable {int(eligible.sum()):2d}, held {int(ok.sum()):2d} ({ok.mean():.0%}), "
          f"with violations {int((run['violations'] > 0).sum())}; corr(held, eps planned) "
          f"{corr['epsilon_planned']:+.2f}, (held, eps squeeze) {corr['epsilon_squeeze']:+.2f}")
    print("    by zone (approachable: held, success = held with 0 violations; of the held ones' fingers, "
          "kept = ended on >= half the planned F*_min): " + "; ".join(
              f"{zone} {len(group)}: held {int(group['held'].sum())}, success {int(group['success'].sum())}, "
              f"{where_fingers_ended(group[group['held']])}"
              for zone, group in run.groupby("zone")))
    out = [{"choice": "corr_planned", "top_held": corr["epsilon_planned"]},
           {"choice": "corr_squeeze", "top_held": corr["epsilon_squeeze"]}]
    blocked = lambda i: None if feasible[i] else "no approach"
    for choice in S.STABILITY_CONTACTS:
        eps = S.stability_epsilon(choice, rows["epsilon_planned"].to_numpy(float),
                                  rows["epsilon_squeeze"].to_numpy(float), enveloping)
        table = S.decide(passed, has_contacts, rows["p_functional"].to_numpy(float), float(sel.functional.tau),
                         delicate_ok, utility_with(rows, eps, cfg), rows["S_F"].fillna(-np.inf).to_numpy(float),
                         top_m, blocked)
        pool, base, ours = table["pool"], table["baseline"], table["ours"]
        share = float(held[pool].mean()) if pool else float("nan")
        describe = lambda i: ("none" if i is None else
                              f"#{int(rows['index'][i])} {rows['zone'][i]} held {bool(held[i])} violations {violations[i]}")
        print(f"    {choice:8s} top {top_m} held {share:.0%}; baseline {describe(base)}; ours {describe(ours)}")
        out.append({"choice": choice, "top_held": share,
                    "baseline_held": None if base is None else bool(held[base]),
                    "ours_held": None if ours is None else bool(held[ours]),
                    "ours_no_violation": None if ours is None else bool(violations[ours] == 0),
                    "ours_rim_or_stem": None if ours is None else rows["zone"][ours] in ("rim", "stem")})
    return out


def main() -> None:
    import pandas as pd
    from hydra import compose, initialize_config_dir
    from omegaconf import open_dict

    from stages import select as S

    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default="paper_cup,plastic_cup")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--top-m", type=int, default=5)
    ap.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                    help="a run.py override for every run (repeatable)")
    ap.add_argument("--csv", type=Path, default=None, help="write every validated grasp's outcome here")
    args = ap.parse_args()
    print_machine()
    pooled, per_grasp = [], []
    for obj in args.objects.split(","):
        for seed in [int(s) for s in args.seeds.split(",")]:
            record = run_until_select(obj, seed, args.override)
            with initialize_config_dir(str(REPO / "conf"), version_base=None):
                cfg = compose("config", overrides=[f"object={obj}", f"candidates.seed={seed}",
                                                   "grip.grasp=ours", "grip.condition=nominal",
                                                   *args.override])
            with open_dict(cfg):
                cfg.task = record["task"]
            dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
            rows = pd.read_csv(dirs["select"] / "rankings.csv")
            outcome = grip_outcomes(record, cfg)
            cand = S.load_candidates(dirs["candidates"] / "candidates.npz")
            rows["feasible"] = [outcome.get(int(i), {}).get("feasible", False) for i in rows["index"]]
            rows["held"] = [outcome.get(int(i), {}).get("held", False) for i in rows["index"]]
            rows["violations"] = [outcome.get(int(i), {}).get("violations") or 0 for i in rows["index"]]
            rows["success"] = [outcome.get(int(i), {}).get("success", False) for i in rows["index"]]
            rows["end_bound_n"] = [outcome.get(int(i), {}).get("end_bound_n", []) for i in rows["index"]]
            per_grasp.append(rows.loc[rows["passed"], list(PER_GRASP_COLUMNS)].assign(object=obj, seed=seed))
            pooled += compare_choices(obj, seed, rows, S.enveloping_grasps(cand)[rows["index"].to_numpy()],
                                      cfg, args.top_m)
    if args.csv is not None and per_grasp:
        columns = ["object", "seed", *PER_GRASP_COLUMNS]
        pd.concat(per_grasp)[columns].to_csv(args.csv, index=False)
        print(f"per-grasp outcomes: {args.csv}")
    if not pooled:
        print("no run had an eligible grasp")
        return
    table = pd.DataFrame(pooled)
    print("\nover runs (corr_*: the correlation of held with that epsilon in place of the share):")
    print(table.groupby("choice").agg(runs=("top_held", "size"), top_m_held_median=("top_held", "median"),
                                      top_m_held_mean=("top_held", "mean"),
                                      baseline_held=("baseline_held", "mean"), ours_held=("ours_held", "mean"),
                                      ours_no_violation=("ours_no_violation", "mean"),
                                      ours_rim_or_stem=("ours_rim_or_stem", "mean")).to_string())


if __name__ == "__main__":
    main()
