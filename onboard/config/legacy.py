"""Earlier layouts of the configuration: renamed tables, and keys that moved to another table.

A renamed table (``[can]``, now ``[wheels]``) is read under its new name wherever it comes from;
a file a person writes gets a warning naming the new one. A recording keeps the configuration it
was made with (its metadata), so replay reads the keys of every earlier layout; a configuration
file a person writes must use today's keys, and an old key there is refused with the key it
moved to.
"""
from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping
from typing import Any

from onboard.config.loader import ConfigError

#: old table name -> today's (one name per device: the wheels are "wheels" everywhere)
RENAMED: dict[str, str] = {"can": "wheels"}

#: old ``table.key`` -> today's ``table.key``(s)
MOVED: dict[str, tuple[str, ...]] = {
    "camera.camera_info": ("calibration.camera_info",),
    "camera.extrinsics": ("calibration.extrinsics",),
    "wheels.rate_hz": ("sim.can_rate_hz",),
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


class LegacyNameWarning(FutureWarning):
    """A configuration used an earlier name of a table; it was read under today's name."""


def rename_tables(data: Mapping[str, Any], *, warn: bool = True) -> Mapping[str, Any]:
    """``data`` with each table of :data:`RENAMED` under its new name (``warn``: say so, as a
    :class:`LegacyNameWarning`); :class:`ConfigError` when the old and the new name are both given."""
    old = [name for name in RENAMED if name in data]
    if not old:
        return data
    out = dict(data)
    for name in old:
        new = RENAMED[name]
        if new in out:
            raise ConfigError(f"[{name}] and [{new}]: [{name}] is the earlier name of [{new}]; keep only [{new}]")
        out[new] = out.pop(name)
        if warn:
            warnings.warn(f"[{name}] is now called [{new}]; read as [{new}] (rename the table)",
                          LegacyNameWarning, stacklevel=3)
    return out
