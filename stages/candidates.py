"""Grasp candidates: K Shadow Hand grasps by force-closure energy optimisation, validated in MuJoCo
(paper §III-D.1-2, in the manner of DexGraspNet).

Reads   perceive: object.glb, object.json · asset: collision.xml, physics.json (mass, friction,
        rim_bead: the height rim claws aim at)
Writes  candidates.npz (stages/README.md) · candidates.csv (one row per candidate, with its
        reasons) · protocol.json (the validation protocol) · best.png (the best validated grasps)
Config  hand.* · candidates.* · material.friction_static

Steps:
1. ``collision_cloud``  samples of what MuJoCo collides (the asset's collision.xml geoms: ring
                        walls grown inward), with the mesh's surface normals (grasp_energy.py)
2. ``initial_grasps``   hand around the convex hull, palm facing it at a gap: from above (rims)
                        and from the side at uniform heights, jittered (tilt, roll, joints), seeded;
                        shares of them as thumb-opposed pinch templates: across the rim, and across
                        a horizontal section that a pre-shape's opening spans (stems, cup walls);
                        the pinches across the top bent into claws round the rim (``_rim_claw``:
                        each pad on the rim's outline by IK, the thumb opposite); on heavy
                        objects, enveloping starts with the palm on the hull (a share of the side
                        ones with the finger stack centred on a thin band: a stem)
3. ``synthesise``       the fingertip starts by ``optimise``: one torch batch of annealed RMSProp
                        steps, contact switching and Metropolis acceptance on E = E_fc + E_dis +
                        E_pen + E_self + E_joint (+ table), E_fc with solved contact force shares
                        (grasp_energy.contact_force_shares) on a smoothed normal field; then
                        ``refine`` (descent only, contacts fixed, E_dis sharpened) and
                        ``settle_contacts`` (contacts onto the surface), and ``clear_penetration``
                        (fingers backed out of what MuJoCo collides); the claws get only those
                        last three (``polish``). The enveloping starts of a
                        heavy object (palm on the hull) by ``seat_wraps``: closed by the finger
                        servos in MuJoCo and seated in the hand, the grasp recorded relative to
                        the seated object
4. ``validate``         MuJoCo, DexGraspNet's simulator test (the asset's collision model, the
                        object a free body at its real mass, no table, gravity off, the MJCF's
                        actuators and force ranges): place (penetration measured at the grasp),
                        fingers backed off, close onto the surface and press each contact with
                        its share of the grip force through the servos (J^T F / kp: ``squeeze_plan``;
                        an enveloping grasp closes its servos toward its closing targets instead),
                        a guarded closed loop on the fingers' contact sensors holding each finger
                        at its planned force (``grip_update``) while a weld holds the object at its
                        pose; settle, release (weld off, targets frozen), then a force
                        = the object's weight m g along ±x ±y ±z for disturbance_s each; pass =
                        within max_displacement_m and max_rotation_deg of the released pose
                        throughout and initial penetration < max_penetration_m; the contacts
                        carrying force at the end of the held squeeze are kept for select's
                        force-closure score (``squeeze_contacts``)
5. ``grasp_zone``       reporting only: the zone (object.json) holding most of a grasp's contacts,
                        ties to the lowest contact's zone. The force map and zone labels never enter
                        generation or validation.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .artifact_io import save_npz_deterministic
from .errors import UserError, check_choice, check_integer, check_numbers, check_positive, check_ranges
from . import shadow_hand as sh
from .symmetry import plane_basis
from .workflow import Stage
from .zones import zone_of

STAGE = Stage(name="candidates", reads=("perceive", "asset"),
              config=("hand", "candidates", "material.friction_static"), code_version=23,
              writes=("candidates.npz", "candidates.csv", "protocol.json", "best.png"),
              run_only=("progress",), model_files=sh.hand_model_files)

log = logging.getLogger("graspsense.candidates")

TERMS = ("fc", "dis", "pen", "self", "joint", "table")

#: Start families closed by the auto-grasp (seat_wraps) rather than optimised.
WRAP_KINDS = ("wrap", "top_wrap", "section_wrap")
#: Start families whose contacts the start already places: refined and settled, not annealed.
POLISH_KINDS = ("rim_claw",)
#: Second seed word of the rim claws' own random stream ([seed, this]).
CLAW_STREAM = 1
#: Second seed word of the section wraps' own random stream ([seed, this]).
SECTION_WRAP_STREAM = 2


def run(ctx) -> dict:
    import trimesh

    check(ctx.cfg)
    cfg, hand_cfg = ctx.cfg.candidates, ctx.cfg.hand
    info = json.loads(ctx.input("perceive", "object.json").read_text())
    physics = json.loads(ctx.input("asset", "physics.json").read_text())
    mesh = trimesh.load(ctx.input("perceive", "object.glb"), force="mesh")
    collision_xml = ctx.input("asset", "collision.xml")

    problem = build_problem(mesh, info, collision_xml, physics, hand_cfg, cfg)
    started = time.perf_counter()
    init = initial_grasps(problem, mesh, cfg)
    grasps = synthesise(problem, init, cfg, progress=bool(ctx.cfg.progress))
    seconds_optimise = time.perf_counter() - started
    started = time.perf_counter()
    outcome = validate(problem, grasps, cfg.validation)
    seconds_validate = time.perf_counter() - started

    zones = [grasp_zone(c, info.get("zones") or {}) for c in grasps["contact_pos_m"]]
    write_candidates(ctx.out, grasps, outcome, zones)
    (ctx.out / "protocol.json").write_text(json.dumps(protocol(cfg, physics, problem), indent=2,
                                                      sort_keys=True))
    draw_best(ctx.out / "best.png", mesh, problem, grasps, outcome, int(cfg.report.best_count))
    return summarise(grasps, outcome, zones, seconds_optimise, seconds_validate, problem)


# -- 0. the problem: hand kinematics, object samples, contact slots --------------------------------

@dataclass
class Problem:
    kin: Any                 # shadow_hand.HandKinematics
    cloud: Any               # grasp_energy.ObjectCloud
    slots: list              # per slot: LongTensor of contact-candidate indices
    slot_fingers: list       # per slot: finger names
    lower: Any               # (24,) effective joint limits (J1 capped so that its coupled J0 fits)
    upper: Any
    j0: Any
    j1: Any
    ratio: float
    slack_rad: float         # J0 = max(0, ratio * J1 - slack_rad) (conf/hand coupling)
    bead_z_m: float | None   # the rolled rim's equator (physics.json rim_bead centre), if any
    self_pairs: Any          # (2,Q) long: keypoint pairs on different fingers
    weights: dict
    fc_scale_m: float        # torques in E_fc are divided by this
    normal_smoothing_m: float  # width of the contact normal field's smoothing (0: nearest sample)
    normal_neighbours: int   # samples averaged into a smoothed normal
    force_bounds: Any        # (lower, upper) contact force shares of E_fc, or None: unit forces
    pen_bound_m: float
    clearance_m: Any         # (G,) m per hand geom: contact links clearance_m, others link_clearance_m
    model_hold: Any          # MjModel of the validation: hand, free object, hold weld, no gravity
    mass_kg: float
    friction: float          # the material's static friction (hand-object contacts)
    device: str


def check(cfg) -> None:
    """The stage's config view (hand, candidates, material.friction_static) -> UserError
    (:func:`check_config`, :func:`shadow_hand.check_config`)."""
    check_config(cfg.candidates)
    sh.check_config(cfg.hand)


def check_config(cfg) -> None:
    """Settings no run could work with -> UserError naming the key, before anything is built."""
    from omegaconf import OmegaConf

    check_choice("candidates.device", cfg.device, DEVICES)
    for key in ("num_candidates", "torch_threads", "validation.threads", "optimiser.stepsize_period",
                "optimiser.annealing_period", "init.claw_iterations", "report.best_count",
                "object.normal_neighbours", "object.n_points", "object.n_pen_points",
                "validation.squeeze_contacts_max", "validation.sim.memory_mb", "validation.squeeze_iterations"):
        check_integer(f"candidates.{key}", OmegaConf.select(cfg, key), 1)
    check_ranges(cfg, "candidates",
                 positive=("validation.sim.timestep_s", "validation.control_period_s", "optimiser.step_size",
                           "optimiser.refine_step_size"),
                 fractions=("init.top_fraction",))
    for key, length in (("init.palm_point_m", 3), ("init.gap_m", 2), ("init.top_gap_m", 2),
                        ("validation.sim.solref", 2), ("validation.hold_solref", 2)):
        check_numbers(f"candidates.{key}", OmegaConf.select(cfg, key), length)
    check_numbers("candidates.optimiser.settle_step_scales", cfg.optimiser.settle_step_scales, positive=True)
    if not float(cfg.object.oversample) >= 1.0:
        raise UserError(f"candidates.object.oversample={cfg.object.oversample}: expected a number >= 1")
    check_positive("candidates.object.capsule_density", cfg.object.capsule_density,
                   "capsules sampled that many times as densely as the rest")
    slots = [list(slot) for slot in cfg.contacts.slots]
    if not slots or not all(slots) or any(str(f) not in sh.FINGERS for slot in slots for f in slot):
        raise UserError(f"candidates.contacts.slots={slots}: expected a non-empty list of non-empty "
                        f"lists of fingers from {', '.join(sh.FINGERS)}")
    bounds = cfg.energy.fc_force_share
    if bounds is not None and len(bounds) != 2:
        raise UserError(f"candidates.energy.fc_force_share={list(bounds)}: expected [lower, upper] or null")
    postures = {"init.theta_mu_rad": [cfg.init.theta_mu_rad], "init.pinch_theta_rad": [cfg.init.pinch_theta_rad],
                "init.section_pinch_theta_rad": list(cfg.init.section_pinch_theta_rad),
                "wrap.closed_theta_rad": [cfg.wrap.closed_theta_rad]}
    for key, vectors in postures.items():
        if any(len(v) != len(sh.JOINT_NAMES) for v in vectors):
            raise UserError(f"candidates.{key}: expected {len(sh.JOINT_NAMES)} joint angles (JOINT_NAMES order) each")
    for d in cfg.validation.disturbance_directions:
        if len(d) != 3 or not np.linalg.norm(np.asarray(d, float)) > 0:
            raise UserError(f"candidates.validation.disturbance_directions: {list(d)}: expected non-zero 3-vectors")


#: ``candidates.device`` choices.
DEVICES = ("cpu", "cuda")


def resolve_device(name: str) -> str:
    import torch

    if name == "cuda" and not torch.cuda.is_available():
        log.warning("candidates.device=cuda: no GPU available, using the CPU")
        return "cpu"
    return name


#: The equality weld object <-> world that holds the object during placement and squeeze.
HOLD_WELD = "validation_hold"


def validation_model(collision_xml: Path, physics: dict, hand_cfg, vcfg):
    """The validation scene (DexGraspNet's simulator test): hand + free object at its real mass,
    gravity off, no table, and an equality weld :data:`HOLD_WELD` of the object to the world at its
    start pose (its reference pose qpos0 = the object frame), switched on and off per step through
    ``eq_active`` (:func:`protocol_schedule`). Returns the compiled MjModel."""
    import mujoco

    sim = {**dict(vcfg.sim), "gravity": False}
    spec = sh.grasp_scene_spec(collision_xml, physics, hand_cfg, sim)
    # weld data: anchor (3), relative pose pos (3) + quat (4), torque scale: the object at the
    # world origin = its start pose (world = object frame)
    weld = np.zeros(mujoco.mjNEQDATA)
    weld[6], weld[10] = 1.0, 1.0
    spec.add_equality(name=HOLD_WELD, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1=sh.OBJECT_BODY, data=weld.tolist(), solref=[float(v) for v in vcfg.hold_solref])
    return sh.compile_scene(spec)


def build_problem(mesh, info: dict, collision_xml: Path, physics: dict, hand_cfg, cfg) -> Problem:
    """Everything the optimiser and the validation share, built once."""
    import torch

    from . import grasp_energy as ge

    device = resolve_device(str(cfg.device))
    torch.set_num_threads(int(cfg.torch_threads))
    model_hold = validation_model(collision_xml, physics, hand_cfg, cfg.validation)
    kin = sh.HandKinematics(model_hold, hand_cfg, device=device)
    scale = fc_torque_length(cfg.energy, mesh)
    # distances and penetrations against what MuJoCo collides (the inward-grown ring walls)
    cloud = ge.collision_cloud(model_hold, sh.OBJECT_BODY, int(cfg.object.n_points),
                               int(cfg.object.n_pen_points), int(cfg.seed),
                               float(cfg.object.seam_m), mesh=mesh, device=device,
                               capsule_density=float(cfg.object.capsule_density),
                               oversample=float(cfg.object.oversample))
    fingers = kin.contacts["finger"].cpu().numpy()
    slot_fingers = [[str(f) for f in slot] for slot in cfg.contacts.slots]   # checked by check_config
    slots = [torch.as_tensor(np.flatnonzero(np.isin(fingers, [sh.FINGERS.index(f) for f in slot])),
                             device=device) for slot in slot_fingers]
    limits = sh.joint_limits(model_hold)
    j0, j1, ratio = sh.coupled_indices(hand_cfg)
    upper = limits[:, 1].copy()
    slack = float(hand_cfg["coupling"]["slack_rad"])
    upper[j1] = np.minimum(upper[j1], (limits[j0, 1] + slack) / ratio)
    kp_finger = kin.keypoints["finger"]
    pairs = (kp_finger[:, None] != kp_finger[None, :]) & (kp_finger[:, None] >= 0) & (kp_finger[None, :] >= 0)
    pairs = torch.triu(pairs, diagonal=1).nonzero().T.contiguous()
    t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)
    # the links that carry contact candidates may touch; every other link keeps further off, so
    # that no unplanned contact (a phalanx lying on a rim) does the squeezing
    contact_links = {str(g) for f in sh.FINGERS for g in hand_cfg["contacts"]["links"][f]}
    clearance = t([float(cfg.object.clearance_m) if n in contact_links else float(cfg.object.link_clearance_m)
                   for n in kin.geoms.names])
    return Problem(kin=kin, cloud=cloud, slots=slots, slot_fingers=slot_fingers,
                   lower=t(limits[:, 0]), upper=t(upper), j0=torch.as_tensor(j0, device=device),
                   j1=torch.as_tensor(j1, device=device), ratio=ratio, slack_rad=slack, self_pairs=pairs,
                   weights={k: float(cfg.energy[f"w_{k}"]) for k in TERMS}, fc_scale_m=scale,
                   normal_smoothing_m=float(cfg.object.normal_smoothing_m),
                   normal_neighbours=int(cfg.object.normal_neighbours),
                   force_bounds=force_share_bounds(cfg.energy),
                   pen_bound_m=float(cfg.object.pen_bound_m),
                   clearance_m=clearance, model_hold=model_hold, mass_kg=float(physics["mass_kg"]),
                   bead_z_m=(float(physics["rim_bead"]["centre_z_m"]) if physics.get("rim_bead") else None),
                   friction=float(physics["friction_static"]), device=device)


def fc_torque_length(energy_cfg, mesh) -> float:
    """m: the length torques in E_fc are divided by -- ``energy.fc_torque_length_m``, or where that
    is null the object's bounding radius (half its bounding-box diagonal), so that a torque
    imbalance at the object's scale weighs as much as a force imbalance."""
    value = energy_cfg.fc_torque_length_m
    if value is None:
        return float(np.linalg.norm(mesh.extents) / 2)
    if float(value) <= 0:
        raise UserError(f"candidates.energy.fc_torque_length_m={value}: expected a positive length or null")
    return float(value)


def force_share_bounds(energy_cfg):
    """(lower, upper) of the contact force shares E_fc may choose, or None (unit forces)."""
    bounds = energy_cfg.fc_force_share
    if bounds is None:
        return None
    lower, upper = (float(b) for b in bounds)
    if not 0.0 <= lower <= 1.0 <= upper:
        raise UserError(f"candidates.energy.fc_force_share={list(bounds)}: expected [lower, upper] "
                        "with 0 <= lower <= 1 <= upper (shares of the mean contact force)")
    return lower, upper


# -- 1./3. energy ----------------------------------------------------------------------------------

def coupled(problem: Problem, theta):
    """(B,24) with each J0 where the MJCF's tendon coupling puts it when J1 closes the finger:
    max(0, ratio * J1 - slack_rad), the extension end of the tendon's slack (conf/hand)."""
    theta = theta.clone()
    theta[:, problem.j0] = sh.coupled_j0(theta[:, problem.j1], problem.ratio, problem.slack_rad)
    return theta


def within_limits(problem: Problem, theta):
    """(B,24): theta clamped to the joint limits, then coupled (:func:`coupled`); a float64 theta
    stays float64 (the float32 limits promote)."""
    import torch

    return coupled(problem, torch.maximum(torch.minimum(theta, problem.upper), problem.lower))


def contact_points(problem: Problem, frames, index):
    """(B,S,3) m: the chosen contact candidates (index (B,S) into kin.contacts) in the object frame."""
    import torch

    rots, poss = frames
    body = problem.kin.contacts["body"][index]
    local = problem.kin.contacts["local"][index]
    rows = torch.arange(index.shape[0], device=index.device)[:, None]
    return poss[rows, body] + (rots[rows, body] @ local.unsqueeze(-1)).squeeze(-1)


def contact_axes(problem: Problem, frames, index):
    """(B,S,3) unit: the capsule axes (proximal -> distal) of the chosen contact candidates' links
    (index (B,S) into kin.contacts) in the object frame."""
    import torch

    rots, _ = frames
    body = problem.kin.contacts["body"][index]
    axis = problem.kin.contacts["axis"][index]
    rows = torch.arange(index.shape[0], device=index.device)[:, None]
    return (rots[rows, body] @ axis.unsqueeze(-1)).squeeze(-1)


def energy(problem: Problem, pose, index):
    """Total energy (B,) and its terms {name: (B,)} plus contacts, for pose (B,33) = (t, r6d, θ)."""
    from . import grasp_energy as ge

    t, r6d, theta = pose[:, :3], pose[:, 3:9], coupled(problem, pose[:, 9:])
    frames = problem.kin.forward(t, sh.rotation_from_r6d(r6d), theta)
    x = contact_points(problem, frames, index)
    distance, _, normal = ge.nearest_surface(problem.cloud, x, problem.normal_smoothing_m, problem.normal_neighbours)
    kp = problem.kin.keypoints
    spheres = problem.kin.points_in_world(frames, kp["body"], kp["local"])
    pen, deepest = ge.penetration_energy(problem.cloud, problem.kin.geoms, frames, problem.pen_bound_m,
                                          problem.clearance_m)
    terms = {
        "fc": ge.force_closure_energy(x, normal, problem.fc_scale_m, problem.force_bounds),
        "dis": ge.distance_energy(distance),
        "pen": pen,
        "self": ge.self_penetration_energy(spheres, kp["radius"], problem.self_pairs),
        "joint": ge.joint_limit_energy(pose[:, 9:], problem.lower, problem.upper),
        "table": ge.table_energy(spheres, kp["radius"], 0.0),
    }
    total = sum(problem.weights[k] * v for k, v in terms.items())
    return total, terms, {"x": x, "normal": normal, "distance": distance, "deepest": deepest,
                          "frames": frames}


# -- 2. initialisation ----------------------------------------------------------------------------

def initial_grasps(problem: Problem, mesh, cfg) -> dict:
    """K seeded start grasps around the object, palm facing it at a gap from the convex hull.

    Two families (DexGraspNet's hull initialisation, with the approach spread over the object so
    every part of it is tried): a share ``init.top_fraction`` comes from above (palm down over the
    hull's top, roll uniform: rims), the rest from the side at heights uniform over the object
    (walls, bowls, stems), the approach horizontal toward the symmetry axis and the thumb side of
    the palm up or down (fingers wrapping around the axis). Every approach is tilted within
    ``jitter_tilt_deg``, rolled within ``roll_jitter_deg``, and the palm point ``palm_point_m``
    put ``gap_m`` off the hull; joints are the open pre-grasp ``theta_mu_rad`` with Gaussian
    jitter. A share ``init.pinch_fraction`` of the top hands is replaced by the thumb-opposed rim
    pinch template (:func:`_rim_pinch_poses`, joints ``pinch_theta_rad`` with the same jitter), and
    a share ``init.top_section_fraction`` by a pinch across the top (:func:`_section_pinch_poses`,
    palm down), of which a share ``init.claw_fraction`` is bent into a claw round the rim
    (:func:`_rim_claw`: kind ``rim_claw``, polished by :func:`polish` rather than annealed). On
    an object at least ``init.wrap_min_weight_n`` heavy a share ``init.wrap_fraction`` of all
    hands become enveloping-grasp starts (kinds ``wrap`` from the side, ``top_wrap`` from
    above; :func:`seat_wraps` closes them): the approach untilted (side: unrolled too), the hull
    point ``init.wrap_palm_along_m`` from ``palm_point_m`` toward the knuckles and
    ``init.wrap_gap_m`` off the palm, the hand open; a share ``init.wrap_section_fraction`` of the
    side ones (``section_wrap``, :func:`_section_wrap_poses`) centre the finger stack on the
    object's thin band (:func:`thin_heights`: a stem) instead of a uniform height; every wrap is
    then raised until its open hand clears the table plane.

    Returns {"pose": (K,33) float32 tensor, "index": (K,S) long contact choices, "kind": (K,) str
    the start's family: top, side, rim_pinch, top_section, rim_claw, section_pinch, wrap, top_wrap
    or section_wrap}.
    """
    import torch

    k = int(cfg.num_candidates)
    init = cfg.init
    rng = np.random.default_rng(int(cfg.seed))
    hull = mesh.convex_hull
    top = rng.uniform(size=k) < float(init.top_fraction)
    gap = np.where(top, rng.uniform(*[float(g) for g in init.top_gap_m], size=k),
                   rng.uniform(*[float(g) for g in init.gap_m], size=k))
    # side: a ray from the axis at a uniform height and azimuth meets the hull at its outer point
    z_lo, z_hi = hull.bounds[0, 2], hull.bounds[1, 2]
    height = rng.uniform(z_lo + float(init.side_margin_m), z_hi - float(init.side_margin_m), size=k)
    azimuth = rng.uniform(0.0, 2 * np.pi, size=k)
    point, radial = _side_hull_points(hull, height, azimuth)
    normal = radial.copy()
    # top: above the hull's highest point, jittered sideways
    jitter = rng.uniform(-1.0, 1.0, size=(k, 2)) * float(init.top_jitter_m)
    point[top] = np.concatenate([jitter[top], np.full((top.sum(), 1), z_hi)], axis=1)
    normal[top] = [0.0, 0.0, 1.0]
    approach = -_tilt(normal, np.deg2rad(float(init.jitter_tilt_deg)), rng)
    # roll 0 puts the palm's thumb side (+x of the root) up for side grasps
    thumb_side = np.where(rng.uniform(size=k) < 0.5, 0.0, np.pi)
    roll = thumb_side + np.deg2rad(float(init.roll_jitter_deg)) * rng.uniform(-1.0, 1.0, size=k)
    roll[top] = rng.uniform(0.0, 2 * np.pi, size=top.sum())
    rot = _palm_facing(approach, roll)                                   # (K,3,3) object <- root
    palm = np.asarray(init.palm_point_m, dtype=np.float64)
    target = point - approach * gap[:, None]
    # a hand whose thumb side points at the table in a low side grasp is turned round
    flip = ~top & (target[:, 2] < float(init.thumb_up_below_m)) & (rot[:, 2, 0] < 0)
    rot[flip] = _palm_facing(approach[flip], roll[flip] + np.pi)
    t = target - np.einsum("kij,j->ki", rot, palm)
    hull_point = point.copy()                     # where each start meets the hull (top: its top)
    mu = np.tile(np.asarray(init.theta_mu_rad, dtype=np.float64), (k, 1))
    kind = np.where(top, "top", "side").astype("<U16")
    # rim pinches: a share of the top hands is replaced by a thumb-opposed pinch across the rim
    pinch = top & (rng.uniform(size=k) < float(init.pinch_fraction))
    if pinch.any():
        rot[pinch], t[pinch] = _rim_pinch_poses(problem, hull, pinch.sum(), init, rng)
        mu[pinch] = np.asarray(init.pinch_theta_rad, dtype=np.float64)
        kind[pinch] = "rim_pinch"
    # section pinches: a share of the side hands pinch a horizontal section across the axis, with
    # each pre-shape wherever the section fits its opening (a stem with the narrow one, a cup's
    # wall with the wide one)
    sections = [(shape, h) for shape in init.section_pinch_theta_rad
                for h in thin_heights(mesh, _pinch_geometry(problem, shape)[2], init)]
    # top sections: a share of the top hands (replacing rim pinches) pinch across the object's
    # top, palm down over it -- the thumb pad on one side of the rim, the finger pads on the
    # other, all at one height -- with a section pre-shape whose pad opening spans the top
    top_width = 2 * float(np.hypot(hull.vertices[:, 0], hull.vertices[:, 1]).max())
    top_shapes = [shape for shape in init.section_pinch_theta_rad
                  if _pinch_geometry(problem, shape, pads=True)[2] > top_width]
    across = top & (rng.uniform(size=k) < float(init.top_section_fraction))
    z_top = hull.bounds[1, 2] - rng.uniform(*[float(d) for d in init.top_section_depth_m], size=k)
    for i in np.flatnonzero(across if top_shapes else []):
        shape = top_shapes[rng.integers(len(top_shapes))]
        rot_i, t_i = _section_pinch_poses(problem, shape, np.array([z_top[i]]), 1, rng,
                                          palm_down=True, pads=True)
        rot[i], t[i] = rot_i[0], t_i[0]
        mu[i] = np.asarray(shape, dtype=np.float64)
        kind[i] = "top_section"
    if sections:
        side = ~top & (rng.uniform(size=k) < float(init.section_fraction))
        picks = rng.integers(len(sections), size=side.sum())
        for i, j in zip(np.flatnonzero(side), picks):
            shape, height = sections[j]
            rot_i, t_i = _section_pinch_poses(problem, shape, np.array([height]), 1, rng)
            rot[i], t[i] = rot_i[0], t_i[0]
            mu[i] = np.asarray(shape, dtype=np.float64)
            kind[i] = "section_pinch"
    sigma = np.full(24, float(init.theta_sigma_rad))
    sigma[:2] = float(init.wrist_sigma_rad)
    lower, upper = problem.lower.cpu().numpy(), problem.upper.cpu().numpy()
    joint_noise = sigma * rng.standard_normal((k, 24))
    theta = np.clip(mu + joint_noise, lower, upper)
    # wraps (objects at least init.wrap_min_weight_n heavy): a share of the hands, drawn last so
    # that the other starts keep their seeded draws, put the palm on the hull, open, for
    # seat_wraps to close round the object -- from the side (untilted, unrolled: the fingers
    # curl round the symmetry axis) or from above (palm down on the top, fingers over its edge)
    heavy = problem.mass_kg * float(cfg.validation.gravity_m_s2) >= float(init.wrap_min_weight_n)
    wrap = heavy & (rng.uniform(size=k) < float(init.wrap_fraction))
    if wrap.any():
        rot_w, t_w = _wrap_poses(hull_point, normal, top, thumb_side, palm, init, rng)
        rot[wrap], t[wrap] = rot_w[wrap], t_w[wrap]
        joint_noise[:, :2] = 0.0                                      # the wrist straight
        theta[wrap] = np.clip(np.asarray(init.theta_mu_rad, dtype=np.float64) + joint_noise[wrap], lower, upper)
        kind[wrap] = np.where(top[wrap], "top_wrap", "wrap")
        # section wraps: a share of the side wraps, drawn from their own stream so that every
        # other start keeps its seeded draws, centre the finger stack on the object's thin band
        # (a stem, a handle: the sections a pinch spans) -- a fist round it, not the body above.
        # The raise off the table below applies to them too: on the goblet a thumb-up hand stays
        # on the stem, a thumb-down one (its thumb ~9 cm below the stack) rises until the thumb
        # clears the table, ending with the thumb on the foot and the fingers up stem and bowl
        section_rng = np.random.default_rng([int(cfg.seed), SECTION_WRAP_STREAM])
        band = thin_heights(mesh, _pinch_geometry(problem, init.pinch_theta_rad)[2], init)
        fist = wrap & ~top & (section_rng.uniform(size=k) < float(init.wrap_section_fraction))
        if band.size and fist.any():
            rot[fist], t[fist] = _section_wrap_poses(problem, hull, band, thumb_side[fist], init,
                                                     section_rng)
            kind[fist] = "section_wrap"
        # no physics keeps a closed hand off the table the object stands on (E_table does for the
        # optimised ones): a wrap whose open hand reaches below it starts that much higher
        t[wrap, 2] += np.maximum(0.0, -_lowest_keypoint_z(problem, t[wrap], rot[wrap], theta[wrap]))
    pose = np.concatenate([t, sh.r6d_from_rotation(rot), theta], axis=1)
    gen = torch.Generator().manual_seed(int(cfg.seed))
    index = torch.stack([s[torch.randint(len(s), (k,), generator=gen).to(s.device)]
                         for s in problem.slots], dim=1)
    pose = torch.as_tensor(pose, dtype=torch.float32, device=problem.device)
    # rim claws: a share of the top sections, drawn from their own stream so that every other
    # start keeps its seeded draws, close the straight finger row round the rim circle
    claw_rng = np.random.default_rng([int(cfg.seed), CLAW_STREAM])
    claw = (kind == "top_section") & (claw_rng.uniform(size=k) < float(init.claw_fraction))
    if claw.any():
        if problem.bead_z_m is not None:   # the pads on the asset's fitted bead, about its equator
            z_claw = problem.bead_z_m + claw_rng.uniform(*[float(d) for d in init.claw_bead_offset_m], size=k)
        else:
            z_claw = hull.bounds[1, 2] - claw_rng.uniform(*[float(d) for d in init.claw_depth_m], size=k)
        upright = claw_rng.uniform(size=k) < float(init.claw_upright_fraction)
        rows = np.flatnonzero(claw)
        pose[rows], index[rows] = _rim_claw(problem, hull, pose[rows], z_claw[rows], upright[rows], init,
                                            cfg.optimiser)
        kind[claw] = "rim_claw"
    return {"pose": pose, "index": index, "kind": kind}


def _rim_claw(problem: Problem, hull, pose, z_m, upright, init, opt):
    """Top-section starts (pose (n,33)) bent into a claw round the rim at height z_m (n,) m; the
    ``upright`` (n,) bool ones with their contact links stood up beside it.

    Every contact slot takes its finger's pad point at the tip (nearest the tip site; of those the
    one facing the rim), and ``init.claw_iterations`` damped least-squares steps of the finger
    joints and the hand's translation move those points onto the hull's outline, ``init.claw_gap_m``
    outside it: the fingers in their order round the circle, ``init.claw_spacing_m`` apart about
    their mean azimuth, the thumb opposite -- pressing in from all sides, not a straight row on a
    chord. Then ``init.claw_descent_iterations`` descent steps on E_pen + E_self + E_joint +
    E_table + claw_weight x the contacts' distance to those targets (+ for the upright ones
    claw_upright_weight x the contact links' squared lean, :func:`claw_lean`) take the phalanges
    out of the rim. Returns (pose (n,33), index (n,S))."""
    import torch

    pose = pose.clone()
    rot = sh.rotation_from_r6d(pose[:, 3:9])
    c = problem.kin.contacts
    free = _finger_joints(problem)
    thumb = sh.FINGERS.index("th")

    def outline(azimuth):
        """(n,P) rad -> (n,P,3) m: the hull's outline at height z_m, claw_gap_m outside."""
        heights = np.broadcast_to(z_m[:, None], azimuth.shape).ravel()
        points, radial = _side_hull_points(hull, heights, azimuth.ravel())
        return (points + float(init.claw_gap_m) * radial).reshape(*azimuth.shape, 3)

    def claw_targets(x, finger):
        """slot points x (n,S,3), their fingers (n,S) -> targets (n,S,3) m on the outline."""
        x, finger = x.detach().cpu().numpy().astype(np.float64), finger.cpu().numpy()
        azimuth = np.arctan2(x[..., 1], x[..., 0])
        radius = np.linalg.norm(outline(azimuth)[..., :2], axis=-1).mean(axis=1)
        target = claw_target_azimuths(azimuth, finger, thumb, float(init.claw_spacing_m) / radius)
        return torch.as_tensor(outline(target), dtype=pose.dtype, device=pose.device)

    for _ in range(int(init.claw_iterations)):
        with torch.no_grad():
            frames = problem.kin.forward(pose[:, :3], rot, coupled(problem, pose[:, 9:]))
            points = problem.kin.points_in_world(frames, c["body"], c["local"])      # (n,C,3)
            tip = problem.kin.tip_positions(frames)[:, c["finger"]]                 # (n,C,3)
            azimuth = np.arctan2(points[..., 1].cpu().numpy(), points[..., 0].cpu().numpy())
            rim = torch.as_tensor(outline(azimuth), dtype=points.dtype, device=points.device)
            score = (points - tip).norm(dim=-1) + float(init.claw_facing_weight) * (points - rim).norm(dim=-1)
            index = torch.stack([ch[score[:, ch].argmin(dim=1)] for ch in problem.slots], dim=1)
            x = contact_points(problem, frames, index)
        target = claw_targets(x, c["finger"][index])
        step = _joint_step(problem, pose[:, :3], rot, pose[:, 9:], index, target - x, free,
                           float(init.claw_damping), with_translation=True)
        pose[:, :3] += step[:, :3]
        theta = pose[:, 9:].clone()
        theta[:, free] += step[:, 3:]
        pose[:, 9:] = within_limits(problem, theta)

    # the IK leaves phalanges in the bead: descend on everything but E_fc and E_dis, the contacts
    # held to their targets instead
    w = problem.weights
    upright_weight = float(init.claw_upright_weight) * torch.as_tensor(upright, dtype=pose.dtype, device=pose.device)

    def value_and_grad(q):
        q = q.detach().requires_grad_(True)
        _, terms, extra = energy(problem, q, index)
        e = (w["pen"] * terms["pen"] + w["self"] * terms["self"] + w["joint"] * terms["joint"]
             + w["table"] * terms["table"]
             + float(init.claw_weight) * (extra["x"] - target).norm(dim=-1).sum(dim=1))
        if upright.any():
            e = e + upright_weight * (claw_lean(problem, extra["frames"], index, target) ** 2).sum(dim=1)
        (g,) = torch.autograd.grad(e.sum(), q)
        return e.detach(), g

    pose = descend(value_and_grad, pose, int(init.claw_descent_iterations),
                   lambda i: float(init.claw_step), opt)
    return pose, index


def claw_lean(problem: Problem, frames, index, target):
    """(n,S): sin of each contact link's lean from vertical in the radial plane of its target
    (n,S,3) m -- 0 for a link upright beside the rim, whose straight side then touches a round bead
    at its equator whatever its height, with a horizontal normal."""
    import torch

    outward = torch.nn.functional.normalize(target * target.new_tensor([1.0, 1.0, 0.0]), dim=-1)
    return (contact_axes(problem, frames, index) * outward).sum(dim=-1)


def claw_target_azimuths(azimuth, finger, thumb: int, spacing_rad):
    """Where a claw's contacts go round the rim.

    azimuth (n,S) rad of the slots' contact points, finger (n,S) their fingers (sh.FINGERS
    indices), spacing_rad (n,) -> (n,S) rad: the fingers in their order (first to little) round
    the circle, neighbours ``spacing_rad`` apart (ff, mf, lf as evenly as ff, mf, rf) about their
    mean azimuth and in the sense they already run (so that no finger crosses another), the thumb
    opposite that mean."""
    digits = finger != thumb
    centre = np.arctan2((np.sin(azimuth) * digits).sum(1), (np.cos(azimuth) * digits).sum(1))
    ahead = np.angle(np.exp(1j * (azimuth - centre[:, None])))                # wrapped, rad
    rank = np.argsort(np.argsort(np.where(digits, finger, np.iinfo(np.int64).max), axis=1), axis=1)
    count = digits.sum(axis=1, keepdims=True)
    offset = np.where(digits, rank - (count - 1) / 2.0, 0.0)
    sense = np.sign(np.sum(np.where(digits, offset * ahead, 0.0), axis=1))
    sense[sense == 0] = 1.0
    target = centre[:, None] + (sense * spacing_rad)[:, None] * offset
    return np.where(digits, target, centre[:, None] + np.pi)


def _wrap_poses(hull_point, normal, top, thumb_side, palm, init, rng):
    """K hand poses (rot (K,3,3) object <- root, t (K,3) m) of enveloping starts: the palm facing
    the hull along its outward normal (K,3) at hull_point (K,3) m, untilted; side hands (top (K,)
    False) with the thumb side up or down (thumb_side (K,) rad, unrolled: the fingers curl round
    the symmetry axis), top hands rolled uniformly. The hull point meets the palm
    ``init.wrap_palm_along_m`` from palm_point ``palm`` (3,) toward the knuckles, ``init.wrap_gap_m``
    off it."""
    k = len(hull_point)
    along = rng.uniform(*[float(a) for a in init.wrap_palm_along_m], size=k)
    palm_w = palm[None] + along[:, None] * np.array([0.0, 0.0, 1.0])
    top_roll = rng.uniform(0.0, 2 * np.pi, size=k)
    rot = _palm_facing(-normal, np.where(top, top_roll, thumb_side))
    return rot, _palm_on_hull(hull_point, normal, rot, palm_w, init)


def _palm_on_hull(hull_point, normal, rot, palm_m, init) -> np.ndarray:
    """(K,3) m: the hand root positions that put the palm points palm_m (K,3) (root frame) of
    hands rot (K,3,3) ``init.wrap_gap_m`` off the hull points (K,3) along its normals (K,3)."""
    return hull_point + normal * float(init.wrap_gap_m) - np.einsum("kij,kj->ki", rot, palm_m)


def longest_run(heights_m: np.ndarray, step_m: float) -> np.ndarray:
    """The longest run of consecutive bin centres (H,) m, ``step_m`` apart, in heights_m (sorted):
    one thin band where :func:`thin_heights` finds two (a stem and a handle)."""
    heights_m = np.sort(np.asarray(heights_m, dtype=np.float64))
    breaks = np.flatnonzero(np.diff(heights_m) > 1.5 * step_m) + 1
    runs = np.split(heights_m, breaks)
    return max(runs, key=len)


def _section_wrap_poses(problem: Problem, hull, band_m, thumb_side, init, rng):
    """n side hand poses (rot (n,3,3) object <- root, t (n,3) m) whose open finger stack is centred
    on the thin band band_m (H,) m (:func:`thin_heights`): the middle of the first to the little
    finger tip (the open pre-shape ``init.theta_mu_rad`` by forward kinematics) at the band's mid
    height, jittered by ``init.wrap_section_jitter_m``, at a uniform azimuth, the hull point
    ``init.wrap_palm_along_m`` toward the knuckles and ``init.wrap_gap_m`` off the palm as in
    :func:`_wrap_poses`, the thumb side up or down (thumb_side (n,) rad), untilted."""
    n = len(thumb_side)
    tips = _preshape_tips(problem, init.theta_mu_rad)
    stack = (tips[sh.FINGERS.index("ff")] + tips[sh.FINGERS.index("lf")]) / 2
    palm = np.tile(np.asarray(init.palm_point_m, dtype=np.float64), (n, 1))
    palm[:, 0] = stack[0]                                          # across the palm: the stack's middle
    palm[:, 2] += rng.uniform(*[float(a) for a in init.wrap_palm_along_m], size=n)
    band_m = longest_run(band_m, float(init.profile_bin_m))
    height = (band_m.min() + band_m.max()) / 2 + float(init.wrap_section_jitter_m) * rng.uniform(-1.0, 1.0, size=n)
    azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
    point, radial = _side_hull_points(hull, height, azimuth)
    rot = _palm_facing(-radial, thumb_side)
    return rot, _palm_on_hull(point, radial, rot, palm, init)


def _lowest_keypoint_z(problem: Problem, t, rot, theta) -> np.ndarray:
    """(n,) m: the lowest point of the hand's keypoint spheres (E_table's) for hand poses t (n,3) m,
    rot (n,3,3), theta (n,24) rad, in the object frame (its base at z = 0)."""
    import torch

    as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=problem.kin.dtype, device=problem.device)
    kp = problem.kin.keypoints
    with torch.no_grad():
        frames = problem.kin.forward(as_t(t), as_t(rot), coupled(problem, as_t(theta)))
        spheres = problem.kin.points_in_world(frames, kp["body"], kp["local"])
        low = (spheres[..., 2] - kp["radius"]).min(dim=1).values
    return low.cpu().numpy().astype(np.float64)


def _rim_pinch_poses(problem: Problem, hull, n: int, init, rng):
    """n hand poses (rot (n,3,3) object <- root, t (n,3) m) of a pinch across the rim.

    The pinch pre-shape ``init.pinch_theta_rad`` (thumb rotated into opposition, fingers curled
    toward it) is evaluated by forward kinematics: its pinch point (midway between the thumb tip
    and the first and middle finger tips) is put on the rim (the hull's top edge at a uniform
    azimuth, uniform within ``init.rim_depth_m`` below its top), the thumb -> fingers opening along the outward
    radial direction (thumb inside the cup, fingers outside: the wall between them) and the palm
    normal tilted down as far as that allows.
    """
    pinch_point, local, _ = _pinch_geometry(problem, init.pinch_theta_rad)
    z_top = hull.bounds[1, 2] - rng.uniform(*[float(d) for d in init.rim_depth_m], size=n)
    azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
    rim, radial = _side_hull_points(hull, z_top, azimuth)
    rim -= radial * float(init.rim_inset_m)
    down = np.array([0.0, 0.0, -1.0])                                              # ⟂ radial
    world = np.stack([radial, np.broadcast_to(down, (n, 3)), np.cross(radial, down)], axis=2)
    rot = world @ local.T                                                          # (n,3,3)
    t = rim - np.einsum("kij,j->ki", rot, pinch_point)
    return rot, t


def _pinch_geometry(problem: Problem, shape_rad, pads: bool = False):
    """A pinch pre-shape (24,) rad (``init.pinch_theta_rad``, ``init.section_pinch_theta_rad``) by
    forward kinematics, in the hand root frame:
    its pinch point (3,) m midway between the thumb tip and the first/middle finger tips (with
    ``pads``, the centres of their contact candidates: where the pads, not the tips, meet the
    object), the frame ``local`` (3,3) whose columns are the opening (thumb -> fingers), the palm
    normal made orthogonal to it and their cross product, and the opening's length (m)."""
    tips = _preshape_tips(problem, shape_rad, pads)
    th, ff, mf = (tips[sh.FINGERS.index(f)] for f in ("th", "ff", "mf"))
    pinch_point = (th + (ff + mf) / 2) / 2
    opening = (ff + mf) / 2 - th
    width_m = float(np.linalg.norm(opening))
    opening /= width_m
    palm = np.array([0.0, -1.0, 0.0]) - opening * -opening[1]                 # -y orthogonal to it
    palm /= np.linalg.norm(palm)
    local = np.stack([opening, palm, np.cross(opening, palm)], axis=1)           # (3,3) columns
    return pinch_point, local, width_m


def _preshape_tips(problem: Problem, shape_rad, pads: bool = False) -> np.ndarray:
    """(5,3) m: the fingertip sites of the pre-shape shape_rad (24,) rad in the hand root frame,
    :data:`shadow_hand.FINGERS` order; with ``pads``, the centres of each finger's contact
    candidates instead (where the pads, not the tips, meet the object)."""
    import torch

    dt = problem.kin.contacts["local"].dtype
    theta = torch.as_tensor(np.asarray(shape_rad, dtype=np.float64)[None], dtype=dt,
                            device=problem.device)
    with torch.no_grad():
        frames = problem.kin.forward(torch.zeros(1, 3, dtype=dt, device=problem.device),
                                     torch.eye(3, dtype=dt, device=problem.device)[None],
                                     coupled(problem, theta))
        tips = problem.kin.tip_positions(frames)[0].cpu().numpy().astype(np.float64)
        if pads:
            c = problem.kin.contacts
            points = problem.kin.points_in_world(frames, c["body"], c["local"])[0].cpu().numpy()
            finger = c["finger"].cpu().numpy()
            tips = np.stack([points[finger == f].mean(axis=0) for f in range(len(sh.FINGERS))])
    return tips


def thin_heights(mesh, opening_m: float, init) -> np.ndarray:
    """(H,) m: heights of the object's sections a pinch of opening_m spans, from its radius profile.

    The mesh's surface samples are binned by height (``init.profile_bin_m``); a bin is thin where
    twice its largest distance from the object's axis (z through the origin, where the pinches
    are placed) is under the pinch opening less ``init.stem_clearance_m`` per side, and the
    returned heights are the centres of thin bins at least ``init.stem_margin_m`` from either end
    of the object. The samples' seed is fixed: the profile is a property of the mesh, not of a run."""
    import trimesh

    points, _ = trimesh.sample.sample_surface(mesh, int(init.profile_samples), seed=0)
    radius = np.hypot(points[:, 0], points[:, 1])
    z_lo, z_hi = mesh.bounds[0, 2], mesh.bounds[1, 2]
    edges = np.arange(z_lo, z_hi + float(init.profile_bin_m), float(init.profile_bin_m))
    bins = np.clip(np.digitize(points[:, 2], edges) - 1, 0, len(edges) - 2)
    r_max = np.zeros(len(edges) - 1)
    np.maximum.at(r_max, bins, radius)
    mids = (edges[:-1] + edges[1:]) / 2
    margin = float(init.stem_margin_m)
    thin = (2 * r_max < opening_m - 2 * float(init.stem_clearance_m)) & (np.bincount(bins, minlength=len(mids)) > 0)
    thin &= (mids > z_lo + margin) & (mids < z_hi - margin)
    return mids[thin]


def _section_pinch_poses(problem: Problem, shape_rad, heights, n: int, rng, palm_down: bool = False,
                         pads: bool = False):
    """n hand poses (rot (n,3,3) object <- root, t (n,3) m) of a pinch across a horizontal section.

    The pinch point of the pre-shape ``shape_rad`` (:func:`_pinch_geometry`, of its pads' centres
    with ``pads``) is put on the symmetry axis at a height drawn from ``heights`` (:func:`thin_heights`
    for its opening), the opening horizontal at a uniform azimuth (thumb and fingers on opposite
    sides of the section) and the palm normal horizontal too (the hand comes from the side), facing
    either way -- or, ``palm_down``, pointing down (the hand over the object's top)."""
    pinch_point, local, _ = _pinch_geometry(problem, shape_rad, pads)
    azimuth = rng.uniform(0.0, 2 * np.pi, size=n)
    opening = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(n)], axis=1)
    side = np.where(rng.uniform(size=n) < 0.5, 1.0, -1.0)[:, None]  # drawn either way: one seeded stream
    palm = np.broadcast_to([0.0, 0.0, -1.0], (n, 3)) if palm_down else side * np.cross(opening, [0.0, 0.0, 1.0])
    world = np.stack([opening, palm, np.cross(opening, palm)], axis=2)
    rot = world @ local.T
    centre = np.stack([np.zeros(n), np.zeros(n), rng.choice(heights, size=n)], axis=1)
    t = centre - np.einsum("kij,j->ki", rot, pinch_point)
    return rot, t


def _side_hull_points(hull, heights_m, azimuth_rad):
    """Where horizontal rays from the symmetry axis (z) at heights (K,) m and azimuths (K,) rad
    leave the convex hull: (points (K,3) m, the rays' unit directions (K,3))."""
    k = len(azimuth_rad)
    radial = np.stack([np.cos(azimuth_rad), np.sin(azimuth_rad), np.zeros(k)], axis=1)
    origins = np.stack([np.zeros(k), np.zeros(k), np.asarray(heights_m, dtype=np.float64)], axis=1)
    return origins + radial * _hull_exit(hull, origins, radial)[:, None], radial


def _hull_exit(hull, origins, directions) -> np.ndarray:
    """(K,) m: distance along each ray (origins inside the convex hull) to where it leaves it."""
    offsets = (hull.face_normals * hull.triangles[:, 0]).sum(axis=1)              # (F,)
    along = directions @ hull.face_normals.T                                      # (K,F)
    gaps = offsets[None, :] - origins @ hull.face_normals.T                       # (K,F) >= 0 inside
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.where(along > 1e-9, gaps / along, np.inf)
    return reach.min(axis=1)


def _tilt(normals, max_angle, rng):
    """Unit vectors within max_angle (rad) of each normal (K,3), uniform over the cone's cap."""
    k = len(normals)
    cos_a = rng.uniform(np.cos(max_angle), 1.0, size=k)
    phi = rng.uniform(0.0, 2 * np.pi, size=k)
    u, v = plane_basis(normals)
    sin_a = np.sqrt(1 - cos_a ** 2)[:, None]
    return cos_a[:, None] * normals + sin_a * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)


def _palm_facing(approach, roll):
    """(K,3,3) rotations whose -y (palm normal) is the approach direction, rolled about it."""
    y = -approach
    helper = np.where(np.abs(y[:, 2:3]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]])
    z = np.cross(helper, y)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(y, z)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    z, x = c * z + s * x, c * x - s * z   # roll about y
    return np.stack([x, y, z], axis=-1)


# -- 3. optimisation -------------------------------------------------------------------------------

def synthesise(problem: Problem, init: dict, cfg, progress: bool = False) -> dict:
    """The K grasps from their starts, in init's order: the fingertip starts by the annealed
    energy minimisation (:func:`optimise`, one batch), the rim claws (:data:`POLISH_KINDS`, their
    contacts placed by the start) by its descent-only end (:func:`polish`), the enveloping ones
    (:data:`WRAP_KINDS`) by the auto-grasp in MuJoCo (:func:`seat_wraps`). Returns numpy arrays
    per candidate (:func:`finish`'s keys, ``init_kind`` and ``wrap_target_rad``). ``progress``
    shows the optimisation's tqdm bar."""
    kind = np.asarray(init["kind"])
    wrap, polished = np.isin(kind, WRAP_KINDS), np.isin(kind, POLISH_KINDS)
    parts = []
    for mask, build in ((~wrap & ~polished, partial(optimise, progress=progress)), (polished, polish), (wrap, seat_wraps)):
        if mask.any():
            rows = np.flatnonzero(mask)
            parts.append((rows, build(problem, _subset(init, rows), cfg)))
    keys = parts[0][1].keys()
    merged = {}
    for key in keys:
        first = parts[0][1][key]
        merged[key] = np.empty((len(wrap),) + first.shape[1:], dtype=first.dtype)
        for rows, part in parts:
            merged[key][rows] = part[key]
    return merged


def _subset(init: dict, rows) -> dict:
    import torch

    index = torch.as_tensor(rows, device=init["pose"].device)
    return {"pose": init["pose"][index], "index": init["index"][index], "kind": np.asarray(init["kind"])[rows]}


def optimise(problem: Problem, init: dict, cfg, progress: bool = False) -> dict:
    """DexGraspNet's annealing on the batch of starts (all at once); returns numpy arrays of the
    final grasps. ``progress`` shows a tqdm bar with the current energies.

    Per iteration: RMSProp-normalised step s_i = step·decay^(i // stepsize_period) on (t, r6d, θ);
    each contact slot switches to a random candidate of its fingers with probability
    switch_possibility; the proposal is kept where rand < exp((E - E') / T_i),
    T_i = T0·decay^(i // annealing_period).
    """
    import torch
    from tqdm import tqdm

    opt = cfg.optimiser
    gen = torch.Generator().manual_seed(int(cfg.seed) + 1)
    rand = lambda *shape: torch.rand(*shape, generator=gen).to(problem.device)
    pose, index = init["pose"].clone(), init["index"].clone()
    e, grad, terms = _energy_and_grad(problem, pose, index)
    ema = torch.zeros(pose.shape[1], device=problem.device)
    iterations = int(opt.iterations)
    bar = tqdm(range(iterations), disable=not progress, desc="candidates", leave=False)
    for i in bar:
        step = float(opt.step_size) * float(opt.temperature_decay) ** (i // int(opt.stepsize_period))
        temperature = float(opt.starting_temperature) * float(opt.temperature_decay) ** (i // int(opt.annealing_period))
        ema = float(opt.mu) * ema + (1 - float(opt.mu)) * (grad ** 2).mean(0)
        new_pose = pose - step * grad / (_unbiased(ema, i, opt).sqrt() + float(opt.eps))
        new_index = index.clone()
        switch = rand(*index.shape) < float(opt.switch_possibility)
        for s, choices in enumerate(problem.slots):
            pick = choices[(rand(index.shape[0]) * len(choices)).long().clamp(max=len(choices) - 1)]
            new_index[:, s] = torch.where(switch[:, s], pick, index[:, s])
        new_e, new_grad, new_terms = _energy_and_grad(problem, new_pose, new_index)
        accept = rand(pose.shape[0]) < torch.exp((e - new_e) / temperature)
        pose = torch.where(accept[:, None], new_pose, pose)
        grad = torch.where(accept[:, None], new_grad, grad)
        index = torch.where(accept[:, None], new_index, index)
        e = torch.where(accept, new_e, e)
        terms = {k: torch.where(accept, new_terms[k], terms[k]) for k in terms}
        if i % 20 == 0:
            log.debug("iteration %d: E %.3f fc %.3f dis %.4f accepted %.2f", i, e.median(),
                      terms["fc"].median(), terms["dis"].median(), accept.float().mean())
            bar.set_postfix(acc=f"{accept.float().mean():.2f}", E=f"{e.median():.3f}", fc=f"{terms['fc'].median():.3f}",
                            dis=f"{terms['dis'].median() * 1e3:.1f}mm",
                            pen=f"{terms['pen'].median() * 1e3:.2f}mm")
    return polish(problem, {"pose": pose, "index": index, "kind": init["kind"]}, cfg)


def polish(problem: Problem, init: dict, cfg) -> dict:
    """The descent-only end of :func:`optimise` (``refine``, ``settle_contacts``, then
    ``clear_penetration``) on a batch of grasps; the rim claws (:data:`POLISH_KINDS`) get only
    this, their contacts already placed."""
    opt = cfg.optimiser
    pose = refine(problem, init["pose"], init["index"], opt)
    pose, index = settle_contacts(problem, pose, init["index"], opt)
    pose = clear_penetration(problem, pose, opt)
    return finish(problem, pose, index) | {"init_kind": np.asarray(init["kind"], dtype="<U16"),
                                           "wrap_target_rad": np.full((len(pose), 24), np.nan)}


def seat_wraps(problem: Problem, init: dict, cfg) -> dict:
    """Enveloping (power) grasps by a GraspIt!-style auto-grasp in the validation scene.

    DexGraspNet's energy knows fingertip contacts only; a hand holding a heavy object with its
    palm and phalanges is found by closing it. For each start (open hand, palm at the hull): the
    hand comes in along its palm normal over ``wrap.approach_m`` in ``wrap.approach_s``, then the
    finger servos' targets ramp over ``wrap.close_s`` to ``wrap.closed_theta_rad`` (the wrist held
    at the start's) -- each finger stops where the object stops it, pressing with what its servo
    gives within the MJCF's force range -- while the weld :data:`HOLD_WELD` holds the object; at
    ``wrap.hold_s`` the weld is released and the object seats in the hand until ``wrap.seat_s``,
    under ``wrap.seat_gravity`` times its weight along -z (the grip lifts it so).
    The candidate is the hand's pose and joints relative to the seated object (J0 as its tendon
    left it); its contacts and energies are those of the nearest pad candidates (:func:`finish`),
    for the report; ``wrap_target_rad`` (K,24) rad are the closing targets, the validation's
    squeeze. init: :func:`initial_grasps`'s keys for these starts. All starts in one
    ``mujoco.rollout``."""
    import mujoco
    import torch
    from mujoco import rollout

    w = cfg.wrap
    model = problem.model_hold
    pose = init["pose"].detach().cpu().numpy().astype(np.float64)
    t, r6d, start = pose[:, :3], pose[:, 3:9], pose[:, 9:]
    rot = sh.rotation_from_r6d(r6d)
    closed = np.tile(np.asarray(w.closed_theta_rad, dtype=np.float64), (len(pose), 1))
    closed[:, :2] = start[:, :2]
    states, control, spec = _auto_grasp_controls(model, t, rot, start, closed, w)
    datas = [mujoco.MjData(model) for _ in range(int(cfg.validation.threads))]
    gravity = model.opt.gravity.copy()
    # seated under its weight (world z = the object's up, as it stands and will be lifted), the
    # validation's own scene has none
    model.opt.gravity[:] = [0.0, 0.0, -float(cfg.validation.gravity_m_s2) * float(w.seat_gravity)]
    try:
        final = rollout.rollout(model, datas, states, control, control_spec=spec, persistent_pool=True)[0][:, -1]
    finally:
        model.opt.gravity[:] = gravity
    seated_t, seated_rot = _relative_to_object(model, final, t, rot)
    theta = final[:, 1 + sh.joint_qpos_addresses(model)]                   # state = [time, qpos, ...]
    seated = torch.as_tensor(np.concatenate([seated_t, sh.r6d_from_rotation(seated_rot), theta], axis=1),
                             dtype=init["pose"].dtype, device=problem.device)
    with torch.no_grad():
        frames = problem.kin.forward(seated[:, :3], sh.rotation_from_r6d(seated[:, 3:9]), coupled(problem, seated[:, 9:]))
    out = finish(problem, seated, _nearest_candidates(problem, frames, init["index"]))
    out["theta_rad"] = theta
    return out | {"init_kind": np.asarray(init["kind"], dtype="<U16"), "wrap_target_rad": closed}


def _auto_grasp_controls(model, t, rot, start, closed, w):
    """The auto-grasp's rollout inputs for K hands (t (K,3) m, rot (K,3,3), open joints start and
    closing targets closed (K,24) rad): initial FULLPHYSICS states with each hand wrap.approach_m
    back along its palm normal, the control sequences (K,n,·) -- servo targets, the hold weld, the
    root's mocap pose -- and their mjtState spec."""
    import mujoco

    k = len(t)
    back = t + rot[:, :, 1] * float(w.approach_m)             # the palm normal is the root's -y
    steps = lambda seconds: max(1, int(round(float(seconds) / model.opt.timestep)))
    n_app, n_close, n_hold, n = steps(w.approach_s), steps(w.close_s), steps(w.hold_s), steps(w.seat_s)
    s = np.arange(n)
    reach = np.clip((s - n_app) / n_close, 0.0, 1.0)[None, :, None]           # (1,n,1)
    targets = start[:, None] + reach * (closed - start)[:, None]               # (K,n,24)
    ctrl = sh.actuator_targets(model, targets)                                  # (K,n,nu)
    data = mujoco.MjData(model)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states, mocap_pos, mocap_quat = np.empty((k, mujoco.mj_stateSize(model, full))), [], []
    r6d = sh.r6d_from_rotation(rot)
    for i in range(k):
        mujoco.mj_resetData(model, data)
        sh.set_grasp(model, data, back[i], r6d[i], start[i])
        mujoco.mj_getState(model, data, states[i], full)
        mocap_pos.append(data.mocap_pos.copy())
        mocap_quat.append(data.mocap_quat.copy())
    pos = np.repeat(np.array(mocap_pos)[:, None], n, axis=1)                      # (K,n,nmocap,3)
    come_in = np.minimum(1.0, s / n_app)[None, :, None]
    pos[:, :, sh.root_mocap_id(model)] = back[:, None] + come_in * (t - back)[:, None]
    quat = np.repeat(np.array(mocap_quat)[:, None], n, axis=1)
    eq = np.zeros((k, n, model.neq))
    eq[:, :n_hold, model.equality(HOLD_WELD).id] = 1.0
    spec = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_EQ_ACTIVE
            | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
    control = np.concatenate([ctrl, eq, pos.reshape(k, n, -1), quat.reshape(k, n, -1)], axis=2)  # mjtState bit order
    return states, control, int(spec)


def _relative_to_object(model, final, t, rot):
    """The hand poses t (K,3) m, rot (K,3,3) in the frame of the object's final pose (FULLPHYSICS
    states final (K, nstate)): (t (K,3) m, rot (K,3,3))."""
    import mujoco

    adr = 1 + model.jnt_qposadr[model.joint(sh.OBJECT_JOINT).id]          # state = [time, qpos, ...]
    seated_t, seated_rot = np.empty_like(t), np.empty_like(rot)
    for i in range(len(t)):
        obj_rot = np.empty(9)
        mujoco.mju_quat2Mat(obj_rot, final[i, adr + 3:adr + 7])
        obj_rot = obj_rot.reshape(3, 3)
        seated_t[i] = obj_rot.T @ (t[i] - final[i, adr:adr + 3])
        seated_rot[i] = obj_rot.T @ rot[i]
    return seated_t, seated_rot


def settle_contacts(problem: Problem, pose, index, opt):
    """Last step: every chosen contact (the thumb's too) onto the surface, penetration kept off.

    The annealing and ``refine`` leave contacts millimetres off (E_pen's clearance balances E_dis,
    and the chosen candidate is often not the pad's leading point). Each slot first takes the
    candidate of its fingers nearest the surface; then ``settle_iterations`` damped least-squares
    steps of the finger joints and the hand's translation (:func:`_joint_step`; orientation and
    wrist fixed) aim each contact point ``settle_gap_m`` off its nearest surface sample, along
    its normal, with a backtracking line search per grasp (``settle_step_scales``): a step is
    taken only where the largest contact distance falls and the hand's deepest penetration of
    the object stays under ``settle_max_penetration_m`` (or what it was before).
    pose (B,33), index (B,S) -> pose (B,33), index (B,S)."""
    import torch

    from . import grasp_energy as ge

    rot = sh.rotation_from_r6d(pose[:, 3:9]).detach()

    def state(q, idx):
        with torch.no_grad():
            frames = problem.kin.forward(q[:, :3], rot, coupled(problem, q[:, 9:]))
            x = contact_points(problem, frames, idx)
            distance, point, normal = ge.nearest_surface(problem.cloud, x, problem.normal_smoothing_m,
                                                         problem.normal_neighbours)
            _, deepest = ge.penetration_energy(problem.cloud, problem.kin.geoms, frames,
                                               problem.pen_bound_m, problem.clearance_m)
        return x, distance, point, normal, deepest, frames

    pose = pose.detach().clone()
    *_, frames = state(pose, index)
    index = _nearest_candidates(problem, frames, index)
    x, distance, point, normal, deepest, _ = state(pose, index)
    allowed = torch.clamp(deepest, min=float(opt.settle_max_penetration_m))
    free = _finger_joints(problem)
    for _ in range(int(opt.settle_iterations)):
        err = point + float(opt.settle_gap_m) * normal - x
        step = _joint_step(problem, pose[:, :3], rot, pose[:, 9:], index, err, free,
                           float(opt.settle_damping), with_translation=True)
        done = torch.zeros(len(pose), dtype=torch.bool, device=pose.device)
        for scale in opt.settle_step_scales:
            trial = pose.clone()
            trial[:, :3] += float(scale) * step[:, :3]
            theta = trial[:, 9:].clone()
            theta[:, free] += float(scale) * step[:, 3:]
            trial[:, 9:] = within_limits(problem, theta)
            tx, td, tp, tn, tdeep, _ = state(trial, index)
            take = ~done & (tdeep <= allowed) & (td.max(dim=1).values < distance.max(dim=1).values)
            pose[take], x[take], distance[take], point[take], normal[take] = (
                trial[take], tx[take], td[take], tp[take], tn[take])
            done |= take
    return pose, index


def clear_penetration(problem: Problem, pose, opt):
    """Last of all: the hand backed out of the object where MuJoCo's collision finds it inside.

    The optimiser's 3000 penetration samples cover a cup at one per ~15 mm^2; between them (at the
    ridges and corners of a ring of boxes) a fingertip settled onto the surface can sit 1-1.5 mm inside what
    MuJoCo collides, which the validation then measures as the grasp's start penetration. Per
    grasp, up to ``clear_iterations`` damped least-squares steps of the finger joints (the hand's
    pose and wrist fixed: moving the hand would move every contact) move every hand-object contact of the
    validation scene deeper than ``clear_max_penetration_m`` out to the surface along its normal
    (:func:`penetration_step`), with the line search of ``settle_step_scales``: a step is kept only
    where the deepest penetration falls. pose (B,33) -> (B,33) (torch, the hand's pose)."""
    import mujoco
    import torch

    model = problem.model_hold
    data = mujoco.MjData(model)
    j0, j1 = problem.j0.cpu().numpy(), problem.j1.cpu().numpy()
    free = _finger_joints(problem).cpu().numpy()
    target = float(opt.clear_max_penetration_m)
    out = pose.detach().cpu().numpy().astype(np.float64)

    def deepest(q):
        theta = within_limits(problem, torch.as_tensor(q[None, 9:], device=problem.device))[0].cpu().numpy()
        sh.set_grasp(model, data, q[:3], q[3:9], theta)
        return hand_object_penetration(model, data), theta

    for b in range(len(out)):
        depth, out[b, 9:] = deepest(out[b])
        for _ in range(int(opt.clear_iterations)):
            if depth <= target:
                break
            step = penetration_step(model, data, free, j0, j1, problem.ratio, problem.slack_rad, target,
                                    float(opt.settle_damping))
            for scale in opt.settle_step_scales:
                trial = out[b].copy()
                trial[9:][free] += float(scale) * step
                trial_depth, trial[9:] = deepest(trial)
                if trial_depth < depth:
                    out[b], depth = trial, trial_depth
                    break
            else:
                break          # no step helps: this grasp is done (data is reset for the next)
    return torch.as_tensor(out, dtype=pose.dtype, device=pose.device)


def penetration_step(model, data, free, j0, j1, ratio: float, slack_rad: float, target_m: float,
                     damping: float):
    """(F,) rad: the motion of the free finger joints that moves each contact of ``data`` between
    the hand and the object deeper than target_m out to the surface, by damped least squares
    (its minimum-norm solution: the other contacts are free to move) over
    :func:`penetration_rows`."""
    rows, depth_m = penetration_rows(model, data, free, j0, j1, ratio, slack_rad, target_m)
    if not len(rows):
        return np.zeros(int(free.sum()))
    return rows.T @ np.linalg.solve(rows @ rows.T + damping * np.eye(len(rows)), depth_m)


def penetration_rows(model, data, free, j0, j1, ratio: float, slack_rad: float, target_m: float):
    """For each hand-object contact of ``data`` deeper than target_m: d(its distance)/d(free
    joints), m per rad, from MuJoCo's point Jacobian at the contact along the normal out of the
    object, and its depth (m, > 0). free (24,) bool over JOINT_NAMES; a J1 column carries its
    coupled J0 (j0, j1 (4,) int, J0 = ``shadow_hand.coupled_j0``: ratio per rad of J1, 0 where J0
    rests at its limit). Returns ((N, F), (N,))."""
    import mujoco

    rows, object_second = hand_object_contacts(model, data)
    dist = data.contact.dist[rows] if len(rows) else np.zeros(0)
    deep = dist < -target_m
    dofs = sh.joint_dof_addresses(model)
    j1_rad = data.qpos[sh.joint_qpos_addresses(model)[j1]]
    slope = sh.coupled_j0_slope(j1_rad, ratio, slack_rad)
    jacp = np.zeros((3, model.nv))
    lines = []
    for j, second in zip(rows[deep], object_second[deep]):
        c = data.contact[j]
        hand_geom = c.geom1 if second else c.geom2
        # the frame's normal points from geom1 to geom2: out of the object is toward the hand
        out_of_object = -c.frame[:3] if second else c.frame[:3]
        mujoco.mj_jac(model, data, jacp, None, c.pos, model.geom_bodyid[hand_geom])
        joint = jacp[:, dofs].copy()
        joint[:, j1] += slope * joint[:, j0]
        lines.append(out_of_object @ joint[:, free])
    return np.array(lines).reshape(-1, int(free.sum())), -dist[deep]


def _nearest_candidates(problem: Problem, frames, index):
    """(B,S): per slot, the contact candidate of its fingers nearest the object's surface."""
    import torch

    from . import grasp_energy as ge

    c = problem.kin.contacts
    with torch.no_grad():
        distance, _, _ = ge.nearest_surface(problem.cloud, problem.kin.points_in_world(frames, c["body"], c["local"]))
    return torch.stack([choices[distance[:, choices].argmin(dim=1)] for choices in problem.slots], dim=1)


def refine(problem: Problem, pose, index, opt):
    """Final low-temperature phase: contacts fixed, E_dis weighted refine_dis_factor times more,
    plain RMSProp descent keeping only steps that lower the energy, so the chosen contacts end
    on the surface (the annealing leaves them millimetres off, and the squeeze starts from there).
    pose (B,33) -> (B,33)."""
    import dataclasses

    weights = dict(problem.weights)
    weights["dis"] *= float(opt.refine_dis_factor)
    sharp = dataclasses.replace(problem, weights=weights)
    step_size = lambda i: (float(opt.refine_step_size)
                           * float(opt.temperature_decay) ** (i // int(opt.stepsize_period)))
    return descend(lambda q: _energy_and_grad(sharp, q, index)[:2], pose,
                   int(opt.refine_iterations), step_size, opt)


def descend(value_and_grad, pose, iterations: int, step_size, opt):
    """RMSProp descent that keeps, per grasp, only the steps that lower its energy.

    value_and_grad(pose (B,33)) -> (energy (B,), gradient (B,33)); step_size(i) -> float, the
    step of iteration i; ``opt`` gives mu, eps and bias_correction. Returns pose (B,33)."""
    import torch

    e, grad = value_and_grad(pose)
    ema = torch.zeros(pose.shape[1], device=pose.device)
    for i in range(iterations):
        ema = float(opt.mu) * ema + (1 - float(opt.mu)) * (grad ** 2).mean(0)
        new_pose = pose - step_size(i) * grad / (_unbiased(ema, i, opt).sqrt() + float(opt.eps))
        new_e, new_grad = value_and_grad(new_pose)
        better = new_e < e
        pose = torch.where(better[:, None], new_pose, pose).detach()
        grad = torch.where(better[:, None], new_grad, grad)
        e = torch.where(better, new_e, e)
    return pose


def _unbiased(ema, i: int, opt):
    """RMSProp's running mean of squared gradients after i + 1 updates from zero, divided by
    1 - mu^(i+1) where ``optimiser.bias_correction`` (Adam's correction). Uncorrected, the first
    steps are 1/sqrt(1 - mu) = 7x step_size (3.5 cm of hand translation at step 0.005, on every
    coordinate at once), which throws every start -- the pinch templates' placements included --
    centimetres off before the search begins."""
    if not bool(opt.bias_correction):
        return ema
    return ema / (1.0 - float(opt.mu) ** (i + 1))


def _energy_and_grad(problem, pose, index):
    pose = pose.detach().requires_grad_(True)
    total, terms, _ = energy(problem, pose, index)
    (grad,) = __import__("torch").autograd.grad(total.sum(), pose)
    return total.detach(), grad, {k: v.detach() for k, v in terms.items()}


def finish(problem: Problem, pose, index) -> dict:
    """Clamp joints to their limits and evaluate the final grasps: numpy arrays per candidate."""
    import torch

    from . import grasp_energy as ge

    pose = pose.detach().clone()
    pose[:, 9:] = within_limits(problem, pose[:, 9:])
    with torch.no_grad():
        total, terms, extra = energy(problem, pose, index)
        tips = problem.kin.tip_positions(extra["frames"])
    r6d = sh.r6d_from_rotation(sh.rotation_from_r6d(pose[:, 3:9]))
    shares = ge.normal_force_shares(extra["x"], extra["normal"], problem.fc_scale_m, problem.force_bounds)
    out = {"contact_force_share": shares, "t_m": pose[:, :3], "r6d": r6d, "theta_rad": pose[:, 9:], "tip_pos_m": tips,
           "contact_pos_m": extra["x"], "contact_normal": extra["normal"],
           "contact_distance_m": extra["distance"],
           "contact_finger": problem.kin.contacts["finger"][index], "energy": total,
           "model_penetration_m": extra["deepest"]}
    out.update({f"e_{k}": v for k, v in terms.items()})
    return {k: v.detach().cpu().numpy().astype(np.float64 if v.is_floating_point() else np.int64)
            for k, v in out.items()}


# -- 4. validation in MuJoCo -----------------------------------------------------------------------

def planned_surface_points(grasps: dict) -> np.ndarray:
    """(K,S,3) m: the surface points of the planned contacts -- each contact's hand point
    ``contact_pos_m`` moved ``contact_distance_m`` against its outward normal ``contact_normal``
    (candidates.npz's arrays, or a grasp batch with the same keys)."""
    return (np.asarray(grasps["contact_pos_m"], float)
            - np.asarray(grasps["contact_distance_m"], float)[..., None] * np.asarray(grasps["contact_normal"], float))


def squeeze_plan(problem: Problem, grasps: dict, vcfg) -> dict:
    """Joint-space plan of the squeeze for K grasps.

    * ``reach`` (K,24) rad: damped least squares on the batched kinematics puts every chosen
      contact point on the surface (wrist held, J0 following J1), then each joint's position servo
      target is offset by tau / kp with tau = J^T F (:func:`shadow_hand.servo_gains`): the torque
      that presses contact i with the normal force F_i = force_n * share_i along -n_i, so that at
      rest on the surface the fingers push with the balanced forces E_fc chose
      (``contact_force_share``; 1 each without it) -- equal squeeze depths would let three fingers
      push three times harder than the thumb against them;
    * ``press`` (K,5,24) rad per metre: per finger, the joint motion that pushes that finger's
      contact points deeper along -n (the backed-off start, and the closed loop of
      :func:`grip_update`);
    * ``start`` (K,24) rad: the grasp with every finger backed off its contacts by backoff_m;
    * ``active`` (K,5) bool: fingers holding a chosen contact;
    * ``finger_force_n`` (K,5) N: each finger's planned net normal force (its contacts' F_i), the
      closed loop's targets;
    * ``force_n``: the mean contact normal force, grip_safety * 2 m g / (mu S) -- S contacts
      whose friction carries the weight plus a disturbance of the same size -- and at least
      min_force_n.
    """
    import torch

    kin = problem.kin
    dev, dt = problem.device, torch.float32
    t = torch.as_tensor(grasps["t_m"], dtype=dt, device=dev)
    rot = sh.rotation_from_r6d(torch.as_tensor(grasps["r6d"], dtype=dt, device=dev))
    theta = torch.as_tensor(grasps["theta_rad"], dtype=dt, device=dev)
    normal = torch.as_tensor(grasps["contact_normal"], dtype=dt, device=dev)
    surface = torch.as_tensor(planned_surface_points(grasps), dtype=dt, device=dev)
    share = torch.as_tensor(grasps.get("contact_force_share", np.ones(normal.shape[:2])), dtype=dt, device=dev)
    # contact candidates hit by each grasp: recover their indices from their positions (_contact_indices)
    index = _contact_indices(problem, t, rot, theta, grasps)
    free = _finger_joints(problem)
    damping = float(vcfg.squeeze_damping)
    k, slots = normal.shape[0], normal.shape[1]

    def points(th):
        return contact_points(problem, kin.forward(t, rot, coupled(problem, th)), index)

    def solve(th, err):
        return _joint_step(problem, t, rot, th, index, err, free, damping)

    for _ in range(int(vcfg.squeeze_iterations)):
        theta = theta.clone()
        theta[:, free] = theta[:, free] + solve(theta, surface - points(theta))
        theta = within_limits(problem, theta)
    force_n = max(float(vcfg.min_force_n), float(vcfg.grip_safety) * 2 * problem.mass_kg
                  * float(vcfg.gravity_m_s2) / (problem.friction * slots))
    push = -normal * (force_n * share)[..., None]                                    # (K,S,3) N
    jac = _contact_jacobian(problem, t, rot, theta, index, free)                     # (K,3S,F)
    torque = (jac.transpose(1, 2) @ push.reshape(k, -1, 1)).squeeze(-1)             # (K,F) N m
    kp = torch.as_tensor(sh.servo_gains(problem.model_hold), dtype=dt, device=dev)
    reach = theta.clone()
    reach[:, free] = theta[:, free] + torque / kp[free]
    reach = within_limits(problem, reach)
    finger = problem.kin.contacts["finger"][index]                                   # (K,S)
    step_m = float(vcfg.press_probe_m)
    press = torch.zeros(k, len(sh.FINGERS), 24, dtype=dt, device=dev)
    # d J0 / d J1 of the coupling (shadow_hand.coupled_j0): 0 where J0 rests at its limit
    slope = sh.coupled_j0_slope(theta[:, problem.j1], problem.ratio, problem.slack_rad)
    for f in range(len(sh.FINGERS)):
        mine = (finger == f).to(dt)[..., None]                                       # (K,S,1)
        delta = torch.zeros(k, 24, dtype=dt, device=dev)
        delta[:, free] = solve(theta, -normal * mine * step_m) / step_m
        delta[:, problem.j0] = slope * delta[:, problem.j1]
        press[:, f] = delta
    active = torch.stack([(finger == f).any(dim=1) for f in range(len(sh.FINGERS))], dim=1)
    finger_force = torch.stack([(share * (finger == f)).sum(dim=1) for f in range(len(sh.FINGERS))], dim=1) * force_n
    as_np = lambda a: a.detach().cpu().numpy().astype(np.float64)
    # the simulation starts with every finger backed off its contacts (a contact starting inside
    # the object, if only by a millimetre, throws a cup of a few grams), then closes guarded
    start = within_limits(problem, torch.as_tensor(grasps["theta_rad"], dtype=dt, device=dev)
                  - float(vcfg.backoff_m) * press.sum(dim=1))
    plan = {"start": as_np(start), "reach": as_np(reach), "press": as_np(press),
            "active": active.cpu().numpy(), "force_n": force_n, "finger_force_n": as_np(finger_force)}
    return _wrap_squeeze(plan, grasps)


def enveloping_rows(wrap_target_rad) -> np.ndarray:
    """(...,) bool: which rows of closing targets wrap_target_rad (..., 24) rad (candidates.npz)
    are an enveloping grasp's (:func:`seat_wraps`: every joint finite); NaN rows are fingertip
    grasps. The one test of it for the validation, select and grip."""
    return np.isfinite(np.asarray(wrap_target_rad, dtype=np.float64)).all(axis=-1)


def _wrap_squeeze(plan: dict, grasps: dict) -> dict:
    """Enveloping grasps (rows with ``wrap_target_rad``, :func:`seat_wraps`) squeeze as they were
    seated: from their seated joints toward the closing targets, servos at what their force
    ranges give, no force loop (palm and phalanges carry the grip, not planned pad forces)."""
    target = grasps.get("wrap_target_rad")
    if target is None:
        return plan
    wrap = enveloping_rows(target)
    if wrap.any():
        plan["start"][wrap] = np.asarray(grasps["theta_rad"], dtype=np.float64)[wrap]
        plan["reach"][wrap] = np.asarray(target, dtype=np.float64)[wrap]
        plan["press"][wrap] = 0.0
        plan["active"][wrap] = False
        plan["finger_force_n"][wrap] = 0.0
    return plan


def _finger_joints(problem: Problem):
    """(24,) bool: the joints a grasp's fingers move (the wrist holds, J0 follows J1)."""
    import torch

    free = torch.ones(24, dtype=torch.bool, device=problem.device)
    free[:2] = False
    free[problem.j0] = False
    return free


def _contact_jacobian(problem: Problem, t, rot, theta, index, free, with_translation: bool = False):
    """(K,3S,F) m per rad: d(contact points)/d(free joints) for the contacts index (K,S); with
    with_translation the hand's translation leads (K,3S,3+F), m per m then m per rad. t (K,3) m,
    rot (K,3,3), theta (K,24) rad, free (24,) bool (J0 follows J1: a J1 column moves both)."""
    import torch

    k = theta.shape[0]

    def points(q):
        return contact_points(problem, problem.kin.forward(q[:, :3], rot, coupled(problem, q[:, 3:])), index)

    mask = torch.cat([torch.full((3,), with_translation, device=free.device), free])
    q = torch.cat([t, theta], dim=1)
    jac = torch.autograd.functional.jacobian(lambda q: points(q).sum(0), q)  # (S,3,K,27)
    return jac.permute(2, 0, 1, 3).reshape(k, -1, 27)[:, :, mask]


def _joint_step(problem: Problem, t, rot, theta, index, err, free, damping: float,
                with_translation: bool = False):
    """Damped least squares (Levenberg-Marquardt): the joint motion (K,F) rad of the free joints
    that moves the contact points (index (K,S)) by err (K,S,3) m; t (K,3) m, rot (K,3,3), theta
    (K,24) rad, damping m^2. with_translation: the hand's translation moves too, the step is then
    (K,3+F), m then rad."""
    import torch

    k = theta.shape[0]
    jac = _contact_jacobian(problem, t, rot, theta, index, free, with_translation)
    jt = jac.transpose(1, 2)
    eye = damping * torch.eye(jac.shape[2], dtype=jac.dtype, device=jac.device)
    return torch.linalg.solve(jt @ jac + eye, jt @ err.reshape(k, -1, 1)).squeeze(-1)


def _contact_indices(problem, t, rot, theta, grasps):
    import torch

    frames = problem.kin.forward(t, rot, theta)
    c = problem.kin.contacts
    all_points = problem.kin.points_in_world(frames, c["body"], c["local"])             # (K,C,3)
    x = torch.as_tensor(grasps["contact_pos_m"], dtype=all_points.dtype, device=all_points.device)
    return torch.cdist(x, all_points).argmin(dim=-1)


def joint_targets(plan: dict, ramp: float, press_m) -> np.ndarray:
    """(K,24) rad: start -> reach by ramp (0..1), plus each finger's press depth press_m (K,5) m."""
    base = plan["start"] + ramp * (plan["reach"] - plan["start"])
    return base + np.einsum("kf,kfj->kj", press_m, plan["press"])


def grip_update(press_m, force_n, plan: dict, vcfg) -> np.ndarray:
    """The closed loop, once per control period while the object is held, from each finger's net
    contact force on the object (K,5) N (:func:`finger_forces`).

    A guarded close first: while some active finger has not touched the object (force under
    touch_fraction x its target), the fingers that have touched hold still and the others move
    on at press_rate_m_s -- a cup of a few grams would otherwise be pushed away by the first
    finger. Once all have touched, each finger moves its contacts along -n by press_gain_m_per_n x
    (its target ``finger_force_n`` - its force), at most press_rate_m_s: the planned balance of
    forces is kept even where the joint-space plan put a finger a millimetre short or deep.
    Depths stay within +-max_press_m of the plan (a finger the plan put too deep backs off).
    Returns the new press_m (K,5) m."""
    step = float(vcfg.press_rate_m_s) * float(vcfg.control_period_s)
    target = plan["finger_force_n"]
    touched = force_n >= float(vcfg.touch_fraction) * target
    all_touched = (touched | ~plan["active"]).all(axis=1, keepdims=True)
    regulate = np.clip(float(vcfg.press_gain_m_per_n) * (target - force_n), -step, step)
    change = np.where(all_touched, regulate, np.where(touched, 0.0, step))
    return np.clip(press_m + change * plan["active"], -float(vcfg.max_press_m), float(vcfg.max_press_m))


def finger_forces(model, sensordata) -> np.ndarray:
    """(..., 5) N: the net contact force of each finger on the object from sensordata (..., nsensor)."""
    return sh.contact_sensor_force_n(sensordata, sh.contact_sensor_addresses(model))


def validate(problem: Problem, grasps: dict, vcfg) -> dict:
    """Run the protocol for all K grasps with mujoco.rollout; per-candidate outcome arrays.

    No table, gravity off; the penetration is measured with the hand at the
    grasp; the simulation starts with the fingers backed off it (``start`` of
    :func:`squeeze_plan`), its targets ramp to the reach and every finger presses under the closed
    loop of :func:`grip_update` (each control period, from the fingers' contact sensors); the
    object is held by the weld :data:`HOLD_WELD` until the squeeze has settled, then released and
    the loop's targets frozen;
    the object's weight m g is applied along each disturbance direction in turn. The object's pose
    is compared with its pose at release (:func:`released_change`). A grasp is simulated only as
    long as its verdict is open: not at all when its start penetration fails it, and no further
    once its object is lost (its reported displacement is then the one it was lost at). At the
    end of the control period that ends the held squeeze (exactly its end when squeeze_ramp_s +
    settle_s is a whole number of control periods, as configured) each simulated grasp's
    force-carrying hand-object contacts are recorded (:func:`squeeze_contacts`).
    """
    import mujoco
    from mujoco import rollout

    k = len(grasps["t_m"])
    plan = squeeze_plan(problem, grasps, vcfg)
    model = problem.model_hold
    datas = [mujoco.MjData(model) for _ in range(int(vcfg.threads))]
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states, penetration, mocap = [], np.zeros(k), []
    for i in range(k):
        data = datas[0]
        mujoco.mj_resetData(model, data)
        sh.set_grasp(model, data, grasps["t_m"][i], grasps["r6d"][i], grasps["theta_rad"][i])
        penetration[i] = hand_object_penetration(model, data)   # at the grasp itself
        mujoco.mj_resetData(model, data)
        sh.set_grasp(model, data, grasps["t_m"][i], grasps["r6d"][i], plan["start"][i])
        state = np.empty(mujoco.mj_stateSize(model, full))
        mujoco.mj_getState(model, data, state, full)
        states.append(state)
        mocap.append(np.concatenate([data.mocap_pos[0], data.mocap_quat[0]]))
    states, mocap = np.array(states), np.array(mocap)

    schedule = protocol_schedule(model, problem.mass_kg, vcfg)                      # per step
    n = len(schedule["ramp"])
    period = max(1, int(round(float(vcfg.control_period_s) / model.opt.timestep)))
    spec = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_EQ_ACTIVE
            | mujoco.mjtState.mjSTATE_MOCAP_QUAT | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    press = np.zeros((k, len(sh.FINGERS)))
    squeeze_theta = None
    probe = mujoco.MjData(model)      # reads the squeeze's contacts; the rollout keeps its own
    squeeze = [empty_squeeze_contacts(int(vcfg.squeeze_contacts_max))] * k
    # the object's pose per step; a grasp that has already failed (too deep at the start, or the
    # object lost after the release) is simulated no further: its object stays where it was lost
    poses = np.tile(np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), (k, n, 1))
    alive = penetration < float(vcfg.max_penetration_m)
    n_held = int((schedule["phase"] == -2).sum())
    for a in range(0, n, period):
        steps = range(a, min(n, a + period))
        live = np.flatnonzero(alive)
        if a > 0:
            poses[:, a:a + len(steps)] = poses[:, a - 1:a]
        if not live.size:
            continue
        targets = np.stack([joint_targets(plan, schedule["ramp"][j], press)[live] for j in steps], axis=1)
        ctrl = sh.actuator_targets(model, targets)                                  # (live,steps,nu)
        pos = np.repeat(mocap[live, None, :3], len(steps), axis=1)
        quat = np.repeat(mocap[live, None, 3:], len(steps), axis=1)
        xfrc = np.repeat(schedule["xfrc"][list(steps)].reshape(1, len(steps), -1), live.size, axis=0)
        hold = np.repeat(schedule["eq_active"][list(steps)][None], live.size, axis=0)
        control = np.concatenate([ctrl, xfrc, hold, pos, quat], axis=2)  # mjtState bit order
        state_out, sensor_out = rollout.rollout(model, datas, states[live], control, control_spec=int(spec),
                                                persistent_pool=True)
        states[live] = state_out[:, -1]
        poses[live, a:a + len(steps)] = object_pose(model, state_out)
        if steps[0] < n_held <= steps[-1] + 1:   # the end of the held squeeze: what holds it
            for r, i in enumerate(live):
                squeeze[i] = squeeze_contacts(model, probe, states[i], control[r, -1], int(spec),
                                              int(vcfg.squeeze_contacts_max))
        if squeeze_theta is None and schedule["phase"][steps[-1]] != -2:
            squeeze_theta = joint_targets(plan, 1.0, press)
        if schedule["phase"][steps[-1]] == -2:  # regulate while held; frozen from the release on
            rows = {"finger_force_n": plan["finger_force_n"][live], "active": plan["active"][live]}
            press[live] = grip_update(press[live], finger_forces(model, sensor_out[:, -1]), rows, vcfg)
        else:
            disp, rot = pose_change(poses[live, n_held - 1][:, None], poses[live, a:a + len(steps)])
            lost = ((disp > float(vcfg.max_displacement_m)) | (rot > float(vcfg.max_rotation_deg))).any(axis=1)
            alive[live[lost]] = False

    if squeeze_theta is None:   # nothing simulated past the hold (every start too deep): the presses so far
        squeeze_theta = joint_targets(plan, 1.0, press)
    disp, rot = released_change(poses, schedule["phase"])
    contacts = {key: np.stack([c[key] for c in squeeze]) for key in squeeze[0]}
    return judge(penetration, disp, rot, schedule["phase"], vcfg) | {"squeeze_theta_rad": squeeze_theta} | contacts


#: candidates.npz's squeeze contacts (:func:`squeeze_contacts`), padded with zero force.
SQUEEZE_CONTACT_KEYS = ("squeeze_contact_pos_m", "squeeze_contact_normal", "squeeze_contact_force_n")


def empty_squeeze_contacts(count: int) -> dict:
    """No squeeze contacts: (count,3) NaN points and normals, (count,) zero forces."""
    return {"squeeze_contact_pos_m": np.full((count, 3), np.nan),
            "squeeze_contact_normal": np.full((count, 3), np.nan),
            "squeeze_contact_force_n": np.zeros(count)}


def squeeze_contacts(model, data, state, control, control_spec: int, count: int) -> dict:
    """The hand-object contacts that carry force in a validation state (object frame).

    ``state`` is a FULLPHYSICS state of the rollout and ``control`` its control vector
    (``control_spec`` bits: ctrl, applied forces, the weld, the mocap pose), set into ``data`` and
    forwarded. Returns :func:`empty_squeeze_contacts`'s arrays filled with the contacts of
    positive normal force, strongest first, at most ``count``: points (count,3) m and normals
    (count,3) unit along the force the hand applies (into the object), forces (count,) N. Select
    scores the grasp's force closure on these: the simulator's contact set, palm and phalanges
    included, with its own normals (a planned contact's normal on a 3 mm rim bead is off by
    tens of degrees when the pad is a millimetre off).
    """
    import mujoco

    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    mujoco.mj_setState(model, data, state, full)
    mujoco.mj_setState(model, data, control, control_spec)
    mujoco.mj_forward(model, data)
    rows, object_second = hand_object_contacts(model, data)
    out = empty_squeeze_contacts(count)
    if not len(rows):
        return out
    inward = np.where(object_second, 1.0, -1.0)           # the frame normal points geom1 -> geom2
    force = sh.contact_normal_forces(model, data, rows)
    keep = np.argsort(-force, kind="stable")[:count]
    keep = keep[force[keep] > 0]
    obj = model.body(sh.OBJECT_BODY).id
    rot, origin = data.xmat[obj].reshape(3, 3), data.xpos[obj]
    points = (data.contact.pos[rows[keep]] - origin) @ rot                      # world -> object
    normals = (data.contact.frame[rows[keep], :3] * inward[keep, None]) @ rot
    out["squeeze_contact_pos_m"][:len(keep)] = points
    out["squeeze_contact_normal"][:len(keep)] = normals
    out["squeeze_contact_force_n"][:len(keep)] = force[keep]
    return out


def protocol_schedule(model, mass_kg: float, vcfg) -> dict:
    """Per-step protocol: ramp (n,) 0..1 grasp->squeeze targets, eq_active (n, neq) the hold weld
    on (1) during squeeze and settle, off after; xfrc (n, nbody, 6) the disturbance m g on the
    object; phase (n,) int: -2 squeeze (held), -1 released, d >= 0 disturbance direction d."""
    dt = model.opt.timestep
    steps = lambda seconds: int(round(float(seconds) / dt))
    n_ramp, n_settle, n_release = max(1, steps(vcfg.squeeze_ramp_s)), steps(vcfg.settle_s), steps(vcfg.release_s)
    directions = np.asarray(vcfg.disturbance_directions, dtype=np.float64)
    n_dist = steps(vcfg.disturbance_s)
    n_hold = n_ramp + n_settle
    n = n_hold + n_release + len(directions) * n_dist
    ramp = np.minimum(1.0, np.arange(n) / n_ramp)
    phase = np.full(n, -2)
    phase[n_hold:] = -1
    eq_active = np.zeros((n, model.neq))
    eq_active[:n_hold, model.equality(HOLD_WELD).id] = 1.0
    xfrc = np.zeros((n, model.nbody, 6))
    obj = model.body(sh.OBJECT_BODY).id
    weight = mass_kg * float(vcfg.gravity_m_s2)
    for d, direction in enumerate(directions):
        start = n_hold + n_release + d * n_dist
        phase[start:start + n_dist] = d
        xfrc[start:start + n_dist, obj, :3] = weight * direction / np.linalg.norm(direction)
    return {"ramp": ramp, "eq_active": eq_active, "xfrc": xfrc, "phase": phase, "directions": directions}


def released_change(poses, phase):
    """Displacement (K,n) m and rotation (K,n) deg of the object poses (K,n,7) from its pose at
    release (the last held step); zero while it is held (phase -2)."""
    held = np.flatnonzero(phase == -2)
    ref = poses[:, held[-1] if held.size else 0][:, None]
    disp, rot = pose_change(ref, poses)
    disp[:, phase == -2], rot[:, phase == -2] = 0.0, 0.0
    return disp, rot


def hand_object_penetration(model, data) -> float:
    """Deepest hand-object contact penetration (m, >= 0) in data's current contacts."""
    rows, _ = hand_object_contacts(model, data)
    return max(0.0, -float(data.contact.dist[rows].min())) if len(rows) else 0.0


def hand_object_contacts(model, data) -> tuple[np.ndarray, np.ndarray]:
    """The contacts in data between the hand (any body of the hand root's tree) and the object:
    their indices into data.contact (N,) int and whether the object is geom2 (N,) bool (MuJoCo's
    contact frame normal points from geom1 to geom2)."""
    obj, root = model.body(sh.OBJECT_BODY).id, model.body(sh.ROOT_BODY).id
    rows, object_second = [], []
    for j, c in enumerate(data.contact[:data.ncon]):
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if obj in (b1, b2) and root in (model.body_rootid[b1], model.body_rootid[b2]):
            rows.append(j)
            object_second.append(b2 == obj)
    return np.array(rows, int), np.array(object_second, bool)


def object_pose(model, states) -> np.ndarray:
    """(..., 7) the object's centre of mass + quaternion from FULLPHYSICS states (..., nstate)."""
    adr = model.jnt_qposadr[model.joint(sh.OBJECT_JOINT).id]
    return centre_of_mass_pose(model, states[..., 1 + adr:1 + adr + 7])  # state = [time, qpos, ...]


def centre_of_mass_pose(model, pose) -> np.ndarray:
    """(..., 7) the object's free-joint pose (frame origin + quaternion, (..., 7)) with its position
    moved to the centre of mass. The validation judges how far the object moves there: the frame's
    origin is wherever the mesh put it (a cup's or goblet's is its base, 7-10 cm below a grip on
    the rim or bowl), so a turn within the 15 deg bound would otherwise read as centimetres."""
    pose = np.array(pose, dtype=np.float64)
    com = model.body_ipos[model.body(sh.OBJECT_BODY).id]                        # body frame
    quat = pose[..., 3:7] / np.linalg.norm(pose[..., 3:7], axis=-1, keepdims=True)
    w, u = quat[..., :1], quat[..., 1:]
    turn = np.cross(u, com)
    pose[..., :3] += com + 2 * w * turn + 2 * np.cross(u, turn)                   # p + R com
    return pose


def pose_change(pose0, pose):
    """Displacement (m) and rotation angle (deg) of pose (...,7) from pose0 (broadcast)."""
    disp = np.linalg.norm(pose[..., :3] - pose0[..., :3], axis=-1)
    dot = np.abs((pose[..., 3:] * pose0[..., 3:]).sum(-1)) / (
        np.linalg.norm(pose[..., 3:], axis=-1) * np.linalg.norm(pose0[..., 3:], axis=-1))
    return disp, np.rad2deg(2 * np.arccos(np.clip(dot, 0.0, 1.0)))


def judge(penetration, disp, rot, phase, vcfg) -> dict:
    """Pass/fail with the first reason per candidate; disp (K,n) m and rot (K,n) deg from the
    rigidly-held pose, phase (n,) as in :func:`protocol_schedule`."""
    max_d, max_r = float(vcfg.max_displacement_m), float(vcfg.max_rotation_deg)
    directions = np.asarray(vcfg.disturbance_directions, dtype=np.float64)
    names = {-2: "squeeze", -1: "release"} | {
        d: "disturbance " + "".join(f"{'+' if v > 0 else '-'}{a}" for v, a in zip(vec, "xyz") if v != 0)
        for d, vec in enumerate(directions)}
    passed, reasons = np.zeros(len(penetration), dtype=bool), []
    for i in range(len(penetration)):
        if penetration[i] >= float(vcfg.max_penetration_m):
            reasons.append(f"penetration {penetration[i] * 1e3:.2f} mm")
            continue
        bad = np.flatnonzero((disp[i] > max_d) | (rot[i] > max_r))
        if bad.size:
            j = bad[0]
            reasons.append(f"lost in {names[int(phase[j])]} ({disp[i, j:].max() * 1e2:.1f} cm, "
                           f"{rot[i, j:].max():.0f} deg)")
            continue
        passed[i] = True
        reasons.append("")
    return {"passed": passed, "fail_reason": np.array(reasons), "penetration_m": penetration,
            "max_displacement_m": disp.max(axis=1), "max_rotation_deg": rot.max(axis=1)}


def replay(problem: Problem, grasp: dict, vcfg, model=None) -> dict:
    """One grasp through the same protocol and closed loop with plain mj_step (no rollout), e.g.
    in a freshly compiled model; returns {"penetration_m", "max_displacement_m",
    "max_rotation_deg", "passed", "reason"}."""
    import mujoco

    model = model or problem.model_hold
    plan = squeeze_plan(problem, {k: np.asarray(v)[None] for k, v in grasp.items()}, vcfg)
    data = mujoco.MjData(model)
    sh.set_grasp(model, data, grasp["t_m"], grasp["r6d"], grasp["theta_rad"])
    penetration = hand_object_penetration(model, data)
    mujoco.mj_resetData(model, data)
    sh.set_grasp(model, data, grasp["t_m"], grasp["r6d"], plan["start"][0])
    adr = model.jnt_qposadr[model.joint(sh.OBJECT_JOINT).id]
    schedule = protocol_schedule(model, problem.mass_kg, vcfg)
    period = max(1, int(round(float(vcfg.control_period_s) / model.opt.timestep)))
    press = np.zeros((1, len(sh.FINGERS)))
    poses = []
    for step in range(len(schedule["ramp"])):
        data.ctrl[:] = sh.actuator_targets(model, joint_targets(plan, schedule["ramp"][step], press)[0])
        data.eq_active[:] = schedule["eq_active"][step]
        data.xfrc_applied[:] = schedule["xfrc"][step]
        mujoco.mj_step(model, data)
        poses.append(data.qpos[adr:adr + 7].copy())
        if ((step + 1) % period == 0 or step + 1 == len(schedule["ramp"])) and schedule["phase"][step] == -2:
            press = grip_update(press, finger_forces(model, data.sensordata)[None], plan, vcfg)
    disp, rot = released_change(centre_of_mass_pose(model, np.array(poses))[None], schedule["phase"])
    verdict = judge(np.array([penetration]), disp, rot, schedule["phase"], vcfg)
    return {"penetration_m": penetration, "max_displacement_m": float(disp.max()),
            "max_rotation_deg": float(rot.max()),
            "passed": bool(verdict["passed"][0]), "reason": str(verdict["fail_reason"][0])}


# -- 5. zones (reporting only) ---------------------------------------------------------------------

def grasp_zone(contacts_m, zones: dict) -> str:
    """The zone most of the contacts (S,3) lie in (each named by :func:`zones.zone_of`, the rule
    every stage uses); ties go to the lowest contact's zone; '' where object.json has no zones.
    Select names a grasp by its weakest contact instead: it has the force map, this stage not."""
    if not zones or len(contacts_m) == 0:
        return ""
    labels = [zone_of(float(z), zones) for z in contacts_m[:, 2]]
    counts = {l: labels.count(l) for l in labels}
    best = max(counts.values())
    return next(labels[i] for i in np.argsort(contacts_m[:, 2], kind="stable") if counts[labels[i]] == best)


# -- writing ---------------------------------------------------------------------------------------

def write_candidates(out: Path, grasps: dict, outcome: dict, zones: list) -> None:
    """candidates.npz (byte-deterministic zip) and candidates.csv."""
    arrays = {k: v for k, v in grasps.items()}
    arrays.update({k: outcome[k] for k in ("passed", "penetration_m", "max_displacement_m",
                                           "max_rotation_deg", "squeeze_theta_rad")
                   + SQUEEZE_CONTACT_KEYS})
    arrays["fail_reason"] = outcome["fail_reason"].astype(str)
    arrays["zone"] = np.array(zones, dtype=str)
    arrays["fingers"] = np.array(sh.FINGERS)
    arrays["joint_names"] = np.array(sh.JOINT_NAMES)
    save_npz_deterministic(out / "candidates.npz", **{k: arrays[k] for k in sorted(arrays)})
    header = ["index", "passed", "fail_reason", "zone", "init_kind", "energy"] + [f"e_{t}" for t in TERMS] + [
        "penetration_m", "max_displacement_m", "max_rotation_deg", "contact_fingers"]
    lines = [",".join(header)]
    for i in range(len(grasps["energy"])):
        fingers = "|".join(sh.FINGERS[f] for f in grasps["contact_finger"][i])
        row = [str(i), str(bool(outcome["passed"][i])), f'"{outcome["fail_reason"][i]}"', zones[i],
               str(grasps["init_kind"][i]), f"{grasps['energy'][i]:.6g}"] + [f"{grasps[f'e_{t}'][i]:.6g}" for t in TERMS] + [
            f"{outcome['penetration_m'][i]:.6g}", f"{outcome['max_displacement_m'][i]:.6g}",
            f"{outcome['max_rotation_deg'][i]:.6g}", fingers]
        lines.append(",".join(row))
    (out / "candidates.csv").write_text("\n".join(lines) + "\n")


def protocol(cfg, physics: dict, problem: Problem) -> dict:
    """The validation protocol as run (protocol.json)."""
    from omegaconf import OmegaConf

    v = OmegaConf.to_container(cfg.validation, resolve=True)
    return {"validation": v, "friction_static": float(physics["friction_static"]),
            "object_mass_kg": problem.mass_kg,
            "disturbance_force_n": problem.mass_kg * float(cfg.validation.gravity_m_s2),
            "sequence": "no table, gravity off, the object a free body at its real mass: place "
                        "hand and squeeze with the object welded to the world, settle, release "
                        "(weld off), then a force = the object's weight m g along each "
                        "disturbance direction in turn",
            "hand": "gymnasium-robotics Shadow Hand MJCF, mocap root, position actuators and force ranges as in the MJCF",
            "reference_pose": "the object's pose at release; displacement (of its centre of mass) "
                              "and rotation are the worst from release to the end of the last disturbance",
            "enveloping_grasps": "wrap / top_wrap / section_wrap candidates (init.wrap_min_weight_n and heavier): "
                                 "closed by the finger servos and seated in the hand (wrap settings), "
                                 "then validated from the seated grasp, their squeeze = the servos "
                                 "closing toward wrap_target_rad (no force loop)",
            "wrap": OmegaConf.to_container(cfg.wrap, resolve=True),
            "optimiser": OmegaConf.to_container(cfg.optimiser, resolve=True),
            "energy_weights": OmegaConf.to_container(cfg.energy, resolve=True),
            "contact_slots": problem.slot_fingers, "num_candidates": int(cfg.num_candidates),
            "seed": int(cfg.seed), "device": problem.device}


def draw_best(path: Path, mesh, problem: Problem, grasps: dict, outcome: dict, count: int) -> None:
    """best.png: the lowest-energy validated grasps (or the lowest-energy ones if none passed):
    object surface samples and the hand's keypoint spheres from forward kinematics."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    order = np.argsort(grasps["energy"])
    chosen = [i for i in order if outcome["passed"][i]][:count] or list(order[:count])
    kin, kp = problem.kin, problem.kin.keypoints
    pts = problem.cloud.points.cpu().numpy()[::4]
    fig = plt.figure(figsize=(3.2 * len(chosen), 3.4), dpi=100)
    for j, i in enumerate(chosen):
        dt, dev = torch.float32, problem.device
        with torch.no_grad():
            frames = kin.forward(torch.as_tensor(grasps["t_m"][i:i + 1], dtype=dt, device=dev),
                                 sh.rotation_from_r6d(torch.as_tensor(grasps["r6d"][i:i + 1], dtype=dt, device=dev)),
                                 torch.as_tensor(grasps["theta_rad"][i:i + 1], dtype=dt, device=dev))
            hand = kin.points_in_world(frames, kp["body"], kp["local"])[0].cpu().numpy()
        ax = fig.add_subplot(1, len(chosen), j + 1, projection="3d")
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.3, c="0.6")
        ax.scatter(hand[:, 0], hand[:, 1], hand[:, 2], s=6, c=kp["finger"].cpu().numpy(), cmap="tab10",
                   vmin=-1, vmax=8)
        c = grasps["contact_pos_m"][i]
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=25, c="red", marker="x")
        centre, half = pts.mean(0), (pts.max(0) - pts.min(0)).max() * 0.9
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_title(f"#{i} E={grasps['energy'][i]:.2f} {'pass' if outcome['passed'][i] else 'fail'}", fontsize=8)
        ax.tick_params(labelsize=5)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def summarise(grasps, outcome, zones, seconds_optimise, seconds_validate, problem) -> dict:
    """result.candidates for run.json (DESIGN §3)."""
    passed = outcome["passed"]
    by_zone: dict[str, int] = {}
    for z, p in zip(zones, passed):
        if p:
            by_zone[z or "none"] = by_zone.get(z or "none", 0) + 1
    return {"generated": int(len(passed)), "validated": int(passed.sum()),
            "max_penetration_m": float(outcome["penetration_m"][passed].max()) if passed.any() else 0.0,
            "validated_by_zone": dict(sorted(by_zone.items())),
            "pass_rate": float(passed.mean()), "seconds_optimise": round(seconds_optimise, 3),
            "seconds_validate": round(seconds_validate, 3), "device": problem.device}
