"""The calibration tools' logs from a recording: ``python -m onboard export-calibration-logs``.

``python -m calibration wheel-radius`` and ``imu-bias`` read small CSV logs (``calibration.logs``);
a drive recorded by ``run`` (or ``sim``) holds what they need, so :func:`export_calibration_logs`
writes them from it:

- ``ticks.csv``: ``t,front_left,front_right,rear_left,rear_right``, the raw encoder counters of
  every ``/wheel_ticks`` message (``wheels.emit_ticks``, on by default on a vehicle), host seconds;
- ``imu.csv``: ``t,ax,ay,az,gx,gy,gz`` (m/s^2, rad/s, the project's forward-left-up axes, so
  ``imu-bias --axes flu``), host seconds;
- ``gnss.csv``: ``t,lat,lon`` of the valid fixes (``wheel-radius --gnss``), host seconds.

A file is written only when the recording holds its messages. The counters' wrap (the
``modulus`` the decoder gave the ticks) is returned, for ``wheel-radius --modulus``.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from drivers.messages import GnssFix, ImuSample, WheelTicks

__all__ = ["export_calibration_logs"]

_HEADERS = {
    "ticks.csv": ("t", "front_left", "front_right", "rear_left", "rear_right"),
    "imu.csv": ("t", "ax", "ay", "az", "gx", "gy", "gz"),
    "gnss.csv": ("t", "lat", "lon"),
}


def _row(msg: Any) -> tuple[str, list[float]] | None:
    if isinstance(msg, WheelTicks):
        return "ticks.csv", [msg.t_host, *msg.ticks]
    if isinstance(msg, ImuSample):
        return "imu.csv", [msg.t_host, *msg.accel, *msg.gyro]
    if isinstance(msg, GnssFix) and msg.valid and msg.lat is not None and msg.lon is not None:
        return "gnss.csv", [msg.t_host, msg.lat, msg.lon]
    return None


def export_calibration_logs(recording: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Write the logs of ``recording`` into ``out_dir``; returns ``{"files": {name: rows},
    "modulus": the tick counters' wrap or None}``. ``ValueError`` when the recording holds none
    of the messages (or is refused by ``onboard.recording.source``)."""
    from onboard.recording.source import check_recording, read_inputs

    info = check_recording(recording)
    rows: dict[str, list[list[float]]] = {name: [] for name in _HEADERS}
    moduli: set[int] = set()
    for msg in read_inputs(info.path, info.format):
        row = _row(msg)
        if row is not None:
            rows[row[0]].append(row[1])
            if isinstance(msg, WheelTicks):
                moduli.add(msg.modulus)
    if not any(rows.values()):
        raise ValueError(f"{recording}: no /wheel_ticks, /imu or /gnss messages to export")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, table in rows.items():
        if table:
            _write_csv(out / name, _HEADERS[name], sorted(table, key=lambda r: r[0]))
    return {"files": {name: len(table) for name, table in rows.items() if table},
            "modulus": moduli.pop() if len(moduli) == 1 else None}


def _write_csv(path: Path, header: tuple[str, ...], table: list[list[float]]) -> None:
    """``path`` whole or not at all: written beside it, then renamed over it."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows([repr(v) if isinstance(v, float) else v for v in r] for r in table)
    os.replace(tmp, path)
