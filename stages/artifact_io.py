"""Byte-deterministic artifact writers shared by stages (stages/README.md: identical inputs give
identical files)."""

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
