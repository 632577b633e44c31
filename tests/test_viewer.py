"""The browser view (issue 8): a self-contained page per run, loaded in headless Chromium
(Debian's ``chromium`` package; CI installs it) and checked to have drawn without a JS error."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

import report_fixtures as rf
from stages import viewer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
HEADLESS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--hide-scrollbars", "--virtual-time-budget=20000"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    sweep = rf.make_sweep(tmp_path_factory.mktemp("viewer"))
    return sweep / "execution" / "3"           # plastic cup, ours, nominal


@pytest.fixture(scope="module")
def page(run_dir):
    return viewer.write_page(run_dir)


def chromium(*args: str, timeout_s: float = 90) -> subprocess.CompletedProcess:
    assert CHROMIUM, "chromium is not installed (apt-get install -y chromium; .ci/run installs it)"
    return subprocess.run([CHROMIUM, *HEADLESS, *args], capture_output=True, text=True,
                          timeout=timeout_s)


def status_of(dom: str) -> dict:
    match = re.search(r'<div id="status"([^>]*)>([^<]*)</div>', dom)
    assert match, dom[-2000:]
    attrs = dict(re.findall(r'data-(\w+)="([^"]*)"', match.group(1)))
    return {**attrs, "text": match.group(2)}


def test_page_is_self_contained(page):
    text = page.read_text()
    assert page.name == "view.html" and page.parent.joinpath("run.json").is_file()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "<link" not in text and "import(" not in text and "fetch(" not in text


def test_page_renders_in_headless_chromium(page):
    result = chromium("--dump-dom", page.as_uri())
    status = status_of(result.stdout)
    assert status["state"] == "ok", status
    assert int(status["triangles"]) > 0.5 * (rf.RINGS - 1) * rf.SEGMENTS * 2


def test_screenshot_shows_the_force_colours_and_both_grasps(page, tmp_path):
    from PIL import Image

    shot = tmp_path / "shot.png"
    chromium("--window-size=1300,760", f"--screenshot={shot}", page.as_uri())
    pixels = np.asarray(Image.open(shot).convert("RGB"))[60:700, 12:912].reshape(-1, 3).astype(int)

    def share(rgb, tol=40):
        return float(np.mean(np.abs(pixels - np.array(rgb)).max(axis=1) < tol))

    r, g, b = pixels.T
    assert np.mean((r > 120) & (b < 90)) > 0.005      # low-force (red) surface
    assert np.mean((b > 120) & (r < 90) & (g < 120)) > 0.0005   # high-force (blue) rim
    assert share((0x00, 0xA0, 0x50)) > 0.001           # ours (green)
    assert share((0xFF, 0x8C, 0x00)) > 0.001           # baseline (orange)


def test_page_data_marks_each_picks_weakest_contact(run_dir):
    grasps = viewer.page_data(run_dir)["grasps"]
    for name, zone in (("baseline", "wall"), ("ours", "rim")):
        assert grasps[name]["weakest_contact"] == "th"
        assert grasps[name]["weakest_point_m"] == rf.pick("plastic_cup", zone)["contact_point_m"][0]


def test_a_broken_page_reports_its_error(run_dir, tmp_path):
    data = viewer.page_data(run_dir)
    data["faces_b64"] = "not base64!"
    broken = tmp_path / "broken.html"
    broken.write_text(viewer.render_html(data))
    status = status_of(chromium("--dump-dom", broken.as_uri()).stdout)
    assert status["state"] == "error" and status["text"].startswith("error:")


def test_hand_is_posed_by_forward_kinematics(run_dir):
    hand_cfg = viewer.run_hand_config(run_dir)
    pick = rf.pick("plastic_cup", "rim")
    a = viewer.hand_segments(hand_cfg, pick["t_m"], pick["r6d"], pick["theta_rad"])
    shifted = viewer.hand_segments(hand_cfg, np.add(pick["t_m"], [0.0, 0.0, 0.1]), pick["r6d"],
                                   pick["theta_rad"])
    caps, caps_shifted = np.array(a["capsules"]), np.array(shifted["capsules"])
    assert len(caps) >= 16 and len(a["edges"]) % 12 == 0
    assert np.allclose(caps_shifted[:, [2, 5]] - caps[:, [2, 5]], 0.1, atol=1e-5)
    assert np.allclose(caps_shifted[:, :2], caps[:, :2], atol=1e-5)
    curled = viewer.hand_segments(hand_cfg, pick["t_m"], pick["r6d"], np.full(24, 0.5))
    assert not np.allclose(np.array(curled["capsules"]), caps, atol=1e-3)


def test_legend_follows_the_maps_own_colours():
    force = np.geomspace(0.3, 30.0, 50)
    colors = np.stack([np.linspace(1, 0, 50), np.zeros(50), np.linspace(0, 1, 50)], axis=1)
    stops = viewer.legend(force, colors, stops=5)
    assert [s["force_n"] for s in stops] == pytest.approx(np.geomspace(0.3, 30.0, 5).tolist())
    assert stops[0]["rgb"] == [255, 0, 0] and stops[-1]["rgb"] == [0, 0, 255]


def test_pages_for_a_whole_sweep(run_dir):
    pages = viewer.write_pages(run_dir.parents[1])
    assert len(pages) == 19 and all(p.name == "view.html" for p in pages)


def test_runs_the_viewer_cannot_show_are_named_and_a_folder_without_one_exits_2(tmp_path, run_dir, capsys):
    """A truncated run.json, a run without a force map and a run whose artifacts are gone each get
    a line saying why; a folder with no viewable run exits 2 instead of printing nothing."""
    import json as json_mod
    import shutil

    bad = tmp_path / "sweep"
    (bad / "truncated").mkdir(parents=True)
    (bad / "truncated" / "run.json").write_text('{"task": ')
    (bad / "early").mkdir()
    (bad / "early" / "run.json").write_text(json_mod.dumps({"stages": [{"name": "perceive", "dir": str(tmp_path)}]}))
    shutil.copytree(run_dir, bad / "cleaned")
    record = json_mod.loads((bad / "cleaned" / "run.json").read_text())
    for stage in record["stages"]:
        stage["dir"] = str(tmp_path / "gone" / stage["name"])
    (bad / "cleaned" / "run.json").write_text(json_mod.dumps(record))
    assert viewer.main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert "truncated/run.json: unreadable run record" in err
    assert "early/run.json: no force map in this run" in err
    assert "cleaned/run.json: its artifacts cannot be read" in err
    assert "no run with a force map to view" in err and "Traceback" not in err
    assert viewer.main([str(run_dir)]) == 0


def test_viewer_command_line_gives_usage_and_refuses_a_missing_folder(tmp_path, capsys):
    with pytest.raises(SystemExit) as shown:
        viewer.main(["--help"])
    assert shown.value.code == 0 and "RUN_OR_SWEEP_DIR" in capsys.readouterr().out
    with pytest.raises(SystemExit) as none:
        viewer.main([])
    assert none.value.code == 2
    assert viewer.main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.strip().endswith("no such folder (expected a run or sweep folder)")
