"""Benchmark + acceptance of the forcemap stage (issue 4). Run: python tests/benchmarks/bench_forcemap.py

1. Speed on a ~100k-face cup at L=64, A=128 (goal: ≤ 0.5 s for the computation on 2 cores):
   the computation (frame, rays, field, force, projection; ray structure built fresh each run),
   the raycasting alone against embree's raw first-hit throughput on the same machine with the
   same number of rays, and the whole stage (npz, USD layer, pictures). Medians of ``--repeats``.
2. Acceptance on the three built-in objects (perceive → asset → forcemap through the artifact
   store in a temporary root): zone table beside the paper's Table I, mid-wall thickness against
   the model's true one (object.json wall_thickness_m). ``--no-acceptance`` skips it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import stages  # noqa: E402,F401  (first: it pins numpy's and torch's CPU code paths)
import numpy as np  # noqa: E402

from omegaconf import OmegaConf  # noqa: E402

from _timing import time_runs  # noqa: E402  (tests/benchmarks/_timing.py)
from stages import forcemap  # noqa: E402
from stages.workflow import Context  # noqa: E402

# The paper's Table I (N): weak zone, strong zones (DESIGN §6 / paper §IV-A).
PAPER = {"paper_cup": {"wall": 4.8, "rim": 41.2, "base": 88.8},
         "plastic_cup": {"wall": 0.3, "rim": 3.7, "base": 8.0},
         "glass_goblet": {"bowl": 69.0, "stem": 565.0, "foot": 989.0}}
WEAK = {"paper_cup": "wall", "plastic_cup": "wall", "glass_goblet": "bowl"}
STRONG = {"paper_cup": ("rim", "base"), "plastic_cup": ("rim", "base"), "glass_goblet": ("stem",)}


def big_cup(target_faces: int = 100_000):
    """A revolved paper-cup-like shell (wall 0.4 mm, 3 mm bead, base disc), ~target_faces faces."""
    import trimesh

    r0, r1, h, t, bead, base = 0.028, 0.04, 0.092, 0.0004, 0.003, 0.0004
    z = np.linspace(0, h - bead, 200)
    outer = np.stack([r0 + (r1 - bead - r0) * z / (h - bead) + t, z], axis=1)
    arc = np.linspace(-np.pi / 2, np.pi, 40)
    bead_pts = np.array([r1 - bead / 2, h - bead / 2]) + bead / 2 * np.stack(
        [np.cos(arc), np.sin(arc)], axis=1)
    inner = np.stack([r0 + (r1 - bead - r0) * z[::-1] / (h - bead), z[::-1]], axis=1)
    inner = inner[inner[:, 1] >= base]
    profile = np.concatenate([[[0, 0]], outer, bead_pts, inner, [[r0, base], [0, base]]])
    sections = max(16, int(target_faces / (2 * (len(profile) - 1))))
    return trimesh.creation.revolve(profile, sections=sections)


def stage_cfg():
    cfg = OmegaConf.create({"forcemap": OmegaConf.load(REPO / "conf/forcemap/default.yaml"),
                            "material": OmegaConf.load(REPO / "conf/material/paperboard.yaml"),
                            "symmetry": OmegaConf.load(REPO / "conf/symmetry/default.yaml")})
    OmegaConf.set_readonly(cfg, True)
    return cfg


def compute(mesh, cfg):
    """The stage's computation from a mesh in memory to vertex forces; returns (rays, ray seconds)."""
    fm = cfg.forcemap
    frame = forcemap.principal_frame(mesh, fm, cfg.symmetry)
    probes = forcemap.probe_rays(frame, fm)
    started = time.perf_counter()
    sections = forcemap.measure_sections(mesh, frame, probes, fm)
    ray_s = time.perf_counter() - started
    raw, radius = forcemap.cell_thickness(probes, sections, fm)
    field = forcemap.thickness_field(raw, fm)
    force = forcemap.admissible_force(field, radius, frame.layer_heights_m(), cfg.material, fm)
    forcemap.project_to_vertices(force.force_n, frame, mesh.vertices)
    return sections.rays, ray_s


def embree_raw(mesh, n_rays: int) -> float:
    """Rays per second of bare first-hit queries (random rays from a sphere at the mesh centre)."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    rng = np.random.default_rng(0)
    direction = rng.normal(size=(n_rays, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    origins = mesh.bounds.mean(axis=0) - direction * mesh.scale
    rays = RayMeshIntersector(mesh)
    rays.intersects_first(origins[:10], direction[:10])              # build the structure first
    started = time.perf_counter()
    rays.intersects_first(origins, direction)
    return n_rays / (time.perf_counter() - started)


def stage_input(mesh, cfg, root: Path, runs) -> Context:
    """A fresh perceive + asset upstream under root and the forcemap context writing next to it."""
    from test_forcemap import upstream

    run = next(runs)
    ups = upstream(root / f"r{run}", mesh)
    out = root / f"r{run}" / "forcemap" / "key.tmp-0"
    out.mkdir(parents=True)
    return Context(stage=forcemap.STAGE, cfg=cfg, out=out, upstream=ups, user_paths={})


def speed(repeats: int) -> None:
    cfg = stage_cfg()
    mesh = big_cup()
    print(f"mesh: {len(mesh.faces)} faces, {len(mesh.vertices)} vertices, L={cfg.forcemap.layers}, "
          f"A={cfg.forcemap.angles}")
    compute(mesh.copy(), cfg)                                          # warm imports
    ray_times, rays = [], 0

    def computation(fresh):
        nonlocal rays
        rays, ray_s = compute(fresh, cfg)
        ray_times.append(ray_s)

    timing = time_runs(computation, repeats, setup=mesh.copy)          # ray structure rebuilt too
    raw = statistics.median(embree_raw(mesh, rays) for _ in range(repeats))
    t, tr = timing.median_s, statistics.median(ray_times)
    print(f"computation: median {t:.3f} s over {repeats} runs (goal <= 0.5 s)  "
          f"[min {timing.min_s:.3f}, max {timing.max_s:.3f}]")
    print(f"raycasting : {rays} rays, median {tr:.3f} s -> {rays / tr / 1e6:.2f} M rays/s; "
          f"embree raw first-hit {raw / 1e6:.2f} M rays/s (ratio {rays / tr / raw:.2f})")
    with tempfile.TemporaryDirectory() as tmp:
        runs = iter(range(repeats))
        stage = time_runs(forcemap.run, repeats, setup=lambda: stage_input(mesh, cfg, Path(tmp), runs))
    print(f"whole stage (glb load, npz, USD layer, png): median {stage.median_s:.3f} s")


def acceptance() -> bool:
    from conftest import compose_config
    from stages.store import ArtifactStore
    from stages.workflow import run_pipeline

    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(tmp)
        for name in PAPER:
            records = run_pipeline(compose_config([f"object={name}"]),
                                   ["perceive", "asset", "forcemap"], store)
            result = records[-1].result
            info = json.loads((Path(records[0].dir) / "object.json").read_text())
            zones = result["zones"]
            weak = zones[WEAK[name]]["force_n"]
            print(f"\n{name}: zone force [N] (median, min-max) vs paper")
            for label in PAPER[name]:
                z = zones[label]
                print(f"  {label:5s} {z['force_n']:9.2f}  ({z['min_n']:.2f}-{z['max_n']:.2f})   "
                      f"paper {PAPER[name][label]:7.1f}   x{z['force_n'] / weak:6.1f} of {WEAK[name]}")
            true_t, measured = info.get("wall_thickness_m"), result["mid_wall_thickness_m"]
            print(f"  mid-wall thickness {measured * 1e3:.4f} mm, model {true_t * 1e3:.4f} mm "
                  f"({(measured / true_t - 1) * 100:+.2f} %); rays {result['rays']}")
            checks = {
                "strong >= 5x weak": all(zones[s]["force_n"] >= 5 * weak for s in STRONG[name]),
                "weak within 3x paper": 1 / 3 <= weak / PAPER[name][WEAK[name]] <= 3,
                "mid-wall within 10%": abs(measured / true_t - 1) <= 0.10,
            }
            print("  " + ", ".join(f"{k}: {'ok' if v else 'FAIL'}" for k, v in checks.items()))
            ok &= all(checks.values())
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-acceptance", action="store_true")
    args = parser.parse_args()
    speed(args.repeats)
    return 0 if args.no_acceptance or acceptance() else 1


if __name__ == "__main__":
    sys.exit(main())
