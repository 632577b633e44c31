"""Geometry of revolved solids (stages/objects.py): meridians, revolution, volume, profiles."""

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf

from stages import objects
from stages.errors import UserError


def test_revolved_tube_is_watertight_with_its_exact_volume():
    r_in, r_out, h = 0.03, 0.032, 0.05
    meridian = np.array([[r_in, 0.0], [r_out, 0.0], [r_out, h], [r_in, h]])
    vertices, faces = objects.revolve(meridian, 256)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    exact = np.pi * (r_out ** 2 - r_in ** 2) * h
    assert objects.meridian_volume_m3(meridian) == pytest.approx(exact, rel=1e-12)
    # the polygonal surface is inscribed: only the chord sag of 256 segments separates them
    assert mesh.volume == pytest.approx(exact, rel=1e-3)
    assert mesh.volume > 0                                    # outward normals


def test_pole_vertices_and_clockwise_input():
    cone = np.array([[0.0, 0.0], [0.0, 0.1], [0.05, 0.0]])    # clockwise, two points on the axis
    vertices, faces = objects.revolve(cone, 64)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert len(vertices) == 2 + 64 and mesh.is_watertight
    assert objects.meridian_volume_m3(cone) == pytest.approx(np.pi * 0.05 ** 2 * 0.1 / 3)
    assert mesh.volume > 0


def test_vessel_wall_is_offset_along_the_normal():
    t = 0.0015
    outer = objects.resample_polyline(np.array([[0.02, 0.0], [0.05, 0.1]]), 0.001)
    meridian = objects.vessel_meridian(outer, t, 0.004)
    inner = meridian[(meridian[:, 1] > 0.01) & (meridian[:, 1] < 0.09)]
    inner = inner[inner[:, 0] < 0.02 + 0.3 * inner[:, 1] - 1e-6]      # points off the outer line
    direction = np.array([0.03, 0.1]) / np.hypot(0.03, 0.1)
    offset = inner - [0.02, 0.0]
    distance = np.abs(offset[:, 0] * direction[1] - offset[:, 1] * direction[0])
    assert len(inner) > 50
    np.testing.assert_allclose(distance, t, rtol=1e-6)
    rows = objects.radius_profile(meridian, [0.002, 0.05])
    assert rows[0][2] is None                                 # below the floor: solid
    assert rows[1][1] - rows[1][2] == pytest.approx(t * np.hypot(0.03, 0.1) / 0.1, rel=1e-3)


@pytest.mark.parametrize("bead", ["solid", "curl"])
def test_cup_meridian_is_a_simple_polygon_with_the_given_size(bead):
    cup = OmegaConf.create({
        "height_m": 0.09, "top_diameter_m": 0.08, "bottom_diameter_m": 0.055,
        "wall_thickness_bottom_m": 4e-4, "wall_thickness_top_m": 3e-4, "rim_bead": bead,
        "rim_bead_diameter_m": 0.003, "curl_angle_deg": 270.0, "base_recess_m": 0.01,
        "bottom_thickness_m": 4e-4, "skirt_thickness_m": 1.2e-3})
    meridian = objects.cup_meridian(cup, 0.001, 48)
    assert meridian[:, 1].max() == pytest.approx(0.09, abs=1e-12)
    assert meridian[:, 0].max() == pytest.approx(0.04, abs=1e-12)
    assert meridian[meridian[:, 1] == 0.0, 0].max() == pytest.approx(0.0275)
    vertices, faces = objects.revolve(meridian, 64)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    # the wall half-way up is the mean of the two thicknesses along its normal
    z, r_out, r_in = objects.radius_profile(meridian, [0.045])[0]
    slope = (0.04 - 0.0275) / 0.09
    assert (r_out - r_in) / np.hypot(1, slope) == pytest.approx(3.5e-4, rel=0.05)


def necked_outer():
    """An outer profile with a 3 mm neck at z = 45 mm between two 30 mm bulbs, 90 mm tall."""
    return objects.resample_polyline(np.array(
        [[0.03, 0.0], [0.03, 0.03], [0.003, 0.045], [0.03, 0.06], [0.03, 0.09]]), 0.001)


def test_a_neck_narrower_than_the_wall_keeps_only_the_cavity_up_to_the_rim():
    """The offset wall vanishes at the neck: the upper cavity is kept, its floor rises to the
    neck, and the bulb below is solid (not a second cavity joined through the neck)."""
    wall, outer = 0.005, necked_outer()
    meridian = objects.vessel_meridian(outer, wall, 0.004)
    floor = meridian[(meridian[:, 0] == 0.0) & (meridian[:, 1] > 0.0), 1]
    assert len(floor) == 1 and 0.045 < floor[0] < 0.055                    # raised to the neck
    on_outer = (np.abs(meridian[:, None] - outer[None]).max(axis=2) < 1e-12).any(axis=1)
    inner = meridian[~on_outer & (meridian[:, 0] > 0.0)]
    assert inner[:, 1].min() == pytest.approx(floor[0])                    # a flat floor
    rows = {round(z, 3): ri for z, _, ri in objects.radius_profile(meridian, [0.02, 0.075])}
    assert rows[0.02] is None                                              # the lower bulb: solid
    assert 0.03 - rows[0.075] == pytest.approx(wall, rel=1e-6)             # the upper cavity
    mesh = trimesh.Trimesh(*objects.revolve(meridian, 64), process=False)
    assert mesh.is_watertight and mesh.volume > 0


def test_a_single_run_keeps_the_given_floor():
    outer = objects.resample_polyline(np.array([[0.03, 0.0], [0.03, 0.09]]), 0.001)
    meridian = objects.vessel_meridian(outer, 0.002, 0.004)
    assert meridian[(meridian[:, 0] == 0.0) & (meridian[:, 1] > 0.0), 1].tolist() == [0.004]


def test_a_wall_that_leaves_no_cavity_is_a_one_line_error_naming_its_input():
    outer = objects.resample_polyline(np.array([[0.03, 0.0], [0.03, 0.09]]), 0.001)
    message = r"^object.wall_thickness_m=0.05: leaves no inner wall"
    with pytest.raises(UserError, match=message) as error:
        objects.vessel_meridian(outer, 0.05, 0.004, key="object.wall_thickness_m")
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("mask, run", [
    ([1, 1, 0, 0, 1, 1, 1, 0], (4, 7)),
    ([0, 1, 1, 1], (1, 4)),
    ([1, 0, 1], (2, 3)),
    ([1], (0, 1))])
def test_last_run_is_the_last_contiguous_true_run(mask, run):
    found = objects.last_run(np.array(mask, bool))
    assert (found.start, found.stop) == run
