"""The physics asset: GLB -> USD with UsdPhysics, a table scene, and the MuJoCo collision model
(paper §III-B.3, DESIGN §5).

Reads   perceive: object.glb (metres, object frame: symmetry axis on +z, base at z=0), object.json
Writes  object.usda   defaultPrim /Object (Xform: RigidBodyAPI, MassAPI with mass = density x
                      solid volume), /Object/Geom (Mesh in object.glb's vertex order:
                      CollisionAPI, MeshCollisionAPI approximation "sdf",
                      PhysxSDFMeshCollisionAPI + sdfResolution), a UsdPhysics material bound
                      with purpose "physics"
        scene.usda    a table plane (collider), the asset referenced (./object.usda) resting on it
        collision.xml MJCF <mujoco model="object">: body "object" with freejoint "object_free",
                      explicit <inertial>, collision geoms: rings of boxes for revolved objects
                      (wall grown inward to asset.collision_thickness_m, solid parts as
                      cylinders, a rolled rim bead as a ring of capsules: the torus), CoACD
                      hulls otherwise
        physics.json  mass_kg, density_kg_m3, friction_*, restitution, com_m, inertia_kg_m2,
                      collision {kind, thickness_m, n_geoms, ...}, rim_bead {centre_r_m,
                      centre_z_m, radius_m} or null (the candidates stage aims rim claws at it)
Config  material.* (name, density, friction, restitution) · asset.* (conf/asset/default.yaml)

MuJoCo collides a mesh geom as its convex hull, so a cup's own mesh would be a solid frustum: the
collision model is never the plain mesh. Every file is deterministic text (no timestamps).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .artifact_io import load_object_glb, usd_mesh_points_m
from .errors import (UserError, check_choice, check_fraction, check_integer, check_non_negative, check_positive,
                     check_ranges, setting)
from .workflow import Stage

STAGE = Stage(name="asset", reads=("perceive",), config=("material", "asset"), code_version=4,
              writes=("object.usda", "scene.usda", "collision.xml", "physics.json"))

OBJECT_PRIM = "/Object"
GEOM_PRIM = "/Object/Geom"
GRAVITY_M_S2 = 9.81            # standard gravity, the physics scene's (and the grip stage's)
MATERIAL_PRIM = "/Object/Looks/PhysicsMaterial"
SDF_SCHEMA = "PhysxSDFMeshCollisionAPI"
SDF_RESOLUTION_ATTR = "physxSDFMeshCollision:sdfResolution"


def run(ctx) -> dict:
    check(ctx.cfg)
    material, cfg = ctx.cfg.material, ctx.cfg.asset
    mesh = load_object_glb(ctx.input("perceive", "object.glb"))
    info = json.loads(ctx.input("perceive", "object.json").read_text())

    mass_kg = object_mass(info, material.density_kg_m3)
    com_m, inertia_kg_m2 = inertia_tensor(mesh, mass_kg)
    collision = collision_model(mesh, info, cfg)

    (ctx.out / "collision.xml").write_text(
        collision_mjcf(collision, mass_kg, com_m, inertia_kg_m2, material, cfg))
    physics = physics_record(mass_kg, com_m, inertia_kg_m2, material, collision, cfg, info)
    (ctx.out / "physics.json").write_text(json.dumps(physics, indent=2, sort_keys=True) + "\n")

    (ctx.out / "object.usda").write_text(
        object_usda(mesh, mass_kg, com_m, inertia_kg_m2, material, cfg))
    write_scene_usda(ctx.out / "scene.usda", mesh, cfg, "./object.usda")
    check_placement(ctx.out / "scene.usda", cfg)
    errors = [message for name in ("object.usda", "scene.usda")
              for message in usd_validation_errors(ctx.out / name)]
    for message in errors:
        ctx.log.warning("UsdValidation: %s", message)
    return {"mass_kg": mass_kg, "collision_geoms": len(collision.geoms),
            "collision_kind": collision.kind, "usd_validation_errors": len(errors)}


# ------------------------------------------------------------------------------------------------
# Inputs and mass properties
# ------------------------------------------------------------------------------------------------

def object_mass(info: dict, density_kg_m3: float) -> float:
    """Mass = material density x the solid's volume from object.json (never a constant per object).

    Returns
    -------
    float  kilograms
    """
    volume_m3 = float(info.get("volume_m3") or 0.0)
    if not volume_m3 > 0.0:
        raise UserError(f"object.json volume_m3={info.get('volume_m3')}: expected a positive "
                        "solid volume")
    return float(density_kg_m3) * volume_m3


def inertia_tensor(mesh, mass_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia about it, of the solid mesh scaled to ``mass_kg``.

    A mesh that encloses no volume (an open scan) is treated as a thin shell of uniform areal
    density, integrated exactly per triangle.

    Returns
    -------
    com_m : (3,) float64, metres, object frame
    inertia_kg_m2 : (3, 3) float64, kg m^2, about com_m, object-frame axes
    """
    if mesh.is_volume:
        props = mesh.mass_properties  # density 1: mass == volume
        return (np.asarray(props["center_mass"], float),
                np.asarray(props["inertia"], float) * (mass_kg / props["mass"]))
    triangles = mesh.triangles                                        # (F, 3, 3)
    areas = mesh.area_faces                                           # (F,)
    centroids = triangles.mean(axis=1)
    com = (areas[:, None] * centroids).sum(0) / areas.sum()
    local = triangles - com
    # int_T x x^T dA = A/12 (sum_i v_i v_i^T + (sum_i v_i)(sum_i v_i)^T)
    s = local.sum(axis=1)
    second = (np.einsum("fij,fik->fjk", local, local) + np.einsum("fj,fk->fjk", s, s)) / 12.0
    cov = (areas[:, None, None] * second).sum(0) * (mass_kg / areas.sum())
    return com, np.trace(cov) * np.eye(3) - cov


# ------------------------------------------------------------------------------------------------
# MuJoCo collision model
# ------------------------------------------------------------------------------------------------

@dataclass
class Geom:
    """One MuJoCo collision geom in the object frame (metres)."""

    type: str                          # box | cylinder | capsule | mesh
    size: tuple[float, ...] = ()       # MuJoCo half-sizes (box: 3, cylinder/capsule: radius, half-height)
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # w x y z
    vertices: np.ndarray | None = None  # mesh only: (n, 3) float64
    faces: np.ndarray | None = None     # mesh only: (m, 3) int


@dataclass
class CollisionModel:
    kind: str                          # rings | coacd
    thickness_m: float | None          # the least wall thickness of the rings (None for coacd)
    geoms: list[Geom] = field(default_factory=list)
    bead: "Bead | None" = None         # the rolled rim the rings end in, if any (rim_bead)


def collision_model(mesh, info: dict, cfg) -> CollisionModel:
    """Rings of boxes for a revolved object, a CoACD convex decomposition otherwise."""
    kind = check_choice("asset.collision_kind", cfg.collision_kind, COLLISION_KINDS)
    z = profile_heights(mesh, cfg.profile_step_m)
    profiles = [material_intervals(meridian_segments(mesh, angle), z)
                for angle in meridian_angles(cfg.axisymmetry_meridians)]
    if kind == "auto":
        revolved = bool(info.get("axisymmetric")) or is_axisymmetric(profiles, cfg)
        kind = "rings" if revolved else "coacd"
    if kind == "rings":
        profile = mean_profile(profiles)
        bead = rim_bead(z, profile, cfg.bead) if cfg.bead.enabled else None
        geoms = []
        if bead is not None:
            step = float(z[1] - z[0]) if len(z) > 1 else float(cfg.profile_step_m)
            profile = without_bead(z, profile, bead, max(float(cfg.bead.fit_tolerance_m), step))
            geoms = bead_ring(bead, int(cfg.bead.segments))
        return CollisionModel("rings", float(cfg.collision_thickness_m),
                              ring_geoms(z, profile, cfg) + geoms, bead)
    return CollisionModel("coacd", None, coacd_geoms(mesh, cfg.coacd))


def meridian_angles(count: int) -> np.ndarray:
    """(M,) float64 radians: meridian half-planes evenly around the z axis."""
    return np.arange(int(count)) * (2.0 * np.pi / int(count))


def profile_heights(mesh, step_m: float) -> np.ndarray:
    """(L,) float64 metres: sampling heights, half a step inside the mesh's z range."""
    z_min, z_max = mesh.bounds[:, 2]
    count = max(int(math.floor((z_max - z_min) / step_m)), 1)
    return z_min + (np.arange(count) + 0.5) * ((z_max - z_min) / count)


def check(cfg) -> None:
    """The stage's config view (material, asset) -> UserError for a value no asset could hold."""
    check_material(cfg.material)
    check_config(cfg.asset)


def check_material(material) -> None:
    """A material no rigid body could have (a mass, friction or restitution out of range) ->
    UserError naming the key."""
    check_positive("material.density_kg_m3", material.density_kg_m3, "kg/m^3")
    for key in ("friction_static", "friction_dynamic"):
        check_non_negative(f"material.{key}", material[key])
    check_fraction("material.restitution", material.restitution)


def check_config(cfg) -> None:
    """Settings no collision model or USD asset could be built with -> UserError naming the key."""
    check_choice("asset.collision_kind", cfg.collision_kind, COLLISION_KINDS)
    for key, least in (("ring_segments", 3), ("axisymmetry_meridians", 1), ("bead.segments", 3),
                       ("sdf_resolution", 1), ("coacd.preprocess_resolution", 1), ("coacd.resolution", 1),
                       ("coacd.mcts_iterations", 1), ("coacd.mcts_nodes", 1), ("coacd.mcts_max_depth", 1),
                       ("coacd.max_ch_vertex", 4)):
        check_integer(f"asset.{key}", setting(cfg, key), least)
    check_ranges(cfg, "asset",
                 positive=("profile_step_m", "band_length_m", "collision_thickness_m", "core_radius_step_m",
                           "table_size_m", "bead.max_radius_m", "bead.fit_tolerance_m", "coacd.threshold",
                           "axisymmetry_tolerance_m"),
                 non_negative=("placement_clearance_m", "placement_tolerance_m", "bead.min_arc_deg"),
                 fractions=("axisymmetry_min_agreement",))
    friction = list(cfg.geom_friction)
    if len(friction) != 2:
        raise UserError(f"asset.geom_friction={friction}: expected [torsional, rolling] (m)")
    for value in friction:
        check_non_negative("asset.geom_friction", value)


#: ``asset.collision_kind`` choices: auto = rings for a revolved object, coacd otherwise.
COLLISION_KINDS = ("auto", "rings", "coacd")


def meridian_segments(mesh, angle_rad: float) -> np.ndarray:
    """The mesh cut by the plane through the z axis at ``angle_rad``.

    Returns
    -------
    (S, 2, 2) float64 metres: segments in (r, z), r signed (> 0 on the ``angle_rad`` side)
    """
    import trimesh

    radial = np.array([math.cos(angle_rad), math.sin(angle_rad), 0.0])
    normal = np.array([-radial[1], radial[0], 0.0])
    segments = trimesh.intersections.mesh_plane(mesh, normal, np.zeros(3))  # (S, 2, 3)
    return np.stack([segments @ radial, segments[..., 2]], axis=-1)


def material_intervals(segments: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
    """Radial extents of material at each height on one meridian (even-odd rule from outside in).

    Parameters
    ----------
    segments : (S, 2, 2) float64, (r, z) metres, from ``meridian_segments``
    z : (L,) float64, metres

    Returns
    -------
    list of L arrays (k, 2) float64 metres: (r_inner, r_outer) per interval, outermost first;
    r_inner = 0 marks a solid core (stem, foot, base) crossing the axis.
    """
    (r0, z0), (r1, z1) = segments[:, 0].T, segments[:, 1].T
    lo, hi = np.minimum(z0, z1), np.maximum(z0, z1)
    crosses = (z[:, None] >= lo) & (z[:, None] < hi)                 # (L, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = r0 + (z[:, None] - z0) * (r1 - r0) / (z1 - z0)           # (L, S)
    out = []
    for row, mask in zip(r, crosses):
        radii = np.sort(row[mask & (row > 0.0)])[::-1]
        if len(radii) % 2:
            radii = np.append(radii, 0.0)
        out.append(radii.reshape(-1, 2)[:, ::-1].copy())
    return out


def is_axisymmetric(profiles: list[list[np.ndarray]], cfg) -> bool:
    """True when all meridians show the same walls (count and radii) at nearly every height."""
    agree = 0
    heights = len(profiles[0])
    for level in range(heights):
        rows = [p[level] for p in profiles]
        if all(r.shape == rows[0].shape for r in rows) and len(rows[0]):
            stacked = np.stack(rows)
            agree += float(np.ptp(stacked, axis=0).max()) <= cfg.axisymmetry_tolerance_m
    return agree >= cfg.axisymmetry_min_agreement * heights


def mean_profile(profiles: list[list[np.ndarray]]) -> list[np.ndarray]:
    """Per height, the intervals averaged over the meridians showing the most common wall count."""
    out = []
    for rows in zip(*profiles):
        counts = [len(r) for r in rows]
        mode = max(sorted(set(counts)), key=counts.count)
        out.append(np.mean([r for r in rows if len(r) == mode], axis=0) if mode else rows[0])
    return out


def ring_geoms(z: np.ndarray, profile: list[np.ndarray], cfg) -> list[Geom]:
    """Collision geoms of a revolved object from its radial profile.

    Heights with the same topology (solid core or not, number of walls) form runs; in a run each
    wall becomes rings of tilted boxes (one ring per ``band_length_m`` of slant), the core a stack
    of cylinders.

    Parameters
    ----------
    z : (L,) float64 metres, evenly spaced
    profile : L arrays (k, 2) of (r_inner, r_outer) metres, outermost first
    """
    step = float(z[1] - z[0]) if len(z) > 1 else float(cfg.profile_step_m)
    geoms: list[Geom] = []
    for start, stop in topology_runs(profile):
        levels = np.arange(start, stop)
        has_core = profile[start][-1, 0] == 0.0
        walls = len(profile[start]) - int(has_core)
        for wall in range(walls):
            r_in = np.array([profile[i][wall, 0] for i in levels])
            r_out = np.array([profile[i][wall, 1] for i in levels])
            for chunk in slant_chunks(z[levels], r_out, cfg.band_length_m):
                geoms += wall_ring(z[levels][chunk], r_in[chunk], r_out[chunk], step, cfg)
        if has_core:
            r_core = np.array([profile[i][-1, 1] for i in levels])
            # a plate thinner than the collision thickness grows upward (into the vessel), so its
            # underside stays true; thicker solids (foot, stem) keep their own surfaces
            top_m = max(z[levels][-1] + step / 2,
                        z[levels][0] - step / 2 + float(cfg.collision_thickness_m))
            chunks = radius_chunks(r_core, cfg.core_radius_step_m)
            for k, chunk in enumerate(chunks):
                geoms.append(core_cylinder(z[levels][chunk], r_core[chunk], step,
                                           top_m if k == len(chunks) - 1 else None))
    return geoms


#: Fewest heights a rim bead's circle is fitted to (three fit any circle exactly).
BEAD_MIN_POINTS = 6


@dataclass(frozen=True)
class Bead:
    """A rolled rim: a torus round the axis, its cross-section a circle in the (r, z) meridian."""

    centre_r_m: float
    centre_z_m: float
    radius_m: float


def rim_bead(z: np.ndarray, profile: list[np.ndarray], cfg) -> Bead | None:
    """The rolled rim at the top of a revolved profile, or None when the top is not one.

    A rim bead is the tube a cup's lip is rolled into: in the meridian its outer edge is a circle
    arc. Boxes would facet it (a 3 mm bead became two tilted boxes whose normals pointed 16 deg up
    and 56 deg down), so the bead collides as a ring of capsules, whose surface is the torus itself.
    The circle is fitted (least squares) to the outer radius of the top heights, taking heights
    downward while the fit stays within ``fit_tolerance_m``; it is a bead when its radius is at
    most ``max_radius_m`` and the fitted heights span at least ``min_arc_deg`` of it.

    Parameters
    ----------
    z : (L,) float64 metres
    profile : L arrays (k, 2) of (r_inner, r_outer) metres, outermost first
    cfg : ``asset.bead``
    """
    if int(cfg.segments) < 3:
        raise UserError(f"asset.bead.segments={cfg.segments}: expected at least 3 capsules round the axis")
    filled = [i for i, rows in enumerate(profile) if len(rows) and rows[0, 0] > 0.0]
    if len(filled) < BEAD_MIN_POINTS or filled[-1] != max(i for i, rows in enumerate(profile) if len(rows)):
        return None
    best = None
    for count in range(3, len(filled) + 1):
        rows = filled[-count:]
        if rows[0] != filled[-1] - count + 1:      # a gap in the heights: not one arc
            break
        points = np.array([(profile[i][0, 1], z[i]) for i in rows])
        centre, radius, residual = fit_circle(points)
        if residual > float(cfg.fit_tolerance_m) or radius > float(cfg.max_radius_m):
            if count > BEAD_MIN_POINTS:            # a short fit may pass or fail by chance
                break
            continue
        if count >= BEAD_MIN_POINTS:               # three points fit any circle exactly
            best = (centre, radius, points)
    if best is None:
        return None
    centre, radius, points = best
    # an outward bulge (a groove or fillet curves the other way: its centre lies outside the
    # material), its arc measured about the points' mean direction (no wrap at +-pi)
    if (points[:, 0] < centre[0] - float(cfg.fit_tolerance_m)).any() or points[-1, 1] < centre[1]:
        return None
    angles = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    mean = np.angle(np.exp(1j * angles).mean())
    arc = np.ptp(np.angle(np.exp(1j * (angles - mean))))
    if np.degrees(arc) < float(cfg.min_arc_deg):
        return None
    return Bead(float(centre[0]), float(centre[1]), float(radius))


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares circle (Kasa) through (n, 2) points: centre (2,), radius, RMS residual (m)."""
    a = np.column_stack([2 * points, np.ones(len(points))])
    b = (points ** 2).sum(axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = np.array([cx, cy])
    radius = math.sqrt(max(c + cx * cx + cy * cy, 0.0))
    residual = float(np.sqrt(np.mean((np.linalg.norm(points - centre, axis=1) - radius) ** 2)))
    return centre, radius, residual


def without_bead(z: np.ndarray, profile: list[np.ndarray], bead: Bead, tolerance_m: float
                 ) -> list[np.ndarray]:
    """The profile with the bead's material taken out, so that the box rings stop at the bead.

    At each height the bead's circle crosses, every interval within the circle's radial span is
    dropped (a curl's inner skin too), one that runs on inside the circle's inner edge (the wall
    below a solid bead) is cut back to that edge, and what the cut leaves thinner than
    ``tolerance_m`` is dropped too (a sliver would become a ring of 2 mm boxes).

    Parameters
    ----------
    z : (L,) float64 metres
    profile : L arrays (k, 2) of (r_inner, r_outer) metres, outermost first
    tolerance_m : metres, at least the profile's height step: how far an interval may reach past
        the circle's edges and still be the bead's
    """
    out = []
    for zi, rows in zip(z, profile):
        dz = zi - bead.centre_z_m
        if not len(rows) or abs(dz) >= bead.radius_m:
            out.append(rows)
            continue
        half = math.sqrt(bead.radius_m ** 2 - dz ** 2)
        inner_edge, outer_edge = bead.centre_r_m - half, bead.centre_r_m + half
        kept = []
        for r_in, r_out in rows:
            if r_out <= inner_edge or r_in >= outer_edge + tolerance_m:
                kept.append((r_in, r_out))                 # not the bead's
            elif r_in < inner_edge - tolerance_m:
                kept.append((r_in, inner_edge))            # the wall running on inside it
        out.append(np.array(kept, dtype=np.float64).reshape(-1, 2))
    return out


def bead_ring(bead: Bead, segments: int) -> list[Geom]:
    """The bead torus as ``segments`` capsules whose axes are the chords of its centre circle."""
    geoms = []
    step = 2 * math.pi / segments
    half_length = bead.centre_r_m * math.sin(step / 2)
    mid_r = bead.centre_r_m * math.cos(step / 2)
    for theta in (np.arange(segments) + 0.5) * step:
        c, s = math.cos(theta), math.sin(theta)
        # columns: up, radial, tangent (the capsule's axis is its local z)
        rotation = np.array([[0.0, c, -s], [0.0, s, c], [1.0, 0.0, 0.0]])
        geoms.append(Geom("capsule", (bead.radius_m, half_length),
                          (mid_r * c, mid_r * s, bead.centre_z_m), rotation_to_quat(rotation)))
    return geoms


def topology_runs(profile: list[np.ndarray]) -> list[tuple[int, int]]:
    """[(start, stop)) index ranges of consecutive non-empty heights with equal topology."""
    def signature(rows):
        return (len(rows), bool(len(rows)) and rows[-1, 0] == 0.0)

    runs, start = [], 0
    for i in range(1, len(profile) + 1):
        if i == len(profile) or signature(profile[i]) != signature(profile[start]):
            if len(profile[start]):
                runs.append((start, i))
            start = i
    return runs


def slant_chunks(z: np.ndarray, r_out: np.ndarray, band_length_m: float) -> list[slice]:
    """Consecutive index slices whose outer-surface slant length stays within ``band_length_m``."""
    steps = np.hypot(np.diff(z), np.diff(r_out))
    chunks, start, length = [], 0, 0.0
    for i, ds in enumerate(steps, start=1):
        if length + ds > band_length_m:
            chunks.append(slice(start, i))
            start, length = i, 0.0
        else:
            length += ds
    chunks.append(slice(start, len(z)))
    return chunks


def radius_chunks(r: np.ndarray, radius_step_m: float) -> list[slice]:
    """Consecutive index slices over which the radius varies by at most ``radius_step_m``."""
    chunks, start = [], 0
    for i in range(1, len(r)):
        if abs(r[i] - r[start]) > radius_step_m:
            chunks.append(slice(start, i))
            start = i
    chunks.append(slice(start, len(r)))
    return chunks


def wall_ring(z: np.ndarray, r_in: np.ndarray, r_out: np.ndarray, step: float, cfg) -> list[Geom]:
    """One ring of ``ring_segments`` boxes for a wall band, tilted to its slope.

    The outer face lies on the fitted outer surface r_out(z); the box is as thick as the wall
    measured along the normal, at least ``collision_thickness_m``, grown inward (toward the axis).

    Parameters
    ----------
    z, r_in, r_out : (n,) float64 metres, the band's heights and the wall's radii there
    """
    z_lo, z_hi = z[0] - step / 2, z[-1] + step / 2
    slope = np.polyfit(z, r_out, 1)[0] if len(z) > 1 else 0.0        # dr/dz
    r_lo = float(np.mean(r_out) + slope * (z_lo - np.mean(z)))
    r_hi = float(np.mean(r_out) + slope * (z_hi - np.mean(z)))
    tilt = math.atan2(r_hi - r_lo, z_hi - z_lo)                      # from vertical, radians
    slant_m = math.hypot(r_hi - r_lo, z_hi - z_lo)
    normal_thickness_m = float(np.mean(r_out - r_in)) * math.cos(tilt)
    thickness_m = max(normal_thickness_m, float(cfg.collision_thickness_m))
    n_rz = np.array([math.cos(tilt), -math.sin(tilt)])              # outward normal in (r, z)
    centre_rz = np.array([(r_lo + r_hi) / 2, (z_lo + z_hi) / 2]) - n_rz * thickness_m / 2
    segments = int(cfg.ring_segments)
    half_width = max(r_lo, r_hi) * math.tan(math.pi / segments)
    geoms = []
    for theta in np.arange(segments) * (2 * math.pi / segments):
        c, s = math.cos(theta), math.sin(theta)
        # columns: outward normal, tangent, slant (up the wall)
        rotation = np.array([[math.cos(tilt) * c, -s, math.sin(tilt) * c],
                             [math.cos(tilt) * s, c, math.sin(tilt) * s],
                             [-math.sin(tilt), 0.0, math.cos(tilt)]])
        geoms.append(Geom("box", (thickness_m / 2, half_width, slant_m / 2),
                          (centre_rz[0] * c, centre_rz[0] * s, centre_rz[1]),
                          rotation_to_quat(rotation)))
    return geoms


def core_cylinder(z: np.ndarray, r: np.ndarray, step: float, top_m: float | None = None) -> Geom:
    """A solid part crossing the axis (stem, foot, base disk) as one cylinder.

    Parameters
    ----------
    z, r : (n,) float64 metres, the heights and the solid's radius there
    top_m : metres, the cylinder's top when it must reach above the sampled heights (thin plates)
    """
    z_lo = float(z[0] - step / 2)
    z_hi = float(z[-1] + step / 2) if top_m is None else float(top_m)
    half_height = (z_hi - z_lo) / 2
    return Geom("cylinder", (float(np.mean(r)), half_height), (0.0, 0.0, z_lo + half_height))


def rotation_to_quat(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(3, 3) rotation matrix -> unit quaternion (w, x, y, z) with w >= 0."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    q = np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)
    return tuple(float(v) for v in q)


def coacd_geoms(mesh, cfg) -> list[Geom]:
    """Convex decomposition with CoACD (fixed seed), each hull one mesh geom (DESIGN §5)."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)),
        threshold=float(cfg.threshold), max_convex_hull=int(cfg.max_convex_hull),
        preprocess_resolution=int(cfg.preprocess_resolution), resolution=int(cfg.resolution),
        mcts_nodes=int(cfg.mcts_nodes), mcts_iterations=int(cfg.mcts_iterations),
        mcts_max_depth=int(cfg.mcts_max_depth), max_ch_vertex=int(cfg.max_ch_vertex),
        seed=int(cfg.seed))
    return [Geom("mesh", vertices=np.asarray(v, float), faces=np.asarray(f, int)) for v, f in parts]


def collision_mjcf(collision: CollisionModel, mass_kg: float, com_m: np.ndarray,
                   inertia_kg_m2: np.ndarray, material, cfg) -> str:
    """collision.xml: the object as one free MuJoCo body with explicit inertia, class-free geoms."""
    friction = _fmt([material.friction_static, *cfg.geom_friction])
    lines = ['<mujoco model="object">']
    meshes = [g for g in collision.geoms if g.type == "mesh"]
    if meshes:
        lines.append("  <asset>")
        for i, g in enumerate(meshes):
            faces = " ".join(str(int(v)) for v in g.faces.ravel())
            lines.append(f'    <mesh name="object_hull_{i:03d}" '
                         f'vertex="{_fmt(g.vertices.ravel())}" face="{faces}"/>')
        lines.append("  </asset>")
    full = [inertia_kg_m2[0, 0], inertia_kg_m2[1, 1], inertia_kg_m2[2, 2],
            inertia_kg_m2[0, 1], inertia_kg_m2[0, 2], inertia_kg_m2[1, 2]]
    lines += ["  <worldbody>", '    <body name="object">', '      <freejoint name="object_free"/>',
              f'      <inertial pos="{_fmt(com_m)}" mass="{_fmt([mass_kg])}" '
              f'fullinertia="{_fmt(full)}"/>']
    hull = 0
    for i, g in enumerate(collision.geoms):
        common = (f'name="object_c{i:04d}" group="{int(cfg.geom_group)}" friction="{friction}" '
                  'contype="1" conaffinity="1"')
        if g.type == "mesh":
            lines.append(f'      <geom {common} type="mesh" mesh="object_hull_{hull:03d}"/>')
            hull += 1
        else:
            lines.append(f'      <geom {common} type="{g.type}" size="{_fmt(g.size)}" '
                         f'pos="{_fmt(g.pos)}" quat="{_fmt(g.quat)}"/>')
    lines += ["    </body>", "  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def _fmt(values) -> str:
    """Numbers as fixed, deterministic text (9 significant digits, no negative zero)."""
    return " ".join(f"{float(v) + 0.0:.9g}" for v in np.asarray(values, float).ravel())


def physics_record(mass_kg: float, com_m: np.ndarray, inertia_kg_m2: np.ndarray, material,
                   collision: CollisionModel, cfg, info: dict) -> dict:
    """physics.json (stages/README.md): the numbers the later stages simulate with."""
    return {
        "mass_kg": mass_kg,
        "volume_m3": float(info["volume_m3"]),
        "material": str(material.name),
        "density_kg_m3": float(material.density_kg_m3),
        "friction_static": float(material.friction_static),
        "friction_dynamic": float(material.friction_dynamic),
        "restitution": float(material.restitution),
        "com_m": [float(v) for v in com_m],
        "inertia_kg_m2": [[float(v) for v in row] for row in inertia_kg_m2],
        "collision": {"kind": collision.kind, "thickness_m": collision.thickness_m,
                      "n_geoms": len(collision.geoms), "file": "collision.xml",
                      "body": "object", "joint": "object_free", "geom_group": int(cfg.geom_group)},
        "rim_bead": None if collision.bead is None else {
            "centre_r_m": collision.bead.centre_r_m, "centre_z_m": collision.bead.centre_z_m,
            "radius_m": collision.bead.radius_m},
    }


# ------------------------------------------------------------------------------------------------
# USD
# ------------------------------------------------------------------------------------------------

def _new_stage(identifier: str | None = None):
    """A stage in SI units, z up (metersPerUnit 1, kilogramsPerUnit 1).

    In memory unless ``identifier`` names the file it will be saved as (so that relative
    references resolve while it is authored)."""
    from pxr import Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateInMemory() if identifier is None else Usd.Stage.CreateNew(identifier)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    return stage


def object_usda(mesh, mass_kg: float, com_m: np.ndarray, inertia_kg_m2: np.ndarray, material,
                cfg) -> str:
    """object.usda text: rigid body, explicit mass, SDF mesh collider, physics material."""
    from pxr import Gf, Sdf, UsdGeom, UsdPhysics, UsdShade, Vt

    stage = _new_stage()
    root = UsdGeom.Xform.Define(stage, OBJECT_PRIM)
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(root.GetPrim())
    mass_api = UsdPhysics.MassAPI.Apply(root.GetPrim())
    mass_api.CreateMassAttr(float(mass_kg))
    mass_api.CreateCenterOfMassAttr(Gf.Vec3f(*(float(v) for v in com_m)))
    moments, axes = principal_inertia(inertia_kg_m2)
    mass_api.CreateDiagonalInertiaAttr(Gf.Vec3f(*(float(v) for v in moments)))
    w, x, y, z = rotation_to_quat(axes)
    mass_api.CreatePrincipalAxesAttr(Gf.Quatf(w, x, y, z))

    geom = UsdGeom.Mesh.Define(stage, GEOM_PRIM)
    points = Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertices, np.float32))
    geom.CreatePointsAttr(points)
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, np.int32)))
    geom.CreateFaceVertexIndicesAttr(
        Vt.IntArray.FromNumpy(np.asarray(mesh.faces, np.int32).ravel()))
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    geom.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))
    prim = geom.GetPrim()
    UsdPhysics.CollisionAPI.Apply(prim)
    UsdPhysics.MeshCollisionAPI.Apply(prim).CreateApproximationAttr("sdf")
    prim.AddAppliedSchema(SDF_SCHEMA)
    prim.CreateAttribute(SDF_RESOLUTION_ATTR, Sdf.ValueTypeNames.Int, custom=False,
                         variability=Sdf.VariabilityUniform).Set(int(cfg.sdf_resolution))

    shade = UsdShade.Material.Define(stage, MATERIAL_PRIM)
    physics = UsdPhysics.MaterialAPI.Apply(shade.GetPrim())
    physics.CreateDensityAttr(float(material.density_kg_m3))
    physics.CreateStaticFrictionAttr(float(material.friction_static))
    physics.CreateDynamicFrictionAttr(float(material.friction_dynamic))
    physics.CreateRestitutionAttr(float(material.restitution))
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(
        shade, UsdShade.Tokens.weakerThanDescendants, "physics")
    return stage.GetRootLayer().ExportToString()


def principal_inertia(inertia_kg_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) kg m^2 and axes (3, 3) (columns, a proper rotation) of an inertia."""
    moments, axes = np.linalg.eigh(inertia_kg_m2)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return moments, axes


def write_scene_usda(path: Path, mesh, cfg, asset_path: str) -> None:
    """scene.usda: physics scene, a table plane collider, the asset referenced on top.

    The object is lifted so that its lowest point is ``placement_clearance_m`` above the table.
    ``asset_path`` is relative to ``path``'s folder, where the asset must already be.
    """
    from pxr import Gf, UsdGeom, UsdPhysics

    stage = _new_stage(str(path))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    scene = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0.0, 0.0, -1.0))
    scene.CreateGravityMagnitudeAttr(GRAVITY_M_S2)

    table_z = float(cfg.table_height_m)
    table = UsdGeom.Plane.Define(stage, "/World/Table")
    table.CreateAxisAttr(UsdGeom.Tokens.z)
    table.CreateWidthAttr(float(cfg.table_size_m))
    table.CreateLengthAttr(float(cfg.table_size_m))
    half = float(cfg.table_size_m) / 2
    table.CreateExtentAttr([Gf.Vec3f(-half, -half, 0.0), Gf.Vec3f(half, half, 0.0)])
    table.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, table_z))
    UsdPhysics.CollisionAPI.Apply(table.GetPrim())

    obj = UsdGeom.Xform.Define(stage, "/World/Object")
    obj.GetPrim().GetReferences().AddReference(asset_path)
    lift = table_z + float(cfg.placement_clearance_m) - float(np.float32(mesh.bounds[0, 2]))
    obj.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, lift))
    stage.GetRootLayer().Save()


def check_placement(scene_path: Path, cfg) -> float:
    """Check the composed scene: the object rests above the table, within the clearance, on it.

    Returns
    -------
    float  the gap between the object's lowest point and the table, metres (raises if wrong)
    """
    from pxr import Usd

    stage = Usd.Stage.Open(str(scene_path))
    geom = stage.GetPrimAtPath("/World" + GEOM_PRIM)
    world = usd_mesh_points_m(geom)
    gap = float(world[:, 2].min() - cfg.table_height_m)
    half = float(cfg.table_size_m) / 2
    slack = float(cfg.placement_tolerance_m)
    if not -slack <= gap <= float(cfg.placement_clearance_m) + slack:
        raise RuntimeError(f"scene placement failed: object's lowest point {gap:.3g} m from the "
                           "table")
    if np.abs(world[:, :2]).max() > half:
        raise RuntimeError("scene placement failed: the object overhangs the table plane")
    return gap


def usd_validation_errors(path: Path) -> list[str]:
    """Messages of every error that pxr.UsdValidation's registered validators report on a file."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    found = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{path.name}: {e.GetMessage()}" for e in found
            if e.GetType() == UsdValidation.ValidationErrorType.Error]
