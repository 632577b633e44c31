"""Small upstream artifacts for the hand and candidates tests, built here (no /work/shared, no
network): a truncated-cone cup as perceive would write it (object.glb, object.json) and as the asset
stage would write it (collision.xml: a free body with an explicit inertial and a ring of thin boxes
per height band plus a base disc; physics.json), in the formats of stages/README.md."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

CUP = dict(bottom_radius_m=0.028, top_radius_m=0.040, height_m=0.092, wall_m=0.0004,
           collision_wall_m=0.002, mass_kg=0.0076, friction=0.35)


def cup_profile(cup=CUP):
    """Outer radius at height z (m) of the cup wall."""
    r0, r1, h = cup["bottom_radius_m"], cup["top_radius_m"], cup["height_m"]
    return lambda z: r0 + (r1 - r0) * z / h


def write_cup_mesh(folder: Path, cup=CUP, sections: int = 64) -> None:
    """object.glb (watertight thin-walled cup, open at the top) and object.json."""
    import trimesh

    r0, r1, h, w = cup["bottom_radius_m"], cup["top_radius_m"], cup["height_m"], cup["wall_m"]
    # closed (r, z) outline of the wall's cross-section, counter-clockwise: outer wall up, rim,
    # inner wall down, inner base, back to the axis
    outline = np.array([[0.0, 0.0], [r0, 0.0], [r1, h], [r1 - w, h], [r0 - w, w], [0.0, w]])
    mesh = trimesh.creation.revolve(outline, sections=sections)
    mesh.merge_vertices()
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "object.glb")
    (folder / "object.json").write_text(json.dumps({
        "name": "test_cup", "source": "parametric", "height_m": h, "max_radius_m": r1,
        "volume_m3": float(abs(mesh.volume)), "watertight": bool(mesh.is_watertight),
        "axisymmetric": True,
        "zones": {"base": [0.0, 0.01], "wall": [0.01, h - 0.006], "rim": [h - 0.006, h]},
        "dimensions": {"top_diameter_m": 2 * r1, "bottom_diameter_m": 2 * r0, "height_m": h},
        "wall_thickness_m": w}))


def write_cup_collision(folder: Path, cup=CUP, n_angles: int = 24, n_bands: int = 6) -> Path:
    """collision.xml + physics.json: boxes `collision_wall_m` thick, grown inward from the outer
    wall, overlapping slightly around the ring; a base disc. Returns collision.xml's path."""
    r_of = cup_profile(cup)
    h, t, m = cup["height_m"], cup["collision_wall_m"], cup["mass_kg"]
    slope = math.atan2(cup["top_radius_m"] - cup["bottom_radius_m"], h)
    geoms = []
    for k in range(n_bands):
        z0, z1 = h * k / n_bands, h * (k + 1) / n_bands
        zc = 0.5 * (z0 + z1)
        half_len = 0.5 * (z1 - z0) / math.cos(slope)
        rc = r_of(zc) - 0.5 * t * math.cos(slope)
        half_w = math.pi * r_of(zc) / n_angles * 1.08
        for a in range(n_angles):
            phi = 2 * math.pi * a / n_angles
            # box x = radial (thickness), y = tangential, z = along the wall: turn by phi about z,
            # then tilt by the slope about the box's y
            qz = (math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2))
            qy = (math.cos(slope / 2), 0.0, math.sin(slope / 2), 0.0)
            quat = _quat_mul(qz, qy)
            geoms.append(
                f'<geom name="wall_{k}_{a}" type="box" size="{t / 2:.6f} {half_w:.6f} {half_len:.6f}" '
                f'pos="{rc * math.cos(phi):.6f} {rc * math.sin(phi):.6f} {zc:.6f}" '
                f'quat="{quat[0]:.6f} {quat[1]:.6f} {quat[2]:.6f} {quat[3]:.6f}"/>')
    geoms.append(f'<geom name="base" type="cylinder" size="{cup["bottom_radius_m"]:.6f} {t / 2:.6f}" '
                 f'pos="0 0 {t / 2:.6f}"/>')
    zc = 0.55 * h
    inertia = m * (0.5 * cup["top_radius_m"] ** 2), m * (0.5 * cup["top_radius_m"] ** 2 + h ** 2 / 12)
    xml = (f'<mujoco model="object">\n  <worldbody>\n    <body name="object">\n'
           f'      <freejoint name="object_free"/>\n'
           f'      <inertial pos="0 0 {zc:.6f}" mass="{m}" diaginertia="{inertia[1]:.3e} {inertia[1]:.3e} {inertia[0]:.3e}"/>\n'
           + "".join(f"      {g}\n" for g in geoms) + "    </body>\n  </worldbody>\n</mujoco>\n")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "collision.xml"
    path.write_text(xml)
    (folder / "physics.json").write_text(json.dumps({
        "mass_kg": m, "density_kg_m3": 600.0, "friction_static": cup["friction"],
        "friction_dynamic": 0.3, "restitution": 0.1, "com_m": [0.0, 0.0, zc],
        "inertia_kg_m2": [[inertia[1], 0, 0], [0, inertia[1], 0], [0, 0, inertia[0]]],
        "collision": {"kind": "rings", "thickness_m": t, "n_geoms": len(geoms)}}))
    return path


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
