"""The select stage: contacts and barycentric force lookup, S_F, the functional filter per action,
the GRaCE-like utility, the interaction-mode (lambda) filter, the two picks and the output files.

Inputs are built here in the formats of stages/README.md: a thin-walled revolved cup whose vertex
force primvar is strong at the rim (z > H - 10 mm) and the base (z < 10 mm) and weak on the wall,
written as forcemap.usda; zones.json; a hand-built candidates.npz whose right answer is known.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from stages import objects, select
from stages.errors import UserError
from stages.shadow_hand import FINGERS, r6d_from_rotation
from stages.workflow import Context

CONF = Path(__file__).resolve().parents[1] / "conf" / "select" / "default.yaml"
R0, R1, H, WALL, FLOOR = 0.030, 0.040, 0.090, 0.001, 0.003   # cup: radii, height, wall, floor (m)
F_RIM, F_WALL, F_BASE = 35.0, 5.0, 80.0                      # vertex forces per band (N)
BAND = 0.010                                                 # rim / base band height (m)
TIP_OFFSET = 0.007                                           # tip site outside the surface (m)


# -- inputs ----------------------------------------------------------------------------------
def cup_mesh():
    outer = objects.resample_polyline(np.array([[R0, 0.0], [R1, H]]), 0.005)
    vertices, faces = objects.revolve(objects.vessel_meridian(outer, WALL, FLOOR), 48)
    return vertices, faces


def band_forces(vertices):
    z = vertices[:, 2]
    return np.where(z >= H - BAND, F_RIM, np.where(z <= BAND, F_BASE, F_WALL))


def write_forcemap_usda(path: Path, vertices, faces, force_n) -> None:
    """/Object/Geom Mesh with the admissible-force vertex primvar (stages/README.md)."""
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Object")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Object/Geom")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(vertices, np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in np.ravel(faces)]))
    primvar = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
        "graspsense:admissible_force_n", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
    primvar.Set(Vt.FloatArray([float(f) for f in force_n]))
    stage.GetRootLayer().Save()


def write_forcemap(folder: Path, vertices, faces, force_n) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_forcemap_usda(folder / "forcemap.usda", vertices, faces, force_n)
    zones = {"base": (0.0, BAND, F_BASE), "wall": (BAND, H - BAND, F_WALL), "rim": (H - BAND, H, F_RIM)}
    (folder / "zones.json").write_text(json.dumps({
        "zones": {k: {"force_n": f, "min_n": f, "max_n": f, "z_min_m": lo, "z_max_m": hi}
                  for k, (lo, hi, f) in zones.items()},
        "f_max_n": float(np.max(force_n))}))
    return folder


def outer_radius(z):
    return R0 + (R1 - R0) * z / H


def grasp(tips_rz_phi, approach=(-1.0, 0.0, 0.0), root=None):
    """(t_m, r6d, tip_pos_m) of a hand whose fingertip sites (th, ff, mf, rf, lf) sit at
    (radius, z, azimuth); the root 0.12 m back along the approach axis from the tips' centroid."""
    tips = np.array([[r * np.cos(p), r * np.sin(p), z] for r, z, p in tips_rz_phi])
    a = np.asarray(approach, float) / np.linalg.norm(approach)
    c1 = np.array([0.0, 1.0, 0.0])
    c1 = c1 - c1 @ a * a
    c1 /= np.linalg.norm(c1)
    rotation = np.stack([np.cross(c1, a), c1, a], axis=1)  # columns; third = the approach axis
    t = tips.mean(axis=0) - 0.12 * a if root is None else np.asarray(root, float)
    return t, r6d_from_rotation(rotation), tips


def side_grasp(z_th, z_fingers, approach=(-1.0, 0.0, 0.0)):
    """Four fingers on the +x side at heights z_fingers, the thumb opposite at z_th, all outside."""
    phis = (np.pi, -0.45, -0.15, 0.15, 0.45)
    zs = (z_th, *z_fingers)
    return grasp([(outer_radius(z) + TIP_OFFSET, z, p) for z, p in zip(zs, phis)], approach)


def inside_grasp():
    """Thumb outside the wall, four fingers inside the cup on the inner wall near the top."""
    z = H - 0.02
    r_in = outer_radius(z) - WALL - TIP_OFFSET
    tips = [(outer_radius(z) + TIP_OFFSET, z, 0.0)] + [(r_in, z, p) for p in (-0.3, -0.1, 0.1, 0.3)]
    return grasp(tips, approach=(0.0, 0.0, -1.0))


def write_candidates(folder: Path, grasps, passed, penetration_m=0.0005) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    t, r6d, tips = (np.array(x) for x in zip(*grasps))
    k = len(grasps)
    rng = np.random.default_rng(0)
    np.savez(folder / "candidates.npz", t_m=t, r6d=r6d, theta_rad=rng.uniform(0, 1, (k, 24)),
             tip_pos_m=tips, contact_pos_m=tips[:, :, None, :], energy=np.zeros(k),
             penetration_m=np.full(k, penetration_m), passed=np.asarray(passed, bool))
    return folder


# The known answer: a wall grasp with the best classical utility (side approach), a rim grasp as
# good in every respect but its approach (tilted 31 deg from below the horizontal), a base grasp that
# would be strongest but failed validation, and a hand that touches nothing.
WALL_GRASP, RIM_GRASP, BASE_GRASP, NO_CONTACT = range(4)


def known_grasps():
    return [side_grasp(0.045, (0.04, 0.045, 0.045, 0.05)),
            side_grasp(H - 0.004, (H - 0.004,) * 4, approach=(-1.0, 0.0, 0.6)),
            side_grasp(0.004, (0.004,) * 4),
            grasp([(0.12, 0.05, p) for p in (np.pi, -0.4, -0.1, 0.1, 0.4)])]


def make_ctx(tmp: Path, grasps, passed, action="pick_up", lam=0.7):
    vertices, faces = cup_mesh()
    fm = write_forcemap(tmp / "forcemap", vertices, faces, band_forces(vertices))
    cd = write_candidates(tmp / "candidates", grasps, passed)
    cfg = OmegaConf.create({"select": OmegaConf.to_container(OmegaConf.load(CONF)),
                            "task": {"action": action, "lambda": lam}})
    cfg.select.approach_check = False   # hand-placed tips, no hand posture: nothing to plan
    OmegaConf.set_readonly(cfg, True)
    out = tmp / "out"
    out.mkdir(exist_ok=True)
    return Context(stage=select.STAGE, cfg=cfg, out=out,
                   upstream={"candidates": cd, "forcemap": fm}, user_paths={})


def read_outputs(ctx):
    rows = list(csv.DictReader(open(ctx.out / "rankings.csv")))
    return rows, json.loads((ctx.out / "selection.json").read_text())


# -- tests -----------------------------------------------------------------------------------
def test_barycentric_lookup_matches_hand_computation():
    import trimesh

    vertices = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.05]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    force = np.array([2.0, 10.0, 30.0, 7.0])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    weights = np.array([0.2, 0.3, 0.5])                     # on face 0: v0, v2, v1
    surface_point = weights @ vertices[faces[0]]
    tips = (surface_point + [0.0, 0.0, -0.006])[None, None, :]  # 6 mm below the base face
    contacts = select.locate_contacts(mesh, tips, tolerance_m=0.012)
    assert contacts.in_contact[0, 0] and contacts.triangle[0, 0] == 0
    np.testing.assert_allclose(contacts.point_m[0, 0], surface_point, atol=1e-12)
    np.testing.assert_allclose(contacts.normal_out[0, 0], [0.0, 0.0, -1.0], atol=1e-12)
    f = select.contact_forces(faces, force, contacts.triangle, contacts.barycentric)
    assert f[0, 0] == pytest.approx(0.2 * 2.0 + 0.3 * 30.0 + 0.5 * 10.0)
    far = select.locate_contacts(mesh, tips - [0.0, 0.0, 0.02], tolerance_m=0.012)
    assert not far.in_contact[0, 0]


def test_contact_normal_of_an_open_mesh_faces_the_finger_side():
    """An open mesh's winding says nothing about which side is material: the normal is turned toward
    facing_m (default the query point itself). Here the wall's triangle is wound inward and the
    finger is on the +x side."""
    import trimesh

    mesh = trimesh.Trimesh(np.array([[0.0, -0.01, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.02]]),
                           np.array([[0, 2, 1]]), process=False)
    assert mesh.face_normals[0] @ [1.0, 0.0, 0.0] < 0           # wound toward -x
    on_wall = np.array([[[0.0, 0.0, 0.005]]])
    site = on_wall + [0.006, 0.0, 0.0]                          # the finger is on the +x side
    faced = select.locate_contacts(mesh, on_wall, tolerance_m=0.012, facing_m=site)
    np.testing.assert_allclose(faced.normal_out[0, 0], [1.0, 0.0, 0.0], atol=1e-12)
    behind = select.locate_contacts(mesh, on_wall - [1e-6, 0.0, 0.0], tolerance_m=0.012)
    np.testing.assert_allclose(behind.normal_out[0, 0], [-1.0, 0.0, 0.0], atol=1e-12)   # its own side
    off_wall = select.locate_contacts(mesh, site, tolerance_m=0.012)
    np.testing.assert_allclose(off_wall.normal_out[0, 0], [1.0, 0.0, 0.0], atol=1e-12)


def test_contact_normal_of_a_closed_mesh_points_out_of_the_material():
    """On a closed, consistently wound mesh the closest face's winding is the outward normal: a pad
    0.5 mm inside a box's top face (a wrap seated into the glass) whose fingertip site is above it
    gets +z, as does a pad 2 mm above it whose site is below the face's plane (a fingertip curled
    over a rim), never the -z that facing either point alone would give."""
    import trimesh

    box = trimesh.creation.box(extents=(0.04, 0.04, 0.02))
    assert box.is_volume
    pads = np.array([[[0.003, 0.002, 0.0095], [0.003, 0.002, 0.012]]])
    sites = np.array([[[0.003, 0.002, 0.016], [0.003, 0.009, 0.008]]])
    contacts = select.locate_contacts(box, pads, tolerance_m=0.012, facing_m=sites)
    np.testing.assert_allclose(contacts.normal_out[0], [[0.0, 0.0, 1.0]] * 2, atol=1e-12)
    np.testing.assert_allclose(contacts.point_m[0, :, 2], [0.01, 0.01], atol=1e-12)


def test_contact_normal_of_a_pad_past_the_middle_of_a_thin_closed_wall_faces_its_finger():
    """A closed 0.4 mm slab (x from 0 to 0.4 mm): a pad pressed 0.3 mm in from its outer face (x = 0)
    is closest to the inner face, whose winding points +x, away from the finger; with the pad and
    the fingertip site both behind that face the normal is turned round to the finger's side, -x."""
    import trimesh

    slab = trimesh.creation.box(extents=(0.0004, 0.03, 0.03))
    slab.apply_translation([0.0002, 0.0, 0.0])
    assert slab.is_volume
    pad = np.array([[[0.0003, 0.001, 0.002]]])
    site = np.array([[[-0.006, 0.001, 0.002]]])
    contacts = select.locate_contacts(slab, pad, tolerance_m=0.012, facing_m=site)
    np.testing.assert_allclose(contacts.point_m[0, 0], [0.0004, 0.001, 0.002], atol=1e-12)
    np.testing.assert_allclose(contacts.normal_out[0, 0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_planned_contacts_locate_the_fingers_that_hold_them(tmp_path):
    """A finger holding a planned contact is located at the surface point closest to its planned pad
    point, not at its tip site (which here sits 9 mm out, its nearest surface point on the wall
    under the rim band), nor the pad point moved along the plan's own normal (here tilted 60 deg,
    as the optimiser's smoothed normal can be on a 1 mm bead); fingers without one keep their tip sites,
    contacts only within the tolerance."""
    import trimesh

    vertices, faces = cup_mesh()
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    force = band_forces(vertices)
    z_rim, z_wall = H - 0.002, H - BAND - 0.01           # in the rim band / on the wall under it
    rim_point = np.array([outer_radius(z_rim), 0.0, z_rim])
    normal = np.array([H, 0.0, R0 - R1]) / np.hypot(H, R1 - R0)   # the tapered wall's outward normal
    tips = np.full((1, 5, 3), 1.0)                       # far from the cup ...
    tips[0, 0] = [outer_radius(z_wall) + 0.009, 0.0, z_wall]   # ... but the thumb's site: wall
    r_rf = outer_radius(z_wall) + 0.005
    tips[0, 3] = [r_rf * np.cos(0.5), r_rf * np.sin(0.5), z_wall]   # rf near the wall, no plan
    pad = rim_point + 0.003 * normal
    tilted = np.array([np.cos(np.radians(60.0)), 0.0, np.sin(np.radians(60.0))])
    np.savez(tmp_path / "candidates.npz", t_m=np.zeros((1, 3)), r6d=np.zeros((1, 6)),
             theta_rad=np.zeros((1, 24)), tip_pos_m=tips, penetration_m=np.zeros(1),
             passed=np.ones(1, bool), contact_pos_m=pad[None, None],
             contact_distance_m=np.full((1, 1), 0.003), contact_normal=tilted[None, None],
             contact_finger=np.zeros((1, 1), np.int64))
    cand = select.load_candidates(tmp_path / "candidates.npz")
    np.testing.assert_allclose(cand["planned_hand_m"][0, 0], pad, atol=1e-12)
    query = select.contact_query_points(cand["tip_pos_m"], cand["planned_hand_m"], cand["planned_finger"])
    contacts = select.locate_contacts(mesh, query, tolerance_m=0.012)
    np.testing.assert_allclose(contacts.point_m[0, 0], rim_point, atol=2e-4)
    along_plan = pad - 0.003 * tilted
    assert np.linalg.norm(contacts.point_m[0, 0] - along_plan) > 0.002
    f = select.contact_forces(faces, force, contacts.triangle, contacts.barycentric)
    assert contacts.in_contact[0].tolist() == [True, False, False, True, False]
    assert f[0, 0] == pytest.approx(F_RIM) and f[0, 3] == pytest.approx(F_WALL)
    by_site = select.locate_contacts(mesh, cand["tip_pos_m"], tolerance_m=0.012)
    by_site_f = select.contact_forces(faces, force, by_site.triangle, by_site.barycentric)
    assert by_site.in_contact[0, 0] and by_site_f[0, 0] == pytest.approx(F_WALL)   # what the site says


def test_every_finger_holding_a_planned_contact_is_a_contact_however_far_its_pad():
    """The grip stage presses every finger that holds a planned contact, so select counts each one
    (here the middle finger's pad 20 mm off the mesh) and no finger without one; without plan
    arrays the tolerance alone decides."""
    shape = (1, 5)
    contacts = select.Contacts(point_m=np.zeros(shape + (3,)), distance_m=np.array([[0.001, 0.02, 0.02, 0.02, 0.02]]),
                               triangle=np.zeros(shape, np.int64), barycentric=np.zeros(shape + (3,)),
                               normal_out=np.zeros(shape + (3,)),
                               in_contact=np.array([[True, False, False, False, False]]))
    cand = {"tip_pos_m": np.zeros(shape + (3,)), "planned_finger": np.array([[0, 2]])}
    assert select.planned_in_contact(contacts, cand).in_contact.tolist() == [[True, False, True, False, False]]
    unplanned = {"tip_pos_m": np.zeros(shape + (3,))}
    assert select.planned_in_contact(contacts, unplanned).in_contact.tolist() == [[True, False, False, False, False]]


def test_force_score_is_min_minus_alpha_variance_over_contacts():
    force = np.array([[4.0, 10.0, 6.0, 100.0, 8.0]])
    touch = np.array([[True, True, True, False, True]])
    f_min, f_var, s_f = select.force_score(force, touch, alpha_per_n=0.5)
    assert f_min[0] == 4.0 and f_var[0] == pytest.approx(np.var([4.0, 10.0, 6.0, 8.0]))
    assert s_f[0] == pytest.approx(4.0 - 0.5 * 5.0)
    assert select.weakest_contact(force, touch)[0] == 0
    f_min, _, s_f = select.force_score(force, np.zeros_like(touch), 0.5)
    assert np.isnan(f_min[0]) and np.isnan(s_f[0])


def test_ferrari_canny_epsilon_closure_and_friction():
    directions = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    points, normals_in = 0.04 * directions, -directions
    eps = select.ferrari_canny_epsilon(points, normals_in, np.zeros(3), 0.04, 0.5, 8)
    more = select.ferrari_canny_epsilon(points, normals_in, np.zeros(3), 0.04, 0.8, 8)
    assert 0.0 < eps < more
    one_side = select.ferrari_canny_epsilon(points[:2] * [1, 0, 0] + [0.04, 0, 0],
                                            np.array([[-1.0, 0, 0]] * 2), np.zeros(3), 0.04, 0.5, 8)
    assert one_side == 0.0
    assert select.ferrari_canny_epsilon(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), 1, .5, 8) == 0


def test_grace_utility_level_one_dominates_level_two():
    crit = {"levels": [["a", "b"], ["c"]],
            "sigma": {"a": np.array([1.0, 0.6, 0.0]), "b": np.array([1.0, 0.5, 1.0]),
                      "c": np.array([0.0, 1.0, 1.0])}}
    u = select.grace_utility(crit)
    np.testing.assert_allclose(u, [1 + 2 * 1.0 + 0.0, 1 + 2 * 0.3 + 1.0, 1 + 0.0 + 1.0])
    assert u[0] > u[2]  # a satisfied level 1 outranks any level 2


def test_object_info_finds_the_opening_of_a_cup_and_none_on_a_solid():
    import trimesh

    vertices, faces = cup_mesh()
    info = select.object_info(trimesh.Trimesh(vertices, faces, process=False),
                              OmegaConf.load(CONF).functional.opening)
    assert info.height_m == pytest.approx(H) and info.max_radius_m == pytest.approx(R1)
    assert info.opening_radius_m == pytest.approx(R1 - WALL, abs=0.0005)
    assert info.opening_floor_z_m == pytest.approx(FLOOR)
    solid = trimesh.creation.cylinder(radius=0.03, height=0.1)
    solid.apply_translation([0, 0, 0.05])
    assert select.object_info(solid, OmegaConf.load(CONF).functional.opening).opening_radius_m is None


def test_known_answer_baseline_on_the_wall_ours_on_the_rim(tmp_path):
    ctx = make_ctx(tmp_path, known_grasps(), passed=[True, True, False, True])
    result = select.run(ctx)
    rows, sel = read_outputs(ctx)

    assert sel["ok"] and sel["error"] is None
    assert sel["baseline"]["index"] == WALL_GRASP and sel["baseline"]["zone"] == "wall"
    assert sel["ours"]["index"] == RIM_GRASP and sel["ours"]["zone"] == "rim"
    assert sel["ours"]["f_min_n"] == pytest.approx(F_RIM, rel=1e-6)
    assert sel["baseline"]["f_min_n"] == pytest.approx(F_WALL, rel=1e-6)
    assert result["ratio"] == pytest.approx(F_RIM / F_WALL) and result["ratio"] >= 5
    assert result["baseline"]["zone"] == "wall" and result["ours"]["zone"] == "rim"
    # the baseline really is the utility's argmax among the eligible, and knows no forces
    u = {int(r["index"]): float(r["U"]) for r in rows}
    assert u[WALL_GRASP] > u[RIM_GRASP]
    # how far each zone's best grasp ranks (the failed base grasp is not ranked)
    assert sel["best_rank_by_zone"] == result["best_rank_by_zone"] == {"rim": 2, "wall": 1}
    assert sel["f_max_n"] == pytest.approx(F_BASE)
    assert sel["counts"] == {"candidates": 4, "validated": 3, "with_contacts": 2, "functional": 2,
                             "interaction_mode": 2, "approach_blocked": 0, "pool": 2, "pool_last_rank": 2}
    # every candidate in the table, with its discard reason
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    assert rows[BASE_GRASP]["discard_reason"].startswith("not validated")
    assert rows[NO_CONTACT]["discard_reason"].startswith("0 contacts (fingers holding a planned contact, or "
                                                         "tip sites within contacts.tolerance_m=0.012 m")
    assert rows[WALL_GRASP]["discard_reason"] == rows[RIM_GRASP]["discard_reason"] == ""
    assert rows[BASE_GRASP]["zone"] == "base" and float(rows[BASE_GRASP]["f_min_n"]) == F_BASE
    assert [rows[RIM_GRASP][f"zone_{f}"] for f in FINGERS] == ["rim"] * 5


def test_pick_carries_the_full_grasp(tmp_path):
    grasps = known_grasps()
    ctx = make_ctx(tmp_path, grasps, passed=[True, True, False, True])
    select.run(ctx)
    _, sel = read_outputs(ctx)
    ours = sel["ours"]
    t, r6d, tips = grasps[RIM_GRASP]
    np.testing.assert_allclose(ours["t_m"], t)
    np.testing.assert_allclose(ours["r6d"], r6d)
    np.testing.assert_allclose(ours["tip_pos_m"], tips)
    assert len(ours["theta_rad"]) == 24 and ours["fingers"] == list(FINGERS)
    assert len(ours["contact_force_n"]) == 5 and all(f is not None for f in ours["contact_force_n"])
    assert ours["contact_zones"] == ["rim"] * 5
    for point, tip in zip(ours["contact_point_m"], tips):
        assert np.linalg.norm(np.subtract(tip, point)) == pytest.approx(TIP_OFFSET, abs=0.001)


def test_lambda_filter_only_for_delicate_modes(tmp_path):
    grasps, passed = known_grasps(), [True, True, False, True]
    # gently: lambda * F_max = 0.3 * 80 = 24 N: the wall grasp (5 N) goes, the rim (35 N) stays;
    # the baseline still knows no forces and keeps the wall grasp
    ctx = make_ctx(tmp_path / "gently", grasps, passed, lam=0.3)
    select.run(ctx)
    rows, sel = read_outputs(ctx)
    assert sel["ok"] and sel["baseline"]["index"] == WALL_GRASP and sel["ours"]["index"] == RIM_GRASP
    assert rows[WALL_GRASP]["discard_reason"].startswith("interaction mode")
    assert "< lambda*F_max=24 N" in rows[WALL_GRASP]["discard_reason"]
    assert sel["counts"]["interaction_mode"] == 1
    assert sel["counts"]["pool"] == 1 and sel["counts"]["pool_last_rank"] == 2   # the rim, 2nd by U
    # above delicate_lambda nothing is discarded for its forces
    ctx = make_ctx(tmp_path / "default", grasps, passed, lam=0.7)
    select.run(ctx)
    rows, _ = read_outputs(ctx)
    assert not any(r["discard_reason"].startswith("interaction mode") for r in rows)
    # lambda = 0.5 <= delicate_lambda: 40 N threshold removes the rim too: a flag, not a crash
    ctx = make_ctx(tmp_path / "half", grasps, passed, lam=0.5)
    result = select.run(ctx)
    rows, sel = read_outputs(ctx)
    assert not sel["ok"] and sel["ours"] is None and "interaction-mode" in sel["error"]
    assert sel["baseline"]["index"] == WALL_GRASP and result["ratio"] is None
    assert rows[RIM_GRASP]["discard_reason"].startswith("interaction mode")


def test_functional_filter_per_action(tmp_path):
    grasps = [side_grasp(0.03, (0.035, 0.045, 0.055, 0.065)),      # spans the body's middle
              side_grasp(H - 0.004, (H - 0.004,) * 4),               # pinches the rim from outside
              inside_grasp()]                                        # fingers inside the cup
    mid, rim, inside = range(3)
    verdicts = {}
    for action in ("pick_up", "pick_and_place", "hand_over"):
        ctx = make_ctx(tmp_path / action, grasps, [True] * 3, action=action)
        select.run(ctx)
        rows, sel = read_outputs(ctx)
        assert sel["action"] == action
        verdicts[action] = [r["discard_reason"] for r in rows]
    assert verdicts["pick_up"] == ["", "", ""]                       # weakest: keeps all
    pnp = verdicts["pick_and_place"]
    assert pnp[mid] == pnp[rim] == "" and "opening_clear" in pnp[inside]
    handover = verdicts["hand_over"]
    assert "free_band" in handover[mid] and handover[rim] == "" and handover[inside] == ""


def test_nothing_eligible_is_a_flag_and_outputs_are_deterministic(tmp_path):
    grasps = known_grasps()
    ctx = make_ctx(tmp_path, grasps, passed=[False] * 4)
    result = select.run(ctx)
    _, sel = read_outputs(ctx)
    assert not sel["ok"] and sel["baseline"] is None and sel["ours"] is None
    assert "no candidate" in sel["error"] and result["ok"] is False
    # identical inputs give identical bytes
    first = make_ctx(tmp_path / "a", grasps, [True, True, False, True])
    second = make_ctx(tmp_path / "b", grasps, [True, True, False, True])
    select.run(first), select.run(second)
    for name in ("rankings.csv", "selection.json"):
        assert (first.out / name).read_bytes() == (second.out / name).read_bytes()


def test_unknown_action_is_a_user_error(tmp_path):
    ctx = make_ctx(tmp_path, known_grasps(), [True] * 4, action="juggle")
    with pytest.raises(UserError, match="task.action=juggle"):
        select.run(ctx)


@pytest.mark.parametrize("contacts", ["squeeze", "executed", "planned"])
def test_stability_is_scored_on_the_contacts_the_grip_will_hold(tmp_path, contacts):
    """Three copies of one wall grasp (its fingertip contacts in force closure). Without squeeze
    arrays in candidates.npz, epsilon is the fingertips'. With them, epsilon_squeeze: the first's
    contacts all push from one side (no closure: 0), the second's are a closing set (its epsilon,
    not the fingertips'), the third had none pressing (0); zero-force padding is not a contact.
    The second is an enveloping grasp (closing targets). stability.contacts picks the epsilon U
    uses: squeeze for all, planned for all, or executed (squeeze for the enveloping one only). U
    follows it. (Flipping every normal leaves epsilon unchanged with a symmetric cone, so the
    sign into the object is tested in test_candidates, on what MuJoCo reports.)"""
    wall = side_grasp(0.045, (0.04, 0.045, 0.045, 0.05))
    ctx = make_ctx(tmp_path, [wall] * 3, passed=[True] * 3)
    cfg = OmegaConf.to_container(ctx.cfg)
    cfg["select"]["utility"]["stability"]["contacts"] = contacts
    ctx = Context(stage=ctx.stage, cfg=OmegaConf.create(cfg), out=ctx.out, upstream=ctx.upstream,
                  user_paths=ctx.user_paths)
    select.run(ctx)
    plain, _ = read_outputs(ctx)
    assert all(r["epsilon"] == r["epsilon_fingertips"] and float(r["epsilon"]) > 0 for r in plain)
    assert all(int(r["squeeze_contacts"]) == 0 for r in plain)

    path = tmp_path / "candidates" / "candidates.npz"
    arrays = dict(np.load(path))
    count = 6
    pos, normal = np.full((3, count, 3), np.nan), np.full((3, count, 3), np.nan)
    force = np.zeros((3, count))
    z = 0.045
    one_side = [(outer_radius(z), 0.0, z + dz) for dz in (-0.01, 0.0, 0.01)]
    pos[0, :3], normal[0, :3], force[0, :3] = one_side, [-1.0, 0.0, 0.0], [2.0, 1.5, 1.0]
    phis = np.array([0.0, 2.1, 4.2, 1.0, 3.1, 5.2])
    zs = np.array([0.03, 0.03, 0.03, 0.06, 0.06, 0.06])
    ring = np.stack([outer_radius(zs) * np.cos(phis), outer_radius(zs) * np.sin(phis), zs], axis=1)
    pos[1], force[1] = ring, 1.0
    normal[1] = -np.stack([np.cos(phis), np.sin(phis), np.zeros(6)], axis=1)
    closing = np.full((3, 24), np.nan)
    closing[1] = 0.5
    # the plan: every finger holds its tip's contact, but the first grasp's little finger none (its
    # slot went to the ring finger): the grip would not press it, though its tip touches the wall
    tip = arrays["tip_pos_m"]
    phi = np.arctan2(tip[..., 1], tip[..., 0])
    plan_finger = np.array([[0, 1, 2, 3, 3], [0, 1, 2, 3, 4], [0, 1, 2, 3, 4]])
    plan_pos = np.take_along_axis(tip, plan_finger[..., None], axis=1)
    plan_normal = np.take_along_axis(np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1),
                                     plan_finger[..., None], axis=1)
    arrays.update(contact_pos_m=plan_pos, contact_normal=plan_normal, contact_finger=plan_finger,
                  contact_distance_m=np.full((3, 5), TIP_OFFSET))
    np.savez(path, **arrays, squeeze_contact_pos_m=pos, squeeze_contact_normal=normal,
             squeeze_contact_force_n=force, wrap_target_rad=closing)
    select.run(ctx)
    rows, _ = read_outputs(ctx)
    squeezed = [float(r["epsilon_squeeze"]) for r in rows]
    every_tip = [float(r["epsilon_fingertips"]) for r in rows]
    tips = [float(r["epsilon_planned"]) for r in rows]
    assert [int(r["squeeze_contacts"]) for r in rows] == [3, 6, 0]
    assert every_tip[0] > 0 and every_tip[1] == pytest.approx(every_tip[2])
    assert tips[1:] == pytest.approx(every_tip[1:], rel=1e-6)  # every finger holds a planned contact
    assert tips[0] < every_tip[0] - 1e-4                     # without the little finger the grip presses
    assert squeezed[0] == 0.0 and squeezed[2] == 0.0
    obj = select.object_info(select.load_surface(tmp_path / "forcemap" / "forcemap.usda").mesh,
                             OmegaConf.load(CONF).functional.opening)
    st = OmegaConf.load(CONF).utility.stability
    expected = select.ferrari_canny_epsilon(ring, normal[1], obj.center_m, obj.torque_scale_m,
                                            st.friction, st.cone_edges)
    assert expected > 0 and squeezed[1] == pytest.approx(expected, rel=1e-5)
    assert expected != pytest.approx(tips[1], rel=1e-3)
    used = {"squeeze": squeezed, "planned": tips, "executed": [tips[0], squeezed[1], tips[2]]}[contacts]
    assert [float(r["epsilon"]) for r in rows] == pytest.approx(used, rel=1e-6)
    u = [float(r["U"]) for r in rows]
    for a, b in ((0, 1), (0, 2), (1, 2)):         # the same grasp but for epsilon: U follows it
        assert (u[a] > u[b]) == (used[a] > used[b])


def test_the_planned_epsilon_takes_the_fingers_the_grip_presses_and_wraps_need_a_plan():
    """planned_fingers: the fingers holding a planned contact (every finger without plan arrays);
    enveloping_grasps: rows of wholly finite closing targets, with a plan (the grip closes those
    with its servos; a partly NaN row, or no plan arrays, is a fingertip grasp)."""
    tips = np.zeros((3, 5, 3))
    assert select.planned_fingers({"tip_pos_m": tips}).all()
    cand = {"tip_pos_m": tips, "passed": np.ones(3, bool),
            "planned_finger": np.array([[0, 1, 2, 2], [0, 1, 2, 3], [0, 4, -1, -1]])}
    np.testing.assert_array_equal(select.planned_fingers(cand), [[1, 1, 1, 0, 0], [1, 1, 1, 1, 0], [1, 0, 0, 0, 1]])
    closing = np.full((3, 24), 0.4)
    closing[1, 5] = np.nan
    cand["wrap_target_rad"] = closing
    np.testing.assert_array_equal(select.enveloping_grasps(cand), [True, False, True])
    assert not select.enveloping_grasps({k: v for k, v in cand.items() if k != "planned_finger"}).any()
    assert not select.enveloping_grasps({k: v for k, v in cand.items() if k != "wrap_target_rad"}).any()
    with pytest.raises(ValueError, match="stability contacts 'tips'"):
        select.stability_epsilon("tips", np.zeros(3), np.zeros(3), np.zeros(3, bool))


def test_an_unknown_stability_contact_set_is_refused_before_anything_is_written(tmp_path):
    ctx = make_ctx(tmp_path, [side_grasp(0.045, (0.04, 0.045, 0.045, 0.05))], passed=[True])
    cfg = OmegaConf.to_container(ctx.cfg)
    cfg["select"]["utility"]["stability"]["contacts"] = "fingertips"
    ctx = Context(stage=ctx.stage, cfg=OmegaConf.create(cfg), out=ctx.out, upstream=ctx.upstream,
                  user_paths=ctx.user_paths)
    with pytest.raises(UserError, match="select.utility.stability.contacts=fingertips: expected one of executed"):
        select.run(ctx)
    assert not any(ctx.out.iterdir())


@pytest.mark.parametrize("key, value, expected", [
    ("contacts.min_count", 0, "an integer >= 1"), ("contacts.min_count", -1, "an integer >= 1"),
    ("contacts.min_count", 1.5, "an integer >= 1"), ("contacts.min_count", "two", "an integer >= 1"),
    ("top_m", 0, "an integer >= 1"), ("functional.tau", 1.5, r"a number in \[0, 1\]"),
    ("delicate_lambda", -0.1, r"a number in \[0, 1\]"), ("alpha_per_n", -1.0, "a number >= 0"),
    ("contacts.tolerance_m", 0.0, r"a positive number \(m\)"),
    ("contacts.include_squeeze", "false", "true or false"), ("approach_check", "no", "true or false"),
    ("utility.stability.scale", -0.02, "a positive number"),
    ("utility.stability.cone_edges", 0, "an integer >= 3"),
    ("utility.stability.cone_edges", "eight", "an integer >= 3"),
    ("utility.stability.friction", -0.5, "a number >= 0"),
    ("utility.stability.offset", "high", "a finite number"),
    ("utility.collision.scale_m", "abc", r"a positive number \(m\)"),
    ("utility.reachability.root_height_scale_m", 0.0, r"a positive number \(m\)"),
    ("utility.reachability.approach_axis", [0.0, 1.0], r"a non-zero 3-vector \[x, y, z\] in the hand root frame"),
    ("utility.reachability.approach_axis", [0.0, 0.0, 0.0], r"a non-zero 3-vector .*"),
    ("utility.reachability.approach_axis", "001", r"a non-zero 3-vector .*"),
    ("functional.cues.pick_up", "opening_clear", r"a list of cues \(some of: opening_clear, free_band; \[\] for none\)"),
    ("functional.free_band.width_m", 0.0, r"a positive number \(m\)"),
    ("functional.opening.edge_m", -0.001, "a number >= 0")])
def test_a_setting_no_selection_could_use_is_refused_before_anything_is_written(tmp_path, key, value, expected):
    """With min_count 0 a grasp with no contact (no F*, S_F NaN) could enter the pool; with
    top_m 0 there is no pool to pick ours from; a string "false" would read as true; a negative
    logistic width turns a criterion upside down (the no-contact hand would rank first)."""
    ctx = make_ctx(tmp_path, [side_grasp(0.045, (0.04, 0.045, 0.045, 0.05))], passed=[True])
    cfg = OmegaConf.create(OmegaConf.to_container(ctx.cfg))
    OmegaConf.update(cfg, f"select.{key}", value, merge=False)
    ctx = Context(stage=ctx.stage, cfg=cfg, out=ctx.out, upstream=ctx.upstream, user_paths=ctx.user_paths)
    shown = OmegaConf.select(cfg, f"select.{key}")
    with pytest.raises(UserError, match="^" + re.escape(f"select.{key}={shown}: expected ") + expected + "$"):
        select.run(ctx)
    assert not any(ctx.out.iterdir())


def test_the_approach_axis_is_taken_as_a_direction():
    """approach_axis is a direction in the hand root frame: its length does not weigh the
    reachability criterion (2x the axis would double approach_z)."""
    axis = select.approach_axis_local(OmegaConf.create({"approach_axis": [0.0, 0.0, 2.0]}))
    np.testing.assert_allclose(axis, [0.0, 0.0, 1.0])


def test_a_force_map_with_a_missing_value_is_refused_before_anything_is_written(tmp_path):
    """A NaN vertex force would make F_max NaN, switch the lambda filter off and write NaN into
    selection.json: the map is refused in one line that names it."""
    ctx = make_ctx(tmp_path, known_grasps(), passed=[True, True, False, True], lam=0.3)
    vertices, faces = cup_mesh()
    force = band_forces(vertices)
    force[vertices[:, 2] < BAND] = np.nan
    usda = ctx.upstream["forcemap"] / "forcemap.usda"
    usda.unlink()
    write_forcemap_usda(usda, vertices, faces, force)
    n_bad = int(np.isnan(force).sum())
    with pytest.raises(UserError, match=re.escape(f"{usda}: {n_bad} of {len(force)} values of "
                                                  "primvars:graspsense:admissible_force_n are not finite")):
        select.run(ctx)
    assert not any(ctx.out.iterdir())


def test_a_bad_approach_planner_setting_is_refused_not_counted_as_every_picks_refusal(tmp_path):
    """The approach check counts a UserError raised while planning one pick as that pick's
    refusal; a planner setting that no pick could run with is refused before, in one line."""
    ctx = make_ctx(tmp_path, [side_grasp(0.045, (0.04, 0.045, 0.045, 0.05))], passed=[True])
    cfg = OmegaConf.to_container(ctx.cfg)
    cfg["select"]["approach_check"] = True
    cfg["grip"] = OmegaConf.to_container(OmegaConf.load(CONF.parents[1] / "grip" / "default.yaml"))
    cfg["grip"]["approach"]["directions"] = ["contact"]
    ctx = Context(stage=ctx.stage, cfg=OmegaConf.create(cfg), out=ctx.out, upstream=ctx.upstream,
                  user_paths=ctx.user_paths)
    with pytest.raises(UserError, match=r"grip.approach.directions=\['contact'\]: expected"):
        select.run(ctx)
    assert not any(ctx.out.iterdir())


def test_a_pool_grasp_without_a_score_is_never_ours():
    """An S_F of NaN (nothing scored) ranks below every number, wherever it is in the pool."""
    everyone = np.ones(3, bool)
    for s_f in (np.array([np.nan, 5.0, 1.0]), np.array([5.0, np.nan, 1.0]), np.array([1.0, 5.0, np.nan])):
        table = select.decide(everyone, everyone, np.ones(3), 0.5, everyone, np.array([3.0, 2.0, 1.0]), s_f, 3)
        assert table["ours"] == int(np.nanargmax(s_f))


def test_the_approach_check_replaces_blocked_grasps_in_order_of_u():
    """Asked only of the grasps that would be the baseline or enter the pool, best U first; a
    blocked one is discarded with its reason and the next by U takes its place; a blocked
    baseline outside the interaction mode keeps that as its first failed filter; the eligible
    zones' best ranks leave blocked grasps out; and when the check empties a pick, the error
    says so."""
    u = np.array([5.0, 4.0, 3.0, 2.0, 1.0, 0.5])
    s_f = np.array([1.0, 9.0, 2.0, 3.0, 8.0, 7.0])
    everyone = np.ones(6, bool)
    delicate = np.ones(6, bool)
    asked, refused = [], {0, 1}

    def blocked(i):
        asked.append(i)
        return "no approach: test" if i in refused else None

    table = select.decide(everyone, everyone, np.ones(6), 0.5, delicate, u, s_f, 2, blocked)
    assert asked == [0, 1, 2, 3]                      # by U, and no further than the pool needs
    assert table["baseline"] == 2 and table["pool"] == [2, 3] and table["ours"] == 3
    assert table["approach"] == {0: "no approach: test", 1: "no approach: test"}
    assert list(table["stage"]) == ["approach", "approach", "ok", "ok", "top_m", "top_m"]
    assert table["counts"]["approach_blocked"] == 2
    zones = ["rim", "wall", "wall", "wall", "rim", "wall"]
    assert select.best_rank_by_zone(table["rank_u"], zones, table["approach"]) == {"rim": 5, "wall": 3}
    unchecked = select.decide(everyone, everyone, np.ones(6), 0.5, delicate, u, s_f, 2)
    assert unchecked["baseline"] == 0 and unchecked["ours"] == 1 and unchecked["approach"] == {}
    # grasp 2 outside the interaction mode: still asked as the baseline, and blocked it gives way
    asked.clear()
    delicate[2] = False
    refused = {0, 1, 2}
    table = select.decide(everyone, everyone, np.ones(6), 0.5, delicate, u, s_f, 2, blocked)
    assert asked == [0, 1, 2, 3, 4] and table["baseline"] == 3 and table["pool"] == [3, 4]
    assert table["stage"][2] == "interaction_mode" and 2 in table["approach"]
    # everything blocked: no picks, and the errors name the approach check
    refused = set(range(6))
    table = select.decide(everyone, everyone, np.ones(6), 0.5, np.ones(6, bool), u, s_f, 2, blocked)
    assert table["baseline"] is None and table["ours"] is None
    record = select.selection_record({"baseline": None, "ours": None}, table, zones, 10.0, 0.7,
                                     "pick_up", 2, 0.5)
    assert not record["ok"] and "approach check discarded 6" in record["error"]
    refused = {2, 3, 4, 5}                            # the baseline (0, outside the mode) is fine
    delicate = np.array([False, False, True, True, True, True])
    table = select.decide(everyone, everyone, np.ones(6), 0.5, delicate, u, s_f, 2, blocked)
    assert table["baseline"] == 0 and table["ours"] is None
    record = select.selection_record({"baseline": {}, "ours": None}, table, zones, 10.0, 0.7,
                                     "pick_up", 2, 0.5)
    assert record["error"].startswith("no candidate for ours: the approach check discarded every one of the 4")


def test_the_approach_check_runs_the_grip_planner_on_the_real_scene(tmp_path):
    """select.approach_check plans each pick with the grip stage's scene (table included) and
    planner, on the config view select's cache key holds and from the validation's planned
    contacts (candidates.npz): a hand above the cup can be approached, one whose fingers are sunk
    in the table cannot, and a pick the grip stage refuses is a reason, not a crash."""
    import mujoco

    from candidates_fixtures import write_cup_collision
    from stages import candidates as C
    from stages import shadow_hand as sh
    from stages.workflow import select_config

    root = Path(__file__).resolve().parents[1] / "conf"
    asset = tmp_path / "asset"
    asset.mkdir()
    write_cup_collision(asset)
    physics = json.loads((asset / "physics.json").read_text())
    full = OmegaConf.create({"select": OmegaConf.load(CONF), "hand": OmegaConf.load(root / "hand" / "shadow.yaml"),
                             "grip": OmegaConf.load(root / "grip" / "default.yaml"),
                             "task": {"action": "pick_up", "lambda": 0.7}})
    cfg = OmegaConf.create(select_config(full, select.STAGE.config))    # what select.run is given
    model = C.validation_model(asset / "collision.xml", physics, full.hand,
                               OmegaConf.load(root / "candidates" / "default.yaml").validation)
    data = mujoco.MjData(model)
    down = sh.r6d_from_rotation(np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]))   # fingers down
    roots = [[0.0, 0.0, 0.35],      # fingertips ~0.1 m above the cup's rim, nothing below them
             [0.0, 0.15, 0.05]]     # beside the cup, the fingers 0.1 m deep in the table
    theta = np.zeros(24)
    tips = []
    for t in roots:
        sh.set_grasp(model, data, t, down, theta)
        tips.append([data.site_xpos[model.site(sh.TIP_SITES[f]).id].copy() for f in FINGERS])
    tips = np.array(tips)                                               # (2, 5, 3)
    (tmp_path / "candidates").mkdir()
    np.savez(tmp_path / "candidates" / "candidates.npz", t_m=np.array(roots), r6d=np.array([down] * 2),
             theta_rad=np.zeros((2, 24)), tip_pos_m=tips, passed=np.ones(2, bool),
             contact_pos_m=tips[:, :4], contact_normal=np.tile([0.0, 0.0, 1.0], (2, 4, 1)),
             contact_distance_m=np.full((2, 4), 0.004), contact_finger=np.tile(np.arange(4), (2, 1)),
             squeeze_theta_rad=np.zeros((2, 24)))
    vertices, faces = cup_mesh()
    forcemap = write_forcemap(tmp_path / "forcemap", vertices, faces, band_forces(vertices))
    ctx = Context(stage=select.STAGE, cfg=cfg, out=tmp_path, user_paths={},
                  upstream={"candidates": tmp_path / "candidates", "forcemap": forcemap, "asset": asset})

    def pick(i):
        return {"index": i, "t_m": roots[i], "r6d": list(down), "theta_rad": list(theta),
                "tip_pos_m": tips[i].tolist()}

    blocked = select.approach_check(ctx, select.load_surface(forcemap / "forcemap.usda"), pick)
    assert blocked(0) is None
    reason = blocked(1)
    assert reason is not None and reason.startswith("no approach: the best of")
    assert float(reason.split("passes ")[1].split(" mm")[0]) > 50.0
    # no planned contacts and no fingertip near a contact point: the grip stage's own refusal
    np.savez(tmp_path / "candidates" / "candidates.npz", t_m=np.array(roots), passed=np.ones(2, bool))
    lost = {"index": None, "t_m": roots[0], "r6d": list(down), "theta_rad": list(theta),
            "tip_pos_m": tips[0].tolist(), "contact_point_m": [None] * 5}
    assert select.approach_check(ctx, select.load_surface(forcemap / "forcemap.usda"),
                                 lambda i: lost)(0).startswith("grip cannot run it: selection.json pick")


def add_squeeze_contacts(tmp_path: Path, per_grasp: dict, count: int = 6) -> None:
    """Append squeeze_contact_* to the written candidates.npz: per_grasp {index: [(r, z, phi,
    force_n)]} contacts on the outer wall, normals into the object; the other grasps none."""
    path = tmp_path / "candidates" / "candidates.npz"
    arrays = dict(np.load(path))
    k = len(arrays["passed"])
    pos, normal, force = np.full((k, count, 3), np.nan), np.full((k, count, 3), np.nan), np.zeros((k, count))
    for i, contacts in per_grasp.items():
        for c, (r, z, phi, f) in enumerate(contacts):
            pos[i, c] = (r * np.cos(phi), r * np.sin(phi), z)
            normal[i, c] = (-np.cos(phi), -np.sin(phi), 0.0)
            force[i, c] = f
    np.savez(path, **arrays, squeeze_contact_pos_m=pos, squeeze_contact_normal=normal,
             squeeze_contact_force_n=force)


def test_a_squeeze_contact_on_the_wall_makes_a_rim_grasp_a_wall_grasp(tmp_path):
    """The rim grasp's fingertips are all on the rim, but in the validation's squeeze a phalanx
    also pressed the wall: its weakest contact, its zone and S_F are the wall's, so ours is no
    longer the rim grasp; the lambda filter names that contact. Without include_squeeze the
    fingertips alone decide (the issue's definition)."""
    z_rim, z_wall = H - 0.004, 0.05
    rim_presses = [(outer_radius(z_rim), z_rim, p, 1.0) for p in (np.pi, -0.3, 0.3)]
    wall_phalanx = [(outer_radius(z_wall), z_wall, 0.0, 0.4)]
    grasps, passed = known_grasps(), [True, True, False, True]

    ctx = make_ctx(tmp_path / "rim_only", grasps, passed)
    add_squeeze_contacts(tmp_path / "rim_only", {RIM_GRASP: rim_presses})
    select.run(ctx)
    rows, sel = read_outputs(ctx)
    assert sel["ours"]["index"] == RIM_GRASP and sel["ours"]["zone"] == "rim"
    assert float(rows[RIM_GRASP]["F_squeeze_min_n"]) == pytest.approx(F_RIM, rel=1e-6)

    ctx = make_ctx(tmp_path / "phalanx", grasps, passed)
    add_squeeze_contacts(tmp_path / "phalanx", {RIM_GRASP: rim_presses + wall_phalanx})
    select.run(ctx)
    rows, sel = read_outputs(ctx)
    rim = rows[RIM_GRASP]
    assert rim["zone"] == "wall" and rim["weakest"] == "squeeze3" and rim["zone_squeeze_min"] == "wall"
    assert float(rim["f_min_n"]) == pytest.approx(F_WALL, rel=1e-6)
    assert [rim[f"zone_{f}"] for f in FINGERS] == ["rim"] * 5          # the fingertips are on the rim
    assert sel["ours"]["zone"] == "wall"
    assert sel["best_rank_by_zone"] == {"wall": 1}                    # no grasp is a rim grasp now
    assert sel["best_rank_by_fingertip_zone"] == {"rim": 2, "wall": 1}   # by its fingertips it would be

    # the rim grasp alone validated: both picks are it, and say which contact is their weakest
    ctx = make_ctx(tmp_path / "phalanx_alone", grasps, [False, True, False, False])
    add_squeeze_contacts(tmp_path / "phalanx_alone", {RIM_GRASP: rim_presses + wall_phalanx})
    result = select.run(ctx)
    _, sel = read_outputs(ctx)
    for pick in (sel["ours"], result["ours"]):
        assert pick["index"] == RIM_GRASP and pick["zone"] == "wall" and pick["weakest_contact"] == "squeeze3"
        assert pick["f_min_n"] == pytest.approx(F_WALL, rel=1e-6)
        assert pick["f_min_fingertips_n"] == pytest.approx(F_RIM, rel=1e-6)   # what grip's targets use
    # where the viewer marks the weakest contact: the phalanx's point on the wall, not a fingertip
    np.testing.assert_allclose(sel["ours"]["weakest_point_m"], [outer_radius(z_wall), 0.0, z_wall], atol=1e-3)

    ctx = make_ctx(tmp_path / "phalanx_gently", grasps, passed, lam=0.3)
    add_squeeze_contacts(tmp_path / "phalanx_gently", {RIM_GRASP: rim_presses + wall_phalanx})
    select.run(ctx)
    rows, sel = read_outputs(ctx)
    assert rows[RIM_GRASP]["discard_reason"].startswith("interaction mode: F_squeeze3=5 N")
    assert sel["ours"] is None

    ctx = make_ctx(tmp_path / "tips", grasps, passed)
    add_squeeze_contacts(tmp_path / "tips", {RIM_GRASP: rim_presses + wall_phalanx})
    cfg = OmegaConf.to_container(ctx.cfg)
    cfg["select"]["contacts"]["include_squeeze"] = False
    ctx = Context(stage=ctx.stage, cfg=OmegaConf.create(cfg), out=ctx.out, upstream=ctx.upstream,
                  user_paths={})
    select.run(ctx)
    rows, sel = read_outputs(ctx)
    assert sel["ours"]["index"] == RIM_GRASP and sel["ours"]["zone"] == "rim"
    assert rows[RIM_GRASP]["weakest"] in FINGERS


def test_the_filters_keep_their_boundaries_and_ties_go_to_the_lower_index():
    """F_k = lambda F_max is admissible (discarded: F_k < lambda F_max), P(c_F) = tau_F passes
    (kept: P >= tau_F), and equal U or equal S_F pick the lower index."""
    touch = np.ones((2, 2), bool)
    keep = select.interaction_mode_keep(np.array([[24.0, 30.0], [23.9, 30.0]]), touch, 0.5, 48.0, 0.5)
    assert list(keep) == [True, False]
    everyone = np.ones(3, bool)
    table = select.decide(everyone, everyone, np.array([0.5, 0.4999, 1.0]), 0.5, everyone,
                          np.array([2.0, 3.0, 2.0]), np.array([1.0, 9.0, 1.0]), 5)
    assert list(table["stage"]) == ["ok", "functional", "ok"]
    assert table["baseline"] == 0 and table["ours"] == 0 and table["pool"] == [0, 2]
    table = select.decide(everyone, everyone, np.ones(3), 0.5, everyone, np.array([1.0, 2.0, 2.0]),
                          np.array([5.0, 1.0, 5.0]), 5)
    assert table["baseline"] == 1 and table["pool"] == [1, 2, 0] and table["ours"] == 0


def test_a_grasp_refused_as_the_baseline_outside_the_interaction_mode_says_both_reasons():
    """The interaction mode does not filter the baseline, so the best grasp by U is asked as the
    baseline even when its forces keep it from the pool; when it cannot be approached, its
    discard reason says that too, or rankings.csv would not tell why it is not the baseline."""
    everyone = np.ones(2, bool)
    delicate = np.array([False, True])
    table = select.decide(everyone, everyone, np.ones(2), 0.5, delicate, np.array([2.0, 1.0]),
                          np.array([1.0, 9.0]), 5, lambda i: "no approach: test" if i == 0 else None)
    assert table["baseline"] == 1 and table["stage"][0] == "interaction_mode"
    cfg = OmegaConf.load(CONF)
    force = np.array([[5.0, 35.0], [35.0, 35.0]])
    reasons = [select.discard_reason(i, table, [2, 2], np.ones(2), [{}, {}], np.array([0, 0]), force,
                                     0.3, 80.0, cfg) for i in range(2)]
    assert reasons[0] == ("interaction mode: F_th=5 N < lambda*F_max=24 N (lambda=0.3); "
                          "as the baseline: no approach: test")
    assert reasons[1] == ""
