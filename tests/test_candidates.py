"""The candidates stage: energy terms, optimisation, MuJoCo validation and its files, on a small cup
built here (tests/candidates_fixtures.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from candidates_fixtures import CUP, cup_profile, write_cup_collision, write_cup_mesh

CONF = Path(__file__).resolve().parents[1] / "conf"


def _cfg(**overrides):
    cfg = OmegaConf.create({"candidates": OmegaConf.load(CONF / "candidates" / "default.yaml"),
                            "hand": OmegaConf.load(CONF / "hand" / "shadow.yaml"),
                            "material": {"friction_static": CUP["friction"]}})
    cfg.merge_with_dotlist([f"candidates.{k}={v}" for k, v in overrides.items()])
    return cfg


@pytest.fixture(scope="module")
def cup(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cup")
    write_cup_mesh(folder)
    write_cup_collision(folder)
    return folder


@pytest.fixture(scope="module")
def problem(cup):
    import trimesh

    from stages import candidates as C

    cfg = _cfg(num_candidates=6)
    mesh = trimesh.load(cup / "object.glb", force="mesh")
    info = json.loads((cup / "object.json").read_text())
    physics = json.loads((cup / "physics.json").read_text())
    return C.build_problem(mesh, info, cup / "collision.xml", physics, cfg.hand, cfg.candidates), mesh, cfg


def test_force_closure_zero_when_balanced_positive_otherwise():
    import torch

    from stages.grasp_energy import force_closure_energy

    # four contacts on a square around the z axis, normals pointing to the centre: forces and
    # torques balance
    x = torch.tensor([[[0.03, 0, 0], [-0.03, 0, 0], [0, 0.03, 0], [0, -0.03, 0]]], dtype=torch.float64)
    n = -x / x.norm(dim=-1, keepdim=True)
    assert force_closure_energy(x, n, 1.0).item() == pytest.approx(0.0, abs=1e-12)
    # opposite normals but offset along y: net force zero, net torque not
    x2 = torch.tensor([[[0.03, 0.01, 0], [-0.03, -0.01, 0]]], dtype=torch.float64)
    n2 = torch.tensor([[[-1.0, 0, 0], [1.0, 0, 0]]], dtype=torch.float64)
    assert force_closure_energy(x2, n2, 1.0).item() > 1e-5
    # all normals the same way: net force
    n3 = torch.tensor([[[-1.0, 0, 0]] * 4], dtype=torch.float64)
    assert force_closure_energy(x, n3, 1.0).item() == pytest.approx(16.0)
    # ... which no admissible force magnitudes can balance either
    assert force_closure_energy(x, n3, 1.0, (0.5, 2.0)).item() == pytest.approx(16.0)


def test_force_closure_with_solved_forces_balances_a_thumb_against_three_fingers():
    """Unit forces cannot balance one thumb against three fingers side by side (net 2 units); the
    solved shares press the thumb three times harder, within the bounds and with mean 1."""
    import torch

    from stages.grasp_energy import contact_force_shares, force_closure_energy

    x = torch.tensor([[[0.03, 0, 0], [-0.03, -0.015, 0], [-0.03, 0, 0], [-0.03, 0.015, 0]]], dtype=torch.float64)
    n = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0]]], dtype=torch.float64)
    assert force_closure_energy(x, n, 0.03).item() == pytest.approx(4.0)
    assert force_closure_energy(x, n, 0.03, (0.25, 2.5)).item() == pytest.approx(0.0, abs=1e-9)
    shares = contact_force_shares(x, n, 0.03, 0.25, 2.5)[0].numpy()
    assert shares == pytest.approx([2.0, 2 / 3, 2 / 3, 2 / 3], abs=1e-6)
    # the bound binds: a thumb allowed at most 1.5x the mean leaves a net force of 4 - 2 * 1.5 ... 
    bound = force_closure_energy(x, n, 0.03, (0.25, 1.5)).item()
    tight = contact_force_shares(x, n, 0.03, 0.25, 1.5)[0].numpy()
    assert tight[0] == pytest.approx(1.5, abs=1e-6) and tight.sum() == pytest.approx(4.0)
    assert bound == pytest.approx((tight[1:].sum() - tight[0]) ** 2, rel=1e-6) and bound > 0.1
    # the gradient flows through the geometry (the shares are held fixed by Danskin's theorem)
    x.requires_grad_(True)
    torque_off = torch.tensor([[[0.0, 0.01, 0]] + [[0.0, 0.0, 0.0]] * 3], dtype=torch.float64)
    e = force_closure_energy(x + torque_off, n, 0.03, (0.25, 2.5))
    (grad,) = torch.autograd.grad(e.sum(), x)
    assert e.item() > 0 and grad.abs().max() > 0


def test_smoothed_normals_turn_with_the_contact_point(problem):
    """The smoothed normal field has a gradient along the surface (the nearest sample's normal is
    piecewise constant: zero gradient), still faces the query point and stays unit."""
    import torch

    from stages import grasp_energy as ge

    prob, _, _ = problem
    r = cup_profile()(0.05)
    x = torch.tensor([[[r + 0.002, 0.0, 0.05]]], requires_grad=True)
    _, _, n_plain = ge.nearest_surface(prob.cloud, x)
    _, _, n_smooth = ge.nearest_surface(prob.cloud, x, smoothing_m=0.003)
    assert n_plain.requires_grad is False or torch.autograd.grad(n_plain[0, 0, 1], x, allow_unused=True)[0] is None
    (grad,) = torch.autograd.grad(n_smooth[0, 0, 1], x)
    assert grad[0, 0, 1] > 1.0                      # n_y grows as the point moves round to +y (~1/r)
    assert n_smooth[0, 0, 0] > 0.95 and n_smooth.norm().item() == pytest.approx(1.0, abs=1e-5)


def test_penetration_positive_for_a_finger_inside_the_wall_zero_outside(problem):
    import torch

    from stages import candidates as C
    from stages import grasp_energy as ge
    from stages import shadow_hand as sh

    prob, _, _ = problem
    rot = torch.tensor([[[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]])  # hand pointing down
    theta = torch.zeros(1, 24)
    frames = prob.kin.forward(torch.zeros(1, 3), rot, theta)
    tip = prob.kin.tip_positions(frames)[0, sh.FINGERS.index("mf")]
    wall_x = -cup_profile()(0.06)
    energies = []
    for tip_x in (wall_x, wall_x - 0.15):  # middle fingertip in the wall; the whole hand outside
        t = torch.tensor([[tip_x, 0.0, 0.06]]) - tip
        frames = prob.kin.forward(t, rot, theta)
        e, deepest = ge.penetration_energy(prob.cloud, prob.kin.geoms, frames, prob.pen_bound_m)
        energies.append((e.item(), deepest.item()))
    assert energies[0][0] > 0 and energies[0][1] > 0.003
    assert energies[1] == (0.0, 0.0)


@pytest.mark.parametrize("kind, size", [(0, [0.01, 0.02, 0.0]), (1, [0.01, 0.02, 0.03])])
def test_penetration_energy_reaches_as_far_as_the_bounding_sphere_plus_the_slack(kind, size):
    """A point 4.5 mm off a capsule's end (a box's corner), clearance 5 mm: it costs 0.5 mm when
    the pre-filter's slack reaches it (bound 6 mm), nothing when it does not (bound 4 mm, the
    default): at ends and corners a clearance beyond bound_m is not enforced (conf pen_bound_m)."""
    import torch

    from stages import grasp_energy as ge
    from stages.shadow_hand import HandGeoms

    size = torch.tensor([size])
    tip = torch.tensor([0.0, 0.0, 0.03]) if kind == 0 else size[0].clone()
    direction = torch.tensor([0.0, 0.0, 1.0]) if kind == 0 else size[0] / size[0].norm()
    point = tip + 0.0045 * direction
    cloud = ge.ObjectCloud(points=point[None], normals=direction[None], pen_points=point[None])
    geoms = HandGeoms(body=torch.tensor([0]), pos=torch.zeros(1, 3), rot=torch.eye(3)[None],
                      kind=torch.tensor([kind]), size=size, names=["g"])
    frames = (torch.eye(3)[None, None], torch.zeros(1, 1, 3))
    reached, _ = ge.penetration_energy(cloud, geoms, frames, 0.006, torch.tensor([0.005]))
    missed, _ = ge.penetration_energy(cloud, geoms, frames, 0.004, torch.tensor([0.005]))
    assert reached.item() == pytest.approx(0.0005, abs=1e-6) and missed.item() == 0.0


def test_contact_distance_and_normal_face_the_finger_on_a_thin_wall(problem):
    """Unsigned distance to the collision model with the normal turned to the query side: right
    on both sides of the wall MuJoCo collides (outer face = the real surface, inner face grown
    collision_wall_m inward), not the 0.4 mm mesh wall."""
    import torch

    from stages import grasp_energy as ge

    prob, _, _ = problem
    r = cup_profile()(0.05)
    inner = r - CUP["collision_wall_m"]
    x = torch.tensor([[[r + 0.005, 0.0, 0.05], [inner - 0.005, 0.0, 0.05]]])
    d, _, n = ge.nearest_surface(prob.cloud, x)
    assert torch.allclose(d, torch.tensor([[0.005, 0.005]]), atol=1.5e-3)
    assert n[0, 0, 0] > 0.9 and n[0, 1, 0] < -0.9  # outside: +x; inside the cup: -x


def test_collision_cloud_samples_only_the_outer_surface_of_the_geoms(problem):
    """Every sample lies on the surface of the union of the object's collision geoms: on one geom's
    face and inside none (ring overlaps and stacked band faces are dropped), with the wall's
    inner face at the grown thickness."""
    import mujoco

    from stages import grasp_energy as ge
    from stages import shadow_hand as sh

    prob, _, _ = problem
    model = prob.model_hold
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(sh.OBJECT_BODY).id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    pts = prob.cloud.points.numpy().astype(np.float64)
    sd = np.stack([ge._geom_sdf(model, data, g, data.xpos[body], data.xmat[body].reshape(3, 3), pts)
                   for g in geoms], axis=1)
    assert (sd.min(axis=1) > -1e-5).all() and (np.abs(sd).min(axis=1) < 1e-5).all()
    radius = np.linalg.norm(pts[:, :2], axis=1)
    band = (np.abs(pts[:, 2] - 0.05) < 0.005)
    outer, inner = cup_profile()(pts[:, 2]), cup_profile()(pts[:, 2]) - CUP["collision_wall_m"]
    on_outer = np.abs(radius - outer) < 1.5e-3
    on_inner = np.abs(radius - inner) < 1.5e-3
    assert (on_outer | on_inner)[band].all() and on_outer[band].any() and on_inner[band].any()


def test_collision_cloud_samples_a_capsule_bead_on_its_surface_normals_outward():
    """Two overlapping capsules (a bead ring's joint): samples on the union's surface, caps
    included, none inside the other capsule, each normal the direction from the axis."""
    import mujoco

    from stages import grasp_energy as ge

    xml = """<mujoco><worldbody><body name="object" pos="0 0 0.05"><freejoint/>
      <geom type="capsule" size="0.0015 0.004" pos="0 0 0" quat="0.7071068 0 0.7071068 0"/>
      <geom type="capsule" size="0.0015 0.004" pos="0.007 0.002 0" quat="0.6532815 0.2705981 0.6532815 -0.2705981"/>
      </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    cloud = ge.collision_cloud(model, "object", 400, 50, 0, 1e-4)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body("object").id
    pts = cloud.points.numpy().astype(np.float64)
    normals = cloud.normals.numpy().astype(np.float64)
    sd = np.stack([ge._geom_sdf(model, data, g, data.xpos[body], data.xmat[body].reshape(3, 3), pts)
                   for g in range(2)], axis=1)
    assert (sd.min(axis=1) > -1e-6).all() and (np.abs(sd).min(axis=1) < 1e-6).all()
    # the first capsule's axis is x in the body frame: its points' normals point away from it
    first = np.abs(sd[:, 0]) < 1e-6
    axis_point = np.stack([np.clip(pts[first, 0], -0.004, 0.004), 0 * pts[first, 0], 0 * pts[first, 0]], axis=1)
    expected = (pts[first] - axis_point) / 0.0015
    np.testing.assert_allclose(normals[first], expected, atol=1e-4)
    assert (np.abs(pts[first, 0]) > 0.004).any()                        # the caps are sampled


def test_collision_cloud_spreads_a_capsule_by_area_side_and_caps():
    """One capsule (radius 1.5 mm, half-length 4 mm): the share of samples on its round caps is
    their share of its area, 4 pi r^2 / (4 pi r^2 + 2 pi r 2h)."""
    import mujoco

    from stages import grasp_energy as ge

    r, h = 0.0015, 0.004
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><worldbody><body name="object"><freejoint/><geom type="capsule" size="{r} {h}"/>'
        '</body></worldbody></mujoco>')
    pts = ge.collision_cloud(model, "object", 4000, 10, 0, 1e-4).points.numpy()
    on_caps = (np.abs(pts[:, 2]) > h).mean()
    assert on_caps == pytest.approx(4 * np.pi * r * r / (4 * np.pi * r * r + 4 * np.pi * r * h), abs=0.03)


def test_collision_cloud_samples_capsules_denser_by_capsule_density():
    """A box (2 x 2 x 1 cm) and a capsule beside it: at capsule_density 1 each has samples in
    proportion to its area, n_points in all; at 8 the box keeps its count and the capsule has 8x
    its own, n_points grown by the capsule's extra."""
    import mujoco

    from stages import grasp_energy as ge

    r, h = 0.0015, 0.004
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body name="object"><freejoint/><geom type="box" size="0.01 0.01 0.005"/>'
        f'<geom type="capsule" size="{r} {h}" pos="0.03 0 0"/></body></worldbody></mujoco>')
    box_area = 8 * (0.01 * 0.01 + 0.01 * 0.005 + 0.01 * 0.005)
    capsule_area = 4 * np.pi * r * r + 4 * np.pi * r * h
    counts = {}
    for density in (1.0, 8.0):
        pts = ge.collision_cloud(model, "object", 3000, 10, 0, 1e-4, capsule_density=density).points.numpy()
        on_capsule = int((pts[:, 0] > 0.02).sum())
        counts[density] = (len(pts) - on_capsule, on_capsule)
    share = capsule_area / (box_area + capsule_area)
    assert sum(counts[1.0]) == 3000
    assert counts[1.0][1] == pytest.approx(3000 * share, rel=0.15)
    assert counts[8.0][0] == pytest.approx(counts[1.0][0], rel=0.05)
    assert counts[8.0][1] == pytest.approx(8 * counts[1.0][1], rel=0.15)


@pytest.mark.parametrize("override, message", [
    ({"object.capsule_density": 0}, "candidates.object.capsule_density=0: expected a positive number"),
    ({"num_candidates": 0}, "candidates.num_candidates=0: expected an integer >= 1"),
    ({"object.normal_neighbours": 0}, "candidates.object.normal_neighbours=0: expected an integer >= 1"),
    ({"object.oversample": 0.5}, "candidates.object.oversample=0.5: expected a number >= 1"),
    ({"torch_threads": 0}, "candidates.torch_threads=0: expected an integer >= 1"),
    ({"validation.threads": -1}, "candidates.validation.threads=-1: expected an integer >= 1"),
    ({"optimiser.stepsize_period": 0}, "candidates.optimiser.stepsize_period=0: expected an integer >= 1"),
    ({"init.claw_iterations": 0}, "candidates.init.claw_iterations=0: expected an integer >= 1"),
    ({"report.best_count": 0}, "candidates.report.best_count=0: expected an integer >= 1"),
    ({"device": "tpu"}, "candidates.device=tpu: expected one of cpu, cuda"),
    ({"contacts.slots": "[]"}, "candidates.contacts.slots=[]: expected a non-empty list"),
    ({"contacts.slots": "[[th],[xx]]"}, "candidates.contacts.slots=[['th'], ['xx']]: expected"),
    ({"energy.fc_force_share": "[0.5]"}, "candidates.energy.fc_force_share=[0.5]: expected [lower, upper] or null"),
    ({"init.theta_mu_rad": "[0.0,0.0]"}, "candidates.init.theta_mu_rad: expected 24 joint angles"),
    ({"validation.disturbance_directions": "[[0,0,0]]"}, "candidates.validation.disturbance_directions: [0, 0, 0]: expected non-zero"),
])
def test_settings_no_run_could_work_with_are_refused_in_one_line_before_anything_is_built(override, message):
    from stages import candidates as C
    from stages.errors import UserError

    C.check_config(_cfg().candidates)
    with pytest.raises(UserError) as err:
        C.check_config(_cfg(**override).candidates)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_optimisation_lowers_the_energy_and_respects_limits_and_coupling(problem):
    from stages import candidates as C

    prob, mesh, cfg = problem
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    before = C.finish(prob, init["pose"], init["index"])
    cfg2 = cfg.copy()
    cfg2.candidates.optimiser.iterations = 60
    after = C.optimise(prob, init, cfg2.candidates)
    assert np.median(after["energy"]) < np.median(before["energy"])
    lower, upper = prob.lower.numpy(), prob.upper.numpy()
    assert (after["theta_rad"] >= lower - 1e-6).all() and (after["theta_rad"] <= upper + 1e-6).all()
    j0, j1 = prob.j0.numpy(), prob.j1.numpy()
    assert np.allclose(after["theta_rad"][:, j0],
                       np.maximum(0.0, prob.ratio * after["theta_rad"][:, j1] - prob.slack_rad), atol=1e-6)
    slots = len(cfg.candidates.contacts.slots)
    assert after["tip_pos_m"].shape == (6, 5, 3) and after["contact_pos_m"].shape == (6, slots, 3)
    assert after["contact_force_share"].shape == (6, slots)
    assert np.allclose(after["contact_force_share"].sum(axis=1), slots, atol=1e-4)
    # reproducible: same seed, same grasps
    again = C.optimise(prob, C.initial_grasps(prob, mesh, cfg.candidates), cfg2.candidates)
    assert np.array_equal(after["t_m"], again["t_m"])


def test_validation_is_not_lenient_and_replay_agrees_with_rollout(problem, cup):
    """Unoptimised start grasps pass < 20 %; a candidate re-run with plain mj_step (and the same
    closed grip loop) in a freshly compiled model reproduces the rollout's verdict and worst
    displacement."""
    from stages import candidates as C

    prob, mesh, cfg = problem
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    grasps = C.finish(prob, init["pose"], init["index"])
    outcome = C.validate(prob, grasps, cfg.candidates.validation)
    assert outcome["passed"].mean() < 0.2
    assert all(r for r, p in zip(outcome["fail_reason"], outcome["passed"]) if not p)

    from stages import shadow_hand as sh

    # the steadiest grasp that was simulated (a start penetration fails a grasp before it runs)
    simulated = outcome["penetration_m"] < cfg.candidates.validation.max_penetration_m
    assert simulated.any()
    i = int(np.flatnonzero(simulated)[np.argmin(outcome["max_displacement_m"][simulated])])
    physics = json.loads((cup / "physics.json").read_text())
    fresh = C.validation_model(cup / "collision.xml", physics, cfg.hand, cfg.candidates.validation)
    result = C.replay(prob, {k: v[i] for k, v in grasps.items()}, cfg.candidates.validation, model=fresh)
    assert result["passed"] == bool(outcome["passed"][i])
    # rollout restarts the solver's warm start at every control period of the grip loop, mj_step
    # does not: an object that was lost (and floats off without gravity) diverges chaotically, so
    # only the phase it was lost in has to match
    assert result["reason"].split(" (")[0] == str(outcome["fail_reason"][i]).split(" (")[0]
    if result["passed"]:
        assert result["max_displacement_m"] == pytest.approx(outcome["max_displacement_m"][i], abs=2e-3)


def test_speculative_contacts_are_off_by_default_and_change_no_verdict(problem, cup):
    """conf turns MuJoCo's speculative contacts off in the validation scene (they cost 70-80% of
    the validation, README candidates notes): the same starts, validated with them on, pass and
    fail in the same phases."""
    import dataclasses

    import mujoco

    from stages import candidates as C

    prob, mesh, cfg = problem
    speculative = mujoco.mjtEnableBit.mjENBL_SPECULATIVE
    assert not prob.model_hold.opt.enableflags & speculative
    on_cfg = OmegaConf.merge(cfg.candidates.validation, {"sim": {"speculative": True}})
    physics = json.loads((cup / "physics.json").read_text())
    model_on = C.validation_model(cup / "collision.xml", physics, cfg.hand, on_cfg)
    assert model_on.opt.enableflags & speculative
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    grasps = C.finish(prob, init["pose"], init["index"])
    off = C.validate(prob, grasps, cfg.candidates.validation)
    on = C.validate(dataclasses.replace(prob, model_hold=model_on), grasps, on_cfg)
    assert (off["penetration_m"] < cfg.candidates.validation.max_penetration_m).any()   # some were simulated
    assert (off["passed"] == on["passed"]).all()
    phase = lambda reasons: [str(r).split(" (")[0] for r in reasons]
    assert phase(off["fail_reason"]) == phase(on["fail_reason"])
    assert np.allclose(off["penetration_m"], on["penetration_m"])


def test_a_validation_where_every_start_is_too_deep_still_gives_every_array(problem):
    """No grasp simulated past the held squeeze: each fails on its start penetration, and the
    squeeze targets are still an array (candidates.npz holds no object arrays)."""
    from stages import candidates as C

    prob, mesh, cfg = problem
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    grasps = C.finish(prob, init["pose"], init["index"])
    strict = OmegaConf.merge(cfg.candidates.validation, {"max_penetration_m": -1.0})
    outcome = C.validate(prob, grasps, strict)
    assert not outcome["passed"].any()
    theta = np.asarray(outcome["squeeze_theta_rad"])
    assert theta.dtype == np.float64 and theta.shape == (len(outcome["passed"]), 24)


def test_zone_is_the_majority_of_contacts_ties_to_the_lowest():
    from stages.candidates import grasp_zone

    zones = {"base": [0.0, 0.01], "wall": [0.01, 0.08], "rim": [0.08, 0.09]}
    c = lambda *z: np.array([[0.0, 0.0, v] for v in z])
    assert grasp_zone(c(0.085, 0.086, 0.087, 0.02), zones) == "rim"
    assert grasp_zone(c(0.085, 0.086, 0.05, 0.02), zones) == "wall"  # 2 rim, 2 wall: lowest is wall
    # contacts above every band are named by the nearest band, as select names them
    assert grasp_zone(c(0.095, 0.094, 0.05), zones) == "rim"
    assert grasp_zone(c(0.085), {}) == ""
    assert grasp_zone(np.zeros((0, 3)), zones) == ""


def test_npz_bytes_are_deterministic(tmp_path):
    from stages.artifact_io import save_npz_deterministic

    arrays = {"a": np.arange(5.0), "b": np.array(["x", "yy"])}
    save_npz_deterministic(tmp_path / "1.npz", **arrays)
    save_npz_deterministic(tmp_path / "2.npz", **arrays)
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    loaded = np.load(tmp_path / "1.npz")
    assert np.array_equal(loaded["a"], arrays["a"]) and list(loaded["b"]) == ["x", "yy"]


def test_grip_loop_closes_guarded_then_regulates_the_force(problem):
    from stages import candidates as C

    _, _, cfg = problem
    vcfg = cfg.candidates.validation.copy()
    assert vcfg.press_rate_m_s > 0  # the loop is on by default
    plan = {"active": np.array([[True, True, True, False, True]]),
            "finger_force_n": np.array([[1.0, 0.5, 0.5, 0.0, 0.5]])}
    step = vcfg.press_rate_m_s * vcfg.control_period_s
    gain = vcfg.press_gain_m_per_n
    press = np.full((1, 5), 0.01)
    # the little finger has not touched: the others hold, it moves on; the inactive ring stays
    closing = C.grip_update(press, np.array([[0.3, 0.6, 10.0, 0.0, 0.0]]), plan, vcfg)
    assert np.allclose(closing[0], [0.01, 0.01, 0.01, 0.01, 0.01 + step])
    # all touched: each finger moves by gain x (its own target - its force), at most one step
    forces = np.array([[0.9, 0.6, 10.0, 0.0, 0.4]])
    holding = C.grip_update(press, forces, plan, vcfg)
    expected = 0.01 + np.clip(gain * (plan["finger_force_n"][0] - forces[0]), -step, step)
    expected[3] = 0.01
    assert np.allclose(holding[0], expected)
    assert holding[0, 0] > 0.01 and holding[0, 1] < 0.01 and holding[0, 2] == pytest.approx(0.01 - step)
    # depths stay within +-max_press_m of the plan
    deep = C.grip_update(np.full((1, 5), vcfg.max_press_m), np.zeros((1, 5)), plan, vcfg)
    assert deep.max() == pytest.approx(vcfg.max_press_m)
    shallow = C.grip_update(np.full((1, 5), -vcfg.max_press_m), np.full((1, 5), 50.0), plan, vcfg)
    assert shallow.min() == pytest.approx(-vcfg.max_press_m)


def test_squeeze_plan_reaches_the_surface_and_presses_along_the_inward_normal(problem):
    """The reach moves the chosen contact points toward their surface targets; each finger's press
    direction moves its own contact points into the object (along -n) and leaves other fingers'."""
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    prob, mesh, cfg = problem
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    grasps = C.finish(prob, init["pose"], init["index"])
    plan = C.squeeze_plan(prob, grasps, cfg.candidates.validation)
    assert plan["force_n"] >= cfg.candidates.validation.min_force_n
    # each finger's planned force is its contacts' shares x the mean force (sum = S x mean)
    slots = grasps["contact_pos_m"].shape[1]
    assert np.allclose(plan["finger_force_n"].sum(axis=1), slots * plan["force_n"], rtol=1e-5)
    assert (plan["finger_force_n"][~plan["active"]] == 0).all()
    t = torch.as_tensor(grasps["t_m"], dtype=torch.float32)
    rot = sh.rotation_from_r6d(torch.as_tensor(grasps["r6d"], dtype=torch.float32))
    index = C._contact_indices(prob, t, rot, torch.as_tensor(grasps["theta_rad"], dtype=torch.float32), grasps)

    def points(theta):
        frames = prob.kin.forward(t, rot, torch.as_tensor(theta, dtype=torch.float32))
        return C.contact_points(prob, frames, index).numpy().astype(np.float64)

    base = points(plan["reach"])
    finger = prob.kin.contacts["finger"][index].numpy()
    inward = -grasps["contact_normal"]
    for f in range(5):
        mine = finger == f
        if not mine.any():
            continue
        moved = points(plan["reach"] + 0.002 * plan["press"][:, f]) - base       # 2 mm press
        along = (moved * inward).sum(-1)
        assert (along[mine] > 0).all() and np.median(along[mine]) > 5e-4  # damped: under 2 mm
        assert np.abs(moved[~mine]).max() < 1e-6


def _template_starts(problem, kind: str, **overrides):
    """Start grasps of one template family, unjittered: (rot (K,3,3) object <- root, frames of the
    hand's forward kinematics); asserts every start is of that family."""
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    problem, mesh, _ = problem
    cfg = _cfg(**{"init.top_fraction": 1.0, "init.theta_sigma_rad": 0.0, "init.wrist_sigma_rad": 0.0,
                  **overrides})
    init = C.initial_grasps(problem, mesh, cfg.candidates)
    assert (init["kind"] == kind).all()
    pose = init["pose"]
    with torch.no_grad():
        rot = sh.rotation_from_r6d(pose[:, 3:9])
        frames = problem.kin.forward(pose[:, :3], rot, C.coupled(problem, pose[:, 9:]))
    return rot, frames


def test_rim_pinch_template_straddles_the_rim_thumb_inside_fingers_outside(problem):
    _, frames = _template_starts(problem, "rim_pinch", **{"init.pinch_fraction": 1.0,
                                                          "init.top_section_fraction": 0.0, "num_candidates": 8})
    prob, mesh, _ = problem
    tips = prob.kin.tip_positions(frames).cpu().numpy()                           # (K,5,3)
    radius = np.hypot(tips[..., 0], tips[..., 1])
    rim_r = np.hypot(*mesh.convex_hull.vertices[:, :2].T).max()
    thumb, fingers = radius[:, 0], radius[:, 1:3].mean(axis=1)                  # th; ff, mf
    assert (thumb < rim_r).all() and (fingers > rim_r).all()
    assert (np.abs(tips[:, 0, 2] - mesh.bounds[1, 2]) < 0.03).all()


def test_top_section_template_pinches_across_the_rim_pads_at_its_height_palm_down(problem):
    """Palm down over the cup, the thumb pad's centre and the first/middle finger pads' centre on
    opposite sides of the axis, outside the rim, at the template's depth under the top."""
    from stages import shadow_hand as sh

    rot, frames = _template_starts(problem, "top_section", **{"init.top_section_fraction": 1.0,
                                                             "init.claw_fraction": 0.0,
                                                             "init.jitter_tilt_deg": 0.0, "num_candidates": 6})
    prob, mesh, _ = problem
    c = prob.kin.contacts
    points = prob.kin.points_in_world(frames, c["body"], c["local"]).cpu().numpy()     # (K,P,3)
    finger = c["finger"].cpu().numpy()
    pad = lambda name: points[:, finger == sh.FINGERS.index(name)].mean(axis=1)            # (K,3)
    thumb, fingers = pad("th"), (pad("ff") + pad("mf")) / 2
    rim_r = np.hypot(*mesh.convex_hull.vertices[:, :2].T).max()
    assert (np.hypot(thumb[:, 0], thumb[:, 1]) > rim_r).all() and (np.hypot(fingers[:, 0], fingers[:, 1]) > rim_r).all()
    assert (np.einsum("ki,ki->k", thumb[:, :2], fingers[:, :2]) < 0).all()            # across the axis
    depth = mesh.convex_hull.bounds[1, 2] - (thumb[:, 2] + fingers[:, 2]) / 2
    lo, hi = _cfg().candidates.init.top_section_depth_m
    assert ((depth > lo - 1e-6) & (depth < hi + 1e-6)).all()
    palm_normal = -rot[:, :, 1].cpu().numpy()                                       # root -y, object frame
    assert (palm_normal[:, 2] < -0.8).all()                                         # facing down


def test_claw_azimuths_keep_the_fingers_order_and_put_the_thumb_opposite():
    from stages import candidates as C

    thumb = 0
    finger = np.array([[0, 1, 2, 3], [0, 1, 2, 3]])
    # row 0: ff, mf, rf run clockwise (azimuth falling); row 1: counter-clockwise, round +-pi
    azimuth = np.array([[3.0, 0.1, 0.0, -0.1], [0.2, 3.0, -3.1, -2.9]])
    target = C.claw_target_azimuths(azimuth, finger, thumb, np.array([0.3, 0.5]))
    wrap = lambda a: np.angle(np.exp(1j * a))
    np.testing.assert_allclose(wrap(target[0] - [np.pi, 0.3, 0.0, -0.3]), 0.0, atol=1e-9)
    centre = np.angle(np.exp(1j * np.array([3.0, -3.1, -2.9])).mean())
    np.testing.assert_allclose(wrap(target[1] - centre - [np.pi, -0.5, 0.0, 0.5]), 0.0, atol=1e-9)
    # the little finger in the last slot, the thumb in the second: the same even spacing
    lf = C.claw_target_azimuths(np.array([[0.1, 3.0, 0.0, -0.1]]), np.array([[1, 0, 2, 4]]), thumb,
                                np.array([0.3]))
    np.testing.assert_allclose(wrap(lf[0] - [0.3, np.pi, 0.0, -0.3]), 0.0, atol=1e-9)


def test_rim_claw_starts_put_each_finger_on_the_rim_outline_round_the_circle(problem):
    """The claw's IK, run to convergence, puts every slot's contact point on the hull's outline at
    the claw's height, claw_gap_m outside, the thumb across the axis from the fingers, the fingers
    spread round it. (The descent after it, on E_pen and the rest, is left out: on this bead-less
    test cup it lifts the pads off the sharp top edge.)"""
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    import dataclasses

    prob, mesh, _ = problem
    prob = dataclasses.replace(prob, bead_z_m=None)   # no fitted bead: the pads claw_depth_m under the top
    cfg = _cfg(**{"init.top_fraction": 1.0, "init.pinch_fraction": 0.0, "init.top_section_fraction": 1.0,
                  "init.claw_fraction": 1.0, "init.theta_sigma_rad": 0.0, "init.wrist_sigma_rad": 0.0,
                  "init.claw_descent_iterations": 0, "init.claw_iterations": 40, "num_candidates": 4})
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    assert (init["kind"] == "rim_claw").all()
    pose = init["pose"]
    with torch.no_grad():
        frames = prob.kin.forward(pose[:, :3], sh.rotation_from_r6d(pose[:, 3:9]), C.coupled(prob, pose[:, 9:]))
        x = C.contact_points(prob, frames, init["index"]).cpu().numpy()               # (K,S,3)
    hull = mesh.convex_hull
    depth_lo, depth_hi = cfg.candidates.init.claw_depth_m
    top = hull.bounds[1, 2]
    assert ((x[..., 2] > top - depth_hi - 5e-4) & (x[..., 2] < top - depth_lo + 5e-4)).all()
    radius = np.hypot(x[..., 0], x[..., 1])
    rim_r = np.hypot(*hull.vertices[:, :2].T).max()
    assert (np.abs(radius - rim_r - cfg.candidates.init.claw_gap_m) < 5e-4).all()
    azimuth = np.arctan2(x[..., 1], x[..., 0])
    fingers = np.angle(np.exp(1j * azimuth[:, 1:]).mean(axis=1))
    assert (np.abs(np.angle(np.exp(1j * (azimuth[:, 0] - fingers)))) > 2.5).all()    # thumb across
    spread = np.abs(np.angle(np.exp(1j * (azimuth[:, 1] - azimuth[:, 3]))))        # ff to rf/lf
    np.testing.assert_allclose(spread, 2 * cfg.candidates.init.claw_spacing_m / radius[:, 1:].mean(axis=1),
                               rtol=0.1)
    # with a bead the asset fitted (physics.json rim_bead), the pads go to its equator instead
    bead_z = top - 0.004
    on_bead = C.initial_grasps(dataclasses.replace(prob, bead_z_m=bead_z), mesh, cfg.candidates)
    pose = on_bead["pose"]
    with torch.no_grad():
        frames = prob.kin.forward(pose[:, :3], sh.rotation_from_r6d(pose[:, 3:9]), C.coupled(prob, pose[:, 9:]))
        z = C.contact_points(prob, frames, on_bead["index"]).cpu().numpy()[..., 2]
    lo, hi = cfg.candidates.init.claw_bead_offset_m
    assert ((z > bead_z + lo - 5e-4) & (z < bead_z + hi + 5e-4)).all()


def test_rim_claw_descent_lowers_the_penetration_and_keeps_the_pads_near_the_rim(problem):
    """The descent after the claw's IK trades E_pen against the pads' distance to their targets:
    the penetration term does not rise, and no pad is carried more than a centimetre away."""
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    prob, mesh, _ = problem
    base = {"init.top_fraction": 1.0, "init.pinch_fraction": 0.0, "init.top_section_fraction": 1.0,
            "init.claw_fraction": 1.0, "init.theta_sigma_rad": 0.0, "init.wrist_sigma_rad": 0.0,
            "num_candidates": 4}

    def placed(descent: int):
        cfg = _cfg(**base, **{"init.claw_descent_iterations": descent})
        init = C.initial_grasps(prob, mesh, cfg.candidates)
        pose = init["pose"]
        with torch.no_grad():
            _, terms, extra = C.energy(prob, pose, init["index"])
        return terms["pen"].numpy(), extra["x"].numpy()

    pen0, x0 = placed(0)
    pen1, x1 = placed(150)
    assert (pen1 <= pen0 + 1e-9).all() and (pen1 < pen0).any()
    # on this bead-less test cup the pads rise off the sharp top edge, up to ~9 mm
    assert np.linalg.norm(x1 - x0, axis=-1).max() < 0.01


def test_contact_axes_are_the_contact_links_capsule_axes_in_mujoco(problem):
    """contact_axes: each chosen candidate's capsule axis, proximal to distal, as MuJoCo poses it."""
    import mujoco
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    prob, _, cfg = problem
    rng = np.random.default_rng(3)
    lower, upper = prob.lower.numpy(), prob.upper.numpy()
    theta = C.coupled(prob, torch.as_tensor(rng.uniform(lower, upper)[None], dtype=torch.float32))
    rot = torch.as_tensor(sh.rotation_from_r6d(rng.normal(size=6))[None], dtype=torch.float32)
    t = torch.tensor([[0.01, -0.02, 0.15]])
    index = torch.stack([s[:1] for s in prob.slots], dim=1)                     # (1,S)
    axes = C.contact_axes(prob, prob.kin.forward(t, rot, theta), index)[0].numpy()
    model = prob.model_hold
    data = mujoco.MjData(model)
    sh.set_grasp(model, data, t[0].numpy(), sh.r6d_from_rotation(rot)[0].numpy(), theta[0].numpy(), forward=False)
    for slot, axis in zip(index[0].tolist(), axes):
        finger = sh.FINGERS[int(prob.kin.contacts["finger"][slot])]
        geom = model.geom(str(cfg.hand.contacts.links[finger][0])).id
        np.testing.assert_allclose(axis, data.geom_xmat[geom].reshape(3, 3)[:, 2], atol=1e-5)
    tip = data.site_xpos[model.site(sh.TIP_SITES[sh.FINGERS[0]]).id]
    thumb_geom = model.geom(str(cfg.hand.contacts.links["th"][0])).id
    assert (tip - data.geom_xpos[thumb_geom]) @ axes[0] > 0                   # it points to the tip


def test_claw_upright_weight_stands_the_contact_links_up_beside_the_rim(problem):
    """The claw descent's upright term (init.claw_upright_weight, on the init.claw_upright_fraction
    share of the claws) turns the contact links towards vertical in their radial planes, the side
    of each link then facing the rim."""
    import dataclasses

    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    prob, mesh, _ = problem
    prob = dataclasses.replace(prob, bead_z_m=None)

    def mean_lean(fraction: float) -> float:
        cfg = _cfg(**{"init.top_fraction": 1.0, "init.pinch_fraction": 0.0, "init.top_section_fraction": 1.0,
                      "init.claw_fraction": 1.0, "init.theta_sigma_rad": 0.0, "init.wrist_sigma_rad": 0.0,
                      "init.claw_upright_weight": 1000.0, "init.claw_upright_fraction": fraction,
                      "num_candidates": 4})
        init = C.initial_grasps(prob, mesh, cfg.candidates)
        pose = init["pose"]
        with torch.no_grad():
            frames = prob.kin.forward(pose[:, :3], sh.rotation_from_r6d(pose[:, 3:9]), C.coupled(prob, pose[:, 9:]))
            x = C.contact_points(prob, frames, init["index"])
            return float(C.claw_lean(prob, frames, init["index"], x).abs().mean())

    free, upright = mean_lean(0.0), mean_lean(1.0)
    assert upright < 0.5 * free and upright < np.sin(np.radians(10.0))


def _goblet_like_mesh():
    """A foot, a 1 cm stem and a bowl, from trimesh primitives (m)."""
    import trimesh

    foot = trimesh.creation.cylinder(radius=0.035, height=0.006)
    foot.apply_translation([0, 0, 0.003])
    stem = trimesh.creation.cylinder(radius=0.005, height=0.06)
    stem.apply_translation([0, 0, 0.036])
    bowl = trimesh.creation.cylinder(radius=0.04, height=0.08)
    bowl.apply_translation([0, 0, 0.106])
    return trimesh.util.concatenate([foot, stem, bowl])


def test_thin_sections_come_from_the_radius_profile(problem):
    from stages import candidates as C

    problem, mesh, cfg = problem
    init = cfg.candidates.init
    width = C._pinch_geometry(problem, init.pinch_theta_rad)[2]
    assert len(C.thin_heights(mesh, width, init)) == 0                          # a cup has no stem
    heights = C.thin_heights(_goblet_like_mesh(), width, init)
    assert len(heights) > 0 and heights.min() > 0.006 and heights.max() < 0.066


def test_wide_section_pinch_spans_the_cup_and_the_narrow_one_only_a_stem(problem):
    from stages import candidates as C

    problem, mesh, cfg = problem
    init = cfg.candidates.init
    narrow, wide = (C._pinch_geometry(problem, shape)[2] for shape in init.section_pinch_theta_rad)
    assert narrow < 0.04 < 0.08 < wide
    cup_heights = C.thin_heights(mesh, wide, init)
    assert len(cup_heights) > 0 and len(C.thin_heights(mesh, narrow, init)) == 0
    init_k = C.initial_grasps(problem, mesh, _cfg(**{"init.top_fraction": 0.0, "init.section_fraction": 1.0,
                                                       "num_candidates": 6}).candidates)
    assert set(init_k["kind"]) == {"section_pinch"}


def test_stem_pinch_template_puts_thumb_and_fingers_on_opposite_sides_of_the_stem(problem):
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    problem, _, cfg = problem
    init = cfg.candidates.init
    heights = C.thin_heights(_goblet_like_mesh(), C._pinch_geometry(problem, init.pinch_theta_rad)[2], init)
    rot, t = C._section_pinch_poses(problem, init.pinch_theta_rad, heights, 8, np.random.default_rng(0))
    theta = torch.as_tensor(np.tile(np.asarray(init.pinch_theta_rad), (8, 1)), dtype=torch.float32)
    with torch.no_grad():
        frames = problem.kin.forward(torch.as_tensor(t, dtype=torch.float32),
                                     torch.as_tensor(rot, dtype=torch.float32), C.coupled(problem, theta))
        tips = problem.kin.tip_positions(frames).cpu().numpy()                # (K,5,3)
    thumb, fingers = tips[:, 0, :2], tips[:, 1:3, :2].mean(axis=1)
    # the stem's axis lies between the thumb and the finger pads: opposite sides, horizontally
    assert ((thumb * fingers).sum(axis=1) < 0).all()
    mid = (tips[:, 0] + tips[:, 1:3].mean(axis=1)) / 2
    assert np.allclose(mid[:, :2], 0.0, atol=1e-4) and (np.abs(mid[:, 2] - 0.036) < 0.031).all()


def test_section_wraps_centre_the_open_finger_stack_on_the_stem(problem):
    """Section wraps (the pose alone, open pre-shape without joint jitter, before the table raise)
    put the middle of the first-to-little fingertip stack at the stem band's mid height (within
    the jitter), the palm facing the axis horizontally; a cup has no thin band, so its heavy
    version gets only plain wraps (the enveloping test)."""
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    problem, _, cfg = problem
    init = cfg.candidates.init
    goblet = _goblet_like_mesh()
    band = C.thin_heights(goblet, C._pinch_geometry(problem, init.pinch_theta_rad)[2], init)
    thumb_side = np.array([0.0, np.pi, 0.0, np.pi])
    rot, t = C._section_wrap_poses(problem, goblet.convex_hull, band, thumb_side, init,
                                   np.random.default_rng(0))
    theta = torch.as_tensor(np.tile(np.asarray(init.theta_mu_rad), (4, 1)), dtype=torch.float32)
    with torch.no_grad():
        frames = problem.kin.forward(torch.as_tensor(t, dtype=torch.float32),
                                     torch.as_tensor(rot, dtype=torch.float32), C.coupled(problem, theta))
        tips = problem.kin.tip_positions(frames).cpu().numpy().astype(np.float64)    # (4,5,3)
    stack_z = (tips[:, sh.FINGERS.index("ff"), 2] + tips[:, sh.FINGERS.index("lf"), 2]) / 2
    middle = (band.min() + band.max()) / 2
    assert (np.abs(stack_z - middle) <= init.wrap_section_jitter_m + 1e-6).all()
    palm_normal = -rot[:, :, 1]
    np.testing.assert_allclose(palm_normal[:, 2], 0.0, atol=1e-9)
    assert (np.einsum("ki,ki->k", palm_normal[:, :2], -t[:, :2]) > 0).all()       # toward the axis
    # thumb up and thumb down: the stack's order flips, its middle stays on the band
    ff_above_lf = tips[:, sh.FINGERS.index("ff"), 2] > tips[:, sh.FINGERS.index("lf"), 2]
    assert ff_above_lf.tolist() == [True, False, True, False]


def test_settle_contacts_pulls_contacts_in_without_penetrating(problem):
    import torch

    from stages import candidates as C
    from stages import grasp_energy as ge
    from stages import shadow_hand as sh

    problem, mesh, cfg = problem
    cfg = _cfg(**{"init.top_fraction": 1.0, "init.pinch_fraction": 1.0, "num_candidates": 6})
    init = C.initial_grasps(problem, mesh, cfg.candidates)
    opt = cfg.candidates.optimiser

    def measure(pose, index):
        with torch.no_grad():
            frames = problem.kin.forward(pose[:, :3], sh.rotation_from_r6d(pose[:, 3:9]),
                                         C.coupled(problem, pose[:, 9:]))
            d, _, _ = ge.nearest_surface(problem.cloud, C.contact_points(problem, frames, index))
            _, deepest = ge.penetration_energy(problem.cloud, problem.kin.geoms, frames,
                                               problem.pen_bound_m, problem.clearance_m)
        return d.max(dim=1).values, deepest

    d0, deep0 = measure(init["pose"], init["index"])
    pose, index = C.settle_contacts(problem, init["pose"], init["index"], opt)
    d1, deep1 = measure(pose, index)
    assert (d1 <= d0 + 1e-6).all() and (d1 < d0).any()
    assert (deep1 <= torch.clamp(deep0, min=float(opt.settle_max_penetration_m)) + 1e-6).all()
    assert torch.equal(pose[:, 3:9], init["pose"][:, 3:9].detach())        # orientation kept


def test_clear_penetration_backs_the_fingers_out_of_what_mujoco_collides(problem):
    import mujoco
    import torch

    from stages import candidates as C
    from stages import shadow_hand as sh

    problem, mesh, _ = problem
    cfg = _cfg(**{"init.top_fraction": 1.0, "init.pinch_fraction": 1.0, "init.top_section_fraction": 0.0,
                  "num_candidates": 6})
    opt = cfg.candidates.optimiser
    init = C.initial_grasps(problem, mesh, cfg.candidates)
    settled, _ = C.settle_contacts(problem, init["pose"], init["index"], opt)
    data = mujoco.MjData(problem.model_hold)

    def depth(pose):
        out = []
        for q in pose.numpy():
            sh.set_grasp(problem.model_hold, data, q[:3], q[3:9], q[9:])
            out.append(C.hand_object_penetration(problem.model_hold, data))
        return np.array(out)

    before = depth(settled)
    cleared = C.clear_penetration(problem, settled, opt)
    after = depth(cleared)
    target = float(opt.clear_max_penetration_m)
    shallow = before < 0.003                          # what the validation could pass (2 mm), and a little more
    assert (before[shallow] > target).sum() >= 2      # the settled pinches do sit inside the cup's boxes
    assert (after[shallow] <= target + 1e-9).all()
    assert (after <= before + 1e-9).all()
    assert np.array_equal(after[before <= target], before[before <= target])
    assert torch.equal(cleared[before <= target], settled[before <= target])    # left alone
    assert torch.equal(cleared[:, :9], settled[:, :9])                          # hand pose kept
    assert torch.equal(cleared[:, 9:11], settled[:, 9:11])                      # wrist kept
    theta = cleared[:, 9:]
    assert torch.allclose(theta[:, problem.j0],
                          (problem.ratio * theta[:, problem.j1] - problem.slack_rad).clamp(min=0.0))
    assert (theta >= problem.lower - 1e-6).all() and (theta <= problem.upper + 1e-6).all()


def test_penetration_rows_are_the_contact_distances_derivatives_coupled_joints_included(problem):
    """Each row of penetration_rows is d(contact distance)/d(free joint): finite differences of
    MuJoCo's own distance (same geom pair, J0 moving with its J1 through the tendon ratio) agree,
    the coupled J1 columns included."""
    import mujoco

    from stages import candidates as C
    from stages import shadow_hand as sh

    problem, mesh, _ = problem
    cfg = _cfg(**{"init.top_fraction": 1.0, "init.pinch_fraction": 1.0, "init.top_section_fraction": 0.0,
                  "num_candidates": 6})
    init = C.initial_grasps(problem, mesh, cfg.candidates)
    settled, _ = C.settle_contacts(problem, init["pose"], init["index"], cfg.candidates.optimiser)
    model, data = problem.model_hold, mujoco.MjData(problem.model_hold)
    free = C._finger_joints(problem).numpy()
    j0, j1 = problem.j0.numpy(), problem.j1.numpy()
    columns = np.flatnonzero(free)

    def contacts(q, theta):
        sh.set_grasp(model, data, q[:3], q[3:9], theta)
        rows, _ = C.hand_object_contacts(model, data)
        pairs = [tuple(sorted((int(data.contact.geom1[r]), int(data.contact.geom2[r])))) for r in rows]
        return {p: float(data.contact.dist[r]) for p, r in zip(pairs, rows) if pairs.count(p) == 1}

    checked, coupled_checked, h = 0, 0, 1e-5
    for q in settled.numpy().astype(float):
        theta = q[9:].copy()
        base = contacts(q, theta)                              # data now at the settled grasp
        lines, _ = C.penetration_rows(model, data, free, j0, j1, problem.ratio, problem.slack_rad, 0.0)
        rows, _ = C.hand_object_contacts(model, data)
        deep = [tuple(sorted((int(data.contact.geom1[r]), int(data.contact.geom2[r]))))
                for r in rows if data.contact.dist[r] < 0]     # the rows' contacts, in order
        for line, pair in zip(lines, deep):
            if pair not in base:
                continue
            for c in np.flatnonzero(np.abs(line) > 1e-3):        # joints that move this contact
                moved = theta.copy()
                moved[columns[c]] += h
                moved[j0] = np.maximum(0.0, problem.ratio * moved[j1] - problem.slack_rad)
                after = contacts(q, moved).get(pair)
                if after is None:
                    continue
                assert (after - base[pair]) / h == pytest.approx(line[c], rel=0.05, abs=2e-4)
                checked += 1
                coupled_checked += int(columns[c] in j1)
    assert checked >= 10 and coupled_checked >= 2


def test_bias_corrected_rmsprop_steps_start_at_the_step_size():
    import torch

    from stages import candidates as C

    opt = OmegaConf.create({"mu": 0.98, "bias_correction": True})
    grad = torch.tensor([3.0, -0.02, 400.0])
    ema = (1 - opt.mu) * grad ** 2                      # the running mean after its first update
    first = grad / C._unbiased(ema, 0, opt).sqrt()
    assert torch.allclose(first.abs(), torch.ones(3))   # one step_size per coordinate
    for _ in range(1, 50):                               # a constant gradient keeps it there
        ema = opt.mu * ema + (1 - opt.mu) * grad ** 2
    assert torch.allclose((grad / C._unbiased(ema, 49, opt).sqrt()).abs(), torch.ones(3), atol=1e-5)
    plain = OmegaConf.create({"mu": 0.98, "bias_correction": False})
    raw = grad / C._unbiased((1 - opt.mu) * grad ** 2, 0, plain).sqrt()
    assert torch.allclose(raw.abs(), torch.full((3,), 1 / np.sqrt(1 - 0.98)))  # uncorrected: 7x


@pytest.fixture(scope="module")
def heavy_cup(tmp_path_factory):
    """The test cup at 200 g (a full glass's weight): fingertip grasps of the Shadow Hand's servos
    yield centimetres under it, so its candidates include enveloping starts."""
    folder = tmp_path_factory.mktemp("heavy_cup")
    heavy = dict(CUP, mass_kg=0.2)
    write_cup_mesh(folder, heavy)
    write_cup_collision(folder, heavy)
    return folder


def _problem_for(folder, **overrides):
    import trimesh

    from stages import candidates as C

    cfg = _cfg(**overrides)
    mesh = trimesh.load(folder / "object.glb", force="mesh")
    info = json.loads((folder / "object.json").read_text())
    physics = json.loads((folder / "physics.json").read_text())
    return C.build_problem(mesh, info, folder / "collision.xml", physics, cfg.hand, cfg.candidates), mesh, cfg


def test_enveloping_starts_only_for_heavy_objects_palm_on_the_hull_untilted(problem, heavy_cup):
    """A 7.6 g cup gets no wrap starts; a 200 g one gets side wraps (palm normal horizontal, facing
    the axis) and top wraps (palm down), the palm surface on the convex hull, the hand open and
    above the table plane."""
    from stages import candidates as C
    from stages import shadow_hand as sh

    prob, mesh, cfg = problem
    assert not np.isin(C.initial_grasps(prob, mesh, cfg.candidates)["kind"], C.WRAP_KINDS).any()

    prob, mesh, cfg = _problem_for(heavy_cup, num_candidates=12)
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    kind = np.asarray(init["kind"])
    assert set(kind) == {"wrap", "top_wrap"}
    pose = init["pose"].numpy().astype(np.float64)
    rot = sh.rotation_from_r6d(pose[:, 3:9])
    palm_normal = -rot[:, :, 1]                                  # the palm faces the root's -y
    side, top = kind == "wrap", kind == "top_wrap"
    np.testing.assert_allclose(palm_normal[side, 2], 0.0, atol=1e-9)
    towards_axis = -(pose[side, :2] + np.einsum("kij,j->ki", rot[side], np.asarray(cfg.candidates.init.palm_point_m))[:, :2])
    assert (np.einsum("ki,ki->k", palm_normal[side, :2], towards_axis) > 0).all()
    np.testing.assert_allclose(palm_normal[top], np.tile([0.0, 0.0, -1.0], (top.sum(), 1)), atol=1e-9)
    # no physics keeps a closing hand off the table the object stands on: the starts clear z = 0,
    # the ones that reached below it raised until they just do
    low = C._lowest_keypoint_z(prob, pose[:, :3], rot, pose[:, 9:])
    assert (low >= -1e-6).all()
    raised = np.abs(low) < 1e-6
    along = np.asarray(cfg.candidates.init.wrap_palm_along_m)
    hull = mesh.convex_hull
    assert (~raised).sum() >= 3
    for i in np.flatnonzero(~raised):
        # the palm's line from palm_point_m toward the knuckles, over wrap_palm_along_m, meets the hull
        segment = [np.asarray(cfg.candidates.init.palm_point_m) + [0.0, 0.0, a]
                   for a in np.linspace(along[0], along[1], 41)]
        distances = hull.nearest.signed_distance(np.array([rot[i] @ e + pose[i, :3] for e in segment]))
        assert np.abs(distances).min() < 5e-3 or np.sign(distances).min() != np.sign(distances).max()
    np.testing.assert_allclose(pose[:, 9 + 2:9 + 19].mean(axis=0),
                               np.asarray(cfg.candidates.init.theta_mu_rad)[2:19], atol=0.15)


def test_seated_wraps_hold_a_heavy_cup_and_unseated_ones_do_not(heavy_cup):
    """The auto-grasp closes and seats enveloping starts; validated from the seated grasp (squeeze
    = the closing targets, no force loop) some hold the 200 g cup within the bars with under 2 mm
    initial penetration, the same starts validated unseated (open hand, object where it started)
    fail, and a passing seated grasp replays in a fresh model. (Of 16 starts on this small cone,
    2 hold: side wraps squeeze it out along its taper, palm-down ones hold.)"""
    from stages import candidates as C

    prob, mesh, cfg = _problem_for(heavy_cup, num_candidates=16)
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    seated = C.seat_wraps(prob, init, cfg.candidates)
    assert np.isfinite(seated["wrap_target_rad"]).all()
    outcome = C.validate(prob, seated, cfg.candidates.validation)
    assert outcome["passed"].sum() >= 1
    assert (outcome["penetration_m"][outcome["passed"]] < cfg.candidates.validation.max_penetration_m).all()

    unseated = C.finish(prob, init["pose"], init["index"]) | {"wrap_target_rad": seated["wrap_target_rad"]}
    naive = C.validate(prob, unseated, cfg.candidates.validation)
    assert naive["passed"].sum() < outcome["passed"].sum()

    i = int(np.flatnonzero(outcome["passed"])[0])
    physics = json.loads((heavy_cup / "physics.json").read_text())
    fresh = C.validation_model(heavy_cup / "collision.xml", physics, cfg.hand, cfg.candidates.validation)
    result = C.replay(prob, {k: v[i] for k, v in seated.items()}, cfg.candidates.validation, model=fresh)
    assert result["passed"]


def test_squeeze_contacts_are_what_holds_the_object(heavy_cup):
    """The validation records the contacts carrying force at the end of the held squeeze: for a
    grasp that held the 200 g cup, at least three, strongest first, on the cup's surface, their
    normals unit and pointing into it, in force closure (Ferrari-Canny epsilon > 0); none for a
    grasp never simulated (its wrist in the cup: start penetration) and zero-force padding
    after the last one."""
    import trimesh

    from stages import candidates as C
    from stages import select as S

    prob, mesh, cfg = _problem_for(heavy_cup, num_candidates=16)
    vcfg = cfg.candidates.validation
    seated = C.seat_wraps(prob, C.initial_grasps(prob, mesh, cfg.candidates), cfg.candidates)
    sunk = 15                                   # this one's wrist put in the middle of the cup
    seated["t_m"][sunk] = [0.0, 0.0, CUP["height_m"] / 2]
    outcome = C.validate(prob, seated, vcfg)
    force = outcome["squeeze_contact_force_n"]
    assert force.shape == (16, vcfg.squeeze_contacts_max)
    assert outcome["penetration_m"][sunk] >= vcfg.max_penetration_m        # never simulated ...
    assert (force[sunk] == 0).all() and np.isnan(outcome["squeeze_contact_pos_m"][sunk]).all()
    i = int(np.flatnonzero(outcome["passed"])[0])
    held = force[i] > 0
    n = int(held.sum())
    assert n >= 3 and held[:n].all() and not held[n:].any()
    assert (np.diff(force[i, :n]) <= 0).all()
    points = outcome["squeeze_contact_pos_m"][i, :n]
    normals_in = outcome["squeeze_contact_normal"][i, :n]
    np.testing.assert_allclose(np.linalg.norm(normals_in, axis=1), 1.0, atol=1e-9)
    distance = trimesh.proximity.closest_point(mesh, points)[1]
    assert distance.max() < 3e-3   # the collision wall is 2 mm, grown inward from the mesh
    # on the wall: a contact on its outer face pushes toward the axis, one inside away from it
    cup = dict(CUP, mass_kg=0.2)
    radius, z = np.linalg.norm(points[:, :2], axis=1), points[:, 2]
    on_wall = (z > 3e-3) & (z < cup["height_m"] - 3e-3)
    radial_in = (normals_in[:, :2] * points[:, :2]).sum(axis=1) / radius
    outside = radius > cup_profile(cup)(z) - 1e-3
    assert on_wall.any()
    assert (np.where(outside, radial_in < -0.5, radial_in > 0.5) | ~on_wall).all()
    centre = np.array([0.0, 0.0, cup["height_m"] / 2])
    assert S.ferrari_canny_epsilon(points, normals_in, centre, 0.05, 0.5, 8) > 0



SQUEEZE_RIG = """<mujoco><option gravity="0 0 0" cone="elliptic"/><worldbody>
 <body name="hand_root" pos="0.05 0 0.1"><geom name="hand" type="{hand}" size="{hand_size}"/></body>
 <body name="object" pos="0.03 0 0.1" quat="0.70710678 0 0 0.70710678"><freejoint name="object_free"/>
  <geom name="object" type="{obj}" size="{obj_size}"/></body>
</worldbody></mujoco>"""


@pytest.mark.parametrize("hand, hand_size, obj, obj_size", [
    ("box", "0.01 0.02 0.02", "sphere", "0.0105"),       # MuJoCo orders the pair: object = geom1
    ("sphere", "0.01", "box", "0.02 0.0105 0.02")])      # hand = geom1 (the box turned: y is world x)
def test_squeeze_contacts_in_the_object_frame_pointing_into_it(hand, hand_size, obj, obj_size):
    """A hand geom pressing 0.5 mm into an object that stands 2 cm to its -x, turned 90 deg about
    z: by hand, the contact lies 10.25 mm along the object's -y and the hand pushes along its +y
    (world -x), whichever geom MuJoCo lists first; one contact, positive force, the rest padding."""
    import mujoco

    from stages import candidates as C

    model = mujoco.MjModel.from_xml_string(SQUEEZE_RIG.format(hand=hand, hand_size=hand_size, obj=obj,
                                                              obj_size=obj_size))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full, spec = mujoco.mjtState.mjSTATE_FULLPHYSICS, mujoco.mjtState.mjSTATE_XFRC_APPLIED
    state = np.empty(mujoco.mj_stateSize(model, full))
    mujoco.mj_getState(model, data, state, full)
    control = np.zeros(mujoco.mj_stateSize(model, spec))
    out = C.squeeze_contacts(model, mujoco.MjData(model), state, control, int(spec), 4)
    assert out["squeeze_contact_force_n"][0] > 0 and (out["squeeze_contact_force_n"][1:] == 0).all()
    np.testing.assert_allclose(out["squeeze_contact_pos_m"][0], [0.0, -0.01025, 0.0], atol=3e-4)
    np.testing.assert_allclose(out["squeeze_contact_normal"][0], [0.0, 1.0, 0.0], atol=1e-6)
    assert np.isnan(out["squeeze_contact_pos_m"][1:]).all()


def test_wrap_squeeze_closes_toward_the_wrap_targets_without_the_force_loop():
    """Rows with wrap targets squeeze from their own joints toward them, inactive for grip_update;
    rows without (NaN) keep the fingertip plan."""
    from stages import candidates as C

    k = 3
    plan = {"start": np.zeros((k, 24)), "reach": np.ones((k, 24)), "press": np.ones((k, 5, 24)),
            "active": np.ones((k, 5), bool), "force_n": 1.0, "finger_force_n": np.ones((k, 5))}
    theta = np.full((k, 24), 0.3)
    target = np.full((k, 24), np.nan)
    target[1] = 1.2
    out = C._wrap_squeeze(plan, {"theta_rad": theta, "wrap_target_rad": target})
    np.testing.assert_array_equal(out["start"][1], theta[1])
    np.testing.assert_array_equal(out["reach"][1], target[1])
    assert not out["active"][1].any() and (out["press"][1] == 0).all() and (out["finger_force_n"][1] == 0).all()
    for row in (0, 2):
        assert (out["start"][row] == 0).all() and (out["reach"][row] == 1).all() and out["active"][row].all()
    press = C.grip_update(np.zeros((k, 5)), np.zeros((k, 5)), out, OmegaConf.create(
        {"press_rate_m_s": 0.05, "control_period_s": 0.02, "touch_fraction": 0.1,
         "press_gain_m_per_n": 0.003, "max_press_m": 0.03}))
    assert (press[1] == 0).all() and (press[0] > 0).all()


def test_synthesise_keeps_the_start_order_and_builds_each_family_its_way(heavy_cup):
    """A batch mixing fingertip, claw and enveloping starts: each row keeps its start's place, the
    fingertip rows are what optimise gives for them alone, the claws what polish gives, the wrap
    rows what seat_wraps gives (their closing targets finite, NaN elsewhere)."""
    import torch

    from stages import candidates as C

    prob, mesh, cfg = _problem_for(heavy_cup, num_candidates=8, **{
        "init.wrap_fraction": 0.5, "init.top_section_fraction": 1.0, "init.claw_fraction": 1.0,
        "optimiser.iterations": 4, "optimiser.refine_iterations": 2,
        "optimiser.settle_iterations": 1})
    init = C.initial_grasps(prob, mesh, cfg.candidates)
    wrap, claw = np.isin(init["kind"], C.WRAP_KINDS), np.isin(init["kind"], C.POLISH_KINDS)
    assert wrap.any() and claw.any() and (~wrap & ~claw).any()
    out = C.synthesise(prob, init, cfg.candidates)
    np.testing.assert_array_equal(out["init_kind"], init["kind"])
    assert np.isfinite(out["wrap_target_rad"][wrap]).all() and np.isnan(out["wrap_target_rad"][~wrap]).all()
    subset = lambda rows: {"pose": init["pose"][torch.as_tensor(rows)], "index": init["index"][torch.as_tensor(rows)],
                           "kind": init["kind"][rows]}
    rows = np.flatnonzero(~wrap & ~claw)
    np.testing.assert_allclose(out["t_m"][rows], C.optimise(prob, subset(rows), cfg.candidates)["t_m"])
    rows = np.flatnonzero(claw)
    np.testing.assert_allclose(out["theta_rad"][rows], C.polish(prob, subset(rows), cfg.candidates)["theta_rad"])
    seated = C.seat_wraps(prob, {"pose": init["pose"][torch.as_tensor(np.flatnonzero(wrap))],
                                 "index": init["index"][torch.as_tensor(np.flatnonzero(wrap))],
                                 "kind": init["kind"][wrap]}, cfg.candidates)
    np.testing.assert_allclose(out["theta_rad"][wrap], seated["theta_rad"])


def test_longest_run_keeps_the_longest_band_of_consecutive_bins():
    from stages import candidates as C

    bands = np.array([0.010, 0.015, 0.020, 0.060, 0.065, 0.070, 0.075, 0.120])
    np.testing.assert_allclose(C.longest_run(bands, 0.005), [0.060, 0.065, 0.070, 0.075])
    np.testing.assert_allclose(C.longest_run(np.array([0.03]), 0.005), [0.03])
