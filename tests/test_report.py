"""Sweep reports (issue 8): the summary table, the paper's tables, the MCAP reader and every
report notebook executed (papermill) and exported to HTML against a small stand-in sweep."""

from __future__ import annotations

import json

import pandas as pd
import pytest

import report_fixtures as rf
from stages import report


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    return rf.make_sweep(tmp_path_factory.mktemp("report"))


def test_summary_has_one_row_per_run_record_in_natural_order(sweep):
    table = report.sweep_summary(sweep)
    assert len(table) == 19 == len(list(sweep.rglob("run.json")))
    modes = table[table["job"].str.startswith("modes/")]["job"].tolist()
    assert modes == [f"modes/{i}" for i in range(9)]
    first = json.loads((sweep / "modes" / "0" / "run.json").read_text())
    row = table[table["job"] == "modes/0"].iloc[0]
    assert row["object"] == first["task"]["object"] and row["lambda"] == first["task"]["lambda"]
    assert row["grip.margin"] == pytest.approx(first["result"]["grip"]["margin"])
    assert row["grip.f_max_n"] == pytest.approx(max(first["result"]["grip"]["finger_peak_force_n"]))
    assert json.loads(row["grip.finger_peak_force_n"]) == first["result"]["grip"]["finger_peak_force_n"]
    assert row["status.forcemap"] == "computed" and row["computed"] == 3 and row["reused"] == 0
    assert row["dir.grip"] == first["stages"][2]["dir"]


def test_summary_files_are_written_into_the_sweep_folder(sweep):
    csv_path, parquet_path = report.write_summary(sweep)
    assert csv_path.parent == sweep == parquet_path.parent
    from_csv, from_parquet = pd.read_csv(csv_path), pd.read_parquet(parquet_path)
    assert len(from_csv) == len(from_parquet) == 19
    assert list(from_csv.columns) == list(from_parquet.columns)
    assert from_parquet["grip.margin"].tolist() == pytest.approx(from_csv["grip.margin"].tolist())


def test_failed_jobs_are_rows_with_their_error(tmp_path):
    failed = tmp_path / "sweep" / "3"
    failed.mkdir(parents=True)
    (failed / "run.json").write_text(json.dumps({
        "task": None, "overrides": ["mode.lambda=1.5"], "stages": [], "result": {},
        "error": {"type": "UserError", "message": "mode.lambda=1.5: expected", "user_error": True}}))
    table = report.sweep_summary(tmp_path / "sweep")
    assert table["error"].tolist() == ["mode.lambda=1.5: expected"]
    assert report.table_i(table)[0].empty       # failed rows never reach a table


def test_table_i_reports_each_zone_and_explains_only_the_differences(sweep):
    frame, notes = report.table_i(report.sweep_summary(sweep))
    assert len(frame) == 9
    row = frame[(frame["object"] == "paper_cup") & (frame["zone"] == "rim")].iloc[0]
    assert row["ours_n"] == rf.FORCES["paper_cup"]["rim"] and row["paper_n"] == 41.2
    assert row["thickness_mm"] == pytest.approx((30.0 / 30e6) ** 0.5 * 1e3)
    # the stand-in plastic-cup wall equals the paper's 0.3 N: no sentence for it, one for the rest
    assert not any(n.startswith("plastic_cup wall") for n in notes)
    for obj, zones in report.PAPER_TABLE_I.items():
        for zone, paper in zones.items():
            if abs(rf.FORCES[obj][zone] / paper - 1) > report.CLOSE_REL:
                assert sum(n.startswith(f"{obj} {zone}:") for n in notes) == 1, (obj, zone)


def test_table_ii_takes_margin_and_violations_from_the_nominal_runs(sweep):
    frame, notes = report.table_ii(report.sweep_summary(sweep))
    assert len(frame) == 6
    base = frame[(frame["object"] == "plastic_cup") & (frame["method"] == "baseline")].iloc[0]
    assert base["zone"] == "wall" and base["f_max_n"] == pytest.approx(0.5)
    assert base["violations"] == 5 and base["margin"] == pytest.approx(0.3 / 0.5)
    assert any(n.startswith("plastic_cup baseline:") and "5/5 violations vs 2/5" in n for n in notes)


def test_table_iii_and_iv_pick_their_conditions_and_modes(sweep):
    summary = report.sweep_summary(sweep)
    iii, notes = report.table_iii(summary)
    assert [(r.grasp, r.condition) for r in iii.itertuples()] == [
        ("ours", "under"), ("ours", "over"), ("ours", "adaptive"),
        ("baseline", "under"), ("baseline", "over")]
    assert iii.iloc[2]["f_max_n"] == pytest.approx(0.95 * 0.7 * rf.FORCES["plastic_cup"]["rim"])
    assert any(n.startswith("ours under:") and "friction" in n for n in notes)
    iv, _ = report.table_iv(summary)
    assert len(iv) == 9
    assert (iv["margin"] * iv["lambda"]).tolist() == pytest.approx([1 / 0.95] * 9)
    plastic = iv[iv["object"] == "plastic_cup"]
    assert plastic["paper_margin"].tolist() == [3.33, 1.43, 1.03]


def test_mcap_series_reads_the_grip_log(sweep):
    row = report.sweep_summary(sweep).iloc[0]
    series = report.read_mcap_series(report.artifact(row, "grip", "grip.mcap"))["/grip/fingers"]
    assert len(series) == 200 and series[1][0] == pytest.approx(0.01)
    peak = max(max(m["force_n"]) for _, m in series)
    assert peak == pytest.approx(row["grip.f_max_n"])


def test_every_notebook_executes_and_renders_to_html(sweep):
    sources = report.notebooks()
    assert [p.stem[:2] for p in sources] == ["01", "02", "03", "04"]
    pages = report.render_all(sweep)
    assert [p.name for p in pages] == [f"{p.stem}.html" for p in sources]
    import nbformat

    for source, page in zip(sources, pages):
        executed = nbformat.read(page.with_suffix(".ipynb"), as_version=4)
        outputs = [o for c in executed.cells if c.cell_type == "code" for o in c.get("outputs", [])]
        assert not [o for o in outputs if o.get("output_type") == "error"], source.name
        text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
        assert "paper" in text and "19 run records" in text, source.name
        assert sum("image/png" in o.get("data", {}) for o in outputs) >= 1, source.name
        assert page.stat().st_size > 10_000


def test_command_line_prints_the_tables_and_rejects_a_missing_folder(sweep, tmp_path, capsys):
    assert report.main(["tables", str(sweep)]) == 0
    out = capsys.readouterr().out
    for title in ("Table I", "Table II", "Table III", "Table IV"):
        assert title in out
    assert report.main(["render", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere" in err[0]


def test_flattened_summary_columns_are_gathered_by_prefix():
    """A summary row keeps nested results as flat columns: ``_prefixed`` puts them back together
    (the Table II note lists the validated candidates by zone from them)."""
    row = pd.Series({"candidates.validated_by_zone.rim": 3.0, "candidates.validated_by_zone.wall": 21.0,
                     "candidates.validated_by_zone.base": float("nan"), "candidates.validated": 24.0})
    assert report._prefixed(row, "candidates.validated_by_zone") == {"rim": 3, "wall": 21}
    assert report._prefixed(row, "select.ours") == {}


def test_table_iv_notes_tell_no_pick_from_a_grasp_that_cannot_be_held():
    """feasible false means two things in grip.json: no grasp to run (grip.error says why) or a
    grasp whose lambda F* is under the holding force; the notes say which."""
    from stages import report

    row = {"object": "plastic_cup", "mode": "gently", "lambda": 0.3, "one_over_lambda": 1 / 0.3,
           "margin": None, "f_max_n": None, "success": False, "feasible": False, "saturated": None,
           "f_star_min_n": None, "paper_f_max_n": 0.09}
    paper = {"f_max_n": 0.09, "margin": 3.33, "success": True}
    no_pick = report._notes_table_iv(row, paper, {"grip.error": "no candidate survives the filter"})
    assert not any("not feasible" in n for n in no_pick)
    assert any("no grasp to execute: no candidate survives the filter" in n for n in no_pick)
    weak = report._notes_table_iv(dict(row, f_star_min_n=0.1), paper, {"grip.error": None})
    assert any("not feasible" in n for n in weak)


def test_table_iv_saturated_note_says_whether_the_margin_beats_one_over_lambda():
    """A saturated grip presses less than lambda F*, so its margin is over 1/lambda unless a pad
    moved onto a weaker surface: then the note names the weakest F* pressed (grip.json's
    finger_bound_n, JSON text in a summary row), not "exceeds"."""
    from stages import report

    row = {"object": "paper_cup", "mode": "default", "lambda": 0.7, "one_over_lambda": 1 / 0.7,
           "margin": 1.34, "f_max_n": 5.6, "success": False, "feasible": True, "saturated": True,
           "f_star_min_n": 425.0}
    paper = {"f_max_n": 0.21, "margin": 1.43, "success": True}
    slid = report._notes_table_iv(row, paper, {"grip.finger_bound_n": "[427.3, 3.42, 3.31, null, null]"})
    assert any("is below 1/λ = 1.43" in n and "F* 3.31 N" in n for n in slid)
    assert not any("exceeds 1/λ" in n for n in slid)
    kept = report._notes_table_iv(dict(row, margin=2.5), paper, {"grip.finger_bound_n": "[427.3, 430.0]"})
    assert any("the margin (2.5) exceeds 1/λ" in n for n in kept)
    peak = report._notes_table_iv(dict(row, margin=0.97, mode="firmly", one_over_lambda=1.0), paper,
                                  {"grip.finger_bound_n": "[431.0, 427.3, 440.0, null, null]"})
    assert any("is below 1/λ = 1 (contact dynamics" in n for n in peak)   # no pad on a weaker spot
    assert not any("weaker surface" in n for n in peak)


def test_table_ii_zone_note_says_how_far_the_paper_zone_ranks():
    """Where ours lands off the paper's zone, the note gives the best rank by U of a grasp whose
    weakest contact is in the paper's zone (select's best_rank_by_zone), or says there is none."""
    row = {"object": "paper_cup", "method": "ours", "zone": "wall", "paper_zone": "rim",
           "f_min_n": None, "paper_f_min_n": 41.2, "margin": None, "violations": None,
           "success": None, "paper_margin": 7.8, "paper_violations": 0}
    pick = pd.Series({"select.best_rank_by_zone.wall": 1.0, "select.best_rank_by_zone.rim": 13.0,
                      "select.counts.pool_last_rank": 5.0, "candidates.validated_by_zone.rim": 5.0})
    notes = report._notes_table_ii(row, pick, run={"grip.f_max_n": None})
    assert any("on the rim ranks 13th by U, and S_F chooses among the top M down to the 5th" in n
               for n in notes)
    baseline = report._notes_table_ii(dict(row, method="baseline"), pick, run={"grip.f_max_n": None})
    assert any(n.endswith("on the rim ranks 13th by U.") for n in baseline)   # S_F is ours' only
    none = report._notes_table_ii(row, pick.drop("select.best_rank_by_zone.rim"), run={"grip.f_max_n": None})
    assert any("no eligible grasp has its weakest contact on the rim" in n for n in none)
    squeezed = pick.copy()
    squeezed["select.best_rank_by_fingertip_zone.rim"] = 2.0   # its fingertips on the rim, a phalanx on the wall
    notes = report._notes_table_ii(row, squeezed, run={"grip.f_max_n": None})
    assert any("by its fingertips alone (the issue's contacts) one ranks 2nd" in n for n in notes)
    assert not any("fingertips alone" in n for n in report._notes_table_ii(row, pick, run={"grip.f_max_n": None}))
    assert [report._ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 102)] == [
        "1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "102nd"]


def test_a_violation_off_the_planned_contacts_says_where_it_pressed(tmp_path):
    """A rim pick (F*_min 65 N) whose fingers violated on a 0.3 N wall: the note names the bound
    they pressed on, not only the planned F*_min; a violation at the planned bound adds nothing."""
    (tmp_path / "grip.json").write_text(json.dumps(
        {"finger_bound_n": [65.0, 65.0, 0.31, 0.32, None], "finger_violated": [False, False, True, True, False]}))
    row = {"object": "plastic_cup", "method": "ours", "zone": "rim", "paper_zone": "rim", "f_min_n": 65.0,
           "paper_f_min_n": 65.0, "margin": None, "paper_margin": 5.9, "violations": 2,
           "paper_violations": 0, "f_max_n": 0.67}
    pick, run = {"forcemap.zones.rim.force_n": 65.0}, {"dir.grip": str(tmp_path)}
    note = [n for n in report._notes_table_ii(row, pick, run) if "violations vs" in n]
    assert len(note) == 1 and "the map gives 0.31 N" in note[0] and "off its planned contact" in note[0]
    (tmp_path / "grip.json").write_text(json.dumps(
        {"finger_bound_n": [65.0, 65.0, 65.0, 65.0, None], "finger_violated": [True, True, False, False, False]}))
    note = [n for n in report._notes_table_ii(row, pick, run) if "violations vs" in n]
    assert len(note) == 1 and "off its planned contact" not in note[0]
