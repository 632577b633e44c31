"""Grasp selection: functional filter, baseline utility, force-map-aware re-ranking (§III-D.3-4).

Reads   candidates: candidates.npz (t_m, r6d, theta_rad, tip_pos_m, penetration_m, passed; the
                    planned contacts' hand points contact_pos_m and fingers contact_finger,
                    the squeeze contacts squeeze_contact_* and the enveloping grasps' closing
                    targets wrap_target_rad where present)
        forcemap:   forcemap.usda (through ``forcemap.read_vertex_forces``: the one source of
                    admissible force), zones.json (zone z extents, only to name zones)
        asset:      collision.xml, physics.json (the grip scene of the approach check)
Writes  rankings.csv   every candidate, every score, the reason it was discarded
        selection.json {"ok", "error", "baseline": pick, "ours": pick, "pool" (the top M's
                       indices), "f_max_n", "lambda", "action", "top_m", "counts",
                       "best_rank_by_zone", "best_rank_by_fingertip_zone"}; a pick carries the full grasp (t_m, r6d,
                       theta_rad, tip_pos_m) so the grip stage needs nothing else, and its
                       weakest contact (weakest_contact, weakest_point_m) for the viewer
Config  select.* · task.action · task.lambda · hand · grip.sim, grip.approach.<the planner's keys:
        APPROACH_PLANNER_KEYS>, grip.contact.planned_tolerance_m, grip.impedance.ik_damping_m (the
        approach check runs the grip stage's planner)

Steps, for the K candidates (only validated ones can be picked):
1. contacts: per finger, the surface point closest to the pad point the validation squeezed with
   it (the candidate's planned contact, candidates.npz contact_pos_m: a contact however far, the
   grip presses it) or, for a finger without one, to its fingertip site when within
   ``select.contacts.tolerance_m`` of the surface: its closest triangle, the normal that
   triangle's (outward on a closed mesh); F_k by barycentric interpolation of the vertex forces
   (paper eq. 5);
   With ``select.contacts.include_squeeze`` the contacts also include those that pressed in the
   validation's squeeze (MuJoCo's points, palm and phalanges included: a rim claw's finger that
   also presses the wall below), each located on the map the same way within
   ``select.contacts.squeeze_tolerance_m``;
2. S_F = min_k F_k - alpha Var_k F_k (eq. 6) over the contacts (a pad the squeeze pressed counts
   twice, as its planned contact and as MuJoCo's: immaterial at alpha = 1e-6 /N);
3. functional filter: P(c_F | o, a) >= tau_F (eq. 3) from a geometric task-affordance evaluator
   (``TaskAffordanceEvaluator``; a learned one can replace it);
4. baseline utility U = 1 + sum_i 2^(N-i) prod_{c in level i} sigma(c) (GRaCE): level 1 stability
   (Ferrari-Canny epsilon of the contacts the grip stage will hold, ``utility.stability.contacts``:
   a fingertip grasp's planned contacts of the fingers that hold one, which the pads' impedance
   presses along their normals; an enveloping grasp's contacts in the validation's squeeze,
   MuJoCo's own, whose closing the grip replays), reachability, collision margin; level 2 the
   functional criterion;
5. interaction-mode filter: for lambda <= select.delicate_lambda, discard grasps with any
   F_k < lambda F_max (F_max = the largest force of the map);
6. approach check (``select.approach_check``): walking down U, each grasp that would be the
   baseline or enter the pool is planned by the grip stage's own approach planner
   (``grip.plan_pick``, table and all); one whose best straight line still passes deeper than
   ``grip.approach.max_penetration_m`` into the object or table is discarded (the grip stage could
   not run it) and the next one by U takes its place;
7. baseline = argmax U over the functionally filtered, approachable set (no force-map
   information); ours = argmax S_F among the top M by U of the approachable set that also passes
   the interaction-mode filter.

The zone of a grasp is the zone of its weakest contact. When nothing survives, selection.json says
so (``ok: false``, ``error``, the missing pick null) instead of the stage failing: the grip stage
then reports it for the grasp it was asked to run.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from .artifact_io import json_number
from .candidates import SQUEEZE_CONTACT_KEYS, enveloping_rows
from .errors import (UserError, check_bool, check_choice, check_fraction, check_integer, check_non_negative,
                     check_positive, check_ranges)
from .shadow_hand import FINGERS, hand_model_files, rotation_from_r6d
from .symmetry import plane_basis
from .task import check_lambda
from .workflow import Context, Stage
from .zones import zone_of

#: grip.approach's keys that grip.plan_pick and grip.approach_blocked read (select's approach check)
APPROACH_PLANNER_KEYS = ("directions", "retreat_m", "backoff_fractions", "open_fractions", "samples",
                         "clearance_m", "collision_tolerance_m", "max_penetration_m", "ik_iterations",
                         "planner")

STAGE = Stage(name="select", reads=("candidates", "forcemap", "asset"),
              config=("select", "task.action", "task.lambda", "hand", "grip.sim",
                      *(f"grip.approach.{k}" for k in APPROACH_PLANNER_KEYS),
                      "grip.contact.planned_tolerance_m", "grip.impedance.ik_damping_m"),
              code_version=18,
              writes=("rankings.csv", "selection.json"), model_files=hand_model_files)

FLOAT_FORMAT = "{:.6g}"  # rankings.csv: fixed formatting keeps the bytes deterministic


# -- data ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Surface:
    """The object's surface and its admissible force field (object frame, metres, newtons)."""

    points_m: np.ndarray   # (V, 3)
    faces: np.ndarray      # (F, 3) int
    force_n: np.ndarray    # (V,)
    mesh: object           # trimesh.Trimesh over points/faces, unprocessed (vertex order kept)


@dataclass(frozen=True)
class Contacts:
    """Fingertip contacts of K grasps, five fingers each (FINGERS order)."""

    point_m: np.ndarray       # (K, 5, 3) closest surface point to each query (pad point or tip site)
    distance_m: np.ndarray    # (K, 5) query point to surface
    triangle: np.ndarray      # (K, 5) int, index of the closest triangle
    barycentric: np.ndarray   # (K, 5, 3) of point_m in that triangle
    normal_out: np.ndarray    # (K, 5, 3) unit surface normal at point_m, out of the material
    in_contact: np.ndarray    # (K, 5) bool


@dataclass(frozen=True)
class ScoredContacts:
    """The contacts S_F, the zones and the lambda filter score: the five fingertips' (FINGERS
    order) and then, where candidates.npz has them and ``select.contacts.include_squeeze`` is on,
    the C contacts that pressed in the validation's squeeze (palm and phalanges included)."""

    force_n: np.ndarray       # (K, 5 + C) admissible force F* at each contact, newtons
    in_contact: np.ndarray    # (K, 5 + C) bool
    zones: list               # (K, 5 + C) zone labels (None off contact)
    point_m: np.ndarray       # (K, 5 + C, 3) each contact's point on the map's mesh, m


@dataclass(frozen=True)
class ObjectInfo:
    """What the task-affordance evaluator knows of the object (object frame: axis +z, base z=0)."""

    height_m: float
    max_radius_m: float                 # largest vertex distance from the axis
    center_m: np.ndarray                # (3,) centre of mass (shell centroid if not watertight)
    torque_scale_m: float               # largest vertex distance from center_m
    opening_radius_m: float | None      # radius of the top opening; None = closed top
    opening_floor_z_m: float | None     # the cavity's floor under the opening


@dataclass(frozen=True)
class GraspFeatures:
    """One grasp, as the task-affordance evaluator sees it."""

    tip_pos_m: np.ndarray       # (5, 3) fingertip sites
    contact_pos_m: np.ndarray   # (5, 3) their closest surface points
    in_contact: np.ndarray      # (5,) bool
    root_pos_m: np.ndarray      # (3,) hand root
    approach_axis: np.ndarray   # (3,) unit, wrist -> fingers
    open_above: np.ndarray      # (5,) bool, no surface straight above the fingertip (+z ray)


class TaskAffordanceEvaluator(Protocol):
    """P(c_F | o, y): the probability that a grasp serves the task's functional goal (paper eq. 3).

    The geometric evaluator below implements it; a learned one (TaskGrasp-like) can replace it.
    """

    def probability(self, grasp_features: GraspFeatures, object_info: ObjectInfo,
                    action: str) -> float: ...


# -- stage ---------------------------------------------------------------------------------
def run(ctx: Context) -> dict:
    check(ctx.cfg)
    cfg = ctx.cfg.select
    action, lam = str(ctx.cfg.task.action), check_lambda(ctx.cfg.task.get("lambda"))
    evaluator = GeometricTaskAffordance(cfg.functional)

    cand = load_candidates(ctx.input("candidates", "candidates.npz"))
    surface = load_surface(ctx.input("forcemap", "forcemap.usda"))
    zones = json.loads(ctx.input("forcemap", "zones.json").read_text()).get("zones", {})
    obj = object_info(surface.mesh, cfg.functional.opening)
    f_max_n = float(surface.force_n.max())

    query = contact_query_points(cand["tip_pos_m"], cand.get("planned_hand_m"), cand.get("planned_finger"))
    located = locate_contacts(surface.mesh, query, float(cfg.contacts.tolerance_m), facing_m=cand["tip_pos_m"])
    contacts = planned_in_contact(located, cand)
    force_n = contact_forces(surface.faces, surface.force_n, contacts.triangle,
                             contacts.barycentric)
    finger_zones = contact_zone_labels(contacts.point_m[..., 2], contacts.in_contact, zones)
    pressed = (pressed_contacts(surface, cand, float(cfg.contacts.squeeze_tolerance_m))
               if cfg.contacts.include_squeeze else None)
    scored = scored_contacts(force_n, contacts.in_contact, finger_zones, contacts.point_m, pressed, zones)
    f_min_n, f_var_n2, s_f = force_score(scored.force_n, scored.in_contact, float(cfg.alpha_per_n))
    weakest = weakest_contact(scored.force_n, scored.in_contact)
    zone = grasp_zones(scored.zones, weakest)

    approach = approach_axes(cand["r6d"], approach_axis_local(cfg.utility.reachability))
    open_above = nothing_above(surface.mesh, cand["tip_pos_m"])
    features = [GraspFeatures(cand["tip_pos_m"][i], contacts.point_m[i], contacts.in_contact[i],
                              cand["t_m"][i], approach[i], open_above[i])
                for i in range(len(approach))]
    p_func = np.array([evaluator.probability(g, obj, action) for g in features])
    cues = [evaluator.cues(g, obj, action) for g in features]  # the reasons, for rankings.csv
    levels = utility_criteria(cand, contacts, approach, obj, p_func, cfg.utility)
    utility = grace_utility(levels)

    delicate_ok = interaction_mode_keep(scored.force_n, scored.in_contact, lam, f_max_n,
                                        float(cfg.delicate_lambda))
    pick_of = lambda i: pick_record(i, cand, contacts, force_n, f_min_n, s_f, utility, finger_zones,
                                    zone, weakest, scored.point_m)
    table = decide(cand["passed"], contacts.in_contact.sum(axis=1) >= int(cfg.contacts.min_count),
                   p_func, float(cfg.functional.tau), delicate_ok, utility, s_f, int(cfg.top_m),
                   approach_check(ctx, surface, pick_of) if cfg.approach_check else None)

    rows = ranking_rows(cand, contacts, force_n, f_min_n, f_var_n2, s_f, finger_zones, zone, weakest,
                        cues, p_func, levels, utility, table, lam, f_max_n, cfg, scored)
    write_rankings(ctx.out / "rankings.csv", rows)
    picks = {name: None if table[name] is None else pick_of(table[name]) for name in ("baseline", "ours")}
    fingertip_zone = grasp_zones(finger_zones, weakest_contact(force_n, contacts.in_contact))
    selection = selection_record(picks, table, zone, f_max_n, lam, action, int(cfg.top_m),
                                 cfg.delicate_lambda, fingertip_zone)
    (ctx.out / "selection.json").write_text(json.dumps(selection, indent=2, sort_keys=True) + "\n")
    if not selection["ok"]:
        ctx.log.warning("select: %s", selection["error"])
    return result_record(selection)


# -- inputs --------------------------------------------------------------------------------
CANDIDATE_KEYS = ("t_m", "r6d", "theta_rad", "tip_pos_m", "penetration_m", "passed")
PLAN_KEYS = ("contact_pos_m", "contact_finger")


def load_candidates(path) -> dict[str, np.ndarray]:
    """The arrays of candidates.npz this stage uses: t_m (K,3), r6d (K,6), theta_rad (K,24),
    tip_pos_m (K,5,3) metres in FINGERS order, penetration_m (K,), passed (K,) bool; with the
    planned contacts also planned_hand_m (K,S,3) m, their points on the hand (contact_pos_m), and
    planned_finger (K,S) int, the finger holding each; with the
    validation's squeeze contacts also squeeze_contact_pos_m (K,C,3) m, squeeze_contact_normal
    (K,C,3) unit into the object, squeeze_contact_force_n (K,C) N (0: no contact); with closing
    targets wrap_target_rad (K,24) rad (NaN rows: not an enveloping grasp)."""
    with np.load(path) as data:
        missing = [k for k in CANDIDATE_KEYS if k not in data]
        if missing:
            raise ValueError(f"{path}: candidates.npz lacks {', '.join(missing)}")
        cand = {k: np.asarray(data[k]) for k in CANDIDATE_KEYS}
        if all(k in data for k in PLAN_KEYS) and np.asarray(data["contact_finger"]).ndim == 2:
            cand["planned_hand_m"] = np.asarray(data["contact_pos_m"], float)
            cand["planned_finger"] = np.asarray(data["contact_finger"], np.int64)
        if all(k in data for k in SQUEEZE_CONTACT_KEYS):
            cand.update({k: np.asarray(data[k], float) for k in SQUEEZE_CONTACT_KEYS})
        if "wrap_target_rad" in data:
            cand["wrap_target_rad"] = np.asarray(data["wrap_target_rad"], float)
    cand["passed"] = cand["passed"].astype(bool)
    cand["tip_pos_m"] = cand["tip_pos_m"].astype(float).reshape(-1, len(FINGERS), 3)
    return cand


def contact_query_points(tip_pos_m: np.ndarray, planned_hand_m: np.ndarray | None = None,
                         planned_finger: np.ndarray | None = None) -> np.ndarray:
    """(K,5,3) m: the points whose closest surface point is each finger's contact. A finger holding
    a planned contact (the contacts the validation squeezed; its first one if it holds several)
    is looked for from that contact's point on its pad (planned_hand_m (K,S,3)), which the tip
    site sits 5-9 mm behind -- on a cup's 3 mm rim bead the tip site's nearest surface point is
    often the wall under it. The pad point rather than the plan's surface point (the pad point
    moved its distance along the optimiser's normal): that normal is smoothed over 3 mm
    (candidates.object.normal_smoothing_m), 16 deg off a 1 mm bead's own in the median and 55 deg
    at the 90th percentile (plastic cup), which put surface points under the bead that the pad
    touches at its equator. Every other finger at its tip site (tip_pos_m (K,5,3)), a contact
    when within the tolerance."""
    query = np.array(tip_pos_m, float, copy=True)
    if planned_hand_m is None or planned_finger is None:
        return query
    for s in reversed(range(planned_finger.shape[1])):   # the first slot of a finger wins
        finger = planned_finger[:, s]
        ok = (finger >= 0) & (finger < query.shape[1])
        query[np.flatnonzero(ok), finger[ok]] = planned_hand_m[ok, s]
    return query


def planned_in_contact(contacts: Contacts, cand: dict) -> Contacts:
    """The contacts with every finger that holds a planned contact in contact, however far its pad
    point lies from the map's mesh (up to 26 mm on the goblet's seated wraps): the grip stage
    presses each of them (grip.Grasp.from_plan), so its F* and its place in epsilon count."""
    if "planned_finger" not in cand:
        return contacts
    return replace(contacts, in_contact=contacts.in_contact | planned_fingers(cand))


def load_surface(usda_path) -> Surface:
    """The mesh and its vertex force primvar, read through forcemap.read_vertex_forces."""
    import trimesh

    from .forcemap import read_vertex_forces

    points, faces, force = read_vertex_forces(usda_path)
    points = np.asarray(points, float)
    faces = np.asarray(faces, np.int64)
    mesh = trimesh.Trimesh(points, faces, process=False)
    return Surface(points, faces, np.asarray(force, float), mesh)


def object_info(mesh, opening_cfg) -> ObjectInfo:
    """Height, radii, centre and the top opening (if any) of an upright object (axis +z, base z=0).

    The opening: a ray down the axis from above the top whose first hit lies more than
    ``min_depth_m`` below the top (or no hit: a tube) means an open top; its radius is the least
    axis distance of the vertices within ``top_band_m`` of the top.
    """
    v = np.asarray(mesh.vertices, float)
    z_lo, z_hi = float(v[:, 2].min()), float(v[:, 2].max())
    radial = np.linalg.norm(v[:, :2], axis=1)
    center = np.asarray(mesh.center_mass if mesh.is_volume else
                        mesh.triangles_center.T @ mesh.area_faces / mesh.area, float)
    height = z_hi - z_lo
    origin = np.array([[0.0, 0.0, z_hi + height]])
    hits, _, _ = mesh.ray.intersects_location(origin, np.array([[0.0, 0.0, -1.0]]),
                                              multiple_hits=False)
    floor_z = float(hits[:, 2].max()) if len(hits) else z_lo
    is_open = z_hi - floor_z > float(opening_cfg.min_depth_m)
    top = v[:, 2] >= z_hi - float(opening_cfg.top_band_m)
    return ObjectInfo(
        height_m=height, max_radius_m=float(radial.max()), center_m=center,
        torque_scale_m=float(np.linalg.norm(v - center, axis=1).max()),
        opening_radius_m=float(radial[top].min()) if is_open else None,
        opening_floor_z_m=floor_z if is_open else None)


# -- 1. contacts and the admissible force there ----------------------------------------------
def locate_contacts(mesh, tip_pos_m: np.ndarray, tolerance_m: float,
                    facing_m: np.ndarray | None = None) -> Contacts:
    """Project every query point (K, 5, 3) onto the surface; those within tolerance_m are contacts.

    The normal is the closest triangle's, out of the material, with facing_m (K, 5, 3) the side of
    the surface the finger is on (its fingertip sites; default the query points themselves):

    * on a closed, consistently wound mesh (trimesh's ``is_volume``: the asset's meshes) the
      triangle's winding points out of the material, which holds for a query point inside the
      material too (40 of the goblet's 120 planned pads lie 1-2 mm inside its glass); only where
      both the query and facing_m lie behind the triangle is it turned round: a pad pressed past
      the middle of a 0.4 mm wall, whose closest triangle is the wall's other face;
    * on an open mesh it is turned toward facing_m.
    """
    import trimesh

    k, n = tip_pos_m.shape[:2]
    tips = tip_pos_m.reshape(-1, 3)
    if len(tips) == 0:  # no candidates: empty arrays of the right shapes
        return Contacts(np.zeros((k, n, 3)), np.zeros((k, n)), np.zeros((k, n), np.int64),
                        np.zeros((k, n, 3)), np.zeros((k, n, 3)), np.zeros((k, n), bool))
    closest, distance, tri = trimesh.proximity.closest_point(mesh, tips)
    corners = mesh.triangles[tri]
    bary = np.clip(trimesh.triangles.points_to_barycentric(corners, closest), 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    normal = np.asarray(mesh.face_normals[tri], float)
    side = tips if facing_m is None else np.asarray(facing_m, float).reshape(-1, 3)
    flip = np.einsum("ij,ij->i", normal, side - closest) < 0.0
    if mesh.is_volume:
        flip &= np.einsum("ij,ij->i", normal, tips - closest) < 0.0
    normal[flip] *= -1.0
    shape = (k, n)
    return Contacts(point_m=closest.reshape(k, n, 3), distance_m=distance.reshape(shape),
                    triangle=np.asarray(tri).reshape(shape), barycentric=bary.reshape(k, n, 3),
                    normal_out=normal.reshape(k, n, 3),
                    in_contact=(distance <= tolerance_m).reshape(shape))


def contact_forces(faces: np.ndarray, vertex_force_n: np.ndarray, triangle: np.ndarray,
                   barycentric: np.ndarray) -> np.ndarray:
    """F_{i,k} = sum_j lambda^(j) F(v^(j)) (paper eq. 5).

    faces (F, 3) int, vertex_force_n (V,) newtons, triangle (...) int, barycentric (..., 3)
    -> (...) newtons
    """
    return np.einsum("...j,...j->...", barycentric, vertex_force_n[faces[triangle]])


def force_score(force_n: np.ndarray, in_contact: np.ndarray, alpha_per_n: float):
    """(f_min_n, f_var_n2, S_F), each (K,): S_F = min_k F_k - alpha Var_k F_k over the contacts
    (population variance); NaN for a grasp without contacts."""
    masked = np.where(in_contact, force_n, np.nan)
    has = in_contact.any(axis=1)
    f_min = np.full(len(force_n), np.nan)
    f_var = np.full(len(force_n), np.nan)
    f_min[has] = np.nanmin(masked[has], axis=1)
    f_var[has] = np.nanvar(masked[has], axis=1)
    return f_min, f_var, f_min - alpha_per_n * f_var


def pressed_contacts(surface: Surface, cand: dict, tolerance_m: float) -> tuple | None:
    """The validation's squeeze contacts that pressed (candidates.npz squeeze_contact_*, MuJoCo's
    points on the collision model), each projected to its closest triangle of the map's mesh:
    ((K, C) F* newtons, (K, C) bool pressed and within tolerance_m of the surface, (K, C, 3) the
    points on the mesh, m).
    None for a candidates.npz without them. A grasp whose fingertips are on a rim may press the
    wall under it with its middle phalanges; its grip then presses there too (plastic cup: 0.32 N
    wall contacts 6 mm under a rim claw's pads, 2 violations in the grip stage)."""
    if "squeeze_contact_pos_m" not in cand:
        return None
    pos = np.nan_to_num(np.asarray(cand["squeeze_contact_pos_m"], float))
    inward = np.nan_to_num(np.asarray(cand["squeeze_contact_normal"], float))
    located = locate_contacts(surface.mesh, pos, tolerance_m, facing_m=pos - 1e-3 * inward)
    force = contact_forces(surface.faces, surface.force_n, located.triangle, located.barycentric)
    pressed = (np.asarray(cand["squeeze_contact_force_n"], float) > 0) & located.in_contact
    return force, pressed, located.point_m


def scored_contacts(force_n: np.ndarray, in_contact: np.ndarray, finger_zones: list,
                    point_m: np.ndarray, pressed: tuple | None, zones: dict) -> ScoredContacts:
    """The fingertip contacts (K, 5; their points point_m (K, 5, 3) m on the mesh), followed by
    the squeeze's pressed ones (``pressed_contacts``)."""
    if pressed is None:
        return ScoredContacts(force_n, in_contact, finger_zones, point_m)
    force, touch, points = pressed
    labels = contact_zone_labels(points[..., 2], touch, zones)
    return ScoredContacts(np.concatenate([force_n, force], axis=1),
                          np.concatenate([in_contact, touch], axis=1),
                          [a + b for a, b in zip(finger_zones, labels)],
                          np.concatenate([point_m, points], axis=1))


def contact_name(k: int) -> str | None:
    """The name of scored contact k: a finger's (its fingertip), squeeze contact k - 5, or None
    (k = -1: no contact)."""
    if k < 0:
        return None
    return FINGERS[k] if k < len(FINGERS) else f"squeeze{k - len(FINGERS)}"


def weakest_contact(force_n: np.ndarray, in_contact: np.ndarray) -> np.ndarray:
    """(K,) int: the index of the least admissible contact (< 5: a finger's, in FINGERS order;
    >= 5: a squeeze contact of :class:`ScoredContacts`); -1 without contacts."""
    if force_n.shape[1] == 0:
        return np.full(len(force_n), -1)
    masked = np.where(in_contact, force_n, np.inf)
    return np.where(in_contact.any(axis=1), masked.argmin(axis=1), -1)


def grasp_zones(finger_zones: list[list], weakest: np.ndarray) -> list:
    """(K,) the zone of each grasp: its weakest contact's (None for a grasp touching nothing)."""
    return [finger_zones[i][k] if k >= 0 else None for i, k in enumerate(weakest)]


def contact_zone_labels(z_m: np.ndarray, in_contact: np.ndarray, zones: dict) -> list[list]:
    """(K, 5) zone labels of the contacts (None for fingers not in contact)."""
    return [[zone_of(float(z), zones) if touch else None for z, touch in zip(zs, touches)]
            for zs, touches in zip(z_m, in_contact)]


# -- 3. functional-goal filter ---------------------------------------------------------------
def nothing_above(mesh, points_m: np.ndarray) -> np.ndarray:
    """(..., ) bool for points (..., 3): a ray straight up (+z) from the point meets no surface.

    Inside an open vessel's cavity or over its opening this holds; beside a wall that flares
    outward above the point, or under a goblet's bowl, it does not.
    """
    flat = points_m.reshape(-1, 3)
    up = np.tile([0.0, 0.0, 1.0], (len(flat), 1))
    return ~np.asarray(mesh.ray.intersects_any(flat, up), bool).reshape(points_m.shape[:-1])


def logistic(x):
    """sigma(x) = 1 / (1 + e^-x), overflow-free."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x, float)))


class GeometricTaskAffordance:
    """P(c_F | o, a) from interpretable geometric cues, one product of cue probabilities per action.

    opening_clear  no fingertip over or inside the top opening (pick_and_place of a cup):
                   prod_k [1 - sigma((r_open - edge - r_k)/s) sigma((z_k - z_floor)/s) open_above_k]
                   (the tip within the opening's cylinder, with nothing above it); 1 for closed tops
    free_band      the receiver's hand needs a free band of the body (hand_over): the longest
                   height interval of the object outside the fingertips' z-span, against width_m
    """

    def __init__(self, cfg):
        self.cfg = cfg
        for action, cues in cfg.cues.items():
            if isinstance(cues, str) or not isinstance(cues, Sequence):
                raise UserError(f"select.functional.cues.{action}={cues}: expected a list of cues "
                                f"(some of: {', '.join(self.CUES)}; [] for none)")
        self.by_action = {str(a): tuple(str(c) for c in cues) for a, cues in cfg.cues.items()}
        unknown = {c for cues in self.by_action.values() for c in cues} - set(self.CUES)
        if unknown:
            raise UserError(f"select.functional.cues={sorted(unknown)}: unknown cue "
                            f"(expected some of: {', '.join(self.CUES)})")

    def check_action(self, action: str) -> None:
        if action not in self.by_action:
            raise UserError(f"task.action={action}: expected one of: {', '.join(self.by_action)}")

    def cues(self, grasp_features: GraspFeatures, object_info: ObjectInfo,
             action: str) -> dict[str, float]:
        """{cue: probability} of the cues the action requires."""
        return {c: float(getattr(self, c)(grasp_features, object_info))
                for c in self.by_action[action]}

    def probability(self, grasp_features: GraspFeatures, object_info: ObjectInfo,
                    action: str) -> float:
        return float(np.prod(list(self.cues(grasp_features, object_info, action).values())))

    def opening_clear(self, g: GraspFeatures, obj: ObjectInfo) -> float:
        if obj.opening_radius_m is None:
            return 1.0
        s = float(self.cfg.opening.scale_m)
        radial = np.linalg.norm(g.tip_pos_m[:, :2], axis=1)
        edge = float(self.cfg.opening.edge_m)
        inside = (logistic((obj.opening_radius_m - edge - radial) / s)
                  * logistic((g.tip_pos_m[:, 2] - obj.opening_floor_z_m) / s) * g.open_above)
        return float(np.prod(1.0 - inside))

    def free_band(self, g: GraspFeatures, obj: ObjectInfo) -> float:
        z = np.clip(g.tip_pos_m[:, 2], 0.0, obj.height_m)
        band = max(z.min(), obj.height_m - z.max())
        return float(logistic((band - float(self.cfg.free_band.width_m))
                              / float(self.cfg.free_band.scale_m)))

    CUES = ("opening_clear", "free_band")


# -- 4. baseline utility (GRaCE) -------------------------------------------------------------
def ferrari_canny_epsilon(points_m: np.ndarray, normals_in: np.ndarray, center_m: np.ndarray,
                          torque_scale_m: float, friction: float, cone_edges: int) -> float:
    """Ferrari-Canny epsilon (L1 grasp wrench space) of point contacts with Coulomb friction.

    points_m (n, 3), normals_in (n, 3) unit, pointing into the object; each contact's friction cone
    is approximated by ``cone_edges`` unit-normal-force edges; torques are about center_m divided by
    torque_scale_m. Returns the radius of the largest origin-centred ball inside the convex hull of
    all edge wrenches, 0 when the origin is not strictly inside (no force closure).
    """
    from scipy.spatial import ConvexHull, QhullError

    if len(points_m) == 0:
        return 0.0
    t1, t2 = plane_basis(normals_in)
    phi = 2.0 * np.pi * np.arange(cone_edges) / cone_edges
    forces = normals_in[:, None, :] + friction * (np.cos(phi)[None, :, None] * t1[:, None, :]
                                                  + np.sin(phi)[None, :, None] * t2[:, None, :])
    torques = np.cross((points_m - center_m)[:, None, :], forces) / torque_scale_m
    wrenches = np.concatenate([forces, torques], axis=2).reshape(-1, 6)
    try:
        hull = ConvexHull(wrenches)
    except (QhullError, ValueError):  # degenerate (flat) wrench set: no 6-D closure
        return 0.0
    return max(0.0, float(-hull.equations[:, -1].max()))


def approach_axes(r6d: np.ndarray, axis_local: np.ndarray) -> np.ndarray:
    """(K, 3) unit approach axes in the object frame: R(r6d) @ axis_local (shadow_hand's 6D)."""
    return rotation_from_r6d(np.asarray(r6d, float)) @ axis_local


def utility_criteria(cand: dict, contacts: Contacts, approach: np.ndarray, obj: ObjectInfo,
                     p_functional: np.ndarray, cfg) -> dict[str, dict[str, np.ndarray]]:
    """The criteria of U: {"values": {name: (K,)}, "sigma": {criterion: (K,)},
    "levels": [[level-1 criteria], [level-2 criteria]]}.

    stability     sigma(Ferrari-Canny epsilon, friction cone of the ranking) of the contacts
                  ``stability.contacts`` names: ``planned`` the planned contacts of the fingers
                  that hold one (:func:`planned_fingers`, the fingers the grip presses; every
                  fingertip within tolerance without plan arrays), with the map mesh's normals;
                  ``squeeze`` those that held the object at the end of
                  the validation's squeeze (MuJoCo's points and normals, palm and phalanges
                  included: squeeze_contact_*; none, e.g. never simulated: 0); ``executed`` the
                  squeeze's for an enveloping grasp (finite wrap_target_rad with planned
                  contacts, :func:`enveloping_grasps`: the grip closes it with the joint servos as
                  the validation did), the planned ones otherwise (the grip's pad impedance pushes
                  those points along those normals; a finger holding several slots is scored at
                  its first, while the grip presses the mean of those on its distal link). Without
                  squeeze arrays in candidates.npz every grasp takes the planned contacts. The
                  two families are on different scales (squeeze epsilon ~2x on the cups): with
                  the defaults a set is all enveloping (goblet) or all fingertip grasps (cups),
                  so they are never ranked against each other. The rankings have epsilon (the
                  one used), epsilon_planned, epsilon_squeeze and epsilon_fingertips (every
                  fingertip contact within tolerance, gripped or not)
    reachability  sigma(approach from the table side or above) * sigma(wrist above the table)
    collision     sigma(clearance): the least of the fingertips' and wrist's height above the
                  table (less the finger radius) and minus the hand-object penetration
    functional    P(c_F | o, a) itself (already a probability)
    """
    st, re, co = cfg.stability, cfg.reachability, cfg.collision
    closure = lambda points, normals_in: ferrari_canny_epsilon(
        points, normals_in, obj.center_m, obj.torque_scale_m, float(st.friction), int(st.cone_edges))
    eps_tips = np.array([closure(points[touch], -normals[touch]) for points, normals, touch
                         in zip(contacts.point_m, contacts.normal_out, contacts.in_contact)])
    gripped = contacts.in_contact & planned_fingers(cand)
    # only a grasp with a touching fingertip the grip does not press has another planned epsilon
    eps_planned = np.array([closure(points[touch], -normals[touch]) if (touch != every).any() else e
                            for points, normals, touch, every, e
                            in zip(contacts.point_m, contacts.normal_out, gripped, contacts.in_contact, eps_tips)])
    if "squeeze_contact_force_n" in cand:
        held = cand["squeeze_contact_force_n"] > 0                                    # (K,C)
        eps_squeeze = np.array([closure(cand["squeeze_contact_pos_m"][i][held[i]],
                                        cand["squeeze_contact_normal"][i][held[i]])
                                for i in range(len(held))])
        eps = stability_epsilon(str(st.contacts), eps_planned, eps_squeeze, enveloping_grasps(cand))
    else:
        held, eps_squeeze, eps = np.zeros((len(eps_tips), 0), bool), np.full(len(eps_tips), np.nan), eps_planned
    root_z = cand["t_m"][:, 2]
    table_clearance = np.minimum(cand["tip_pos_m"][:, :, 2].min(axis=1)
                                 - float(co.fingertip_radius_m), root_z)
    clearance = np.minimum(table_clearance, -np.asarray(cand["penetration_m"], float))
    values = {"epsilon": eps, "epsilon_fingertips": eps_tips, "epsilon_planned": eps_planned,
              "epsilon_squeeze": eps_squeeze,
              "squeeze_contacts": held.sum(axis=1),
              "approach_z": approach[:, 2], "root_z_m": root_z,
              "clearance_m": clearance, "p_functional": p_functional}
    reach = (logistic((float(re.max_approach_up) - approach[:, 2]) / float(re.approach_scale))
             * logistic((root_z - float(re.min_root_height_m)) / float(re.root_height_scale_m)))
    sigma = {"stability": logistic((eps - float(st.offset)) / float(st.scale)),
             "reachability": reach,
             "collision": logistic((clearance - float(co.offset_m)) / float(co.scale_m)),
             "functional": p_functional}
    return {"values": values, "sigma": sigma,
            "levels": [list(level) for level in UTILITY_LEVELS]}


STABILITY_CONTACTS = ("executed", "planned", "squeeze")
#: U's prioritised levels (GRaCE): level 1 first, each criterion a key of utility_criteria's sigmas.
UTILITY_LEVELS = (("stability", "reachability", "collision"), ("functional",))


def planned_fingers(cand: dict) -> np.ndarray:
    """(K,5) bool: the fingers holding a planned contact (candidates.npz contact_finger), the ones
    the grip stage presses (grip.Grasp.from_plan); every finger without the plan arrays (the grip
    then holds the pick's fingertips within tolerance)."""
    k = len(cand["tip_pos_m"])
    if "planned_finger" not in cand:
        return np.ones((k, len(FINGERS)), bool)
    finger = np.asarray(cand["planned_finger"])
    return np.stack([(finger == f).any(axis=1) for f in range(len(FINGERS))], axis=1)


def enveloping_grasps(cand: dict) -> np.ndarray:
    """(K,) bool: the grasps the grip stage closes with the joint servos: enveloping ones
    (``candidates.enveloping_rows`` of wrap_target_rad) with planned contacts (grip.planned_slots;
    without them the grip holds any pick with pad impedance at its fingertips)."""
    if "wrap_target_rad" not in cand or "planned_finger" not in cand:
        return np.zeros(len(cand["passed"]), bool)
    return enveloping_rows(cand["wrap_target_rad"]) & (np.asarray(cand["planned_finger"]) >= 0).any(axis=1)


def stability_epsilon(contacts: str, eps_planned: np.ndarray, eps_squeeze: np.ndarray,
                      enveloping: np.ndarray) -> np.ndarray:
    """(K,) the epsilon U's stability scores (``utility.stability.contacts``, see
    :func:`utility_criteria`): planned, squeeze, or executed (squeeze where enveloping)."""
    if contacts == "planned":
        return eps_planned
    if contacts == "squeeze":
        return eps_squeeze
    if contacts == "executed":
        return np.where(enveloping, eps_squeeze, eps_planned)
    raise ValueError(f"stability contacts {contacts!r}: expected one of {', '.join(STABILITY_CONTACTS)}")


def check(cfg) -> None:
    """The stage's config view (select, task, hand, the grip planner's keys) -> UserError for a
    setting no selection could be made with, before the stage reads or writes anything."""
    sel = cfg.select
    check_lambda(cfg.task.get("lambda"))
    GeometricTaskAffordance(sel.functional).check_action(str(cfg.task.action))
    check_stability_contacts(sel.utility.stability.contacts)
    check_integer("select.contacts.min_count", sel.contacts.min_count, 1)   # no contact, no F* to score
    check_integer("select.top_m", sel.top_m, 1)                             # ours is picked from the top M
    check_fraction("select.functional.tau", sel.functional.tau)
    check_fraction("select.delicate_lambda", sel.delicate_lambda)
    check_non_negative("select.alpha_per_n", sel.alpha_per_n)
    for key in ("tolerance_m", "squeeze_tolerance_m"):
        check_positive(f"select.contacts.{key}", sel.contacts[key], "m")
    check_bool("select.contacts.include_squeeze", sel.contacts.include_squeeze)
    check_utility_config(sel.utility)
    for group, keys in (("opening", ("min_depth_m", "top_band_m", "scale_m")),
                        ("free_band", ("width_m", "scale_m"))):
        for key in keys:
            check_positive(f"select.functional.{group}.{key}", sel.functional[group][key], "m")
    check_non_negative("select.functional.opening.edge_m", sel.functional.opening.edge_m)
    if check_bool("select.approach_check", sel.approach_check):
        from .grip import check_planner_config

        check_planner_config(cfg.grip)


def check_utility_config(cfg) -> None:
    """``select.utility``: each logistic's width positive, its offset a finite number, the friction
    cone a real one, the approach axis a non-zero 3-vector (:func:`approach_axis_local`)."""
    st, re, co = cfg.stability, cfg.reachability, cfg.collision
    check_non_negative("select.utility.stability.friction", st.friction)
    check_integer("select.utility.stability.cone_edges", st.cone_edges, 3)  # fewer span no cone
    approach_axis_local(re)
    for key, value, unit in (("stability.scale", st.scale, ""),
                             ("reachability.approach_scale", re.approach_scale, ""),
                             ("reachability.root_height_scale_m", re.root_height_scale_m, "m"),
                             ("collision.scale_m", co.scale_m, "m")):
        check_positive(f"select.utility.{key}", value, unit)
    check_ranges(cfg, "select.utility", non_negative=("collision.fingertip_radius_m",),
                 finite=("stability.offset", "reachability.max_approach_up",
                         "reachability.min_root_height_m", "collision.offset_m"))


def approach_axis_local(reachability_cfg) -> np.ndarray:
    """(3,) unit ``reachability.approach_axis`` (hand root frame), or a UserError naming it."""
    value = reachability_cfg.approach_axis
    axis = np.full(0, np.nan)
    if not isinstance(value, str):    # list("001") would pass as [0, 0, 1]
        try:
            axis = np.asarray(list(value), float)
        except (TypeError, ValueError):
            pass
    norm = float(np.linalg.norm(axis)) if axis.shape == (3,) and np.isfinite(axis).all() else 0.0
    if not norm > 0:
        raise UserError(f"select.utility.reachability.approach_axis={value}: expected a non-zero "
                        "3-vector [x, y, z] in the hand root frame")
    return axis / norm


def check_stability_contacts(contacts) -> str:
    """``select.utility.stability.contacts``, checked before the stage reads or writes anything."""
    return check_choice("select.utility.stability.contacts", contacts, STABILITY_CONTACTS)


def grace_utility(criteria: dict) -> np.ndarray:
    """U = 1 + sum_{i=1..N} 2^(N-i) prod_{c in level i} sigma(c), (K,): a higher level dominates."""
    levels = criteria["levels"]
    n = len(levels)
    return 1.0 + sum(2.0 ** (n - i) * np.prod([criteria["sigma"][c] for c in level], axis=0)
                     for i, level in enumerate(levels, start=1))


# -- 5.-6. filters and the two picks ---------------------------------------------------------
def interaction_mode_keep(force_n: np.ndarray, in_contact: np.ndarray, lam: float, f_max_n: float,
                          delicate_lambda: float) -> np.ndarray:
    """(K,) bool: False where lambda <= delicate_lambda and some contact has F_k < lambda F_max."""
    if lam > delicate_lambda:
        return np.ones(len(force_n), bool)
    return ~np.any(in_contact & (force_n < lam * f_max_n), axis=1)


def decide(passed, has_contacts, p_functional, tau, delicate_ok, utility, s_f, top_m,
           blocked=None) -> dict:
    """The filters in order, the baseline's and ours' picks (indices or None), and each candidate's
    first failed filter ("stage": validated | contacts | functional | interaction_mode | approach |
    top_m | ok). ``blocked`` (i -> reason str, or None when i can be approached; None = no check)
    is asked, in order of U, only of the grasps that would be the baseline or enter the pool; its
    reasons are in "approach" (a blocked grasp outside the interaction mode, asked as a baseline,
    keeps "interaction_mode" as its stage). rank_u ranks every functional grasp by U, blocked ones
    included. Ties go to the lower index (stable sorts), so the choice is deterministic."""
    k = len(utility)
    functional_ok = p_functional >= tau
    stage = np.full(k, "ok", dtype=object)
    # assigned last filter first, so the first filter a candidate fails names it
    for name, ok in (("interaction_mode", delicate_ok), ("functional", functional_ok),
                     ("contacts", has_contacts), ("validated", passed)):
        stage[~ok] = name
    g_star = np.flatnonzero(passed & has_contacts & functional_ok)
    by_u = g_star[np.argsort(-utility[g_star], kind="stable")]
    baseline, pool, approach = None, [], {}
    for i in by_u:
        wanted = baseline is None or (delicate_ok[i] and len(pool) < top_m)
        if not wanted:
            continue
        reason = blocked(int(i)) if blocked is not None else None
        if reason:
            approach[int(i)] = reason
            if delicate_ok[i]:        # otherwise the interaction mode stays its first failed filter
                stage[i] = "approach"
            continue
        if baseline is None:
            baseline = int(i)
        if delicate_ok[i] and len(pool) < top_m:
            pool.append(int(i))
    for i in by_u:
        if delicate_ok[i] and i not in pool and int(i) not in approach:
            stage[i] = "top_m"
    # a NaN S_F (no contact to score) ranks last rather than wherever max meets it
    ours = int(max(pool, key=lambda i: (np.nan_to_num(s_f[i], nan=-np.inf), -i))) if pool else None
    rank_u = np.full(k, -1)
    rank_u[by_u] = np.arange(1, len(by_u) + 1)
    return {"stage": stage, "rank_u": rank_u, "pool": pool, "baseline": baseline, "ours": ours,
            "approach": approach,
            "counts": {"candidates": k, "validated": int(passed.sum()),
                       "with_contacts": int((passed & has_contacts).sum()),
                       "functional": len(g_star),
                       "interaction_mode": int(delicate_ok[g_star].sum()),
                       "approach_blocked": len(approach),
                       "pool": len(pool),
                       "pool_last_rank": int(rank_u[pool].max()) if pool else 0}}


def approach_check(ctx: Context, surface: Surface, pick_of):
    """i -> why candidate i cannot be approached (``grip.approach_blocked``, or the grip stage's
    own refusal of the pick), None when it can: the grip stage's scene and planner
    (``grip.plan_pick``) on the pick as selection.json would record it (pick_of(i))."""
    from . import grip

    physics = json.loads(ctx.input("asset", "physics.json").read_text())
    forcemap = grip.ForceMap.from_arrays(surface.points_m, surface.faces, surface.force_n, mesh=surface.mesh)
    collision_xml, npz = ctx.input("asset", "collision.xml"), ctx.input("candidates", "candidates.npz")
    limit_m = float(ctx.cfg.grip.approach.max_penetration_m)

    def blocked(i: int) -> str | None:
        try:
            *_, approach = grip.plan_pick(collision_xml, physics, ctx.cfg.hand, ctx.cfg.grip, forcemap,
                                          npz, pick_of(i))
        except UserError as err:      # a pick the grip stage would refuse, e.g. no grip finger
            return f"grip cannot run it: {err}"
        return grip.approach_blocked(approach, limit_m)
    return blocked


def discard_reason(i: int, table: dict, n_contacts, p_func, cues, weakest, force_n, lam, f_max_n,
                   cfg) -> str:
    """Why candidate i cannot be ours (empty when it is in the re-ranking pool)."""
    stage = table["stage"][i]
    if stage == "validated":
        return "not validated (candidates: passed=false)"
    if stage == "contacts":
        return (f"{int(n_contacts[i])} contacts (fingers holding a planned contact, or tip sites within "
                f"contacts.tolerance_m={float(cfg.contacts.tolerance_m):g} m of the surface; "
                f"< contacts.min_count={int(cfg.contacts.min_count)})")
    if stage == "functional":
        detail = ", ".join(f"{c}={v:.3g}" for c, v in cues[i].items())
        return (f"functional: P(c_F)={p_func[i]:.3g} < tau_F={float(cfg.functional.tau):g} "
                f"({detail})")
    if stage == "interaction_mode":
        k = int(weakest[i])
        reason = (f"interaction mode: F_{contact_name(k)}={force_n[i, k]:.3g} N < "
                  f"lambda*F_max={lam * f_max_n:.3g} N (lambda={lam:g})")
        # asked as the baseline, which the interaction mode does not filter, and blocked
        return reason + (f"; as the baseline: {table['approach'][i]}" if i in table["approach"] else "")
    if stage == "approach":
        return table["approach"][i]
    if stage == "top_m":
        return f"not in the top M={int(cfg.top_m)} by U"
    return ""


# -- outputs ---------------------------------------------------------------------------------


def ranking_rows(cand, contacts, force_n, f_min_n, f_var_n2, s_f, finger_zones, zone, weakest, cues,
                 p_func, criteria, utility, table, lam, f_max_n, cfg, scored: ScoredContacts) -> list[dict]:
    """One dict per candidate: every score, the filters' verdicts, the discard reason."""
    rows = []
    n_f = len(FINGERS)
    weakest_squeeze = weakest_contact(scored.force_n[:, n_f:], scored.in_contact[:, n_f:])
    for i in range(len(utility)):
        touch = contacts.in_contact[i]
        w = n_f + int(weakest_squeeze[i]) if weakest_squeeze[i] >= 0 else None
        row = {"index": i, "passed": bool(cand["passed"][i]), "n_contacts": int(touch.sum()),
               "zone": zone[i], "weakest": contact_name(int(weakest[i])),
               "f_min_n": f_min_n[i], "f_var_n2": f_var_n2[i], "S_F": s_f[i],
               "F_squeeze_min_n": None if w is None else scored.force_n[i, w],
               "zone_squeeze_min": None if w is None else scored.zones[i][w]}
        for k, finger in enumerate(FINGERS):
            row[f"F_{finger}_n"] = force_n[i, k] if touch[k] else None
        for k, finger in enumerate(FINGERS):
            row[f"zone_{finger}"] = finger_zones[i][k]
        for k, finger in enumerate(FINGERS):
            row[f"dist_{finger}_m"] = contacts.distance_m[i, k]
        row.update({name: v[i] for name, v in criteria["values"].items()})
        row.update({f"sigma_{name}": v[i] for name, v in criteria["sigma"].items()})
        row["functional_cues"] = ";".join(f"{c}={v:.4g}" for c, v in cues[i].items())
        row.update({"U": utility[i], "rank_U": int(table["rank_u"][i]),
                    "in_pool": i in table["pool"], "baseline": i == table["baseline"],
                    "ours": i == table["ours"],
                    "discard_reason": discard_reason(i, table, contacts.in_contact.sum(axis=1),
                                                     p_func, cues, weakest, scored.force_n, lam,
                                                     f_max_n, cfg)})
        rows.append(row)
    return rows


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return "" if np.isnan(value) else FLOAT_FORMAT.format(float(value))
    return str(value)


def write_rankings(path, rows: list[dict]) -> None:
    """rankings.csv: one row per candidate (blank = not applicable)."""
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["index"],
                                lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(v) for k, v in row.items()})


def pick_record(i: int, cand, contacts, force_n, f_min_n, s_f, utility, finger_zones, zone,
                weakest, scored_point_m) -> dict:
    """A pick of selection.json: the full grasp, its per-finger contacts and where its weakest
    contact is (scored_point_m (K, 5 + C, 3) m: :class:`ScoredContacts` ``point_m``)."""
    touch = contacts.in_contact[i]
    tips = np.where(touch, force_n[i], np.nan)
    return {"index": i, "zone": zone[i], "f_min_n": json_number(f_min_n[i]),
            "f_min_fingertips_n": json_number(np.nanmin(tips)) if np.isfinite(tips).any() else None,
            "weakest_contact": contact_name(int(weakest[i])),
            "weakest_point_m": scored_point_m[i, weakest[i]].tolist() if weakest[i] >= 0 else None,
            "S_F": json_number(s_f[i]), "U": json_number(utility[i]),
            "fingers": list(FINGERS),
            "contact_force_n": [json_number(f) if t else None for f, t in zip(force_n[i], touch)],
            "contact_zones": finger_zones[i],
            "contact_point_m": [p.tolist() if t else None
                                for p, t in zip(contacts.point_m[i], touch)],
            "t_m": cand["t_m"][i].astype(float).tolist(),
            "r6d": cand["r6d"][i].astype(float).tolist(),
            "theta_rad": cand["theta_rad"][i].astype(float).tolist(),
            "tip_pos_m": cand["tip_pos_m"][i].astype(float).tolist()}


def best_rank_by_zone(rank_u: np.ndarray, grasp_zones: list, blocked=()) -> dict[str, int]:
    """{zone: the best (lowest) rank by U of an eligible grasp whose weakest contact is there}:
    how far from the top M the strong zones' grasps are. rank_u (K,) int, -1 = not ranked;
    blocked: indices the approach check discarded (not eligible)."""
    best: dict[str, int] = {}
    for i, (rank, zone) in enumerate(zip(rank_u, grasp_zones)):
        if rank > 0 and zone is not None and i not in blocked:
            best[zone] = min(int(rank), best.get(zone, int(rank)))
    return dict(sorted(best.items()))


def selection_record(picks: dict, table: dict, zone: list, f_max_n: float, lam: float, action: str,
                     top_m: int, delicate_lambda, fingertip_zone: list | None = None) -> dict:
    """selection.json: both picks, the task, the counts, how far each zone's best grasp ranks
    (zone: (K,) :func:`grasp_zones`) and, by the zone of the weakest fingertip contact alone
    (fingertip_zone (K,), default zone), how far it would rank; ok=false and an error if a pick
    is missing."""
    counts = table["counts"]
    blocked = (f"; the approach check discarded {counts['approach_blocked']} of them (rankings.csv)"
               if counts.get("approach_blocked") else "")
    error = None
    if picks["baseline"] is None:
        error = (f"no candidate passes validation, contacts, the functional filter and the approach "
                 f"check ({counts['validated']} validated of {counts['candidates']}, "
                 f"{counts['with_contacts']} with contacts, {counts['functional']} functional{blocked})")
    elif picks["ours"] is None and counts["interaction_mode"] == 0:
        error = (f"no candidate survives the interaction-mode filter: lambda={lam:g} <= "
                 f"select.delicate_lambda={float(delicate_lambda):g} and every functional "
                 f"candidate has a contact below lambda*F_max={lam * f_max_n:.3g} N")
    elif picks["ours"] is None:
        error = (f"no candidate for ours: the approach check discarded every one of the "
                 f"{counts['interaction_mode']} that pass the interaction-mode filter (rankings.csv)")
    return {"ok": error is None, "error": error, "baseline": picks["baseline"],
            "ours": picks["ours"], "f_max_n": f_max_n, "lambda": lam, "action": action,
            "top_m": top_m, "pool": [int(i) for i in table["pool"]], "counts": counts,
            "best_rank_by_zone": best_rank_by_zone(table["rank_u"], zone, table.get("approach", {})),
            "best_rank_by_fingertip_zone": best_rank_by_zone(table["rank_u"], fingertip_zone or zone,
                                                             table.get("approach", {}))}


def result_record(selection: dict) -> dict:
    """result.select for run.json (DESIGN §3)."""
    def brief(pick):
        return None if pick is None else {
            k: pick[k] for k in ("index", "zone", "f_min_n", "f_min_fingertips_n", "weakest_contact",
                                 "S_F", "U", "contact_zones")}

    base, ours = selection["baseline"], selection["ours"]
    ratio = (ours["f_min_n"] / base["f_min_n"]
             if base and ours and base["f_min_n"] else None)
    return {"ok": selection["ok"], "error": selection["error"], "baseline": brief(base),
            "ours": brief(ours), "ratio": ratio, "f_max_n": selection["f_max_n"],
            "lambda": selection["lambda"], "action": selection["action"],
            "counts": selection["counts"], "best_rank_by_zone": selection["best_rank_by_zone"],
            "best_rank_by_fingertip_zone": selection["best_rank_by_fingertip_zone"]}
