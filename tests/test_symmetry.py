"""The shared symmetry-axis frame (stages/symmetry.py) with both stages' parameters.

Inputs are built here with trimesh: a cylindrical cup, a bowl wider than tall, a mug with a
handle, and moved copies of them; the frame is checked against the pose they were built in.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from stages import objects, symmetry

CONF = Path(__file__).resolve().parents[1] / "conf"


def conf_params():
    """conf/symmetry/default.yaml: the settings both perceive and forcemap find the frame with."""
    return symmetry.frame_settings(OmegaConf.load(CONF / "symmetry" / "default.yaml"))


def fine_params():
    """More refits and slices than the defaults: the frame must not hinge on them."""
    cfg = OmegaConf.load(CONF / "symmetry" / "default.yaml")
    cfg.axis.iterations, cfg.axis.slices, cfg.open_end.min_depth = 3, 24, 0.1
    return symmetry.frame_settings(cfg)


PARAMS = {"conf": conf_params, "fine": fine_params}


def cup(radius=0.035, height=0.09, wall=0.001, base=0.002, sections=96):
    """An open cylindrical cup, axis +z, open end up, base at z = 0, a ring of faces every 2 mm
    of wall (as perceive's surfaces: the axis fit slices faces by their centres)."""
    r, t, h, b = radius, wall, height, base
    profile = np.array([[0, 0], [r, 0], [r, h], [r - t, h], [r - t, b], [0, b]], float)
    return trimesh.creation.revolve(objects.resample_polyline(profile, 0.002), sections=sections)


def bowl(sections=96):
    """A bowl 0.18 m wide, 0.06 m tall (open end up): its axis has the smallest spread."""
    s = np.linspace(0.0, 1.0, 40)
    outer = np.stack([0.03 + 0.06 * np.sin(s * np.pi / 2), 0.06 * (1 - np.cos(s * np.pi / 2))], 1)
    inner = (outer + [-0.004, 0.004])[::-1]
    profile = np.vstack([[0, 0], outer, inner[inner[:, 1] <= 0.06], [0, 0.004]])
    return trimesh.creation.revolve(profile, sections=sections)


def mug():
    """A cup with a torus handle on +x: moments and centroid skewed towards the handle."""
    handle = trimesh.creation.torus(0.025, 0.006, major_sections=48, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0.0, 0.045])
    return trimesh.util.concatenate([cup(radius=0.04, height=0.095), handle])


def pose(euler_deg, offset_m):
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    transform[:3, 3] = offset_m
    return transform


def frame_of(mesh, stage, up=None):
    fit, probe, spread = PARAMS[stage]()
    return symmetry.symmetry_frame(mesh, fit, probe, float(spread), up=up)


@pytest.mark.parametrize("stage", sorted(PARAMS))
def test_cylinder_axis_is_z_through_the_centre_open_end_up(stage):
    frame = frame_of(cup(), stage)
    assert frame.axes[2] @ [0, 0, 1] > 1 - 1e-9
    assert np.abs(frame.origin_m[:2]).max() < 1e-6
    assert frame.roundness < 0.01
    np.testing.assert_allclose(frame.axes @ frame.axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame.axes) == pytest.approx(1.0)


def test_apart_moment_of_a_bowl_is_the_smallest():
    _, second = symmetry.surface_moments(bowl())
    axes, moments = symmetry.apart_axes(second)
    assert abs(axes[0] @ [0, 0, 1]) > 0.999
    assert moments[0] < moments[1] and moments[0] < moments[2]
    _, second = symmetry.surface_moments(cup())
    axes, moments = symmetry.apart_axes(second)
    assert abs(axes[0] @ [0, 0, 1]) > 0.999 and moments[0] > moments[1:].max()


@pytest.mark.parametrize("stage", sorted(PARAMS))
def test_tilted_bowl_gets_its_axis_open_end_up(stage):
    transform = pose([40, 25, 70], [0.02, -0.01, 0.3])
    moved = bowl()
    moved.apply_transform(transform)
    frame = frame_of(moved, stage)
    assert frame.axes[2] @ transform[:3, 2] > 1 - 1e-6


@pytest.mark.parametrize("stage", sorted(PARAMS))
def test_mug_axis_goes_through_the_body_not_the_handle(stage):
    body = mug()
    centroid, _ = symmetry.surface_moments(body)
    assert centroid[0] > 0.003                                  # the handle pulls the centroid
    frame = frame_of(body, stage)
    assert frame.axes[2] @ [0, 0, 1] > 1 - 1e-6
    assert np.abs(frame.origin_m[:2]).max() < 2e-4              # on the body's axis
    assert frame.axes[0] @ [1, 0, 0] > 0.999                    # the handle on +x


@pytest.mark.parametrize("stage", sorted(PARAMS))
def test_rotated_copy_gets_the_rotated_frame(stage):
    mesh = mug()
    transform = pose([160, 35, -70], [0.3, -1.2, 0.45])
    moved = mesh.copy()
    moved.apply_transform(transform)
    a, b = frame_of(mesh, stage), frame_of(moved, stage)
    rotation = transform[:3, :3]
    np.testing.assert_allclose(b.axes, a.axes @ rotation.T, atol=1e-6)
    np.testing.assert_allclose(b.origin_m, rotation @ a.origin_m + transform[:3, 3], atol=1e-6)
    points = np.asarray(mesh.vertices[:50])
    moved_points = points @ rotation.T + transform[:3, 3]
    in_a = points @ a.transform()[:3, :3].T + a.transform()[:3, 3]
    in_b = moved_points @ b.transform()[:3, :3].T + b.transform()[:3, 3]
    np.testing.assert_allclose(in_b, in_a, atol=1e-6)           # same object-frame coordinates


def test_given_up_direction_is_kept_and_only_positioned():
    moved = cup()
    moved.apply_translation([0.01, -0.02, 0.0])
    fit, probe, spread = conf_params()
    frame = symmetry.symmetry_frame(moved, fit, probe, float(spread), up=np.array([0, 0, -1.0]))
    np.testing.assert_allclose(frame.axes[2], [0, 0, -1.0])
    np.testing.assert_allclose(frame.origin_m[:2], [0.01, -0.02], atol=1e-6)


@pytest.mark.parametrize("filled, finite", [(16, True), (12, True), (11, False), (3, False)])
def test_roundness_needs_points_in_three_quarters_of_the_sectors(filled, finite):
    """A circle of radius 0.04 m sampled in ``filled`` of 16 sectors: round (0) when at least
    symmetry.MIN_FILLED_SECTORS of them hold points, else unknown (inf)."""
    angle = -np.pi + (np.arange(filled) + 0.5) * 2 * np.pi / 16           # sector centres
    xy = 0.04 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    roundness = symmetry.sector_roundness(xy, 16)
    assert roundness == (pytest.approx(0.0, abs=1e-12) if finite else float("inf"))
