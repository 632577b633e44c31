"""Grip execution: pre-grasp, approach, adaptive impedance grip, lift and hold (paper §III-E, Exp. 2).

Reads   select:   selection.json (the pick named by ``grip.grasp``: index, t_m, r6d, theta_rad,
                  tip_pos_m, contact_point_m, contact_force_n)
        candidates: candidates.npz (the pick's planned contacts: their hand points contact_pos_m
                  and fingers contact_finger -- the contacts the validation squeezed -- and its
                  squeeze_theta_rad and wrap_target_rad: ``planned_slots``)
        forcemap: forcemap.usda (through ``forcemap.read_vertex_forces``: where each planned pad
                  touches the mesh and its normal there, F* by nearest vertex at every contact),
                  zones.json (``f_max_n``)
        asset:    collision.xml (the object as a free body), physics.json (mass, friction)
Writes  grip.mcap  every control step: per-finger force, admissible bound and ratio (JSON schema
                   ``graspsense.GripFingers``), fingertip and object poses (Foxglove PosesInFrame,
                   PoseInFrame, FrameTransforms); log time = simulated time
        grip.json  the summary of DESIGN §3 (peak forces, bounds, margin, violations, held,
                   success, f_hold with its inputs, feasible, saturated; each finger's first touch
                   and the ramp's and lift's start, s) with every setting used
        grip.png   fingertip force vectors coloured by f/F* (paper Fig. 4) and the force traces
Config  grip.* · hand.* · task.lambda

Steps (all in MuJoCo, world = object frame at the start, table z = 0):
1. scene: the Shadow Hand + the object free body (shadow_hand.grasp_scene_spec); the hand root is
   a free body welded to a mocap target (shadow_hand.weld_root_to_mocap: a mocap-driven hand has
   zero velocity for MuJoCo, and friction would never see it lift);
   the hand compensates its own weight (gravcomp), joint torques are clamped to the MJCF's actuator
   force ranges, and each finger gets a Cartesian impedance: three site actuators (normal + two
   tangents) between its tip site and a reference site on the palm -- MuJoCo evaluates them every
   physics step with implicit damping. The same model for every condition.
   Grip fingers are those holding a planned contact of the validation (candidates.npz, the pick's
   index); each is controlled at a site on its planned hand contact point (``control_points``).
2. pre-grasp + approach: s_0 = (t* - d a, r*, theta_open) -> s_T = (t*, r*, theta_pre), a = an
   approach axis (``approach.directions``); planner "straight-line-with-retreat": the straight line
   in (pose, joints) is checked with mj_collision at ``approach.samples`` configurations against
   object and table, trying axes, finger openings and retreat distances until one is free (none
   free: the shallowest; one that still passes deeper than ``approach.max_penetration_m`` is not
   run, grip.json says feasible: false and why); joint-space PD targets at
   ``approach.pd_rate_hz``. theta_pre = the validated grasp posture.
3. contact state every control step: per finger, its contact patches with the object (one per
   finger geom: the MuJoCo contacts between that geom and the object, normal forces from the
   constraint rows as mj_contactForce reads them: shadow_hand.contact_normal_forces), F* by
   nearest-vertex lookup at each contact, the patch's load sum_i f_i / F*_i (``patch_load``: f / F*
   on one surface; a pad on a rim bead and the wall under it loads each with its own force), the
   critical patch = the highest load.
4. guarded closing, then adaptive impedance per finger: each grip finger closes at
   ``closing.speed_m_s`` -- along the validation's own squeeze (joint targets theta_pre -> its
   squeeze target) or, without a plan, along its planned normal (servos on the IK); its contact
   sensor is read every physics step and the first touch switches it to the impedance
   m dx'' + d dx' + k dx = f - f_des along the contact normal, k = gamma F_tar / delta_max,
   d = 2 zeta sqrt(m k), m the finger's apparent mass; a light touch force until every grip finger
   touches, then a ramp to F_tar; the set-point depth integrates the measured force error (closed
   loop); the Cartesian target goes to joint commands by damped least-squares IK (mj_jacSite).
   F_tar per condition (DESIGN §6; adaptive: weights that balance force and torque at the planned
   contacts, scaled to lambda F* of the most loaded contact, and all together down to the finger
   force limits where one would exceed its own; the blind conditions clip each finger at its
   limit); the lift starts when the ramp has settled. An enveloping grasp (candidates.seat_wraps:
   palm and phalanges carry it) is gripped as it was seated and validated instead: every finger's
   joint servos close toward its closing targets over ``wrap.close_s``, at the condition's gain
   (``wrap_gain_factor``), and the lift follows ``squeeze.settle_s`` later.
5. lift and hold: the hand root rises ``lift.height_m``, then holds ``hold_s``; no weld and no
   scripted force on the object: it feels gravity and contacts only.
6. bookkeeping: window-averaged force and ratio per finger, violations, held, margin, f_hold.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import shadow_hand as sh
from .artifact_io import json_number
from .asset import GRAVITY_M_S2
from .candidates import enveloping_rows
from .errors import UserError, check_choice, check_integer, check_ranges
from .symmetry import plane_basis
from .task import check_lambda
from .workflow import Context, Stage

STAGE = Stage(name="grip", reads=("select", "candidates", "forcemap", "asset"),
              config=("grip", "hand", "task.lambda"), code_version=25, writes=("grip.mcap", "grip.json", "grip.png"),
              model_files=sh.hand_model_files)

CONDITIONS = ("adaptive", "nominal", "under", "over")
GRASPS = ("ours", "baseline")
#: ``grip.sim.integrator`` names -> MuJoCo's mjtIntegrator members.
INTEGRATORS = {"implicitfast": "mjINT_IMPLICITFAST", "implicit": "mjINT_IMPLICIT", "euler": "mjINT_EULER",
               "rk4": "mjINT_RK4"}
#: ``grip.approach.directions`` names (:func:`approach_axes`).
APPROACH_DIRECTIONS = ("contacts", "radial", "down")
APPROACH_PLANNERS = ("straight-line-with-retreat",)   # the one plan_approach runs
# Settings a simulated episode divides by or runs for (> 0) and those that may be 0 (>= 0): a
# zero rate or duration would end in a ZeroDivisionError after the upstream stages have run
POSITIVE_KEYS = ("control_rate_hz", "lift.height_m", "lift.duration_s", "violation_window_s",
                 "targets.nominal_force_n", "targets.under_factor", "targets.over_factor",
                 "targets.adaptive_share_cap", "targets.force_limit_fraction",
                 "impedance.gamma", "impedance.delta_max_m", "impedance.integral_time_s",
                 "impedance.depth_limit_factor", "closing.speed_m_s", "closing.travel_m",
                 "closing.timeout_s", "held.slip_threshold_m", "held.safety_factor",
                 "approach.duration_s", "approach.pd_rate_hz")
NON_NEGATIVE_KEYS = ("hold_s", "impedance.zeta", "impedance.tangential_stiffness_n_per_m",
                     "impedance.tangential_zeta", "impedance.ramp_s", "impedance.posture_kp_nm_per_rad",
                     "impedance.posture_kv_nms_per_rad", "impedance.ik_damping_m", "touch.force_n",
                     "wrap.close_s", "squeeze.settle_s", "squeeze.timeout_s", "contact.min_force_n",
                     "contact.planned_tolerance_m", "approach.settle_s", "approach.kp_nm_per_rad",
                     "approach.kv_nms_per_rad")
PLANNER_POSITIVE_KEYS = ("sim.timestep_s", "sim.impratio")
PLANNER_NON_NEGATIVE_KEYS = ("approach.clearance_m", "approach.collision_tolerance_m",
                             "approach.max_penetration_m", "sim.torsional_friction",
                             "sim.rolling_friction", "sim.table_friction")
#: Peak acceleration of a minimum-jerk move of length h in time T is MINJERK_PEAK_ACCEL * h / T^2.
MINJERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)
PHASES = ("settle", "approach", "squeeze", "lift", "hold")
FINGERS_TOPIC, TIPS_TOPIC, OBJECT_TOPIC, TF_TOPIC = "/grip/fingers", "/grip/tips", "/grip/object", "/tf"


def run(ctx: Context) -> dict:
    cfg, hand_cfg = ctx.cfg.grip, ctx.cfg.hand
    lam = check_config(cfg, ctx.cfg.task)
    selection = json.loads(ctx.input("select", "selection.json").read_text())
    physics = json.loads(ctx.input("asset", "physics.json").read_text())
    episode = prepare_episode(ctx, selection, physics, lam)
    if isinstance(episode, str):
        return write_unavailable(ctx.out, cfg, lam, episode)
    trace = simulate(episode.model, episode.data, episode.index, episode.grasp, episode.approach,
                     episode.targets, episode.forcemap, cfg)
    summary = summarize(trace, cfg)
    write_mcap(ctx.out / "grip.mcap", trace)
    draw_picture(ctx.out / "grip.png", trace, episode.forcemap, summary, cfg)
    record = grip_record(summary, episode.approach, episode.targets, episode.f_hold, physics, selection, lam,
                         cfg, hand_cfg)
    if episode.grasp.wrap_target is not None:  # an enveloping grasp: joint servos, not pad impedance
        record["controller"] = "wrap: every finger's joint servos close toward the seated grasp's targets"
        record["wrap_servo_factor"] = [float(v) for v in wrap_gain_factor(episode.targets, len(sh.FINGERS), cfg)]
    else:
        record["controller"] = "fingertip Cartesian impedance"
    (ctx.out / "grip.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    return result_record(record)


@dataclass
class Episode:
    """Everything ``simulate`` needs for the pick named by ``grip.grasp`` (steps 1, 2 and 4)."""

    model: object
    data: object
    index: "SceneIndex"
    grasp: "Grasp"
    approach: "Approach"
    targets: "Targets"
    forcemap: "ForceMap"
    f_hold: dict


def prepare_episode(ctx: Context, selection: dict, physics: dict, lam: float,
                    forcemap: "ForceMap | None" = None) -> "Episode | str":
    """Scene, grasp, approach plan and targets of the pick; the reason (str) when there is no pick.
    forcemap: the run's map where the caller has it already (a benchmark gripping many picks of
    one run), read from forcemap.usda otherwise."""
    cfg, hand_cfg = ctx.cfg.grip, ctx.cfg.hand
    pick = selection.get(str(cfg.grasp))
    if pick is None:
        return selection.get("error") or f"selection.json has no {cfg.grasp!r} pick"
    zones = json.loads(ctx.input("forcemap", "zones.json").read_text())
    if forcemap is None:
        forcemap = ForceMap.from_usda(ctx.input("forcemap", "forcemap.usda"))
    model, data, index, grasp, approach = plan_pick(ctx.input("asset", "collision.xml"), physics, hand_cfg,
                                                    cfg, forcemap, ctx.input("candidates", "candidates.npz"), pick)
    blocked = approach_blocked(approach, float(cfg.approach.max_penetration_m))
    if blocked:
        return blocked
    f_hold = holding_force(physics, grasp, model, cfg)
    targets = grip_targets(str(cfg.condition), lam, grasp, forcemap.f_max(zones),
                           finger_force_limits(model, index, grasp, approach), f_hold, cfg)
    return Episode(model, data, index, grasp, approach, targets, forcemap, f_hold)


def plan_pick(collision_xml: Path, physics: dict, hand_cfg, cfg, forcemap: "ForceMap", npz_path: Path,
              pick: dict) -> tuple:
    """(model, data, SceneIndex, Grasp, Approach): the grip scene of one pick (a selection.json
    record), its grasp with the validation's planned contacts and the planned approach. select
    runs it on the grasps it would pick (``select.approach_check``), so both use the one planner.
    Of the grip config it reads sim, the approach keys of ``select.APPROACH_PLANNER_KEYS``,
    contact.planned_tolerance_m and impedance.ik_damping_m: select's cache key holds exactly
    those, so a new key read here goes there too, and a change of what this returns bumps
    select's code_version as well as this stage's."""
    slots = planned_slots(npz_path, pick)
    points = control_points(collision_xml, physics, hand_cfg, cfg, pick, slots, forcemap)
    model, data, index = build_scene(collision_xml, physics, hand_cfg, cfg, points)
    grasp = Grasp.from_plan(pick, slots, points, forcemap, cfg)
    return model, data, index, grasp, plan_approach(model, index, grasp, hand_cfg, cfg)


def check(cfg) -> None:
    """The stage's config view (grip, hand, task.lambda) -> UserError (:func:`check_config`)."""
    check_config(cfg.grip, cfg.task)


def check_config(cfg, task) -> float:
    """lambda from the task; UserError for a condition, grasp or planner setting the stage does not
    know (:func:`check_planner_config`), or a duration, rate, gain or threshold out of its range."""
    check_choice("grip.condition", cfg.condition, CONDITIONS)
    check_choice("grip.grasp", cfg.grasp, GRASPS)
    check_planner_config(cfg)
    check_ranges(cfg, "grip", POSITIVE_KEYS, NON_NEGATIVE_KEYS,
                 ("targets.adaptive_share_cap", "targets.force_limit_fraction", "held.min_lift_fraction"))
    return check_lambda(task.get("lambda") if task is not None else None)


def check_planner_config(cfg) -> None:
    """UserError for a setting of the scene and approach planner (:func:`plan_pick`) that no pick
    could run with. select calls it before its approach check, which counts a UserError raised
    while planning one pick as that pick's refusal, so a bad setting is reported here instead."""
    check_choice("grip.sim.integrator", cfg.sim.integrator, INTEGRATORS)
    check_choice("grip.sim.cone", cfg.sim.cone, sh.CONES)
    check_choice("grip.approach.planner", cfg.approach.planner, APPROACH_PLANNERS)
    check_integer("grip.approach.samples", cfg.approach.samples, 2)      # both ends of the line
    check_integer("grip.approach.ik_iterations", cfg.approach.ik_iterations, 0)
    check_ranges(cfg, "grip", PLANNER_POSITIVE_KEYS, PLANNER_NON_NEGATIVE_KEYS)
    directions = list(cfg.approach.directions)
    if not directions or any(str(d) not in APPROACH_DIRECTIONS for d in directions):
        raise UserError(f"grip.approach.directions={directions}: expected a non-empty list of "
                        f"{', '.join(APPROACH_DIRECTIONS)}")
    for key in ("retreat_m", "open_fractions"):
        if not list(cfg.approach[key]):
            raise UserError(f"grip.approach.{key}=[]: expected at least one value")


# -- inputs --------------------------------------------------------------------------------------

@dataclass
class ForceMap:
    """The admissible force F* at every vertex of the object (object frame), nearest-vertex lookup.

    points_m (V, 3) metres, faces (F, 3), force_n (V,) newtons.
    """

    points_m: np.ndarray
    faces: np.ndarray
    force_n: np.ndarray
    tree: object = field(repr=False, default=None)
    mesh: object = field(repr=False, default=None)

    @classmethod
    def from_usda(cls, path: Path) -> "ForceMap":
        from .forcemap import read_vertex_forces

        points, faces, force = read_vertex_forces(path)
        return cls.from_arrays(points, faces, force)

    @classmethod
    def from_arrays(cls, points_m, faces, force_n, mesh=None) -> "ForceMap":
        """mesh: the trimesh of points_m and faces where the caller has it (select's surface);
        built on first use by :meth:`touch` otherwise."""
        from scipy.spatial import cKDTree

        points = np.asarray(points_m, np.float64)
        return cls(points, np.asarray(faces, np.int64), np.asarray(force_n, np.float64), cKDTree(points), mesh)

    def bound(self, points_obj_m: np.ndarray) -> np.ndarray:
        """(N, 3) object-frame points -> (N,) F* at the nearest vertex, newtons."""
        _, idx = self.tree.query(np.asarray(points_obj_m, np.float64).reshape(-1, 3))
        return self.force_n[idx]

    def touch(self, points_obj_m: np.ndarray, facing_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) object-frame points near the surface (pads) and (N, 3) the fingertip sites on the
        fingers' side -> ((N, 3) their closest surface points, (N, 3) the unit outward normals
        there), as select locates a planned contact (``select.locate_contacts`` on the map's mesh)."""
        import trimesh

        from .select import locate_contacts

        if self.mesh is None:
            self.mesh = trimesh.Trimesh(self.points_m, self.faces, process=False)
        shape = lambda a: np.asarray(a, np.float64).reshape(1, -1, 3)
        located = locate_contacts(self.mesh, shape(points_obj_m), math.inf, facing_m=shape(facing_m))
        return located.point_m[0], located.normal_out[0]

    def f_max(self, zones: dict) -> float:
        """F_max: zones.json's f_max_n, else the largest force of the map."""
        value = zones.get("f_max_n")
        return float(value) if value is not None else float(self.force_n.max())


@dataclass
class Grasp:
    """The grasp to execute, object frame: pose (4, 4), theta (24,), planned tips and contacts.

    tip_m (5, 3) planned tip sites (a planned grasp: its pad points), contact_m (5, 3) planned
    contact points (nan off contact), normal_in (5, 3) unit into the object (a planned grasp: the
    map's inward normal at the contact; else tip -> contact), grip (5,) bool fingers that grip,
    planned_bound_n (5,) F* there (nan off contact): a planned grasp's by the map's nearest vertex
    (ForceMap.bound, the lookup of every contact in the episode), a pick without a plan's as
    select found it (barycentric).
    """

    pose: np.ndarray
    theta: np.ndarray
    tip_m: np.ndarray
    contact_m: np.ndarray
    normal_in: np.ndarray
    grip: np.ndarray
    planned_bound_n: np.ndarray
    index: int | None
    planned: bool = False   # from the validation's planned contacts: theta is the pre-contact posture
    squeeze_theta: np.ndarray = None   # (24,) the validation's squeeze target (reach), if planned
    wrap_target: np.ndarray = None     # (24,) an enveloping grasp's closing targets (candidates.seat_wraps)

    @classmethod
    def from_pick(cls, pick: dict, cfg) -> "Grasp":
        tips = np.asarray(pick["tip_pos_m"], np.float64).reshape(len(sh.FINGERS), 3)
        raw = pick.get("contact_point_m") or [None] * len(sh.FINGERS)
        contact = np.array([[np.nan] * 3 if p is None else p for p in raw], np.float64)
        offset = contact - tips
        dist = np.linalg.norm(offset, axis=1)
        grip = np.isfinite(dist) & (dist <= float(cfg.contact.planned_tolerance_m)) & (dist > 0)
        normal = np.where(grip[:, None], offset / np.where(dist > 0, dist, 1.0)[:, None], np.nan)
        forces = pick.get("contact_force_n") or [None] * len(sh.FINGERS)
        bound = np.array([np.nan if f is None else float(f) for f in forces])
        if not grip.any():
            raise UserError(f"selection.json pick (candidate {pick.get('index')}) has no fingertip within "
                            f"grip.contact.planned_tolerance_m={cfg.contact.planned_tolerance_m} of "
                            "its contact points (expected a grasp with contacts)")
        return cls(sh.pose_matrix(pick["t_m"], pick["r6d"]), np.asarray(pick["theta_rad"], np.float64),
                   tips, contact, normal, grip, bound, pick.get("index"))

    @classmethod
    def from_plan(cls, pick: dict, slots: dict | None, points: dict, forcemap: "ForceMap", cfg) -> "Grasp":
        """The grasp with the validation's planned contacts (candidates.npz): every finger that holds
        a planned contact grips, its control point the planned hand point (``control_points``),
        its normal the map's (inward) where that point touches it, its F* the map's there.
        Without planned contacts (no index), the pick's fingertips within tolerance (``from_pick``)."""
        if slots is None or not points:
            return cls.from_pick(pick, cfg)
        n_f = len(sh.FINGERS)
        tips = np.asarray(pick["tip_pos_m"], np.float64).reshape(n_f, 3).copy()
        contact = np.full((n_f, 3), np.nan)
        normal = np.full((n_f, 3), np.nan)
        grip = np.zeros(n_f, bool)
        for k, point in points.items():
            tips[k] = point["hand_m"]
            contact[k] = point["surface_m"]
            normal[k] = -point["normal_out"]
            grip[k] = True
        bound = np.full(n_f, np.nan)
        bound[grip] = forcemap.bound(contact[grip])
        return cls(sh.pose_matrix(pick["t_m"], pick["r6d"]), np.asarray(pick["theta_rad"], np.float64),
                   tips, contact, normal, grip, bound, pick.get("index"), planned=True,
                   squeeze_theta=slots.get("squeeze_theta_rad"), wrap_target=slots.get("wrap_target_rad"))


def planned_slots(npz_path: Path, pick: dict) -> dict | None:
    """The pick's planned contacts from candidates.npz (object frame): pos_m (S, 3) hand points
    (contact_pos_m), finger (S,) finger index (contact_finger (K, S)), squeeze_theta_rad (24,) the
    validation's squeeze target (None without it), wrap_target_rad (24,) an enveloping grasp's
    closing targets (None otherwise); None when the pick has no candidate index or the file lacks
    the plan -- the same arrays, and the same test for them, as select's (``select.PLAN_KEYS``)."""
    from .select import PLAN_KEYS

    index = pick.get("index")
    if index is None:
        return None
    with np.load(npz_path) as npz:
        if not all(k in npz.files for k in PLAN_KEYS) or np.asarray(npz["contact_finger"]).ndim != 2:
            return None
        i = int(index)
        finger = np.asarray(npz["contact_finger"])
        reach = (np.asarray(npz["squeeze_theta_rad"][i], np.float64) if "squeeze_theta_rad" in npz.files
                 else None)
        wrap = (np.asarray(npz["wrap_target_rad"][i], np.float64) if "wrap_target_rad" in npz.files
                else np.full(24, np.nan))
        return {"squeeze_theta_rad": reach, "wrap_target_rad": wrap if enveloping_rows(wrap) else None,
                "pos_m": np.asarray(npz["contact_pos_m"][i], np.float64).reshape(-1, 3),
                "finger": finger[i].astype(int).reshape(-1)}


def control_points(collision_xml: Path, physics: dict, hand_cfg, cfg, pick: dict, slots: dict | None,
                   forcemap: "ForceMap") -> dict:
    """Per finger with planned contacts, the point of the hand that closes on the object.

    The hand is placed at the grasp (t, r, theta) in a scratch scene; each planned contact is
    attributed to the link of its finger whose collision geom is nearest; per finger the most distal
    such link keeps its contacts (their mean hand point). Where that point touches the object is
    its closest point on the force map's mesh, with the mesh's normal there (``ForceMap.touch``,
    select's location of the same contact), not the plan's own surface point and normal: the
    optimiser's normals are smoothed over 3 mm, 16 deg off a 1 mm rim bead's in the median and
    55 deg at the 90th percentile, and a pad pressed that far off the normal slides on the bead
    (friction cone 14 deg on PET). Returns {finger index: {"body": name, "local_m" (3,) in the
    body frame, "hand_m" (3,), "surface_m" (3,), "normal_out" (3,) unit, object frame}}; {}
    without slots.
    """
    import mujoco

    if slots is None or len(slots["finger"]) == 0:
        return {}
    model = sh.compile_scene(sh.grasp_scene_spec(collision_xml, physics, hand_cfg, cfg.sim))
    data = mujoco.MjData(model)
    sh.set_grasp(model, data, pick["t_m"], pick["r6d"], pick["theta_rad"])
    mujoco.mj_kinematics(model, data)
    points = {}
    for k, finger in enumerate(sh.FINGERS):
        mine = np.flatnonzero(slots["finger"] == k)
        if len(mine) == 0:
            continue
        geoms = sh.colliding_geoms(model, sh.subtree_body_ids(model, model.body(sh.FINGER_ROOT_BODIES[finger]).id))
        owner = np.array([model.geom_bodyid[min(geoms, key=lambda g: _geom_distance(model, data, g, p))]
                          for p in slots["pos_m"][mine]])
        distal = int(owner.max())
        keep = mine[owner == distal]
        hand = slots["pos_m"][keep].mean(axis=0)
        rot, pos = data.xmat[distal].reshape(3, 3), data.xpos[distal]
        points[k] = {"body": model.body(distal).name, "local_m": (hand - pos) @ rot, "hand_m": hand}
    if points:
        fingers = sorted(points)
        tips = np.asarray(pick["tip_pos_m"], np.float64).reshape(len(sh.FINGERS), 3)
        surface, normal = forcemap.touch(np.array([points[k]["hand_m"] for k in fingers]), tips[fingers])
        for k, s_m, n in zip(fingers, surface, normal):
            points[k].update(surface_m=s_m, normal_out=n)
    return points


def _geom_distance(model, data, geom: int, point_w: np.ndarray) -> float:
    """Distance (m) from a world point to a geom's surface: exact for spheres, capsules and boxes,
    the bounding sphere otherwise (negative inside)."""
    import mujoco

    local = (point_w - data.geom_xpos[geom]) @ data.geom_xmat[geom].reshape(3, 3)
    size = model.geom_size[geom]
    kind = model.geom_type[geom]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(np.linalg.norm(local) - size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = np.array([0.0, 0.0, np.clip(local[2], -size[1], size[1])])
        return float(np.linalg.norm(local - axis) - size[0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        q = np.abs(local) - size
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
    return float(np.linalg.norm(local) - model.geom_rbound[geom])


# -- 1. scene ------------------------------------------------------------------------------------

@dataclass
class SceneIndex:
    """Ids in a compiled grip scene, per finger in ``fingers`` order.

    tip_site (F,) the controlled point of each finger (its planned contact point or fingertip),
    ref_site (F,), imp_act (F, 3) actuators [tangent 1, tangent 2, normal];
    finger_dof / finger_qpos: per finger the hinge dofs and qpos addresses (arrays);
    posture_act / posture_qpos: per finger its joint actuators and their joints' qpos addresses;
    coupled: per finger {dof index position of J0: position of J1} pairs with ``ratio`` and
    ``slack_rad`` (``shadow_hand.coupled_j0``);
    geom_finger (ngeom,) finger of each geom or -1; geom_object (ngeom,) bool;
    palm_body, object_body, object_qpos (7 addresses), root_mocap (or -1).
    """

    fingers: tuple
    tip_site: np.ndarray
    ref_site: np.ndarray
    imp_act: np.ndarray
    finger_dof: list
    finger_qpos: list
    posture_act: list
    posture_qpos: list
    coupled: list
    ratio: float
    slack_rad: float
    geom_finger: np.ndarray
    geom_object: np.ndarray
    palm_body: int
    object_body: int
    object_qpos: np.ndarray
    root_mocap: int
    approach_act: np.ndarray   # every joint actuator of the hand (the PD of the approach)
    fingertip_site: np.ndarray = None   # (F,) the fingertip sites logged (default: tip_site)


def build_scene(collision_xml: Path, physics: dict, hand_cfg, cfg, points: dict | None = None):
    """(model, data, SceneIndex): the hand, the object and the table, ready for torque-level grip.

    ``points`` (``control_points``): a finger with a planned contact is controlled at a site
    ``grip_pt_<finger>`` on its planned contact point; the others at their fingertip sites.
    """
    import mujoco

    points = points or {}
    spec = sh.grasp_scene_spec(collision_xml, physics, hand_cfg, cfg.sim)
    control_sites = []
    for k, finger in enumerate(sh.FINGERS):
        if k in points:
            spec.body(points[k]["body"]).add_site(name=f"grip_pt_{finger}", pos=list(points[k]["local_m"]),
                                                  size=[0.002, 0.0, 0.0], group=5)
            control_sites.append(f"grip_pt_{finger}")
        else:
            control_sites.append(sh.TIP_SITES[finger])
    spec.option.integrator = getattr(mujoco.mjtIntegrator,
                                     INTEGRATORS[check_choice("grip.sim.integrator", cfg.sim.integrator, INTEGRATORS)])
    hand_bodies = _subtree_names(spec.body(str(hand_cfg.base.root_body)))
    sh.weld_root_to_mocap(spec, cfg.sim.root_weld_solref)
    compensate_gravity(spec, hand_bodies)
    clamp_joint_torques(spec)
    add_impedance_actuators(spec, "robot0:palm", control_sites, sh.FINGERS)
    model = sh.compile_scene(spec)
    data = mujoco.MjData(model)
    index = index_scene(model, sh.FINGERS, control_sites,
                        [sh.FINGER_ROOT_BODIES[f] for f in sh.FINGERS], "robot0:palm", sh.OBJECT_BODY,
                        str(hand_cfg.base.root_body),
                        coupling=(*sh.coupled_indices(hand_cfg), float(hand_cfg.coupling.slack_rad)))
    index.fingertip_site = np.array([model.site(sh.TIP_SITES[f]).id for f in sh.FINGERS])
    return model, data, index


def _subtree_names(body) -> list[str]:
    names = [body.name]
    for child in body.bodies:
        names += _subtree_names(child)
    return names


def compensate_gravity(spec, body_names) -> None:
    """The hand carries its own weight (gravcomp = 1), as a torque-controlled hand's controller does."""
    for name in body_names:
        spec.body(name).gravcomp = 1.0


def clamp_joint_torques(spec) -> None:
    """Clamp the total actuator torque at each hinge to its MJCF actuator's force range.

    A joint without an actuator of its own (J0, driven with J1 through a tendon) takes the range of
    the actuator of the other joint of its coupling tendon. The impedance's site actuators add to the
    same joints, so the hand never exceeds its own torque limits (saturation is physical).
    """
    import mujoco

    limits = {}
    for act in spec.actuators:
        if act.trntype == mujoco.mjtTrn.mjTRN_JOINT and act.forcelimited:
            limits[act.target] = float(max(abs(act.forcerange[0]), abs(act.forcerange[1])))
    for joint in spec.joints:
        name = joint.name
        if joint.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        limit = limits.get(name)
        if limit is None and name.endswith("J0"):
            limit = limits.get(name[:-1] + "1")
        if limit is None:
            continue
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-limit, limit]


def add_impedance_actuators(spec, ref_body: str, tip_sites: list[str], fingers) -> None:
    """Per finger a reference site on ``ref_body`` and three site actuators tip -> reference.

    Actuator ``grip_<finger>_<axis>`` (axis t1, t2, n = the reference site's x, y, z) is a spring-
    damper k (ctrl - length) - d velocity along that axis of the reference site's frame: a Cartesian
    impedance evaluated by MuJoCo every physics step (gains set at run time, 0 until the grip).
    """
    import mujoco

    body = spec.body(ref_body)
    for finger, tip in zip(fingers, tip_sites):
        body.add_site(name=f"grip_ref_{finger}", pos=[0.0, 0.0, 0.0], size=[0.002, 0.0, 0.0],
                      rgba=[1.0, 0.2, 0.2, 0.0], group=5)
        for axis, gear in zip(("t1", "t2", "n"), np.eye(3)):
            spec.add_actuator(name=f"grip_{finger}_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE,
                              target=tip, refsite=f"grip_ref_{finger}",
                              gear=[*gear.tolist(), 0.0, 0.0, 0.0],
                              gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[0.0] * 10,
                              biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0.0] * 10,
                              ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE)


def index_scene(model, fingers, tip_sites, finger_roots, palm_body: str, object_body: str,
                root_body: str | None = None, coupling=None) -> SceneIndex:
    """Resolve the ids the controller needs (works for the Shadow Hand and for test rigs).

    coupling: (j0 (4,), j1 (4,) indices into JOINT_NAMES, ratio, slack_rad) of the J0-J1 tendons
    (``shadow_hand.coupled_indices`` and conf/hand ``coupling.slack_rad``), None for a rig without."""
    import mujoco

    joint_names = [model.joint(j).name for j in range(model.njnt)]
    dof_of = {name: int(model.jnt_dofadr[j]) for j, name in enumerate(joint_names)}
    geom_finger = np.full(model.ngeom, -1)
    finger_dof, finger_qpos, posture_act, posture_qpos, coupled = [], [], [], [], []
    j0_j1 = []
    if coupling is not None:
        j0, j1, ratio, slack_rad = coupling
        j0_j1 = [(sh.JOINT_NAMES[a], sh.JOINT_NAMES[b]) for a, b in zip(j0, j1)]
    else:
        ratio, slack_rad = 1.0, 0.0
    for k, root in enumerate(finger_roots):
        bodies = sh.subtree_body_ids(model, model.body(root).id)
        joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] in bodies
                  and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        finger_dof.append(np.array([model.jnt_dofadr[j] for j in joints], int))
        finger_qpos.append(np.array([model.jnt_qposadr[j] for j in joints], int))
        acts = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                and model.actuator_trnid[a, 0] in joints]
        posture_act.append(np.array(acts, int))
        posture_qpos.append(np.array([model.jnt_qposadr[model.actuator_trnid[a, 0]] for a in acts], int))
        dofs = list(finger_dof[-1])
        coupled.append({dofs.index(dof_of[a]): dofs.index(dof_of[b]) for a, b in j0_j1
                        if a in dof_of and dof_of[a] in dofs and dof_of[b] in dofs})
        geom_finger[sh.colliding_geoms(model, bodies)] = k
    obj = model.body(object_body).id
    geom_object = np.isin(model.geom_bodyid, sh.subtree_body_ids(model, obj))
    obj_joint = [j for j in range(model.njnt) if model.jnt_bodyid[j] == obj
                 and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    object_qpos = (np.arange(7) + model.jnt_qposadr[obj_joint[0]]) if obj_joint else np.zeros(0, int)
    root_mocap = sh.root_mocap_id(model) if root_body else -1
    all_joint_acts = np.array([a for a in range(model.nu)
                               if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT], int)
    ref_site = np.array([model.site(f"grip_ref_{f}").id for f in fingers])
    model.site_sameframe[ref_site] = 0  # their poses change at run time: never the body's frame
    return SceneIndex(
        fingers=tuple(fingers),
        tip_site=np.array([model.site(s).id for s in tip_sites]),
        ref_site=ref_site,
        imp_act=np.array([[model.actuator(f"grip_{f}_{a}").id for a in ("t1", "t2", "n")] for f in fingers]),
        finger_dof=finger_dof, finger_qpos=finger_qpos, posture_act=posture_act,
        posture_qpos=posture_qpos, coupled=coupled, ratio=float(ratio), slack_rad=float(slack_rad),
        geom_finger=geom_finger,
        geom_object=geom_object, palm_body=model.body(palm_body).id, object_body=obj,
        object_qpos=object_qpos, root_mocap=root_mocap, approach_act=all_joint_acts)


def set_servo_gains(model, actuators: np.ndarray, kp: float, kv: float) -> None:
    """Position-servo gains of joint actuators: force = kp (ctrl - q) - kv qdot."""
    model.actuator_gainprm[actuators, 0] = kp
    model.actuator_biasprm[actuators, 1] = -kp
    model.actuator_biasprm[actuators, 2] = -kv


# -- 2. pre-grasp and approach -------------------------------------------------------------------

@dataclass
class Approach:
    """The planned approach: s_0 = (pose_pre, theta_open) -> s_T = (pose, theta_pre).

    pose_pre / pose (4, 4) hand root in the object frame; theta_open / theta_pre (24,) radians
    (open_fraction >= 0: that fraction of the way to flat fingers; < 0: |value| times the
    validation's squeeze motion backwards);
    axis (3,) unit palm approach axis; the planner's choice and its collision check.
    """

    pose_pre: np.ndarray
    pose: np.ndarray
    theta_open: np.ndarray
    theta_pre: np.ndarray
    axis: np.ndarray
    retreat_m: float
    open_fraction: float
    collision_free: bool
    min_distance_m: float
    tried: int
    planner: str
    pre_tip_m: np.ndarray = None   # (5, 3) tip sites at s_T (object frame): where closing starts


def plan_approach(model, index: SceneIndex, grasp: Grasp, hand_cfg, cfg) -> Approach:
    """Straight-line-with-retreat: the first (axis, opening, retreat) whose straight line is
    collision-free, else the one that passes least deep (``approach_blocked`` judges it).

    Tried in this order: each axis of ``approach.directions`` (:func:`approach_axes`), then each
    finger opening -- for a planned grasp first ``backoff_fractions`` times its squeeze motion
    backwards, then ``open_fractions`` of the way to flat fingers -- then each ``retreat_m``: s_0
    retracts the hand root by that along -axis with the fingers opened. s_T is the pre-contact
    posture (:func:`pre_contact_posture`: a planned grasp's validated one; without a plan the grip
    fingers ``approach.clearance_m`` short of their contacts). ``approach.samples`` configurations
    of each line are checked with MuJoCo's collision against the object and the table.
    """
    import mujoco

    scratch = mujoco.MjData(model)
    place(model, scratch, index, grasp.pose, grasp.theta)
    palm = scratch.xpos[index.palm_body].copy()
    axes = approach_axes(palm, grasp, cfg.approach.directions)
    theta_pre = pre_contact_posture(model, scratch, index, grasp, cfg)
    place(model, scratch, index, grasp.pose, theta_pre)
    pre_tip = scratch.site_xpos[index.tip_site].copy()
    flat = flat_fingers(model, grasp.theta)
    limits = sh.joint_limits(model)
    openings = [("flat", float(f), theta_pre + float(f) * (flat - theta_pre)) for f in cfg.approach.open_fractions]
    if grasp.squeeze_theta is not None:  # backed off against the validation's squeeze direction
        away = theta_pre - grasp.squeeze_theta
        openings = [("backoff", float(f), np.clip(theta_pre + float(f) * away, limits[:, 0], limits[:, 1]))
                    for f in cfg.approach.backoff_fractions] + openings
    best = None
    tried = 0
    for axis, kind, opening, theta_open in [(a, *o) for a in axes for o in openings]:
        for retreat in cfg.approach.retreat_m:
            tried += 1
            pose_pre = grasp.pose.copy()
            pose_pre[:3, 3] -= float(retreat) * axis
            distance = path_clearance(model, scratch, index, pose_pre, grasp.pose, theta_open,
                                      theta_pre, int(cfg.approach.samples))
            candidate = Approach(pose_pre, grasp.pose, theta_open, theta_pre, axis, float(retreat),
                                 opening if kind == "flat" else -opening, distance >= -float(cfg.approach.collision_tolerance_m),
                                 distance, tried, str(cfg.approach.planner))
            candidate.pre_tip_m = pre_tip
            if candidate.collision_free:
                return candidate
            if best is None or distance > best.min_distance_m:
                best = candidate
    best.tried = tried
    return best


def approach_blocked(approach: Approach, max_penetration_m: float) -> str | None:
    """Why the pick cannot be approached (str), or None: when even the planner's best straight
    line passes deeper than max_penetration_m (m) into the object or the table, the episode
    would drive the hand through it, and MuJoCo's contact impulse would read as grip force."""
    if approach.collision_free or approach.min_distance_m >= -max_penetration_m:
        return None
    return (f"no approach: the best of {approach.tried} straight lines passes "
            f"{-1e3 * approach.min_distance_m:.1f} mm inside the object or table "
            f"(grip.approach.max_penetration_m = {1e3 * max_penetration_m:g} mm)")


def approach_axes(palm_m: np.ndarray, grasp: Grasp, directions) -> list[np.ndarray]:
    """Unit approach axes (the hand moves along +axis into the grasp), object frame, in the order of
    ``directions``: "contacts" palm -> mean planned grip contact, "radial" horizontally towards the
    object's symmetry axis (+z), "down" straight down."""
    made = {"contacts": lambda: _unit(grasp.tip_m[grasp.grip].mean(axis=0) - palm_m),
            "radial": lambda: _unit(np.array([-palm_m[0], -palm_m[1], 0.0])),
            "down": lambda: np.array([0.0, 0.0, -1.0])}
    return [made[str(d)]() for d in directions]   # names checked by check_planner_config


def place(model, data, index: SceneIndex, pose: np.ndarray, theta: np.ndarray, forward: bool = False) -> None:
    """Hand root at pose (4, 4), joints at theta (24,), object at rest at the origin; kinematics
    only (the planner's poses and Jacobians), or a full ``mj_forward`` with ``forward``."""
    sh.set_grasp(model, data, pose[:3, 3], np.concatenate([pose[:3, 0], pose[:3, 1]]), theta, forward=forward)


def flat_fingers(model, theta: np.ndarray) -> np.ndarray:
    """theta (24,) with every finger joint at 0 (clipped to its range); the wrist as in theta."""
    flat = np.clip(np.zeros_like(theta), *sh.joint_limits(model).T)
    flat[:2] = theta[:2]
    return flat


def pre_contact_posture(model, data, index: SceneIndex, grasp: Grasp, cfg) -> np.ndarray:
    """theta (24,): the pre-contact posture. A grasp from the validation's plan keeps its own
    (validated) theta -- its contact points lie their planned distance short of the surface, and
    moving one link onto the surface by IK drives the finger's other links into the object; a grasp
    without a plan moves each grip finger's tip ``approach.clearance_m`` short of its contact
    (along -n) by least squares IK."""
    import mujoco

    theta = grasp.theta.copy()
    if grasp.planned:  # the validated posture: its pads lie their planned distance short of the surface
        return theta
    qadr = sh.joint_qpos_addresses(model)
    limits = sh.joint_limits(model)
    for k in np.flatnonzero(grasp.grip):
        goal = grasp.contact_m[k] - float(cfg.approach.clearance_m) * grasp.normal_in[k]
        for _ in range(int(cfg.approach.ik_iterations)):
            place(model, data, index, grasp.pose, theta)
            mujoco.mj_comPos(model, data)
            dq = ik_step(model, data, index, k, goal, float(cfg.impedance.ik_damping_m))
            theta = _apply_dq(theta, qadr, index, k, dq)
            theta = np.clip(theta, limits[:, 0], limits[:, 1])
    return theta


def _apply_dq(theta, qadr, index: SceneIndex, k: int, dq: np.ndarray) -> np.ndarray:
    """theta (24,) plus finger k's step dq, each coupled J0 then put where the tendon leaves it
    (``shadow_hand.coupled_j0`` of its J1), not integrated with a slope that flips at the knee."""
    theta = theta.copy()
    where = {int(a): i for i, a in enumerate(qadr)}
    for q, d in zip(index.finger_qpos[k], dq):
        theta[where[int(q)]] += d
    for j0, j1 in index.coupled[k].items():
        j1_rad = np.float64(theta[where[int(index.finger_qpos[k][j1])]])
        theta[where[int(index.finger_qpos[k][j0])]] = sh.coupled_j0(j1_rad, index.ratio, index.slack_rad)
    return theta


def path_clearance(model, data, index: SceneIndex, pose_a, pose_b, theta_a, theta_b, samples: int) -> float:
    """Smallest signed distance (m) between hand and object/table along the straight line a -> b.

    Contacts come from MuJoCo's own collision pipeline (mj_kinematics + mj_collision); only
    contacts within the geoms' margins are reported, so a clear path returns the margin.
    """
    import mujoco

    worst = np.inf
    hand = index.geom_finger >= 0
    hand_all = np.zeros(model.ngeom, bool)
    root = model.body_rootid
    hand_all[np.isin(model.geom_bodyid, np.flatnonzero(root == root[index.palm_body]))] = True
    hand_all |= hand
    for s in np.linspace(0.0, 1.0, samples):
        pose = pose_a.copy()
        pose[:3, 3] = (1 - s) * pose_a[:3, 3] + s * pose_b[:3, 3]
        place(model, data, index, pose, (1 - s) * theta_a + s * theta_b)
        mujoco.mj_collision(model, data)
        for i in range(data.ncon):
            g1, g2 = data.contact.geom[i]
            if hand_all[g1] != hand_all[g2]:  # hand vs anything that is not the hand
                worst = min(worst, float(data.contact.dist[i]))
    return worst if np.isfinite(worst) else float(model.geom_margin.max())


# -- 3. contact state ----------------------------------------------------------------------------

@dataclass
class ContactState:
    """Per finger (F,): the critical patch's normal force (N), F* (N), load ratio, inward normal
    (F, 3) and point (F, 3) in world, and whether the finger touches the object at all."""

    force_n: np.ndarray
    bound_n: np.ndarray
    ratio: np.ndarray
    normal_w: np.ndarray
    point_w: np.ndarray
    in_contact: np.ndarray


def contact_state(model, data, index: SceneIndex, bound_fn, min_force_n: float) -> ContactState:
    """The most critical contact patch of every finger (paper §III-E.2).

    A patch is the set of MuJoCo contacts between one finger geom and the object; its normal force
    is the sum of theirs (:func:`shadow_hand.contact_normal_forces`), its point their
    force-weighted mean, its normal the force-weighted mean contact normal (finger -> object). Its
    load is sum_i f_i / F*_i over its contacts, with F*_i the nearest-vertex F* at each
    (``bound_fn`` maps (N, 3) world points to (N,) newtons): f / F* where one F* holds for the
    whole patch; where a pad rests on a rim bead and the wall under it, each surface carries the
    force MuJoCo puts on it (the patch's total against the wall's F* would charge the wall with
    the bead's load). Its F* is f / load. Per finger the patch with the highest load is the
    critical one.
    """
    n_f = len(index.fingers)
    state = ContactState(np.zeros(n_f), np.full(n_f, np.nan), np.zeros(n_f), np.full((n_f, 3), np.nan),
                         np.full((n_f, 3), np.nan), np.zeros(n_f, bool))
    if data.ncon == 0:
        return state
    geoms = data.contact.geom[: data.ncon]
    f1, f2 = index.geom_finger[geoms[:, 0]], index.geom_finger[geoms[:, 1]]
    o1, o2 = index.geom_object[geoms[:, 0]], index.geom_object[geoms[:, 1]]
    rows = np.flatnonzero(((f1 >= 0) & o2) | ((f2 >= 0) & o1))
    if len(rows) == 0:
        return state
    force = sh.contact_normal_forces(model, data, rows)
    finger_is_1 = f1[rows] >= 0
    finger = np.where(finger_is_1, f1[rows], f2[rows])
    finger_geom = np.where(finger_is_1, geoms[rows, 0], geoms[rows, 1])
    normal = data.contact.frame[rows, :3] * np.where(finger_is_1, 1.0, -1.0)[:, None]
    point = data.contact.pos[rows]
    bound = bound_fn(point)
    for g in np.unique(finger_geom):
        sel = finger_geom == g
        f_patch = float(force[sel].sum())
        k = int(finger[sel][0])
        if f_patch < min_force_n:
            continue
        w = force[sel] / f_patch
        ratio, b = patch_load(force[sel], bound[sel])
        if not state.in_contact[k] or ratio > state.ratio[k]:
            state.force_n[k], state.bound_n[k], state.ratio[k] = f_patch, b, ratio
            state.normal_w[k] = _unit((w[:, None] * normal[sel]).sum(axis=0))
            state.point_w[k] = (w[:, None] * point[sel]).sum(axis=0)
            state.in_contact[k] = True
    return state


def patch_load(force_n: np.ndarray, bound_n: np.ndarray) -> tuple[float, float]:
    """(load, F*) of one contact patch: load = sum_i f_i / F*_i over its contacts (n,) N, and the
    patch's F* = sum_i f_i / load (= F* itself where every contact has the same one). A contact
    pressing where F* is zero or unknown (nan) makes the load infinite, F* 0."""
    force, bound = np.asarray(force_n, np.float64), np.asarray(bound_n, np.float64)
    pressing = force > 0
    if (pressing & ~(np.isfinite(bound) & (bound > 0))).any():
        return np.inf, 0.0
    load = float(np.sum(force[pressing] / bound[pressing]))
    return load, (float(force.sum()) / load if load > 0 else float(np.nanmin(bound)))


def object_bound_fn(data, index: SceneIndex, forcemap: ForceMap):
    """bound_fn for contact_state: world points -> object frame (current object pose) -> F*."""
    def bound(points_w: np.ndarray) -> np.ndarray:
        rot = data.xmat[index.object_body].reshape(3, 3)
        local = (points_w - data.xpos[index.object_body]) @ rot
        return forcemap.bound(local)
    return bound


# -- 4. targets and the impedance ----------------------------------------------------------------

@dataclass
class Targets:
    """Per finger (5,): normal-force target F_tar (N), the finger's force limit (N), whether the
    hand's limits lowered its target below the condition's (saturated: a blind target clipped to
    its own limit; an adaptive one scaled down with the others because some finger reached its
    limit), K_k / K_base of those targets (the controller's k = gamma F_tar / delta_max, so
    F_tar / F_max adaptive, F_tar / nominal_force_n blind; the adaptive k follows the run-time
    target from then on); plus the condition's description."""

    condition: str
    target_n: np.ndarray
    limit_n: np.ndarray
    saturated: np.ndarray
    stiffness_factor: np.ndarray
    k_base_n_per_m: float
    f_max_n: float
    feasible: bool
    feasible_reason: str | None
    adaptive: bool
    lam: float
    planned_bound_n: np.ndarray = None   # (5,) F* at the planned contacts (nan off contact)
    weights: np.ndarray = None           # (5,) balance weights of the adaptive targets (balance_weights); None otherwise


def finger_force_limits(model, index: SceneIndex, grasp: Grasp, approach: Approach) -> np.ndarray:
    """(5,) newtons: the largest normal force each fingertip can press along n with the joint
    torque limits (the MJCF's actuator force ranges), at the grasp posture: min_j tau_j / |J_j^T n|."""
    import mujoco

    data = mujoco.MjData(model)
    place(model, data, index, grasp.pose, grasp.theta)
    mujoco.mj_comPos(model, data)
    limits = np.full(len(index.fingers), np.nan)
    for k in np.flatnonzero(grasp.grip):
        jac = site_jacobian(model, data, index.tip_site[k])
        dofs = index.finger_dof[k]
        lever = np.abs(jac[:, dofs].T @ grasp.normal_in[k])
        tau = np.array([model.jnt_actfrcrange[model.dof_jntid[d], 1] if model.jnt_actfrclimited[model.dof_jntid[d]]
                        else np.inf for d in dofs])
        useful = lever > 1e-6
        limits[k] = float(np.min(tau[useful] / lever[useful])) if useful.any() else np.nan
    return limits


def holding_force(physics: dict, grasp: Grasp, model, cfg) -> dict:
    """f_hold = m (g + a_lift) SF / (n mu): the least per-finger normal force that holds the object."""
    mass = float(physics["mass_kg"])
    a_lift = MINJERK_PEAK_ACCEL * float(cfg.lift.height_m) / float(cfg.lift.duration_s) ** 2
    n = int(grasp.grip.sum())
    mu = float(physics["friction_static"])
    sf = float(cfg.held.safety_factor)
    return {"f_hold_n": mass * (GRAVITY_M_S2 + a_lift) * sf / (n * mu), "mass_kg": mass,
            "g_m_s2": GRAVITY_M_S2, "a_lift_m_s2": a_lift, "safety_factor": sf, "n_fingers": n, "mu": mu}


def grip_targets(condition: str, lam: float, grasp: Grasp, f_max_n: float, limit_n: np.ndarray,
                 f_hold: dict, cfg) -> Targets:
    """F_tar per finger for a condition (DESIGN §6), from the planned contacts' F*.

    nominal: every grip finger targets ``targets.nominal_force_n`` through K_base; under / over
    scale K_base by ``under_factor`` / ``over_factor`` (the force follows k = gamma F_tar / delta_max);
    adaptive (K_base = gamma F_max / delta_max): F_tar,k = c w_k, w_k the balance weights of the
    free object (:func:`balance_weights`), c such that the most loaded contact relative to its F*
    gets :func:`adaptive_share` F* = min(lambda, ``adaptive_share_cap``) F* (:func:`balanced_targets`;
    updated at run time from the critical contact's F*): the paper's K_k = K_base lambda F*_k / F_max
    where the weights are equal, a little under it at lambda = 1. No target exceeds
    ``force_limit_fraction`` of the finger's own limit: a blind target above it is clipped, the
    adaptive ones are scaled down together so that they still balance; either way the finger is
    saturated.
    """
    t = cfg.targets
    gamma, delta = float(cfg.impedance.gamma), float(cfg.impedance.delta_max_m)
    bound = np.where(grasp.grip, grasp.planned_bound_n, np.nan)
    usable = usable_forces(limit_n, t)
    if condition == "adaptive":
        k_base = gamma * f_max_n / delta
        # the object is free: the grip fingers' normal forces balance (net force and torque 0), so a
        # finger opposing several others carries their sum -- targets follow the balance weights w_k,
        # scaled so that the most loaded contact relative to its F* gets adaptive_share * F*
        weights = balance_weights(grasp.contact_m, grasp.normal_in, grasp.grip, t.balance_share)
        share = adaptive_share(lam, t)
        wanted = balanced_targets(weights, bound, share)
        # the hand's limit scales every target alike: clipping one finger alone unbalances the
        # others (seen: a rim claw at 24/15/12/20 N pushed a finger off the 3 mm bead onto the wall)
        target = balanced_targets(weights, bound, share, cap_n=usable)
        saturated = grasp.grip & (target < wanted * (1.0 - 1e-9))
        # what the balanced fingers can press inside both bounds, lambda F* and the hand's
        reachable = np.where(grasp.grip, balanced_targets(weights, bound, lam, cap_n=usable), np.inf)
    else:
        weights = None  # the blind conditions ignore the contacts' balance
        k_base = gamma * float(t.nominal_force_n) / delta
        blind = blind_factor(condition, cfg)
        wanted = np.where(grasp.grip, blind * float(t.nominal_force_n), np.nan)
        saturated = grasp.grip & np.isfinite(usable) & (wanted > usable)
        target = np.where(saturated, usable, wanted)
        reachable = np.where(grasp.grip, np.minimum(lam * bound, np.where(np.isfinite(usable), usable, np.inf)),
                             np.inf)
    factor = np.where(grasp.grip, gamma * np.nan_to_num(target) / delta / k_base, 0.0)   # k_k / K_base
    worst = float(np.nanmin(reachable[grasp.grip]))
    feasible = worst >= f_hold["f_hold_n"]
    reason = None if feasible else (
        f"min over grip fingers of what each can press inside lambda*F* and the hand's limits "
        f"(adaptive: the balanced targets) = {worst:.4g} N < f_hold = "
        f"{f_hold['f_hold_n']:.4g} N: no grip inside the bound can hold")
    return Targets(condition, target, limit_n, saturated, factor, k_base, f_max_n, bool(feasible), reason,
                   condition == "adaptive", lam, bound, weights)


def adaptive_share(lam: float, targets_cfg) -> float:
    """F_tar / F* of the adaptive condition's most loaded contact: lambda (DESIGN §6's K_k = K_base
    lambda F*_k / F_max, margin ~ 1/lambda), capped at ``adaptive_share_cap`` so that "firmly"
    (lambda = 1) stays a little under the bound despite stick-slip peaks over the set force: every
    lambda >= the cap grips at cap x F*."""
    return min(float(lam), float(targets_cfg.adaptive_share_cap))


def usable_forces(limit_n: np.ndarray, targets_cfg) -> np.ndarray:
    """(F,) N: the share ``force_limit_fraction`` of each finger's own force limit that a target
    may use (the rest is left for tangential holding); nan where a finger has no limit."""
    return float(targets_cfg.force_limit_fraction) * np.asarray(limit_n, np.float64)


def blind_factor(condition: str, cfg) -> float:
    """K / K_base of a force-map-blind condition: 1 (nominal), ``under_factor``, ``over_factor``."""
    return {"nominal": 1.0, "under": float(cfg.targets.under_factor),
            "over": float(cfg.targets.over_factor)}[condition]


def balance_weights(contact_m: np.ndarray, normal_in: np.ndarray, grip: np.ndarray, share_bounds) -> np.ndarray:
    """(F,) relative normal forces w (max 1) of the grip fingers that balance a free object best:
    the least squared net wrench -- force and torque -- of the normal forces at the contacts
    ``contact_m`` (F, 3) along ``normal_in`` (F, 3), each force within ``share_bounds`` = (lower,
    upper) times the grip fingers' mean (grasp_energy.contact_force_shares, the planner's own
    force-closure QP; torques in units of the contacts' spread about their centroid). Balancing
    torques matters: fingers stacked along a wall opposite one thumb press unevenly, and forces
    that do not balance make the force loops fight through the free object. 0 off the grip."""
    import torch

    from .grasp_energy import contact_force_shares

    idx = np.flatnonzero(grip)
    w = np.zeros(len(grip))
    if len(idx) <= 1:
        w[idx] = 1.0
        return w
    x = contact_m[idx] - contact_m[idx].mean(axis=0)
    spread_m = max(float(np.linalg.norm(x, axis=1).max()), 1e-6)
    lower, upper = (float(v) for v in share_bounds)
    shares = contact_force_shares(torch.as_tensor(x[None]), torch.as_tensor(normal_in[idx][None]),
                                  spread_m, lower, upper)[0].numpy()
    w[idx] = shares / shares.max()
    return w


def rebalanced(targets: Targets, state: ContactState, grasp: Grasp, balanced: np.ndarray, cfg):
    """(targets, balanced): adaptive targets with balance weights (:func:`balance_weights`) from the
    contacts MuJoCo reports -- points and normals of the grip fingers touching now, world frame --
    instead of the planned ones (``targets.rebalance_on_contact``): pads land millimetres from the
    plan, on a rim bead with normals tens of degrees off, or a finger never reaches its contact,
    and forces balanced for the plan then do not balance (the fingers fight through the free
    object: the critical finger stops short of its target, or is pushed past it by the others).
    Redone whenever the touching grip fingers ``balanced`` (F,) bool were last balanced over grow
    to a larger set of at least ``targets.rebalance_min_fingers`` (or every grip finger): two fingers,
    often both on one side
    while the others are still closing, say nothing about the balance; a grip finger not touching
    keeps seeking its contact with the smallest weight. The blind conditions are never rebalanced."""
    import dataclasses

    touching = grasp.grip & state.in_contact
    enough = touching.sum() >= min(int(cfg.targets.rebalance_min_fingers), int(grasp.grip.sum()))
    grown = enough and (touching >= balanced).all() and (touching > balanced).any()
    if not targets.adaptive or not bool(cfg.targets.rebalance_on_contact) or not grown:
        return targets, balanced
    weights = balance_weights(state.point_w, state.normal_w, touching, cfg.targets.balance_share)
    weights[grasp.grip & ~touching] = weights[touching].min()
    return dataclasses.replace(targets, weights=weights), touching


def balanced_targets(weights: np.ndarray, bound_n: np.ndarray, share: float,
                     cap_n: np.ndarray | None = None) -> np.ndarray:
    """(F,) N: c w_k with c the largest scale keeping every c w_k <= share F*_k and, given the
    hand's usable forces ``cap_n`` (F,) N (inf or nan: none), every c w_k <= cap_k -- a finger
    at its limit holds the others back, so the targets keep balancing (nan off the grip)."""
    grip = weights > 0
    ok = grip & np.isfinite(bound_n)
    if not ok.any():
        return np.where(grip, np.nan, np.nan)
    c = share * float(np.min(bound_n[ok] / weights[ok]))
    if cap_n is not None:
        capped = grip & np.isfinite(cap_n)
        if capped.any():
            c = min(c, float(np.min(np.asarray(cap_n)[capped] / weights[capped])))
    return np.where(grip, c * weights, np.nan)


def adaptive_target(targets: Targets, k: int, bound_now_n: np.ndarray, cfg) -> float:
    """F_tar of finger k at run time: adaptive redoes ``balanced_targets`` with each finger's F* the
    lower of its planned contact's and the weakest it has touched, ``bound_now_n`` (F,) (nan: none
    yet) -- a finger whose pad lands on a weak wall lowers every finger's target; the other
    conditions are fixed."""
    seen = np.asarray(bound_now_n, np.float64)
    if not targets.adaptive or not np.isfinite(seen).any():
        return float(targets.target_n[k])
    bound = np.fmin(seen, targets.planned_bound_n)
    usable = usable_forces(targets.limit_n, cfg.targets)
    return float(balanced_targets(targets.weights, bound, adaptive_share(targets.lam, cfg.targets),
                                  cap_n=usable)[k])


def impedance_gains(target_n: float, mass_kg: float, cfg) -> tuple[float, float]:
    """(k N/m, d N s/m): k = gamma F_tar / delta_max, d = 2 zeta sqrt(m k) (paper eq. 9-10)."""
    imp = cfg.impedance
    k = float(imp.gamma) * target_n / float(imp.delta_max_m)
    return k, 2.0 * float(imp.zeta) * math.sqrt(mass_kg * k)


def site_jacobian(model, data, site: int) -> np.ndarray:
    """(3, nv): the translational Jacobian of a site at the current state, m/rad for hinge dofs
    (m/m for slides)."""
    import mujoco

    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, int(site))
    return jac


def apparent_mass(model, data, site: int, dofs: np.ndarray, direction_w: np.ndarray, jac=None) -> float:
    """The finger's own inertia seen at its tip along a direction: 1 / (u^T J M^-1 J^T u), kg
    (jac: the site's (3, nv) Jacobian, :func:`site_jacobian`, if already computed)."""
    import mujoco

    if jac is None:
        jac = site_jacobian(model, data, site)
    h = np.zeros(model.nv)
    h[dofs] = jac[:, dofs].T @ direction_w
    x = np.zeros(model.nv)
    mujoco.mj_solveM(model, data, x.reshape(1, -1), h.reshape(1, -1))
    return 1.0 / max(float(h @ x), 1e-12)


def ik_step(model, data, index: SceneIndex, k: int, goal_w: np.ndarray, damping_m: float,
            jac=None) -> np.ndarray:
    """Damped least squares dq (finger k's dofs) moving its tip towards goal_w (world, m).

    Coupled J0-J1 pairs move together as the tendon drags them: dJ0 = slope dJ1, the slope of
    ``shadow_hand.coupled_j0`` at the current J1 (ratio, or 0 while J0 rests at its limit). jac:
    the tip site's (3, nv) Jacobian (:func:`site_jacobian`), if already computed.
    """
    if jac is None:
        jac = site_jacobian(model, data, index.tip_site[k])
    j = jac[:, index.finger_dof[k]].copy()
    qpos = data.qpos[index.finger_qpos[k]]
    slope = {j0: sh.coupled_j0_slope(qpos[j1], index.ratio, index.slack_rad)
             for j0, j1 in index.coupled[k].items()}
    for j0, j1 in index.coupled[k].items():
        j[:, j1] += slope[j0] * j[:, j0]
        j[:, j0] = 0.0
    err = goal_w - data.site_xpos[index.tip_site[k]]
    dq = j.T @ np.linalg.solve(j @ j.T + damping_m ** 2 * np.eye(3), err)
    for j0, j1 in index.coupled[k].items():
        dq[j0] = slope[j0] * dq[j1]
    return dq


def frame_from_normal(n: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose z column is the unit n; x, y a deterministic tangent basis."""
    n = _unit(n)
    return np.stack([*plane_basis(n), n], axis=1)


def smoothstep(s: float) -> float:
    """Minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] (clipped)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class FingerImpedance:
    """The adaptive Cartesian impedance of one finger (paper eq. 8-10): closing, touch, grip.

    closing (before contact): a guarded move -- the joint servos (the MJCF's own gains) follow the
    least-squares IK of a point moving from ``start_w`` (the planned pre-contact tip) along the planned inward normal at
    ``closing.speed_m_s`` (at most ``closing.travel_m``); the contact sensor is read every physics
    step and the first contact switches the finger to the impedance at once (``touch``).
    touch / grip: the three site actuators hold the tip at the reference (frozen at first contact,
    palm frame) tangentially and push along the contact normal with k = gamma F_tar / delta_max,
    d = 2 zeta sqrt(m k); the joint servos turn weak and follow the IK of the Cartesian target.
    The normal set-point depth integrates (f_ref - f) / (k T_i): the measured force closes the loop
    (the finger's stiffness in contact -- impedance, posture servos and contact in series -- is not
    k, so a feed-forward f_ref / k would miss). f_ref is set by the episode: ``touch.force_n``
    until every grip finger touches, then a smoothstep ramp to F_tar.
    """

    def __init__(self, model, data, index: SceneIndex, k: int, normal_w: np.ndarray, start_w: np.ndarray,
                 t_s: float, cfg):
        self.k, self.cfg = k, cfg
        self.touched_at = None
        self.integral_m = 0.0
        self.started_at = t_s
        palm_rot, palm_pos = self._palm(data, index)
        self.start_palm = (np.asarray(start_w) - palm_pos) @ palm_rot
        self.normal_palm = _unit(np.asarray(normal_w) @ palm_rot)
        self.ref_palm = self.start_palm.copy()
        self.normal_fixed = False
        self.ref_quat = None
        self.depth_m = 0.0
        self.target_n = 0.0
        self.k_n_per_m = 0.0
        self.joint_path = None   # (start (A,), goal (A,) servo targets, control-point travel m)
        # the posture servos' joints as positions in the finger's qpos list
        where = {int(q): i for i, q in enumerate(index.finger_qpos[k])}
        self.posture_order = np.array([where[int(q)] for q in index.posture_qpos[k]], int)
        self.disable(model, index)

    @staticmethod
    def _palm(data, index: SceneIndex):
        return data.xmat[index.palm_body].reshape(3, 3), data.xpos[index.palm_body]

    @property
    def closing(self) -> bool:
        return self.touched_at is None

    def close(self, model, data, index: SceneIndex, t_s: float) -> None:
        """Guarded move, control rate: servo targets = IK of the advancing closing point, or (a grasp
        from the validation's plan, ``joint_path``) the validation's own squeeze: the finger's joint
        targets move from the pre-contact posture to the squeeze target at the closing speed."""
        c = self.cfg.closing
        if self.joint_path is not None:
            start, goal, length_m = self.joint_path
            s = min(float(c.speed_m_s) * (t_s - self.started_at) / max(length_m, 1e-6), 1.0)
            data.ctrl[index.posture_act[self.k]] = start + s * (goal - start)
            return
        travel = min(float(c.speed_m_s) * (t_s - self.started_at), float(c.travel_m))
        palm_rot, palm_pos = self._palm(data, index)
        goal_w = palm_pos + palm_rot @ (self.start_palm + travel * self.normal_palm)
        self._servo_to(model, data, index, goal_w)

    def touch(self, model, data, index: SceneIndex, t_s: float) -> None:
        """First contact (the physics step it happens): freeze the reference at the tip, weak servos."""
        self.touched_at = t_s
        palm_rot, palm_pos = self._palm(data, index)
        self.ref_palm = (data.site_xpos[index.tip_site[self.k]] - palm_pos) @ palm_rot
        self.integral_m = 0.0
        imp = self.cfg.impedance
        set_servo_gains(model, index.posture_act[self.k], float(imp.posture_kp_nm_per_rad),
                        float(imp.posture_kv_nms_per_rad))
        acts = index.posture_act[self.k]
        data.ctrl[acts] = data.qpos[index.posture_qpos[self.k]]

    def update(self, model, data, index: SceneIndex, dt_s: float, f_n: float, touching: bool,
               normal_w, f_ref_n: float, target_n: float) -> None:
        """Control rate, after touch: gains from F_tar, integral on the force error, IK for the servos."""
        import mujoco

        imp = self.cfg.impedance
        k = self.k
        palm_rot, palm_pos = self._palm(data, index)
        if touching and not self.normal_fixed:  # the measured normal of the first contact
            self.normal_palm = _unit(np.asarray(normal_w) @ palm_rot)
            self.normal_fixed, self.ref_quat = True, None
        jac = site_jacobian(model, data, index.tip_site[k])
        m = apparent_mass(model, data, index.tip_site[k], index.finger_dof[k], palm_rot @ self.normal_palm, jac)
        kn, dn = impedance_gains(max(target_n, 1e-9), m, self.cfg)
        kt = float(imp.tangential_stiffness_n_per_m)
        dt_ = 2.0 * float(imp.tangential_zeta) * math.sqrt(m * kt)
        limit = float(imp.depth_limit_factor) * float(imp.delta_max_m) / float(imp.gamma)
        self.integral_m += dt_s * (f_ref_n - f_n) / (kn * float(imp.integral_time_s))
        if not touching:  # anti-windup: a finger off the surface seeks it with at most f_ref
            limit = min(limit, f_ref_n / kn)
        self.integral_m = float(np.clip(self.integral_m, -limit, limit))
        self.depth_m = self.integral_m
        self.target_n, self.k_n_per_m = target_n, kn
        # the reference site: origin at the reference point, z along the inward normal
        if self.ref_quat is None:
            self.ref_quat = np.empty(4)
            mujoco.mju_mat2Quat(self.ref_quat, frame_from_normal(self.normal_palm).reshape(-1))
        model.site_pos[index.ref_site[k]] = self.ref_palm
        model.site_quat[index.ref_site[k]] = self.ref_quat
        acts = index.imp_act[k]
        model.actuator_gainprm[acts, 0] = (kt, kt, kn)
        model.actuator_biasprm[acts, 1] = (-kt, -kt, -kn)
        model.actuator_biasprm[acts, 2] = (-dt_, -dt_, -dn)
        data.ctrl[acts] = (0.0, 0.0, self.depth_m)
        goal_w = palm_pos + palm_rot @ (self.ref_palm + self.depth_m * self.normal_palm)
        self._servo_to(model, data, index, goal_w, jac)

    def _servo_to(self, model, data, index: SceneIndex, goal_w: np.ndarray, jac=None) -> None:
        """Joint commands: one damped least-squares IK step of the tip towards goal_w (world, m)
        (jac: the tip site's (3, nv) Jacobian at this state, if already computed)."""
        k = self.k
        dq = ik_step(model, data, index, k, goal_w, float(self.cfg.impedance.ik_damping_m), jac)
        q_goal = data.qpos[index.finger_qpos[k]] + dq
        acts = index.posture_act[k]
        cmd = q_goal[self.posture_order]
        limited = model.actuator_ctrllimited[acts].astype(bool)
        cmd = np.where(limited, np.clip(cmd, model.actuator_ctrlrange[acts, 0],
                                        model.actuator_ctrlrange[acts, 1]), cmd)
        data.ctrl[acts] = cmd

    def disable(self, model, index: SceneIndex) -> None:
        disable_impedance(model, index, [self.k])


def disable_impedance(model, index: SceneIndex, fingers=None) -> None:
    """Zero the site-actuator impedance of ``fingers`` (default: all): no force whatever the ctrl."""
    acts = index.imp_act if fingers is None else index.imp_act[list(fingers)]
    model.actuator_gainprm[acts, 0] = 0.0
    model.actuator_biasprm[acts, 1:3] = 0.0


def force_reference(targets_n: np.ndarray, ramp_from_s: float | None, t_s: float, cfg) -> np.ndarray:
    """(F,) f_ref: ``touch.force_n`` until every grip finger touches, then a smoothstep ramp to F_tar."""
    touch = np.minimum(float(cfg.touch.force_n), targets_n)
    if ramp_from_s is None:
        return touch
    s = smoothstep((t_s - ramp_from_s) / float(cfg.impedance.ramp_s))
    return touch + s * (targets_n - touch)


# -- 5. the episode -----------------------------------------------------------------------------

@dataclass
class Trace:
    """Every control step of the episode (T ticks), world frame.

    t_s (T,), phase (T,) index into PHASES; per finger (T, 5): force_n (window-averaged, what
    violations and peaks use), raw_force_n, bound_n, ratio (window-averaged f/F*), target_n,
    stiffness_n_per_m, in_contact; normal_w (T, 5, 3); tip_pos (T, 5, 3), tip_quat (T, 5, 4);
    object_pos (T, 3), object_quat (T, 4); root_pos (T, 3) hand root target (the mocap);
    object_in_palm (T, 3) the object's centre of mass in the palm's frame (what slip measures).
    """

    t_s: list = field(default_factory=list)
    phase: list = field(default_factory=list)
    force_n: list = field(default_factory=list)
    raw_force_n: list = field(default_factory=list)
    bound_n: list = field(default_factory=list)
    ratio: list = field(default_factory=list)
    target_n: list = field(default_factory=list)
    stiffness_n_per_m: list = field(default_factory=list)
    in_contact: list = field(default_factory=list)
    normal_w: list = field(default_factory=list)
    tip_pos: list = field(default_factory=list)
    tip_quat: list = field(default_factory=list)
    object_pos: list = field(default_factory=list)
    object_quat: list = field(default_factory=list)
    root_pos: list = field(default_factory=list)
    object_in_palm: list = field(default_factory=list)
    fingers: tuple = sh.FINGERS
    control_dt_s: float = 0.0
    touch_s: list = field(default_factory=list)   # (F,) first touch of each grip finger (nan: never)
    ramp_s: float | None = None                   # when the force ramp to F_tar began
    lift_s: float | None = None                   # when the lift began

    def arrays(self) -> "Trace":
        out = Trace(fingers=self.fingers, control_dt_s=self.control_dt_s,
                    touch_s=list(self.touch_s), ramp_s=self.ramp_s, lift_s=self.lift_s)
        for name in ("t_s", "phase", "force_n", "raw_force_n", "bound_n", "ratio", "target_n",
                     "stiffness_n_per_m", "in_contact", "normal_w", "tip_pos", "tip_quat",
                     "object_pos", "object_quat", "root_pos", "object_in_palm"):
            setattr(out, name, np.asarray(getattr(self, name)))
        return out


class WindowAverage:
    """Moving average over the last n ticks of a (F,) signal."""

    def __init__(self, n: int, width: int):
        self.buffer = np.zeros((max(n, 1), width))
        self.count = 0

    def push(self, value: np.ndarray) -> np.ndarray:
        self.buffer[self.count % len(self.buffer)] = value
        self.count += 1
        return self.buffer[: min(self.count, len(self.buffer))].mean(axis=0)


def schedule(cfg) -> dict:
    """Phase start times (s) and the physics steps per control tick.

    settle and approach are fixed; the squeeze ends (the lift starts) ``squeeze.settle_s`` after the
    force ramp is done, at the latest ``squeeze.timeout_s`` after it began; the ramp starts when every
    grip finger touches, at the latest ``closing.timeout_s`` into the squeeze. ``lift``, ``hold`` and
    ``end`` are set during the episode (``start_lift``).
    """
    dt = float(cfg.sim.timestep_s)
    t_settle = float(cfg.approach.settle_s)
    t_approach = t_settle + float(cfg.approach.duration_s)
    sub = max(1, int(round(1.0 / (float(cfg.control_rate_hz) * dt))))
    sched = {"dt": dt, "sub": sub, "approach": t_settle, "squeeze": t_approach,
             "pd_period": 1.0 / float(cfg.approach.pd_rate_hz), "ramp": None}
    start_lift(sched, t_approach + float(cfg.squeeze.timeout_s), cfg)
    return sched


def start_lift(sched: dict, t_s: float, cfg) -> None:
    """Set the lift to begin at t_s (and the hold and the end after it)."""
    sched["lift"] = t_s
    sched["hold"] = t_s + float(cfg.lift.duration_s)
    sched["end"] = sched["hold"] + float(cfg.hold_s)


def hand_root_pose(t_s: float, sched: dict, approach: Approach, cfg) -> np.ndarray:
    """(4, 4) hand root pose at time t: pre-grasp, minimum-jerk approach, hold, minimum-jerk lift."""
    pose = approach.pose.copy()
    if t_s < sched["squeeze"]:
        s = smoothstep((t_s - sched["approach"]) / (sched["squeeze"] - sched["approach"]))
        pose[:3, 3] = (1 - s) * approach.pose_pre[:3, 3] + s * approach.pose[:3, 3]
    elif t_s >= sched["lift"]:
        s = smoothstep((t_s - sched["lift"]) / float(cfg.lift.duration_s))
        pose[2, 3] += s * float(cfg.lift.height_m)
    return pose


def phase_at(t_s: float, sched: dict) -> int:
    for i, name in reversed(list(enumerate(PHASES))):
        if i == 0 or t_s >= sched[name]:
            return i
    return 0


def plain_config(cfg):
    """A read-only copy of a config node as nested SimpleNamespace (lists stay lists)."""
    from types import SimpleNamespace

    from omegaconf import DictConfig, OmegaConf

    def convert(value):
        if isinstance(value, dict):
            return SimpleNamespace(**{k: convert(v) for k, v in value.items()})
        return value

    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    return convert(cfg) if isinstance(cfg, dict) else cfg


def touched_now(data, sensor_adr: np.ndarray, fingers: np.ndarray, min_force_n: float) -> np.ndarray:
    """Of ``fingers`` (indices), those whose contact sensor reports a net object force >= min_force_n."""
    adr = sensor_adr[fingers]
    found = data.sensordata[adr] > 0
    return fingers[found & (sh.contact_sensor_force_n(data.sensordata, adr) >= min_force_n)]


def simulate(model, data, index: SceneIndex, grasp: Grasp, approach: Approach, targets: Targets,
             forcemap: ForceMap, cfg) -> Trace:
    """Run settle -> approach -> squeeze -> lift -> hold; return the per-control-step trace."""
    import mujoco

    cfg = plain_config(cfg)  # attribute access without OmegaConf's per-access cost in the loop
    sched = schedule(cfg)
    dt, sub = sched["dt"], sched["sub"]
    control_dt = dt * sub
    mujoco.mj_resetData(model, data)
    place(model, data, index, approach.pose_pre, approach.theta_open, forward=True)
    set_servo_gains(model, index.approach_act, float(cfg.approach.kp_nm_per_rad),
                    float(cfg.approach.kv_nms_per_rad))
    disable_impedance(model, index)  # an earlier episode on this model leaves its gains behind
    bound_fn = object_bound_fn(data, index, forcemap)
    n_f = len(index.fingers)
    window = max(1, int(round(float(cfg.violation_window_s) / control_dt)))
    avg_force, avg_ratio = WindowAverage(window, n_f), WindowAverage(window, n_f)
    trace = Trace(fingers=index.fingers, control_dt_s=control_dt)
    grip_fingers = np.flatnonzero(grasp.grip)
    sensor_adr = sh.contact_sensor_addresses(model, index.fingers)
    min_force = float(cfg.contact.min_force_n)
    controllers: dict[int, FingerImpedance] = {}
    next_pd = sched["approach"]
    mocap = index.root_mocap
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, approach.pose[:3, :3].reshape(-1))
    data.mocap_quat[mocap] = quat
    stiffness = np.zeros(n_f)
    target_now = np.zeros(n_f)
    seen_bound = np.full(n_f, np.nan)
    balanced = np.zeros(n_f, bool)   # the grip fingers the adaptive targets were last balanced over
    wrap_from = None                 # an enveloping grasp's servos began closing (s)
    step = 0
    while step * dt < sched["end"] - 1e-12:
        t = step * dt
        phase = phase_at(t, sched)
        if phase <= 1 and t + 1e-12 >= next_pd:  # joint-space PD targets at the approach rate
            s = smoothstep((t - sched["approach"]) / (sched["squeeze"] - sched["approach"]))
            data.ctrl[:] = 0.0
            data.ctrl[index.approach_act] = sh.actuator_targets(
                model, (1 - s) * approach.theta_open + s * approach.theta_pre)[index.approach_act]
            next_pd += sched["pd_period"]
        state = contact_state(model, data, index, bound_fn, min_force)
        if phase >= 2 and grasp.wrap_target is not None:
            if wrap_from is None:  # the grip begins: every finger's servo closes
                wrap_from = t
                stiffness[:] = wrap_servo_gains(model, index, targets, cfg)
                target_now[:] = np.where(grasp.grip, targets.target_n, 0.0)
            s = min(1.0, (t - wrap_from) / float(cfg.wrap.close_s))
            data.ctrl[index.approach_act] = sh.actuator_targets(
                model, approach.theta_pre + s * (grasp.wrap_target - approach.theta_pre))[index.approach_act]
            if sched["ramp"] is None and s >= 1.0:
                sched["ramp"] = t
                start_lift(sched, t + float(cfg.squeeze.settle_s), cfg)
                phase = phase_at(t, sched)
        elif phase >= 2:
            if not controllers:  # the grip begins: grip fingers close (guarded move)
                paths = squeeze_paths(model, index, grasp, approach)
                for k in grip_fingers:
                    controllers[k] = FingerImpedance(model, data, index, k,
                                                     _rotate(grasp.pose, grasp.normal_in[k]),
                                                     approach.pre_tip_m[k], t, cfg)
                    controllers[k].joint_path = paths.get(int(k))
            closing = [k for k, c in controllers.items() if c.closing]
            if sched["ramp"] is None and (not closing or t >= sched["squeeze"] + float(cfg.closing.timeout_s)):
                sched["ramp"] = t  # every grip finger touches (or the closing timed out): ramp to F_tar
                start_lift(sched, min(sched["lift"], t + float(cfg.impedance.ramp_s)
                                      + float(cfg.squeeze.settle_s)), cfg)
                phase = phase_at(t, sched)
            if sched["ramp"] is not None:
                targets, balanced = rebalanced(targets, state, grasp, balanced, cfg)
            seen = np.isfinite(state.bound_n)
            seen_bound[seen] = np.fmin(seen_bound[seen], state.bound_n[seen])
            for k in grip_fingers:  # the weakest F* each grip finger has touched (see grip_targets)
                target_now[k] = adaptive_target(targets, k, seen_bound, cfg)
            f_ref = force_reference(target_now, sched["ramp"], t, cfg)
            for k, ctl in controllers.items():
                if ctl.closing:
                    ctl.close(model, data, index, t)
                    continue
                ctl.update(model, data, index, control_dt, state.force_n[k], bool(state.in_contact[k]),
                           state.normal_w[k], f_ref[k], target_now[k])
                stiffness[k] = ctl.k_n_per_m
        record_tick(trace, data, index, t, phase, state, avg_force, avg_ratio, target_now, stiffness)
        closing = np.array([k for k, c in controllers.items() if c.closing], int)
        for i in range(sub):
            pose = hand_root_pose((step + i + 1) * dt, sched, approach, cfg)
            data.mocap_pos[mocap] = pose[:3, 3]
            mujoco.mj_step(model, data)
            if len(closing):  # guarded move: a touching finger switches at this physics step
                for k in touched_now(data, sensor_adr, closing, min_force):
                    controllers[int(k)].touch(model, data, index, (step + i + 1) * dt)
                closing = np.array([k for k in closing if controllers[int(k)].closing], int)
        step += sub
    trace.touch_s = [np.nan if k not in controllers or controllers[k].touched_at is None
                     else controllers[k].touched_at for k in range(n_f)]
    trace.ramp_s, trace.lift_s = sched["ramp"], sched["lift"]
    return trace.arrays()


def wrap_servo_gains(model, index: SceneIndex, targets: Targets, cfg) -> np.ndarray:
    """Set every finger's joint-servo gains for an enveloping grasp (:func:`wrap_gain_factor` times
    the MJCF's own ``approach.kp_nm_per_rad`` / ``kv_nms_per_rad``); returns the factors (F,)."""
    factor = wrap_gain_factor(targets, len(index.fingers), cfg)
    kp, kv = float(cfg.approach.kp_nm_per_rad), float(cfg.approach.kv_nms_per_rad)
    for k, acts in enumerate(index.posture_act):
        set_servo_gains(model, acts, kp * factor[k], kv * factor[k])
    return factor


def wrap_gain_factor(targets: Targets, n_fingers: int, cfg) -> np.ndarray:
    """(F,) servo-gain factors of an enveloping grasp (palm and phalanges carry it,
    candidates.seat_wraps), gripped as it was seated and validated: every finger's joint servos
    close toward the closing targets at the condition's stiffness -- the MJCF's own gain for
    nominal, ``under_factor`` / ``over_factor`` times it for under / over, and for adaptive
    :func:`adaptive_share` F*_min / (force_limit_fraction x the grip fingers' limit) of it (the
    planned contacts' weakest F*), at most 1: saturated, the servos push what their force ranges give."""
    if targets.condition != "adaptive":
        return np.full(n_fingers, blind_factor(targets.condition, cfg))
    usable = usable_forces(targets.limit_n, cfg.targets)
    share = np.where(np.isfinite(targets.planned_bound_n),
                     adaptive_share(targets.lam, cfg.targets) * targets.planned_bound_n / usable, np.nan)
    return np.full(n_fingers, min(1.0, float(np.nanmin(share))))


def squeeze_paths(model, index: SceneIndex, grasp: Grasp, approach: Approach) -> dict:
    """Per grip finger of a planned grasp: (start, goal, length_m) -- its joint servo targets at the
    pre-contact posture and at the validation's squeeze target, and how far its control point
    travels between them (m). {} without a squeeze target."""
    import mujoco

    if grasp.squeeze_theta is None:
        return {}
    scratch = mujoco.MjData(model)
    start = sh.actuator_targets(model, approach.theta_pre)
    goal = sh.actuator_targets(model, grasp.squeeze_theta)
    place(model, scratch, index, grasp.pose, approach.theta_pre)
    before = scratch.site_xpos[index.tip_site].copy()
    place(model, scratch, index, grasp.pose, grasp.squeeze_theta)
    after = scratch.site_xpos[index.tip_site].copy()
    paths = {}
    for k in np.flatnonzero(grasp.grip):
        acts = index.posture_act[k]
        paths[int(k)] = (start[acts], goal[acts], float(np.linalg.norm(after[k] - before[k])))
    return paths


def _rotate(pose: np.ndarray, v: np.ndarray) -> np.ndarray:
    return pose[:3, :3] @ v


def record_tick(trace: Trace, data, index: SceneIndex, t: float, phase: int, state: ContactState,
                avg_force: WindowAverage, avg_ratio: WindowAverage, target_n, stiffness) -> None:
    ratio_now = np.where(state.in_contact, state.ratio, 0.0)
    trace.t_s.append(t)
    trace.phase.append(phase)
    trace.raw_force_n.append(state.force_n.copy())
    trace.force_n.append(avg_force.push(state.force_n))
    trace.ratio.append(avg_ratio.push(ratio_now))
    trace.bound_n.append(state.bound_n.copy())
    trace.target_n.append(np.array(target_n, float))
    trace.stiffness_n_per_m.append(np.array(stiffness, float))
    trace.in_contact.append(state.in_contact.copy())
    trace.normal_w.append(state.normal_w.copy())
    tips = index.tip_site if index.fingertip_site is None else index.fingertip_site
    trace.tip_pos.append(data.site_xpos[tips].copy())
    quats = np.empty((len(tips), 4))
    import mujoco
    for i, s in enumerate(tips):
        mujoco.mju_mat2Quat(quats[i], data.site_xmat[s])
    trace.tip_quat.append(quats)
    trace.object_pos.append(data.xpos[index.object_body].copy())
    trace.object_quat.append(data.xquat[index.object_body].copy())
    trace.root_pos.append(data.mocap_pos[index.root_mocap].copy() if index.root_mocap >= 0 else np.zeros(3))
    palm_rot = data.xmat[index.palm_body].reshape(3, 3)
    trace.object_in_palm.append(palm_rot.T @ (data.xipos[index.object_body] - data.xpos[index.palm_body]))


# -- 6. bookkeeping ------------------------------------------------------------------------------

def summarize(trace: Trace, cfg) -> dict:
    """Peaks, bounds, margin, violations, held and success from the trace (DESIGN §3), and when
    each grip finger first touched and the force ramp and the lift began (s, simulated).

    A finger's contact can move between surfaces of different F* (a pad sliding off a rim bead onto
    the wall), so its ratio is taken tick by tick: finger_peak_ratio = max_t f_k(t) / F*_k(t) (f
    window-averaged, F* where the contact then is), margin = 1 / max_k finger_peak_ratio -- DESIGN's
    min_k F*_k / f_peak,k for a finger that stays on one surface -- and finger_bound_n = F*_k at the
    tick of that peak. finger_peak_force_n is the largest force at any tick (the MCAP's peak), which
    may lie on a stronger surface, so min_k finger_bound_n / finger_peak_force_n can fall below the
    margin (the default run: 1.23 against 1.34)."""
    touching = trace.in_contact.any(axis=1)
    first = int(np.argmax(touching)) if touching.any() else len(trace.t_s)
    live = np.arange(len(trace.t_s)) >= first
    ratio = np.where(live[:, None], trace.ratio, 0.0)
    force = np.where(live[:, None], trace.force_n, 0.0)
    peak_force = force.max(axis=0) if len(force) else np.zeros(len(trace.fingers))
    peak_ratio = ratio.max(axis=0) if len(ratio) else np.zeros(len(trace.fingers))
    at_peak = ratio.argmax(axis=0) if len(ratio) else np.zeros(len(trace.fingers), int)
    bound_at_peak = np.array([trace.bound_n[i, k] for k, i in enumerate(at_peak)])
    violated = peak_ratio > 1.0
    touched = (trace.in_contact & live[:, None]).any(axis=0)
    margins = np.where(touched & (peak_ratio > 0), 1.0 / np.where(peak_ratio > 0, peak_ratio, 1.0), np.inf)
    margin = float(margins.min()) if np.isfinite(margins).any() else None
    hold = trace.phase == PHASES.index("hold")
    lift0 = int(np.argmax(trace.phase == PHASES.index("lift"))) if (trace.phase >= 3).any() else len(trace.t_s) - 1
    # the hand itself, not its mocap target: the root's weld gives under the load it lifts
    slip = float(np.linalg.norm(trace.object_in_palm[-1] - trace.object_in_palm[lift0]))
    rise = float(trace.object_pos[-1, 2] - trace.object_pos[lift0, 2])
    held = bool(hold.any() and slip <= float(cfg.held.slip_threshold_m)
                and rise >= float(cfg.held.min_lift_fraction) * float(cfg.lift.height_m))
    return {"first_contact_s": float(trace.t_s[first]) if first < len(trace.t_s) else None,
            "finger_peak_force_n": peak_force, "finger_peak_ratio": peak_ratio,
            "finger_bound_n": bound_at_peak, "finger_violated": violated, "finger_touched": touched,
            "violations": int(violated.sum()), "margin": margin, "held": held,
            "success": bool(held and not violated.any()), "slip_m": slip, "object_rise_m": rise,
            "ticks": len(trace.t_s), "sim_seconds": float(trace.t_s[-1] + trace.control_dt_s),
            "final_target_n": np.asarray(trace.target_n[-1], float) if len(trace.target_n) else
            np.full(len(trace.fingers), np.nan),
            "finger_first_touch_s": np.asarray(trace.touch_s, float) if len(trace.touch_s) else
            np.full(len(trace.fingers), np.nan),
            "ramp_s": trace.ramp_s, "lift_s": trace.lift_s}


def grip_record(summary: dict, approach: Approach, targets: Targets, f_hold: dict, physics: dict,
                selection: dict, lam: float, cfg, hand_cfg) -> dict:
    """grip.json: the summary with every model, solver, friction and threshold setting."""
    from omegaconf import OmegaConf

    fingers = list(sh.FINGERS)
    vec = lambda a: [json_number(v) for v in a]
    return {
        "ok": True, "error": None, "grasp": str(cfg.grasp), "condition": targets.condition,
        "lambda": lam, "fingers": fingers,
        "grip_fingers": [bool(np.isfinite(t)) for t in targets.target_n],
        "finger_peak_force_n": vec(summary["finger_peak_force_n"]),
        "finger_bound_n": vec(summary["finger_bound_n"]),
        "finger_peak_ratio": vec(summary["finger_peak_ratio"]),
        "finger_violated": [bool(v) for v in summary["finger_violated"]],
        "finger_touched": [bool(v) for v in summary["finger_touched"]],
        "finger_target_n": vec(targets.target_n), "finger_force_limit_n": vec(targets.limit_n),
        # adaptive targets move at run time (the weakest F* each finger touched, the rebalancing on
        # MuJoCo's contacts): the planned ones above, the last control step's here
        "finger_final_target_n": vec(np.where(np.isfinite(targets.target_n), summary["final_target_n"], np.nan)),
        "finger_saturated": [bool(s) for s in targets.saturated],
        "finger_stiffness_factor": vec(targets.stiffness_factor),
        "k_base_n_per_m": targets.k_base_n_per_m, "f_max_n": targets.f_max_n,
        "f_hold_n": f_hold["f_hold_n"], "f_hold_inputs": {k: v for k, v in f_hold.items() if k != "f_hold_n"},
        "margin": summary["margin"], "violations": summary["violations"], "held": summary["held"],
        "success": summary["success"], "feasible": targets.feasible,
        "feasible_reason": targets.feasible_reason, "saturated": bool(targets.saturated.any()),
        "slip_m": summary["slip_m"], "object_rise_m": summary["object_rise_m"],
        "first_contact_s": summary["first_contact_s"], "control_ticks": summary["ticks"],
        "finger_first_touch_s": vec(summary["finger_first_touch_s"]),   # null: never touched
        "phase_start_s": {"ramp": summary["ramp_s"], "lift": summary["lift_s"]},
        "sim_seconds": summary["sim_seconds"],
        "approach": {"planner": approach.planner, "retreat_m": approach.retreat_m,
                     "open_fraction": approach.open_fraction, "collision_free": approach.collision_free,
                     "min_distance_m": approach.min_distance_m, "tried": approach.tried,
                     "axis": approach.axis.tolist()},
        "object": {"mass_kg": physics["mass_kg"], "friction_static": physics["friction_static"],
                   "friction_dynamic": physics.get("friction_dynamic"),
                   "collision": physics.get("collision")},
        "pick_index": selection.get(str(cfg.grasp), {}).get("index"),
        "settings": OmegaConf.to_container(cfg, resolve=True),
        "hand": {"name": str(hand_cfg.get("name", "shadow")),
                 "torque_control": "site-actuator Cartesian impedance + weak joint posture servos; "
                                   "joint torques clamped to the MJCF actuator force ranges",
                 "gravity_compensation": True},
    }


def result_record(record: dict) -> dict:
    """result.grip for run.json (DESIGN §3)."""
    keys = ("ok", "error", "grasp", "condition", "lambda", "finger_peak_force_n", "finger_bound_n",
            "f_hold_n", "margin", "violations", "held", "success", "feasible", "feasible_reason",
            "saturated")
    return {k: record.get(k) for k in keys}


def write_unavailable(out: Path, cfg, lam: float, reason: str) -> dict:
    """No pick to execute, or one that cannot be approached (:func:`approach_blocked`): grip.json
    says why, an MCAP with no messages (the foxglove writer records a channel with its first
    message), a picture. With no grasp there is none that can be held within its bounds:
    ``feasible`` is false, with the reason (the selection's -- at a small lambda every candidate
    has a contact under lambda F_max -- or the approach's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    record = {"ok": False, "error": reason, "grasp": str(cfg.grasp), "condition": str(cfg.condition),
              "lambda": lam, "finger_peak_force_n": None, "finger_bound_n": None, "f_hold_n": None,
              "margin": None, "violations": None, "held": False, "success": False, "feasible": False,
              "feasible_reason": reason, "saturated": None}
    (out / "grip.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    write_mcap(out / "grip.mcap", None)
    fig = plt.figure(figsize=(6, 2))
    fig.text(0.5, 0.5, f"grip not run: {reason}", ha="center", va="center", wrap=True)
    fig.savefig(out / "grip.png", dpi=int(cfg.picture.dpi), metadata={"Software": None})
    plt.close(fig)
    return result_record(record)


# -- outputs -------------------------------------------------------------------------------------

FINGERS_SCHEMA = {
    "title": "graspsense.GripFingers", "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "simulated time, s"},
        "phase": {"type": "string"},
        "fingers": {"type": "array", "items": {"type": "string"}},
        "force_n": {"type": "array", "items": {"type": "number"},
                    "description": "critical-contact normal force averaged over the violation window, N"},
        "raw_force_n": {"type": "array", "items": {"type": "number"}},
        "bound_n": {"type": "array", "items": {"type": ["number", "null"]},
                    "description": "admissible force F* at the critical contact, N"},
        "ratio": {"type": "array", "items": {"type": "number"},
                  "description": "f / F* averaged over the violation window"},
        "target_n": {"type": "array", "items": {"type": "number"}},
        "stiffness_n_per_m": {"type": "array", "items": {"type": "number"}},
        "in_contact": {"type": "array", "items": {"type": "boolean"}},
    },
}


def write_mcap(path: Path, trace: Trace | None) -> None:
    """grip.mcap: per control step one message on each channel, log time = simulated time.

    /grip/fingers (JSON, graspsense.GripFingers), /grip/tips (foxglove.PosesInFrame, the five
    fingertips), /grip/object (foxglove.PoseInFrame), /tf (foxglove.FrameTransforms: world ->
    object, hand_root, tips). Bytes depend on the trace only.
    """
    import foxglove
    from foxglove import Channel, Context, Schema
    from foxglove.channels import FrameTransformsChannel, PoseInFrameChannel, PosesInFrameChannel
    from foxglove.messages import (FrameTransform, FrameTransforms, Pose, PoseInFrame, PosesInFrame,
                                   Quaternion, Timestamp, Vector3)

    context = Context()
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=context)
    schema = Schema(name="graspsense.GripFingers", encoding="jsonschema",
                    data=json.dumps(FINGERS_SCHEMA, sort_keys=True).encode())
    fingers_ch = Channel(FINGERS_TOPIC, schema=schema, message_encoding="json", context=context)
    tips_ch = PosesInFrameChannel(TIPS_TOPIC, context=context)
    object_ch = PoseInFrameChannel(OBJECT_TOPIC, context=context)
    tf_ch = FrameTransformsChannel(TF_TOPIC, context=context)
    if trace is not None:
        def pose(p, q):  # q is MuJoCo's (w, x, y, z)
            return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                        orientation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])))
        names = list(trace.fingers)
        for i, t in enumerate(trace.t_s):
            ns = int(round(float(t) * 1e9))
            stamp = Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
            fingers_ch.log({
                "t_s": float(t), "phase": PHASES[int(trace.phase[i])], "fingers": names,
                "force_n": [float(v) for v in trace.force_n[i]],
                "raw_force_n": [float(v) for v in trace.raw_force_n[i]],
                "bound_n": [json_number(v) for v in trace.bound_n[i]],
                "ratio": [float(v) for v in trace.ratio[i]],
                "target_n": [float(v) for v in trace.target_n[i]],
                "stiffness_n_per_m": [float(v) for v in trace.stiffness_n_per_m[i]],
                "in_contact": [bool(v) for v in trace.in_contact[i]]}, log_time=ns)
            tips = [pose(trace.tip_pos[i, k], trace.tip_quat[i, k]) for k in range(len(names))]
            tips_ch.log(PosesInFrame(timestamp=stamp, frame_id="world", poses=tips), log_time=ns)
            obj = pose(trace.object_pos[i], trace.object_quat[i])
            object_ch.log(PoseInFrame(timestamp=stamp, frame_id="world", pose=obj), log_time=ns)
            frames = [("object", trace.object_pos[i], trace.object_quat[i])]
            frames += [(f"tip_{f}", trace.tip_pos[i, k], trace.tip_quat[i, k]) for k, f in enumerate(names)]
            transforms = [FrameTransform(
                timestamp=stamp, parent_frame_id="world", child_frame_id=child,
                translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])))
                for child, p, q in frames]
            tf_ch.log(FrameTransforms(transforms=transforms), log_time=ns)
    writer.close()


def draw_picture(path: Path, trace: Trace, forcemap: ForceMap, summary: dict, cfg) -> None:
    """grip.png: fingertip force vectors on the object at the most critical instant, coloured by
    f/F* (green < near_limit_ratio <= yellow <= 1 < red), beside the per-finger force traces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pic = cfg.picture
    ticks = np.arange(len(trace.t_s))
    first = summary["first_contact_s"]
    live = trace.t_s >= (first if first is not None else np.inf)
    crit = int(np.argmax(np.where(live, trace.ratio.max(axis=1), -1.0))) if live.any() else len(ticks) - 1
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    step = max(1, len(forcemap.points_m) // int(pic.object_points))
    rot = _quat_to_mat(trace.object_quat[crit])
    pts = forcemap.points_m[::step] @ rot.T + trace.object_pos[crit]
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1, c="0.7", alpha=0.4, depthshade=False)
    scale = float(pic.arrow_length_m) / max(float(trace.force_n[crit].max()), 1e-9)
    near = float(cfg.near_limit_ratio)
    for k, name in enumerate(trace.fingers):
        tip = trace.tip_pos[crit, k]
        ax.scatter(*tip, s=12, c="k")
        if not trace.in_contact[crit, k]:
            continue
        r = trace.ratio[crit, k]
        colour = "tab:green" if r < near else ("gold" if r <= 1.0 else "tab:red")
        vec = trace.normal_w[crit, k] * trace.force_n[crit, k] * scale
        ax.quiver(*tip, *vec, color=colour, linewidth=2.5, arrow_length_ratio=0.25)
        ax.text(*(tip + vec), f"{name} {trace.force_n[crit, k]:.3g} N ({r:.2f})", fontsize=7)
    ax.set_title(f"{cfg.grasp} / {cfg.condition}: t = {trace.t_s[crit]:.2f} s", fontsize=9)
    _equal_axes(ax, np.vstack([pts, trace.tip_pos[crit]]))
    ax2 = fig.add_subplot(1, 2, 2)
    colours = plt.get_cmap("tab10")
    for k, name in enumerate(trace.fingers):
        if not trace.in_contact[:, k].any():
            continue
        ax2.plot(trace.t_s, trace.force_n[:, k], color=colours(k), label=f"{name} f")
        ax2.plot(trace.t_s, trace.bound_n[:, k], color=colours(k), linestyle="--", linewidth=0.8)
    for name in PHASES[1:]:
        idx = np.flatnonzero(trace.phase == PHASES.index(name))
        if len(idx):
            ax2.axvline(trace.t_s[idx[0]], color="0.8", linewidth=0.8)
            ax2.text(trace.t_s[idx[0]], 0, name, fontsize=7, rotation=90, va="bottom")
    ax2.set_xlabel("simulated time [s]")
    ax2.set_ylabel("normal force [N] (dashed: F* at the critical contact)")
    ax2.set_yscale("symlog", linthresh=0.01)
    margin = summary["margin"]
    ax2.set_title(f"violations {summary['violations']}/{int(summary['finger_touched'].sum())}, "
                  f"margin {margin if margin is None else round(margin, 2)}, held {summary['held']}",
                  fontsize=9)
    ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=int(pic.dpi), metadata={"Software": None})
    plt.close(fig)


def _equal_axes(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + 1e-3
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z), by MuJoCo's own conversion."""
    import mujoco

    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(q, dtype=np.float64))
    return rot.reshape(3, 3)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v
