"""Keys that moved to another table: read from old recordings, named in errors for old files.

A recording keeps the configuration it was made with (its metadata), so replay reads the keys
of every earlier layout; a configuration file a person writes must use today's keys, and an old
key there is refused with the key it moved to.
"""
from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

#: old ``table.key`` -> today's ``table.key``(s)
MOVED: dict[str, tuple[str, ...]] = {
    "camera.camera_info": ("calibration.camera_info",),
    "camera.extrinsics": ("calibration.extrinsics",),
    "can.rate_hz": ("sim.can_rate_hz",),
    "gnss.rate_hz": ("sim.gnss_rate_hz",),
    "imu.rate_hz": ("sim.imu_rate_hz",),
    "perception.color_backend": ("features.color_backend",),
    "perception.lbp_interpolation": ("features.lbp_interpolation",),
    "perception.horizon_margin_deg": ("footprint.horizon_margin_deg",),
    "perception.horizon_samples": ("footprint.horizon_samples",),
    "perception.label_horizon_s": ("footprint.horizon_s",),
    "perception.label_max_distance_m": ("footprint.max_distance_m",),
    # one key set both coverages of the labeller
    "perception.min_coverage": ("footprint.min_coverage", "footprint.event_min_coverage"),
}


def upgrade(data: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a configuration's tables with every moved key at its new place (a value given
    at the new place as well wins)."""
    out = copy.deepcopy(dict(data))
    for old, new_keys in MOVED.items():
        table, key = old.split(".")
        section = out.get(table)
        if not isinstance(section, dict) or key not in section:
            continue
        value = section.pop(key)
        for new in new_keys:
            new_table, new_key = new.split(".")
            out.setdefault(new_table, {}).setdefault(new_key, value)
    return out


def moved_to(key: str) -> str | None:
    """Today's key(s) for an old ``table.key``, as text; None when it did not move."""
    new = MOVED.get(key)
    return " and ".join(new) if new else None
