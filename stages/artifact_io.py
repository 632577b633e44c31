"""Artifact readers and writers shared by stages: byte-deterministic writers (stages/README.md:
identical inputs give identical files), perceive's mesh, USD mesh points."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# The earliest date a zip entry can carry: every entry gets it, so no clock enters the bytes.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def save_npz_deterministic(path: Path, **arrays: np.ndarray) -> None:
    """Write ``arrays`` as a compressed .npz (np.load reads it) with fixed zip timestamps.

    np.savez / np.savez_compressed stamp each entry with the current time, so the same arrays
    written twice differ; here every entry is dated ``_ZIP_EPOCH``, entries keep the keyword
    order, arrays are written C-contiguous and without pickles.
    """
    import io
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, value in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue())


def json_number(x) -> float | None:
    """x as a float for a JSON file, None for NaN and +-inf (JSON has neither)."""
    x = float(x)
    return x if np.isfinite(x) else None


def load_object_glb(path: Path):
    """perceive's ``object.glb`` as one ``trimesh.Trimesh``, unprocessed (process=False), so the
    file's vertex order is kept: the force map's vertex primvars and the asset's USD mesh use it.

    Returns
    -------
    trimesh.Trimesh  vertices (V, 3) float64 metres, faces (F, 3) int; a UserError naming the
    file when it is unreadable, empty, non-finite or of zero area.
    """
    import trimesh

    from .errors import UserError

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on a bad file
        raise UserError(f"perceive object.glb={path}: unreadable mesh ({exc})") from exc
    if (not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0
            or not np.isfinite(mesh.vertices).all() or not float(mesh.area) > 0):
        raise UserError(f"perceive object.glb={path}: expected a non-empty triangle surface with "
                        "finite vertices and a positive area")
    return mesh


def usd_mesh_points_m(prim, frame_prim=None) -> np.ndarray:
    """The points (V, 3) float64 of a UsdGeom.Mesh prim, through its transforms, in the world
    frame or in ``frame_prim``'s (an Xformable above it: e.g. the /Object root)."""
    from pxr import Usd, UsdGeom

    time = Usd.TimeCode.Default()
    points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
    to_frame = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time))
    if frame_prim is not None:
        to_frame = to_frame @ np.linalg.inv(np.asarray(
            UsdGeom.Xformable(frame_prim).ComputeLocalToWorldTransform(time)))
    return points @ to_frame[:3, :3] + to_frame[3, :3]           # USD matrices act on row vectors
