"""Benchmark: does U's stability criterion predict what the grip stage holds?

For each (object, candidates.seed) the pipeline is run up to select (cached artifacts are reused),
then every validated candidate is executed by the grip stage's own episode (grip.prepare_episode,
grip.simulate, grip.summarize) under the force-map-blind nominal controller, the controller of
Table II. Prints per run:

* how many grasps the grip could approach and how many it held (and their violations);
* the correlation of "held" with each epsilon of rankings.csv: the planned contacts'
  (epsilon_fingertips) and the validation's squeeze contacts' (epsilon_squeeze);
* for each choice of ``select.utility.stability.contacts`` (executed, planned, squeeze), U recomputed
  from rankings.csv's sigmas with that epsilon, and the share of the top M by U (of the grasps the
  grip can approach, as select's approach check keeps them) that held, and whether the top one held.

    python tests/benchmarks/bench_stability_vs_grip.py [--objects paper_cup,plastic_cup]
        [--seeds 0,1,2] [--top-m 5]

Roughly 2-3 s of simulation per validated grasp on 2 cores (about a minute per run).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402


def run_until_select(obj: str, seed: int) -> dict:
    """The run record of run.py object=obj candidates.seed=seed until=select."""
    with tempfile.TemporaryDirectory() as run_dir:
        subprocess.run([sys.executable, "run.py", f"object={obj}", f"candidates.seed={seed}", "until=select",
                        "progress=false", "candidates.progress=false", f"hydra.run.dir={run_dir}"],
                       cwd=REPO, check=True, capture_output=True)
        return json.loads((Path(run_dir) / "run.json").read_text())


def grip_outcomes(record: dict, cfg) -> dict[int, dict]:
    """{candidate index: {"feasible", "held", "violations"}} of every validated candidate under the
    nominal controller (the grip stage's episode, its files not written)."""
    from stages import grip as G
    from stages import select as S
    from stages.workflow import Context

    dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
    selection = json.loads((dirs["select"] / "selection.json").read_text())
    physics = json.loads((dirs["asset"] / "physics.json").read_text())
    cand = S.load_candidates(dirs["candidates"] / "candidates.npz")
    lam = G.check_config(cfg.grip, cfg.task)
    ctx = Context(stage=G.STAGE, cfg=cfg, out=Path(tempfile.mkdtemp()), user_paths={},
                  upstream={k: dirs[k] for k in ("perceive", "asset", "forcemap", "candidates", "select")})
    template = dict(selection["ours"] or selection["baseline"])
    out = {}
    for i in np.flatnonzero(cand["passed"]):
        pick = dict(template, index=int(i), t_m=cand["t_m"][i].tolist(), r6d=cand["r6d"][i].tolist(),
                    theta_rad=cand["theta_rad"][i].tolist(), tip_pos_m=cand["tip_pos_m"][i].tolist())
        episode = G.prepare_episode(ctx, dict(selection, ours=pick, baseline=pick, ok=True), physics, lam)
        if isinstance(episode, str):                      # the grip could not run it (no approach)
            out[int(i)] = {"feasible": False, "held": False, "violations": None}
            continue
        trace = G.simulate(episode.model, episode.data, episode.index, episode.grasp, episode.approach,
                           episode.targets, episode.forcemap, cfg.grip)
        summary = G.summarize(trace, episode.grasp, episode.targets, episode.f_hold, lam, cfg.grip)
        out[int(i)] = {"feasible": True, "held": bool(summary["held"]), "violations": int(summary["violations"])}
    return out


def utility_with(rows, eps: np.ndarray, cfg) -> np.ndarray:
    """(K,) U of rankings.csv rows with the stability sigma of eps (conf select.utility.stability)."""
    from stages import select as S

    st = cfg.select.utility.stability
    sigma = {"stability": S.logistic((eps - float(st.offset)) / float(st.scale)),
             "reachability": rows["sigma_reachability"].to_numpy(float),
             "collision": rows["sigma_collision"].to_numpy(float),
             "functional": rows["sigma_functional"].to_numpy(float)}
    return S.grace_utility({"sigma": sigma, "levels": [["stability", "reachability", "collision"], ["functional"]]})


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
    args = ap.parse_args()
    pooled = []
    for obj in args.objects.split(","):
        for seed in [int(s) for s in args.seeds.split(",")]:
            record = run_until_select(obj, seed)
            with initialize_config_dir(str(REPO / "conf"), version_base=None):
                cfg = compose("config", overrides=[f"object={obj}", f"candidates.seed={seed}",
                                                   "grip.grasp=ours", "grip.condition=nominal"])
            with open_dict(cfg):
                cfg.task = record["task"]
            dirs = {s["name"]: Path(s["dir"]) for s in record["stages"]}
            rows = pd.read_csv(dirs["select"] / "rankings.csv")
            outcome = grip_outcomes(record, cfg)
            cand = S.load_candidates(dirs["candidates"] / "candidates.npz")
            rows["feasible"] = [outcome.get(int(i), {}).get("feasible", False) for i in rows["index"]]
            rows["held"] = [outcome.get(int(i), {}).get("held", False) for i in rows["index"]]
            rows["violations"] = [outcome.get(int(i), {}).get("violations") or 0 for i in rows["index"]]
            enveloping = S.enveloping_grasps(cand)[rows["index"].to_numpy()]
            eligible = (rows["passed"].astype(bool) & rows["feasible"]
                        & (rows["p_functional"] >= float(cfg.select.functional.tau))).to_numpy()
            run = rows[eligible]
            held = run["held"].astype(float)
            corr = {k: float(np.corrcoef(run[k], held)[0, 1]) if held.std() > 0 else float("nan")
                    for k in ("epsilon_fingertips", "epsilon_squeeze")}
            line = (f"{obj:12s} seed {seed}: approachable {int(eligible.sum()):2d}, held {int(held.sum()):2d} "
                    f"({held.mean():.0%}), with violations {int((run['violations'] > 0).sum())}; "
                    f"corr(held, eps planned) {corr['epsilon_fingertips']:+.2f}, (held, eps squeeze) "
                    f"{corr['epsilon_squeeze']:+.2f}")
            print(line)
            for choice in S.STABILITY_CONTACTS:
                eps = S.stability_epsilon(choice, rows["epsilon_fingertips"].to_numpy(float),
                                          rows["epsilon_squeeze"].to_numpy(float), enveloping)
                u = np.where(eligible, utility_with(rows, eps, cfg), -np.inf)
                top = np.argsort(-u, kind="stable")[: args.top_m]
                top = top[np.isfinite(u[top])]
                share = rows["held"].to_numpy(bool)[top].mean()
                best = rows.iloc[top[0]]
                print(f"    {choice:8s} top {args.top_m} held {share:.0%}; top 1 #{int(best['index'])} "
                      f"{best['zone']} held {bool(best['held'])}")
                pooled.append({"choice": choice, "top_held": share, "top1_held": bool(best["held"])})
            pooled.append({"choice": "corr_planned", "top_held": corr["epsilon_fingertips"]})
            pooled.append({"choice": "corr_squeeze", "top_held": corr["epsilon_squeeze"]})
    table = pd.DataFrame(pooled)
    print("\nover runs (corr_*: the correlation of held with that epsilon in place of the share):")
    print(table.groupby("choice").agg(runs=("top_held", "size"), top_m_held_median=("top_held", "median"),
                                      top_m_held_mean=("top_held", "mean"),
                                      top1_held=("top1_held", "mean")).to_string())


if __name__ == "__main__":
    main()
