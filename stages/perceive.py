"""Perceive: the object's watertight surface in the object frame (paper §III-B, DESIGN §1, §6).

Three sources, chosen by ``object.kind``:

- ``parametric``: a built-in model at real dimensions (paper cup, plastic cup, glass goblet),
  revolved from its meridian section (stages/objects.py), outer and inner walls;
- ``mesh``: a user's mesh file (anything trimesh reads) cleaned like a scan, its units detected
  when ``object.scale`` is not given, turned so that its symmetry axis is z (``object.up``
  overrides the direction) through the body's axis, base at z = 0, open end up;
- ``image``: a side view + mask (or a prompt point segmented with GrabCut): an axisymmetric vessel
  revolved from the silhouette, scaled by ``object.height_m``, walls from the prior
  ``object.wall_thickness_m``. (The paper's YOLO-World/SAM/SAM3D front end needs weights that
  cannot ship here: a user who has them passes its mask or mesh in.)

Reads   user files: object.path (mesh) · object.image, object.mask (image)
Writes  object.glb (metres, object frame) · object.json (stages/README.md) · mask.png (images)
Config  object.* · perceive.*   (never material: mass = density × volume_m3 is the asset stage's)
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import objects, symmetry
from .artifact_io import json_number
from .errors import UserError, check_bool, check_choice, check_integer, check_positive, check_ranges, setting
from .workflow import Context, Stage

log = logging.getLogger(__name__)

STAGE = Stage(name="perceive", reads=(), config=("object", "perceive", "symmetry"), code_version=4,
              writes=("object.glb", "object.json"),
              user_files=("object.path", "object.image", "object.mask"))


@dataclass
class ObjectModel:
    """A perceived object: its surface in the object frame and what object.json says about it."""

    name: str
    source: str                      # parametric | mesh | image
    vertices: np.ndarray             # (V, 3) float64, metres, object frame
    faces: np.ndarray                # (F, 3) int64
    zones: dict = field(default_factory=dict)          # {label: [z_min_m, z_max_m]}
    dimensions: dict = field(default_factory=dict)
    wall_thickness_m: float | None = None
    axisymmetric: bool = True
    profile: list | None = None      # [[z_m, r_outer_m, r_inner_m | None], ...]
    extra: dict = field(default_factory=dict)           # source-specific facts (units, frame, ...)
    mask: np.ndarray | None = None   # (H, W) bool, True: object (images only; mask.png 0/255)


def run(ctx: Context) -> dict:
    check(ctx.cfg)
    obj, params = ctx.cfg.object, ctx.cfg.perceive
    kind = str(obj.get("kind", "parametric"))
    if kind == "parametric":
        model = parametric_model(obj, params)
    elif kind == "mesh":
        model = mesh_model(obj, params, ctx.user_file("object.path"), ctx.cfg.symmetry)
    elif kind == "image":
        model = image_model(obj, params, ctx.user_file("object.image"), ctx.user_file("object.mask"))
    return write_model(model, ctx.out)


#: ``object.kind``: the sources of an object's surface.
KINDS = ("parametric", "mesh", "image")


def check(cfg) -> None:
    """The object's settings (``cfg.object``) -> UserError naming the first bad one, before any
    stage runs and without reading a file: a known kind (and built-in model), its dimensions and
    zones, the user files its source needs named (object.path; object.image with object.mask or
    object.prompt_point), a known ``object.up``. What needs the files (their contents, the mesh's
    or the silhouette's size) is checked as they are read."""
    obj = cfg.object
    kind = str(obj.get("kind", "parametric"))
    if kind not in KINDS:
        raise UserError(f"object.kind={kind}: expected parametric, mesh or image")
    if kind == "parametric" and str(obj.model) not in objects.PARAMETRIC_MODELS:
        raise UserError(f"object.model={obj.model}: expected one of "
                        f"{', '.join(sorted(objects.PARAMETRIC_MODELS))}")
    if kind == "mesh":
        if obj.get("path") is None:
            raise UserError("object.path=null: expected a mesh file (glb, obj, stl, ply, ...) "
                            "with object=mesh")
        parse_up(obj.get("up"))
    if kind == "image":
        check_image_settings(obj)
    check_dimensions(obj)
    object_zones(obj)
    check_config(cfg.perceive)
    symmetry.check_config(cfg.symmetry)


def check_config(cfg) -> None:
    """The stage's own settings (``perceive.*``) -> UserError naming the first out of its range."""
    for key, least in (("revolve.segments", 3), ("revolve.arc_segments", 1), ("image.median_rows", 1),
                       ("image.grabcut_iterations", 1), ("image.prompt_radius_px", 0)):
        check_integer(f"perceive.{key}", setting(cfg, key), least)
    _, border = flood_kernels(cfg.image)
    # the working image must have a pixel the prompt point's seeds leave background around
    check_integer("perceive.image.grabcut_max_side_px", cfg.image.grabcut_max_side_px,
                  2 * (border + int(cfg.image.prompt_radius_px)) + 1)
    check_ranges(cfg, "perceive",
                 positive=("min_size_m", "max_size_m", "revolve.meridian_step_m", "revolve.profile_step_m",
                           "mesh.typical_size_m", "mesh.min_thickness", "mesh.min_volume", "mesh.roundness_max"),
                 non_negative=("mesh.merge_tolerance", "mesh.min_component_area", "mesh.max_hole_size",
                               "image.smoothing_sigma_rows", "image.flood_tolerance"),
                 fractions=("mesh.wall_volume_tolerance", "image.rival_region_share"))
    if not float(cfg.min_size_m) < float(cfg.max_size_m):
        raise UserError(f"perceive.min_size_m={cfg.min_size_m}: expected less than perceive.max_size_m="
                        f"{cfg.max_size_m}")


def flood_kernels(cfg) -> tuple[int, int]:
    """(blur, border) px of the flood fill that seeds GrabCut: an odd blur kernel, a border >= 1."""
    blur = check_integer("perceive.image.flood_blur_px", cfg.flood_blur_px, 1)
    if blur % 2 == 0:
        raise UserError(f"perceive.image.flood_blur_px={blur}: expected an odd kernel size (px)")
    return blur, check_integer("perceive.image.border_px", cfg.border_px, 1)


def check_image_settings(obj) -> None:
    """An image object's own settings: a side view named, a mask or a prompt point to find the
    object in it, a height to scale it, hollow a bool with a cavity share in (0, 1]."""
    if obj.get("image") is None:
        raise UserError("object.image=null: expected an RGB side view of the object with object=image")
    if obj.get("mask") is None and obj.get("prompt_point") is None:
        raise UserError("object.mask=null: expected a mask file or object.prompt_point=[u,v] "
                        "(a pixel inside the object) with object=image")
    positive_m(obj, "height_m")
    check_bool("object.hollow", obj.hollow)
    if not 0.0 < check_positive("object.cavity_min_radius", obj.cavity_min_radius) <= 1.0:
        raise UserError(f"object.cavity_min_radius={obj.cavity_min_radius}: expected a share in (0, 1] "
                        "of the largest radius")


# --------------------------------------------------------------------------------------------
# Built-in parametric models
# --------------------------------------------------------------------------------------------

def parametric_model(obj, params) -> ObjectModel:
    """A built-in model revolved from its meridian (dimensions: conf/object/<name>.yaml), of a
    hand-held size (``check_size``: its meridian's largest extent, before revolving). Its
    settings are :func:`check`'s."""
    res = params.revolve
    meridian = objects.PARAMETRIC_MODELS[str(obj.model)](obj, float(res.meridian_step_m),
                                                         int(res.arc_segments))
    size_m = max(float(np.ptp(meridian[:, 1])), 2 * float(meridian[:, 0].max()))
    if "height_m" in obj:
        check_size("object.height_m", obj.height_m, size_m, params)
    else:   # a model whose height is the sum of its parts (the goblet's foot, stem and bowl)
        check_size("object", obj.name, size_m, params)
    return revolved_model(str(obj.name), "parametric", meridian, res,
                          zones=object_zones(obj),
                          wall_thickness_m=mid_wall_thickness_m(obj),
                          dimensions={k: _plain(v) for k, v in obj.items()
                                      if k.endswith("_m") or k in ("bowl_profile",)})


def mid_wall_thickness_m(obj) -> float:
    """The model's true wall thickness (along the normal) half-way up its thin wall, metres."""
    if "bowl_wall_thickness_m" in obj:
        return float(obj.bowl_wall_thickness_m)
    return (float(obj.wall_thickness_bottom_m) + float(obj.wall_thickness_top_m)) / 2


def revolved_model(name: str, source: str, meridian: np.ndarray, res, **fields) -> ObjectModel:
    """Revolve a meridian (N, 2) [r, z] m into a model, with its radius profile."""
    vertices, faces = objects.revolve(meridian, int(res.segments))
    top = float(meridian[:, 1].max())
    heights = np.arange(0.0, top, float(res.profile_step_m)) + float(res.profile_step_m) / 2
    return ObjectModel(name=name, source=source, vertices=vertices, faces=faces,
                       profile=objects.radius_profile(meridian, heights[heights < top]), **fields)


# --------------------------------------------------------------------------------------------
# User meshes: load, clean up like a scan, find the object frame, detect units
# --------------------------------------------------------------------------------------------

def mesh_model(obj, params, path: Path, symmetry_cfg) -> ObjectModel:
    """A user's mesh file in the object frame, metres (DESIGN §6); its settings are :func:`check`'s."""
    import trimesh

    vertices, faces = load_mesh(path)
    cfg = params.mesh
    mesh, cleanup = clean_mesh(trimesh.Trimesh(vertices, faces, process=False), cfg, path)
    check_not_flat(mesh, cfg, path)
    frame = object_frame(mesh, symmetry_cfg, up=obj.get("up"))
    transform, scale, units = to_object_frame(mesh, frame["transform"], params, obj.get("scale"))
    wall = None if obj.get("wall_thickness_m") is None else positive_m(obj, "wall_thickness_m")
    if not mesh.is_watertight:
        if wall is None:
            raise UserError(f"object.path={path}: the mesh is open ({cleanup['open_edges']} "
                            "boundary edges after hole filling) and encloses no volume "
                            "(expected a closed surface, or object.wall_thickness_m=... to give "
                            "its surface a wall)")
        mesh = solidify(mesh, wall, float(cfg.wall_volume_tolerance))
    elif wall is not None:
        log.warning("object.wall_thickness_m=%s: %s is closed, so it keeps its own walls", wall, path)
        wall = None
    check_volume(mesh, cfg, path)
    radial = np.linalg.norm(mesh.vertices[:, :2], axis=1)
    height = float(mesh.bounds[1, 2])
    return ObjectModel(
        name=str(obj.name), source="mesh", vertices=np.asarray(mesh.vertices),
        faces=np.asarray(mesh.faces), zones=object_zones(obj),
        dimensions={"height_m": height, "max_diameter_m": 2 * float(radial.max())},
        wall_thickness_m=wall,
        axisymmetric=bool(frame["roundness"] <= float(cfg.roundness_max)),
        extra={"units": units, "scale": scale, "up": frame["up"],
               "transform": [[float(x) for x in row] for row in transform],
               "roundness": frame["roundness"], "cleanup": cleanup})


def load_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of any mesh file trimesh reads (scenes are
    flattened with their transforms). Unreadable, empty or non-finite files: UserError."""
    import trimesh

    if path.stat().st_size == 0:
        raise UserError(f"object.path={path}: the file is empty (expected a mesh)")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for foreign or broken files
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise UserError(f"object.path={path}: cannot read a mesh ({reason}; expected a file "
                        "trimesh reads: glb, gltf, obj, stl, ply, off)") from None
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))), dtype=np.int64)
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    if len(faces) == 0 or len(vertices) == 0:
        raise UserError(f"object.path={path}: the file holds no triangles (expected a mesh "
                        "with faces, not an empty scene or a point cloud)")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.sum(~np.all(np.isfinite(vertices), axis=1)))
        raise UserError(f"object.path={path}: {bad} vertices are NaN or infinite "
                        "(expected finite coordinates)")
    return vertices, faces


def clean_mesh(mesh, cfg, path: Path):
    """Scan clean-up: merge vertices, drop degenerate and duplicate faces, keep the main body
    (components with at least ``min_component_area`` of the largest one's area), fill small
    holes, make winding consistent and normals outward.

    Returns (mesh, facts): facts counts what was removed and filled.
    """
    import trimesh

    diagonal = float(np.linalg.norm(mesh.extents))
    if diagonal <= 0:
        raise UserError(f"object.path={path}: all vertices coincide (expected a mesh with volume)")
    digits = max(0, int(np.floor(-np.log10(float(cfg.merge_tolerance) * diagonal))))
    mesh.merge_vertices(digits_vertex=digits)
    mesh.update_faces(mesh.nondegenerate_faces(height=float(cfg.merge_tolerance) * diagonal))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise UserError(f"object.path={path}: every face is degenerate (expected a mesh with volume)")

    parts = mesh.split(only_watertight=False)
    areas = np.array([p.area for p in parts])
    keep = [p for p, a in zip(parts, areas) if a >= float(cfg.min_component_area) * areas.max()]
    apart = separate_groups([p.bounds for p in keep])
    if apart > 1:   # a rigid body of bodies that do not touch: a scene, or parts shifted in export
        log.warning("object.path=%s: %d bodies kept, in %d groups that lie apart (their bounding boxes "
                    "do not meet), as one rigid object; pass a mesh of one object "
                    "(perceive.mesh.min_component_area drops bodies under that share of the largest "
                    "one's area)", path, len(keep), apart)
    mesh = trimesh.util.concatenate(keep) if len(keep) > 1 else keep[0]
    filled = fill_holes(mesh, float(cfg.max_hole_size) * diagonal)
    trimesh.repair.fix_normals(mesh, multibody=True)
    return mesh, {"components_dropped": len(parts) - len(keep), "holes_filled": filled,
                  "open_edges": len(boundary_edges(mesh))}


def separate_groups(bounds: list) -> int:
    """How many groups the parts with axis-aligned ``bounds`` (each (2, 3) m) form when parts whose
    boxes meet (transitively) are one group: 1 for one body or parts that may touch."""
    from scipy.sparse.csgraph import connected_components

    lo, hi = (np.array([b[i] for b in bounds]) for i in (0, 1))
    meet = np.all((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None]), axis=2)
    return int(connected_components(meet, directed=False)[0])


def boundary_edges(mesh) -> np.ndarray:
    """Indices into ``mesh.edges`` of the edges used by one face only (the surface's boundary)."""
    import trimesh

    return trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)


def boundary_loops(mesh) -> list[np.ndarray]:
    """Closed loops of boundary edges, each (n,) vertex indices in the faces' winding order."""
    following = {}
    for a, b in mesh.edges[boundary_edges(mesh)]:
        following.setdefault(int(a), []).append(int(b))
    loops = []
    while following:
        start = min(following)
        loop, vertex = [start], start
        while True:
            nexts = following.get(vertex)
            if not nexts:
                break
            nxt = nexts.pop()
            if not nexts:
                del following[vertex]
            if nxt == start:
                loops.append(np.array(loop))
                break
            loop.append(nxt)
            vertex = nxt
    return loops


def fill_holes(mesh, max_size_m: float) -> int:
    """Close every boundary loop smaller than ``max_size_m`` (its bounding-box diagonal) with a
    fan around its centroid, wound against the loop so the patch faces the same way as its
    neighbours. Larger openings (a cup scanned as a single sheet) stay open. Returns the count."""
    vertices, faces = list(mesh.vertices), [mesh.faces]
    filled = 0
    for loop in boundary_loops(mesh):
        points = mesh.vertices[loop]
        if len(loop) < 3 or np.linalg.norm(np.ptp(points, axis=0)) > max_size_m:
            continue
        center = len(vertices)
        vertices.append(points.mean(axis=0))
        faces.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), center)], axis=1))
        filled += 1
    if filled:
        mesh.vertices = np.asarray(vertices)
        mesh.faces = np.concatenate(faces)
    return filled


def check_not_flat(mesh, cfg, path: Path) -> None:
    """UserError when the surface has (nearly) no spread in one direction: no volume."""
    _, second = symmetry.surface_moments(mesh)
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(second), 0, None))
    if spread[0] < float(cfg.min_thickness) * spread[-1]:
        raise UserError(f"object.path={path}: the mesh is flat and encloses no volume "
                        "(expected a solid object)")


UP_AXES = {"x": 0, "y": 1, "z": 2}
#: ``object.up``: one axis letter, optionally signed ('x', '-y', '+z'; not '+-z' or '--z').
UP_PATTERN = re.compile(r"^[+-]?[xyz]$")


def parse_up(up) -> np.ndarray | None:
    """object.up ('x', '-y', '+z', ...) as a unit vector of the file's frame; None: detect."""
    if up is None:
        return None
    text = str(up).strip().lower()
    if not UP_PATTERN.match(text):
        raise UserError(f"object.up={up}: expected the file's up axis: x, y, z, -x, -y or -z")
    sign = -1.0 if text.startswith("-") else 1.0
    return sign * np.eye(3)[UP_AXES[text[-1]]]


def object_frame(mesh, symmetry_cfg, up=None) -> dict:
    """The rigid transform taking the file's frame to the object frame (DESIGN §6).

    z: the symmetry axis (stages/symmetry.py: the apart principal axis, or a clearly rounder one,
    or the file's ``up`` axis when given) through the body's axis, towards the open end; x: the
    in-plane direction of largest spread (a handle on +x), else the file's axis nearest the plane.

    Returns {"transform": (4, 4), "up": [3 floats, file frame], "roundness": float}.
    """
    frame = symmetry.symmetry_frame(mesh, *symmetry.frame_settings(symmetry_cfg), up=parse_up(up))
    return {"transform": frame.transform(), "up": [float(x) for x in frame.axes[2]],
            "roundness": frame.roundness}


def to_object_frame(mesh, frame: np.ndarray, params, scale) -> tuple[np.ndarray, float, str]:
    """Move the mesh (in place) by the rigid ``frame`` (4, 4), into metres, base at z = 0; its
    largest extent in metres must be a hand-held size (``check_size``, naming object.scale).

    Returns (transform (4, 4): file → object frame, scale: file units → m, unit name).
    """
    mesh.apply_transform(frame)
    metres, units = mesh_units(mesh, params.mesh, scale)
    check_size("object.scale", f"null (detected: {units})" if scale is None else scale,
               float(mesh.extents.max()) * metres, params)
    place = np.diag([metres, metres, metres, 1.0])
    place[2, 3] = -metres * mesh.bounds[0, 2]                           # base at z = 0
    mesh.apply_transform(place)
    return place @ frame, metres, units


def mesh_units(mesh, cfg, scale) -> tuple[float, str]:
    """File units → metres: ``object.scale`` when given (``given_scale``), else the unit of
    ``cfg.units`` that makes the largest extent closest (in log) to ``cfg.typical_size_m``
    (16 → cm, 95 → mm)."""
    units = {str(k): float(v) for k, v in cfg.units.items()}
    if scale is not None:
        return given_scale(scale, units)
    size = float(mesh.extents.max())
    name = min(units, key=lambda k: abs(np.log(size * units[k] / float(cfg.typical_size_m))))
    return units[name], name


def given_scale(scale, units: dict) -> tuple[float, str]:
    """``object.scale`` as (file units → m, unit name): a unit name of ``units`` ('mm': 0.001,
    named so) or a positive number ('given'); anything else (a list, a bool, 'inch') a UserError
    naming object.scale and the accepted values."""
    name = scale.strip() if isinstance(scale, str) else None
    if name in units:
        return units[name], name
    try:
        return check_positive("object.scale", scale), "given"   # a bool is no scale
    except UserError:
        pass
    raise UserError(f"object.scale={scale}: expected a positive number (file units → m) or a "
                    f"unit: {', '.join(units)}")


def solidify(mesh, thickness_m: float, volume_tolerance: float):
    """Give an open single-surface mesh a wall: an inner copy moved ``thickness_m`` (> 0, checked
    by the caller) against the (outward, away from the axis) vertex normals, reversed, stitched
    to it along the boundary. A wall thicker than the object is narrow folds the inner copy through
    the axis: its volume then differs from area x thickness by more than ``volume_tolerance`` (a
    share), and it is refused."""
    import trimesh

    radial = mesh.vertices.copy()
    radial[:, 2] = 0
    if np.sum(mesh.vertex_normals * radial) < 0:        # normals away from the axis
        mesh.invert()
    n = len(mesh.vertices)
    inner = mesh.vertices - thickness_m * mesh.vertex_normals
    faces = [mesh.faces, mesh.faces[:, ::-1] + n]
    for loop in boundary_loops(mesh):
        a, b = loop, np.roll(loop, -1)
        faces += [np.stack([b, a, a + n], axis=1), np.stack([b, a + n, b + n], axis=1)]
    solid = trimesh.Trimesh(np.concatenate([mesh.vertices, inner]), np.concatenate(faces),
                            process=False)
    trimesh.repair.fix_normals(solid)
    shell_m3 = float(mesh.area) * thickness_m
    if not abs(float(solid.volume) - shell_m3) <= volume_tolerance * shell_m3:
        raise UserError(f"object.wall_thickness_m={thickness_m:g}: the wall folds through itself (its volume "
                        f"{float(solid.volume):.3g} m³ against area × thickness {shell_m3:.3g} m³; expected a "
                        "wall thinner than the object is narrow)")
    return solid


def check_volume(mesh, cfg, path: Path) -> None:
    """UserError unless the mesh encloses a volume (a fraction ``min_volume`` of its box)."""
    box = float(np.prod(mesh.extents))
    if not mesh.is_watertight or box <= 0 or mesh.volume < float(cfg.min_volume) * box:
        raise UserError(f"object.path={path}: the mesh encloses no volume (volume "
                        f"{mesh.volume:.3g} m³ in a {box:.3g} m³ box; expected a closed solid)")


# --------------------------------------------------------------------------------------------
# Images: a side-view silhouette revolved into a vessel
# --------------------------------------------------------------------------------------------

def image_model(obj, params, image_path: Path, mask_path: Path | None) -> ObjectModel:
    """An axisymmetric object from a side view: mask → radius per row → revolved shell; its
    settings are :func:`check`'s (a mask file, else the prompt point segmented)."""
    image = read_image(image_path)
    if mask_path is not None:
        mask = main_region(read_mask(mask_path, image.shape[:2]), obj.get("prompt_point"),
                           float(params.image.rival_region_share))
    else:
        mask = grabcut_mask(image, obj.prompt_point, params.image)
    # GrabCut never labels its background-seeded border as object: a region that reaches it is the
    # background (a prompt point off the object, a uniform image)
    margin_px = 0 if mask_path is not None else grabcut_border_px(image.shape[:2], params.image)
    check_silhouette(mask, silhouette_source(obj, mask_path), params.image, margin_px)
    height_m = positive_m(obj, "height_m")
    pixel_m = pixel_size_m(mask, height_m)
    check_size("object.height_m", obj.height_m, pixel_m * extent_px(mask), params)
    z, radius = silhouette_profile(mask, height_m, params.image)
    outer = objects.resample_polyline(np.stack([radius, z], axis=1),
                                      float(params.revolve.meridian_step_m))
    wall = image_wall_m(obj, radius) if bool(obj.hollow) else None
    if wall is not None:
        floor_m = cavity_floor_m(z, radius, obj)
        meridian = objects.vessel_meridian(outer, wall, floor_m, key="object.wall_thickness_m")
    else:
        meridian = objects.solid_meridian(outer)
    model = revolved_model(str(obj.name), "image", meridian, params.revolve,
                           zones=object_zones(obj), wall_thickness_m=wall,
                           dimensions={"height_m": height_m,
                                       "max_diameter_m": 2 * float(radius.max()),
                                       "pixel_m": pixel_m})
    model.mask = mask
    return model


def silhouette_source(obj, mask_path: Path | None) -> str:
    """How an error about the silhouette names its input: the mask file, or the prompt point."""
    return f"object.mask={mask_path}" if mask_path is not None else f"object.prompt_point={obj.prompt_point}"


def check_silhouette(mask: np.ndarray, source: str, cfg, margin_px: int = 0) -> None:
    """UserError unless the silhouette ((H, W) bool) is an object inside the frame: more than
    ``margin_px`` clear of the image's left, right and top edges (one that touches them is cut
    off, or is the background: a white mask, a prompt point on the background or a uniform
    image), standing on the bottom edge at most, and at least ``median_rows`` rows tall (the
    radius profile's median filter)."""
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    for edge, touches in (("left", cols.min() <= margin_px), ("right", cols.max() >= w - 1 - margin_px),
                          ("top", rows.min() <= margin_px)):
        if touches:
            raise UserError(f"{source}: the object touches the image's {edge} edge (expected the whole "
                            "object inside the frame, with background round it: pad a tight crop)")
    tall = int(rows.max() - rows.min() + 1)
    if tall < int(cfg.median_rows):
        raise UserError(f"{source}: the object is {tall} px tall (expected at least "
                        f"perceive.image.median_rows={int(cfg.median_rows)} rows for its radius profile)")


def image_wall_m(obj, radius: np.ndarray) -> float:
    """The prior ``object.wall_thickness_m`` of a hollow image model: a positive length thinner
    than the silhouette's largest radius (``radius`` (n,) m), else a UserError."""
    wall = positive_m(obj, "wall_thickness_m")
    if wall >= float(radius.max()):
        raise UserError(f"object.wall_thickness_m={obj.wall_thickness_m}: expected a wall thinner "
                        f"than the silhouette's largest radius ({float(radius.max()):.4g} m)")
    return wall


def pixel_size_m(mask: np.ndarray, height_m: float) -> float:
    """Metres per pixel of a side view whose object rows (top to bottom) span ``height_m``."""
    rows = np.flatnonzero(mask.any(axis=1))
    return height_m / int(rows.max() - rows.min() + 1)


def extent_px(mask: np.ndarray) -> int:
    """The silhouette's largest extent, pixels: its rows or its columns spanned, the more."""
    rows, cols = np.nonzero(mask)
    return int(max(np.ptp(rows), np.ptp(cols))) + 1


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 BGR, or UserError."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"object.image={path}: cannot read an image (expected png, jpg, ...)")
    return image


def read_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: pixels of the mask above half its range (a 0/1 mask: its 1s), same size as the
    image, or UserError."""
    import cv2

    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise UserError(f"object.mask={path}: cannot read an image (expected a binary png)")
    if mask.shape != tuple(shape):
        raise UserError(f"object.mask={path}: the mask is {mask.shape[1]}×{mask.shape[0]} px, "
                        f"the image {shape[1]}×{shape[0]} px (expected the same size)")
    threshold = 0 if mask.max() == 1 else 127     # a 0/1 mask (segmentation tools' output) as such
    if not (mask > threshold).any():
        raise UserError(f"object.mask={path}: the mask is empty (expected white object pixels)")
    return mask > threshold


def grabcut_mask(image: np.ndarray, point, cfg) -> np.ndarray:
    """(H, W) bool: GrabCut segmentation seeded by a pixel inside the object (u = column, v = row):
    the region holding the point (:func:`main_region`), its holes filled.

    GrabCut runs on the image scaled down (area-averaged) so that its longer side is at most
    ``grabcut_max_side_px`` -- its cost grows with the pixel count (a 6000×6000 photo took 114 s
    and 7.4 GB at full size) -- and its mask is scaled back to (H, W). The pixel settings below
    are in the pixels GrabCut sees. Seeds: a disc of ``prompt_radius_px`` around the point is
    foreground; the region flood-filled from it within ``flood_tolerance`` (per channel, of the
    image smoothed by a Gaussian of ``flood_blur_px``) probable foreground, so that GrabCut's
    colour model of the object starts from the object; an image border of ``border_px``
    background; the rest probable background. OpenCV's RNG is seeded (deterministic output).
    """
    import cv2
    from scipy import ndimage

    h, w = image.shape[:2]
    u, v = prompt_pixel(point, (h, w))
    work, scale = working_image(image, int(cfg.grabcut_max_side_px))
    hw, ww = work.shape[:2]
    # the working pixel whose area holds the full-size pixel's centre (each axis its own scale)
    u, v = min(int((u + 0.5) * ww / w), ww - 1), min(int((v + 0.5) * hw / h), hw - 1)
    blur, b = flood_kernels(cfg)
    reach, inside = b + int(cfg.prompt_radius_px), min(u, v, ww - 1 - u, hw - 1 - v)
    if inside < reach:     # its foreground disc would cover the background seeds
        seen = f"{w}×{h} px image's edge" if scale == 1.0 else (
            f"edge of the {w}×{h} px image as GrabCut sees it ({ww}×{hw} px)")
        raise UserError(f"object.prompt_point={list(point)}: {inside} px from the {seen} (expected a "
                        f"pixel inside the object, at least border_px + prompt_radius_px = {reach} px "
                        "inside the frame)")
    if not np.ptp(work.reshape(-1, work.shape[-1]), axis=0).any():   # GrabCut returns its seed disc
        raise UserError(f"object.prompt_point={list(point)}: the image is one uniform colour (expected a "
                        "photo in which the object stands out from its background)")
    seeds = np.full((hw, ww), cv2.GC_PR_BGD, np.uint8)
    flood = np.zeros((hw + 2, ww + 2), np.uint8)
    tolerance = (float(cfg.flood_tolerance),) * 3
    cv2.floodFill(cv2.GaussianBlur(work, (blur, blur), 0), flood, (u, v), (0, 0, 0), tolerance,
                  tolerance, 4 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (1 << 8))
    seeds[flood[1:-1, 1:-1] > 0] = cv2.GC_PR_FGD
    seeds[:b, :], seeds[hw - b:, :], seeds[:, :b], seeds[:, ww - b:] = (cv2.GC_BGD,) * 4
    cv2.circle(seeds, (u, v), int(cfg.prompt_radius_px), int(cv2.GC_FGD), -1)
    cv2.setRNGSeed(int(cfg.seed))
    background, foreground = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.grabCut(work, seeds, None, background, foreground, int(cfg.grabcut_iterations),
                cv2.GC_INIT_WITH_MASK)
    # the region is chosen where GrabCut ran: scaled back, working pixels that touch only at a
    # corner come apart, and a choice at full size would drop the pieces
    region = main_region((seeds == cv2.GC_FGD) | (seeds == cv2.GC_PR_FGD), (u, v))
    if scale == 1.0:
        return region
    # bilinear on 0/1 then the half-way level: the full-size edge lies between the coarse pixels
    back = cv2.resize(region.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
    return ndimage.binary_fill_holes(back)


def working_image(image: np.ndarray, max_side_px: int) -> tuple[np.ndarray, float]:
    """(image scaled down by area averaging so that its longer side is at most ``max_side_px``,
    the scale <= 1 applied); the image itself and 1.0 when it is already that small."""
    import cv2

    h, w = image.shape[:2]
    scale = working_scale((h, w), max_side_px)
    if scale == 1.0:
        return image, 1.0
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA), scale


def working_scale(shape, max_side_px: int) -> float:
    """The scale <= 1 that brings an image of ``shape`` (h, w) to a longer side of at most
    ``max_side_px``."""
    return min(1.0, max_side_px / max(shape[:2]))


def grabcut_border_px(shape, cfg) -> int:
    """GrabCut's background-seeded border (``border_px`` of the pixels it sees) in the pixels of a
    full-size image of ``shape`` (h, w): a silhouette that comes this close to the edge reaches it.
    A region that reaches working pixel b scales back to an edge near b / scale - 0.5 full-size
    pixels from the image's edge, one that starts at b + 1 near (b + 1) / scale - 0.5: the
    threshold is half-way, at the centre of working pixel b."""
    border = flood_kernels(cfg)[1]
    scale = working_scale(shape, int(cfg.grabcut_max_side_px))
    return border if scale == 1.0 else int(math.floor((border + 0.5) / scale - 0.5))


def prompt_pixel(point, shape) -> tuple[int, int]:
    """``object.prompt_point`` [u, v] (column, row) as pixel indices inside an image of ``shape``
    (h, w), else a UserError."""
    h, w = shape
    try:
        u, v = (int(round(float(c))) for c in point)
    except (TypeError, ValueError):
        raise UserError(f"object.prompt_point={point}: expected [u, v] pixel coordinates") from None
    if not (0 <= u < w and 0 <= v < h):
        raise UserError(f"object.prompt_point={point}: outside the {w}×{h} px image")
    return u, v


def main_region(mask: np.ndarray, point=None, rival_share: float = 1.0) -> np.ndarray:
    """The connected region holding the prompt point (else the largest, with a warning when the
    point lies in none or another region has at least ``rival_share`` of its area), its holes
    filled."""
    import cv2
    from scipy import ndimage

    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        raise UserError("object.mask: no object pixels found (expected a white object region)")
    u, v = prompt_pixel(point, mask.shape[:2]) if point is not None else (0, 0)
    if point is not None and labels[v, u] > 0:
        return ndimage.binary_fill_holes(labels == labels[v, u])
    areas = np.bincount(labels.ravel())[1:]
    label = 1 + int(np.argmax(areas))
    rivals = int((areas >= float(rival_share) * areas.max()).sum())
    if point is not None:
        log.warning("object.prompt_point=%s lies in no region of object.mask; keeping the largest "
                    "(%d px)", list(point), areas.max())
    elif rivals > 1:    # two objects in one mask: which is meant cannot be told from size
        log.warning("object.mask: %d separate regions within %.0f%% of the largest one's area "
                    "(%d px); keeping the largest, whose topmost pixel is at row %d, column %d "
                    "(give object.prompt_point to choose)", rivals, 100 * (1 - float(rival_share)),
                    areas.max(), *np.argwhere(labels == label)[0])
    return ndimage.binary_fill_holes(labels == label)


def silhouette_profile(mask: np.ndarray, height_m: float, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Outer radius per image row of an upright side view (orthographic, square pixels).

    The axis column is the median of the rows' mid-points; each row's radius is its nearer edge's
    distance from it (a handle on one side does not widen it), median- then Gauss-smoothed over
    ``median_rows`` / ``smoothing_sigma_rows`` rows. The rows span ``height_m``.

    Returns z (n,) and r (n,) float64 metres, from z = 0 (the bottom row's lower edge) to
    z = height_m (the top row's upper edge).
    """
    from scipy import ndimage

    rows = np.flatnonzero(mask.any(axis=1))
    top, bottom = rows.min(), rows.max()
    band = mask[top:bottom + 1]
    filled = band.any(axis=1)
    left = np.where(filled, np.argmax(band, axis=1), 0).astype(float)
    right = np.where(filled, mask.shape[1] - 1 - np.argmax(band[:, ::-1], axis=1), 0).astype(float)
    axis_col = float(np.median((left + right)[filled] / 2))
    half_px = np.minimum(axis_col - left + 0.5, right + 0.5 - axis_col)
    half_px = np.where(filled, np.clip(half_px, 0, None), 0.0)
    half_px = ndimage.median_filter(half_px, size=int(cfg.median_rows), mode="nearest")
    half_px = ndimage.gaussian_filter1d(half_px, float(cfg.smoothing_sigma_rows), mode="nearest")
    pixel_m = pixel_size_m(mask, height_m)
    z_rows = (len(band) - 0.5 - np.arange(len(band))) * pixel_m       # row centres, bottom = 0
    z = np.concatenate([[0.0], z_rows[::-1], [height_m]])
    r = np.concatenate([[half_px[-1]], half_px[::-1], [half_px[0]]]) * pixel_m
    return z, np.clip(r, pixel_m / 2, None)


def cavity_floor_m(z: np.ndarray, radius: np.ndarray, obj) -> float:
    """Height of a vessel's inner floor, metres: the cavity is the run of heights, down from the
    rim, whose outer radius is at least ``cavity_min_radius`` of the largest; its floor lies at
    the run's lower end, at least ``bottom_thickness_m`` (a positive length) above the base."""
    wide = radius >= float(obj.cavity_min_radius) * radius.max()
    lowest = len(wide) - 1
    while lowest > 0 and wide[lowest - 1]:
        lowest -= 1
    return max(float(z[lowest]), positive_m(obj, "bottom_thickness_m"))


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------

def write_model(model: ObjectModel, out: Path) -> dict:
    """Write object.glb, object.json (and mask.png); return the stage's result dict."""
    import trimesh

    mesh = trimesh.Trimesh(model.vertices, model.faces, process=False)
    watertight = bool(mesh.is_watertight)
    volume = float(mesh.volume) if watertight else None
    radial = np.linalg.norm(model.vertices[:, :2], axis=1)
    height = float(model.vertices[:, 2].max() - model.vertices[:, 2].min())
    (out / "object.glb").write_bytes(mesh.export(file_type="glb"))
    info = {
        "name": model.name, "source": model.source, "height_m": height,
        "max_radius_m": float(radial.max()), "volume_m3": volume, "watertight": watertight,
        "axisymmetric": model.axisymmetric, "zones": model.zones, "dimensions": model.dimensions,
        "wall_thickness_m": model.wall_thickness_m, "faces": int(len(model.faces)),
        "vertices": int(len(model.vertices)), **model.extra,
    }
    if model.profile is not None:
        info["profile"] = model.profile
    (out / "object.json").write_text(json.dumps(finite_json(info), indent=1, sort_keys=True,
                                                allow_nan=False) + "\n")
    if model.mask is not None:
        import cv2

        ok, png = cv2.imencode(".png", np.where(model.mask, 255, 0).astype(np.uint8))
        if not ok:
            raise RuntimeError("cv2.imencode could not encode mask.png")
        (out / "mask.png").write_bytes(png.tobytes())
    return {"name": model.name, "source": model.source, "height_m": height, "volume_m3": volume,
            "faces": int(len(model.faces)), "watertight": watertight}


def finite_json(value):
    """``value`` (nested dicts and lists) with every float through ``json_number``: NaN and ±inf
    (a roundness no slice could fit) become None, as JSON has neither."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return json_number(value)
    return value


#: Dimensions that may be 0 (a flat-bottomed cup, a stem without a fillet).
MAY_BE_ZERO_M = ("base_recess_m", "stem_fillet_radius_m")
#: ``object.rim_bead`` choices (objects.cup_meridian).
RIM_BEADS = ("solid", "curl")


def check_dimensions(obj) -> None:
    """Every ``*_m`` dimension of the object's config a finite number > 0 (or >= 0 where it may
    vanish: :data:`MAY_BE_ZERO_M`), a known ``rim_bead``, a ``bowl_profile`` rising in height
    with positive radii: a UserError naming the first that is not (not a traceback, or a model
    with a negative wall)."""
    for key, value in obj.items():
        if not str(key).endswith("_m") or value is None:
            continue
        if key in MAY_BE_ZERO_M and value == 0:
            continue
        positive_m(obj, key)
    if "rim_bead" in obj:
        check_choice("object.rim_bead", obj.rim_bead, RIM_BEADS)
    if "bowl_profile" in obj:
        profile = _plain(obj.bowl_profile)
        try:
            heights, radii = np.asarray(profile, float).T
        except (TypeError, ValueError):
            heights = radii = np.array([np.nan])
        if not (len(heights) >= 2 and np.all(np.diff(heights) > 0) and np.all(radii > 0)):
            raise UserError(f"object.bowl_profile={profile}: expected [height_m, radius_m] points "
                            "with rising heights and positive radii")


def positive_m(obj, key: str) -> float:
    """``object.<key>`` as a finite length > 0 in metres, else a UserError naming it (null too)."""
    return check_positive(f"object.{key}", obj.get(key), "metres")


def check_size(key: str, value, size_m: float, params) -> None:
    """UserError naming ``key``=``value`` (what set the scale) unless the object's largest extent
    ``size_m`` is a hand-held size: ``perceive.min_size_m`` to ``perceive.max_size_m``."""
    least, most = float(params.min_size_m), float(params.max_size_m)
    if not least <= size_m <= most:
        raise UserError(f"{key}={value}: makes the object {size_m:.3g} m across (its largest "
                        f"extent); expected a hand-held object of {least:g} to {most:g} m "
                        "(perceive.min_size_m, perceive.max_size_m)")


def object_zones(obj) -> dict:
    """``object.zones`` as {label: [z_min_m, z_max_m]} floats, or a UserError naming the zone."""
    zones = _plain(obj.get("zones", {})) or {}
    if not isinstance(zones, dict):
        raise UserError(f"object.zones={zones}: expected a mapping {{label: [z_min_m, z_max_m]}}")
    checked = {}
    for label, extent in zones.items():
        try:
            z_min, z_max = (float(v) for v in extent)
        except (TypeError, ValueError):
            z_min = z_max = math.nan
        if not z_min < z_max:  # also rejects NaN
            raise UserError(f"object.zones.{label}={extent}: expected [z_min_m, z_max_m] with z_min_m < z_max_m")
        checked[str(label)] = [z_min, z_max]
    return checked


def _plain(value):
    """A config node as plain Python (lists, dicts, floats)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
