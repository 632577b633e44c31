"""Multirun sweeps (issue 8): caching across jobs, the launchers, one folder per job, failures.

A 3 objects × 3 modes sweep of the real CLI (``cli.run_job`` under ``@hydra.main`` with the real
conf/) runs through the basic launcher, hydra-joblib-launcher (2 workers) and
hydra-submitit-launcher's ``submitit_local``. The stages are stand-ins carrying the declarations
of DESIGN §1 (what each reads), writing bytes derived only from their inputs, so the counts come
from the cache mechanism, not from the physics: perceive..candidates must compute 3 times (once
per object), select and grip 9 times (once per object and mode), whichever launcher races them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
OBJECTS = ("paper_cup", "plastic_cup", "glass_goblet")
MODES = ("gently", "default", "firmly")
PER_OBJECT = ("perceive", "asset", "forcemap", "candidates")
PER_JOB = ("select", "grip")

STANDINS = '''
"""Stand-in stages with the real declarations (tests/test_sweep.py)."""
import json, os, types
from stages.store import sha256_file
from stages.workflow import Stage

DECLARED = {
    "perceive": ((), ("object",)),
    "asset": (("perceive",), ("material",)),
    "forcemap": (("perceive", "asset"), ("material",)),
    "candidates": (("perceive", "asset"), ("hand",)),
    "select": (("candidates", "forcemap"), ("task.action", "task.lambda")),
    "grip": (("select", "forcemap", "asset"), ("task.lambda",)),
}

def _standin(name, reads, config):
    module = types.ModuleType(f"standin_{name}")
    module.STAGE = Stage(name=name, reads=reads, config=config, code_version=1, writes=("out.json",))
    def run(ctx):
        from omegaconf import OmegaConf
        if name == "candidates":  # fails for the object named in the environment, if any
            obj = json.loads(ctx.input("perceive", "out.json").read_text())["cfg"]["object"]["name"]
            if os.environ.get("STANDIN_FAIL_OBJECT") == obj:
                raise RuntimeError("stand-in candidates failed on purpose")
        view = OmegaConf.to_container(ctx.cfg)
        up = {r: sha256_file(ctx.input(r, "out.json")) for r in reads}
        (ctx.out / "out.json").write_text(json.dumps({"cfg": view, "up": up}, sort_keys=True))
        return {"stage": name}
    module.run = run
    return module

def install():
    from stages import pipeline
    pipeline.PIPELINE[:] = [_standin(n, r, c) for n, (r, c) in DECLARED.items()]
'''

APP = '''
import sys
sys.path[:0] = [{repo!r}, {here!r}]
import hydra
from stages import cli
cli.register_resolvers()

@hydra.main(version_base="1.3", config_path={conf!r}, config_name="config")
def main(cfg):
    sys.path[:0] = [{repo!r}, {here!r}]   # launcher workers unpickle only this function
    import standin_stages
    standin_stages.install()
    return cli.run_job(cfg)

if __name__ == "__main__":
    main()
'''


@pytest.fixture
def app(tmp_path) -> Path:
    (tmp_path / "standin_stages.py").write_text(STANDINS)
    script = tmp_path / "app.py"
    script.write_text(textwrap.dedent(APP.format(repo=str(REPO), here=str(tmp_path),
                                                 conf=str(REPO / "conf"))))
    return script


# conf/config.yaml registers the callback (test_config_registers_the_sweep_callback); naming it
# again with ++ keeps these tests about the behaviour, whatever else the config holds.
CALLBACK = "++hydra.callbacks.sweep_failures._target_=stages.multirun.SweepFailures"


def test_config_registers_the_sweep_callback():
    from omegaconf import OmegaConf

    callbacks = OmegaConf.load(REPO / "conf" / "config.yaml").hydra.get("callbacks") or {}
    assert any(c.get("_target_") == "stages.multirun.SweepFailures" for c in callbacks.values()), \
        "conf/config.yaml: hydra.callbacks needs stages.multirun.SweepFailures (issue 8)"


def sweep(app: Path, tmp_path: Path, *extra: str, env: dict | None = None,
          timeout_s: float = 150) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(app), "-m", f"object={','.join(OBJECTS)}", f"mode={','.join(MODES)}",
         f"artifacts.root={tmp_path / 'art'}", f"hydra.sweep.dir={tmp_path / 'sweep'}", CALLBACK,
         *extra],
        cwd=tmp_path, capture_output=True, text=True, timeout=timeout_s, env=job_env(env))


def job_env(extra: dict | None = None) -> dict:
    """The environment of a sweep: the repository importable in every launcher's workers (an
    editable install does the same; submitit's workers unpickle ``stages`` before the job runs)."""
    import os

    path = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path, **(extra or {})}


def run_records(tmp_path: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((tmp_path / "sweep").rglob("run.json"))]


def computed_counts(records: list[dict]) -> Counter:
    return Counter(s["name"] for r in records for s in r["stages"] if s["status"] == "computed")


@pytest.mark.parametrize("launcher", [
    [],
    ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
    ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5"],
], ids=["basic-then-joblib-rerun", "joblib", "submitit_local"])
def test_sweep_computes_each_object_once_and_each_job_its_own_select_and_grip(app, tmp_path, launcher):
    result = sweep(app, tmp_path, *launcher)
    assert result.returncode == 0, result.stderr[-3000:]
    records = run_records(tmp_path)
    assert len(records) == 9
    # no two jobs share an output folder, and every (object, mode) ran once
    folders = {p.parent for p in (tmp_path / "sweep").rglob("run.json")}
    assert len(folders) == 9
    assert {(r["task"]["object"], r["task"]["mode"]) for r in records} == \
        {(o, m) for o in OBJECTS for m in MODES}
    assert len({r["launch"] for r in records}) == 1
    counts = computed_counts(records)
    for stage in PER_OBJECT:
        assert counts[stage] == 3, (stage, counts)
    for stage in PER_JOB:
        assert counts[stage] == 9, (stage, counts)
    # the artifacts a job used are the ones of its object: one perceive folder per object
    perceive = {(r["task"]["object"], r["stages"][0]["dir"]) for r in records}
    assert len(perceive) == 3
    # the sweep callback wrote the summary: one row per job
    import pandas as pd

    summary = pd.read_csv(tmp_path / "sweep" / "summary.csv")
    assert len(summary) == 9 and set(summary["object"]) == set(OBJECTS)
    assert pd.read_parquet(tmp_path / "sweep" / "summary.parquet").shape == summary.shape
    if not launcher:  # the same sweep again, in parallel this time: nothing recomputes
        again = sweep(app, tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
        assert again.returncode == 0, again.stderr[-3000:]
        records = run_records(tmp_path)
        assert len(records) == 9
        assert all(s["status"] == "reused" for r in records for s in r["stages"])


def test_a_failing_job_is_reported_with_its_overrides_while_the_others_finish(app, tmp_path):
    result = sweep(app, tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                   env={"STANDIN_FAIL_OBJECT": "glass_goblet"})
    assert result.returncode != 0
    records = run_records(tmp_path)
    assert len(records) == 9
    failed = [r for r in records if r.get("error")]
    assert {r["task"]["object"] for r in failed} == {"glass_goblet"} and len(failed) == 3
    assert all("failed on purpose" in r["error"]["message"] for r in failed)
    ok = [r for r in records if not r.get("error")]
    assert len(ok) == 6 and all(len(r["stages"]) == 6 for r in ok)
    for mode in MODES:  # each failure named with its overrides, per job and in the final list
        lines = [line for line in result.stderr.splitlines()
                 if "object=glass_goblet" in line and f"mode={mode}" in line]
        assert len(lines) >= 2, result.stderr[-3000:]
    assert "3 of 9 jobs failed" in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_input_in_one_job_exits_2_and_the_rest_run(app, tmp_path):
    result = subprocess.run(
        [sys.executable, str(app), "-m", "object=paper_cup", "mode.lambda=0.5,1.5", CALLBACK,
         f"artifacts.root={tmp_path / 'art'}", f"hydra.sweep.dir={tmp_path / 'sweep'}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, env=job_env())
    assert result.returncode == 2, result.stderr[-2000:]
    records = run_records(tmp_path)
    bad = [r for r in records if r.get("error")]
    assert len(records) == 2 and len(bad) == 1
    assert bad[0]["error"]["user_error"] and "mode.lambda=1.5" in bad[0]["error"]["message"]
    assert any("mode.lambda=1.5" in line and line.startswith("error: job")
               for line in result.stderr.splitlines())


def test_the_report_sweep_commands_name_one_folder_per_part(tmp_path):
    from stages import report

    commands = report.sweep_commands(tmp_path / "out", "joblib", ["artifacts.root=/x"])
    dirs = [c[-1] for c in commands]
    assert len(set(dirs)) == len(report.SWEEP_PARTS) and all(c[2] == "-m" for c in commands)
    assert all("hydra/launcher=joblib" in c and "artifacts.root=/x" in c for c in commands)
    from stages.errors import UserError

    with pytest.raises(UserError, match="--launcher=slurmish"):
        report.sweep_commands(tmp_path, "slurmish", [])


def test_the_shipped_slurm_launcher_config_composes_onto_submitit(tmp_path):
    """conf/hydra/launcher/slurm.yaml: submitit's SLURM launcher with our job sizes (the same
    launcher ran locally above as submitit_local; a cluster is not available to tests)."""
    result = subprocess.run([sys.executable, str(REPO / "run.py"), "hydra/launcher=slurm",
                             "hydra.launcher.partition=gpu", "--cfg", "hydra"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=60, env=job_env())
    assert result.returncode == 0, result.stderr
    from omegaconf import OmegaConf

    launcher = OmegaConf.create(result.stdout).hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert launcher.partition == "gpu" and launcher.cpus_per_task == 2 and launcher.timeout_min > 0


def test_parallel_jobs_share_one_default_sweep_folder_with_one_subfolder_each(app, tmp_path):
    """The default hydra.sweep.dir holds ${now:} and ${gs_uid:}: joblib workers resolve it later,
    in other processes, yet every job lands in the launch's one folder."""
    result = subprocess.run(
        [sys.executable, str(app), "-m", f"object={','.join(OBJECTS)}", "mode=gently,firmly",
         "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", CALLBACK,
         f"artifacts.root={tmp_path / 'art'}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, env=job_env())
    assert result.returncode == 0, result.stderr[-3000:]
    records = sorted((tmp_path / "multirun").rglob("run.json"))
    assert len(records) == 6
    assert len({p.parents[1] for p in records}) == 1          # one sweep folder
    assert sorted(p.parent.name for p in records) == [str(i) for i in range(6)]
    assert records[0].parents[1].name.endswith(json.loads(records[0].read_text())["launch"])
