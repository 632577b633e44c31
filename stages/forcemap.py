"""Force map: the admissible lateral contact force at every surface point (paper §III-C).

Reads   perceive: object.glb (the surface), object.json (zones {label: [z_min_m, z_max_m]}: used
        only to aggregate the zone table; wall_thickness_m: the prior of ``fallback_thickness``,
        used only where no section at all could be measured)
        asset: object.usda (/Object/Geom, the mesh the force primvar is authored on, same vertex
        order as object.glb)
Writes  forcemap.npz   thickness_m (L, A) the field T, force_n (L, A), height_m (L,), angle_rad (A,),
                       raw_thickness_m (L, A), valid (L, A), radius_m (L, A), base_force_n (L, A),
                       bonus_n (L,), vertex_force_n (V,), frame_center_m (3,), frame_axes (3, 3)
        zones.json     {"zones": {label: {force_n (median), min_n, max_n, z_min_m, z_max_m}}, "f_max_n"}
        forcemap.usda  a layer over object.usda (sublayer ./object.usda) authoring
                       primvars:graspsense:admissible_force_n (float[], vertex, N) and
                       primvars:displayColor (vertex; blue high, red low) on /Object/Geom
        object.usda    a copy of the asset's, so the artifact stands alone
        forcemap.png   the thickness and force maps (L × A) and a rendering of the coloured mesh
Config  forcemap.* · material.* (strength_pa, brittle, safety_factor, k_m, poisson_ratio) ·
        symmetry.* (the frame, perceive's settings)

Steps (paper §III-C):
    principal_frame(mesh)          1. symmetry frame (c, e_u, e_v, e_h): stages/symmetry.py
    probe_rays(frame)              2. L × A cells, stratified probes, refined at both ends (§III-C.3)
    measure_sections(mesh, probes) 2. two-stage rays: p1, n1 from outside, then along -n1 to p2
    cell_thickness(...)            2. probes → raw map (L, A), handles and holes discarded
    thickness_field(raw)           2. completion + smoothing → T (L, A)
    admissible_force(T, ...)       4. F = min((C σ_eff t² + Σ b_s(l))·k_m, F_clamp)
    project_to_vertices(F, ...)    5. bilinear in (height, angle) → (V,) newtons
``read_vertex_forces(path)`` is how select and grip read the force back (the one source downstream).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import symmetry
from .asset import GEOM_PRIM as GEOM_PATH   # the asset contract: the mesh prim of object.usda
from .artifact_io import load_object_glb, save_npz_deterministic, usd_mesh_points_m
from .errors import UserError, check_integer, check_positive, check_ranges
from .workflow import Context, Stage
from .zones import band_m

STAGE = Stage(name="forcemap", reads=("perceive", "asset"), config=("forcemap", "material", "symmetry"),
              code_version=4, writes=("forcemap.npz", "zones.json", "forcemap.usda", "object.usda",
                                      "forcemap.png"))

FORCE_PRIMVAR = "graspsense:admissible_force_n"
#: The copy of the asset's object.usda that forcemap.usda is layered over, in the same folder.
ASSET_LAYER = "object.usda"
_GOLDEN = 0.6180339887498949     # golden-ratio conjugate: deterministic low-discrepancy jitter


def run(ctx: Context) -> dict:
    check(ctx.cfg)
    cfg, material = ctx.cfg.forcemap, ctx.cfg.material
    mesh = load_object_glb(ctx.input("perceive", "object.glb"))
    info = json.loads(ctx.input("perceive", "object.json").read_text())
    frame = principal_frame(mesh, cfg, ctx.cfg.symmetry)
    probes = probe_rays(frame, cfg)
    sections = measure_sections(mesh, frame, probes, cfg)
    raw_m, radius_m = cell_thickness(probes, sections, cfg)
    valid = np.isfinite(raw_m)
    if not valid.any():
        raw_m = fallback_thickness(raw_m, info)
    thickness_m = thickness_field(raw_m, cfg)
    force = admissible_force(thickness_m, radius_m, frame.layer_heights_m(), material, cfg)

    points_m, _ = read_asset_mesh(ctx.input("asset", "object.usda"))
    vertex_force_n = project_to_vertices(force.force_n, frame, points_m)
    zones = zone_table(force.force_n, frame.layer_heights_m(), info.get("zones") or {})
    f_max_n = float(vertex_force_n.max())

    write_npz(ctx.out / "forcemap.npz", frame, raw_m, valid, thickness_m, radius_m, force,
              vertex_force_n)
    (ctx.out / "zones.json").write_text(json.dumps({"zones": zones, "f_max_n": f_max_n}, indent=2,
                                                   sort_keys=True))
    write_force_usda(ctx.out / "forcemap.usda", ctx.input("asset", "object.usda"), vertex_force_n, cfg,
                     color_range(force.force_n))
    write_pictures(ctx.out / "forcemap.png", mesh, frame, thickness_m, force.force_n, cfg)
    mid = mid_wall_thickness(thickness_m)
    ctx.log.info("forcemap: %d rays, mid-wall %.3f mm, F_max %.1f N", sections.rays, mid * 1e3,
                 f_max_n)
    return {"zones": {k: {n: z[n] for n in ("force_n", "min_n", "max_n")} for k, z in zones.items()},
            "f_max_n": f_max_n, "mid_wall_thickness_m": mid, "rays": int(sections.rays),
            "valid_fraction": float(valid.mean()),
            "reinforced_bands": force.bands}


def check(cfg) -> None:
    """The stage's config view (forcemap, material, symmetry) -> UserError (:func:`check_config`)."""
    check_config(cfg.forcemap, cfg.material)
    symmetry.check_config(cfg.symmetry)


def check_config(cfg, material) -> None:
    """Bad settings → UserError naming the key and what was expected."""
    from omegaconf import OmegaConf

    for key, least in (("layers", 4), ("angles", 8), ("probes_per_layer", 1), ("edge.sublayers", 1),
                       ("edge.angle_factor", 1), ("section.max_skins", 1), ("smoothing.angle_median_bins", 1),
                       ("smoothing.height_fill_layers", 0), ("picture.dpi", 1), ("picture.view_pixels", 1)):
        check_integer(f"forcemap.{key}", OmegaConf.select(cfg, key), least)
    edge = cfg.edge.layers
    if not isinstance(edge, int) or edge < 0 or 2 * edge > cfg.layers:
        raise UserError(f"forcemap.edge.layers={edge}: expected an integer in [0, layers/2]")
    for key in ("strength_pa", "safety_factor", "k_m"):
        check_positive(f"material.{key}", material[key])
    for key in ("f_clamp_n", "solid_thickness_cap_m", "plate_coefficient"):
        check_positive(f"forcemap.{key}", cfg[key])
    if not -1.0 < float(material.poisson_ratio) <= 0.5:
        raise UserError(f"material.poisson_ratio={material.poisson_ratio}: expected a number in (-1, 0.5]")
    check_ranges(cfg, "forcemap", positive=("ray_offset_rel", "reinforcement.ratio", "reinforcement.width_factor"),
                 non_negative=("reinforcement.gain", "occluder_radius_tol", "ray_margin_rel", "section.gap_max_m",
                               "reinforcement.plateau_tol"),
                 finite=("picture.view_elevation_deg",))
    import matplotlib

    if str(cfg.colormap) not in matplotlib.colormaps:
        raise UserError(f"forcemap.colormap={cfg.colormap}: expected a matplotlib colormap name (e.g. RdYlBu)")


# --------------------------------------------------------------------------------------------
# 1. Principal frame
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Frame:
    """Object frame of the force map: x = c + u·e_u + v·e_v + w·e_h.

    center_m (3,), axes (3, 3) rows e_u, e_v, e_h (right-handed), w_min_m / w_max_m the surface's
    extent along e_h, r_max_m the largest distance of a vertex from the axis, layers L, angles A.
    """

    center_m: np.ndarray
    axes: np.ndarray
    w_min_m: float
    w_max_m: float
    r_max_m: float
    layers: int
    angles: int

    @property
    def height_m(self) -> float:
        return self.w_max_m - self.w_min_m

    @property
    def layer_step_m(self) -> float:
        return self.height_m / self.layers

    def layer_heights_m(self) -> np.ndarray:
        """(L,) centre height of each layer above the lowest point, metres."""
        return (np.arange(self.layers) + 0.5) * self.layer_step_m

    def bin_angles_rad(self) -> np.ndarray:
        """(A,) centre angle of each angular bin from e_u towards e_v, radians."""
        return (np.arange(self.angles) + 0.5) * 2 * np.pi / self.angles

    def cylindrical(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(height above the lowest point (N,), angle in [0, 2π) (N,), radius (N,)), metres/rad."""
        local = (np.asarray(points_m, float) - self.center_m) @ self.axes.T
        angle = np.mod(np.arctan2(local[:, 1], local[:, 0]), 2 * np.pi)
        return local[:, 2] - self.w_min_m, angle, np.hypot(local[:, 0], local[:, 1])

    def world(self, height_m, angle_rad, radius_m) -> np.ndarray:
        """Points (N, 3) from cylindrical coordinates (inverse of ``cylindrical``)."""
        height_m, angle_rad, radius_m = np.broadcast_arrays(height_m, angle_rad, radius_m)
        local = np.stack([radius_m * np.cos(angle_rad), radius_m * np.sin(angle_rad),
                          height_m + self.w_min_m], axis=-1)
        return self.center_m + local @ self.axes

    def radial(self, angle_rad) -> np.ndarray:
        """Unit outward radial directions (N, 3) at the given angles."""
        angle_rad = np.asarray(angle_rad, float)
        return np.cos(angle_rad)[:, None] * self.axes[0] + np.sin(angle_rad)[:, None] * self.axes[1]


def principal_frame(mesh, cfg, symmetry_cfg) -> Frame:
    """The force map's frame (paper §III-C.1): the surface's symmetry-axis frame (DESIGN §6).

    stages/symmetry.py: e_h the principal axis of the exact surface moments whose moment stands
    apart (or a principal axis clearly rounder than it: a mug's handle can tilt the moments),
    refitted through robust circle centres per height slice, oriented so the open (or top) end
    is +e_h; e_u the in-plane direction of largest spread (a handle on +e_u). The settings are
    perceive's (the ``symmetry`` node), so on perceive's output the frame is perceive's object
    frame; ``cfg`` (forcemap) gives the layers and angles of the map.
    """
    sym = symmetry.symmetry_frame(mesh, *symmetry.frame_settings(symmetry_cfg))
    origin, e_h = sym.origin_m, sym.axes[2]
    rel = np.asarray(mesh.vertices, float) - origin
    w = rel @ e_h
    radius = np.linalg.norm(rel - np.outer(w, e_h), axis=1)
    return Frame(center_m=origin, axes=sym.axes, w_min_m=float(w.min()), w_max_m=float(w.max()),
                 r_max_m=float(radius.max()), layers=int(cfg.layers), angles=int(cfg.angles))


# --------------------------------------------------------------------------------------------
# 2. Two-stage raycasting
# --------------------------------------------------------------------------------------------

def _intersector(mesh):
    """The embree ray structure of a mesh: trimesh's own ``mesh.ray`` (cached on the mesh, so the
    frame's open-end rays and the sections share one structure)."""
    import trimesh

    if not trimesh.ray.has_embree:
        raise RuntimeError("forcemap needs embree (pip install embreex): trimesh.ray.has_embree is "
                           "False and the pure-Python ray tracer is ~300× slower (DESIGN §5)")
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    if not isinstance(mesh.ray, RayMeshIntersector):
        raise RuntimeError(f"forcemap needs embree rays, trimesh gave {type(mesh.ray).__name__}")
    return mesh.ray


def _first_hit(mesh, origins: np.ndarray, directions: np.ndarray):
    """First hit of each ray: (face index (N,) int, -1 = miss; distance (N,) m, nan = miss).

    Embree finds the face (float32); the distance is recomputed in float64 from its plane.
    """
    face = np.asarray(_intersector(mesh).intersects_first(origins, directions), dtype=np.int64)
    dist = np.full(len(origins), np.nan)
    hit = face >= 0
    if hit.any():
        normal = mesh.face_normals[face[hit]]
        p0 = mesh.triangles[face[hit], 0]
        denom = np.einsum("ij,ij->i", normal, directions[hit])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", normal, p0 - origins[hit]) / denom
        dist[hit] = np.where(np.isfinite(t), np.maximum(t, 0.0), np.nan)
    face[~np.isfinite(dist)] = -1
    return face, dist


@dataclass
class Probes:
    """The probe rays' cells and sub-sample positions (N rays).

    layer (N,), bin (N,) the cell; sub (N,) the height sub-sample within the cell (0..S-1);
    height_m (N,) above the lowest point; angle_rad (N,); frame.
    """

    layer: np.ndarray
    bin: np.ndarray
    sub: np.ndarray
    height_m: np.ndarray
    angle_rad: np.ndarray
    frame: Frame


def probe_rays(frame: Frame, cfg) -> Probes:
    """Stratified probes per cell: P heights × 1 angle inside, S heights × 2 angles at the ends.

    Heights are stratified within the cell with a golden-ratio shift per angle (jitter that is
    deterministic and identical for a rotated copy); the edge layers (paper §III-C.3) get more
    sub-layers and a doubled angular resolution.
    """
    L, A, E = frame.layers, frame.angles, int(cfg.edge.layers)
    edge = np.zeros(L, bool)
    edge[:E] = True
    edge[L - E:] = True
    parts = []
    for is_edge, n_sub, n_ang in ((False, int(cfg.probes_per_layer), 1),
                                  (True, int(cfg.edge.sublayers), int(cfg.edge.angle_factor))):
        layers = np.flatnonzero(edge == is_edge)
        if len(layers) == 0:
            continue
        lay, sub, ang = np.meshgrid(layers, np.arange(n_sub), np.arange(A * n_ang), indexing="ij")
        lay, sub, ang = lay.ravel(), sub.ravel(), ang.ravel()
        jitter = np.mod(0.5 + (ang + sub * A * n_ang) * _GOLDEN, 1.0)
        height = (lay + (sub + jitter) / n_sub) * frame.layer_step_m
        angle = (ang + 0.5) * 2 * np.pi / (A * n_ang)
        parts.append((lay, ang // n_ang, sub, height, angle))
    lay, bins, sub, height, angle = (np.concatenate(x) for x in zip(*parts))
    return Probes(layer=lay, bin=bins, sub=sub, height_m=height, angle_rad=angle, frame=frame)


@dataclass
class Sections:
    """What the rays found per probe (N): outer point radius, section thickness along -n1.

    outer_radius_m (N,) nan = miss; thickness_m (N,) equivalent solid thickness of the section
    along the normal, nan = no valid section; rays = rays cast in all.
    """

    outer_radius_m: np.ndarray
    thickness_m: np.ndarray
    rays: int


def measure_sections(mesh, frame: Frame, probes: Probes, cfg) -> Sections:
    """Two-stage raycasting (paper §III-C.2), thickness along the surface normal (DESIGN §6).

    1. From outside, inward towards the axis: first hit p1 with outward normal n1 (a hit from the
       material side, i.e. through a hole, is discarded).
    2. From p1 along -n1 through the material to the exit p2 (the paper casts along the in-plane
       projection of n1, which overstates the thickness of a sloped wall by 1/cos of its slope).
       Further entries within ``section.gap_max_m`` (a rolled bead's hollow, a folded skirt) join
       the section, up to ``section.max_skins`` layers; the section's equivalent solid thickness
       (same bending section modulus) is its thickness, capped at ``solid_thickness_cap_m``.
    """
    eps = float(cfg.ray_offset_rel) * float(mesh.scale)
    outward = frame.radial(probes.angle_rad)
    r_far = frame.r_max_m + float(cfg.ray_margin_rel) * float(mesh.scale)
    origins = frame.world(probes.height_m, probes.angle_rad, r_far)
    face, dist = _first_hit(mesh, origins, -outward)
    rays = len(origins)
    normals = np.asarray(mesh.face_normals, float) * _winding_sign(mesh, face, -outward)
    n = len(origins)
    outer_radius = np.full(n, np.nan)
    thickness = np.full(n, np.nan)

    hit = np.flatnonzero(face >= 0)
    n1 = normals[face[hit]]
    front = np.einsum("ij,ij->i", n1, -outward[hit]) < 0        # the ray meets the outside
    hit, n1 = hit[front], n1[front]
    p1 = origins[hit] - outward[hit] * dist[hit, None]
    outer_radius[hit] = frame.cylindrical(p1)[2]

    begin, end, rays_chord = section_layers(mesh, normals, p1, -n1, eps, cfg)
    t_eq = equivalent_thickness(begin, end)
    thickness[hit] = np.minimum(t_eq, float(cfg.solid_thickness_cap_m))
    rays += rays_chord
    return Sections(outer_radius_m=outer_radius, thickness_m=thickness, rays=rays)


def section_layers(mesh, normals: np.ndarray, start_m: np.ndarray, direction: np.ndarray,
                   eps: float, cfg) -> tuple[np.ndarray, np.ndarray, int]:
    """Material layers along a chord from the outer point p1 (paper's second ray, along -n1).

    start_m (M, 3) the outer points, direction (M, 3) unit, into the material. Alternately finds
    the exit of the current layer (a face seen from inside) and the next entry (a face seen from
    outside) within ``section.gap_max_m``, up to ``section.max_skins`` layers.
    Returns begin, end (M, K) depth of each layer along the chord, metres (nan = absent), rays.
    """
    m, k_max = len(start_m), int(cfg.section.max_skins)
    begin = np.full((m, k_max), np.nan)
    end = np.full((m, k_max), np.nan)
    depth = np.zeros(m)
    alive = np.arange(m)
    rays = 0
    for k in range(k_max):
        if k > 0:                                   # the next entry, if close enough
            face, dist = _first_hit(mesh, start_m[alive] + direction[alive] * (depth[alive] + eps)[:, None],
                                    direction[alive])
            rays += len(alive)
            ok = (face >= 0) & (dist + eps <= float(cfg.section.gap_max_m))
            ok[ok] &= np.einsum("ij,ij->i", normals[face[ok]], direction[alive][ok]) < 0
            alive = alive[ok]
            depth[alive] += (dist[ok] + eps)
        face, dist = _first_hit(mesh, start_m[alive] + direction[alive] * (depth[alive] + eps)[:, None],
                                direction[alive])
        rays += len(alive)
        ok = face >= 0                              # the exit: a face seen from the material side
        ok[ok] &= np.einsum("ij,ij->i", normals[face[ok]], direction[alive][ok]) > 0
        alive, dist = alive[ok], dist[ok]
        begin[alive, k] = depth[alive]
        depth[alive] += dist + eps
        end[alive, k] = depth[alive]
        if len(alive) == 0:
            break
    return begin, end, rays


def _winding_sign(mesh, face: np.ndarray, directions: np.ndarray) -> float:
    """-1 if the mesh is wound inside out (most rays from outside meet back faces), else +1."""
    hit = face >= 0
    if not hit.any():
        return 1.0
    facing = np.einsum("ij,ij->i", mesh.face_normals[face[hit]], directions[hit])
    return -1.0 if np.mean(facing > 0) > 0.5 else 1.0


def equivalent_thickness(begin: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Solid thickness with the same bending section modulus as a layered section.

    begin, end: (N, K) depth of each material layer along the normal from the outer surface,
    metres (nan = absent). Per unit width: I = Σ [t_k³/12 + t_k (m_k - ȳ)²] about the centroid
    ȳ, Z = I / c with c the farther fibre, t_eq = sqrt(6 Z): t for one layer, between Σ t_k and
    the overall depth for several (a hollow rolled bead counts nearly as its diameter).
    Returns (N,) metres, nan where not even the first layer was found.
    """
    present = np.isfinite(begin) & np.isfinite(end)
    t = np.where(present, end - begin, 0.0)
    mid = np.where(present, 0.5 * (begin + end), 0.0)
    total = t.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = (t * mid).sum(axis=1) / total
        inertia = (t ** 3 / 12 + t * (mid - centroid[:, None]) ** 2).sum(axis=1)
        outer = np.where(present, end, 0.0).max(axis=1)
        t_eq = np.sqrt(6 * inertia / np.maximum(centroid, outer - centroid))
    t_eq[~present[:, 0]] = np.nan
    return t_eq


def cell_thickness(probes: Probes, sections: Sections, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Probes → raw thickness map (L, A) and outer radius (L, A), metres (nan = empty cell).

    Occluders and holes: a probe whose outer radius differs from the circular running median of
    its row (same layer and sub-layer) by more than ``occluder_radius_tol`` is discarded (a handle
    in front of the body, a ray through a hole). Per cell: the median over its angular probes,
    then the maximum over its height sub-samples — the strongest section inside the cell's height
    (a base disc or a bead thinner than a layer still counts); spurious single-angle values are
    removed later by the angular median of ``thickness_field``.
    """
    from scipy.ndimage import median_filter

    f = probes.frame
    L, A = f.layers, f.angles
    raw = np.full((L, A), np.nan)
    radius = np.full((L, A), np.nan)
    thickness = sections.thickness_m.copy()
    window = int(cfg.smoothing.angle_median_bins)
    order = np.lexsort((probes.angle_rad, probes.sub, probes.layer))   # rows of equal (layer, sub)
    lay, sub = probes.layer[order], probes.sub[order]
    row_start = np.flatnonzero(np.r_[True, (np.diff(lay) != 0) | (np.diff(sub) != 0)])
    row_len = np.diff(np.r_[row_start, len(order)])
    for length in np.unique(row_len):                 # rows of equal length, filtered together
        rows = row_start[row_len == length]
        idx = order[rows[:, None] + np.arange(length)]          # (R, length)
        r = sections.outer_radius_m[idx]
        step = max(1, length // A)                              # angular probes per bin
        med = _nan_circular_median(r, window * step, median_filter)
        bad = np.abs(r - med) > float(cfg.occluder_radius_tol) * med
        t = thickness[idx]
        t[bad | ~np.isfinite(r)] = np.nan
        # (R, A, step): median over the angular probes of each bin
        t_bin = _nanmedian(t.reshape(len(rows), A, step), axis=2)
        r_bin = _nanmedian(np.where(bad, np.nan, r).reshape(len(rows), A, step), axis=2)
        layers = lay[rows]
        for k, layer in enumerate(layers):
            raw[layer] = np.fmax(raw[layer], t_bin[k])
            radius[layer] = np.fmax(radius[layer], r_bin[k])
    return raw, radius


def _nanmedian(x: np.ndarray, axis: int) -> np.ndarray:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(x, axis=axis)


def _nan_circular_median(x: np.ndarray, window: int, median_filter) -> np.ndarray:
    """Running median along the last axis, circular, ignoring nan (filled from the row's median)."""
    row_median = _nanmedian(x, axis=1)[:, None]
    filled = np.where(np.isfinite(x), x, np.where(np.isfinite(row_median), row_median, 0.0))
    return median_filter(filled, size=(1, max(1, window)), mode="wrap")


def fallback_thickness(raw_m: np.ndarray, info: dict) -> np.ndarray:
    """No section could be measured at all: use perceive's wall prior. (An open single-sheet
    surface does not get here: its second rays run on to the far wall, so it measures as a thick
    solid; perceive closes open meshes into walls before, ``object.wall_thickness_m``.)"""
    prior = info.get("wall_thickness_m")
    if not prior:
        raise UserError("object.glb: no wall thickness could be measured (expected a closed surface "
                        "with material between its outer and inner side, or object.json "
                        "wall_thickness_m)")
    return np.full_like(raw_m, float(prior))


def thickness_field(raw_m: np.ndarray, cfg) -> np.ndarray:
    """Completion and smoothing of the raw map (L, A) into the stable field T (L, A), metres.

    1. Empty cells: circular linear interpolation along angle within the layer; empty layers
       from the nearest measured layers along height.
    2. Along angle: circular median (``smoothing.angle_median_bins``) — rejects what only a few
       bins see (debris inside, a handle, a hole) and keeps what goes round (a bead, a base).
    3. Along height: dips at most ``smoothing.height_fill_layers`` thin with thicker layers on
       both sides are raised to the lower of the two (missed rays); the ends are left alone.
    """
    from scipy.ndimage import median_filter

    t = _complete(raw_m)
    t = median_filter(t, size=(1, int(cfg.smoothing.angle_median_bins)), mode="wrap")
    k = int(cfg.smoothing.height_fill_layers)
    if k > 0 and len(t) > 2:
        L = len(t)
        filled = t.copy()
        for layer in range(1, L - 1):
            below = t[max(0, layer - k):layer].max(axis=0)
            above = t[layer + 1:min(L, layer + 1 + k)].max(axis=0)
            filled[layer] = np.maximum(t[layer], np.minimum(below, above))
        t = filled
    return t


def _complete(raw_m: np.ndarray) -> np.ndarray:
    """Fill nan cells: along angle (circular) per layer, then along height. (L, A)."""
    L, A = raw_m.shape
    t = raw_m.copy()
    bins = np.arange(A)
    measured = np.isfinite(t).any(axis=1)
    for layer in np.flatnonzero(measured):
        ok = np.isfinite(t[layer])
        if not ok.all():
            xs = bins[ok]
            t[layer] = np.interp(bins, np.r_[xs - A, xs, xs + A], np.tile(t[layer, ok], 3))
    if not measured.all():
        rows = np.flatnonzero(measured)
        for a in range(A):
            t[:, a] = np.interp(np.arange(L), rows, t[rows, a])
    return t


# --------------------------------------------------------------------------------------------
# 4. Admissible force
# --------------------------------------------------------------------------------------------

@dataclass
class Force:
    """force_n (L, A) the map; base_force_n (L, A) the plate term; bonus_n (L,) Σ_s b_s(l) before
    k_m; bands [{z_min_m, z_max_m, force_n}] the reinforced layer bands (S)."""

    force_n: np.ndarray
    base_force_n: np.ndarray
    bonus_n: np.ndarray
    bands: list


def effective_strength_pa(material) -> float:
    """σ_eff: the bending strength, divided by the safety factor for brittle materials (DESIGN §6)."""
    strength = float(material.strength_pa)
    return strength / float(material.safety_factor) if bool(material.brittle) else strength


def base_force(thickness_m: np.ndarray, material, cfg) -> np.ndarray:
    """F_base = C·σ_eff·t² (plate under a patch load, DESIGN §6). (L, A) newtons."""
    return float(cfg.plate_coefficient) * effective_strength_pa(material) * thickness_m ** 2


def reinforcement_bonus(base_n: np.ndarray, thickness_m: np.ndarray, radius_m: np.ndarray,
                        heights_m: np.ndarray, material, cfg) -> tuple[np.ndarray, list]:
    """Σ_s b_s(l): the Gaussian vertical bonus that reinforced layers lend their neighbours.

    Per-layer field F̄(l) = the angular median of F_base. Reinforced bands S: runs of layers with
    F̄ ≥ ratio × median_l F̄ (local maxima standing above the typical wall); a band's core = its
    layers within plateau_tol of its peak F_s. A layer l at distance d from the core gets
        b_s(l) = min(F_s - F̄(l), gain · F̄(l))₊ · exp(-d² / 2σ_l²),
        σ_l = width_factor · sqrt(R_l t_l) / (3(1-ν²))^¼
    σ_l is the bending length over which a ring stiffener supports a shell of radius R_l and
    thickness t_l; next to the band the wall is held like a clamped plate edge, so it gains at
    most ``gain`` × its own plate force (never the band's strength: a solid base 4 mm away does not
    make a 0.4 mm wall carry hundreds of newtons), and never more than up to the band's peak; the
    bands' bonuses together are capped at ``gain`` × F̄(l) too.
    Everything comes from the measured field: no zone label enters.
    Returns (bonus (L,) newtons, bands [{z_min_m, z_max_m, force_n}]).
    """
    r = cfg.reinforcement
    layer_force = _nanmedian(base_n, axis=1)
    layer_t = _nanmedian(thickness_m, axis=1)
    layer_r = _nanmedian(radius_m, axis=1)
    layer_r = np.where(np.isfinite(layer_r), layer_r, np.nanmedian(layer_r))
    reference = float(np.median(layer_force))
    strong = layer_force >= float(r.ratio) * reference
    nu = float(material.poisson_ratio)
    sigma = float(r.width_factor) * np.sqrt(layer_r * layer_t) / (3 * (1 - nu ** 2)) ** 0.25
    bonus = np.zeros(len(layer_force))
    bands = []
    edges = np.flatnonzero(np.diff(np.r_[0, strong.astype(int), 0]))
    for first, stop in zip(edges[::2], edges[1::2]):
        peak = float(layer_force[first:stop].max())
        core = first + np.flatnonzero(layer_force[first:stop] >= (1 - float(r.plateau_tol)) * peak)
        d = np.abs(heights_m[:, None] - heights_m[core][None, :]).min(axis=1)
        step_up = np.clip(peak - layer_force, 0, float(r.gain) * layer_force)
        bonus += step_up * np.exp(-0.5 * (d / sigma) ** 2)
        step = heights_m[1] - heights_m[0] if len(heights_m) > 1 else 0.0
        bands.append({"z_min_m": float(heights_m[first] - step / 2),
                      "z_max_m": float(heights_m[stop - 1] + step / 2), "force_n": peak})
    # the cap holds for the sum too: a wall between two bands is not held more than by one
    return np.fmin(bonus, float(r.gain) * layer_force), bands


def admissible_force(thickness_m: np.ndarray, radius_m: np.ndarray, heights_m: np.ndarray,
                     material, cfg) -> Force:
    """F(l, a) = min((F_base(l, a) + Σ_s b_s(l))·k_m, F_clamp) (paper §III-C.4). (L, A) newtons."""
    base = base_force(thickness_m, material, cfg)
    bonus, bands = reinforcement_bonus(base, thickness_m, radius_m, heights_m, material, cfg)
    force = np.minimum((base + bonus[:, None]) * float(material.k_m), float(cfg.f_clamp_n))
    return Force(force_n=force, base_force_n=base, bonus_n=bonus, bands=bands)


# --------------------------------------------------------------------------------------------
# 5. Projection, zones
# --------------------------------------------------------------------------------------------

def project_to_vertices(force_n: np.ndarray, frame: Frame, points_m: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of the (L, A) map at the vertices' (height, angle). (V,) newtons.

    Height is clamped to the first/last layer centre; angle wraps around.
    """
    L, A = force_n.shape
    height, angle, _ = frame.cylindrical(points_m)
    x = np.clip(height / frame.layer_step_m - 0.5, 0, L - 1)
    y = np.mod(angle / (2 * np.pi / A) - 0.5, A)
    x0 = np.minimum(np.floor(x).astype(int), L - 2) if L > 1 else np.zeros(len(x), int)
    y0 = np.floor(y).astype(int) % A
    fx, fy = x - x0, y - np.floor(y)
    x1, y1 = np.minimum(x0 + 1, L - 1), (y0 + 1) % A
    return ((1 - fx) * (1 - fy) * force_n[x0, y0] + (1 - fx) * fy * force_n[x0, y1]
            + fx * (1 - fy) * force_n[x1, y0] + fx * fy * force_n[x1, y1])


def zone_table(force_n: np.ndarray, heights_m: np.ndarray, zones: dict) -> dict:
    """Per zone label: median, min, max of the map over the zone's cells (DESIGN §3).

    zones: {label: [z_min_m, z_max_m]} heights above the lowest point. A zone's cells are the
    layers whose centre lies inside it; a zone narrower than a layer takes the nearest layer.
    Aggregation only: nothing here feeds back into the force.
    """
    table = {}
    for label in sorted(zones):
        z_min, z_max = band_m(zones[label])
        if not z_max >= z_min:
            raise UserError(f"object.json zones.{label}={zones[label]}: expected [z_min_m, z_max_m]")
        cells = force_n[zone_layers(heights_m, z_min, z_max)]
        table[label] = {"force_n": float(np.median(cells)), "min_n": float(cells.min()),
                        "max_n": float(cells.max()), "z_min_m": z_min, "z_max_m": z_max}
    return table


def zone_layers(heights_m: np.ndarray, z_min_m: float, z_max_m: float) -> np.ndarray:
    """Indices of the map's layers (L,) in the zone [z_min_m, z_max_m]: those whose centre lies
    inside it, or the nearest one for a zone narrower than a layer."""
    rows = np.flatnonzero((heights_m >= z_min_m) & (heights_m <= z_max_m))
    if len(rows) == 0:
        rows = np.array([int(np.argmin(np.abs(heights_m - 0.5 * (z_min_m + z_max_m))))])
    return rows


def mid_wall_thickness(thickness_m: np.ndarray) -> float:
    """The field's angular median at the layer at the object's mid-height, metres."""
    return float(np.median(thickness_m[len(thickness_m) // 2]))


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

def write_npz(path: Path, frame: Frame, raw_m, valid, thickness_m, radius_m, force: Force,
              vertex_force_n) -> None:
    """forcemap.npz (stages/README.md), byte-deterministic (stages/artifact_io.py)."""
    save_npz_deterministic(
        path, thickness_m=thickness_m, force_n=force.force_n, height_m=frame.layer_heights_m(),
        angle_rad=frame.bin_angles_rad(), raw_thickness_m=raw_m, valid=valid, radius_m=radius_m,
        base_force_n=force.base_force_n, bonus_n=force.bonus_n, vertex_force_n=vertex_force_n,
        frame_center_m=frame.center_m, frame_axes=frame.axes)


def read_asset_mesh(usda_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points (V, 3) float64 and triangles (F, 3) int64 of /Object/Geom in a USD file."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(usda_path))
    if stage is None:
        raise UserError(f"{usda_path}: not a readable USD layer")
    return _mesh_arrays(stage, usda_path)[:2]


def _mesh_arrays(stage, path) -> tuple[np.ndarray, np.ndarray, object]:
    """(points (V, 3) in the /Object frame, triangles (F, 3), the Geom prim) of a composed stage."""
    from pxr import UsdGeom

    prim = stage.GetPrimAtPath(GEOM_PATH)
    if not prim or not prim.IsA(UsdGeom.Mesh):
        raise UserError(f"{path}: expected a Mesh at {GEOM_PATH} (asset contract, stages/README.md)")
    mesh = UsdGeom.Mesh(prim)
    root = stage.GetPrimAtPath("/Object")
    points = usd_mesh_points_m(prim, root if root and root.IsA(UsdGeom.Xformable) else None)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int64)
    return points, _triangulate(counts, indices), prim


def _triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Fan-triangulate USD polygons: (F, 3) int64."""
    if len(counts) and np.all(counts == 3):
        return indices.reshape(-1, 3)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    tris = [[indices[s], indices[s + k], indices[s + k + 1]]
            for s, c in zip(starts, counts) for k in range(1, c - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def force_colors(force_n: np.ndarray, cfg, log_range: tuple[float, float]) -> np.ndarray:
    """Heat-map colours (N, 3) in [0, 1] of forces (N,) N, log scale: red low, blue high
    (``colormap``) over log_range = (log10 low, log10 high), :func:`color_range` of the map."""
    import matplotlib

    low, high = log_range
    unit = (np.log10(np.maximum(force_n, 10 ** low)) - low) / (high - low)
    return np.asarray(matplotlib.colormaps[str(cfg.colormap)](np.clip(unit, 0, 1)))[:, :3]


def color_range(force_n: np.ndarray) -> tuple[float, float]:
    """(log10 low, log10 high) N: the range of the map's positive forces, one decade wide when
    flat; the vertex colours, the force-map panel and the coloured mesh of forcemap.png use it."""
    positive = force_n[force_n > 0]
    if len(positive) == 0:
        return -3.0, 0.0
    low, high = np.log10(positive.min()), np.log10(positive.max())
    return (low, high) if high - low > 1e-6 else (low - 0.5, high + 0.5)


def write_force_usda(path: Path, asset_usda: Path, vertex_force_n: np.ndarray, cfg,
                     log_range: tuple[float, float]) -> None:
    """forcemap.usda: a layer over a copy of the asset's object.usda (object.usda beside it) with
    the force and colour primvars (colours over log_range, :func:`force_colors`).

    The copy makes the artifact self-contained: the forcemap's cache key hashes the asset's
    content, not its folder, so a reused force map may belong to an asset folder that
    ``stages.clean`` has since removed (another asset key with the same bytes).
    """
    import shutil

    from pxr import Sdf, Usd, UsdGeom, Vt

    path = Path(path)
    shutil.copyfile(asset_usda, path.parent / ASSET_LAYER)
    asset_usda = path.parent / ASSET_LAYER
    path.unlink(missing_ok=True)
    layer = Sdf.Layer.CreateNew(str(path))     # relative sublayer paths resolve against its folder
    layer.subLayerPaths.append(f"./{ASSET_LAYER}")
    stage = Usd.Stage.Open(layer)
    points, _, prim = _mesh_arrays(stage, asset_usda)
    if len(points) != len(vertex_force_n):
        raise RuntimeError(f"{asset_usda}: {len(points)} points, force map for {len(vertex_force_n)}")
    root = stage.GetPrimAtPath("/Object")
    stage.SetDefaultPrim(root)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    api = UsdGeom.PrimvarsAPI(prim)
    force = api.CreatePrimvar(FORCE_PRIMVAR, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
    force.Set(Vt.FloatArray.FromNumpy(vertex_force_n.astype(np.float32)))
    prim.GetAttribute(f"primvars:{FORCE_PRIMVAR}").SetDocumentation(
        "admissible lateral contact force at each vertex, newtons (GraspSense forcemap)")
    color = UsdGeom.Gprim(prim).CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(Vt.Vec3fArray.FromNumpy(force_colors(vertex_force_n, cfg, log_range).astype(np.float32)))
    layer.Save()


def read_vertex_forces(usda_path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The force map as select and grip read it: the composed forcemap.usda.

    Returns points (V, 3) float64 metres (object frame), faces (F, 3) int64, force_n (V,) float64
    newtons — the mesh comes through the layering from the copy of the asset's object.usda.
    """
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(usda_path))
    if stage is None:
        raise UserError(f"{usda_path}: not a readable USD layer")
    points, faces, prim = _mesh_arrays(stage, usda_path)
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar(FORCE_PRIMVAR)
    if not primvar or primvar.Get() is None:
        raise UserError(f"{usda_path}: no primvars:{FORCE_PRIMVAR} on {GEOM_PATH} (expected a "
                        "forcemap.usda)")
    force = np.asarray(primvar.Get(), dtype=np.float64)
    if len(force) != len(points):
        raise UserError(f"{usda_path}: {len(force)} forces for {len(points)} points")
    bad = ~(np.isfinite(force) & (force >= 0.0))    # a NaN F_max would switch the lambda filter off
    if bad.any():
        raise UserError(f"{usda_path}: {int(bad.sum())} of {len(force)} values of primvars:{FORCE_PRIMVAR} "
                        "are not finite forces >= 0 N")
    return points, faces, force


def render_view(mesh, frame: Frame, force_n: np.ndarray, cfg) -> np.ndarray:
    """An orthographic ray-cast picture of the mesh coloured by the force map, Lambert-shaded.

    One ray per pixel along a direction tilted ``view_elevation_deg`` down from e_u's side; each
    hit is coloured by the map at its own (height, angle), as the vertex primvar samples it.
    Returns (P, P, 3) float RGB in [0, 1] (white background).
    """
    n_px = int(cfg.picture.view_pixels)
    tilt = np.radians(float(cfg.picture.view_elevation_deg))
    e_u, e_v, e_h = frame.axes
    view = -np.cos(tilt) * e_u - np.sin(tilt) * e_h          # towards the object, looking down
    up = -np.sin(tilt) * e_u + np.cos(tilt) * e_h
    right = np.cross(view, up)
    half = 0.55 * max(frame.height_m, 2 * frame.r_max_m)
    mid = frame.center_m + (0.5 * (frame.w_min_m + frame.w_max_m)) * e_h
    s = np.linspace(half, -half, n_px)
    grid_up, grid_right = np.meshgrid(s, -s, indexing="ij")
    origins = (mid - view * 2 * (half + frame.r_max_m)
               + grid_up.reshape(-1, 1) * up + grid_right.reshape(-1, 1) * right)
    face, dist = _first_hit(mesh, origins, np.tile(view, (len(origins), 1)))
    image = np.ones((n_px * n_px, 3))
    hit = face >= 0
    if hit.any():
        points = origins[hit] + view * dist[hit, None]
        colors = force_colors(project_to_vertices(force_n, frame, points), cfg, color_range(force_n))
        shade = 0.35 + 0.65 * np.abs(mesh.face_normals[face[hit]] @ view)
        image[hit] = colors * shade[:, None]
    return image.reshape(n_px, n_px, 3)


def write_pictures(path: Path, mesh, frame: Frame, thickness_m, force_n, cfg) -> None:
    """forcemap.png: thickness map, force map (L × A) and the coloured mesh (deterministic bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    low, high = color_range(force_n)
    extent = (0, 360, 0, frame.height_m * 1e3)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), dpi=int(cfg.picture.dpi))
    im = axes[0].imshow(thickness_m * 1e3, origin="lower", aspect="auto", extent=extent,
                        cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=axes[0], label="wall thickness T [mm]")
    im = axes[1].imshow(np.maximum(force_n, 10 ** low), origin="lower", aspect="auto",
                        extent=extent, cmap=str(cfg.colormap), interpolation="nearest",
                        norm=LogNorm(vmin=10 ** low, vmax=10 ** high))
    fig.colorbar(im, ax=axes[1], label="admissible force F [N]")
    for ax, title in zip(axes[:2], ("thickness field T(l, a)", "force map F(l, a)")):
        ax.set(xlabel="angle [deg]", ylabel="height [mm]", title=title)
    axes[2].imshow(render_view(mesh, frame, force_n, cfg))
    axes[2].set(title="coloured mesh (red low, blue high)")
    axes[2].axis("off")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
