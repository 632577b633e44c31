"""The cached stage workflow: invalidation, early cut-off, atomicity, races, damage (issue 2).

Stand-in stages carry the dependency declarations of DESIGN §1 and write files derived only from
what they read, so the tests check the mechanism, not the physics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import types
import warnings
from pathlib import Path

import pytest

from stages.errors import UserError
from stages.store import ArtifactStore, sha256_file
from stages.workflow import Stage, run_pipeline

REPO = Path(__file__).resolve().parents[1]

# name: (reads, config keys) — the table of DESIGN §1
DECLARED = {
    "perceive": ((), ("object", "perceive", "symmetry")),
    "asset": (("perceive",), ("material", "asset")),
    "forcemap": (("perceive", "asset"), ("forcemap", "material", "symmetry")),
    "candidates": (("perceive", "asset"), ("hand", "candidates", "material.friction_static")),
    # select also plans the approach of the grasps it would pick with the grip stage's planner
    # (select.approach_check): the collision model and the planner's settings (beyond DESIGN §1)
    "select": (("candidates", "forcemap", "asset"),
               ("select", "task.action", "task.lambda", "hand", "grip.sim",
                *(f"grip.approach.{k}" for k in ("directions", "retreat_m", "backoff_fractions",
                                                 "open_fractions", "samples", "clearance_m",
                                                 "collision_tolerance_m", "max_penetration_m",
                                                 "ik_iterations", "planner")),
                "grip.contact.planned_tolerance_m", "grip.impedance.ik_damping_m")),
    "grip": (("select", "candidates", "forcemap", "asset"), ("grip", "hand", "task.lambda")),
}


def standin(name: str, reads, config, ignore_key: str | None = None):
    """A stage module writing ``out.json`` = its config view + its upstream files' hashes.

    ``ignore_key`` is read (so it is in the key) but does not change the bytes written, to
    exercise early cut-off.
    """
    module = types.ModuleType(f"standin_{name}")
    module.STAGE = Stage(name=name, reads=reads, config=config, code_version=1, writes=("out.json",))

    def run(ctx):
        from omegaconf import OmegaConf

        view = OmegaConf.to_container(ctx.cfg)
        if ignore_key:
            node = view
            *parents, leaf = ignore_key.split(".")
            for part in parents:
                node = node[part]
            node.pop(leaf, None)
        upstream = {r: sha256_file(ctx.input(r, "out.json")) for r in reads}
        (ctx.out / "out.json").write_text(json.dumps({"cfg": view, "up": upstream}, sort_keys=True))
        return {"stage": name}

    module.run = run
    return module


def pipeline(ignore: dict[str, str] | None = None):
    ignore = ignore or {}
    return [standin(n, r, c, ignore.get(n)) for n, (r, c) in DECLARED.items()]


def statuses(records) -> dict[str, str]:
    return {r.name: r.status for r in records}


def computed(records) -> set[str]:
    return {r.name for r in records if r.status == "computed"}


BASE = ["object=paper_cup", "mode=default", "++forcemap.probe_param=1"]


@pytest.mark.parametrize(
    "change, expected",
    [
        ([], set()),
        (["mode=firmly"], {"select", "grip"}),
        (["mode.lambda=0.4"], {"select", "grip"}),
        (["action=hand_over"], {"select", "grip"}),  # grip reads the selection
        (["material=pet"], {"asset", "forcemap", "candidates", "select", "grip"}),
        (["object=glass_goblet"], set(DECLARED)),
        (["++forcemap.probe_param=2"], {"forcemap", "select", "grip"}),
        (["grip.condition=over"], {"grip"}),
        (["grip.approach.samples=10"], {"select", "grip"}),   # select's approach check plans with it
        (["grip.approach.duration_s=3"], {"grip"}),           # ... but does not execute it
    ],
)
def test_invalidation_matrix(tmp_path, compose, change, expected):
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE), pipeline(), store)
    assert computed(first) == set(DECLARED)
    again = run_pipeline(compose(BASE + change), pipeline(), store)
    assert computed(again) == expected
    assert all(s == "reused" for n, s in statuses(again).items() if n not in expected)


def test_identical_bytes_upstream_leaves_downstream_reused(tmp_path, compose):
    """Early cut-off: perceive reruns for a parameter that does not change its output bytes."""
    store = ArtifactStore(tmp_path / "art")
    stages = pipeline(ignore={"perceive": "perceive.unused"})
    run_pipeline(compose(BASE + ["++perceive.unused=1"]), stages, store)
    records = run_pipeline(compose(BASE + ["++perceive.unused=2"]), stages, store)
    assert statuses(records)["perceive"] == "computed"
    assert computed(records) == {"perceive"}


def test_material_never_recomputes_geometry(tmp_path, compose):
    store = ArtifactStore(tmp_path / "art")
    run_pipeline(compose(BASE), pipeline(), store)
    for material in ("pet", "pp", "soda_lime_glass"):
        records = run_pipeline(compose(BASE + [f"material={material}"]), pipeline(), store)
        assert statuses(records)["perceive"] == "reused"


def test_user_file_keyed_by_bytes_not_path(tmp_path, compose):
    module = standin("perceive", (), ("object",))
    module.STAGE = Stage("perceive", (), ("object",), 1, ("out.json",), user_files=("object.path",))
    store = ArtifactStore(tmp_path / "art")
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    a.write_text("v 0 0 0\n")
    b.write_text("v 0 0 0\n")
    first = run_pipeline(compose(BASE + [f"++object.path={a}"]), [module], store)
    same_bytes = run_pipeline(compose(BASE + [f"++object.path={b}"]), [module], store)
    assert statuses(first)["perceive"] == "computed"
    assert statuses(same_bytes)["perceive"] == "reused"
    b.write_text("v 1 0 0\n")
    edited = run_pipeline(compose(BASE + [f"++object.path={b}"]), [module], store)
    assert statuses(edited)["perceive"] == "computed"


def test_run_only_keys_reach_the_stage_but_not_its_key(tmp_path, compose):
    seen = []
    module = types.ModuleType("standin_run_only")
    module.STAGE = Stage("perceive", (), ("object",), 1, ("out.json",), run_only=("progress",))

    def run(ctx):
        seen.append(ctx.cfg.progress)
        (ctx.out / "out.json").write_text("{}")

    module.run = run
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE + ["progress=false"]), [module], store)
    again = run_pipeline(compose(BASE + ["progress=true"]), [module], store)
    assert seen == [False]
    assert statuses(first)["perceive"] == "computed" and statuses(again)["perceive"] == "reused"


def test_model_files_are_keyed_by_their_bytes(tmp_path, compose):
    hand = tmp_path / "robot.xml"
    hand.write_text("<mujoco/>")
    module = standin("perceive", (), ("object",))
    module.STAGE = Stage("perceive", (), ("object",), 1, ("out.json",),
                         model_files=lambda: {"robot.xml": hand})
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE), [module], store)
    same = run_pipeline(compose(BASE), [module], store)
    hand.write_text("<mujoco model='another hand'/>")
    changed = run_pipeline(compose(BASE), [module], store)
    assert [statuses(r)["perceive"] for r in (first, same, changed)] == ["computed", "reused", "computed"]
    assert changed[0].key != first[0].key


def test_damaged_artifact_is_detected_and_recomputed(tmp_path, compose, caplog):
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE), pipeline(), store)
    victim = Path(next(r.dir for r in first if r.name == "forcemap")) / "out.json"
    victim.write_text("tampered")
    records = run_pipeline(compose(BASE), pipeline(), store)
    assert statuses(records)["forcemap"] == "computed"
    assert "forcemap" in caplog.text and "altered" in caplog.text
    assert json.loads(victim.read_text())["cfg"]  # the rebuilt file, verified again
    # a missing file is caught the same way
    victim.unlink()
    assert statuses(run_pipeline(compose(BASE), pipeline(), store))["forcemap"] == "computed"


def test_dry_run_reports_without_running(tmp_path, compose):
    store = ArtifactStore(tmp_path / "art")
    dry = run_pipeline(compose(BASE), pipeline(), store, dry_run=True)
    assert statuses(dry)["perceive"] == "would-compute"
    assert not any(store.root.glob("perceive/*/manifest.json"))
    run_pipeline(compose(BASE), pipeline(), store)
    dry = run_pipeline(compose(BASE + ["mode=gently"]), pipeline(), store, dry_run=True)
    assert statuses(dry) == {"perceive": "would-reuse", "asset": "would-reuse",
                             "forcemap": "would-reuse", "candidates": "would-reuse",
                             "select": "would-compute", "grip": "pending"}


def test_a_dry_run_leaves_a_damaged_artifact_for_the_run_to_recompute(tmp_path, compose):
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE), pipeline(), store)
    folder = Path(next(r.dir for r in first if r.name == "forcemap"))
    (folder / "out.json").write_text("tampered")
    dry = run_pipeline(compose(BASE), pipeline(), store, dry_run=True)
    assert statuses(dry)["forcemap"] == "would-compute" and folder.is_dir()
    assert statuses(run_pipeline(compose(BASE), pipeline(), store))["forcemap"] == "computed"


def test_a_short_run_keeps_the_references_of_the_stages_it_did_not_reach(tmp_path):
    """until= is one configuration with the full run: its references merge, per stage, so a
    later clean keeps what the full run built; a rebuilt stage replaces its own reference."""
    from stages.clean import unreachable

    store = ArtifactStore(tmp_path / "art")
    for stage, key in (("perceive", "p1"), ("asset", "a1"), ("asset", "a0")):
        store.build(stage, key, lambda tmp: (tmp / "f").write_text("x") and {})
    store.record_refs("cfg", {"perceive": "p1", "asset": "a1"})
    store.record_refs("cfg", {"perceive": "p1"})                      # python run.py until=perceive
    assert store.reachable() == {("perceive", "p1"), ("asset", "a1")}
    assert [p.name for p in unreachable(store, None)] == ["a0"]
    store.record_refs("cfg", {"perceive": "p2"})
    assert store.reachable() == {("perceive", "p2"), ("asset", "a1")}


def test_clean_refuses_while_a_pipeline_holds_the_store(tmp_path, capsys):
    """A running job's finished upstream artifacts are not yet in its references: clean waits."""
    from stages.clean import main as clean_main

    store = ArtifactStore(tmp_path / "art")
    store.build("perceive", "p1", lambda tmp: (tmp / "f").write_text("x") and {})   # no refs yet
    with store.in_use():
        assert clean_main(["--root", str(store.root)]) == 2
        assert "in use" in capsys.readouterr().err
        assert store.folder("perceive", "p1").is_dir()
    assert clean_main(["--root", str(store.root)]) == 0
    assert not store.folder("perceive", "p1").exists()


def test_clean_leaves_a_build_in_progress_alone(tmp_path):
    """A *.tmp-* folder whose key a process holds locked is being built: not an interrupted one."""
    import threading

    from stages.clean import unreachable

    store = ArtifactStore(tmp_path / "art")
    started, release, seen = threading.Event(), threading.Event(), []

    def write(tmp):
        (tmp / "f").write_text("x")
        started.set()
        release.wait(10)
        return {}

    builder = threading.Thread(target=store.build, args=("stage", "k1", write))
    builder.start()
    try:
        assert started.wait(10)
        seen = [p.name for p in unreachable(store, None)]
    finally:
        release.set()
        builder.join()
    assert not any(".tmp-" in name for name in seen)
    (store.root / "stage" / "k9.tmp-1-dead").mkdir()                  # interrupted: nobody holds k9
    assert "k9.tmp-1-dead" in [p.name for p in unreachable(store, None)]


def test_until_stops_after_the_named_stage(tmp_path, compose):
    records = run_pipeline(compose(BASE), pipeline(), ArtifactStore(tmp_path / "art"), until="forcemap")
    assert [r.name for r in records] == ["perceive", "asset", "forcemap"]


def test_every_stage_checks_its_settings_before_any_stage_computes(tmp_path, compose):
    stages, seen = pipeline(), []

    def refuse(cfg):                       # the last stage's check, on the view its run would get
        seen.append(sorted(cfg))
        raise UserError(f"grip.condition={cfg.grip.condition}: expected one of ...")

    stages[-1].check = refuse
    store = ArtifactStore(tmp_path / "art")
    with pytest.raises(UserError, match="grip.condition=adaptive"):
        run_pipeline(compose(BASE), stages, store)
    assert seen == [["grip", "hand", "task"]]
    assert not list((tmp_path / "art").glob("*/*/manifest.json"))     # not even perceive ran
    records = run_pipeline(compose(BASE), stages, store, until="select")   # grip's check not reached
    assert computed(records) == set(DECLARED) - {"grip"}


# -- processes ----------------------------------------------------------------------------------
BUILD_SCRIPT = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, {repo!r})
    from pathlib import Path
    from stages.store import ArtifactStore
    root, marker, sleep_s = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3])
    def write(tmp):
        with open(marker, "a") as f:
            f.write(f"{{os.getpid()}}\\n")
        (tmp / "a.bin").write_bytes(b"x" * 1000)
        time.sleep(sleep_s)
        (tmp / "b.bin").write_bytes(b"y" * 1000)
        return {{}}
    art, computed = ArtifactStore(root).build("stage", "k1", write)
    print("computed" if computed else "reused", art.path)
""")


def _spawn(tmp_path, sleep_s: float) -> subprocess.Popen:
    script = tmp_path / "build.py"
    script.write_text(BUILD_SCRIPT.format(repo=str(REPO)))
    return subprocess.Popen([sys.executable, str(script), str(tmp_path / "art"),
                             str(tmp_path / "marker"), str(sleep_s)],
                            stdout=subprocess.PIPE, text=True)


def test_a_user_file_that_is_a_folder_or_unreadable_is_refused_naming_it(tmp_path, monkeypatch):
    """Hashing the file for the stage's key would raise IsADirectoryError or PermissionError."""
    from omegaconf import OmegaConf

    from stages import workflow
    from stages.workflow import user_file_paths

    stage = Stage(name="perceive", reads=(), config=("object",), code_version=1, writes=(),
                  user_files=("object.path",))
    cfg = OmegaConf.create({"object": {"path": str(tmp_path)}})
    with pytest.raises(UserError, match=r"^object.path=.*: a folder \(expected a file\)$"):
        user_file_paths(stage, cfg)
    (tmp_path / "cup.stl").write_bytes(b"solid")
    cfg = OmegaConf.create({"object": {"path": str(tmp_path / "cup.stl")}})
    assert user_file_paths(stage, cfg) == {"object.path": tmp_path / "cup.stl"}
    monkeypatch.setattr(workflow.os, "access", lambda path, mode: False)   # root reads a chmod-0 file
    with pytest.raises(UserError, match=r"cup.stl: not readable by this user \(expected a readable file\)$"):
        user_file_paths(stage, cfg)


def test_a_failed_build_leaves_no_folder_behind_but_keeps_the_stage_s_other_artifacts(tmp_path):
    """A stage that raises leaves neither its temporary folder nor an empty stage folder (a bad
    input found only in the file it reads must leave artifacts/ as it was); a folder that holds
    another artifact of the stage stays."""
    store = ArtifactStore(tmp_path / "art")

    def fail(tmp):
        (tmp / "half.bin").write_bytes(b"x")
        raise UserError("object.path=bad.glb: expected a mesh")

    with pytest.raises(UserError):
        store.build("stage", "k1", fail)
    assert not (tmp_path / "art" / "stage").exists()
    def succeed(tmp):
        (tmp / "a.bin").write_bytes(b"a")
        return {}

    store.build("stage", "k2", succeed)
    with pytest.raises(UserError):
        store.build("stage", "k1", fail)
    assert [p.name for p in (tmp_path / "art" / "stage").iterdir()] == ["k2"]


def test_a_build_survives_another_keys_failure_removing_the_empty_stage_folder(tmp_path, monkeypatch):
    """Between the stage folder's mkdir and the build folder's, a failed build of another key may
    remove the (then empty) stage folder: the build makes both again."""
    import pathlib

    real_mkdir, calls = pathlib.Path.mkdir, []

    def racing_mkdir(self, *args, **kwargs):
        if ".tmp-" in self.name:
            calls.append(self.name)
            if len(calls) == 1:               # as if the stage folder vanished under us
                raise FileNotFoundError(self)
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "mkdir", racing_mkdir)
    store = ArtifactStore(tmp_path / "art")
    def write(tmp):
        (tmp / "a.bin").write_bytes(b"a")
        return {}

    art, computed = store.build("stage", "k1", write)
    assert computed and (art.path / "a.bin").read_bytes() == b"a" and len(calls) >= 2


def test_sigkill_mid_write_leaves_nothing_complete(tmp_path):
    proc = _spawn(tmp_path, sleep_s=30)
    deadline = time.time() + 20
    while not (tmp_path / "marker").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    store = ArtifactStore(tmp_path / "art")
    assert store.lookup("stage", "k1") is None
    assert not (tmp_path / "art" / "stage" / "k1").exists()
    assert list((tmp_path / "art" / "stage").glob("k1.tmp-*"))  # the half-written build, never read
    rerun = _spawn(tmp_path, sleep_s=0)
    out, _ = rerun.communicate(timeout=60)
    assert rerun.returncode == 0 and out.startswith("computed")
    assert store.lookup("stage", "k1") is not None


def test_two_processes_racing_for_one_key_build_once(tmp_path):
    procs = [_spawn(tmp_path, sleep_s=1.0) for _ in range(2)]
    outs = [p.communicate(timeout=60)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert sorted(o.split()[0] for o in outs) == ["computed", "reused"]
    assert len((tmp_path / "marker").read_text().split()) == 1
    art = ArtifactStore(tmp_path / "art").lookup("stage", "k1")
    assert art is not None and set(art.manifest["files"]) == {"a.bin", "b.bin"}


def test_timings_stay_out_of_the_hashed_files(tmp_path, compose):
    """Two builds of one stage that differ only in their timings write identical bytes."""
    module = standin("perceive", (), ("object",))
    inner = module.run

    def run_with_timing(ctx):
        return {**inner(ctx), "seconds_work": time.perf_counter()}

    module.run = run_with_timing
    store = ArtifactStore(tmp_path / "art")
    first = run_pipeline(compose(BASE), [module], store)[0]
    assert "seconds_work" in first.result and first.result["stage"] == "perceive"
    result_file = Path(first.dir) / "result.json"
    assert "seconds_work" not in json.loads(result_file.read_text())
    second = run_pipeline(compose(BASE), [module], ArtifactStore(tmp_path / "art2"))[0]
    assert (Path(second.dir) / "result.json").read_bytes() == result_file.read_bytes()


def test_the_manifest_names_the_machine_that_built_the_artifact(tmp_path, compose, monkeypatch):
    """Each manifest records its package versions and the machine (the candidates' optimisation gives
    other grasps on another CPU); torch's kernel level only where torch was loaded, never by importing it."""
    import platform

    import numpy   # loaded, as by every real stage: the record names the SIMD targets its loops run

    from stages import cpu_vector_extension

    def manifest_of(store_dir: str) -> dict:
        record = run_pipeline(compose(BASE), [standin("perceive", (), ("object",))], ArtifactStore(tmp_path / store_dir))[0]
        return json.loads((Path(record.dir) / "manifest.json").read_text())

    monkeypatch.delitem(sys.modules, "torch", raising=False)
    manifest = manifest_of("art")
    assert manifest["platform"]["machine"] == platform.machine()
    assert manifest["platform"]["python"] == platform.python_version()
    assert manifest["platform"]["cpu"]
    assert "torch_cpu_capability" not in manifest["platform"] and "torch" not in sys.modules
    assert manifest["versions"]["numpy"]
    assert manifest["platform"]["cpu_vector_extension"] == cpu_vector_extension()
    simd = manifest["platform"]["numpy_simd"]
    assert isinstance(simd, list) and set(simd) <= set(numpy._core._multiarray_umath.__cpu_dispatch__)

    class FakeTorch:  # a stage that loaded torch: its kernel level is recorded
        class backends:
            class cpu:
                @staticmethod
                def get_cpu_capability():
                    return "AVX2"

    monkeypatch.setitem(sys.modules, "torch", FakeTorch)
    manifest = manifest_of("b")
    assert manifest["platform"]["torch_cpu_capability"] == "AVX2"


def test_real_stage_declarations_follow_the_design():
    """The real stages declare what DESIGN §1 says they read (so the matrix above holds for them)."""
    from stages.pipeline import PIPELINE
    from stages.workflow import load_stage

    declared = {name: load_stage(name)[0] for name in PIPELINE}
    assert list(declared) == list(DECLARED)
    for name, stage in declared.items():
        reads, config = DECLARED[name]
        assert stage.name == name and stage.reads == reads
        assert set(stage.config) == set(config), name
    assert not any(k.startswith("material") for k in declared["perceive"].config)
    assert {"object.path", "object.image", "object.mask"} <= set(declared["perceive"].user_files)
    # the stages that simulate the Shadow Hand are keyed by its MJCF and meshes, not only its config
    from stages.shadow_hand import hand_model_files

    hand_stages = {n for n, s in declared.items() if s.model_files is not None}
    assert hand_stages == {"candidates", "select", "grip"}
    files = hand_model_files()
    assert "robot.xml" in files and any(name.endswith(".stl") for name in files)
    assert declared["candidates"].run_only == ("progress",)


def test_pin_cpu_kernels_sets_the_pins_only_on_x86_64_with_avx2_and_keeps_a_users_value(monkeypatch):
    """The pin is set on an x86-64 CPU with AVX2 + FMA, left unset elsewhere (an ARM machine, an x86
    CPU without AVX2), and never overrides a value already in the environment."""
    import stages

    def settings_on(machine, has_avx2, preset=None):
        for name in stages.PINNED_KERNELS:
            monkeypatch.delenv(name, raising=False)
        for name, value in (preset or {}).items():
            monkeypatch.setenv(name, value)
        monkeypatch.setattr(stages.platform, "machine", lambda: machine)
        monkeypatch.setattr(stages, "_cpu_has", lambda *flags: has_avx2)
        with warnings.catch_warnings():   # numpy and torch are loaded here: the pin warns it is late
            warnings.simplefilter("ignore", RuntimeWarning)
            stages.pin_cpu_kernels()
        return stages.kernel_settings()

    assert settings_on("x86_64", True) == stages.PINNED_KERNELS
    assert settings_on("x86_64", False) == {}
    assert settings_on("aarch64", True) == {}
    assert settings_on("x86_64", True, {"MKL_CBWR": "COMPATIBLE"}) == {**stages.PINNED_KERNELS,
                                                                        "MKL_CBWR": "COMPATIBLE"}


def environment_without_pin() -> dict[str, str]:
    """This process's environment less the :data:`stages.PINNED_KERNELS` variables, for a fresh
    process that imports stages as a user's program would."""
    from stages import PINNED_KERNELS

    return {k: v for k, v in os.environ.items() if k not in PINNED_KERNELS}


def test_importing_stages_after_numpy_warns_that_its_code_path_is_not_pinned():
    """A program that loads numpy before stages gets a RuntimeWarning naming numpy (numpy read its
    CPU settings as it loaded, so the pin cannot reach it); importing stages first warns of nothing,
    and neither does a late import where the user set the variables or the pin does not apply."""
    from stages import PINNED_KERNELS, kernels_pinnable

    clean = environment_without_pin()

    def warnings_of(imports: str, env: dict) -> str:
        return subprocess.run([sys.executable, "-W", "always", "-c", imports], cwd=REPO, env=env,
                              check=True, capture_output=True, text=True).stderr

    late = warnings_of("import numpy, stages", clean)
    if kernels_pinnable():
        assert "RuntimeWarning" in late and "imported after numpy" in late and "torch" not in late
    else:
        assert "RuntimeWarning" not in late
    assert "RuntimeWarning" not in warnings_of("import stages, numpy", clean)
    assert "RuntimeWarning" not in warnings_of("import numpy, stages", {**clean, **PINNED_KERNELS})


def test_importing_stages_pins_cpu_kernels_before_torch_and_numpy_load():
    """Importing ``stages`` in a fresh process sets the pin before torch and numpy load, so torch runs
    its AVX2 kernels and numpy none of its AVX-512 loops even on an AVX-512 CPU (on a CPU the pin
    does not apply, nothing is set); a value the user set is kept; the manifest's platform record
    names the settings."""
    from stages import PINNED_KERNELS, cpu_vector_extension, kernels_pinnable

    pinned = kernels_pinnable()
    expected = dict(PINNED_KERNELS) if pinned else {}
    clean = environment_without_pin()
    probe = ("import json, os, stages, torch, numpy; from stages.workflow import platform_record; "
             "print(json.dumps([stages.kernel_settings(), str(torch.backends.cpu.get_cpu_capability()), "
             "platform_record()['kernels'], platform_record()['numpy_simd']]))")
    run = lambda env: json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, check=True,
                                                capture_output=True, text=True).stdout)
    settings, capability, recorded, numpy_simd = run(clean)
    assert settings == expected and recorded == expected
    if pinned:   # on an AVX-512 CPU too: torch's AVX2 kernels, none of numpy's AVX-512 loops
        assert capability == "AVX2"
        assert "X86_V3" in numpy_simd
        assert not set(numpy_simd) & set(PINNED_KERNELS["NPY_DISABLE_CPU_FEATURES"].split())
    settings, _, recorded, _ = run({**clean, "MKL_CBWR": "COMPATIBLE"})
    assert settings["MKL_CBWR"] == "COMPATIBLE" and recorded["MKL_CBWR"] == "COMPATIBLE"
    if cpu_vector_extension() == "avx512f":   # the user's empty value is kept: numpy's AVX-512 loops run
        *_, numpy_simd = run({**clean, "NPY_DISABLE_CPU_FEATURES": ""})
        assert "X86_V4" in numpy_simd
