"""Benchmark: the perceive stage on each source.

    python tests/benchmarks/bench_perceive.py [--repeats 5]

Prints the medians of the whole ``perceive.run`` for the three built-in models (revolve + GLB +
object.json), for a user mesh (the paper cup at 192 segments, ~90k faces, in cm, y-up,
off-centre, holed: clean-up, frame, units), for an image + mask and an image + prompt point
(GrabCut) of the goblet, and for that view enlarged to a 4032 px photo with a prompt point (GrabCut
runs scaled down to ``perceive.image.grabcut_max_side_px``).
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

import test_perceive as fx  # noqa: E402  (the test's input builders)


def main() -> None:
    import cv2
    import trimesh

    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in fx.PAPER_MASS_G:
            seconds = time_runs(lambda: fx.run_stage(tmp, name), args.repeats).median_s
            print(f"parametric {name:13s} {seconds * 1000:8.1f} ms")

        reference, _ = fx.built_in_surface("paper_cup", segments=192)
        vertices = reference.vertices[:, [0, 2, 1]] * [1, 1, -1] * 100 + [3.0, 5.0, -2.0]
        hole = np.linalg.norm(reference.triangles_center - [0.0335, 0, 0.05], axis=1) < 0.003
        path = tmp / "scan.ply"
        trimesh.Trimesh(vertices, reference.faces[~hole], process=False).export(path)
        seconds = time_runs(lambda: fx.mesh_run(tmp, path), args.repeats).median_s
        print(f"mesh       {len(reference.faces)} faces  {seconds * 1000:8.1f} ms")

        goblet, _ = fx.built_in_surface("glass_goblet", segments=192)
        mask = fx.render_side_view(goblet, 0.0003)
        cv2.imwrite(str(tmp / "view.png"), fx.photo(mask))
        cv2.imwrite(str(tmp / "mask.png"), mask.astype(np.uint8) * 255)
        files = {"object.image": tmp / "view.png", "object.mask": tmp / "mask.png"}
        seconds = time_runs(lambda: fx.run_stage(tmp, "image", files, height_m=0.175),
                            args.repeats).median_s
        print(f"image+mask {mask.shape[1]}x{mask.shape[0]} px  {seconds * 1000:8.1f} ms")
        rows, cols = np.nonzero(mask)
        point = [int(np.median(cols)), int(np.median(rows))]
        seconds = time_runs(lambda: fx.run_stage(tmp, "image", {"object.image": tmp / "view.png"},
                                                prompt_point=point, height_m=0.175), args.repeats).median_s
        print(f"image+point (GrabCut)     {seconds * 1000:8.1f} ms")
        scale = 4032 / max(mask.shape)
        photo = cv2.resize(fx.photo(mask), None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        cv2.imwrite(str(tmp / "photo.png"), photo)
        big_point = [round(c * scale) for c in point]
        seconds = time_runs(lambda: fx.run_stage(tmp, "image", {"object.image": tmp / "photo.png"},
                                                prompt_point=big_point, height_m=0.175), args.repeats).median_s
        print(f"image+point {photo.shape[1]}x{photo.shape[0]} px {seconds * 1000:8.1f} ms  (GrabCut scaled down)")


if __name__ == "__main__":
    main()
