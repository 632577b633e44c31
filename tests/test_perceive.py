"""The perceive stage: built-in models, user meshes (clean-up, frame, units) and images."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from conftest import CONF_DIR, compose_config
from stages import objects, perceive
from stages.errors import UserError
from stages.workflow import Context, select_config

PAPER_MASS_G = {"paper_cup": 7.6, "plastic_cup": 1.9, "glass_goblet": 155.0}


def object_conf(name: str, **overrides):
    """conf/object/<name>.yaml as the stage sees it (the defaults list is Hydra's, not ours)."""
    node = OmegaConf.load(CONF_DIR / "object" / f"{name}.yaml")
    node.pop("defaults")
    return OmegaConf.merge(node, overrides)


def perceive_conf(**overrides):
    return OmegaConf.merge(OmegaConf.load(CONF_DIR / "perceive" / "default.yaml"), overrides)


def run_stage(tmp_path: Path, name: str, user_paths: dict | None = None, **object_overrides):
    """Run the stage through a Context, as the workflow does (each user file named in the config
    too, ``object.path`` and the like); returns (result, object.json)."""
    named = {key.removeprefix("object."): str(path) for key, path in (user_paths or {}).items()}
    cfg = OmegaConf.create({"object": object_conf(name, **{**named, **object_overrides}),
                            "perceive": perceive_conf(),
                            "symmetry": OmegaConf.load(CONF_DIR / "symmetry" / "default.yaml")})
    OmegaConf.set_readonly(cfg, True)
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    ctx = Context(stage=perceive.STAGE, cfg=cfg, out=out, upstream={},
                  user_paths={k: Path(v) for k, v in (user_paths or {}).items()})
    result = perceive.run(ctx)
    return result, json.loads((out / "object.json").read_text())


def default_density(name: str) -> float:
    """Density of the object's own material: the first line of its defaults list."""
    text = (CONF_DIR / "object" / f"{name}.yaml").read_text()
    material = text.split("/material@_global_.material:")[1].split()[0]
    return float(OmegaConf.load(CONF_DIR / "material" / f"{material}.yaml").density_kg_m3)


def built_in_surface(name: str, segments: int = 96):
    """(mesh, meridian) of a built-in model, revolved coarser for quick mesh tests."""
    meridian = objects.PARAMETRIC_MODELS[object_conf(name).model](object_conf(name), 0.001, 24)
    return trimesh.Trimesh(*objects.revolve(meridian, segments), process=False), meridian


@pytest.fixture(scope="module")
def built_ins(tmp_path_factory):
    runs = {}
    for name in PAPER_MASS_G:
        result, info = run_stage(tmp_path_factory.mktemp(name), name)
        runs[name] = (result, info)
    return runs


# --------------------------------------------------------------------------------------------
# Built-in models
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(PAPER_MASS_G))
def test_built_in_mass_from_density_and_volume(built_ins, name):
    result, info = built_ins[name]
    mass_g = info["volume_m3"] * default_density(name) * 1000
    assert mass_g == pytest.approx(PAPER_MASS_G[name], rel=0.10)
    assert info["watertight"] and result["watertight"]
    assert result["volume_m3"] == info["volume_m3"]
    assert 20_000 < result["faces"] <= 150_000


def test_another_material_scales_the_mass_and_leaves_perceive_alone(built_ins):
    glass, pet = compose_config(["object=glass_goblet"]), \
        compose_config(["object=glass_goblet", "material=pet"])
    # perceive's cache key depends on exactly this view: identical, so never recomputed
    assert select_config(glass, perceive.STAGE.config) == select_config(pet, perceive.STAGE.config)
    volume = built_ins["glass_goblet"][1]["volume_m3"]
    ratio = (volume * pet.material.density_kg_m3) / (volume * glass.material.density_kg_m3)
    assert ratio == pytest.approx(1350.0 / 2500.0)
    assert volume * pet.material.density_kg_m3 * 1000 == pytest.approx(155.0 * 1350 / 2500, rel=0.1)


def test_cup_dimensions_and_zones(built_ins):
    for name, (height, top, bottom) in {"paper_cup": (0.092, 0.080, 0.056),
                                        "plastic_cup": (0.080, 0.070, 0.046)}.items():
        info = built_ins[name][1]
        assert info["height_m"] == pytest.approx(height, abs=1e-9)
        assert 2 * info["max_radius_m"] == pytest.approx(top, abs=1e-9)
        profile = np.array([[z, ro, np.nan if ri is None else ri] for z, ro, ri in info["profile"]])
        assert 2 * profile[0, 1] == pytest.approx(bottom, abs=3e-4)          # at z = 0.5 mm
        mid = profile[np.argmin(np.abs(profile[:, 0] - height / 2))]
        slope = (top - bottom) / 2 / height
        assert (mid[1] - mid[2]) / np.hypot(1, slope) == pytest.approx(info["wall_thickness_m"],
                                                                      rel=0.05)
        assert set(info["zones"]) == {"rim", "wall", "base"}
        spans = sorted(info["zones"].values())
        assert spans[0][0] == 0 and spans[-1][1] == pytest.approx(height)
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))         # no gaps
        assert info["axisymmetric"] and info["source"] == "parametric"
    paper = built_ins["paper_cup"][1]
    assert 0.3e-3 <= paper["wall_thickness_m"] <= 0.45e-3
    assert built_ins["plastic_cup"][1]["wall_thickness_m"] == pytest.approx(0.1e-3, rel=0.2)
    # the recessed bottom: below the disc the section is a ring (skirt), not solid
    low = [row for row in paper["profile"] if row[0] < paper["dimensions"]["base_recess_m"]]
    assert low and all(row[2] is not None for row in low)


def test_goblet_dimensions_and_zones(built_ins):
    info = built_ins["glass_goblet"][1]
    assert info["height_m"] == pytest.approx(0.175)
    assert 2 * info["max_radius_m"] == pytest.approx(0.085, abs=1e-4)
    profile = {round(z, 4): (ro, ri) for z, ro, ri in info["profile"]}
    assert 2 * profile[0.0025][0] == pytest.approx(0.076)                  # foot
    assert 2 * profile[0.0405][0] == pytest.approx(0.010) and profile[0.0405][1] is None  # solid stem
    bowl = [(ro, ri) for z, (ro, ri) in profile.items() if 0.09 < z < 0.17]
    assert all(ri is not None for _, ri in bowl)                           # hollow bowl
    floor = min(z for z, (_, ri) in profile.items() if ri is not None)
    assert floor - 0.070 == pytest.approx(0.004, abs=1e-3)                 # 4 mm bowl bottom
    assert info["wall_thickness_m"] == 0.0015
    assert info["zones"] == {"foot": [0.0, 0.005], "stem": [0.005, 0.07], "bowl": [0.07, 0.175]}


def test_glb_round_trip_and_deterministic_bytes(built_ins, tmp_path):
    result, info = run_stage(tmp_path, "plastic_cup")
    glb = tmp_path / "out" / "object.glb"
    loaded = trimesh.load(glb, force="mesh", process=False)
    assert loaded.is_watertight
    assert loaded.volume == pytest.approx(info["volume_m3"], rel=1e-4)
    assert loaded.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)            # base at z = 0
    assert np.allclose(loaded.bounds[0, :2], -loaded.bounds[1, :2], atol=1e-6)  # axis on z
    first = glb.read_bytes(), (tmp_path / "out" / "object.json").read_bytes()
    run_stage(tmp_path, "plastic_cup")
    assert first == (glb.read_bytes(), (tmp_path / "out" / "object.json").read_bytes())
    assert set(result) == {"name", "source", "height_m", "volume_m3", "faces", "watertight"}


# --------------------------------------------------------------------------------------------
# User meshes
# --------------------------------------------------------------------------------------------

def mesh_run(tmp_path, path, **overrides):
    return run_stage(tmp_path, "mesh", {"object.path": path}, path=str(path), **overrides)


def read_glb(tmp_path) -> trimesh.Trimesh:
    return trimesh.load(tmp_path / "out" / "object.glb", force="mesh", process=False)


def assert_same_cup(mesh: trimesh.Trimesh, reference: trimesh.Trimesh, tol_m: float):
    """mesh is the reference cup in its object frame: axis on z, base at 0, rim up."""
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
    assert mesh.bounds[1, 2] == pytest.approx(reference.bounds[1, 2], abs=tol_m)
    r = np.linalg.norm(mesh.vertices[:, :2], axis=1)
    z = mesh.vertices[:, 2]
    wall = (z > 0.03) & (z < 0.06) & (r > np.percentile(r[(z > 0.03) & (z < 0.06)], 50))
    xy = mesh.vertices[wall, :2]
    center = (xy.max(axis=0) + xy.min(axis=0)) / 2
    assert np.linalg.norm(center) < tol_m                                  # axis through the body
    widest = z[r > r.max() - 1e-4]
    assert widest.min() > 0.8 * z.max()                                    # the rim bead is up


@pytest.mark.parametrize("gap_m, warned", [(0.10, True), (-0.01, False)])
def test_bodies_that_lie_apart_are_kept_with_a_warning(tmp_path, caplog, gap_m, warned):
    """Two equal 5 cm cubes: apart, they are one rigid object only by the file's say-so (a scene, or
    parts shifted in export), so perceive warns; overlapping, they may be one object's parts."""
    a, b = trimesh.creation.box([0.05] * 3), trimesh.creation.box([0.05] * 3)
    b.apply_translation([0.05 + gap_m, 0.0, 0.0])
    path = tmp_path / "two.stl"
    trimesh.util.concatenate([a, b]).export(path)
    with caplog.at_level("WARNING", logger="stages.perceive"):
        _, info = mesh_run(tmp_path, path, scale=1.0)
    assert info["cleanup"]["components_dropped"] == 0
    assert ("2 bodies kept, in 2 groups that lie apart" in caplog.text) is warned
    assert perceive.separate_groups([a.bounds, b.bounds]) == (2 if warned else 1)


def test_rescaled_offcentre_y_up_holed_mesh_comes_back_in_the_object_frame(tmp_path, caplog):
    reference, _ = built_in_surface("paper_cup")
    vertices = reference.vertices[:, [0, 2, 1]] * [1, 1, -1]               # y up
    vertices = vertices * 100 + [3.0, 5.0, -2.0]                           # centimetres, off-centre
    centers = reference.triangles_center
    hole = np.linalg.norm(centers - [0.0335, 0.0, 0.05], axis=1) < 0.003   # punched through the wall
    debris = trimesh.creation.icosphere(1, 0.1)
    debris.apply_translation([30.0, 0.0, 0.0])                             # a sliver far away
    scan = trimesh.util.concatenate(
        [trimesh.Trimesh(vertices, reference.faces[~hole], process=False), debris])
    assert not scan.is_watertight
    path = tmp_path / "scan.ply"
    scan.export(path)
    result, info = mesh_run(tmp_path, path)
    mesh = read_glb(tmp_path)
    assert "lie apart" not in caplog.text                                   # the debris was dropped
    assert info["units"] == "cm" and info["scale"] == 0.01
    assert info["cleanup"]["holes_filled"] == 2 and info["cleanup"]["components_dropped"] == 1
    assert result["watertight"] and mesh.is_watertight
    assert info["volume_m3"] == pytest.approx(reference.volume, rel=0.01)
    assert info["axisymmetric"] and info["source"] == "mesh"
    assert np.allclose(info["up"], [0, 1, 0], atol=1e-3) or np.allclose(info["up"], [0, -1, 0], atol=1e-3)
    assert_same_cup(mesh, reference, 1e-4)
    # the recorded transform takes the file's vertices to the object frame
    transform = np.array(info["transform"])
    moved = scan.vertices[: len(vertices)] @ transform[:3, :3].T + transform[:3, 3]
    assert moved[:, 2].min() == pytest.approx(0.0, abs=1e-6)


def test_scale_and_up_overrides(tmp_path):
    reference, _ = built_in_surface("plastic_cup")
    vertices = reference.vertices[:, [2, 0, 1]] * 1000 + [10.0, 0.0, 0.0]  # mm, x up
    path = tmp_path / "cup.obj"
    trimesh.Trimesh(vertices, reference.faces, process=False).export(path)
    result, info = mesh_run(tmp_path, path, scale=0.001, up="x")
    assert info["units"] == "given" and info["up"] == pytest.approx([1.0, 0.0, 0.0])
    assert_same_cup(read_glb(tmp_path), reference, 1e-4)
    result, info = mesh_run(tmp_path, path)                                # detected: 80 units → mm
    assert info["units"] == "mm" and info["height_m"] == pytest.approx(0.080, abs=1e-5)
    with pytest.raises(UserError, match="object.up=w"):
        mesh_run(tmp_path, path, up="w")
    result, info = mesh_run(tmp_path, path, scale="mm")                   # a unit name
    assert info["units"] == "mm" and info["scale"] == 0.001
    assert info["height_m"] == pytest.approx(0.080, abs=1e-5)


def test_up_is_one_optionally_signed_axis():
    assert perceive.parse_up(" +Z ") == pytest.approx([0, 0, 1])
    assert perceive.parse_up("-y") == pytest.approx([0, -1, 0])
    assert perceive.parse_up("x") == pytest.approx([1, 0, 0])
    assert perceive.parse_up(None) is None
    for bad in ("+-z", "--z", "-+x", "zz", "", "up"):
        with pytest.raises(UserError) as error:
            perceive.parse_up(bad)
        assert str(error.value) == (f"object.up={bad}: expected the file's up axis: "
                                    "x, y, z, -x, -y or -z")


@pytest.fixture(scope="module")
def box_path(tmp_path_factory):
    """A closed 50 × 50 × 80 mm box in metres (a low-poly mesh no circle fits)."""
    path = tmp_path_factory.mktemp("box") / "box.stl"
    trimesh.creation.box([0.05, 0.05, 0.08]).export(path)
    return path


@pytest.mark.parametrize("scale, message", [
    ("inch", r"object.scale=inch: expected a positive number \(file units → m\) or a unit: "
             "m, cm, mm$"),
    ([1, 2], r"object.scale=\[1, 2\]: expected a positive number .* or a unit: m, cm, mm"),
    (True, "object.scale=True: expected a positive number"),
    (-1.0, "object.scale=-1.0: expected a positive number"),
    (float("nan"), "object.scale=nan: expected a positive number"),
    (1.0e6, r"object.scale=1000000.0: makes the object 8e\+04 m across .*perceive.max_size_m"),
    (1.0e-3, r"object.scale=0.001: makes the object 8e-05 m across .*perceive.min_size_m"),
    ("km", "object.scale=km: expected .* or a unit: m, cm, mm"),
])
def test_a_bad_scale_is_a_one_line_error_naming_it(tmp_path, box_path, scale, message):
    with pytest.raises(UserError, match=f"^{message}") as error:
        mesh_run(tmp_path, box_path, scale=scale)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "out" / "object.glb").exists()


def test_a_detected_unit_that_is_not_hand_held_is_refused_naming_object_scale(tmp_path):
    path = tmp_path / "huge.stl"
    trimesh.creation.box([5.0e5, 5.0e5, 8.0e5]).export(path)              # 800 m even in mm
    with pytest.raises(UserError, match=r"^object.scale=null \(detected: mm\): makes the object "
                                        r"800 m across"):
        mesh_run(tmp_path, path)


@pytest.mark.parametrize("wall, shown", [("abc", "abc"), (-0.001, "-0.001"), (float("nan"), "nan"),
                                         (0, "0")])
def test_a_bad_mesh_wall_prior_is_refused_even_on_a_closed_mesh(tmp_path, box_path, wall, shown):
    with pytest.raises(UserError) as error:
        mesh_run(tmp_path, box_path, wall_thickness_m=wall)
    assert str(error.value) == (f"object.wall_thickness_m={shown}: "
                                "expected a positive number (metres)")
    assert not (tmp_path / "out" / "object.json").exists()


def test_object_json_holds_no_infinity_or_nan(tmp_path, box_path):
    """No circle fits a 12-triangle box: its roundness is infinite, written as null (JSON has no
    Infinity), and the box is not axisymmetric."""
    result, info = mesh_run(tmp_path, box_path)
    text = (tmp_path / "out" / "object.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    assert info["roundness"] is None and info["axisymmetric"] is False
    assert info["units"] == "m" and result["watertight"]
    assert perceive.finite_json({"a": [float("inf"), 1.5, np.float64("nan")], "b": 2, "c": True,
                                 "d": None}) == {"a": [None, 1.5, None], "b": 2, "c": True,
                                                 "d": None}


def test_bowl_axis_is_the_apart_moment_not_the_longest(tmp_path):
    s = np.linspace(0.0, 1.0, 60)
    outer = np.stack([0.03 + 0.06 * np.sin(s * np.pi / 2), 0.06 * (1 - np.cos(s * np.pi / 2))], 1)
    bowl = trimesh.Trimesh(*objects.revolve(objects.vessel_meridian(outer, 0.004, 0.005), 96))
    rotation = Rotation.from_euler("xyz", [40, 25, 70], degrees=True).as_matrix()
    path = tmp_path / "bowl.stl"
    trimesh.Trimesh(bowl.vertices @ rotation.T * 1000, bowl.faces).export(path)
    result, info = mesh_run(tmp_path, path)
    assert info["up"] == pytest.approx(rotation[:, 2], abs=1e-3)           # open end up, too
    assert result["height_m"] == pytest.approx(0.06, abs=1e-5)
    assert 2 * info["max_radius_m"] == pytest.approx(0.18, abs=1e-4)


def test_mug_with_a_handle_gets_the_body_axis(tmp_path):
    body_outer = objects.resample_polyline(np.array([[0.04, 0.0], [0.04, 0.095]]), 0.002)
    body = trimesh.Trimesh(*objects.revolve(objects.vessel_meridian(body_outer, 0.004, 0.006), 96))
    handle = trimesh.creation.torus(0.025, 0.006, major_sections=48, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.05, 0.0, 0.05])
    mug = trimesh.util.concatenate([body, handle])
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [-90, 0, 30], degrees=True).as_matrix()
    pose[:3, 3] = [0.1, -0.2, 0.05]
    mug.apply_transform(pose)
    path = tmp_path / "mug.glb"
    mug.apply_scale(1000)
    mug.export(path)
    result, info = mesh_run(tmp_path, path)
    mesh = read_glb(tmp_path)
    assert info["up"] == pytest.approx(pose[:3, 2], abs=1e-3)
    r = np.linalg.norm(mesh.vertices[:, :2], axis=1)
    body_wall = r[(np.abs(r - 0.04) < 0.002) & (mesh.vertices[:, 0] < 0)]   # away from the handle
    assert np.abs(body_wall - 0.04).max() < 2e-4                          # round about z
    assert mesh.bounds[1, 0] > 0.075 and mesh.bounds[0, 0] == pytest.approx(-0.04, abs=2e-4)
    assert result["height_m"] == pytest.approx(0.095, abs=1e-5)


def test_a_wall_thicker_than_the_object_is_narrow_is_refused(tmp_path):
    """50 mm of wall on a 50 mm-radius bowl folds the inner copy through the centre: its volume
    is far from area x thickness, and the prior is refused in one line."""
    sheet = trimesh.creation.icosphere(3, 0.05)
    sheet.update_faces(sheet.triangles_center[:, 2] < 0.0)
    sheet.remove_unreferenced_vertices()
    path = tmp_path / "sheet.stl"
    sheet.export(path)
    with pytest.raises(UserError, match=r"^object.wall_thickness_m=0.05: the wall folds through itself"):
        mesh_run(tmp_path, path, scale=1.0, wall_thickness_m=0.05)


def test_a_wall_prior_on_a_closed_mesh_is_not_recorded_as_its_wall(tmp_path, box_path):
    """A closed mesh keeps its own walls: object.json does not claim the unused prior."""
    _, info = mesh_run(tmp_path, box_path, wall_thickness_m=0.001)
    assert info["wall_thickness_m"] is None


def test_open_single_sheet_needs_a_wall_prior(tmp_path):
    sheet = trimesh.creation.icosphere(3, 0.05)
    sheet.update_faces(sheet.triangles_center[:, 2] < 0.0)                 # a hemispherical bowl
    sheet.remove_unreferenced_vertices()
    path = tmp_path / "sheet.stl"
    sheet.export(path)
    with pytest.raises(UserError, match="open.*wall_thickness_m") as error:
        mesh_run(tmp_path, path, scale=1.0)
    assert "\n" not in str(error.value)
    result, info = mesh_run(tmp_path, path, scale=1.0, wall_thickness_m=0.002)
    assert result["watertight"]
    assert info["volume_m3"] == pytest.approx(sheet.area * 0.002, rel=0.05)
    assert info["wall_thickness_m"] == 0.002


def write_obj(path: Path, vertices, faces):
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("case, message", [
    ("missing", "object.path=null: expected a mesh file"),
    ("empty", "the file is empty"),
    ("garbage", "cannot read a mesh|holds no triangles"),
    ("nan", "NaN or infinite"),
    ("flat", "flat|no volume"),
    ("points", "no triangles"),
])
def test_bad_meshes_raise_one_line_errors(tmp_path, case, message):
    box = trimesh.creation.box([0.05, 0.05, 0.08])
    path = tmp_path / "bad.obj"
    if case == "empty":
        path.write_bytes(b"")
    elif case == "garbage":
        path = tmp_path / "bad.glb"
        path.write_bytes(b"glTF\x02\x00\x00\x00 not really a binary gltf")
    elif case == "nan":
        vertices = box.vertices.copy()
        vertices[3, 1] = np.nan
        write_obj(path, vertices, box.faces)
    elif case == "flat":
        write_obj(path, [[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    elif case == "points":
        path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    paths = {} if case == "missing" else {"object.path": path}
    with pytest.raises(UserError, match=message) as error:
        run_stage(tmp_path, "mesh", paths)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "out" / "object.glb").exists()                  # nothing half-written


# --------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------

def render_side_view(mesh: trimesh.Trimesh, pixel_m: float, margin_px: int = 15):
    """Orthographic silhouette seen along +y, one ray per pixel centre: (H, W) bool, row 0 on top."""
    (x0, _, z0), (x1, _, z1) = mesh.bounds
    cols = np.arange(np.floor(x0 / pixel_m) - margin_px, np.ceil(x1 / pixel_m) + margin_px)
    rows = np.arange(np.ceil(z1 / pixel_m) + margin_px, np.floor(z0 / pixel_m) - margin_px, -1)
    x, z = np.meshgrid((cols + 0.5) * pixel_m, (rows - 0.5) * pixel_m)
    starts = np.stack([x.ravel(), np.full(x.size, -1.0), z.ravel()], axis=1)
    hit = mesh.ray.intersects_any(starts, np.tile([0.0, 1.0, 0.0], (len(starts), 1)))
    return hit.reshape(x.shape)


def photo(mask: np.ndarray) -> np.ndarray:
    """A BGR picture of the silhouette: shaded object on a graded, noisy background."""
    h, w = mask.shape
    cols = np.linspace(-1, 1, w)[None, :, None]
    rows = np.linspace(0, 1, h)[:, None, None]
    background = np.array([200, 160, 90]) * (0.8 + 0.2 * rows) + 0 * cols
    shading = 0.75 + 0.25 * np.cos(np.clip(cols, -1, 1) * 1.2)
    image = np.where(mask[..., None], np.array([60, 90, 210]) * shading, background)
    noise = np.random.default_rng(7).normal(0.0, 6.0, image.shape)
    return np.clip(image + noise, 0, 255).astype(np.uint8)


def profile_errors(info, meridian, pixel_m):
    """Relative outer-radius error per profile height, away from steps of the true profile."""
    rows = np.array([[z, ro] for z, ro, _ in info["profile"]])
    true = np.array([row[1] for row in objects.radius_profile(meridian, rows[:, 0])])
    near = 3 * pixel_m
    lo = np.array([r[1] for r in objects.radius_profile(meridian, np.clip(rows[:, 0] - near, 0, None))])
    hi = np.array([r[1] for r in objects.radius_profile(meridian, np.minimum(rows[:, 0] + near, rows[-1, 0]))])
    smooth = (np.abs(lo - true) < 0.05 * true) & (np.abs(hi - true) < 0.05 * true)
    return np.abs(rows[:, 1] - true) / true, smooth


@pytest.mark.parametrize("name", ["paper_cup", "glass_goblet"])
def test_image_reconstruction_radius_profile_within_5_percent(tmp_path, name):
    reference, meridian = built_in_surface(name, segments=192)
    pixel_m = 0.0004
    mask = render_side_view(reference, pixel_m)
    cv2.imwrite(str(tmp_path / "view.png"), photo(mask))
    cv2.imwrite(str(tmp_path / "mask.png"), mask.astype(np.uint8) * 255)
    result, info = run_stage(tmp_path, "image", {"object.image": tmp_path / "view.png",
                                                 "object.mask": tmp_path / "mask.png"},
                             height_m=float(reference.bounds[1, 2]), wall_thickness_m=0.0015)
    errors, smooth = profile_errors(info, meridian, pixel_m)
    assert smooth.mean() > 0.85                  # the goblet's foot, fillet and bowl steps aside
    assert errors[smooth].max() < 0.05
    assert np.median(errors) < 0.01
    assert result["watertight"] and info["source"] == "image"
    assert result["height_m"] == pytest.approx(reference.bounds[1, 2], abs=1e-9)
    raw = cv2.imread(str(tmp_path / "out" / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and set(np.unique(raw)) == {0, 255}      # 0/255, one channel
    assert np.array_equal(raw == 255, mask)
    # a hollow shell: the prior's wall, and the vessel is open at the top
    top = [row for row in info["profile"] if row[0] > 0.8 * result["height_m"]]
    assert all(row[2] is not None for row in top)


def test_image_with_a_prompt_point_is_segmented_by_grabcut(tmp_path):
    reference, meridian = built_in_surface("plastic_cup", segments=192)
    pixel_m = 0.0004
    mask = render_side_view(reference, pixel_m)
    cv2.imwrite(str(tmp_path / "view.png"), photo(mask))
    rows, cols = np.nonzero(mask)
    point = [int(np.median(cols)), int(np.median(rows))]
    result, info = run_stage(tmp_path, "image", {"object.image": tmp_path / "view.png"},
                             prompt_point=point, height_m=0.080, wall_thickness_m=0.0001)
    found = cv2.imread(str(tmp_path / "out" / "mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    assert (found & mask).sum() / (found | mask).sum() > 0.97
    errors, smooth = profile_errors(info, meridian, pixel_m)
    assert errors[smooth].max() < 0.05


def test_grabcut_on_a_large_image_runs_at_the_working_size_and_returns_the_full_size_mask():
    """An image over ``grabcut_max_side_px`` is segmented scaled down and its mask scaled back: the
    same silhouette as at full size, to about a coarse pixel along its edge."""
    reference, _ = built_in_surface("plastic_cup", segments=96)
    mask = render_side_view(reference, 0.0002)                   # ~ 430 × 380 px
    image = photo(mask)
    rows, cols = np.nonzero(mask)
    point = [int(np.median(cols)), int(np.median(rows))]
    full = perceive.grabcut_mask(image, point, perceive_conf().image)
    small_cfg = perceive_conf(image={"grabcut_max_side_px": 160}).image
    work, scale = perceive.working_image(image, 160)
    assert max(work.shape[:2]) == 160 and scale < 0.5
    coarse = perceive.grabcut_mask(image, point, small_cfg)
    assert coarse.shape == mask.shape
    assert (coarse & mask).sum() / (coarse | mask).sum() > 0.95
    assert (coarse ^ full).sum() < 2 * mask.shape[0] / scale       # within a coarse px of each edge
    # the prompt point's edge distance is judged where GrabCut runs
    with pytest.raises(UserError, match=r"as GrabCut sees it \(\d+×160 px\)"):
        perceive.grabcut_mask(image, [8, point[1]], small_cfg)


def test_a_scaled_down_segmentation_joined_at_a_corner_keeps_both_pieces(tmp_path, monkeypatch):
    """Working pixels that touch only at a corner come apart when the mask is scaled back; the
    region is chosen where GrabCut ran, so the full-size mask keeps both pieces."""
    import cv2 as cv

    def fake_grabcut(image, seeds, *args):          # a body and a handle joined by a diagonal
        seeds[:] = cv.GC_BGD
        seeds[300:400, 300:420] = cv.GC_PR_FGD
        seeds[400:420, 420:440] = cv.GC_PR_FGD
        for i in range(20):
            seeds[420 + i, 440 + i] = cv.GC_PR_FGD
        seeds[440:560, 460:560] = cv.GC_PR_FGD

    monkeypatch.setattr(cv, "grabCut", fake_grabcut)
    image = np.random.default_rng(0).integers(0, 255, (2400, 2400, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "view.png"), image)
    run_stage(tmp_path, "image", {"object.image": tmp_path / "view.png"}, prompt_point=[850, 830],
              height_m=0.080, hollow=False, wall_thickness_m=None, bottom_thickness_m=None)
    found = cv2.imread(str(tmp_path / "out" / "mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    scale = 2400 / 1024
    assert found[int(350 * scale), int(360 * scale)] and found[int(500 * scale), int(510 * scale)]


def test_a_mask_of_two_equal_regions_keeps_one_and_warns(caplog):
    mask = np.zeros((40, 60), bool)
    mask[10:30, 5:20], mask[10:30, 35:51] = True, True           # 300 px and 320 px apart
    with caplog.at_level("WARNING", logger="stages.perceive"):
        kept = perceive.main_region(mask, None, 0.8)
    assert kept.sum() == 320 and kept[20, 40]
    assert "2 separate regions" in caplog.text and "object.prompt_point" in caplog.text
    caplog.clear()
    mask[10:30, 35:51] = False
    mask[25:30, 40:45] = True                                    # a speck: no doubt which is meant
    with caplog.at_level("WARNING", logger="stages.perceive"):
        assert perceive.main_region(mask, None, 0.8).sum() == 300
    assert caplog.text == ""


@pytest.mark.parametrize("case, message", [
    ("size", "the mask is 10×12 px, the image 20×16 px"),
    ("no_mask", "object.mask=null"),
    ("unreadable", "object.image=.*cannot read"),
    ("empty_mask", "the mask is empty"),
    ("point_outside", "outside the 20×16 px image"),
    ("point_outside_with_mask", "outside the 20×16 px image"),
    ("point_not_a_pixel", r"object.prompt_point=abc: expected \[u, v\] pixel coordinates"),
    # a white mask (or a background segmented) is no object inside the frame
    ("white_mask", r"object.mask=.*mask.png: the object touches the image's left edge \(expected the whole"),
    ("two_rows", r"the object is 2 px tall \(expected at least perceive.image.median_rows=5 rows"),
    # GrabCut's background seeds would all be covered: it has no background to learn (1x1 image)
    ("point_at_edge", r"object.prompt_point=\[0, 0\]: 0 px from the 20×16 px image's edge \(expected"),
])
def test_bad_images_raise_one_line_errors(tmp_path, case, message):
    image, mask = np.zeros((16, 20, 3), np.uint8), np.zeros((16, 20), np.uint8)
    mask[4:12, 6:14] = 255
    paths = {"object.image": tmp_path / "view.png", "object.mask": tmp_path / "mask.png"}
    overrides = {}
    if case == "size":
        mask = np.full((12, 10), 255, np.uint8)
    elif case == "no_mask":
        paths.pop("object.mask")
    elif case == "unreadable":
        paths["object.image"] = tmp_path / "view.txt"
        paths["object.image"].write_text("not an image")
    elif case == "empty_mask":
        mask[:] = 0
    elif case == "point_outside":
        paths.pop("object.mask")
        overrides["prompt_point"] = [50, 3]
    elif case == "point_outside_with_mask":   # the mask given too: the point picks its region
        overrides["prompt_point"] = [500, 500]
    elif case == "point_not_a_pixel":
        overrides["prompt_point"] = "abc"
    elif case == "white_mask":
        mask[:] = 255
    elif case == "two_rows":
        mask[:] = 0
        mask[6:8, 6:14] = 255
    elif case == "point_at_edge":
        paths.pop("object.mask")
        overrides["prompt_point"] = [0, 0]
    cv2.imwrite(str(tmp_path / "view.png"), image)
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    with pytest.raises(UserError, match=message) as error:
        run_stage(tmp_path, "image", paths, **overrides)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("picture, point, message", [
    ("uniform", [200, 200], r"the image is one uniform colour"),
    ("cup", [10, 10], r"the object touches the image's left edge"),   # a point on the background
    ("large_cup", [100, 100], r"the object touches the image's left edge"),   # segmented scaled down
])
def test_a_prompt_point_that_finds_no_object_is_refused(tmp_path, picture, point, message):
    """A uniform picture, or a point on the background, once reconstructed a cylinder from
    GrabCut's seed disc or from the whole frame less its border -- also where GrabCut runs on the
    image scaled down and its border, scaled back, is wider than ``border_px``."""
    image = np.full((400, 400, 3), 230, np.uint8)                      # a red trapezoid on grey
    if picture != "uniform":
        cv2.fillPoly(image, [np.array([[140, 80], [260, 80], [240, 340], [160, 340]], np.int32)], (40, 60, 200))
    if picture == "large_cup":                                         # 2400 px: GrabCut at 1024
        image = cv2.resize(image, (2400, 2400), interpolation=cv2.INTER_LINEAR)
        assert perceive.grabcut_border_px(image.shape, perceive_conf().image) > perceive_conf().image.border_px
    cv2.imwrite(str(tmp_path / "view.png"), image)
    with pytest.raises(UserError, match=r"^object.prompt_point=\[.*\]: .*" + message) as error:
        run_stage(tmp_path, "image", {"object.image": tmp_path / "view.png"}, prompt_point=point,
                  height_m=0.080, wall_thickness_m=0.0001)
    assert "\n" not in str(error.value)


def test_a_zero_one_mask_is_read_as_its_ones(tmp_path):
    """Segmentation tools often save a mask as 0/1, not 0/255: the same object either way."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    paths = write_square_view(tmp_path / "a")
    _, reference = run_stage(tmp_path / "a", "image", paths)
    mask = cv2.imread(str(paths["object.mask"]), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(paths["object.mask"]), (mask > 127).astype(np.uint8))
    _, info = run_stage(tmp_path / "b", "image", paths)
    assert info == reference
    assert (tmp_path / "a" / "out" / "object.glb").read_bytes() == (tmp_path / "b" / "out" / "object.glb").read_bytes()


def write_square_view(tmp_path) -> dict:
    """A 20 × 16 px black image and its mask, an 8 × 8 px white square: the user paths."""
    image, mask = np.zeros((16, 20, 3), np.uint8), np.zeros((16, 20), np.uint8)
    mask[4:12, 6:14] = 255
    cv2.imwrite(str(tmp_path / "view.png"), image)
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    return {"object.image": tmp_path / "view.png", "object.mask": tmp_path / "mask.png"}


@pytest.mark.parametrize("override, message", [
    ({"height_m": None}, "object.height_m=None: expected a positive number (metres)"),
    ({"height_m": "tall"}, "object.height_m=tall: expected a positive number (metres)"),
    ({"height_m": -0.09}, "object.height_m=-0.09: expected a positive number (metres)"),
    ({"height_m": float("nan")}, "object.height_m=nan: expected a positive number (metres)"),
    ({"height_m": 1.0e4}, "object.height_m=10000.0: makes the object 1e+04 m across (its largest "
                          "extent); expected a hand-held object of 0.005 to 0.5 m "
                          "(perceive.min_size_m, perceive.max_size_m)"),
    ({"height_m": 0.001}, "object.height_m=0.001: makes the object 0.001 m across"),
    ({"wall_thickness_m": None}, "object.wall_thickness_m=None: expected a positive number"),
    ({"wall_thickness_m": "thin"}, "object.wall_thickness_m=thin: expected a positive number"),
    ({"wall_thickness_m": 0}, "object.wall_thickness_m=0: expected a positive number"),
    ({"wall_thickness_m": 0.05}, "object.wall_thickness_m=0.05: expected a wall thinner than the "
                                 "silhouette's largest radius (0.046 m)"),
    ({"bottom_thickness_m": None}, "object.bottom_thickness_m=None: expected a positive number"),
    ({"bottom_thickness_m": -1}, "object.bottom_thickness_m=-1: expected a positive number"),
])
def test_bad_image_priors_raise_one_line_errors(tmp_path, override, message):
    """The 8-row square spans height_m = 0.092 m: 11.5 mm a pixel, a radius of 4 px = 46 mm."""
    with pytest.raises(UserError) as error:
        run_stage(tmp_path, "image", write_square_view(tmp_path), **override)
    assert str(error.value).startswith(message) and "\n" not in str(error.value)
    assert not (tmp_path / "out" / "object.json").exists()


def test_a_solid_image_model_needs_no_wall_prior(tmp_path):
    result, info = run_stage(tmp_path, "image", write_square_view(tmp_path), hollow=False,
                             wall_thickness_m=None, bottom_thickness_m=None)
    assert result["watertight"] and info["wall_thickness_m"] is None
    assert info["height_m"] == pytest.approx(0.092)
    assert info["dimensions"]["pixel_m"] == pytest.approx(0.092 / 8)
    assert all(row[2] is None for row in info["profile"])                  # solid throughout


def test_an_even_flood_blur_kernel_is_refused_in_one_line():
    image = np.zeros((16, 20, 3), np.uint8)
    cfg = perceive_conf(image={"flood_blur_px": 4}).image
    with pytest.raises(UserError) as error:
        perceive.grabcut_mask(image, [10, 8], cfg)
    assert str(error.value) == "perceive.image.flood_blur_px=4: expected an odd kernel size (px)"


@pytest.mark.parametrize("name, override, message", [
    ("paper_cup", {"height_m": 2.0}, "object.height_m=2.0: makes the object 2 m across"),
    ("glass_goblet", {"stem_height_m": 1.0}, "object=glass_goblet: makes the object 1.11 m across"),
])
def test_a_built_in_model_out_of_hand_held_size_is_refused_before_revolving(tmp_path, name,
                                                                            override, message):
    with pytest.raises(UserError) as error:
        run_stage(tmp_path, name, **override)
    assert str(error.value).startswith(message) and "perceive.max_size_m" in str(error.value)


@pytest.mark.parametrize("zones, named", [
    ({"rim": [0.08, 0.077]}, "object.zones.rim=[0.08, 0.077]"),
    ({"rim": [0.077]}, "object.zones.rim=[0.077]"),
    ({"rim": 0.077}, "object.zones.rim=0.077"),
    ({"rim": [0.077, "top"]}, "object.zones.rim=[0.077, 'top']")])
def test_a_zone_that_is_not_a_height_range_is_refused_in_one_line(zones, named):
    assert perceive.object_zones(OmegaConf.create({"zones": {"wall": [0.002, 0.077]}})) == {"wall": [0.002, 0.077]}
    assert perceive.object_zones(OmegaConf.create({})) == {}
    with pytest.raises(UserError) as err:
        perceive.object_zones(OmegaConf.create({"zones": zones}))
    assert str(err.value) == f"{named}: expected [z_min_m, z_max_m] with z_min_m < z_max_m"


@pytest.mark.parametrize("name, override, message", [
    ("paper_cup", {"height_m": 0}, "object.height_m=0: expected a positive number (metres)"),
    ("paper_cup", {"wall_thickness_top_m": -0.001}, "object.wall_thickness_top_m=-0.001: expected a positive"),
    ("paper_cup", {"height_m": "tall"}, "object.height_m=tall: expected a positive number"),
    ("paper_cup", {"rim_bead": "flat"}, "object.rim_bead=flat: expected one of solid, curl"),
    ("glass_goblet", {"bowl_profile": [[0.0, 0.005], [0.0, 0.01]]}, "object.bowl_profile="),
    ("glass_goblet", {"stem_height_m": -0.01}, "object.stem_height_m=-0.01: expected a positive")])
def test_impossible_dimensions_are_refused_in_one_line(name, override, message):
    """Every built-in's own dimensions pass; a zero, negative or non-numeric one, an unknown bead
    or a bowl profile that does not rise is a UserError naming it (not a traceback or a negative wall)."""
    obj = OmegaConf.load(CONF_DIR / "object" / f"{name}.yaml")
    perceive.check_dimensions(obj)
    with pytest.raises(UserError) as err:
        perceive.check_dimensions(OmegaConf.merge(obj, override))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    for kind in ("image", "mesh"):
        perceive.check_dimensions(OmegaConf.load(CONF_DIR / "object" / f"{kind}.yaml"))
