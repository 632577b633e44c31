"""Benchmark: the asset stage on a dense revolved cup (~100k faces) and CoACD on a handled box.

    python tests/benchmarks/bench_asset.py [--repeats 5] [--coacd-repeats 1]

Prints the medians of the whole ``asset.run`` (collision rings, USD files, placement check,
UsdValidation) and of its steps: the ring collision model, object.usda, UsdValidation; then the
CoACD decomposition with the default conf (cached in the artifact, so paid once per mesh).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(TESTS.parent), str(TESTS)]

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)
import numpy as np  # noqa: E402

from _timing import time_runs  # noqa: E402  (tests/benchmarks/_timing.py)

import test_asset as fx  # noqa: E402  (the test's input builders)
from stages import asset  # noqa: E402


def dense_cup(sections: int = 360):
    """A tapered thin cup (0.4 mm wall) with a fine profile: ~100k faces."""
    import trimesh

    z = np.linspace(0.001, 0.092, 120)
    outer = np.stack([0.028 + (0.04 - 0.028) * z / 0.092, z], axis=1)
    inner = (outer - [0.0004, 0.0])[::-1]
    profile = np.vstack([[0, 0], [0.028, 0], outer, inner, [0, 0.001]])
    return trimesh.creation.revolve(profile, sections=sections)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--coacd-repeats", type=int, default=1)
    args = parser.parse_args()

    mesh = dense_cup()
    cfg = fx.stage_config()
    print(f"dense cup: {len(mesh.faces)} faces")
    with tempfile.TemporaryDirectory() as tmp:
        runs = iter(range(10 ** 6))
        whole = time_runs(lambda: fx.run_asset(Path(tmp) / str(next(runs)), mesh),
                          args.repeats).median_s
        out = Path(tmp) / "0" / "out"
        rings = time_runs(lambda: asset.collision_model(mesh, {"axisymmetric": True}, cfg.asset),
                         args.repeats).median_s
        usda = time_runs(lambda: asset.object_usda(mesh, 0.007, np.zeros(3), np.eye(3) * 1e-6,
                                                  cfg.material, cfg.asset), args.repeats).median_s
        validate = time_runs(lambda: asset.usd_validation_errors(out / "object.usda"),
                             args.repeats).median_s
    geoms = len(asset.collision_model(mesh, {"axisymmetric": True}, cfg.asset).geoms)
    print(f"asset.run            median {whole * 1e3:8.1f} ms")
    print(f"  ring collision     median {rings * 1e3:8.1f} ms  ({geoms} geoms)")
    print(f"  object.usda text   median {usda * 1e3:8.1f} ms")
    print(f"  UsdValidation      median {validate * 1e3:8.1f} ms")
    handled, models = fx.handled_box_mesh(), []
    coacd_s = time_runs(lambda: models.append(asset.collision_model(handled, {}, cfg.asset)),
                       args.coacd_repeats).median_s
    hulls = len(models[0].geoms)
    print(f"CoACD (default conf) median {coacd_s:8.2f} s   ({hulls} hulls, "
          f"{len(handled.faces)} faces)")


if __name__ == "__main__":
    main()
