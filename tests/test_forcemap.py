"""The forcemap stage: wall thickness by two-stage raycasting, admissible force, USD primvars.

Every input is built here with trimesh (revolved thin shells, a cone shell, a solid rod, a cup
with a bead and a base disc, a shell with holes and a handle) and written as perceive + asset
artifacts (object.glb, object.json, a minimal object.usda following the asset contract).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from stages import forcemap
from stages.errors import UserError
from stages.workflow import Context

CONF = Path(__file__).resolve().parents[1] / "conf"


# -- inputs ------------------------------------------------------------------------------------
def revolve(profile, sections=96):
    import trimesh

    return trimesh.creation.revolve(np.asarray(profile, float), sections=sections)


def shell(radius=0.03, wall=0.0004, height=0.08, base=0.001, sections=96):
    """A cylindrical cup: wall ``wall`` thick, a base disc ``base`` thick, open top."""
    r, t, h, b = radius, wall, height, base
    return revolve([[0, 0], [r, 0], [r, h], [r - t, h], [r - t, b], [0, b]], sections)


def open_tube(radius=0.03, wall=0.0004, height=0.08, sections=96):
    """A cylindrical tube open at both ends (no reinforcement anywhere)."""
    r, t, h = radius, wall, height
    return revolve([[r - t, 0], [r, 0], [r, h], [r - t, h], [r - t, 0]], sections)


def cone_shell(wall=0.001, slope_deg=30.0, r0=0.02, height=0.06, sections=96):
    """A frustum wall leaning ``slope_deg`` from vertical, ``wall`` thick along its normal."""
    a = math.radians(slope_deg)
    top = r0 + height * math.tan(a)
    dr = wall / math.cos(a)                       # horizontal offset giving ``wall`` along the normal
    return revolve([[r0, 0], [top, height], [top - dr, height], [r0 - dr, 0], [r0, 0]], sections)


def cup_with_bead(wall=0.0004, bead=0.003, sections=96):
    """A cup with a solid round rim bead (its inner edge on the inner wall) and a base disc."""
    r, h, b = 0.035, 0.09, 0.0008
    centre = np.array([r - wall + bead / 2, h - bead / 2])
    dz = math.sqrt((bead / 2) ** 2 - (wall - bead / 2) ** 2)
    arc = np.linspace(math.atan2(-dz, wall - bead / 2), np.pi, 24)
    bead_points = centre + bead / 2 * np.stack([np.cos(arc), np.sin(arc)], axis=1)
    profile = np.concatenate([[[0, 0], [r, 0]], bead_points, [[r - wall, b], [0, b]]])
    return revolve(profile, sections)


def solid_rod(radius=0.003, height=0.06, sections=96):
    return revolve([[0, 0], [radius, 0], [radius, height], [0, height]], sections)


def write_asset_usda(path: Path, vertices, faces) -> None:
    """A minimal object.usda after the asset contract: /Object Xform (rigid body, mass) and the
    /Object/Geom Mesh (collision, sdf approximation), vertices in object.glb's order."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    root = UsdGeom.Xform.Define(stage, "/Object")
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(root.GetPrim())
    UsdPhysics.MassAPI.Apply(root.GetPrim()).CreateMassAttr(0.01)
    mesh = UsdGeom.Mesh.Define(stage, "/Object/Geom")
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, v)) for v in vertices]))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in np.asarray(faces).ravel()]))
    UsdPhysics.CollisionAPI.Apply(mesh.GetPrim())
    UsdPhysics.MeshCollisionAPI.Apply(mesh.GetPrim()).CreateApproximationAttr("sdf")
    stage.GetRootLayer().Save()


def upstream(root: Path, mesh, zones=None, wall=None) -> dict[str, Path]:
    """perceive/<k> (object.glb, object.json) and asset/<k> (object.usda) folders under root."""
    import trimesh

    perceive, asset = root / "perceive" / "k0", root / "asset" / "k1"
    perceive.mkdir(parents=True)
    asset.mkdir(parents=True)
    mesh.export(perceive / "object.glb")
    info = {"name": "test", "source": "mesh", "height_m": float(np.ptp(mesh.vertices[:, 2])),
            "zones": zones or {}, "wall_thickness_m": wall}
    (perceive / "object.json").write_text(json.dumps(info))
    glb = trimesh.load(perceive / "object.glb", force="mesh", process=False)
    write_asset_usda(asset / "object.usda", glb.vertices, glb.faces)
    return {"perceive": perceive, "asset": asset}


def config(material="paperboard", **overrides):
    cfg = OmegaConf.create({"forcemap": OmegaConf.load(CONF / "forcemap" / "default.yaml"),
                            "material": OmegaConf.load(CONF / "material" / f"{material}.yaml"),
                            "symmetry": OmegaConf.load(CONF / "symmetry" / "default.yaml")})
    for key, value in overrides.items():
        OmegaConf.update(cfg, key, value)
    OmegaConf.set_readonly(cfg, True)
    return cfg


def run_stage(root: Path, mesh, zones=None, cfg=None, key="key0") -> tuple[Path, dict]:
    """Run forcemap like the store does: into ROOT/forcemap/<key>.tmp-x, then rename."""
    ups = upstream(root, mesh, zones) if not (root / "perceive").exists() else {
        "perceive": root / "perceive" / "k0", "asset": root / "asset" / "k1"}
    tmp = root / "forcemap" / f"{key}.tmp-1-abc"
    tmp.mkdir(parents=True)
    ctx = Context(stage=forcemap.STAGE, cfg=cfg or config(), out=tmp, upstream=ups, user_paths={})
    result = forcemap.run(ctx)
    final = root / "forcemap" / key
    os.rename(tmp, final)
    return final, result


def field_of(mesh, cfg=None):
    """Frame, raw map, field T and force for a mesh (the stage's computation, no files)."""
    cfg = cfg or config()
    frame = forcemap.principal_frame(mesh, cfg.forcemap, cfg.symmetry)
    probes = forcemap.probe_rays(frame, cfg.forcemap)
    sections = forcemap.measure_sections(mesh, frame, probes, cfg.forcemap)
    raw, radius = forcemap.cell_thickness(probes, sections, cfg.forcemap)
    field = forcemap.thickness_field(raw, cfg.forcemap)
    force = forcemap.admissible_force(field, radius, frame.layer_heights_m(), cfg.material,
                                      cfg.forcemap)
    return frame, raw, field, force


def middle(array2d):
    """Median over the middle half of the layers and all angles."""
    n = len(array2d)
    return float(np.median(array2d[n // 4: 3 * n // 4]))


# -- thickness of analytic shapes ----------------------------------------------------------------
def test_cylindrical_shell_thickness_is_the_wall():
    _, raw, field, _ = field_of(shell(wall=0.0004))
    assert np.isfinite(raw).mean() > 0.95
    assert middle(field) == pytest.approx(0.0004, rel=0.02)
    assert np.ptp(field[len(field) // 2]) < 0.02 * 0.0004          # the same all round


def test_cone_thickness_is_along_the_normal_not_horizontal():
    slope = 30.0
    _, _, field, _ = field_of(cone_shell(wall=0.001, slope_deg=slope))
    measured = middle(field)
    assert measured == pytest.approx(0.001, rel=0.03)
    assert measured < 0.001 / math.cos(math.radians(slope)) * 0.95  # not the in-plane chord


def test_solid_rod_gets_its_solid_thickness():
    _, _, field, _ = field_of(solid_rod(radius=0.003))
    assert middle(field) == pytest.approx(0.006, rel=0.03)           # the chord through the axis
    capped = config(**{"forcemap.solid_thickness_cap_m": 0.004})
    assert middle(field_of(solid_rod(radius=0.003), capped)[2]) == pytest.approx(0.004)


def test_equivalent_thickness_of_layered_sections():
    t, depth = 0.0004, 0.003
    one = forcemap.equivalent_thickness(np.array([[0.0, np.nan]]), np.array([[t, np.nan]]))
    assert one[0] == pytest.approx(t)
    two = forcemap.equivalent_thickness(np.array([[0.0, depth - t]]), np.array([[t, depth]]))
    inertia = 2 * (t ** 3 / 12 + t * ((depth - t) / 2) ** 2)
    assert two[0] == pytest.approx(math.sqrt(6 * inertia / (depth / 2)))
    assert 2 * t < two[0] < depth                                      # a hollow bead: in between


def test_edge_refinement_tells_a_bead_from_a_thin_edge():
    _, _, plain, _ = field_of(open_tube(wall=0.0004))
    _, _, beaded, force = field_of(cup_with_bead(wall=0.0004, bead=0.003))
    assert np.median(plain[-1]) == pytest.approx(0.0004, rel=0.05)     # a thin edge stays thin
    assert np.median(beaded[-1]) > 0.0025                              # the bead is found
    assert np.median(beaded[0]) > 0.004                                # the base disc, edge-on
    top = np.median(force.force_n[-1])
    assert top > 5 * middle(force.force_n)
    assert force.bands and force.bonus_n[-3] > 0                       # the bead lends a bonus


# -- frame -------------------------------------------------------------------------------------------
def test_rotated_and_translated_copy_gives_the_same_map():
    from scipy.spatial.transform import Rotation

    mesh = cup_with_bead()
    moved = mesh.copy()
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_euler("xyz", [160, 35, -70], degrees=True).as_matrix()
    transform[:3, 3] = [0.3, -1.2, 0.45]
    moved.apply_transform(transform)
    frame_a, _, field_a, force_a = field_of(mesh)
    frame_b, _, field_b, force_b = field_of(moved)
    assert frame_b.axes[2] @ transform[:3, :3] @ frame_a.axes[2] > 0.999  # same axis, same sense
    assert frame_a.axes[2] @ [0, 0, 1] > 0.999                            # open end up
    np.testing.assert_allclose(np.median(field_b, axis=1), np.median(field_a, axis=1), rtol=0.03)
    va = forcemap.project_to_vertices(force_a.force_n, frame_a, mesh.vertices)
    vb = forcemap.project_to_vertices(force_b.force_n, frame_b, moved.vertices)
    assert np.median(np.abs(vb - va) / va) < 0.01
    assert np.mean(np.abs(vb - va) / va < 0.05) > 0.97


# -- robustness ------------------------------------------------------------------------------------
def test_holes_and_a_handle_do_not_break_the_body():
    import trimesh

    body = shell(radius=0.035, wall=0.0005, height=0.09, base=0.001, sections=96)
    rng = np.random.default_rng(0)
    keep = np.ones(len(body.faces), bool)
    keep[rng.choice(len(body.faces), size=len(body.faces) // 50, replace=False)] = False
    holed = trimesh.Trimesh(body.vertices, body.faces[keep], process=False)
    handle = trimesh.creation.torus(major_radius=0.02, minor_radius=0.004, major_sections=32,
                                    minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0, 0.045])
    debris = trimesh.creation.icosphere(subdivisions=1, radius=0.004)
    debris.apply_translation([-0.03, 0.0, 0.05])                       # junk stuck inside the wall
    mug = trimesh.util.concatenate([holed, handle, debris])
    _, raw, field, force = field_of(mug)
    assert np.isfinite(field).all() and np.isfinite(force.force_n).all()
    assert (force.force_n > 0).all()
    assert middle(field) == pytest.approx(0.0005, rel=0.1)
    mid = len(field) // 2
    assert np.quantile(field[mid], 0.9) < 0.0005 * 1.5                 # handle and junk rejected


def test_stage_runs_on_a_mug_end_to_end(tmp_path):
    import trimesh

    body = shell(radius=0.035, wall=0.0005, height=0.09, sections=64)
    handle = trimesh.creation.torus(major_radius=0.02, minor_radius=0.004, major_sections=24,
                                    minor_sections=8)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0, 0.045])
    final, result = run_stage(tmp_path, trimesh.util.concatenate([body, handle]))
    assert result["mid_wall_thickness_m"] == pytest.approx(0.0005, rel=0.1)
    assert result["zones"] == {}
    assert result["f_max_n"] == pytest.approx(json.loads((final / "zones.json").read_text())["f_max_n"])


# -- force ---------------------------------------------------------------------------------------------
def test_zone_labels_do_not_change_the_force(tmp_path):
    mesh = cup_with_bead(sections=64)
    zones = {"rim": [0.087, 0.09], "wall": [0.01, 0.087], "base": [0.0, 0.0015]}
    final_a, result = run_stage(tmp_path / "a", mesh, zones=zones)
    final_b, _ = run_stage(tmp_path / "b", mesh, zones=None)
    a, b = np.load(final_a / "forcemap.npz"), np.load(final_b / "forcemap.npz")
    np.testing.assert_array_equal(a["force_n"], b["force_n"])
    np.testing.assert_array_equal(a["vertex_force_n"], b["vertex_force_n"])
    table = json.loads((final_a / "zones.json").read_text())["zones"]
    assert set(table) == set(zones) == set(result["zones"])
    rows = (a["height_m"] >= 0.01) & (a["height_m"] <= 0.087)
    assert table["wall"]["force_n"] == pytest.approx(float(np.median(a["force_n"][rows])))
    assert table["wall"]["min_n"] <= table["wall"]["force_n"] <= table["wall"]["max_n"]
    assert table["rim"]["force_n"] > 5 * table["wall"]["force_n"]
    assert table["base"]["force_n"] > 5 * table["wall"]["force_n"]
    assert table["wall"]["z_min_m"] == 0.01


def test_doubling_the_strength_doubles_the_force_below_the_clamp():
    mesh = cup_with_bead()
    one = field_of(mesh, config())[3].force_n
    strength = float(OmegaConf.load(CONF / "material" / "paperboard.yaml").strength_pa)
    two = field_of(mesh, config(**{"material.strength_pa": 2 * strength}))[3].force_n
    clamp = float(config().forcemap.f_clamp_n)
    below = two < clamp * 0.999
    assert below.mean() > 0.5
    np.testing.assert_allclose(two[below], 2 * one[below], rtol=1e-9)
    assert (two[~below] >= one[~below]).all()


def test_brittle_material_uses_the_safety_factor():
    glass = config("soda_lime_glass").material
    assert glass.brittle
    sigma = forcemap.effective_strength_pa(glass)
    assert sigma == pytest.approx(glass.strength_pa / glass.safety_factor)
    ductile = config("pet").material
    assert forcemap.effective_strength_pa(ductile) == pytest.approx(ductile.strength_pa)


def test_doubling_the_wall_multiplies_the_mid_wall_force_by_four():
    thin = middle(field_of(shell(wall=0.0004))[3].force_n)
    thick = middle(field_of(shell(wall=0.0008))[3].force_n)
    assert thick / thin == pytest.approx(4.0, rel=0.05)
    t = 0.0004
    assert thin == pytest.approx(float(config().material.strength_pa) * t * t, rel=0.05)


# -- files -------------------------------------------------------------------------------------------
def test_read_vertex_forces_round_trip_through_the_layered_usd(tmp_path):
    from pxr import Sdf

    mesh = cup_with_bead(sections=48)
    final, result = run_stage(tmp_path, mesh)
    usda = final / "forcemap.usda"
    layer = Sdf.Layer.FindOrOpen(str(usda))
    sublayers = list(layer.subLayerPaths)
    assert sublayers and not os.path.isabs(sublayers[0])
    assert (final / sublayers[0]).resolve() == (final / "object.usda").resolve()   # a copy, beside it
    asset_points, asset_faces = forcemap.read_asset_mesh(tmp_path / "asset" / "k1" / "object.usda")
    shutil.rmtree(tmp_path / "asset")   # stages.clean may remove it: the force map stands alone
    points, faces, force = forcemap.read_vertex_forces(usda)
    np.testing.assert_array_equal(points, asset_points)
    np.testing.assert_array_equal(faces, asset_faces)
    data = np.load(final / "forcemap.npz")
    np.testing.assert_allclose(force, data["vertex_force_n"], rtol=1e-6)
    assert force.max() == pytest.approx(result["f_max_n"], rel=1e-6)
    assert data["thickness_m"].shape == data["force_n"].shape == (64, 128)
    assert data["height_m"].shape == (64,) and data["angle_rad"].shape == (128,)
    assert data["height_m"][0] > 0 and data["height_m"][-1] < 0.09
    text = usda.read_text()
    assert "primvars:graspsense:admissible_force_n" in text and 'interpolation = "vertex"' in text
    assert "primvars:displayColor" in text


def test_display_colour_is_blue_high_red_low():
    forces = np.array([0.3, 1000.0])
    low, high = forcemap.force_colors(forces, config().forcemap, forcemap.color_range(forces))
    assert low[0] > low[2] and high[2] > high[0]


def test_vertex_colours_use_the_maps_range_as_the_picture_does(tmp_path):
    from pxr import Usd, UsdGeom

    final, _ = run_stage(tmp_path, cup_with_bead(sections=48))
    data = np.load(final / "forcemap.npz")
    stage = Usd.Stage.Open(str(final / "forcemap.usda"))
    shown = np.asarray(UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Object/Geom"))
                       .GetPrimvar("displayColor").Get(), float)
    expected = forcemap.force_colors(data["vertex_force_n"], config().forcemap,
                                     forcemap.color_range(data["force_n"]))
    np.testing.assert_allclose(shown, expected, atol=1e-6)
    own = forcemap.force_colors(data["vertex_force_n"], config().forcemap,
                                forcemap.color_range(data["vertex_force_n"]))
    assert data["vertex_force_n"].min() > data["force_n"].min() and not np.allclose(shown, own, atol=1e-3)


def test_outputs_are_byte_deterministic(tmp_path):
    mesh = cup_with_bead(sections=48)
    final_a, _ = run_stage(tmp_path / "a", mesh)
    final_b, _ = run_stage(tmp_path / "b", mesh)
    for name in forcemap.STAGE.writes:
        digest = [hashlib.sha256((f / name).read_bytes()).hexdigest() for f in (final_a, final_b)]
        assert digest[0] == digest[1], name


def test_bad_config_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="forcemap.layers"):
        forcemap.check_config(config(**{"forcemap.layers": 2}).forcemap, config().material)
    with pytest.raises(UserError, match="material.strength_pa"):
        forcemap.check_config(config().forcemap, config(**{"material.strength_pa": -1}).material)
    for key, value, expected in (("material.poisson_ratio", 1.2, r"in \(-1, 0.5\]"),
                                 ("forcemap.reinforcement.gain", -1.0, ">= 0"),
                                 ("forcemap.occluder_radius_tol", -0.1, ">= 0"),
                                 ("forcemap.smoothing.height_fill_layers", "abc", ">= 0"),
                                 ("forcemap.smoothing.angle_median_bins", 0, "integer >= 1"),
                                 ("forcemap.colormap", "NoSuchMap", "matplotlib colormap")):
        bad = config(**{key: value})
        with pytest.raises(UserError, match=f"{key}={value}: expected.*{expected}"):
            forcemap.check_config(bad.forcemap, bad.material)


def test_two_bands_together_lend_a_wall_no_more_than_the_gain():
    """Bands two layers apart each lend the wall between them up to gain x its plate force; the
    sum is capped too (a wall is held at most like one clamped edge, DESIGN §6)."""
    cfg = config()
    layers, angles = 40, 16
    heights = np.linspace(0.001, 0.079, layers)
    base = np.ones((layers, angles))
    base[[18, 21]] = 100.0                      # two stiff rings, two layers of wall between them
    thickness = np.full((layers, angles), 0.0004)
    radius = np.full((layers, angles), 0.035)
    bonus, bands = forcemap.reinforcement_bonus(base, thickness, radius, heights, cfg.material, cfg.forcemap)
    gain = float(cfg.forcemap.reinforcement.gain)
    assert len(bands) == 2
    assert (bonus <= gain * 1.0 + 1e-12).all()  # wall layers: F̄ = 1 N
    assert bonus[19] == pytest.approx(gain) and bonus[20] == pytest.approx(gain)
