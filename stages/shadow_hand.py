"""The Shadow Dexterous Hand, shared by the candidates and grip stages (paper §III-D, §III-E).

The model is gymnasium-robotics' MJCF (``envs/assets/hand/robot.xml`` + ``shared.xml`` +
``shared_asset.xml``, DESIGN §5), loaded from the installed package without importing gymnasium.
Links, joint limits, actuators, force ranges and collision geoms are used as the MJCF has them;
this module changes only the base and adds the scene around the hand.

Conventions (every stage uses these):

* **Grasp** g = (t, r6d, θ): ``t_m`` (3,) metres is the position of the hand root body
  ``hand_root`` -- the wrist joint centre (origin of ``robot0:wrist``) -- in the **object frame**
  (stages/README.md: symmetry axis +z, base at z = 0); ``r6d`` (6,) are the first two *columns* of
  the rotation R (object <- hand root), i.e. ``(R[:,0], R[:,1])``, orthonormalised by Gram-Schmidt
  on the way back (:func:`rotation_from_r6d`); ``theta_rad`` (24,) are the hinge angles in
  :data:`JOINT_NAMES` order.
* **Hand root frame** = the forearm's axes: +z points from the wrist to the fingers, the palm faces
  -y, the thumb is on the +x side. The root is a **mocap body**: the hand is placed kinematically
  (no weld compliance) and every joint below it is the MJCF's own.
* **Scene** (:func:`grasp_scene_spec`): the object body from the asset stage's ``collision.xml``
  is a free body whose frame starts at the world origin, so world = object frame at the start; an
  optional table plane is z = 0.
* **Fingers** :data:`FINGERS` = thumb, first, middle, ring, little; arrays with a finger axis
  (tip positions, contact forces) use this order.

Functions: :func:`hand_asset_dir`, :func:`hand_model_files`, :func:`hand_spec`, :func:`grasp_scene_spec`, :func:`compile_scene`,
:func:`pose_matrix`, :func:`rotation_from_r6d`, :func:`set_grasp`, :func:`actuator_targets`;
:class:`HandKinematics` is batched torch forward kinematics read from the compiled MuJoCo model
(the same model the simulation runs), with the hand's collision geoms and contact points.
"""

from __future__ import annotations

import importlib.util
import logging
import warnings
import weakref
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError, check_choice, check_numbers, check_positive

log = logging.getLogger("graspsense.shadow_hand")

#: The 24 hinge joints in MJCF order (= qpos order of the hand).
JOINT_NAMES: tuple[str, ...] = tuple(f"robot0:{j}" for j in (
    "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1", "FFJ0",
    "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0"))
#: Thumb, first, middle, ring, little finger: the order of every per-finger axis.
FINGERS: tuple[str, ...] = ("th", "ff", "mf", "rf", "lf")
#: Fingertip sites of the MJCF, per finger.
TIP_SITES: dict[str, str] = {f: f"robot0:S_{f}tip" for f in FINGERS}
#: The first body of each finger; its subtree holds all of the finger's links.
FINGER_ROOT_BODIES: dict[str, str] = {
    "th": "robot0:thbase", "ff": "robot0:ffknuckle", "mf": "robot0:mfknuckle",
    "rf": "robot0:rfknuckle", "lf": "robot0:lfmetacarpal"}
#: The hand's root body (its pose is (t, R)): a mocap body, or in the grip scene a free body welded
#: to the mocap body :data:`ROOT_TARGET_BODY` (:func:`weld_root_to_mocap`).
ROOT_BODY = "hand_root"
#: The mocap body a dynamic hand root is welded to (:func:`weld_root_to_mocap`).
ROOT_TARGET_BODY = "hand_root_target"
ROOT_FREE_JOINT = "hand_root_free"
#: The object's body and free joint in collision.xml (stages/README.md).
OBJECT_BODY = "object"
OBJECT_JOINT = "object_free"
#: Name of the contact sensor of each finger in a grasp scene: found, force (3,) -- 4 values.
CONTACT_SENSORS: dict[str, str] = {f: f"contact_{f}" for f in FINGERS}
TABLE_GEOM = "table"
#: ``sim.cone`` names -> MuJoCo's mjtCone members.
CONES: dict[str, str] = {"elliptic": "mjCONE_ELLIPTIC", "pyramidal": "mjCONE_PYRAMIDAL"}

_MJCF_FILES = ("robot.xml", "shared.xml", "shared_asset.xml")
# The MJCF places the forearm 0.01 m off the mount axis and the wrist 0.256 m along the forearm;
# hand_root sits at the wrist, so the forearm is placed this far behind it.
_WRIST_IN_FOREARM_M = (0.0, 0.0, 0.256)


def check_config(hand_cfg) -> None:
    """The hand's settings the MJCF does not give (``hand.*``) -> UserError naming the first one no
    contact or keypoint sampling could use, before any stage runs."""
    check_positive("hand.keypoints.spacing_m", hand_cfg.keypoints.spacing_m, "m")
    check_positive("hand.coupling.ratio", hand_cfg.coupling.ratio)
    for key in ("fractions", "angles_deg"):
        check_numbers(f"hand.contacts.{key}", hand_cfg.contacts[key])
    for finger in FINGERS:
        axis = check_numbers(f"hand.contacts.pad_axis.{finger}", hand_cfg.contacts.pad_axis[finger], 3)
        if not any(axis):
            raise UserError(f"hand.contacts.pad_axis.{finger}={axis}: expected a non-zero 3-vector")


def hand_asset_dir() -> Path:
    """The folder holding the Shadow Hand MJCF (``robot.xml``) inside gymnasium-robotics."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise UserError("hand=shadow: the package gymnasium-robotics is not installed "
                        "(expected `pip install gymnasium-robotics==1.4.*`)")
    folder = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets" / "hand"
    if not (folder / "robot.xml").is_file():
        raise UserError(f"hand=shadow: no robot.xml in {folder} (expected gymnasium-robotics 1.4)")
    return folder


def hand_model_files() -> dict[str, Path]:
    """{name: path} of every file the hand model is built from: the MJCF's XML and its meshes.

    The stages that simulate the hand key their artifacts by these files' bytes, so another
    release of gymnasium-robotics with a changed hand recomputes them.
    """
    folder = hand_asset_dir()
    files = {name: folder / name for name in _MJCF_FILES}
    files.update({f"stls/{p.name}": p for p in sorted(_hand_mesh_dir(folder).glob("*.stl"))})
    return files


def _hand_mesh_dir(folder: Path) -> Path:
    return (folder.parent / "stls" / "hand").resolve()


def hand_spec(hand_cfg: Any) -> "mujoco.MjSpec":
    """The Shadow Hand as an MjSpec: the MJCF's hand below a mocap root at the wrist.

    Parameters
    ----------
    hand_cfg : the ``hand`` config node (conf/hand/shadow.yaml): ``base.root_body``,
        ``base.no_world_contact``.

    Returns
    -------
    mujoco.MjSpec with the hand only (no floor, no object): 24 hinge joints, 20 position actuators,
    the J0-J1 tendons, the MJCF's self-collision pairs; contacts between the bodies in
    ``base.no_world_contact`` and the world body are excluded.
    """
    import mujoco

    folder = hand_asset_dir()
    meshdir = _hand_mesh_dir(folder)
    wrapper = f"""<mujoco model="shadow_hand">
  <compiler angle="radian" coordinate="local" meshdir="{meshdir}"/>
  <include file="shared.xml"/>
  <asset><include file="shared_asset.xml"/></asset>
  <worldbody><include file="robot.xml"/></worldbody>
</mujoco>"""
    assets = {name: (folder / name).read_bytes() for name in _MJCF_FILES}
    spec = mujoco.MjSpec.from_string(wrapper, assets)
    mount = spec.body("robot0:hand mount")
    # the poses, welds and kinematics of every stage name the floating base ROOT_BODY
    mount.name = check_choice("hand.base.root_body", hand_cfg["base"]["root_body"], (ROOT_BODY,))
    mount.mocap = True
    mount.pos = [0.0, 0.0, 0.0]
    mount.quat = [1.0, 0.0, 0.0, 0.0]
    forearm = spec.body("robot0:forearm")
    forearm.pos = [-x for x in _WRIST_IN_FOREARM_M]
    for body in hand_cfg["base"]["no_world_contact"]:
        spec.add_exclude(bodyname1="world", bodyname2=str(body))
    return spec


#: MuJoCo's warning for an attach without a name prefix, which grasp_scene_spec does on purpose
#: (the object keeps collision.xml's names): it would print on every compiled scene (a C-level
#: line when attaching, a Python UserWarning when compiling: :func:`compile_scene`), about ten
#: times per select run.
EMPTY_PREFIX_WARNING = "Attaching a spec with an empty prefix"


def compile_scene(spec):
    """spec.compile() for a :func:`grasp_scene_spec` spec, without MuJoCo's UserWarning about
    the deliberate empty prefix (every other warning shows as usual)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=EMPTY_PREFIX_WARNING)
        return spec.compile()


@contextmanager
def _without_empty_prefix_warning():
    """While attaching, MuJoCo's C-level warnings other than :data:`EMPTY_PREFIX_WARNING` go to
    the handler set before, or to this module's logger where none was (MuJoCo's default would
    print them and write MUJOCO_LOG.TXT)."""
    import mujoco

    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if EMPTY_PREFIX_WARNING in message:
            return
        if previous is not None:
            previous(message)
        else:
            log.warning("MuJoCo: %s", message)

    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def grasp_scene_spec(collision_xml: Path, physics: dict, hand_cfg: Any, sim_cfg: Any) -> "mujoco.MjSpec":
    """Hand + object (free body from the asset stage) + optional table, ready to compile.

    Parameters
    ----------
    collision_xml : the asset stage's MJCF with one body ``object`` (freejoint ``object_free``,
        explicit inertial, collision geoms) in the object frame.
    physics : the asset stage's physics.json (``friction_static`` is used for hand-object contacts).
    hand_cfg : the ``hand`` config node.
    sim_cfg : mapping with ``timestep_s``, ``cone`` (``elliptic``/``pyramidal``), ``impratio``,
        ``speculative`` (bool), ``gravity`` (bool), ``table`` (bool), ``torsional_friction``,
        ``rolling_friction``, ``table_friction``, ``solref`` ([timeconst_s, dampratio]) and
        ``solimp`` (5 floats) for hand-object contacts; optional ``memory_mb`` (MuJoCo's arena,
        default 64); optional ``exclude_object_contacts``
        (hand body names whose contacts with the object are excluded).

    Returns
    -------
    mujoco.MjSpec. Hand-object contacts use the material's friction exactly: every object geom gets
    ``priority`` 1 with friction (μ, torsional, rolling), so MuJoCo takes the object's parameters
    instead of the larger of the two geoms' (this sets the same per-pair friction as a ``<pair>``
    per finger-object geom pair, without thousands of explicit pairs on ring colliders).
    Sensors ``contact_<finger>``: found + net force (4 values) of the finger's subtree on the
    object, in :data:`FINGERS` order.
    """
    import mujoco

    spec = hand_spec(hand_cfg)
    spec.option.timestep = float(sim_cfg["timestep_s"])
    spec.option.cone = getattr(mujoco.mjtCone, CONES[check_choice("sim.cone", sim_cfg["cone"], CONES)])
    spec.option.impratio = float(sim_cfg["impratio"])
    # arena for contacts and constraints: the MJCF's nstack is too small for a hand pressed into
    # a collider made of hundreds of boxes (a start pose may touch thousands of them)
    spec.nstack = -1
    spec.memory = int(float(sim_cfg.get("memory_mb", 64)) * 2 ** 20)
    if bool(sim_cfg["speculative"]):
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SPECULATIVE)
    if not bool(sim_cfg["gravity"]):
        spec.option.gravity = [0.0, 0.0, 0.0]

    collision_xml = Path(collision_xml)
    if not collision_xml.is_file():
        raise UserError(f"collision.xml={collision_xml}: no such file (expected the asset stage's MJCF)")
    obj_spec = mujoco.MjSpec.from_file(str(collision_xml))
    obj_body = obj_spec.body(OBJECT_BODY)
    if obj_body is None:
        raise UserError(f"collision.xml={collision_xml}: no body named {OBJECT_BODY!r}")
    with _without_empty_prefix_warning():  # names stay as collision.xml has them (stages/README.md)
        spec.worldbody.add_frame().attach_body(obj_body, "", "")
    mu = float(physics["friction_static"])
    obj = spec.body(OBJECT_BODY)
    for geom in _subtree_geoms(obj):
        geom.priority = 1
        geom.friction = [mu, float(sim_cfg["torsional_friction"]), float(sim_cfg["rolling_friction"])]
        geom.condim = contact_dimension(sim_cfg)
        geom.solref = [float(v) for v in sim_cfg["solref"]]
        geom.solimp = [float(v) for v in sim_cfg["solimp"]]
        geom.contype, geom.conaffinity = 1, 1

    for body in sim_cfg.get("exclude_object_contacts", []) or []:
        spec.add_exclude(bodyname1=str(body), bodyname2=OBJECT_BODY)
    if bool(sim_cfg["table"]):
        spec.worldbody.add_geom(name=TABLE_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[1.0, 1.0, 0.01], pos=[0.0, 0.0, 0.0],
                                friction=[float(sim_cfg["table_friction"]), 0.005, 0.0001],
                                rgba=[0.55, 0.5, 0.45, 1.0])
    for finger in FINGERS:
        spec.add_sensor(name=CONTACT_SENSORS[finger], type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=FINGER_ROOT_BODIES[finger],
                        reftype=mujoco.mjtObj.mjOBJ_BODY, refname=OBJECT_BODY,
                        intprm=[3, 3, 1])  # data = found|force, reduce = netforce, num = 1
    return spec


def contact_sensor_addresses(model, fingers=FINGERS) -> np.ndarray:
    """(F,) sensordata address of each finger's contact sensor (:data:`CONTACT_SENSORS`: found,
    force xyz), -1 where the model has none (a test rig's finger ``f`` looks for ``contact_f``)."""
    names = [model.sensor(i).name for i in range(model.nsensor)]
    adr = np.full(len(fingers), -1)
    for k, finger in enumerate(fingers):
        name = CONTACT_SENSORS.get(finger, f"contact_{finger}")
        if name in names:
            adr[k] = int(model.sensor_adr[names.index(name)])
    return adr


def contact_sensor_force_n(sensordata: np.ndarray, adr: np.ndarray) -> np.ndarray:
    """(..., F) N: the magnitude of each finger's net contact force on the object, from sensordata
    (..., nsensor) at the sensors' addresses ``adr`` (F,) (:func:`contact_sensor_addresses`)."""
    idx = np.asarray(adr)[:, None] + np.arange(1, 4)
    return np.linalg.norm(np.asarray(sensordata)[..., idx], axis=-1)


def contact_dimension(sim_cfg) -> int:
    """MuJoCo condim of hand-object contacts: 3 (point contact with friction, the model E_fc plans
    with) when ``torsional_friction`` is 0, 4 with torsional friction, 6 with rolling friction too."""
    if float(sim_cfg["rolling_friction"]) > 0:
        return 6
    return 4 if float(sim_cfg["torsional_friction"]) > 0 else 3


def subtree_body_ids(model, root: int) -> list[int]:
    """Body ids of ``root`` and everything below it in a compiled model, in model order (MuJoCo
    numbers every parent before its children)."""
    bodies = [int(root)]
    members = {int(root)}
    for b in range(int(root) + 1, model.nbody):
        if int(model.body_parentid[b]) in members:
            bodies.append(b)
            members.add(b)
    return bodies


def colliding_geoms(model, bodies) -> list[int]:
    """Geom ids on ``bodies`` that take part in collisions (contype or conaffinity set)."""
    on = np.isin(model.geom_bodyid, list(bodies))
    return [g for g in np.flatnonzero(on) if model.geom_contype[g] or model.geom_conaffinity[g]]


def _subtree_geoms(body) -> list:
    geoms = list(body.geoms)
    for child in body.bodies:
        geoms += _subtree_geoms(child)
    return geoms


# -- poses ----------------------------------------------------------------------------------------

def rotation_from_r6d(r6d):
    """Rotation matrices from 6D vectors by Gram-Schmidt.

    Parameters
    ----------
    r6d : (..., 6) numpy array or torch tensor: (a1, a2), the wanted first and second columns.

    Returns
    -------
    (..., 3, 3) rotation with columns b1 = a1/|a1|, b2 = the unit part of a2 orthogonal to b1,
    b3 = b1 x b2. Same array type as the input.
    """
    if isinstance(r6d, np.ndarray):
        a1, a2 = r6d[..., :3], r6d[..., 3:]
        b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
        b2 = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
        b2 = b2 / np.linalg.norm(b2, axis=-1, keepdims=True)
        return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)
    import torch

    a1, a2 = r6d[..., :3], r6d[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


def r6d_from_rotation(rotation):
    """(..., 3, 3) rotation -> (..., 6) r6d = first two columns (numpy or torch)."""
    return np.concatenate([rotation[..., :, 0], rotation[..., :, 1]], axis=-1) \
        if isinstance(rotation, np.ndarray) else \
        __import__("torch").cat([rotation[..., :, 0], rotation[..., :, 1]], dim=-1)


def pose_matrix(t_m, r6d) -> np.ndarray:
    """(4, 4) homogeneous transform object <- hand root from t_m (3,) metres and r6d (6,)."""
    pose = np.eye(4)
    pose[:3, :3] = rotation_from_r6d(np.asarray(r6d, dtype=np.float64))
    pose[:3, 3] = np.asarray(t_m, dtype=np.float64)
    return pose


def joint_qpos_addresses(model) -> np.ndarray:
    """(24,) int: qpos addresses of :data:`JOINT_NAMES` in a model holding the hand."""
    return np.array([model.jnt_qposadr[model.joint(name).id] for name in JOINT_NAMES])


def joint_dof_addresses(model) -> np.ndarray:
    """(24,) int: qvel/dof addresses of :data:`JOINT_NAMES`."""
    return np.array([model.jnt_dofadr[model.joint(name).id] for name in JOINT_NAMES])


def actuator_targets(model, theta_rad) -> np.ndarray:
    """(..., nu) position-actuator targets holding the hand at theta_rad (..., 24) radians.

    Each actuator drives one joint (the J1 actuators drive J1; J0 follows by its tendon). Targets
    are clipped to the actuators' ctrlrange; actuators that drive no hand joint get 0.
    """
    actuators, joints = _joint_actuators(model)
    theta = np.asarray(theta_rad, dtype=np.float64)
    ctrl = np.zeros(theta.shape[:-1] + (model.nu,))
    ctrl[..., actuators] = theta[..., joints]
    return np.clip(ctrl, model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])


_JOINT_ACTUATORS = weakref.WeakKeyDictionary()   # model -> _joint_actuators(model)


def _joint_actuators(model) -> tuple[np.ndarray, np.ndarray]:
    """(actuator ids, their joints' indices into JOINT_NAMES) of the model's joint actuators,
    computed once per model (control loops call actuator_targets every tick)."""
    import mujoco

    cached = _JOINT_ACTUATORS.get(model)
    if cached is None:
        index = {model.joint(name).id: i for i, name in enumerate(JOINT_NAMES)}
        pairs = [(a, index[model.actuator_trnid[a, 0]]) for a in range(model.nu)
                 if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[a, 0] in index]
        cached = (np.array([a for a, _ in pairs], int), np.array([j for _, j in pairs], int))
        _JOINT_ACTUATORS[model] = cached
    return cached


def servo_gains(model) -> np.ndarray:
    """(24,) N m/rad: the position gain kp of the actuator driving each of :data:`JOINT_NAMES`
    (0 for a joint without one: the J0s, which follow J1 by their tendon)."""
    actuators, joints = _joint_actuators(model)
    gains = np.zeros(len(JOINT_NAMES))
    gains[joints] = model.actuator_gainprm[actuators, 0]
    return gains


def weld_root_to_mocap(spec, solref) -> None:
    """Make the hand root a dynamic body that follows a mocap target through a weld constraint.

    A mocap body moves kinematically: MuJoCo gives it zero velocity, so a hand hanging from one
    and moved by it slides through contacts that friction never sees (friction acts on relative
    velocity). Lifting an object needs the hand to move dynamically: :data:`ROOT_BODY` gets a free
    joint (:data:`ROOT_FREE_JOINT`) and an equality weld to a new mocap body
    :data:`ROOT_TARGET_BODY`, ``solref`` = [timeconst_s, dampratio] (the weld's softness).
    :func:`set_grasp` places both.
    """
    import mujoco

    root = spec.body(ROOT_BODY)
    root.mocap = False
    root.add_freejoint(name=ROOT_FREE_JOINT)
    spec.worldbody.add_body(name=ROOT_TARGET_BODY, mocap=True)
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=ROOT_BODY, name2=ROOT_TARGET_BODY, solref=[float(v) for v in solref])
    # anchor 0, relative pose identity (root frame = target frame), torque scale 1; left at its
    # default, MuJoCo would take the relative pose at qpos0, where the free root is not at the target
    weld.data = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])


def root_mocap_id(model) -> int:
    """The mocap index that positions the hand: the root's own, or its weld target's."""
    own = int(model.body_mocapid[model.body(ROOT_BODY).id])
    return own if own >= 0 else int(model.body_mocapid[model.body(ROOT_TARGET_BODY).id])


def set_grasp(model, data, t_m, r6d, theta_rad, forward: bool = True) -> None:
    """Place the hand at g = (t_m, r6d, theta_rad) in ``data`` and hold it there.

    Sets the mocap pose of :data:`ROOT_BODY` to (t_m, R(r6d)) -- world = object frame at the
    start of a grasp scene -- (with a welded dynamic root, :func:`weld_root_to_mocap`, the target's
    pose and the root's free joint, at rest), the 24 joint angles (velocities zeroed) and the
    position actuators' targets to theta_rad; then runs ``mj_forward`` (or, with ``forward``
    False, only ``mj_kinematics``: poses for planning, no contacts or constraint forces). The
    object's state is left as it is.
    """
    import mujoco

    mocap = root_mocap_id(model)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rotation_from_r6d(np.asarray(r6d, dtype=np.float64)).reshape(-1))
    data.mocap_pos[mocap] = np.asarray(t_m, dtype=np.float64)
    data.mocap_quat[mocap] = quat
    if int(model.body_mocapid[model.body(ROOT_BODY).id]) < 0:
        joint = model.joint(ROOT_FREE_JOINT)
        adr, dof = int(joint.qposadr[0]), int(joint.dofadr[0])
        data.qpos[adr:adr + 3] = np.asarray(t_m, dtype=np.float64)
        data.qpos[adr + 3:adr + 7] = quat
        data.qvel[dof:dof + 6] = 0.0
    data.qpos[joint_qpos_addresses(model)] = np.asarray(theta_rad, dtype=np.float64)
    data.qvel[joint_dof_addresses(model)] = 0.0
    data.ctrl[:] = actuator_targets(model, theta_rad)
    (mujoco.mj_forward if forward else mujoco.mj_kinematics)(model, data)


def contact_normal_forces(model, data, rows: np.ndarray) -> np.ndarray:
    """(N,) N: the normal forces of the contacts ``rows`` (indices into data.contact), as
    mj_contactForce gives them. With elliptic cones a contact's first constraint row is its
    normal force, read for all rows at once (an excluded contact, efc_address -1, carries none);
    pyramidal cones mix the normal into every edge: one call a contact."""
    import mujoco

    if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        address = data.contact.efc_address[rows]
        force = np.zeros(len(rows))
        active = address >= 0
        force[active] = data.efc_force[address[active]]
        return force
    wrench, force = np.zeros(6), np.empty(len(rows))
    for j, i in enumerate(rows):
        mujoco.mj_contactForce(model, data, int(i), wrench)
        force[j] = wrench[0]
    return force


def joint_limits(model) -> np.ndarray:
    """(24, 2) radians: [lower, upper] of :data:`JOINT_NAMES`."""
    return np.array([model.jnt_range[model.joint(n).id] for n in JOINT_NAMES], dtype=np.float64)


def coupled_j0(j1_rad, ratio: float, slack_rad: float):
    """J0 (radians, numpy array or torch tensor like j1_rad) where the J0-J1 tendon leaves it when
    J1's servo closes the finger: max(0, ratio * J1 - slack_rad), the extension end of the
    tendon's band (conf/hand coupling)."""
    return (ratio * j1_rad - slack_rad).clip(min=0.0)


def coupled_j0_slope(j1_rad, ratio: float, slack_rad: float):
    """d J0 / d J1 of :func:`coupled_j0` (numpy array or torch tensor like j1_rad): ratio, or 0
    where J0 rests at its limit."""
    return ratio * (ratio * j1_rad > slack_rad)


def coupled_indices(hand_cfg) -> tuple[np.ndarray, np.ndarray, float]:
    """(j0 (4,), j1 (4,), ratio): indices into JOINT_NAMES of each coupled J0 and its J1."""
    pairs = [(JOINT_NAMES.index(str(a)), JOINT_NAMES.index(str(b)))
             for a, b in hand_cfg["coupling"]["pairs"]]
    return (np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]),
            float(hand_cfg["coupling"]["ratio"]))


# -- batched kinematics ---------------------------------------------------------------------------

@dataclass
class HandGeoms:
    """The hand's collision primitives for analytic distances (all in their link frames).

    body (G,) int into HandKinematics bodies, pos (G,3) m, rot (G,3,3), kind (G,) 0 capsule / 1 box,
    size (G,3) m: capsule (radius, half-length, 0), box half-sizes; names (G,).
    """

    body: Any
    pos: Any
    rot: Any
    kind: Any
    size: Any
    names: list


class HandKinematics:
    """Batched forward kinematics of the hand, read from a compiled MuJoCo model (torch).

    ``forward(t (B,3), R (B,3,3), theta (B,24))`` returns body rotations (B,N,3,3) and positions
    (B,N,3) in the object frame for the N bodies of the hand subtree (``self.body_names``, model
    order, hand root first). Every body here has at most one hinge, as in the MJCF; a joint's anchor
    ``jnt_pos`` is honoured. Matches ``mj_kinematics`` to float precision (tests).
    """

    def __init__(self, model, hand_cfg, dtype=None, device="cpu"):
        import mujoco
        import torch

        self.dtype = dtype or torch.float32
        self.device = device
        root = model.body(str(hand_cfg["base"]["root_body"])).id
        bodies = subtree_body_ids(model, root)
        self.model_body_ids = bodies
        self.body_names = [model.body(b).name for b in bodies]
        local = {b: i for i, b in enumerate(bodies)}
        self.parent = [-1] + [local[int(model.body_parentid[b])] for b in bodies[1:]]
        joint_index = {model.joint(n).id: i for i, n in enumerate(JOINT_NAMES)}
        self.joint = []
        axes, anchors = [], []
        for b in bodies:
            jn = int(model.body_jntnum[b])
            if jn > 1:
                raise ValueError(f"body {model.body(b).name}: {jn} joints (expected at most one hinge)")
            j = int(model.body_jntadr[b]) if jn else -1
            if j >= 0 and model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"joint {model.joint(j).name}: not a hinge")
            self.joint.append(joint_index[j] if j >= 0 else -1)
            axes.append(model.jnt_axis[j] if j >= 0 else np.zeros(3))
            anchors.append(model.jnt_pos[j] if j >= 0 else np.zeros(3))
        quat_mat = np.empty((len(bodies), 9))
        for i, b in enumerate(bodies):
            mujoco.mju_quat2Mat(quat_mat[i], model.body_quat[b])
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=self.dtype, device=device)
        self.local_pos = t(model.body_pos[bodies])
        self.local_rot = t(quat_mat.reshape(-1, 3, 3))
        self.axis = t(np.array(axes))
        self.anchor = t(np.array(anchors))
        self.model = model
        self.hand_cfg = hand_cfg
        self.geoms = self._collision_geoms(model, local)
        self.site_body, self.site_pos = self._sites(model, local, [TIP_SITES[f] for f in FINGERS])
        self.finger_of_body = self._finger_groups(model, bodies)
        self.contacts = self._contact_candidates(model, hand_cfg["contacts"])
        self.keypoints = self._keypoints(model, hand_cfg["keypoints"])

    def _finger_groups(self, model, bodies) -> list[int]:
        """Index into FINGERS of the finger each hand body belongs to; -1 for palm, wrist, forearm."""
        roots = {model.body(FINGER_ROOT_BODIES[f]).id: i for i, f in enumerate(FINGERS)}
        groups = []
        for b in bodies:
            chain, finger = int(b), -1
            while chain > 0:
                if chain in roots:
                    finger = roots[chain]
                    break
                chain = int(model.body_parentid[chain])
            groups.append(finger)
        return groups

    def _contact_candidates(self, model, contacts_cfg) -> dict:
        """Contact candidate points on the finger pads (hand conf ``contacts``).

        Returns {"body": (C,) long, "local": (C,3) m in the link frame, "axis": (C,3) unit, the
        capsule's axis (proximal -> distal) in the link frame, "finger": (C,) long index into
        FINGERS}.
        """
        import torch

        names = list(self.body_names)
        body, local, axis, finger = [], [], [], []
        for f_index, f in enumerate(FINGERS):
            pad = np.asarray(contacts_cfg["pad_axis"][f], dtype=np.float64)
            for geom_name in contacts_cfg["links"][f]:
                g = model.geom(str(geom_name)).id
                rot = np.empty(9)
                _quat2mat(rot, model.geom_quat[g])
                rot = rot.reshape(3, 3)
                radius, half = model.geom_size[g, 0], model.geom_size[g, 1]
                pad_geom = rot.T @ pad
                for frac in contacts_cfg["fractions"]:
                    for angle in contacts_cfg["angles_deg"]:
                        a = np.deg2rad(float(angle))
                        c, s_ = np.cos(a), np.sin(a)
                        # turn the pad direction about the capsule axis (z of the geom)
                        direction = np.array([c * pad_geom[0] - s_ * pad_geom[1],
                                              s_ * pad_geom[0] + c * pad_geom[1], pad_geom[2]])
                        point = np.array([0.0, 0.0, -half + 2 * half * float(frac)]) + radius * direction
                        body.append(names.index(model.body(model.geom_bodyid[g]).name))
                        local.append(model.geom_pos[g] + rot @ point)
                        axis.append(rot[:, 2])
                        finger.append(f_index)
        as_float = lambda a: torch.as_tensor(np.array(a), dtype=self.dtype, device=self.device)
        return {"body": torch.as_tensor(body, device=self.device), "local": as_float(local),
                "axis": as_float(axis), "finger": torch.as_tensor(finger, device=self.device)}

    def _keypoints(self, model, keypoints_cfg) -> dict:
        """Penetration keypoint spheres (hand conf ``keypoints``) from the collision geoms.

        Returns {"body": (P,) long, "local": (P,3) m, "radius": (P,) m, "finger": (P,) long
        (-1 palm/wrist)}.
        """
        import torch

        spacing = float(keypoints_cfg["spacing_m"])
        skip = {str(n) for n in keypoints_cfg["skip"]}
        body, local, radius, finger = [], [], [], []
        for i, name in enumerate(self.geoms.names):
            if name in skip:
                continue
            b = int(self.geoms.body[i])
            pos = self.geoms.pos[i].cpu().numpy().astype(np.float64)
            rot = self.geoms.rot[i].cpu().numpy().astype(np.float64)
            size = self.geoms.size[i].cpu().numpy().astype(np.float64)
            if int(self.geoms.kind[i]) == 0:  # capsule: spheres along the axis
                n = int(np.ceil(2 * size[1] / spacing)) + 1
                pts = [np.array([0.0, 0.0, z]) for z in np.linspace(-size[1], size[1], n)]
                r = size[0]
            else:  # box: a grid over its two largest extents, radius = the smallest half-size
                thin = int(np.argmin(size))
                axes = [k for k in range(3) if k != thin]
                grids = [np.linspace(-size[k] + size[thin], size[k] - size[thin],
                                     max(1, int(np.ceil(2 * (size[k] - size[thin]) / spacing)) + 1))
                         for k in axes]
                pts = []
                for u in grids[0]:
                    for v in grids[1]:
                        p = np.zeros(3)
                        p[axes[0]], p[axes[1]] = u, v
                        pts.append(p)
                r = size[thin]
            for p in pts:
                body.append(b)
                local.append(pos + rot @ p)
                radius.append(r)
                finger.append(self.finger_of_body[b])
        t = lambda a, d=self.dtype: torch.as_tensor(np.asarray(a), dtype=d, device=self.device)
        return {"body": t(body, torch.long), "local": t(np.array(local)), "radius": t(radius),
                "finger": t(finger, torch.long)}

    def _sites(self, model, local, names):
        import torch

        ids = [model.site(n).id for n in names]
        body = torch.as_tensor([local[int(model.site_bodyid[i])] for i in ids], device=self.device)
        pos = torch.as_tensor(model.site_pos[ids], dtype=self.dtype, device=self.device)
        return body, pos

    def _collision_geoms(self, model, local) -> HandGeoms:
        import mujoco
        import torch

        rows = []
        for g in range(model.ngeom):
            b = int(model.geom_bodyid[g])
            if b not in local or model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
                continue
            kind = int(model.geom_type[g])
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            rot = rot.reshape(3, 3)
            pos = model.geom_pos[g].copy()
            if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                rows.append((local[b], pos, rot, 0, [model.geom_size[g, 0], model.geom_size[g, 1], 0.0],
                             model.geom(g).name))
            elif kind == mujoco.mjtGeom.mjGEOM_BOX:
                if model.geom_size[g].max() < 2e-3:  # the MJCF's 1 mm placeholder boxes
                    continue
                rows.append((local[b], pos, rot, 1, list(model.geom_size[g]), model.geom(g).name))
            elif kind == mujoco.mjtGeom.mjGEOM_MESH:
                # a mesh collides as its convex hull: bound it by its axis-aligned box (geom frame)
                aabb = model.geom_aabb[g]
                rows.append((local[b], pos + rot @ aabb[:3], rot, 1, list(aabb[3:]), model.geom(g).name))
        t = lambda a, d=self.dtype: torch.as_tensor(np.asarray(a), dtype=d, device=self.device)
        return HandGeoms(body=t([r[0] for r in rows], torch.long), pos=t([r[1] for r in rows]),
                         rot=t([r[2] for r in rows]), kind=t([r[3] for r in rows], torch.long),
                         size=t([r[4] for r in rows]), names=[r[5] for r in rows])

    def forward(self, t_m, rot, theta):
        """Body frames in the object frame.

        t_m (B,3) m, rot (B,3,3), theta (B,24) rad -> (R (B,N,3,3), p (B,N,3) m).
        """
        import torch

        rots, poss = [rot], [t_m]
        for i in range(1, len(self.body_names)):
            pr, pp = rots[self.parent[i]], poss[self.parent[i]]
            r_local = self.local_rot[i].expand(t_m.shape[0], 3, 3)
            p = pp + (pr @ self.local_pos[i].unsqueeze(-1)).squeeze(-1)
            j = self.joint[i]
            if j >= 0:
                hinge = _axis_angle(self.axis[i], theta[:, j])
                r_body = pr @ r_local
                offset = self.anchor[i] - (hinge @ self.anchor[i].unsqueeze(-1)).squeeze(-1)
                p = p + (r_body @ offset.unsqueeze(-1)).squeeze(-1)
                r = r_body @ hinge
            else:
                r = pr @ r_local
            rots.append(r)
            poss.append(p)
        return torch.stack(rots, dim=1), torch.stack(poss, dim=1)

    def tip_positions(self, frames):
        """(B,5,3) m: fingertip sites in FINGERS order from forward()'s frames."""
        rots, poss = frames
        r = rots[:, self.site_body]
        return poss[:, self.site_body] + (r @ self.site_pos.unsqueeze(-1)).squeeze(-1)

    def points_in_world(self, frames, body, local_pos):
        """Points fixed to bodies -> object frame: body (P,) long, local_pos (P,3) -> (B,P,3) m."""
        rots, poss = frames
        return poss[:, body] + (rots[:, body] @ local_pos.unsqueeze(-1)).squeeze(-1)


def _quat2mat(out, quat) -> None:
    import mujoco

    mujoco.mju_quat2Mat(out, quat)


def _axis_angle(axis, angle):
    """(B,3,3) rotations about a fixed unit axis (3,) by angle (B,) radians (Rodrigues)."""
    import torch

    k = torch.zeros(3, 3, dtype=axis.dtype, device=axis.device)
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -axis[2], axis[1], axis[2], -axis[0], -axis[1], axis[0]
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    return eye + s * k + (1 - c) * (k @ k)
