"""The shared Shadow Hand model: MJCF loading, floating base, scene, poses, batched kinematics."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from stages import shadow_hand as sh

from candidates_fixtures import cup_profile, write_cup_collision

CONF = Path(__file__).resolve().parents[1] / "conf"
SIM = dict(timestep_s=0.002, cone="elliptic", impratio=10.0, speculative=True, gravity=True,
           table=True, torsional_friction=0.005, rolling_friction=0.0, table_friction=0.5,
           solref=[0.004, 1.0], solimp=[0.95, 0.99, 0.001, 0.5, 2.0])


@pytest.fixture(scope="module")
def hand_cfg():
    return OmegaConf.load(CONF / "hand" / "shadow.yaml")


@pytest.fixture(scope="module")
def hand_model(hand_cfg):
    return sh.hand_spec(hand_cfg).compile()


@pytest.fixture(scope="module")
def scene(tmp_path_factory, hand_cfg):
    folder = tmp_path_factory.mktemp("asset")
    xml = write_cup_collision(folder)
    physics = json.loads((folder / "physics.json").read_text())
    return sh.compile_scene(sh.grasp_scene_spec(xml, physics, hand_cfg, SIM)), physics


def test_hand_has_24_hinges_in_mjcf_order_and_a_mocap_root(hand_model):
    import mujoco

    names = [hand_model.joint(j).name for j in range(hand_model.njnt)]
    assert names == list(sh.JOINT_NAMES)
    assert all(hand_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE for j in range(hand_model.njnt))
    assert hand_model.nmocap == 1 and hand_model.body_mocapid[hand_model.body(sh.ROOT_BODY).id] == 0
    assert hand_model.nu == 20
    for finger in sh.FINGERS:
        tip_body = hand_model.site(sh.TIP_SITES[finger]).bodyid[0]
        root = hand_model.body(sh.FINGER_ROOT_BODIES[finger]).id
        chain = [int(tip_body)]
        while chain[-1] != 0:
            chain.append(int(hand_model.body_parentid[chain[-1]]))
        assert root in chain  # the tip lies in the finger root's subtree


def test_servo_gains_are_the_mjcf_position_gains_and_zero_for_the_coupled_joints(hand_cfg, hand_model):
    import mujoco

    gains = sh.servo_gains(hand_model)
    j0, _, _ = sh.coupled_indices(hand_cfg)
    assert (gains[j0] == 0).all()
    for a in range(hand_model.nu):
        joint = hand_model.joint(int(hand_model.actuator_trnid[a, 0])).name
        assert hand_model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        # a position servo: force = kp (ctrl - q), i.e. gain kp and bias -kp on q
        assert gains[sh.JOINT_NAMES.index(joint)] == pytest.approx(-hand_model.actuator_biasprm[a, 1])
    assert (np.delete(gains, j0) > 0).all()


def test_coupling_ratio_matches_the_mjcf_tendons(hand_cfg, hand_model):
    import mujoco

    j0, j1, ratio = sh.coupled_indices(hand_cfg)
    for a, b in zip(j0, j1):
        tendon = hand_model.tendon(sh.JOINT_NAMES[b].replace("robot0:", "robot0:T_") + "c")
        adr, num = hand_model.tendon_adr[tendon.id], hand_model.tendon_num[tendon.id]
        assert all(hand_model.wrap_type[adr + k] == mujoco.mjtWrap.mjWRAP_JOINT for k in range(num))
        coef = {hand_model.wrap_objid[adr + k]: hand_model.wrap_prm[adr + k] for k in range(num)}
        # 0 = c0*J0 + c1*J1  =>  J0 = -c1/c0 * J1
        ratio_model = -coef[hand_model.joint(sh.JOINT_NAMES[b]).id] / coef[hand_model.joint(sh.JOINT_NAMES[a]).id]
        assert ratio == pytest.approx(ratio_model, rel=1e-6)


def test_r6d_round_trip_and_gram_schmidt():
    rng = np.random.default_rng(1)
    raw = rng.normal(size=(20, 6))
    rot = sh.rotation_from_r6d(raw)
    assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(sh.rotation_from_r6d(sh.r6d_from_rotation(rot)), rot)
    pose = sh.pose_matrix([0.1, 0.2, 0.3], sh.r6d_from_rotation(rot[0]))
    assert np.allclose(pose[:3, :3], rot[0]) and np.allclose(pose[:3, 3], [0.1, 0.2, 0.3])


def test_batched_fk_matches_mujoco_sites_and_bodies(hand_cfg, scene):
    import mujoco
    import torch

    model, _ = scene
    data = mujoco.MjData(model)
    fk = sh.HandKinematics(model, hand_cfg, dtype=torch.float64)
    rng = np.random.default_rng(2)
    limits = sh.joint_limits(model)
    theta = rng.uniform(limits[:, 0], limits[:, 1], size=(5, 24))
    t = rng.normal(scale=0.1, size=(5, 3))
    r6d = rng.normal(size=(5, 6))
    frames = fk.forward(torch.tensor(t), torch.tensor(sh.rotation_from_r6d(r6d)), torch.tensor(theta))
    tips = fk.tip_positions(frames).numpy()
    for b in range(5):
        sh.set_grasp(model, data, t[b], r6d[b], theta[b])
        for i, finger in enumerate(sh.FINGERS):
            assert np.allclose(data.site(sh.TIP_SITES[finger]).xpos, tips[b, i], atol=1e-9)
        for i, name in enumerate(fk.body_names):
            assert np.allclose(data.body(name).xpos, frames[1][b, i].numpy(), atol=1e-9)
            assert np.allclose(data.body(name).xmat.reshape(3, 3), frames[0][b, i].numpy(), atol=1e-9)


def test_scene_has_contact_settings_sensors_and_material_friction(scene):
    import mujoco

    model, physics = scene
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio == 10.0
    assert model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SPECULATIVE
    for finger in sh.FINGERS:
        sensor = model.sensor(sh.CONTACT_SENSORS[finger])
        assert sensor.dim[0] == 4 and sensor.objid[0] == model.body(sh.FINGER_ROOT_BODIES[finger]).id
    obj = model.body(sh.OBJECT_BODY).id
    obj_geoms = np.flatnonzero(model.geom_bodyid == obj)
    assert np.allclose(model.geom_friction[obj_geoms, 0], physics["friction_static"])
    assert model.body_mass[obj] == pytest.approx(physics["mass_kg"])


def test_cup_stands_on_the_table_and_a_pressing_finger_is_sensed(scene):
    """With the hand away the cup rests on the table; a finger pushed into the wall is reported
    by that finger's contact sensor and by no other."""
    import mujoco

    model, _ = scene
    data = mujoco.MjData(model)
    sh.set_grasp(model, data, [0.0, 0.5, 0.5], [1, 0, 0, 0, 1, 0], np.zeros(24))
    for _ in range(250):
        mujoco.mj_step(model, data)
    assert abs(data.body(sh.OBJECT_BODY).xpos[2]) < 1e-3
    assert np.linalg.norm(data.body(sh.OBJECT_BODY).xpos[:2]) < 1e-4
    assert np.linalg.norm(data.body(sh.OBJECT_BODY).cvel) < 1e-3
    assert all(data.sensor(sh.CONTACT_SENSORS[f]).data[0] == 0 for f in sh.FINGERS)

    # hand above the cup, pointing down (root +z -> world -z), fingers straight: place it so the
    # middle finger's distal capsule presses 1.5 mm into the cup's outer wall near the rim
    rot = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    mujoco.mj_resetData(model, data)
    sh.set_grasp(model, data, [0.0, 0.0, 0.5], sh.r6d_from_rotation(rot), np.zeros(24))
    tip = data.site(sh.TIP_SITES["mf"]).xpos.copy()
    radius = model.geom_size[model.geom("robot0:C_mfdistal").id, 0]
    target = np.array([-cup_profile()(0.08) - radius + 0.0015, 0.0, 0.08])
    sh.set_grasp(model, data, np.array([0.0, 0.0, 0.5]) + target - tip,
                 sh.r6d_from_rotation(rot), np.zeros(24))
    mujoco.mj_step(model, data)
    found = {f: data.sensor(sh.CONTACT_SENSORS[f]).data[0] for f in sh.FINGERS}
    assert found["mf"] > 0 and found["th"] == 0
    assert np.linalg.norm(data.sensor(sh.CONTACT_SENSORS["mf"]).data[1:]) > 0


TRAY = f"""<mujoco><option timestep="0.002" cone="elliptic" impratio="10"/>
<worldbody>
 <body name="{sh.ROOT_BODY}" mocap="true" pos="0 0 0.1">
  <geom name="tray" type="box" size="0.05 0.05 0.005" friction="1 0.005 0.0001" mass="0.5"/>
 </body>
 <body name="box" pos="0 0 0.11"><freejoint/><geom type="box" size="0.01 0.01 0.005" mass="0.01"/></body>
</worldbody></mujoco>"""


def _carry_box(welded: bool) -> tuple[float, float]:
    """Move the tray (the hand root) 3 cm sideways in 0.6 s (peak ~0.5 m/s^2, under mu g): how far
    did the root and the box resting on it go (m)?"""
    import mujoco

    spec = mujoco.MjSpec.from_string(TRAY)
    if welded:
        sh.weld_root_to_mocap(spec, [0.02, 1.0])
    model = spec.compile()
    data = mujoco.MjData(model)
    mocap = sh.root_mocap_id(model)
    data.mocap_pos[mocap] = [0.0, 0.0, 0.1]
    mujoco.mj_forward(model, data)
    for _ in range(100):  # settle
        mujoco.mj_step(model, data)
    root, box = model.body(sh.ROOT_BODY).id, model.body("box").id
    root0, box0 = data.xpos[root, 0], data.xpos[box, 0]
    steps = int(0.6 / model.opt.timestep)
    for i in range(steps + 200):
        s = min((i + 1) / steps, 1.0)
        data.mocap_pos[mocap, 0] = 0.03 * s * s * s * (10 - 15 * s + 6 * s * s)
        mujoco.mj_step(model, data)
    return data.xpos[root, 0] - root0, data.xpos[box, 0] - box0


def test_a_root_welded_to_its_mocap_carries_what_friction_holds():
    # a mocap body has zero velocity for MuJoCo: friction never sees it move and the box stays
    root, box = _carry_box(welded=False)
    assert root == pytest.approx(0.03, abs=1e-6) and abs(box) < 0.005
    # welded to the mocap target, the root is dynamic: the box rides along (the grip's lift)
    root, box = _carry_box(welded=True)
    assert root == pytest.approx(0.03, abs=0.001) and box == pytest.approx(root, abs=0.001)


def test_contact_dimension_follows_the_friction_settings():
    """Point contacts with friction (condim 3, the model E_fc plans with) without torsional
    friction; soft-finger torsion (4) with it; rolling too (6)."""
    base = {"torsional_friction": 0.0, "rolling_friction": 0.0}
    assert sh.contact_dimension(base) == 3
    assert sh.contact_dimension(base | {"torsional_friction": 0.005}) == 4
    assert sh.contact_dimension(base | {"torsional_friction": 0.005, "rolling_friction": 1e-4}) == 6


def test_building_a_scene_keeps_quiet_about_its_deliberate_empty_prefix_only(tmp_path, hand_cfg):
    """The object is attached without a name prefix on purpose: MuJoCo's C-level line for that is
    not printed and compile_scene raises no UserWarning for it, the warning handler is restored
    afterwards, and any other MuJoCo warning while attaching still reaches the handler set before."""
    import os
    import warnings

    import mujoco

    xml = write_cup_collision(tmp_path)
    physics = json.loads((tmp_path / "physics.json").read_text())
    # MuJoCo's default handler printf()s (and writes MUJOCO_LOG.TXT in the working directory): a
    # fresh interpreter's own output shows what a user sees
    script = ("import json; from omegaconf import OmegaConf; from stages import shadow_hand as sh; "
              f"sh.compile_scene(sh.grasp_scene_spec({str(xml)!r}, json.load(open({str(tmp_path / 'physics.json')!r})), "
              f"OmegaConf.load({str(CONF / 'hand' / 'shadow.yaml')!r}), {SIM!r})); "
              "import mujoco; print('handler', mujoco.get_mju_user_warning())")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(CONF.parent), os.environ.get("PYTHONPATH", "")])}
    shown = subprocess.run([sys.executable, "-W", "always", "-c", script], capture_output=True, text=True,
                           cwd=tmp_path, env=env, check=True)
    assert "handler None" in shown.stdout                          # MuJoCo's default again
    assert sh.EMPTY_PREFIX_WARNING not in shown.stdout + shown.stderr
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sh.compile_scene(sh.grasp_scene_spec(xml, physics, hand_cfg, SIM))
        sh.grasp_scene_spec(xml, physics, hand_cfg, SIM).compile()     # what the helper spares
    assert sum(sh.EMPTY_PREFIX_WARNING in str(w.message) for w in caught) == 1
    before = mujoco.get_mju_user_warning()
    mine = []
    mujoco.set_mju_user_warning(mine.append)
    try:
        with sh._without_empty_prefix_warning():
            handler = mujoco.get_mju_user_warning()              # what MuJoCo calls while attaching
            handler(sh.EMPTY_PREFIX_WARNING + " may prevent the model from being saved correctly.")
            handler("another warning")
        assert mujoco.get_mju_user_warning() is not None and mine == ["another warning"]
    finally:
        mujoco.set_mju_user_warning(before)


def test_coupling_slack_is_the_tendons_band_and_where_a_closing_finger_puts_j0(hand_cfg, hand_model):
    """J0 has no actuator: the tendon lets it lie within ratio * J1 +- slack. Flexing J1 from flat
    fingers with its own servo drags J0 along at the band's extension end, where the optimiser
    puts it (conf/hand coupling.slack_rad); the band's middle (J0 = ratio * J1) is off by the slack."""
    import mujoco

    j0, j1, ratio = sh.coupled_indices(hand_cfg)
    slack = float(hand_cfg.coupling.slack_rad)
    for b in j1:
        tendon = hand_model.tendon(sh.JOINT_NAMES[b].replace("robot0:", "robot0:T_") + "c")
        adr = hand_model.tendon_adr[tendon.id]
        coef = {hand_model.wrap_objid[adr + k]: hand_model.wrap_prm[adr + k] for k in range(2)}
        c0 = coef[hand_model.joint(sh.JOINT_NAMES[b].replace("J1", "J0")).id]
        assert hand_model.tendon_limited[tendon.id]
        assert slack == pytest.approx(hand_model.tendon_range[tendon.id, 1] / c0, rel=1e-6)
        assert slack == pytest.approx(-hand_model.tendon_range[tendon.id, 0] / c0, rel=1e-6)

    j1_rad = np.array([0.05, 0.1, 0.2, 0.9])                        # both sides of J0's limit
    h = 1e-6
    numeric = (sh.coupled_j0(j1_rad + h, ratio, slack) - sh.coupled_j0(j1_rad, ratio, slack)) / h
    np.testing.assert_allclose(sh.coupled_j0_slope(j1_rad, ratio, slack), numeric, atol=1e-6)
    assert sh.coupled_j0_slope(j1_rad, ratio, slack)[0] == 0.0

    model = sh.hand_spec(hand_cfg).compile()
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    theta = np.zeros(24)
    theta[j1] = 0.9
    data.ctrl[:] = sh.actuator_targets(model, theta)
    for _ in range(int(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    q = data.qpos[sh.joint_qpos_addresses(model)]
    expected = np.maximum(0.0, ratio * q[j1] - slack)
    assert np.abs(q[j0] - expected).max() < 0.25 * slack
    assert (np.abs(q[j0] - ratio * q[j1]) > 0.75 * slack).all()


def test_subtree_bodies_and_their_colliding_geoms():
    """A body's subtree in model order, siblings' children left out; only geoms that collide."""
    import mujoco

    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
      <body name="a"><geom size="0.01"/>
        <body name="b"><geom size="0.01" contype="0" conaffinity="0"/><body name="c"><geom size="0.01"/></body></body>
        <body name="d"><geom size="0.01" contype="0"/></body></body>
      <body name="e"><geom size="0.01"/><body name="f"><geom size="0.01"/></body></body>
    </worldbody></mujoco>""")
    ids = {n: model.body(n).id for n in "abcdef"}
    assert sh.subtree_body_ids(model, ids["a"]) == [ids[n] for n in "abcd"]
    assert sh.subtree_body_ids(model, ids["b"]) == [ids["b"], ids["c"]]
    assert sh.subtree_body_ids(model, ids["f"]) == [ids["f"]]
    bodies = sh.subtree_body_ids(model, ids["a"])
    assert [int(model.geom_bodyid[g]) for g in sh.colliding_geoms(model, bodies)] == [ids["a"], ids["c"], ids["d"]]
