"""The asset stage: USD physics asset, scene placement and the MuJoCo collision model.

Every input is built here with trimesh (a revolved thin shell, a goblet-like profile, a box with a
handle) and written as a perceive artifact (object.glb + object.json) in a temporary folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from stages import asset
from stages.artifact_io import load_object_glb
from stages.errors import UserError
from stages.workflow import Context

CONF = Path(__file__).resolve().parents[1] / "conf"

# A thin cylindrical shell: wall 0.4 mm, base 1 mm, radius 30 mm, 80 mm tall.
SHELL_RADIUS_M, SHELL_WALL_M, SHELL_HEIGHT_M, SHELL_BASE_M = 0.03, 0.0004, 0.08, 0.001


def shell_mesh():
    import trimesh

    r, t, h, b = SHELL_RADIUS_M, SHELL_WALL_M, SHELL_HEIGHT_M, SHELL_BASE_M
    profile = np.array([[0, 0], [r, 0], [r, h], [r - t, h], [r - t, b], [0, b]])
    return trimesh.creation.revolve(profile, sections=64)


def goblet_mesh():
    """A goblet-like revolved solid: foot, solid stem, sloped bowl wall 1.5 mm, solid bowl bottom."""
    import trimesh

    profile = np.array([
        [0, 0], [0.035, 0], [0.035, 0.005], [0.006, 0.007], [0.005, 0.07],   # foot, stem
        [0.02, 0.075], [0.035, 0.09], [0.042, 0.12], [0.040, 0.16],           # bowl outside
        [0.0385, 0.16], [0.0405, 0.12], [0.0335, 0.0915], [0.019, 0.0785],    # bowl inside
        [0, 0.0775]])
    return trimesh.creation.revolve(profile, sections=64)


def handled_box_mesh():
    """A box body with a C-shaped handle on +x: not revolved."""
    import trimesh

    parts = [trimesh.creation.box((0.06, 0.06, 0.08)),
             trimesh.creation.box((0.03, 0.01, 0.01)), trimesh.creation.box((0.03, 0.01, 0.01)),
             trimesh.creation.box((0.01, 0.01, 0.05))]
    offsets = [(0, 0, 0.04), (0.04, 0, 0.065), (0.04, 0, 0.015), (0.05, 0, 0.04)]
    for part, offset in zip(parts, offsets):
        part.apply_translation(offset)
    return trimesh.util.concatenate(parts)


def perceive_folder(folder: Path, mesh, axisymmetric: bool, volume_m3: float | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "object.glb")
    info = {"name": "test", "source": "mesh", "volume_m3": float(volume_m3 or mesh.volume),
            "axisymmetric": axisymmetric, "height_m": float(mesh.bounds[1, 2]),
            "max_radius_m": float(np.linalg.norm(mesh.vertices[:, :2], axis=1).max()), "zones": {}}
    (folder / "object.json").write_text(json.dumps(info))
    return folder


def stage_config(material: str = "paperboard", **asset_overrides):
    cfg = OmegaConf.create({"material": OmegaConf.load(CONF / "material" / f"{material}.yaml"),
                            "asset": OmegaConf.load(CONF / "asset" / "default.yaml")})
    for key, value in asset_overrides.items():
        OmegaConf.update(cfg, f"asset.{key}", value)
    OmegaConf.set_readonly(cfg, True)
    return cfg


def run_asset(tmp: Path, mesh, axisymmetric=True, material="paperboard", **overrides):
    upstream = perceive_folder(tmp / "perceive", mesh, axisymmetric)
    out = tmp / "out"
    out.mkdir(parents=True)
    ctx = Context(stage=asset.STAGE, cfg=stage_config(material, **overrides), out=out,
                  upstream={"perceive": upstream}, user_paths={})
    result = asset.run(ctx)
    missing = [name for name in asset.STAGE.writes if not (out / name).is_file()]
    assert not missing
    return out, result


@pytest.fixture(scope="module")
def shell_run(tmp_path_factory):
    return run_asset(tmp_path_factory.mktemp("shell"), shell_mesh(), axisymmetric=False)


# --------------------------------------------------------------------------------------------
# USD
# --------------------------------------------------------------------------------------------

def test_object_usd_reopened_has_physics_schemas_mass_and_material(shell_run):
    from pxr import Usd, UsdGeom, UsdPhysics, UsdShade

    out, result = shell_run
    stage = Usd.Stage.Open(str(out / "object.usda"))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdPhysics.GetStageKilogramsPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/Object" and root.IsA(UsdGeom.Xform)
    assert root.HasAPI(UsdPhysics.RigidBodyAPI) and root.HasAPI(UsdPhysics.MassAPI)

    cfg = stage_config()
    volume_m3 = json.loads((out.parent / "perceive" / "object.json").read_text())["volume_m3"]
    mass = UsdPhysics.MassAPI(root).GetMassAttr().Get()
    assert mass == pytest.approx(cfg.material.density_kg_m3 * volume_m3, rel=1e-6)
    assert result["mass_kg"] == pytest.approx(mass, rel=1e-6)

    geom = stage.GetPrimAtPath("/Object/Geom")
    assert geom.IsA(UsdGeom.Mesh)
    assert geom.HasAPI(UsdPhysics.CollisionAPI) and geom.HasAPI(UsdPhysics.MeshCollisionAPI)
    assert UsdPhysics.MeshCollisionAPI(geom).GetApproximationAttr().Get() == "sdf"
    # PhysX schemas are not registered in usd-core: read the authored list, not GetAppliedSchemas()
    assert "PhysxSDFMeshCollisionAPI" in geom.GetMetadata("apiSchemas").GetAddedOrExplicitItems()
    resolution = geom.GetAttribute("physxSDFMeshCollision:sdfResolution")
    assert resolution.GetVariability() == Sdf_uniform()
    assert resolution.GetTypeName() == "int" and resolution.Get() == cfg.asset.sdf_resolution > 0

    bound, _ = UsdShade.MaterialBindingAPI(geom).ComputeBoundMaterial("physics")
    assert bound and bound.GetPrim().HasAPI(UsdPhysics.MaterialAPI)
    physics = UsdPhysics.MaterialAPI(bound.GetPrim())
    assert physics.GetDensityAttr().Get() == pytest.approx(cfg.material.density_kg_m3)
    assert physics.GetStaticFrictionAttr().Get() == pytest.approx(cfg.material.friction_static)
    assert physics.GetDynamicFrictionAttr().Get() == pytest.approx(cfg.material.friction_dynamic)
    assert physics.GetRestitutionAttr().Get() == pytest.approx(cfg.material.restitution)
    # bound for physics only: no binding for the (all-purpose) render look
    assert not UsdShade.MaterialBindingAPI(geom).ComputeBoundMaterial()[0]


def Sdf_uniform():
    from pxr import Sdf

    return Sdf.VariabilityUniform


def test_usd_mesh_keeps_the_glb_vertex_order(shell_run):
    import trimesh
    from pxr import Usd, UsdGeom

    out, _ = shell_run
    glb = trimesh.load(str(out.parent / "perceive" / "object.glb"), force="mesh", process=False)
    stage = Usd.Stage.Open(str(out / "object.usda"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Object/Geom"))
    points = np.asarray(mesh.GetPointsAttr().Get())
    assert points.shape == glb.vertices.shape
    np.testing.assert_allclose(points, glb.vertices, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()),
                                  glb.faces.ravel())


def test_usd_validation_reports_no_errors(shell_run):
    out, result = shell_run
    assert result["usd_validation_errors"] == 0
    assert asset.usd_validation_errors(out / "object.usda") == []
    assert asset.usd_validation_errors(out / "scene.usda") == []


def test_usd_validation_catches_a_broken_asset(tmp_path):
    """The validator is live: a rigid body nested in another rigid body is reported."""
    from pxr import Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    outer = UsdGeom.Xform.Define(stage, "/A")
    inner = UsdGeom.Xform.Define(stage, "/A/B")
    UsdPhysics.RigidBodyAPI.Apply(outer.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(inner.GetPrim())
    stage.GetRootLayer().Save()
    assert asset.usd_validation_errors(tmp_path / "bad.usda")


def test_files_are_byte_deterministic(tmp_path, shell_run):
    out, _ = shell_run
    again, _ = run_asset(tmp_path, shell_mesh(), axisymmetric=False)
    for name in asset.STAGE.writes:
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_mass_and_inertia_scale_with_the_density_ratio(tmp_path, shell_run):
    out, result = shell_run
    pet, pet_result = run_asset(tmp_path, shell_mesh(), axisymmetric=False, material="pet")
    ratio = stage_config("pet").material.density_kg_m3 / stage_config().material.density_kg_m3
    assert pet_result["mass_kg"] / result["mass_kg"] == pytest.approx(ratio, rel=1e-9)
    paper, plastic = (json.loads((d / "physics.json").read_text()) for d in (out, pet))
    np.testing.assert_allclose(np.array(plastic["inertia_kg_m2"]),
                               ratio * np.array(paper["inertia_kg_m2"]), rtol=1e-9, atol=1e-15)
    assert plastic["friction_static"] == stage_config("pet").material.friction_static


def test_physics_json_inertia_matches_a_thin_walled_cylinder(shell_run):
    """The solid mesh's inertia, scaled to the mass, agrees with the shell's closed form."""
    out, _ = shell_run
    physics = json.loads((out / "physics.json").read_text())
    mass, r, t, h, b = (physics["mass_kg"], SHELL_RADIUS_M, SHELL_WALL_M, SHELL_HEIGHT_M,
                        SHELL_BASE_M)
    wall, base = math.pi * (r ** 2 - (r - t) ** 2) * (h - b), math.pi * r ** 2 * b   # volumes
    m_wall, m_base = mass * wall / (wall + base), mass * base / (wall + base)
    izz = m_wall * (r ** 2 + (r - t) ** 2) / 2 + m_base * r ** 2 / 2
    assert physics["inertia_kg_m2"][2][2] == pytest.approx(izz, rel=0.01)
    z_com = (m_wall * (b + (h - b) / 2) + m_base * b / 2) / mass
    assert physics["com_m"][2] == pytest.approx(z_com, rel=0.01)
    assert physics["collision"]["kind"] == "rings"
    assert physics["collision"]["file"] == "collision.xml"


# --------------------------------------------------------------------------------------------
# Scene placement
# --------------------------------------------------------------------------------------------

def _world_points(scene: Path) -> np.ndarray:
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(scene))
    prim = stage.GetPrimAtPath("/World/Object/Geom")
    to_world = np.asarray(UsdGeom.XformCache().GetLocalToWorldTransform(prim))
    return np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get()) @ to_world[:3, :3] + to_world[3, :3]


def test_scene_rests_the_referenced_asset_on_the_table_without_interpenetration(shell_run):
    from pxr import Usd, UsdPhysics

    out, _ = shell_run
    cfg = stage_config().asset
    stage = Usd.Stage.Open(str(out / "scene.usda"))
    table = stage.GetPrimAtPath("/World/Table")
    assert table.HasAPI(UsdPhysics.CollisionAPI)
    refs = stage.GetPrimAtPath("/World/Object").GetMetadata("references").GetAddedOrExplicitItems()
    assert [r.assetPath for r in refs] == ["./object.usda"]                 # relative
    assert stage.GetPrimAtPath("/World/Object").HasAPI(UsdPhysics.RigidBodyAPI)
    gap = _world_points(out / "scene.usda")[:, 2].min() - cfg.table_height_m
    assert 0.0 <= gap <= cfg.placement_clearance_m + cfg.placement_tolerance_m


def test_placement_check_rejects_an_object_sunk_into_the_table(shell_run, tmp_path):
    import shutil

    out, _ = shell_run
    for name in ("object.usda", "scene.usda"):
        shutil.copy(out / name, tmp_path / name)
    text = (tmp_path / "scene.usda").read_text()
    sunk = text.replace("xformOp:translate = (0, 0, 0.0001)", "xformOp:translate = (0, 0, -0.002)")
    assert sunk != text
    (tmp_path / "scene.usda").write_text(sunk)
    with pytest.raises(RuntimeError, match="placement"):
        asset.check_placement(tmp_path / "scene.usda", stage_config().asset)


# --------------------------------------------------------------------------------------------
# MuJoCo collision model
# --------------------------------------------------------------------------------------------

PROBE_RADIUS_M = 0.005
PROBE_MASS_KG = 0.05       # about a fingertip's share of a finger; light probes tunnel at 1 N


def probe_model(collision_xml: Path):
    """The object fixed in the world (its freejoint removed), a free probe sphere, no gravity."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(collision_xml))
    spec.delete(spec.joint("object_free"))
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = 0.002
    probe = spec.worldbody.add_body(name="probe")
    probe.add_freejoint(name="probe_free")
    probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PROBE_RADIUS_M, 0, 0],
                   mass=PROBE_MASS_KG)
    model = spec.compile()
    return model, mujoco.MjData(model)


def object_contacts(model, data) -> list[float]:
    """Penetration distances (m, negative = overlap) of probe-object contacts."""
    import mujoco

    probe = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    return [float(data.contact[i].dist) for i in range(data.ncon)
            if probe in (data.contact[i].geom1, data.contact[i].geom2)]


def place_probe(model, data, x: float, z: float) -> list[float]:
    import mujoco

    mujoco.mj_resetData(model, data)
    data.qpos[:3] = (x, 0.0, z)
    mujoco.mj_forward(model, data)
    return object_contacts(model, data)


def test_collision_model_of_a_thin_shell_has_inner_and_outer_walls(shell_run):
    out, result = shell_run
    assert result["collision_kind"] == "rings"        # found by slicing: object.json said False
    model, data = probe_model(out / "collision.xml")
    z, r, t, s = SHELL_HEIGHT_M / 2, SHELL_RADIUS_M, SHELL_WALL_M, PROBE_RADIUS_M
    depth = 0.0005
    assert place_probe(model, data, r + s - depth, z)                       # pressed on the outside
    assert place_probe(model, data, r - t - s + depth, z)                    # pressed on the inside
    assert not place_probe(model, data, 0.0, z)                              # the empty middle
    assert not place_probe(model, data, r + s + depth, z)                   # the outer face is true
    inner_face = r - stage_config().asset.collision_thickness_m             # grown inward
    assert not place_probe(model, data, inner_face - s - depth, z)


@pytest.mark.parametrize("side", ["outside", "inside"])
def test_a_probe_pushed_on_the_wall_is_stopped_by_it(shell_run, side):
    import mujoco

    out, _ = shell_run
    model, data = probe_model(out / "collision.xml")
    r, s, z = SHELL_RADIUS_M, PROBE_RADIUS_M, SHELL_HEIGHT_M / 2
    start, push = (r + s + 0.001, -1.0) if side == "outside" else (r - 0.003 - s, 1.0)
    mujoco.mj_resetData(model, data)
    data.qpos[:3] = (start, 0.0, z)
    probe = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "probe")
    data.xfrc_applied[probe, 0] = push * 1.0                                # 1 N toward the wall
    touched = False
    for _ in range(500):
        mujoco.mj_step(model, data)
        touched |= bool(object_contacts(model, data))
    x = data.qpos[0]
    assert touched and object_contacts(model, data)
    assert (x > r) if side == "outside" else (x < r - SHELL_WALL_M)        # not through the wall
    assert abs(data.qvel[0]) < 1e-3                                          # at rest against it


def test_revolved_profile_gives_tilted_boxes_on_the_outer_surface_and_solid_cylinders(tmp_path):
    import trimesh

    mesh = goblet_mesh()
    out, result = run_asset(tmp_path, mesh, axisymmetric=True, material="soda_lime_glass")
    cfg = stage_config().asset
    glb = load_object_glb(tmp_path / "perceive" / "object.glb")
    geoms = asset.collision_model(glb, {"axisymmetric": True}, cfg).geoms
    assert result["collision_geoms"] == len(geoms)
    cylinders = [g for g in geoms if g.type == "cylinder"]
    boxes = [g for g in geoms if g.type == "box"]
    # foot and stem are solid: cylinders, the stem one with the stem's radius
    stem = [g for g in cylinders if 0.02 < g.pos[2] < 0.06]
    assert stem and all(0.0048 < g.size[0] < 0.0062 for g in stem)
    assert any(g.size[0] > 0.03 for g in cylinders if g.pos[2] < 0.006)   # the foot
    # cylinders stay inside the solid: their rims are at most 0.3 mm outside the surface
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    rims = np.array([(g.size[0] * math.cos(a), g.size[0] * math.sin(a), g.pos[2] + side * g.size[1])
                     for g in cylinders for a in angles for side in (-1, 1)])
    assert trimesh.proximity.signed_distance(mesh, rims).min() > -3e-4
    # box outer-face centres lie on the mesh surface; the walls are at least the collision thickness
    faces = []
    for g in boxes:
        rotation = np.asarray(trimesh.transformations.quaternion_matrix(g.quat))[:3, :3]
        faces.append(np.asarray(g.pos) + rotation[:, 0] * g.size[0])
        assert 2 * g.size[0] >= cfg.collision_thickness_m - 1e-12
    _, distance, _ = trimesh.proximity.closest_point(mesh, np.array(faces))
    assert np.percentile(distance, 95) < 3e-4 and distance.max() < 1e-3
    slant_z = [abs(trimesh.transformations.quaternion_matrix(g.quat)[2, 2]) for g in boxes]
    tilts = [math.degrees(math.acos(min(1.0, c))) for c in slant_z]
    assert max(tilts) > 20.0                                                # the sloped bowl


def test_a_non_revolved_mesh_is_decomposed_with_coacd(tmp_path):
    import mujoco

    fast = {"coacd.mcts_iterations": 30, "coacd.resolution": 500, "coacd.preprocess_resolution": 30}
    out, result = run_asset(tmp_path, handled_box_mesh(), axisymmetric=False, material="pp", **fast)
    assert result["collision_kind"] == "coacd" and result["collision_geoms"] >= 2
    model = mujoco.MjModel.from_xml_path(str(out / "collision.xml"))
    assert model.ngeom == result["collision_geoms"] == model.nmesh
    assert all(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    physics = json.loads((out / "physics.json").read_text())
    assert physics["collision"]["kind"] == "coacd"
    assert model.body_mass[1] == pytest.approx(physics["mass_kg"], rel=1e-6)
    # the handle bar collides; well away from the object nothing does
    probe = probe_model(out / "collision.xml")
    assert place_probe(*probe, 0.05, 0.04)
    assert not place_probe(*probe, 0.08, 0.04)


def test_collision_xml_compiles_with_explicit_inertia(shell_run):
    import mujoco

    out, _ = shell_run
    physics = json.loads((out / "physics.json").read_text())
    model = mujoco.MjModel.from_xml_path(str(out / "collision.xml"))
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    assert model.body_mass[body] == pytest.approx(physics["mass_kg"], rel=1e-6)
    np.testing.assert_allclose(model.body_ipos[body], physics["com_m"], atol=1e-9)
    np.testing.assert_allclose(np.sort(model.body_inertia[body]),
                               np.sort(np.linalg.eigvalsh(physics["inertia_kg_m2"])), rtol=1e-6)
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, 0) == "object_free"
    assert model.ngeom == physics["collision"]["n_geoms"]


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

def test_a_zero_volume_is_a_user_error():
    with pytest.raises(UserError, match="volume_m3"):
        asset.object_mass({"volume_m3": 0.0}, 600.0)


def test_an_unreadable_glb_is_a_user_error(tmp_path):
    bad = tmp_path / "object.glb"
    bad.write_bytes(b"not a glb")
    with pytest.raises(UserError, match="object.glb"):
        load_object_glb(bad)


def test_an_unknown_collision_kind_is_a_user_error():
    with pytest.raises(UserError, match="asset.collision_kind"):
        asset.collision_model(shell_mesh(), {}, stage_config(collision_kind="voxels").asset)


@pytest.mark.parametrize("key, value, expected", [
    ("ring_segments", 0, "an integer >= 3"), ("ring_segments", 2, "an integer >= 3"),
    ("axisymmetry_meridians", 0, "an integer >= 1"), ("profile_step_m", 0.0, "a positive number"),
    ("band_length_m", -0.004, "a positive number")])
def test_settings_no_collision_model_could_use_are_refused_in_one_line(key, value, expected):
    asset.check_config(stage_config().asset)
    with pytest.raises(UserError, match=f"^asset.{key}={value}: expected {expected}$"):
        asset.check_config(stage_config(**{key: value}).asset)


@pytest.mark.parametrize("key, value, expected", [
    ("density_kg_m3", -1.0, r"a positive number \(kg/m\^3\)"), ("density_kg_m3", 0.0, r"a positive number \(kg/m\^3\)"),
    ("friction_static", -0.1, "a number >= 0"), ("friction_dynamic", "slippery", "a number >= 0"),
    ("restitution", 2.0, r"a number in \[0, 1\]")])
def test_a_material_no_rigid_body_could_have_is_refused_before_anything_is_written(tmp_path, key, value, expected):
    """A negative density gave a negative mass that MuJoCo refused two stages later, with a traceback."""
    asset.check(stage_config())
    bad = OmegaConf.merge(stage_config(), {"material": {key: value}})
    with pytest.raises(UserError, match=f"^material.{key}={value}: expected {expected}$"):
        asset.check(bad)
    out = tmp_path / "out"
    out.mkdir()
    ctx = Context(stage=asset.STAGE, cfg=bad, out=out,
                  upstream={"perceive": perceive_folder(tmp_path / "perceive", shell_mesh(), False)},
                  user_paths={})
    with pytest.raises(UserError, match=f"^material.{key}="):
        asset.run(ctx)
    assert not any(out.iterdir())


# --------------------------------------------------------------------------------------------
# Rolled rims
# --------------------------------------------------------------------------------------------

def rolled_rim_cup_mesh(bead: str = "solid"):
    """The built-in paper cup's solid (or the plastic cup's curled) rim on a 92 mm cup, revolved."""
    import trimesh

    from stages import objects

    obj = OmegaConf.load(CONF / "object" / "paper_cup.yaml")
    obj.rim_bead = bead
    meridian = objects.cup_meridian(obj, 0.001, 24)
    vertices, faces = objects.revolve(meridian, 128)
    return trimesh.Trimesh(vertices, faces, process=False), obj


@pytest.mark.parametrize("bead", ["solid", "curl"])
def test_a_rolled_rim_becomes_a_ring_of_capsules_on_the_bead_circle(bead):
    """The bead's circle is found in the profile (centre and radius within 0.05 mm of the model's),
    it collides as ``bead.segments`` capsules round the axis, and no box of the wall reaches into
    it: a finger on the bead meets the torus, not the facets of tilted boxes."""
    mesh, obj = rolled_rim_cup_mesh(bead)
    cfg = stage_config().asset
    geoms = asset.collision_model(mesh, {"axisymmetric": True}, cfg).geoms
    capsules = [g for g in geoms if g.type == "capsule"]
    assert len(capsules) == cfg.bead.segments
    radius = obj.rim_bead_diameter_m / 2
    centre_r, centre_z = obj.top_diameter_m / 2 - radius, obj.height_m - radius
    for g in capsules:
        assert abs(g.size[0] - radius) < 5e-5
        assert abs(g.pos[2] - centre_z) < 5e-5
        # the capsule's axis is a chord of the centre circle: its ends lie on it
        import trimesh
        axis = np.asarray(trimesh.transformations.quaternion_matrix(g.quat))[:3, 2]
        assert abs(axis[2]) < 1e-9
        for end in (np.asarray(g.pos) + axis * g.size[1], np.asarray(g.pos) - axis * g.size[1]):
            assert abs(np.hypot(end[0], end[1]) - centre_r) < 5e-5
    # the bead's top and outer edge are the capsules' surface: no box corner reaches out of the
    # bead's torus except below it or inside its inner edge (a curl's inner skin included)
    import trimesh
    corners = np.array([np.asarray(g.pos) + trimesh.transformations.quaternion_matrix(g.quat)[:3, :3]
                        @ (np.asarray(g.size) * [sx, sy, sz])
                        for g in geoms if g.type == "box"
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    r, z = np.hypot(corners[:, 0], corners[:, 1]), corners[:, 2]
    slack = 2e-4
    dz = np.clip(z - centre_z, -radius, radius)
    in_torus = np.hypot(r - centre_r, z - centre_z) <= radius + slack
    below = z <= centre_z - radius + slack
    inside_edge = r <= centre_r - np.sqrt(radius ** 2 - dz ** 2) + slack
    assert (in_torus | below | inside_edge).all()
    assert z.max() < obj.height_m - radius / 2


def _bead_of_top(outer_rz: np.ndarray):
    """rim_bead of a profile whose top heights' outermost interval ends at ``outer_rz`` (n, 2)."""
    cfg = stage_config().asset
    z = outer_rz[:, 1]
    profile = [np.array([[r - 0.0004, r]]) for r in outer_rz[:, 0]]
    return asset.rim_bead(z, profile, cfg.bead)


def test_the_bead_needs_an_outward_arc_of_its_size():
    """A bead is found on a 1.5 mm circle's outward arc; each guard alone rejects the rest: a
    rounded-off wall top spans too little arc, a 6 mm round is too large, a groove curves inward."""
    def arc(centre, radius, a0, a1, n=40):
        t = np.linspace(a0, a1, n)
        return np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)
    wall = np.stack([np.linspace(0.0380, 0.0385, 60), np.linspace(0.05, 0.089, 60)], axis=1)
    bead = arc((0.0385, 0.0905), 0.0015, -1.3, 1.4)
    found = _bead_of_top(np.vstack([wall, bead]))
    assert found is not None and abs(found.radius_m - 0.0015) < 1e-6
    assert _bead_of_top(np.vstack([wall, arc((0.0370, 0.0890), 0.0015, 0.0, 1.2)])) is None   # 69 deg
    assert _bead_of_top(np.vstack([wall, arc((0.0340, 0.0850), 0.0060, -1.3, 1.4)])) is None   # too large
    assert _bead_of_top(np.vstack([wall, arc((0.0415, 0.0890), 0.0015, 3.8, 1.6)])) is None    # a groove, 126 deg


def test_a_flat_topped_wall_and_a_goblet_have_no_bead():
    cfg = stage_config().asset
    for mesh in (shell_mesh(), goblet_mesh()):
        z = asset.profile_heights(mesh, cfg.profile_step_m)
        profile = asset.mean_profile([asset.material_intervals(asset.meridian_segments(mesh, a), z)
                                      for a in asset.meridian_angles(cfg.axisymmetry_meridians)])
        assert asset.rim_bead(z, profile, cfg.bead) is None
        assert not [g for g in asset.collision_model(mesh, {"axisymmetric": True}, cfg).geoms
                    if g.type == "capsule"]


def test_the_bead_can_be_switched_off():
    mesh, _ = rolled_rim_cup_mesh()
    geoms = asset.collision_model(mesh, {"axisymmetric": True}, stage_config(**{"bead.enabled": False}).asset).geoms
    assert {g.type for g in geoms} == {"box", "cylinder"}


def test_fit_circle_recovers_a_circle_and_its_residual():
    angles = np.linspace(-1.2, 1.4, 30)
    points = np.stack([0.0385 + 0.0015 * np.cos(angles), 0.0905 + 0.0015 * np.sin(angles)], axis=1)
    centre, radius, residual = asset.fit_circle(points)
    np.testing.assert_allclose(centre, [0.0385, 0.0905], atol=1e-12)
    assert radius == pytest.approx(0.0015, abs=1e-12) and residual < 1e-12
    bumped = points.copy()
    bumped[::2, 0] += 1e-4
    assert asset.fit_circle(bumped)[2] > 2e-5


def test_physics_json_carries_the_fitted_bead_for_the_claws_and_null_without_one():
    """physics.json rim_bead: the bead's circle as rim_bead fitted it (the candidates stage aims
    rim claws at its equator); null for an object whose rings end in no bead."""
    mesh, obj = rolled_rim_cup_mesh("solid")
    cfg = stage_config().asset
    material = OmegaConf.load(CONF / "material" / "paperboard.yaml")
    collision = asset.collision_model(mesh, {"axisymmetric": True}, cfg)
    record = asset.physics_record(0.007, np.zeros(3), np.eye(3) * 1e-6, material, collision, cfg,
                                  {"volume_m3": 1e-5})
    radius = obj.rim_bead_diameter_m / 2
    bead = record["rim_bead"]
    assert bead["radius_m"] == pytest.approx(radius, abs=5e-5)
    assert bead["centre_z_m"] == pytest.approx(obj.height_m - radius, abs=5e-5)
    assert bead["centre_r_m"] == pytest.approx(obj.top_diameter_m / 2 - radius, abs=5e-5)
    assert json.loads(json.dumps(record))["rim_bead"] == bead
    plain = asset.collision_model(mesh, {"axisymmetric": True}, stage_config(**{"bead.enabled": False}).asset)
    assert asset.physics_record(0.007, np.zeros(3), np.eye(3) * 1e-6, material, plain, cfg,
                                {"volume_m3": 1e-5})["rim_bead"] is None
