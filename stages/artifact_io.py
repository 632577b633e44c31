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
