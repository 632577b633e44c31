"""Axisymmetric solids as revolved meridian sections: the built-in parametric models and helpers.

A solid of revolution is described by its **meridian**: the closed polygon of its cross-section
in the half plane (r, z), r >= 0, metres, z up. Points with r = 0 lie on the symmetry axis.
Revolving the meridian about z gives a closed (watertight) triangle surface; thin-walled vessels
get an outer and an inner wall because their meridian is the thin band between the two.

    cup_meridian(obj, res)        paper and plastic cups: tapered wall, rolled rim bead, recessed base
    goblet_meridian(obj, res)     stemmed glass: foot, solid stem, thin bowl
    vessel_meridian(outer, ...)   an outer profile + an inner wall offset along the normal + a floor
    revolve(meridian, segments)   the triangle surface, outward normals
    meridian_volume_m3(meridian)  the solid's exact volume (Pappus), m³
    radius_profile(meridian, z)   outer and inner radius per height

Pure numpy: no trimesh here, so the geometry is testable and cheap to import.
"""

from __future__ import annotations

import numpy as np

from .errors import UserError

# A meridian point with r below this (metres) lies on the axis and becomes one pole vertex.
AXIS_TOL_M = 1e-9
# Fixed-point steps of a cup's wall slope (cup_meridian). The slope's angle enters the rim end
# point only through wall and bead sizes × cos(angle), tiny beside the height: each step shrinks
# the change about 1000-fold (0.1 rad, 1e-5, 1e-8, 1e-12, 1e-15 on the built-in cups), so 5 steps
# reach double precision.
WALL_SLOPE_STEPS = 5
# Heights at which a goblet's PCHIP bowl curve is evaluated before its arc-length resampling at the
# meridian step: 2000 over a 0.1 m bowl is 50 µm apart, far finer than that step.
BOWL_CURVE_SAMPLES = 2000


# --------------------------------------------------------------------------------------------
# Polylines in the (r, z) half plane
# --------------------------------------------------------------------------------------------

def segment_points(p0, p1, step_m: float) -> np.ndarray:
    """Points from p0 towards p1 spaced at most ``step_m`` apart; p0 included, p1 excluded.

    Returns (n, 2) float64, metres.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step_m)))
    s = np.arange(n)[:, None] / n
    return p0 + s * (p1 - p0)


def arc_points(center, radius_m: float, angle0_rad: float, angle1_rad: float, n: int) -> np.ndarray:
    """About n points on a circular arc from angle0 (included) to angle1 (excluded), in that
    direction, plus the arc's extreme points (angles 0, π/2, π, 3π/2 modulo 2π) that lie on it, so
    that a bead's top and outer edge are exact. (m, 2), metres."""
    step = (angle1_rad - angle0_rad) / n
    a = angle0_rad + step * np.arange(n)
    lo, hi = sorted((angle0_rad, angle1_rad))
    extremes = np.pi / 2 * np.arange(np.ceil(lo / (np.pi / 2)), np.floor(hi / (np.pi / 2)) + 1)
    extremes = extremes[(extremes != angle1_rad)]
    a = np.unique(np.concatenate([a, extremes]))
    a = a if step > 0 else a[::-1]
    return np.asarray(center, float) + radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)


def resample_polyline(points: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline resampled at (nearly) uniform arc length, both end points kept. (n, 2)."""
    points = np.asarray(points, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(np.ceil(s[-1] / step_m)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def left_normals(points: np.ndarray) -> np.ndarray:
    """Unit normals to the left of a polyline's direction of travel. (n, 2).

    Going up the outer wall of a counter-clockwise meridian, the left side is the material side.
    """
    tangent = np.gradient(np.asarray(points, float), axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def signed_area_m2(meridian: np.ndarray) -> float:
    """Signed area of a closed polygon in (r, z): positive when counter-clockwise."""
    r, z = np.asarray(meridian, float).T
    return 0.5 * float(np.sum(r * np.roll(z, -1) - np.roll(r, -1) * z))


def counter_clockwise(meridian: np.ndarray) -> np.ndarray:
    """The meridian, reversed if needed so that it runs counter-clockwise in (r, z)."""
    meridian = np.asarray(meridian, float)
    return meridian if signed_area_m2(meridian) > 0 else meridian[::-1].copy()


def drop_repeats(points: np.ndarray, tol_m: float = 1e-12) -> np.ndarray:
    """The closed polygon without consecutive duplicate points (also last == first)."""
    points = np.asarray(points, float)
    gap = np.linalg.norm(points - np.roll(points, -1, axis=0), axis=1)
    return points[gap > tol_m]


# --------------------------------------------------------------------------------------------
# Built-in models (DESIGN §6); every dimension comes from conf/object/<name>.yaml
# --------------------------------------------------------------------------------------------

def cup_meridian(obj, step_m: float, arc_segments: int) -> np.ndarray:
    """Meridian of a drinking cup: tapered frustum wall, rolled rim, recessed base disc.

    The wall thickness (along the wall's normal) varies linearly from ``wall_thickness_bottom_m``
    at z = 0 to ``wall_thickness_top_m`` at the rim. The rim (``rim_bead``) is either a ``solid``
    roll of diameter ``rim_bead_diameter_m`` (tightly rolled board) whose inner edge continues the
    inner wall, or a hollow ``curl``: the wall itself rolled outward by ``curl_angle_deg`` into a
    tube of that outer diameter. Its outer edge gives ``top_diameter_m``; its top, ``height_m``.
    The base disc (``bottom_thickness_m``) sits ``base_recess_m`` above the standing ring; below
    it the wall is the folded skirt, ``skirt_thickness_m`` thick. ``base_recess_m`` = 0: a flat
    bottom.

    Returns (N, 2) float64 [r, z] metres, counter-clockwise.
    """
    height, bead = float(obj.height_m), float(obj.rim_bead_diameter_m)
    r_bottom_out = float(obj.bottom_diameter_m) / 2
    t_bottom, t_top = float(obj.wall_thickness_bottom_m), float(obj.wall_thickness_top_m)
    recess, floor_t = float(obj.base_recess_m), float(obj.bottom_thickness_m)
    center = np.array([float(obj.top_diameter_m) / 2 - bead / 2, height - bead / 2])
    curl = str(obj.rim_bead) == "curl"
    curl_radius = (bead - t_top) / 2                     # the curl's mid-wall circle

    def thickness(z):
        return t_bottom + (t_top - t_bottom) * z / height

    # The mid-wall line runs from the standing ring to where the rim takes over; its slope angle
    # alpha and that end point depend on each other: a few fixed-point steps settle both.
    alpha = 0.0
    for _ in range(WALL_SLOPE_STEPS):
        if curl:   # the mid-wall enters the curl tangentially
            top = center + curl_radius * np.array([-np.cos(alpha), np.sin(alpha)])
        else:      # the inner wall meets the solid bead's inner edge at its centre height
            top = np.array([center[0] - bead / 2 + thickness(center[1]) / (2 * np.cos(alpha)),
                            center[1]])
        r_mid0 = r_bottom_out - t_bottom / (2 * np.cos(alpha))
        slope = (top[0] - r_mid0) / top[1]
        alpha = np.arctan(slope)

    def r_in(z):
        return r_mid0 + slope * z - thickness(z) / (2 * np.cos(alpha))

    def r_out(z):
        return r_mid0 + slope * z + thickness(z) / (2 * np.cos(alpha))

    parts = [[(0.0, recess)]]
    skirt = float(obj.skirt_thickness_m)
    if recess > 0:                                           # underside of the disc, skirt inside
        parts.append(segment_points((r_out(recess) - skirt, recess), (r_out(0) - skirt, 0.0), step_m))
    if curl:
        z_outer_end = z_inner_start = top[1] - t_top
        start, turn = np.pi - alpha, np.radians(float(obj.curl_angle_deg))
        rim = np.concatenate([
            arc_points(center, curl_radius - t_top / 2, start, start - turn, arc_segments),
            arc_points(center, curl_radius + t_top / 2, start - turn, start, arc_segments)])
    else:
        dr = r_out(center[1]) - center[0]
        z_outer_end = center[1] - np.sqrt(max((bead / 2) ** 2 - dr ** 2, 0.0))
        z_inner_start = center[1]
        angle0 = np.arctan2(z_outer_end - center[1], r_out(z_outer_end) - center[0])
        rim = arc_points(center, bead / 2, angle0, np.pi, arc_segments)
    z_outer = np.arange(0.0, z_outer_end, step_m)
    parts.append(np.stack([r_out(z_outer), z_outer], axis=1))
    parts.append(rim)
    floor_top = recess + floor_t
    z_inner = np.append(np.arange(z_inner_start, floor_top, -step_m), floor_top)
    parts.append(np.stack([r_in(z_inner), z_inner], axis=1))
    parts.append(segment_points((r_in(floor_top), floor_top), (0.0, floor_top), step_m)[1:])
    parts.append([(0.0, floor_top)])
    return counter_clockwise(drop_repeats(np.concatenate([np.asarray(p, float) for p in parts])))


def vessel_meridian(outer: np.ndarray, wall_thickness_m: float, floor_z_m: float,
                    key: str = "wall_thickness_m") -> np.ndarray:
    """Close an outer profile into a vessel: inner wall offset inward along the normal, a floor.

    outer: (n, 2) [r, z] metres, from its lowest point (r > 0, z = 0) up to the rim (last point).
    The inner wall is the outer profile moved ``wall_thickness_m`` along its inward normal, kept
    where it lies above ``floor_z_m`` and off the axis (r > 0). Where that leaves several runs (a
    neck narrower than the wall cuts the cavity in two), only the last one, up to the rim, is the
    cavity: the runs below it are dropped and the floor rises to that run's lowest point, so the
    body under it is solid. The floor joins the inner wall to the axis; the rim is the flat face
    between the outer and the inner wall's top points. No inner point kept: a UserError naming
    ``key`` (the input that set the wall).

    Returns (N, 2) float64 [r, z] metres, counter-clockwise.
    """
    outer = np.asarray(outer, float)
    inner = outer + wall_thickness_m * left_normals(outer)
    inner[-1, 1] = outer[-1, 1]                     # flat rim at the full height
    keep = (inner[:, 1] > floor_z_m) & (inner[:, 0] > 0)
    if not keep.any():
        raise UserError(f"{key}={wall_thickness_m}: leaves no inner wall above the floor at "
                        f"z = {floor_z_m:.4g} m (expected a wall thinner than the object's radius "
                        "and a floor below the rim)")
    run = last_run(keep)
    if keep[:run.start].any():                      # runs below dropped: a solid body under them
        floor_z_m = float(inner[run.start, 1])
    meridian = np.concatenate([[(0.0, 0.0)], outer, inner[run][::-1], [(0.0, floor_z_m)]])
    return counter_clockwise(drop_repeats(meridian))


def last_run(mask: np.ndarray) -> slice:
    """The last contiguous run of True in a 1-D bool mask holding at least one True."""
    stop = int(np.flatnonzero(mask)[-1]) + 1
    gaps = np.flatnonzero(~mask[:stop])
    return slice(int(gaps[-1]) + 1 if len(gaps) else 0, stop)


def solid_meridian(outer: np.ndarray) -> np.ndarray:
    """Close an outer profile (bottom to top, r > 0) into a solid body: (N, 2), counter-clockwise."""
    outer = np.asarray(outer, float)
    meridian = np.concatenate([[(0.0, outer[0, 1])], outer, [(0.0, outer[-1, 1])]])
    return counter_clockwise(drop_repeats(meridian))


def goblet_meridian(obj, step_m: float, arc_segments: int) -> np.ndarray:
    """Meridian of a stemmed glass: flat foot, solid cylindrical stem with a fillet, thin bowl.

    The bowl's outer profile is a monotone cubic (PCHIP) through ``bowl_profile`` =
    [[height above the stem top, outer radius], ...] (metres), starting at the stem radius. The
    inner wall lies ``bowl_wall_thickness_m`` inside it along the normal; the bowl floor is
    ``bowl_bottom_thickness_m`` of glass above the stem top.

    Returns (N, 2) float64 [r, z] metres, counter-clockwise.
    """
    from scipy.interpolate import PchipInterpolator

    r_foot, t_foot = float(obj.foot_diameter_m) / 2, float(obj.foot_thickness_m)
    r_stem, fillet = float(obj.stem_diameter_m) / 2, float(obj.stem_fillet_radius_m)
    z_stem_top = t_foot + float(obj.stem_height_m)
    bowl = np.asarray(obj.bowl_profile, float)
    bowl_z = np.linspace(0.0, bowl[-1, 0], BOWL_CURVE_SAMPLES)
    bowl_r = PchipInterpolator(bowl[:, 0], bowl[:, 1])(bowl_z)
    bowl_curve = resample_polyline(np.stack([bowl_r, z_stem_top + bowl_z], axis=1), step_m)

    outer = np.concatenate([
        segment_points((r_foot, 0.0), (r_foot, t_foot), step_m),
        segment_points((r_foot, t_foot), (r_stem + fillet, t_foot), step_m),
        arc_points((r_stem + fillet, t_foot + fillet), fillet, -np.pi / 2, -np.pi, arc_segments),
        segment_points((r_stem, t_foot + fillet), (r_stem, z_stem_top), step_m),
        bowl_curve,
    ])
    return vessel_meridian(outer, float(obj.bowl_wall_thickness_m),
                           z_stem_top + float(obj.bowl_bottom_thickness_m),
                           key="object.bowl_wall_thickness_m")


PARAMETRIC_MODELS = {"cup": cup_meridian, "goblet": goblet_meridian}


# --------------------------------------------------------------------------------------------
# Revolution, volume, profile
# --------------------------------------------------------------------------------------------

def revolve(meridian: np.ndarray, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Revolve a closed meridian about z into a closed triangle surface with outward normals.

    meridian: (N, 2) [r, z] metres; points on the axis (r <= AXIS_TOL_M) become single poles.
    segments: angular divisions; ring vertex k sits at angle 2πk/segments from +x.

    Returns vertices (V, 3) float64 metres and faces (F, 3) int64, F = 2·segments per edge off
    the axis and segments per edge touching it.
    """
    m = counter_clockwise(drop_repeats(meridian))
    on_axis = m[:, 0] <= AXIS_TOL_M
    angle = 2 * np.pi * np.arange(segments) / segments
    cos, sin = np.cos(angle), np.sin(angle)
    counts = np.where(on_axis, 1, segments)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    vertices = np.concatenate([
        [[0.0, 0.0, z]] if axis else np.stack([r * cos, r * sin, np.full(segments, z)], axis=1)
        for (r, z), axis in zip(m, on_axis)])

    k = np.arange(segments)
    k1 = (k + 1) % segments
    faces = []
    for i in range(len(m)):
        j = (i + 1) % len(m)
        if on_axis[i] and on_axis[j]:
            continue
        a, a1 = (np.full(segments, start[i]),) * 2 if on_axis[i] else (start[i] + k, start[i] + k1)
        b, b1 = (np.full(segments, start[j]),) * 2 if on_axis[j] else (start[j] + k, start[j] + k1)
        if not on_axis[i]:
            faces.append(np.stack([a, a1, b], axis=1))
        if not on_axis[j]:
            faces.append(np.stack([a1, b1, b], axis=1))
    return vertices, np.concatenate(faces).astype(np.int64)


def meridian_volume_m3(meridian: np.ndarray) -> float:
    """Exact volume of the solid of revolution of a closed polygon (Pappus–Green), m³.

    V = 2π ∬ r dA = (π/3) Σ_edges (z₁ − z₀)(r₀² + r₀r₁ + r₁²), sign fixed by orientation.
    """
    m = counter_clockwise(meridian)
    r0, z0 = m.T
    r1, z1 = np.roll(m, -1, axis=0).T
    return float(np.pi / 3 * np.sum((z1 - z0) * (r0 ** 2 + r0 * r1 + r1 ** 2)))


def radius_profile(meridian: np.ndarray, heights_m: np.ndarray) -> list[list[float | None]]:
    """[z, r_outer, r_inner or None] per height: where a horizontal line crosses the meridian.

    Two or more crossings off the axis: the outermost wall, r_outer the largest crossing and
    r_inner the second-largest (its inner face; crossings further in, such as a skirt's or a
    second wall's, are left out); one crossing: a solid layer from the axis out (None).
    """
    m = counter_clockwise(meridian)
    r0, z0 = m.T
    r1, z1 = np.roll(m, -1, axis=0).T
    rows = []
    for z in np.asarray(heights_m, float):
        hit = (np.minimum(z0, z1) <= z) & (z < np.maximum(z0, z1))
        t = (z - z0[hit]) / (z1[hit] - z0[hit])
        r = np.sort((r0[hit] + t * (r1[hit] - r0[hit]))[_off_axis(r0[hit], r1[hit])])
        if len(r) == 0:
            continue
        rows.append([float(z), float(r[-1]), float(r[-2]) if len(r) >= 2 else None])
    return rows


def _off_axis(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """Mask of edges not lying on the axis (those cross a horizontal line at r = 0 only)."""
    return (r0 > AXIS_TOL_M) | (r1 > AXIS_TOL_M)
