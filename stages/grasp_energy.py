"""Grasp energy terms for the candidates stage (paper §III-D.2, in the manner of DexGraspNet).

E = w_fc E_fc + w_dis E_dis + w_pen E_pen + w_self E_self + w_joint E_joint + w_table E_table,
every term (B,) for a batch of B grasps, all in torch so the sum is differentiable in
(t, r6d, θ). Geometry comes from :class:`ObjectCloud`, a dense sample of the surface MuJoCo
collides (the asset stage's collision geoms, :func:`collision_cloud`) with outward normals:
distances to it are *unsigned* and normals are turned to face the query point, so a thin wall
is as correct as a thick one (no inside/outside test that a thin shell would break);
hand-object penetration is measured the other way round -- object points inside the hand's
capsules and boxes (analytic distances) -- which is exact for thin walls too.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

log = logging.getLogger("graspsense.grasp_energy")


@dataclass
class ObjectCloud:
    """Surface samples of the object, object frame: points (N,3) m, normals (N,3) unit outward;
    pen_points (M,3) m, a sparser subset probed against the hand's geoms."""

    points: Any
    normals: Any
    pen_points: Any


def collision_cloud(model, body_name: str, n_points: int, n_pen_points: int, seed: int,
                    seam_m: float, mesh=None, dtype=None, device="cpu",
                    capsule_density: float = 1.0, oversample: float = 2.0) -> ObjectCloud:
    """Surface samples of what MuJoCo collides: the object body's geoms (boxes, cylinders,
    capsules, convex meshes), object frame = the body's frame at qpos0 of ``model``.

    The asset stage grows thin walls inward (a ring of >= 2 mm boxes), so the optimiser must see
    those boxes, not the 0.4 mm mesh wall, for its distances and penetrations to be MuJoCo's.
    Points are spread over the geoms' faces in proportion to their area (seeded), n_points of them
    at that density, capsules (a rolled rim bead's torus) ``capsule_density`` times denser on top:
    at the area's ~1.5 mm spacing a 1 mm bead's nearest sample to a pad on its equator lay
    0.8-2 mm away on its underside, and its normal, turned to face the pad, 50-120 deg off the
    bead's own (plastic cup: nearest-sample normals 20 deg off in the median, 120 deg at the 90th
    percentile, at 8x 6 and 28 deg); the penetration probes (``n_pen_points``, drawn from all the
    samples) crowd onto the capsules alike. Points inside
    another geom of the body, or whose face looks into another geom within ``seam_m`` (ring
    overlaps, the faces between stacked bands, which tilted bands leave a hair apart), are
    dropped, so only the outer surface of the union remains. Normals are the geom
    faces' outward normals, or, given the object's ``mesh`` (trimesh, object frame), those of the
    nearest mesh faces: a ring of boxes has facets, grooves between neighbours and side faces
    with tangential normals, but a finger pushes along the true surface normal (mesh faces point
    out of the material: outward on the outer wall, into the cup on the inner one -- the union's
    outward side too).
    """
    import mujoco
    import torch

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(body_name).id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    frame_pos, frame_rot = data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()
    shapes = [_geom_faces(model, data, g, frame_pos, frame_rot) for g in geoms]
    areas = np.array([sum(area for _, area in faces) for faces in shapes])
    rng = np.random.default_rng(seed)
    capsule = np.array([model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in geoms])
    weights = areas * np.where(capsule, float(capsule_density), 1.0)
    total = int(round(n_points * weights.sum() / areas.sum()))
    # oversample: overlaps remove a share of the points
    counts = rng.multinomial(int(oversample * total), weights / weights.sum())
    points, normals = [], []
    for faces, count in zip(shapes, counts):
        face_area = np.array([area for _, area in faces])
        per_face = rng.multinomial(count, face_area / face_area.sum())
        for (sample, _), c in zip(faces, per_face):
            if c:
                p, n = sample(rng, c)
                points.append(p)
                normals.append(n)
    points, normals = np.concatenate(points), np.concatenate(normals)
    sdf = lambda q: np.stack([_geom_sdf(model, data, g, frame_pos, frame_rot, q) for g in geoms], axis=1)
    # on the union's surface: inside no geom, and a step seam_m out along the normal leaves
    # every geom (a face between stacked bands or ring neighbours looks into the next geom)
    outside = (sdf(points) > -1e-6).all(axis=1) & (sdf(points + seam_m * normals) > 0).all(axis=1)
    points, normals = points[outside], normals[outside]
    if len(points) < total:
        log.warning("collision cloud: %d of %d surface samples left after the overlap test "
                    "(candidates.object.oversample=%g)", len(points), total, oversample)
    keep = rng.permutation(len(points))[:total]
    points, normals = points[keep], normals[keep]
    if mesh is not None:
        _, _, faces = mesh.nearest.on_surface(points)
        normals = mesh.face_normals[faces]
    pen = points[rng.choice(len(points), size=min(n_pen_points, len(points)), replace=False)]
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype or torch.float32, device=device)
    return ObjectCloud(points=t(points), normals=t(normals), pen_points=t(pen))


def _geom_frame(data, g, frame_pos, frame_rot):
    """Geom pose in the object body's frame: (pos (3,), rot (3,3))."""
    rot = frame_rot.T @ data.geom_xmat[g].reshape(3, 3)
    return frame_rot.T @ (data.geom_xpos[g] - frame_pos), rot


def _geom_faces(model, data, g, frame_pos, frame_rot) -> list:
    """Faces of a collision geom: [(sampler(rng, n) -> (points (n,3), normals (n,3)), area m^2)]."""
    import mujoco

    pos, rot = _geom_frame(data, g, frame_pos, frame_rot)
    size, kind = model.geom_size[g], model.geom_type[g]
    to_obj = lambda p, n: (p @ rot.T + pos, n @ rot.T)
    faces = []
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        for axis in range(3):
            u, v = [k for k in range(3) if k != axis]
            for sign in (-1.0, 1.0):
                def sample(rng, n, axis=axis, u=u, v=v, sign=sign):
                    p = np.zeros((n, 3))
                    p[:, axis] = sign * size[axis]
                    p[:, u] = rng.uniform(-size[u], size[u], n)
                    p[:, v] = rng.uniform(-size[v], size[v], n)
                    normal = np.zeros((n, 3))
                    normal[:, axis] = sign
                    return to_obj(p, normal)
                faces.append((sample, 4 * size[u] * size[v]))
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER or kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        r, h = size[0], size[1]
        def side(rng, n):
            phi, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-h, h, n)
            normal = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
            return to_obj(normal * r + np.stack([0 * z, 0 * z, z], axis=1), normal)
        faces.append((side, 2 * np.pi * r * 2 * h))
        capsule = kind == mujoco.mjtGeom.mjGEOM_CAPSULE
        for sign in (-1.0, 1.0):
            def flat_cap(rng, n, sign=sign):
                rho, phi = r * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
                p = np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full(n, sign * h)], axis=1)
                return to_obj(p, np.tile([0.0, 0.0, sign], (n, 1)))
            def round_cap(rng, n, sign=sign):
                normal = rng.normal(size=(n, 3))
                normal /= np.linalg.norm(normal, axis=1, keepdims=True)
                normal[:, 2] = sign * np.abs(normal[:, 2])
                return to_obj(normal * r + np.array([0.0, 0.0, sign * h]), normal)
            faces.append((round_cap, 2 * np.pi * r * r) if capsule else (flat_cap, np.pi * r * r))
    elif kind == mujoco.mjtGeom.mjGEOM_MESH:
        hull = _mesh_hull(model, g)
        def surface(rng, n):
            import trimesh
            p, f = trimesh.sample.sample_surface(hull, n, seed=rng)
            return to_obj(p, hull.face_normals[f])
        faces.append((surface, float(hull.area)))
    else:
        raise ValueError(f"object geom {model.geom(g).name}: type {int(kind)} not supported "
                         "(expected box, cylinder, capsule or mesh)")
    return faces


def _mesh_hull(model, g):
    """The convex hull MuJoCo collides for a mesh geom, in the geom's frame (trimesh)."""
    import trimesh

    m = model.geom_dataid[g]
    vert = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
    return trimesh.convex.convex_hull(np.asarray(vert, dtype=np.float64))


def _geom_sdf(model, data, g, frame_pos, frame_rot, points) -> np.ndarray:
    """(N,) signed distance (m, negative inside) of object-frame points to one geom."""
    import mujoco

    pos, rot = _geom_frame(data, g, frame_pos, frame_rot)
    q = (points - pos) @ rot
    size, kind = model.geom_size[g], model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        d = np.abs(q) - size
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        d = np.stack([np.linalg.norm(q[:, :2], axis=1) - size[0], np.abs(q[:, 2]) - size[1]], axis=1)
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis_point = np.stack([0 * q[:, 0], 0 * q[:, 0], np.clip(q[:, 2], -size[1], size[1])], axis=1)
        return np.linalg.norm(q - axis_point, axis=1) - size[0]
    hull = _mesh_hull(model, g)  # convex: the largest plane distance (exact inside, a bound outside)
    planes = hull.face_normals
    offsets = (planes * hull.triangles[:, 0]).sum(axis=1)
    return (q @ planes.T - offsets).max(axis=1)


def nearest_surface(cloud: ObjectCloud, x, smoothing_m: float = 0.0, neighbours: int = 8):
    """Nearest surface sample to each query point.

    x (B,S,3) m -> distance (B,S) m (unsigned), point (B,S,3), normal (B,S,3) unit, turned to face x
    (the direction a finger at x pushes against, negated).

    With smoothing_m > 0 the normal is the Gaussian-weighted mean (width smoothing_m) of the
    ``neighbours`` nearest samples' normals, each turned to face x first (the two sides of a thin
    wall then agree instead of cancelling): a field that turns smoothly with x, so that E_fc's
    force balance has a gradient -- the nearest sample's normal alone is piecewise constant, and
    moving contacts around a cup could only be found by random contact switches.
    """
    import torch

    flat = x.reshape(-1, 3)
    k = max(1, int(neighbours)) if smoothing_m > 0 else 1
    with torch.no_grad():
        index = torch.cdist(flat, cloud.points).topk(k, dim=1, largest=False).indices      # (Q,k)
    rel = flat[:, None] - cloud.points[index]                                         # (Q,k,3)
    n = cloud.normals[index]
    side = torch.sign((rel * n).sum(-1, keepdim=True).detach())
    n = n * torch.where(side == 0, torch.ones_like(side), side)                       # facing x
    if k > 1:
        weight = torch.softmax(-(rel ** 2).sum(-1) / (2 * smoothing_m ** 2), dim=1)   # (Q,k)
        n = (weight[..., None] * n).sum(dim=1, keepdim=True)
        n = n / n.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    p = cloud.points[index[:, 0]].reshape(x.shape)
    return (x - p).norm(dim=-1), p, n[:, 0].reshape(x.shape)


def grasp_matrix(x, n, scale_m: float):
    """(B,6,S) wrench of a unit force along each contact normal: rows force (3) and torque / scale
    (3); x (B,S,3) m contact points, n (B,S,3) unit normals (object frame, torques about its
    origin)."""
    import torch

    return torch.cat([n, torch.cross(x, n, dim=-1) / scale_m], dim=-1).transpose(1, 2)


def contact_force_shares(x, n, scale_m: float, lower: float, upper: float):
    """(B,S) normal force magnitudes, in units of the mean contact force, that balance the grasp best.

    Minimises ||G f||² (G = :func:`grasp_matrix`) over f with Σ f = S and lower <= f_i <= upper:
    a convex QP with S variables, solved exactly by trying every active set (each f_i at its lower
    bound, its upper bound or free: 3^S equality-constrained solves in one batch, 81 for S = 4) and
    keeping the best feasible one. No gradient (the energy uses the shares as constants: by
    Danskin's theorem the minimum's gradient is the objective's at the minimiser)."""
    import itertools

    import torch

    with torch.no_grad():
        g = grasp_matrix(x, n, scale_m).double()
        b, s = g.shape[0], g.shape[2]
        q = g.transpose(1, 2) @ g + 1e-10 * torch.eye(s, dtype=g.dtype, device=g.device)   # (B,S,S)
        combos = torch.tensor(list(itertools.product((0, 1, 2), repeat=s)), device=g.device)
        free = (combos == 2).to(g.dtype)                                                   # (C,S)
        fixed = 1.0 - free
        value = torch.where(combos == 1, float(upper), float(lower)).to(g.dtype) * fixed   # (C,S)
        c = len(combos)
        a = torch.zeros(b, c, s + 1, s + 1, dtype=g.dtype, device=g.device)
        a[:, :, :s, :s] = free[None, :, :, None] * 2 * q[:, None] * free[None, :, None, :] \
            + torch.diag_embed(fixed)[None]
        a[:, :, :s, s] = free
        a[:, :, s, :s] = free
        a[:, :, s, s] = (free.sum(dim=1) == 0).to(g.dtype)       # all fixed: keep the system regular
        rhs = torch.zeros(b, c, s + 1, dtype=g.dtype, device=g.device)
        rhs[:, :, :s] = -free[None] * 2 * torch.einsum("bij,cj->bci", q, value) + value[None]
        rhs[:, :, s] = s - value.sum(dim=1)
        f = torch.linalg.solve(a, rhs)[..., :s]
        f = free[None] * f + value[None]
        feasible = ((f >= lower - 1e-7) & (f <= upper + 1e-7)).all(dim=-1) & (
            (f.sum(dim=-1) - s).abs() < 1e-6)
        objective = torch.einsum("bci,bij,bcj->bc", f, q, f).masked_fill(~feasible, float("inf"))
        best = objective.argmin(dim=1)
        return f[torch.arange(b, device=g.device), best].to(x.dtype)


def force_closure_energy(x, n, scale_m: float, force_bounds=None):
    """Differentiable force closure: the squared net wrench ||G f||² of the contact normal forces,
    (B,).

    x (B,S,3) m contact points, n (B,S,3) unit normals; torques are divided by scale_m. With
    force_bounds None every force is 1 (DexGraspNet's ||Σ n_i||² + ||Σ x_i × n_i||² / scale²):
    zero exactly when the unit normal forces and their torques balance. With force_bounds
    (lower, upper) the magnitudes are :func:`contact_force_shares` (mean 1, each within the
    bounds): zero when *some* admissible set of normal forces balances -- a thumb can press as hard
    as three fingers together, which unit forces cannot express.
    """
    f = normal_force_shares(x, n, scale_m, force_bounds)
    wrench = (grasp_matrix(x, n, scale_m) @ f.unsqueeze(-1)).squeeze(-1)
    return (wrench ** 2).sum(-1)


def normal_force_shares(x, n, scale_m: float, force_bounds=None):
    """(B,S) the contact normal force magnitudes E_fc uses (mean 1): :func:`contact_force_shares`
    within force_bounds (lower, upper), or 1 each without bounds."""
    import torch

    if force_bounds is None:
        return torch.ones(n.shape[:2], dtype=n.dtype, device=n.device)
    return contact_force_shares(x, n, scale_m, *force_bounds)


def distance_energy(distance):
    """Σ_i |d_i| over the contacts, (B,) m: contacts on the surface."""
    return distance.sum(dim=-1)


def geom_signed_distance(q_local, kind, size):
    """Signed distance of points to capsules/boxes given in their own frames.

    q_local (P,3) m, kind (P,) 0 capsule (axis z) / 1 box, size (P,3): capsule (radius, half-length,
    -), box half-sizes -> (P,) m, negative inside.
    """
    import torch

    # capsule: distance to the axis segment minus the radius
    z = q_local[:, 2].clamp(-size[:, 1], size[:, 1])
    axis_point = torch.stack([torch.zeros_like(z), torch.zeros_like(z), z], dim=-1)
    capsule = (q_local - axis_point).norm(dim=-1) - size[:, 0]
    # box: the exact box SDF
    d = q_local.abs() - size
    box = d.clamp(min=0).norm(dim=-1) + d.max(dim=-1).values.clamp(max=0)
    return torch.where(kind == 0, capsule, box)


def penetration_energy(cloud: ObjectCloud, geoms, frames, bound_m, clearance_m=0.0):
    """Object surface points inside the hand: Σ over (point, geom) of max(0, clearance - sd), (B,) m.

    clearance_m > 0 keeps the surface that far off the hand's geoms, so that contacts rest just at
    the surface instead of a penetration balancing the distance term; a (G,) tensor gives each
    geom its own (links that should not touch the object keep further off).

    Only point-geom pairs within the geom's bounding sphere (+ bound_m) are evaluated (a pre-filter
    without gradient; the distance itself is differentiable), which keeps it ~10x cheaper than all
    points against all geoms. Along a capsule's sides and a box's faces the sphere reaches well past
    any clearance; at a capsule's ends and a box's corners only bound_m past the surface, so there a
    clearance above bound_m is enforced up to bound_m (the default 5 mm link clearance: 4 mm).
    Measured (session 13): a pre-filter that reaches every clearance (radius + clearance + bound)
    made the stability benchmark worse (cups, seeds 0-2: the top 5 by U held 57% against 80%, ours
    held in 1 of 6 runs against 5), with the clearances tuned as they are; it is left as it is.
    geoms: shadow_hand.HandGeoms; frames: HandKinematics.forward output.
    Returns (energy (B,), deepest penetration (B,) m).
    """
    import torch

    rots, poss = frames
    g_rot = rots[:, geoms.body] @ geoms.rot                                   # (B,G,3,3)
    g_pos = poss[:, geoms.body] + (rots[:, geoms.body] @ geoms.pos.unsqueeze(-1)).squeeze(-1)
    radius = torch.where(geoms.kind == 0, geoms.size[:, 0] + geoms.size[:, 1], geoms.size.norm(dim=-1))
    with torch.no_grad():
        near = torch.cdist(g_pos.reshape(-1, 3), cloud.pen_points).reshape(
            g_pos.shape[0], g_pos.shape[1], -1) < (radius[None, :, None] + bound_m)
        b, g, p = near.nonzero(as_tuple=True)
    batch = g_pos.shape[0]
    if b.numel() == 0:
        zero = g_pos.sum(dim=(1, 2)) * 0.0
        return zero, zero.detach()
    q = cloud.pen_points[p] - g_pos[b, g]
    q_local = (g_rot[b, g].transpose(-1, -2) @ q.unsqueeze(-1)).squeeze(-1)
    sd = geom_signed_distance(q_local, geoms.kind[g], geoms.size[g])
    clearance = clearance_m[g] if hasattr(clearance_m, "shape") else clearance_m
    depth = (clearance - sd).clamp(min=0)
    energy = torch.zeros(batch, dtype=depth.dtype, device=depth.device).index_add(0, b, depth)
    deepest = torch.zeros(batch, dtype=depth.dtype, device=depth.device).scatter_reduce(
        0, b, (-sd.detach()).clamp(min=0), reduce="amax")
    return energy, deepest


def self_penetration_energy(spheres_world, radius, pairs):
    """Σ over sphere pairs on different fingers of max(0, r_i + r_j - d_ij), (B,) m.

    spheres_world (B,P,3) m, radius (P,) m, pairs (2,Q) long: the sphere pairs that may not overlap.
    """
    i, j = pairs
    d = (spheres_world[:, i] - spheres_world[:, j]).norm(dim=-1)
    return (radius[i] + radius[j] - d).clamp(min=0).sum(dim=-1)


def table_energy(spheres_world, radius, table_z_m: float):
    """Σ over the hand's keypoint spheres of max(0, r - (z - table_z)), (B,) m: the hand stays
    above the table the object stands on."""
    return (radius - (spheres_world[..., 2] - table_z_m)).clamp(min=0).sum(dim=-1)


def joint_limit_energy(theta, lower, upper):
    """Σ_j max(0, θ_j - upper_j) + max(0, lower_j - θ_j), (B,) rad."""
    return (theta - upper).clamp(min=0).sum(-1) + (lower - theta).clamp(min=0).sum(-1)
