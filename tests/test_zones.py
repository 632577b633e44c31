"""The one rule that names a point's zone (stages/zones.py)."""

from stages.zones import band_m, zone_of

ZONES = {"base": [0.0, 0.002], "wall": [0.002, 0.08], "rim": [0.077, 0.08]}


def test_a_height_inside_two_bands_takes_the_narrower():
    assert zone_of(0.078, ZONES) == "rim"
    assert zone_of(0.05, ZONES) == "wall"
    assert zone_of(0.001, ZONES) == "base"


def test_a_height_outside_every_band_takes_the_nearest():
    assert zone_of(0.0805, ZONES) == "rim"        # 0.5 mm above the rim and the wall: the narrower
    assert zone_of(-0.001, ZONES) == "base"
    assert zone_of(0.05, {}) is None


def test_both_zone_formats_give_the_same_band():
    record = {"z_min_m": 0.077, "z_max_m": 0.08, "force_n": 65.0}
    assert band_m(record) == band_m([0.077, 0.08]) == (0.077, 0.08)
    as_records = {k: {"z_min_m": lo, "z_max_m": hi} for k, (lo, hi) in ZONES.items()}
    assert [zone_of(z, as_records) for z in (0.001, 0.05, 0.078, 0.09)] == \
           [zone_of(z, ZONES) for z in (0.001, 0.05, 0.078, 0.09)]
