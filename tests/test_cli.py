"""The command line: bad input is one line and a non-zero exit, run.json and Hydra basics (issue 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stages import cli
from stages.errors import UserError
from stages.task import check_lambda, command_overrides

REPO = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "run.py"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "args, names",
    [
        (["object=banana"], ["object=banana", "paper_cup", "glass_goblet"]),
        (["mode.lambda=1.5"], ["mode.lambda=1.5", "[0, 1]"]),
        (["until=bogus"], ["until=bogus", "perceive", "grip"]),
        (["-m", "material=pet,unobtainium"], ["material=unobtainium", "soda_lime_glass"]),
        (["objekt=paper_cup"], ["objekt"]),
        (["command="], ["command=''", "expected a command"]),
        (["dry_run=no"], ["dry_run=no", "true or false"]),
        (["mode.lamda=0.5"], ["mode.lamda", "unknown setting"]),
        (["-m", "grip.sim.timestep_s=0.001,0.002", "grip.sim.tmestep_s=0.001"], ["grip.sim.tmestep_s"]),
        (["-m", "object=glob(*banana)"], ["glob(*banana)", "paper_cup"]),
        (["-m", "mode=choice(gently,rough)"], ["mode=rough", "firmly"]),
        # a stage's own setting, refused before the first stage runs (the last stage's, too)
        (["grip.condition=bogus"], ["grip.condition=bogus", "adaptive"]),
        (["select.top_m=0"], ["select.top_m=0", "integer >= 1"]),
        (["material.density_kg_m3=-1"], ["material.density_kg_m3=-1", "positive"]),
        # the first stage's too: the object's settings, before its folder or lock is made
        (["object=mesh"], ["object.path=null", "mesh file"]),
        (["object=image", "object.image=side.png"], ["object.mask=null", "prompt_point"]),
        (["object.height_m=-0.09"], ["object.height_m=-0.09", "positive"]),
        # a value not of its default's kind, refused before Hydra starts: a quoted "false" that
        # bool() reads as true, a word where a number goes, a string where a list goes
        (['material.brittle="false"'], ['material.brittle="false"', "true or false"]),
        (["forcemap.reinforcement.plateau_tol=abc"], ['plateau_tol="abc"', "a number"]),
        (["select.utility.reachability.approach_axis=001"], ["approach_axis", "a list"]),
        (["candidates.init.palm_point_m=[a,b,c]"], ["palm_point_m", "a list of numbers"]),
        (["-m", "forcemap.picture.dpi=100,abc"], ['forcemap.picture.dpi="abc"', "a number"]),  # any job's
    ],
)
def test_bad_input_is_one_line_and_nonzero(tmp_path, args, names):
    result = run_cli(*args, f"artifacts.root={tmp_path / 'art'}", f"hydra.run.dir={tmp_path / 'run'}",
                     f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for name in names:
        assert name in lines[0]
    assert not list((tmp_path / "art").glob("*/*/manifest.json"))
    stage_folders = [p.name for p in (tmp_path / "art").glob("*") if not p.name.startswith(".")]
    assert stage_folders == []                        # refused before any stage began to build


def test_debug_shows_the_traceback_of_bad_input_and_still_exits_2(tmp_path):
    result = run_cli("mode.lambda=1.5", "debug=true", f"artifacts.root={tmp_path / 'art'}",
                     f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" in result.stderr and "UserError" in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("error: mode.lambda=1.5: expected")


def test_a_null_override_is_left_to_the_stage_that_reads_it():
    """null may be a documented setting where the default is a list or a number
    (candidates.energy.fc_force_share: null = no bounds), so the kind check lets it through."""
    assert cli.check_overrides(["candidates.energy.fc_force_share=null"], REPO / "conf") is None
    assert "expected a list" in cli.check_overrides(["candidates.energy.fc_force_share=0.5"], REPO / "conf")


def test_check_overrides_accepts_valid_sweeps():
    assert cli.check_overrides(["object=paper_cup,glass_goblet", "mode.lambda=0.2",
                                "hydra/launcher=joblib", "+extra=1"], REPO / "conf") is None
    # Hydra's sweep grammar, and nested keys that exist in the option a sweep picks
    assert cli.check_overrides(["-m", "mode=choice(gently,firmly)", "object=glob(*cup)",
                                "mode.lambda=range(0.1,0.5,0.2)", "object.rim_bead_diameter_m=0.003",
                                "++forcemap.new_key=1", "~grip.approach.directions"],
                               REPO / "conf") is None


@pytest.mark.parametrize("value", [-0.1, 1.01, "abc", None, float("nan")])
def test_lambda_outside_unit_interval_is_rejected(value):
    with pytest.raises(UserError, match="mode.lambda"):
        check_lambda(value)


def test_command_contradicting_an_explicit_override_is_an_error():
    parsed = {"object": "glass_goblet", "action": "hand_over", "mode": "gently"}
    assert command_overrides(parsed, ["material=pet"]) == [
        "object=glass_goblet", "action=hand_over", "mode=gently"]
    with pytest.raises(UserError, match="object=paper_cup"):
        command_overrides(parsed, ["object=paper_cup"])


def test_task_tuple_from_groups(compose):
    cfg = compose(["object=glass_goblet", "mode=firmly", "action=hand_over"])
    assert dict(cfg.task) == {"object": "glass_goblet", "action": "hand_over", "mode": "firmly",
                              "lambda": 1.0, "command": None, "parser": "rules"}
    assert compose(["mode.lambda=0.45"]).task["lambda"] == pytest.approx(0.45)


def test_command_recomposes_the_groups(compose):
    cfg = compose(["command=gently hand over the wine glass"])
    assert (cfg.task.object, cfg.task.action, cfg.task.mode) == ("glass_goblet", "hand_over", "gently")
    assert cfg.material.name == "soda_lime_glass"  # the goblet's own material came with it
    assert cfg.task["lambda"] == pytest.approx(0.3)


def test_help_and_cfg_job_work(tmp_path):
    help_out = run_cli("--help", cwd=tmp_path)
    assert help_out.returncode == 0 and "object" in help_out.stdout
    cfg_out = run_cli("--cfg", "job", "object=plastic_cup", cwd=tmp_path)
    assert cfg_out.returncode == 0 and "plastic_cup" in cfg_out.stdout


def test_run_record_of_a_dry_run_and_until(tmp_path):
    """A dry run prints every stage; a real run up to perceive writes run.json (DESIGN §3)."""
    dry = run_cli("dry_run=true", f"artifacts.root={tmp_path / 'art'}",
                  f"hydra.run.dir={tmp_path / 'dry'}", cwd=tmp_path)
    assert dry.returncode == 0, dry.stderr
    assert "perceive" in dry.stdout and "would-compute" in dry.stdout
    run = run_cli("until=perceive", f"artifacts.root={tmp_path / 'art'}",
                  f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["task"]["object"] == "paper_cup"
    assert [s["name"] for s in record["stages"]] == ["perceive"]
    assert record["stages"][0]["status"] == "computed"
    assert Path(record["stages"][0]["dir"]).joinpath("manifest.json").is_file()
    again = run_cli("until=perceive", f"artifacts.root={tmp_path / 'art'}",
                    f"hydra.run.dir={tmp_path / 'run2'}", cwd=tmp_path)
    assert json.loads((tmp_path / "run2" / "run.json").read_text())["stages"][0]["status"] == "reused"


@pytest.mark.parametrize("override, message", [
    ("perceive.revolve.segments=0", "perceive.revolve.segments=0: expected an integer >= 3"),
    ("perceive.revolve.profile_step_m=0", "perceive.revolve.profile_step_m=0: expected a positive number"),
    ("perceive.min_size_m=0.6", "perceive.min_size_m=0.6: expected less than perceive.max_size_m=0.5"),
    ("perceive.image.flood_blur_px=4", "perceive.image.flood_blur_px=4: expected an odd kernel size (px)"),
    ("symmetry.axis.sectors=0", "symmetry.axis.sectors=0: expected an integer >= 3"),
    ("symmetry.axis.lateral_max_cos=1.5", "symmetry.axis.lateral_max_cos=1.5: expected a number in [0, 1]"),
    ("asset.collision_kind=bogus", "asset.collision_kind=bogus: expected one of auto, rings, coacd"),
    ("asset.table_size_m=-1", "asset.table_size_m=-1: expected a positive number"),
    ("asset.geom_friction=[0.005]", "asset.geom_friction=[0.005]: expected [torsional, rolling] (m)"),
    ("asset.coacd.resolution=0", "asset.coacd.resolution=0: expected an integer >= 1"),
    ("forcemap.picture.dpi=0", "forcemap.picture.dpi=0: expected an integer >= 1"),
    ("forcemap.ray_margin_rel=-1", "forcemap.ray_margin_rel=-1: expected a number >= 0"),
    ("forcemap.smoothing.height_fill_layers=1.5",
     "forcemap.smoothing.height_fill_layers=1.5: expected an integer >= 0"),
    ("candidates.object.n_points=0", "candidates.object.n_points=0: expected an integer >= 1"),
    ("candidates.validation.sim.timestep_s=0", "candidates.validation.sim.timestep_s=0: expected a positive number"),
    ("candidates.init.top_fraction=2", "candidates.init.top_fraction=2: expected a number in [0, 1]"),
    ("candidates.init.gap_m=[0.01]", "candidates.init.gap_m=[0.01]: expected 2 numbers"),
    ("candidates.optimiser.settle_step_scales=[]",
     "candidates.optimiser.settle_step_scales=[]: expected a non-empty list of positive numbers"),
    ("hand.keypoints.spacing_m=0", "hand.keypoints.spacing_m=0: expected a positive number (m)"),
    ("hand.contacts.pad_axis.th=[1.0]", "hand.contacts.pad_axis.th=[1.0]: expected 3 numbers"),
    ("hand.contacts.pad_axis.th=[0.0,0.0,0.0]",
     "hand.contacts.pad_axis.th=[0.0, 0.0, 0.0]: expected a non-zero 3-vector"),
    ("grip.control_rate_hz=0", "grip.control_rate_hz=0: expected a positive number"),
])
def test_every_stage_refuses_a_setting_out_of_its_range_before_any_stage_runs(compose, override, message):
    """Each of these reached a division, an array size or a loop count inside a stage (a
    ZeroDivisionError, an IndexError, a run that never ended, or silently meaningless output):
    the stages' checks, run for the whole pipeline before its first stage, refuse them in one
    line naming the key. The defaults pass."""
    from stages.pipeline import PIPELINE
    from stages.workflow import check_stages

    check_stages(compose([]), PIPELINE)
    with pytest.raises(UserError) as err:
        check_stages(compose([override]), PIPELINE)
    assert str(err.value) == message
