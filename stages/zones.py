"""Zone labels: named height bands of the object frame that only name and aggregate.

A zone is a band [z_min_m, z_max_m] of heights above the object's lowest point (object.json
``zones``, checked by ``perceive.object_zones``; forcemap's zones.json repeats each band as
``z_min_m`` / ``z_max_m`` beside its forces). No force, score or validation reads a label.

One rule names the zone of a point, wherever a stage names one (candidates.csv, rankings.csv,
selection.json): the zone whose band holds the point's height, else the nearest band; between
bands that both hold it (a rim band inside a wall's extent), the narrower one.
"""

from __future__ import annotations


def band_m(zone) -> tuple[float, float]:
    """(z_min_m, z_max_m) of one zone: object.json's [z_min_m, z_max_m] or zones.json's record."""
    if isinstance(zone, dict):
        return float(zone["z_min_m"]), float(zone["z_max_m"])
    z_min, z_max = zone
    return float(z_min), float(z_max)


def zone_of(z_m: float, zones: dict) -> str | None:
    """The label of the zone holding height z_m (m), or the nearest one; None without zones."""
    if not zones:
        return None
    bands = {label: band_m(zone) for label, zone in zones.items()}
    gaps = {label: max(lo - z_m, z_m - hi, 0.0) for label, (lo, hi) in bands.items()}
    return min(gaps, key=lambda label: (gaps[label], bands[label][1] - bands[label][0]))
