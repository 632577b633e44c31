"""The symmetry-axis frame of an object's surface (DESIGN §6), shared by perceive and forcemap.

One idea, in small steps:

    surface_moments(mesh)      area centroid and exact second moments of the triangle surface
    apart_axes(second)         principal axes, the one whose moment stands apart first (a cup:
                               the largest; a bowl, wider than tall: the smallest)
    fit_axis(mesh, ...)        the axis line refitted through robust circle centres per height
                               slice (a handle skews the moments), with the slices' roundness
    symmetry_frame(mesh, ...)  the apart axis, or a clearly rounder principal axis, refined,
                               oriented open end up (``open_end_sign``), x the in-plane direction
                               of largest spread (``in_plane_x``): a rigid frame

The parameters are the ``symmetry`` config node (conf/symmetry/default.yaml), one set for perceive
and forcemap, read by ``frame_settings`` into ``AxisFit`` / ``OpenEnd``. Pure numpy; trimesh meshes are only read
(their ``ray`` attribute uses embree when embreex is installed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import check_integer, check_ranges, setting

# A slice's out-of-roundness needs points in at least this share of its angular sectors: fewer
# (a slice through a handle only, or a few faces of a low-poly box) tell nothing about roundness.
MIN_FILLED_SECTORS = 0.75


@dataclass(frozen=True)
class AxisFit:
    """Parameters of the axis refinement by circle fits (see ``fit_axis``)."""

    iterations: int                  # refits of the axis line
    slices: int                      # height slices
    min_points: int                  # faces a slice needs for a circle fit
    lateral_max_cos: float           # faces with |normal · axis| >= this are caps, not side walls
    outlier_radius_fraction: float   # points farther than this × radius off the circle: refit without
    trim_iterations: int             # refits without outliers per slice
    sectors: int                     # angular sectors of a slice's out-of-roundness
    rounder_factor: float            # another principal axis wins when its roundness is below this ×


@dataclass(frozen=True)
class OpenEnd:
    """Parameters of the open-end test by axial rays (see ``open_end_sign``)."""

    rays: int                        # rays parallel to the axis from each end
    probe_radius: float              # within this × the largest radius of the axis
    start_margin: float              # rays start this × the height outside the object
    min_depth: float                 # depths must differ by this × the height, else the file's sense


def check_config(cfg) -> None:
    """The ``symmetry`` settings -> UserError naming the first out of its range (before any stage)."""
    for key, least in (("axis.iterations", 0), ("axis.slices", 1), ("axis.min_points", 3),
                       ("axis.trim_iterations", 0), ("axis.sectors", 3), ("open_end.rays", 1)):
        check_integer(f"symmetry.{key}", setting(cfg, key), least)   # a circle needs 3 points
    check_ranges(cfg, "symmetry", positive=("axis.outlier_radius_fraction", "open_end.probe_radius"),
                 non_negative=("open_end.start_margin", "open_end.min_depth", "isotropic_spread",
                               "axis.rounder_factor"),
                 fractions=("axis.lateral_max_cos",))


def frame_settings(cfg) -> tuple[AxisFit, OpenEnd, float]:
    """The ``symmetry`` config node (conf/symmetry/default.yaml) as (AxisFit, OpenEnd,
    isotropic_spread): the one set of frame settings of perceive and forcemap."""
    axis, probe = cfg.axis, cfg.open_end
    fit = AxisFit(iterations=int(axis.iterations), slices=int(axis.slices),
                  min_points=int(axis.min_points), lateral_max_cos=float(axis.lateral_max_cos),
                  outlier_radius_fraction=float(axis.outlier_radius_fraction),
                  trim_iterations=int(axis.trim_iterations), sectors=int(axis.sectors),
                  rounder_factor=float(axis.rounder_factor))
    end = OpenEnd(rays=int(probe.rays), probe_radius=float(probe.probe_radius),
                  start_margin=float(probe.start_margin), min_depth=float(probe.min_depth))
    return fit, end, float(cfg.isotropic_spread)


@dataclass(frozen=True)
class SymmetryFrame:
    """A rigid object frame: x_obj = axes @ (x - origin_m).

    origin_m (3,) metres: a point on the symmetry axis (area-weighted mean of the slice centres);
    axes (3, 3) rows x, y, z (right-handed), z the symmetry axis towards the open end;
    roundness: the side walls' out-of-roundness about z (0 for a body of revolution).
    """

    origin_m: np.ndarray
    axes: np.ndarray
    roundness: float

    def transform(self) -> np.ndarray:
        """(4, 4) homogeneous transform taking input coordinates to the frame."""
        transform = np.eye(4)
        transform[:3, :3] = self.axes
        transform[:3, 3] = -self.axes @ self.origin_m
        return transform


def surface_moments(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Area centroid (3,) m and exact second central moments (3, 3) of the triangle surface, m⁴.

    Per triangle ∫ x xᵀ dA = A/12 (Σᵢ vᵢvᵢᵀ + 9 c cᵀ); the surface, not the solid, so that open
    meshes get a frame too (for thin walls the two coincide), and exact, so the frame does not
    lean towards finely tessellated regions (a rim bead) as a vertex PCA would.
    """
    tri = mesh.triangles
    area = mesh.area_faces
    center = tri.mean(axis=1)
    mean = (area[:, None] * center).sum(axis=0) / area.sum()
    rel, c = tri - mean, center - mean
    second = np.einsum("f,fij->ij", area / 12,
                       np.einsum("fki,fkj->fij", rel, rel) + 9 * np.einsum("fi,fj->fij", c, c))
    return mean, second


def apart_axes(second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The principal axes, the one whose moment stands apart from the other two first (DESIGN §6).

    Returns the axes (3, 3) as rows and their moments (3,): for a cup the apart one is the
    largest spread (tall), for a bowl the smallest (wide); the other two are nearly equal.
    """
    values, vectors = np.linalg.eigh(second)          # ascending
    if values[1] - values[0] < values[2] - values[1]:
        order = [2, 0, 1]
    else:
        order = [0, 1, 2]
    return vectors[:, order].T, values[order]


def plane_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors u, v (..., 3) completing each unit ``axis`` (..., 3) to a right-handed
    orthonormal frame (u, v, axis): u = axis x e normalised, e = e_x unless the axis lies within
    acos 0.9 (26 deg) of it, then e_y; v = axis x u. The tangent basis wherever only the axis
    matters (the object frame's plane, friction-cone edges, a start's tilt, a fingertip's impedance
    frame); a hand's roll about its approach (candidates._palm_facing) is a choice, not a basis."""
    axis = np.asarray(axis, np.float64)
    helper = np.where(np.abs(axis[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return u, np.cross(axis, u)


def fit_axis(mesh, direction: np.ndarray, origin: np.ndarray, fit: AxisFit, fit_direction: bool):
    """Refine the symmetry axis by circle fits to the side walls in height slices.

    Faces whose normal is within acos(lateral_max_cos) of the axis are caps and skipped; in each
    of ``fit.slices`` slices an area-weighted robust circle fit (``robust_circle``) gives a centre.
    The line through the slice centres is the axis (only its position when not fit_direction).

    Returns (direction (3,) unit, origin (3,) m, roundness): the area-weighted median over slices
    of their ``sector_roundness`` (0 for a perfect body of revolution; inf when no slice fits).
    """
    centers_all = mesh.triangles_center
    normals, areas = mesh.face_normals, mesh.area_faces
    roundness = np.inf
    for _ in range(int(fit.iterations)):
        u, v = plane_basis(direction)
        lateral = np.abs(normals @ direction) < float(fit.lateral_max_cos)
        rel = centers_all[lateral] - origin
        h, xy = rel @ direction, np.stack([rel @ u, rel @ v], axis=1)
        w = areas[lateral]
        if len(h) < int(fit.min_points):
            break
        slices = int(fit.slices)
        edges = np.linspace(h.min(), h.max(), slices + 1)
        slice_of = np.clip(np.searchsorted(edges, h, side="right") - 1, 0, slices - 1)
        centers, weights, residuals = [], [], []
        for layer in range(slices):
            pick = slice_of == layer
            if pick.sum() < int(fit.min_points):
                continue
            circle = robust_circle(xy[pick], w[pick], fit.outlier_radius_fraction,
                                   fit.trim_iterations)
            if circle is None:
                continue
            center, _, inliers = circle
            centers.append(origin + center[0] * u + center[1] * v
                           + (edges[layer] + edges[layer + 1]) / 2 * direction)
            weights.append(w[pick][inliers].sum())
            residuals.append(sector_roundness(xy[pick][inliers] - center, int(fit.sectors)))
        if len(centers) < 2:
            break
        centers, weights = np.array(centers), np.array(weights)
        new_origin = (weights[:, None] * centers).sum(axis=0) / weights.sum()
        if fit_direction and len(centers) >= 3:
            spread = (weights[:, None] * (centers - new_origin)).T @ (centers - new_origin)
            new_direction = np.linalg.eigh(spread)[1][:, -1]
            direction = new_direction * np.sign(new_direction @ direction)
        origin = new_origin
        roundness = weighted_median(np.array(residuals), weights)
    return direction, origin, float(roundness)


def robust_circle(xy: np.ndarray, w: np.ndarray, outlier_radius_fraction: float,
                  trim_iterations: int):
    """Area-weighted algebraic (Kåsa) circle fit to (n, 2) points, refit ``trim_iterations``
    times without the points farther than ``outlier_radius_fraction`` × radius off the circle
    (a handle, scan debris). w: (n,) weights (face areas).

    Returns (center (2,), radius, inlier mask (n,)) or None when the points are degenerate.
    """
    inliers = np.ones(len(xy), bool)
    center, radius = None, None
    for _ in range(int(trim_iterations) + 1):
        p, q = xy[inliers], w[inliers]
        if len(p) < 3:
            return None
        a = np.column_stack([p, np.ones(len(p))]) * np.sqrt(q)[:, None]
        b = -(p ** 2).sum(axis=1) * np.sqrt(q)
        (d, e, f), *_ = np.linalg.lstsq(a, b, rcond=None)
        center = np.array([-d / 2, -e / 2])
        r2 = center @ center - f
        if not np.isfinite(r2) or r2 <= 0:
            return None
        radius = float(np.sqrt(r2))
        inliers = np.abs(np.linalg.norm(xy - center, axis=1) - radius) \
            <= float(outlier_radius_fraction) * radius
    return center, radius, inliers


def sector_roundness(xy: np.ndarray, sectors: int) -> float:
    """Out-of-roundness of one slice: (max − min) / mean of the outermost radius per angular
    sector, over the sectors holding points (inf when fewer than a share ``MIN_FILLED_SECTORS``
    of them do). Inner walls and sloped walls do not count, only variation with angle.
    xy: (n, 2) metres about the centre."""
    angle = np.arctan2(xy[:, 1], xy[:, 0])
    sector = np.minimum(((angle + np.pi) / (2 * np.pi) * sectors).astype(int), sectors - 1)
    outer = np.full(sectors, -np.inf)
    np.maximum.at(outer, sector, np.linalg.norm(xy, axis=1))
    outer = outer[np.isfinite(outer)]
    if len(outer) < MIN_FILLED_SECTORS * sectors:
        return float("inf")
    return float((outer.max() - outer.min()) / outer.mean())


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value (n,) at which the cumulative weight (n,) first reaches half the total."""
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, cum[-1] / 2)])


def open_end_sign(mesh, direction: np.ndarray, origin: np.ndarray, probe: OpenEnd) -> float:
    """+1 if the open end lies along +direction, -1 if along -direction (DESIGN: open end up).

    Rays parallel to the axis, near it, enter from each end: from an open end they travel deep
    before the first hit (the cavity), from the closed end they hit at once. When the two median
    depths differ by less than ``min_depth`` of the height, the sign keeps the input's own up
    sense (the input axis nearest ``direction``).
    """
    rel = mesh.vertices - origin
    h = rel @ direction
    radius = np.linalg.norm(rel - np.outer(h, direction), axis=1).max()
    u, v = plane_basis(direction)
    n = int(probe.rays)
    golden = np.pi * (3 - np.sqrt(5))                 # a sunflower of probe points near the axis
    rho = float(probe.probe_radius) * radius * np.sqrt((np.arange(n) + 0.5) / n)
    phi = golden * np.arange(n)
    disk = origin + np.outer(rho * np.cos(phi), u) + np.outer(rho * np.sin(phi), v)
    height = h.max() - h.min()
    margin = float(probe.start_margin) * height
    depths = []
    for sign, end in ((1.0, h.max()), (-1.0, h.min())):
        starts = disk + (end + sign * margin) * direction
        rays = np.tile(-sign * direction, (n, 1))
        locations, index_ray, _ = mesh.ray.intersects_location(starts, rays, multiple_hits=False)
        depth = np.full(n, height)
        depth[index_ray] = np.linalg.norm(locations - starts[index_ray], axis=1) - margin
        depths.append(float(np.median(depth)))
    if abs(depths[0] - depths[1]) >= float(probe.min_depth) * height:
        return 1.0 if depths[0] > depths[1] else -1.0
    file_axis = np.eye(3)[int(np.argmax(np.abs(direction)))]
    return 1.0 if direction @ file_axis >= 0 else -1.0


def in_plane_x(mesh, direction: np.ndarray, mean: np.ndarray, isotropic_spread: float) -> np.ndarray:
    """The frame's x: the in-plane direction of largest (area-weighted) surface spread, its skew
    (a handle) on +x; for a round body (anisotropy below ``isotropic_spread``), the input axis
    nearest the plane, projected into it. (3,) unit vector ⟂ direction."""
    u, v = plane_basis(direction)
    rel = mesh.triangles_center - mean
    xy = np.stack([rel @ u, rel @ v], axis=1)
    w = mesh.area_faces
    cov = (w[:, None] * xy).T @ xy / w.sum()
    values, vectors = np.linalg.eigh(cov)
    if (values[1] - values[0]) > float(isotropic_spread) * values.sum():
        x2 = vectors[:, 1]
        skew = np.sum(w * (xy @ x2) ** 3)
        x2 = x2 if skew >= 0 else -x2
        x = x2[0] * u + x2[1] * v
    else:
        file_axis = np.eye(3)[int(np.argmin(np.abs(direction)))]
        x = file_axis - (file_axis @ direction) * direction
    return x / np.linalg.norm(x)


def symmetry_frame(mesh, fit: AxisFit, probe: OpenEnd, isotropic_spread: float,
                   up: np.ndarray | None = None) -> SymmetryFrame:
    """The object frame of a surface: z its symmetry axis through the body, towards the open end.

    z: the apart principal axis (``apart_axes``), or another principal axis whose roundness after
    refinement is below ``fit.rounder_factor`` × the apart one's (a handle can make the moments
    stand apart about the wrong axis), refined through the slices' circle centres (an off-centre
    file or a handle does not shift it) and signed by ``open_end_sign``; when ``up`` (3,) is
    given, that direction is kept (only the axis position is fitted) and not re-signed.
    x: ``in_plane_x`` (a handle on +x).
    """
    mean, second = surface_moments(mesh)
    if up is not None:
        direction, origin, roundness = fit_axis(mesh, up, mean, fit, fit_direction=False)
    else:
        axes, _ = apart_axes(second)
        fits = [fit_axis(mesh, a, mean, fit, fit_direction=True) for a in axes]
        best = 0
        for i in (1, 2):
            if fits[i][2] < float(fit.rounder_factor) * fits[best][2]:
                best = i
        direction, origin, roundness = fits[best]
        direction = direction * open_end_sign(mesh, direction, origin, probe)
    x = in_plane_x(mesh, direction, mean, isotropic_spread)
    return SymmetryFrame(origin_m=origin, axes=np.stack([x, np.cross(direction, x), direction]),
                         roundness=roundness)
