"""Tests of stages/grip.py: the impedance law on one finger against a fixed wall, and the MCAP log.

The rig is built here: a two-link finger (hinges, capsules, armature and damping like the Shadow
Hand's MJCF) on a fixed palm, pressing a fixed box; contacts, forces and the controller are the
stage's own (MuJoCo contacts + mj_contactForce, site-actuator impedance, least-squares IK).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from conftest import REPO

mujoco = pytest.importorskip("mujoco")

from stages import grip  # noqa: E402
from stages import shadow_hand as sh  # noqa: E402

CFG = OmegaConf.load(REPO / "conf" / "grip" / "default.yaml")

RIG = """<mujoco><compiler angle="radian"/>
<option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast"/>
<worldbody>
 <body name="palm" pos="0 0 0.1">
  <geom type="box" size="0.01 0.01 0.01" contype="0" conaffinity="0"/>
  <body name="prox"><joint name="j1" axis="0 1 0" range="-1.5 1.5" damping="0.1" armature="0.001"/>
   <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.009"/>
   <body name="dist" pos="0.045 0 0"><joint name="j2" axis="0 1 0" range="-0.2 1.6" damping="0.1" armature="0.001"/>
    <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.008"/>
    <site name="tip" pos="0.026 0 0"/>
   </body></body></body>
 <body name="wall" pos="0.05 0 0.0425"><geom type="box" size="0.03 0.03 0.002"/></body>
</worldbody>
<actuator>
 <position name="a1" joint="j1" kp="1" ctrlrange="-1.5 1.5" forcerange="-0.9 0.9"/>
 <position name="a2" joint="j2" kp="1" ctrlrange="-0.2 1.6" forcerange="-0.9 0.9"/>
</actuator></mujoco>"""


def finger_rig():
    spec = mujoco.MjSpec.from_string(RIG)
    grip.compensate_gravity(spec, ["prox", "dist"])
    grip.clamp_joint_torques(spec)
    grip.add_impedance_actuators(spec, "palm", ["tip"], ["f"])
    spec.add_sensor(name="contact_f", type=mujoco.mjtSensor.mjSENS_CONTACT,   # as the hand scene has
                    objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="prox", reftype=mujoco.mjtObj.mjOBJ_BODY,
                    refname="wall", intprm=[3, 3, 1])
    model = spec.compile()
    data = mujoco.MjData(model)
    index = grip.index_scene(model, ["f"], ["tip"], ["prox"], "palm", "wall")
    grip.set_servo_gains(model, index.posture_act[0], float(CFG.impedance.posture_kp_nm_per_rad),
                         float(CFG.impedance.posture_kv_nms_per_rad))
    data.qpos[:] = [0.55, 0.5]  # fingertip ~1.5 mm above the wall
    mujoco.mj_forward(model, data)
    return model, data, index


def press(bound_n: float, target_n: float, seconds: float = 4.0):
    """Run the stage's controller on the rig as ``simulate`` does: guarded closing (contact sensor
    read every physics step), then the impedance with the force ramp to target_n. Returns the
    Trace (window-averaged force, ratio) and the controller."""
    model, data, index = finger_rig()
    cfg = grip.plain_config(CFG)
    normal = np.array([0.0, 0.0, -1.0])
    ctl = grip.FingerImpedance(model, data, index, 0, normal, data.site_xpos[index.tip_site[0]], 0.0, cfg)
    grip.set_servo_gains(model, index.posture_act[0], float(CFG.approach.kp_nm_per_rad),
                         float(CFG.approach.kv_nms_per_rad))
    sensors = sh.contact_sensor_addresses(model, ("f",))
    sub = int(round(1.0 / (float(CFG.control_rate_hz) * model.opt.timestep)))
    dt = sub * model.opt.timestep
    window = max(1, int(round(float(CFG.violation_window_s) / dt)))
    avg_f, avg_r = grip.WindowAverage(window, 1), grip.WindowAverage(window, 1)
    trace = grip.Trace(fingers=("f",), control_dt_s=dt)
    bound = lambda points: np.full(len(points), bound_n)
    for tick in range(int(round(seconds / dt))):
        t = tick * dt
        state = grip.contact_state(model, data, index, bound, float(CFG.contact.min_force_n))
        if ctl.closing:
            ctl.close(model, data, index, t)
        else:  # a single finger: the ramp starts at its touch
            f_ref = grip.force_reference(np.array([target_n]), ctl.touched_at, t, cfg)[0]
            ctl.update(model, data, index, dt, state.force_n[0], bool(state.in_contact[0]),
                       state.normal_w[0] if state.in_contact[0] else normal, f_ref, target_n)
        grip.record_tick(trace, data, index, t, 2, state, avg_f, avg_r, [target_n], [ctl.k_n_per_m])
        for i in range(sub):
            mujoco.mj_step(model, data)
            if ctl.closing and len(grip.touched_now(data, sensors, np.array([0]), float(CFG.contact.min_force_n))):
                ctl.touch(model, data, index, t + (i + 1) * model.opt.timestep)
    return trace.arrays(), ctl


def test_impedance_reaches_the_desired_force_and_never_overshoots_the_bound():
    bound = 0.3                                        # a plastic-cup wall, N
    target = 0.7 * bound   # adaptive, lambda = 0.7 (under the cap)
    trace, ctl = press(bound, target)
    assert trace.in_contact[:, 0].any(), "the finger never reached the wall"
    assert ctl.touched_at < CFG.closing.timeout_s                                   # the guarded move closes quickly
    assert ctl.k_n_per_m == pytest.approx(CFG.impedance.gamma * target / CFG.impedance.delta_max_m)
    settled = trace.force_n[-int(0.5 / trace.control_dt_s):, 0]
    assert np.all(np.abs(settled - target) <= 0.03 * target)      # f -> f_des within 3 %
    assert trace.force_n[:, 0].max() <= bound                     # window-averaged, never above F*
    assert trace.ratio[:, 0].max() < 1.0


def test_stiffness_sets_the_force_under_and_over():
    """k = gamma F_tar / delta_max: scaling the stiffness (under / over) scales the held force."""
    low, _ = press(10.0, 0.3 * 0.5, seconds=5.5)
    high, _ = press(10.0, 2.0 * 0.5, seconds=5.5)
    f_low, f_high = low.force_n[-1, 0], high.force_n[-1, 0]
    assert f_low == pytest.approx(0.15, rel=0.05) and f_high == pytest.approx(1.0, rel=0.05)


def test_mcap_reads_back_one_message_per_control_step(tmp_path):
    from mcap.reader import make_reader

    trace, _ = press(0.3, 0.2, seconds=1.5)
    path = tmp_path / "grip.mcap"
    grip.write_mcap(path, trace)
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].name
                   for c in summary.channels}
        ticks = len(trace.t_s)
        for topic in (grip.FINGERS_TOPIC, grip.TIPS_TOPIC, grip.OBJECT_TOPIC, grip.TF_TOPIC):
            assert counts[topic] == ticks
        assert schemas[grip.TIPS_TOPIC] == "foxglove.PosesInFrame"
        assert schemas[grip.OBJECT_TOPIC] == "foxglove.PoseInFrame"
        assert schemas[grip.FINGERS_TOPIC] == "graspsense.GripFingers"
        forces, times = [], []
        for _, _, message in reader.iter_messages(topics=[grip.FINGERS_TOPIC]):
            body = json.loads(message.data)
            forces.append(body["force_n"][0])
            times.append(message.log_time)
    assert times == [int(round(t * 1e9)) for t in trace.t_s]          # log time = simulated time
    assert max(forces) == pytest.approx(float(trace.force_n[:, 0].max()), abs=0.0)   # same peak
    second = tmp_path / "again.mcap"
    grip.write_mcap(second, trace)
    assert second.read_bytes() == path.read_bytes()                   # deterministic bytes


def synthetic_trace(rise_m: float) -> "grip.Trace":
    """Ten ticks of 0.1 s: approach, squeeze, lift, hold. The thumb presses 5 N on a 100 N bead,
    then slides onto a 1 N wall and presses 0.8 N; the first finger crosses a 0.4 N bound once
    (0.5 N); the middle and ring fingers press 0.2 N on 10 N; the little finger never touches.
    Before the first contact a stray ratio of 9 (no contact) must not count."""
    t = grip.Trace(control_dt_s=0.1, touch_s=[0.2] * 4 + [np.nan], ramp_s=0.3, lift_s=0.5)
    phases = [1, 1, 2, 2, 2, 3, 3, 4, 4, 4]
    for i, phase in enumerate(phases):
        contact = np.array([i >= 2] * 4 + [False])
        force = np.array([5.0 if i < 6 else 0.8, 0.5 if i == 8 else 0.1, 0.2, 0.2, 0.0]) * contact
        bound = np.array([100.0 if i < 6 else 1.0, 0.4 if i == 8 else 10.0, 10.0, 10.0, np.nan])
        ratio = np.where(contact, force / np.where(contact, bound, 1.0), 0.0)
        if i == 0:
            ratio[2] = 9.0
        t.t_s.append(0.1 * i), t.phase.append(phase), t.in_contact.append(contact)
        t.force_n.append(force), t.raw_force_n.append(force), t.bound_n.append(bound), t.ratio.append(ratio)
        t.target_n.append(np.full(5, 0.5))
        t.object_in_palm.append(np.zeros(3))
        t.object_pos.append(np.array([0.0, 0.0, 0.03 + (rise_m if i >= 7 else 0.0)]))
    return t.arrays()


def test_summary_margin_is_the_worst_tick_ratio_and_counts_each_violating_finger_once():
    """DESIGN §3: margin = min_k F*_k / f_peak,k, taken tick by tick because a contact moves:
    the thumb's peak force (5 N) lay on the bead, its worst ratio (0.8) on the wall."""
    s = grip.summarize(synthetic_trace(rise_m=0.05), CFG)
    np.testing.assert_allclose(s["finger_peak_force_n"], [5.0, 0.5, 0.2, 0.2, 0.0])
    np.testing.assert_allclose(s["finger_peak_ratio"], [0.8, 1.25, 0.02, 0.02, 0.0])
    np.testing.assert_allclose(s["finger_bound_n"][:4], [1.0, 0.4, 10.0, 10.0])
    assert s["margin"] == pytest.approx(0.8) and s["violations"] == 1
    assert list(s["finger_violated"]) == [False, True, False, False, False]
    assert list(s["finger_touched"]) == [True] * 4 + [False]
    assert s["first_contact_s"] == pytest.approx(0.2)
    assert s["held"] and not s["success"]                  # held, but a finger crossed its bound
    dropped = grip.summarize(synthetic_trace(rise_m=0.01), CFG)   # rose 10 mm of the 50 mm lift
    assert not dropped["held"] and not dropped["success"]


def test_targets_follow_the_conditions():
    """DESIGN §6: nominal / under / over blind to the map, adaptive = lambda * F*_min under the cap
    (the free object balances the fingers' forces, so the weakest contact bounds them all)."""
    c, s_ = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)   # three inward normals that balance
    normals = np.array([[1.0, 0, 0], [c, s_, 0], [c, -s_, 0], [1.0, 0, 0], [1.0, 0, 0]])
    grasp = grip.Grasp(np.eye(4), np.zeros(24), np.zeros((5, 3)), np.zeros((5, 3)), normals,
                       np.array([True, True, True, False, False]),
                       np.array([3.7, 0.3, 3.7, np.nan, np.nan]), 0)
    hold = {"f_hold_n": 0.05}
    limit = np.array([12.0, 12.0, 12.0, np.nan, np.nan])
    nominal = grip.grip_targets("nominal", 0.7, grasp, 8.0, limit, hold, CFG)
    under = grip.grip_targets("under", 0.7, grasp, 8.0, limit, hold, CFG)
    over = grip.grip_targets("over", 0.7, grasp, 8.0, limit, hold, CFG)
    adaptive = grip.grip_targets("adaptive", 0.7, grasp, 8.0, limit, hold, CFG)
    assert np.allclose(nominal.target_n[:3], CFG.targets.nominal_force_n)
    assert np.allclose(under.target_n[:3] / nominal.target_n[:3], CFG.targets.under_factor)
    assert np.allclose(over.target_n[:3] / nominal.target_n[:3], CFG.targets.over_factor)
    assert np.allclose(adaptive.target_n[:3], 0.7 * 0.3)
    firmly = grip.grip_targets("adaptive", 1.0, grasp, 8.0, limit, hold, CFG)  # "a little under" at 1
    assert 0.5 * 0.3 < firmly.target_n[0] < 0.3
    assert np.allclose(firmly.target_n[:3], CFG.targets.adaptive_share_cap * 0.3)
    assert np.isnan(adaptive.target_n[3:]).all()                      # no target off the grip
    assert adaptive.feasible and not adaptive.saturated.any()
    goblet_stem = grip.Grasp(**{**grasp.__dict__, "planned_bound_n": np.array([565.0] * 3 + [np.nan] * 2)})
    stem = grip.grip_targets("adaptive", 1.0, goblet_stem, 989.0, limit, hold, CFG)
    assert stem.saturated[:3].all()
    assert np.allclose(stem.target_n[:3], CFG.targets.force_limit_fraction * 12.0)
    weak = grip.grip_targets("adaptive", 0.3, grasp, 8.0, limit, {"f_hold_n": 0.5}, CFG)
    assert not weak.feasible and "f_hold" in weak.feasible_reason
    # K_k / K_base is that of the stiffness the controller sets, k = gamma F_tar / delta_max
    gamma, delta = CFG.impedance.gamma, CFG.impedance.delta_max_m
    for t in (nominal, under, over, adaptive, stem):
        np.testing.assert_allclose(t.stiffness_factor[:3] * t.k_base_n_per_m, gamma * t.target_n[:3] / delta)
        assert (t.stiffness_factor[3:] == 0).all()
    np.testing.assert_allclose(under.stiffness_factor[:3], CFG.targets.under_factor)
    assert (stem.stiffness_factor[:3] < 1.0 * 565.0 / 989.0).all()     # saturated: below lambda F*_k / F_max


def test_wrap_servo_gain_follows_the_condition_and_saturates_at_the_mjcf_gain():
    """Enveloping grasps are gripped by the joint servos: nominal = the MJCF's gain, under / over
    scale it, adaptive = lambda F*_min / usable limit of it, at most 1 (a goblet stem saturates)."""
    normals = np.tile([1.0, 0.0, 0.0], (5, 1))
    grasp = grip.Grasp(np.eye(4), np.zeros(24), np.zeros((5, 3)), np.zeros((5, 3)), normals,
                       np.array([True, True, True, False, False]),
                       np.array([3.7, 0.3, 3.7, np.nan, np.nan]), 0)
    hold = {"f_hold_n": 0.05}
    limit = np.array([12.0, 12.0, 12.0, np.nan, np.nan])
    factor = {c: grip.wrap_gain_factor(grip.grip_targets(c, 0.7, grasp, 8.0, limit, hold, CFG), 5, CFG)
              for c in grip.CONDITIONS}
    assert np.allclose(factor["nominal"], 1.0)
    assert np.allclose(factor["under"], CFG.targets.under_factor)
    assert np.allclose(factor["over"], CFG.targets.over_factor)
    assert np.allclose(factor["adaptive"], 0.7 * 0.3 / (CFG.targets.force_limit_fraction * 12.0))
    stem = grip.Grasp(**{**grasp.__dict__, "planned_bound_n": np.array([565.0] * 3 + [np.nan] * 2)})
    assert np.allclose(grip.wrap_gain_factor(grip.grip_targets("adaptive", 1.0, stem, 989.0, limit, hold, CFG),
                                             5, CFG), 1.0)


def test_planned_slots_carry_an_enveloping_grasps_closing_targets(tmp_path):
    """candidates.npz rows with finite wrap_target_rad are enveloping grasps (their targets reach
    the grip); NaN rows are pad grasps (None)."""
    k = 2
    target = np.full((k, 24), np.nan)
    target[1] = 1.1
    np.savez(tmp_path / "c.npz", contact_pos_m=np.zeros((k, 4, 3)), contact_normal=np.zeros((k, 4, 3)),
             contact_distance_m=np.zeros((k, 4)), contact_finger=np.tile(np.arange(4), (k, 1)),
             squeeze_theta_rad=np.zeros((k, 24)), wrap_target_rad=target)
    assert grip.planned_slots(tmp_path / "c.npz", {"index": 0})["wrap_target_rad"] is None
    np.testing.assert_array_equal(grip.planned_slots(tmp_path / "c.npz", {"index": 1})["wrap_target_rad"], target[1])


def test_a_patch_on_two_surfaces_loads_each_with_its_own_share():
    """A pad on a rim bead (F* 425 N) and the wall under it (3.3 N): the wall carries only the
    force on its own contacts -- 12 N on the bead and 1 N on the wall load it to 1/3.3 + 12/425,
    not 13/3.3; one F* for the whole patch gives f / F*."""
    load, bound = grip.patch_load(np.array([12.0, 1.0]), np.array([425.0, 3.3]))
    assert load == pytest.approx(12.0 / 425.0 + 1.0 / 3.3)
    assert bound == pytest.approx(13.0 / load) and 3.3 < bound < 425.0
    load, bound = grip.patch_load(np.array([0.2, 0.1, 0.3]), np.full(3, 0.3))
    assert load == pytest.approx(0.6 / 0.3) and bound == pytest.approx(0.3)
    # a pressing contact on an unknown or zero F* is never a safe one; a zero force adds nothing
    assert grip.patch_load(np.array([1.0, 0.5]), np.array([10.0, np.nan])) == (np.inf, 0.0)
    assert grip.patch_load(np.array([1.0, 0.0]), np.array([10.0, 0.0]))[0] == pytest.approx(0.1)


def test_saturated_adaptive_targets_scale_together_and_still_balance():
    """A thumb opposing two fingers, every F* far above the hand: the targets stop where the
    first finger reaches its usable force, all scaled alike, so they keep the balance weights."""
    c, s_ = np.cos(np.pi / 6), np.sin(np.pi / 6)
    n = np.array([[1.0, 0, 0], [-c, s_, 0], [-c, -s_, 0], [0, 0, 1.0], [0, 0, 1.0]])
    w = grip.balance_weights(-0.03 * n, n, np.array([True, True, True, False, False]), CFG.targets.balance_share)
    bound = np.array([400.0, 400.0, 400.0, np.nan, np.nan])
    cap = np.array([20.0, 8.0, 30.0, 10.0, 10.0])
    target = grip.balanced_targets(w, bound, 0.7, cap_n=cap)
    assert (target[:3] <= cap[:3] + 1e-9).all() and target[1] == pytest.approx(8.0)
    np.testing.assert_allclose(target[:3] / target[0], w[:3] / w[0])
    assert np.isnan(target[3:]).all()


def _thumb_against_two(bound_n: float):
    c, s_ = np.cos(np.pi / 6), np.sin(np.pi / 6)
    n = np.array([[1.0, 0, 0], [-c, s_, 0], [-c, -s_, 0], [0, 0, 1.0], [0, 0, 1.0]])
    return grip.Grasp(np.eye(4), np.zeros(24), np.zeros((5, 3)), -0.03 * n, n,
                      np.array([True, True, True, False, False]),
                      np.array([bound_n] * 3 + [np.nan] * 2), 0)


def test_saturated_adaptive_grip_targets_keep_the_balance_and_the_feasibility_follows_them():
    """A rim-like grasp (F* 400 N) with one weak finger limit: grip_targets scales all three
    targets until that finger reaches its usable force, so they keep the balance weights (the
    thumb carries both fingers' sum) and every grip finger is saturated; feasibility is judged on
    those balanced targets, not on each finger's own limit."""
    grasp = _thumb_against_two(400.0)
    limit = np.array([30.0, 5.0, 30.0, np.nan, np.nan])
    usable = CFG.targets.force_limit_fraction * limit
    t = grip.grip_targets("adaptive", 0.7, grasp, 425.0, limit, {"f_hold_n": 0.05}, CFG)
    w = grip.balance_weights(grasp.contact_m, grasp.normal_in, grasp.grip, CFG.targets.balance_share)
    np.testing.assert_allclose(t.target_n[:3] / t.target_n[0], w[:3] / w[0], rtol=1e-9)
    assert t.target_n[1] == pytest.approx(usable[1]) and (t.target_n[:3] <= usable[:3] + 1e-9).all()
    assert t.saturated[:3].all() and not t.saturated[3:].any()
    assert t.feasible
    # the balanced fingers press 4 N / 4 N / 6.9 N at most: a 5 N hold is out of reach
    weak = grip.grip_targets("adaptive", 0.7, grasp, 425.0, limit, {"f_hold_n": 5.0}, CFG)
    assert not weak.feasible and "balanced" in weak.feasible_reason


def test_adaptive_target_at_run_time_keeps_the_cap_of_the_other_fingers():
    """Once a finger touches a weaker spot every target is redone; a finger's limit still holds
    the others back, so finger 0's run-time target is the balanced one, not its own limit."""
    grasp = _thumb_against_two(400.0)
    limit = np.array([30.0, 5.0, 30.0, np.nan, np.nan])
    t = grip.grip_targets("adaptive", 0.7, grasp, 425.0, limit, {"f_hold_n": 0.05}, CFG)
    seen = np.array([300.0, np.nan, np.nan, np.nan, np.nan])
    at_run = [grip.adaptive_target(t, k, seen, CFG) for k in range(3)]
    np.testing.assert_allclose(at_run, t.target_n[:3], rtol=1e-9)
    weak = np.array([1.0, np.nan, np.nan, np.nan, np.nan])          # the thumb on a 1 N spot
    at_run = np.array([grip.adaptive_target(t, k, weak, CFG) for k in range(3)])
    assert at_run[0] == pytest.approx(0.7 * 1.0)
    np.testing.assert_allclose(at_run / at_run[0], t.weights[:3] / t.weights[0], rtol=1e-9)


def test_balance_weights_load_the_opposing_finger():
    """A thumb opposing two fingers carries their sum: it gets the largest adaptive target, sized
    by its own F* (the most loaded contact sits at adaptive_share * F*)."""
    c, s_ = np.cos(np.pi / 6), np.sin(np.pi / 6)
    n = np.array([[1.0, 0, 0], [-c, s_, 0], [-c, -s_, 0], [0, 0, 1.0], [0, 0, 1.0]])
    points = -0.03 * n   # on a circle, normals through its centre: no torque
    grip_mask = np.array([True, True, True, False, False])
    w = grip.balance_weights(points, n, grip_mask, CFG.targets.balance_share)
    assert w[0] == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(w[1:3], 1.0 / (2 * c), atol=1e-6) and np.all(w[3:] == 0)
    bound = np.array([1.0, 10.0, 10.0, np.nan, np.nan])
    target = grip.balanced_targets(w, bound, 0.7)
    assert target[0] == pytest.approx(0.7) and np.allclose(target[1:3], 0.7 / (2 * c))
    assert np.isnan(target[3:]).all()


def test_balance_weights_balance_torque_of_stacked_fingers():
    """Two fingers stacked 2 cm above and 1 cm below a thumb: only f_up * 0.02 = f_down * 0.01
    cancels the torque, so the lower finger presses twice as hard (f_thumb = f_up + f_down)."""
    n = np.array([[1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    points = np.array([[-0.03, 0, 0], [0.03, 0, 0.02], [0.03, 0, -0.01], [0, 0, 0], [0, 0, 0]])
    w = grip.balance_weights(points, n, np.array([True, True, True, False, False]), [0.25, 2.0])
    assert np.allclose(w[:3], [1.0, 1.0 / 3.0, 2.0 / 3.0], atol=1e-6)
    net_force = (w[:3, None] * n[:3]).sum(axis=0)
    net_torque = np.cross(points[:3], w[:3, None] * n[:3]).sum(axis=0)
    assert np.allclose(net_force, 0.0, atol=1e-9) and np.allclose(net_torque, 0.0, atol=1e-9)


def test_adaptive_targets_rebalance_on_the_contacts_mujoco_reports():
    """Planned: a thumb against two fingers level with it; measured: the fingers landed 2 cm above
    and 1 cm below it. Once every grip finger touches, the balance weights are redone from the
    measured points and normals (the stacked fingers' torque balance); not before, never for the
    blind conditions."""
    n = np.array([[1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    planned = np.array([[-0.03, 0, 0], [0.03, 0.01, 0], [0.03, -0.01, 0], [0, 0, 0], [0, 0, 0]])
    grip_mask = np.array([True, True, True, False, False])
    grasp = grip.Grasp(np.eye(4), np.zeros(24), np.zeros((5, 3)), planned, n, grip_mask,
                       np.array([1.0, 1.0, 1.0, np.nan, np.nan]), 0)
    limit = np.array([12.0, 12.0, 12.0, np.nan, np.nan])
    cfg = grip.plain_config(CFG)
    adaptive = grip.grip_targets("adaptive", 1.0, grasp, 8.0, limit, {"f_hold_n": 0.05}, cfg)
    assert np.allclose(adaptive.weights[:3], [1.0, 0.5, 0.5], atol=1e-6)
    measured = np.array([[-0.03, 0, 0], [0.03, 0, 0.02], [0.03, 0, -0.01], [0, 0, 0], [0, 0, 0]])

    def state(touching):
        return grip.ContactState(force_n=np.zeros(5), bound_n=np.full(5, np.nan), ratio=np.zeros(5),
                                 normal_w=n, point_w=measured, in_contact=np.array(touching))

    none = np.zeros(5, bool)
    alone, used = grip.rebalanced(adaptive, state([True, False, False, False, False]), grasp, none, cfg)
    assert alone is adaptive and not used.any()                     # one finger balances nothing
    two, used = grip.rebalanced(adaptive, state([True, False, True, False, False]), grasp, none, cfg)
    assert two is adaptive and not used.any()                       # two of three: not yet
    after, used = grip.rebalanced(two, state([True, True, True, False, False]), grasp, used, cfg)
    assert used[:3].all() and np.allclose(after.weights[:3], [1.0, 1.0 / 3.0, 2.0 / 3.0], atol=1e-6)
    again, _ = grip.rebalanced(after, state([True, True, True, False, False]), grasp, used, cfg)
    assert again is after                                           # no growth, no redo
    blind = grip.grip_targets("nominal", 1.0, grasp, 8.0, limit, {"f_hold_n": 0.05}, cfg)
    assert grip.rebalanced(blind, state([True, True, True, False, False]), grasp, none, cfg)[0] is blind


def test_geom_distance_and_approach_axes():
    """Planned contacts are attributed to the nearest link (exact capsule / box / sphere distances);
    the approach axes are unit vectors in the configured order."""
    import mujoco

    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
      <geom name="cap" type="capsule" size="0.01 0.02" pos="0 0 0"/>
      <geom name="box" type="box" size="0.01 0.02 0.03" pos="1 0 0"/>
      <geom name="ball" type="sphere" size="0.01" pos="0 1 0"/></worldbody></mujoco>""")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    assert grip._geom_distance(model, data, 0, np.array([0.0, 0.03, 0.02])) == pytest.approx(0.02)
    assert grip._geom_distance(model, data, 0, np.array([0.0, 0.0, 0.05])) == pytest.approx(0.02)
    assert grip._geom_distance(model, data, 1, np.array([1.05, 0.0, 0.0])) == pytest.approx(0.04)
    assert grip._geom_distance(model, data, 2, np.array([0.0, 1.0, 0.0])) == pytest.approx(-0.01)
    grasp = grip.Grasp(np.eye(4), np.zeros(24), np.array([[0.05, 0.0, 0.05]] * 5), np.zeros((5, 3)),
                       np.tile([1.0, 0, 0], (5, 1)), np.array([True] * 5), np.full(5, 1.0), 0)
    axes = grip.approach_axes(np.array([0.1, 0.0, 0.05]), grasp, ["contacts", "radial", "down"])
    assert np.allclose(axes[0], [-1, 0, 0]) and np.allclose(axes[1], [-1, 0, 0])
    assert np.allclose(axes[2], [0, 0, -1])


@pytest.mark.parametrize("override, named", [
    ({"approach": {"directions": ["sideways"]}}, "grip.approach.directions=['sideways']"),
    ({"approach": {"directions": []}}, "grip.approach.directions=[]"),
    ({"approach": {"retreat_m": []}}, "grip.approach.retreat_m=[]"),
    ({"approach": {"open_fractions": []}}, "grip.approach.open_fractions=[]"),
    ({"sim": {"integrator": "leapfrog"}}, "grip.sim.integrator=leapfrog"),
    ({"sim": {"cone": "round"}}, "grip.sim.cone=round"),
    ({"approach": {"planner": "diffusion"}}, "grip.approach.planner=diffusion"),
    ({"approach": {"samples": 1}}, "grip.approach.samples=1"),
    ({"sim": {"timestep_s": 0.0}}, "grip.sim.timestep_s=0.0"),
    ({"approach": {"max_penetration_m": -0.001}}, "grip.approach.max_penetration_m=-0.001")])
def test_a_planner_setting_no_pick_could_run_with_is_refused_in_one_line(override, named):
    """Checked before any pick is planned (select's approach check would count a planning
    UserError as that pick's refusal and discard every grasp); the defaults pass."""
    grip.check_planner_config(CFG)
    with pytest.raises(grip.UserError) as err:
        grip.check_planner_config(OmegaConf.merge(CFG, override))
    assert str(err.value).startswith(named + ": expected") and "\n" not in str(err.value)


@pytest.mark.parametrize("override, named", [
    ({"control_rate_hz": 0}, "grip.control_rate_hz=0: expected a positive number"),
    ({"lift": {"duration_s": 0.0}}, "grip.lift.duration_s=0.0: expected a positive number"),
    ({"impedance": {"delta_max_m": 0.0}}, "grip.impedance.delta_max_m=0.0: expected a positive number"),
    ({"impedance": {"zeta": -1.0}}, "grip.impedance.zeta=-1.0: expected a number >= 0"),
    ({"hold_s": "long"}, "grip.hold_s=long: expected a number >= 0"),
    ({"targets": {"force_limit_fraction": 1.5}}, "grip.targets.force_limit_fraction=1.5: expected a number in [0, 1]"),
    ({"held": {"min_lift_fraction": -0.5}}, "grip.held.min_lift_fraction=-0.5: expected a number in [0, 1]")])
def test_an_episode_setting_out_of_its_range_is_refused_in_one_line(override, named):
    """A zero rate or duration would end in a ZeroDivisionError inside the episode, after the
    upstream stages had run; it is refused by the stage's check instead. The defaults pass."""
    task = OmegaConf.create({"lambda": 0.7})
    assert grip.check_config(CFG, task) == 0.7
    with pytest.raises(grip.UserError) as err:
        grip.check_config(OmegaConf.merge(CFG, override), task)
    assert str(err.value) == named


def test_no_pick_says_not_feasible_with_the_selection_reason(tmp_path):
    """At a small lambda select may keep no grasp (every one has a contact under lambda F_max):
    grip.json then says feasible false with that reason, run nothing, and the MCAP still opens,
    with no messages."""
    from mcap.reader import make_reader

    cfg = OmegaConf.merge(CFG, {"grasp": "ours", "condition": "adaptive"})
    reason = "no candidate survives the interaction-mode filter: lambda=0.3 <= 0.5"
    result = grip.write_unavailable(tmp_path, cfg, 0.3, reason)
    record = json.loads((tmp_path / "grip.json").read_text())
    assert record["feasible"] is False and record["feasible_reason"] == reason
    assert record["ok"] is False and record["held"] is False and record["margin"] is None
    assert result["feasible"] is False and result["error"] == reason
    with open(tmp_path / "grip.mcap", "rb") as handle:
        summary = make_reader(handle).get_summary()
        assert summary.statistics.message_count == 0


CONTACTS_SCENE = """<mujoco><option timestep="0.002" cone="{cone}"/>
<worldbody>
 <geom type="plane" size="1 1 0.1"/>
 <body pos="0 0 0.021"><freejoint/><geom type="box" size="0.03 0.02 0.02" mass="0.2"/>
  <geom type="sphere" size="0.005" pos="0.02 0.01 0" mass="0.1" contype="0" conaffinity="0"/></body>
 <body pos="0.3 0 0.2"><joint type="hinge" axis="0 1 0" range="-0.1 0.1"/>
  <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" contype="0" conaffinity="0"/></body>
</worldbody></mujoco>"""


@pytest.mark.parametrize("cone", ["elliptic", "pyramidal"])
def test_contact_normal_forces_equal_mj_contact_force(cone, monkeypatch):
    """The normal forces of a box's corner contacts, read for a subset of them out of order with a
    joint-limit row ahead of theirs in the constraint list, equal mj_contactForce's; with elliptic
    cones they come from the constraint rows without calling it."""
    model = mujoco.MjModel.from_xml_string(CONTACTS_SCENE.format(cone=cone))
    data = mujoco.MjData(model)
    for _ in range(300):
        mujoco.mj_step(model, data)
    assert data.ncon >= 4 and data.nefc > data.ncon                 # limit rows before the contacts
    assert (data.contact.efc_address[: data.ncon] > 0).all()
    rows = np.array([data.ncon - 1, 1, 0])
    expected = np.empty(len(rows))
    wrench = np.zeros(6)
    for j, i in enumerate(rows):
        mujoco.mj_contactForce(model, data, int(i), wrench)
        expected[j] = wrench[0]
    assert (expected > 0.05).all() and len(set(np.round(expected, 6))) == len(rows)   # told apart
    if cone == "elliptic":
        def refuse(*_):
            raise AssertionError("elliptic cones read the constraint rows")
        monkeypatch.setattr(mujoco, "mj_contactForce", refuse)
    np.testing.assert_array_equal(sh.contact_normal_forces(model, data, rows), expected)


def test_a_pick_whose_best_approach_passes_through_the_object_is_not_run():
    """A free path, or one that only grazes (within max_penetration_m), is run; one whose best
    straight line still passes deeper is refused with its depth and the planner's count."""
    def approach(free, distance_m):
        eye = np.eye(4)
        return grip.Approach(eye, eye, np.zeros(24), np.zeros(24), np.array([0.0, 0.0, -1.0]), 0.06,
                             1.0, free, distance_m, 63, "straight-line-with-retreat")

    assert grip.approach_blocked(approach(True, 0.001), 0.002) is None
    assert grip.approach_blocked(approach(False, -0.0009), 0.002) is None
    reason = grip.approach_blocked(approach(False, -0.0053), 0.002)
    assert reason.startswith("no approach: the best of 63 straight lines passes 5.3 mm inside")
    assert "max_penetration_m = 2 mm" in reason


PATCH_RIG = """<mujoco><option timestep="0.002" cone="elliptic"/>
<worldbody>
 <body name="palm" pos="0 0 0.05"><geom type="box" size="0.01 0.01 0.01" contype="0" conaffinity="0"/>
  <body name="pad" pos="0 0 -0.03"><joint name="lift" type="slide" axis="0 0 1" damping="1"/>
   <geom type="capsule" fromto="-0.02 0 0 0.02 0 0" size="0.005" mass="0.05"/>
   <site name="tip" pos="0.02 0 0"/></body></body>
 <body name="object" pos="0 0 0.015">
  <geom type="box" pos="-0.015 0 0" size="0.004 0.01 0.0002"/>
  <geom type="box" pos="0.012 0 0" size="0.004 0.01 0.0002"/></body>
</worldbody></mujoco>"""


def test_contact_state_loads_each_surface_of_one_patch_with_its_own_force():
    """One finger geom resting on two object geoms (a pad on a rim bead and the wall under it):
    one patch of two MuJoCo contacts; its load is sum f_i / F*_i with each contact's own F*, not
    the patch's total against the weaker surface's F*."""
    spec = mujoco.MjSpec.from_string(PATCH_RIG)
    grip.add_impedance_actuators(spec, "palm", ["tip"], ["f"])
    model = spec.compile()
    data = mujoco.MjData(model)
    index = grip.index_scene(model, ["f"], ["tip"], ["pad"], "palm", "object")
    for _ in range(200):   # the pad settles on both boxes under its weight
        mujoco.mj_step(model, data)
    rows = np.arange(data.ncon)
    assert len(rows) == 2 and len(set(data.contact.geom[rows, 1])) == 2
    force = sh.contact_normal_forces(model, data, rows)
    assert (force > 0).all()
    bound_of = lambda points: np.where(points[:, 0] > 0, 400.0, 3.3)   # strong right box, weak left
    state = grip.contact_state(model, data, index, bound_of, float(CFG.contact.min_force_n))
    load = float(np.sum(force / bound_of(data.contact.pos[rows])))
    assert state.in_contact[0]
    assert state.force_n[0] == pytest.approx(force.sum())
    assert state.ratio[0] == pytest.approx(load)
    assert state.bound_n[0] == pytest.approx(force.sum() / load)
    assert 3.3 < state.bound_n[0] < 400.0
    assert state.ratio[0] < force.sum() / 3.3 - 1e-6       # the old, total-against-weakest charge
    weighted = (force[:, None] * data.contact.pos[rows]).sum(axis=0) / force.sum()
    assert np.allclose(state.point_w[0], weighted)


def test_ik_step_moves_the_coupled_j0_as_the_tendon_drags_it():
    """The IK's J0 follows shadow_hand.coupled_j0: still while J1 is inside the tendon's slack
    (J0 resting at its limit), ratio x dJ1 beyond it. The tip then moves as the step's Jacobian
    predicts under forward kinematics with J0 = coupled_j0(J1), towards the goal; with J0 dragged
    at the ratio inside the slack the prediction would be off."""
    rig = (RIG.replace('name="j1"', 'name="robot0:FFJ1"').replace('name="j2"', 'name="robot0:FFJ0"')
              .replace('joint="j1"', 'joint="robot0:FFJ1"').replace('joint="j2"', 'joint="robot0:FFJ0"')
              # a free body first, so that qpos and dof addresses differ as in the hand's scene
              .replace('<worldbody>', '<worldbody><body name="loose" pos="0.3 0 0.1"><freejoint/>'
                                      '<geom type="sphere" size="0.01" contype="0" conaffinity="0"/></body>'))
    spec = mujoco.MjSpec.from_string(rig)
    grip.add_impedance_actuators(spec, "palm", ["tip"], ["f"])
    model = spec.compile()
    data = mujoco.MjData(model)
    ratio, slack = 1.142, 0.1418
    coupling = (np.array([sh.JOINT_NAMES.index("robot0:FFJ0")]), np.array([sh.JOINT_NAMES.index("robot0:FFJ1")]),
                ratio, slack)
    index = grip.index_scene(model, ["f"], ["tip"], ["prox"], "palm", "wall", coupling=coupling)
    j1, j0 = model.joint("robot0:FFJ1").qposadr[0], model.joint("robot0:FFJ0").qposadr[0]
    d1, d0 = model.joint("robot0:FFJ1").dofadr[0], model.joint("robot0:FFJ0").dofadr[0]
    tip = model.site("tip").id
    # inside the slack; just past its knee (where J0 = coupled_j0(J1) is still inside ratio * J0 <
    # slack: the slope is J1's); well beyond
    for j1_rad, slope in ((0.05, 0.0), (0.2, ratio), (0.6, ratio)):
        data.qpos[j1] = j1_rad
        data.qpos[j0] = sh.coupled_j0(np.float64(j1_rad), ratio, slack)
        mujoco.mj_forward(model, data)
        before = data.site_xpos[tip].copy()
        goal = before + np.array([0.0005, 0.0, -0.0005])
        jac = grip.site_jacobian(model, data, tip)
        dq = grip.ik_step(model, data, index, 0, goal, 1e-4)
        assert dq[1] == pytest.approx(slope * dq[0])
        predicted = (jac[:, d1] + slope * jac[:, d0]) * dq[0]
        dragged = (jac[:, d1] + ratio * jac[:, d0]) * dq[0]
        data.qpos[j1] = j1_rad + dq[0]
        data.qpos[j0] = sh.coupled_j0(np.float64(j1_rad + dq[0]), ratio, slack)
        mujoco.mj_forward(model, data)
        moved = data.site_xpos[tip] - before
        np.testing.assert_allclose(moved, predicted, atol=0.05 * np.linalg.norm(moved))
        assert np.linalg.norm(data.site_xpos[tip] - goal) < np.linalg.norm(before - goal)
        if slope == 0.0:
            assert np.linalg.norm(dragged - moved) > 0.3 * np.linalg.norm(moved)

    # the pre-contact IK's step (theta in JOINT_NAMES order): J0 lands where the tendon leaves it,
    # also for a step that crosses the knee (slope 0 at its start, so dq[J0] alone would stay 0)
    names = list(sh.JOINT_NAMES)
    qadr = np.full(len(names), -1)
    qadr[names.index("robot0:FFJ1")], qadr[names.index("robot0:FFJ0")] = j1, j0
    for j1_rad, step in ((0.05, 0.2), (0.6, 0.1), (0.2, -0.15)):
        theta = np.zeros(len(names))
        theta[names.index("robot0:FFJ1")] = j1_rad
        theta[names.index("robot0:FFJ0")] = sh.coupled_j0(np.float64(j1_rad), ratio, slack)
        dq = np.array([step, sh.coupled_j0_slope(j1_rad, ratio, slack) * step])   # (FFJ1, FFJ0), prox first
        after = grip._apply_dq(theta, qadr, index, 0, dq)
        assert after[names.index("robot0:FFJ1")] == pytest.approx(j1_rad + step)
        assert after[names.index("robot0:FFJ0")] == pytest.approx(
            sh.coupled_j0(np.float64(j1_rad + step), ratio, slack))


def test_force_map_touch_is_the_closest_surface_point_and_its_outward_normal():
    """A pad 2 mm above a box's top face touches it straight below, normal +z; one 0.5 mm inside
    it (a pad pressed in) touches the same face, still +z (a closed mesh's winding)."""
    import trimesh

    box = trimesh.creation.box(extents=(0.04, 0.04, 0.02))
    fmap = grip.ForceMap.from_arrays(box.vertices, box.faces, np.ones(len(box.vertices)))
    pads = np.array([[0.004, -0.003, 0.012], [0.004, -0.003, 0.0095]])
    surface, normal = fmap.touch(pads, pads + [0.0, 0.0, 0.005])     # fingertip sites above
    np.testing.assert_allclose(surface, [[0.004, -0.003, 0.01]] * 2, atol=1e-12)
    np.testing.assert_allclose(normal, [[0.0, 0.0, 1.0]] * 2, atol=1e-12)


def test_control_points_touch_the_map_where_the_pads_are_not_along_the_plans_normal(tmp_path):
    """Each finger's control point is its planned pad point; where it touches is the map mesh's
    closest point to it with the cup wall's outward normal there, whatever normal and distance the
    plan stored (here sideways and 4 mm). Pads 2 mm outside the tapered wall touch it straight in;
    one pressed 0.3 mm into the 0.4 mm wall touches its inner face, the normal still toward its
    finger (the fingertip sites outside)."""
    from candidates_fixtures import CUP, write_cup_collision, write_cup_mesh

    import trimesh

    write_cup_collision(tmp_path)
    write_cup_mesh(tmp_path)
    physics = json.loads((tmp_path / "physics.json").read_text())
    mesh = trimesh.load(tmp_path / "object.glb", force="mesh")
    fmap = grip.ForceMap.from_arrays(mesh.vertices, mesh.faces, np.ones(len(mesh.vertices)))
    hand_cfg = OmegaConf.load(REPO / "conf" / "hand" / "shadow.yaml")
    r0, r1, h, wall = CUP["bottom_radius_m"], CUP["top_radius_m"], CUP["height_m"], CUP["wall_m"]
    taper = np.arctan2(r1 - r0, h)
    z = 0.05
    azimuth = np.radians([0.0, 90.0, 180.0, 270.0])            # on the revolved mesh's vertex lines
    out = np.stack([np.cos(azimuth) * np.cos(taper), np.sin(azimuth) * np.cos(taper),
                    np.full(4, -np.sin(taper))], axis=1)         # the cone's outward normals
    outer = np.stack([(r0 + (r1 - r0) * z / h) * np.cos(azimuth), (r0 + (r1 - r0) * z / h) * np.sin(azimuth),
                      np.full(4, z)], axis=1)
    pads = outer + 0.002 * out
    pads[3] = outer[3] - 0.0003 * out[3]                         # the ring finger's pad inside the wall
    expected = outer.copy()
    expected[3] = outer[3] - wall * np.cos(taper) * out[3]      # the wall's inner face
    sites = pads + 0.008 * out
    down = sh.r6d_from_rotation(np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]))
    pick = {"t_m": [0.0, 0.0, 0.2], "r6d": list(down), "theta_rad": [0.0] * 24,
            "tip_pos_m": np.vstack([sites, [[0.0, 0.0, 0.3]]]).tolist()}
    slots = {"pos_m": pads, "finger": np.arange(4),
             "normal_out": np.tile([0.0, 1.0, 0.0], (4, 1)), "distance_m": np.full(4, 0.004)}   # ignored
    points = grip.control_points(tmp_path / "collision.xml", physics, hand_cfg, CFG, pick, slots, fmap)
    assert sorted(points) == [0, 1, 2, 3]
    for k, point in points.items():
        np.testing.assert_allclose(point["hand_m"], pads[k], atol=1e-12)
        np.testing.assert_allclose(point["surface_m"], expected[k], atol=5e-5)   # inner face: its own taper
        np.testing.assert_allclose(point["normal_out"], out[k], atol=0.06)   # 64 facets: within 2.8 deg


def test_prepare_episode_uses_the_callers_force_map_instead_of_reading_the_file(tmp_path, monkeypatch):
    """A caller gripping many picks of one run (the stability benchmark) passes the run's map once:
    the episode is planned on that map and forcemap.usda is not read; without it the file is."""
    from types import SimpleNamespace

    (tmp_path / "zones.json").write_text(json.dumps({"f_max_n": 2.0}))
    given = grip.ForceMap.from_arrays(np.eye(3), np.array([[0, 1, 2]]), np.array([1.0, 2.0, 3.0]))
    read = grip.ForceMap.from_arrays(np.eye(3), np.array([[0, 1, 2]]), np.array([4.0, 5.0, 6.0]))
    reads, planned_on = [], []
    monkeypatch.setattr(grip.ForceMap, "from_usda", classmethod(lambda cls, path: reads.append(path) or read))

    def plan_pick(collision_xml, physics, hand_cfg, cfg, forcemap, npz_path, pick):
        planned_on.append(forcemap)
        return "model", "data", "index", "grasp", "approach"

    monkeypatch.setattr(grip, "plan_pick", plan_pick)
    monkeypatch.setattr(grip, "approach_blocked", lambda approach, depth: "stop after planning")
    ctx = SimpleNamespace(cfg=OmegaConf.create({"grip": OmegaConf.merge(CFG, {"grasp": "ours"}), "hand": {}}),
                          input=lambda stage, name: tmp_path / name)
    selection = {"ok": True, "ours": {"index": 0}}
    assert grip.prepare_episode(ctx, selection, {}, 0.7, given) == "stop after planning"
    assert planned_on == [given] and reads == []
    assert grip.prepare_episode(ctx, selection, {}, 0.7) == "stop after planning"
    assert planned_on[-1] is read and reads == [tmp_path / "forcemap.usda"]


def test_the_grip_scene_holds_the_object_by_gravity_and_contacts_only(tmp_path):
    """DESIGN §6: after the approach the object feels only gravity and contacts. In the grip's
    model it is a free body with no equality constraint (the one weld holds the hand root to its
    mocap target), no gravity compensation, no actuator and no damping of its joint."""
    import mujoco

    from candidates_fixtures import write_cup_collision

    write_cup_collision(tmp_path)
    physics = json.loads((tmp_path / "physics.json").read_text())
    hand_cfg = OmegaConf.load(REPO / "conf" / "hand" / "shadow.yaml")
    model, data, index = grip.build_scene(tmp_path / "collision.xml", physics, hand_cfg, CFG)
    obj = index.object_body
    joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] == obj]
    assert [model.jnt_type[j] for j in joints] == [mujoco.mjtJoint.mjJNT_FREE]
    assert model.body_gravcomp[obj] == 0.0
    dofs = range(model.jnt_dofadr[joints[0]], model.jnt_dofadr[joints[0]] + 6)
    assert all(model.dof_damping[d] == 0.0 for d in dofs)
    welded = {(model.eq_obj1id[e], model.eq_obj2id[e]) for e in range(model.neq)}
    assert model.neq == 1 and all(obj not in pair for pair in welded)
    assert model.eq_type[0] == mujoco.mjtEq.mjEQ_WELD
    targets = {model.actuator_trnid[a, 0] for a in range(model.nu)
               if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    assert not set(joints) & targets and not (data.xfrc_applied[obj] != 0).any()
    assert model.body_mass[obj] == pytest.approx(physics["mass_kg"], rel=1e-6)
