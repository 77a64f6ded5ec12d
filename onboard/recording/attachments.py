"""The files a recording carries (MCAP attachments) and replay's use of them.

A run attaches to every part of its recording:

==================================  ======================  ==============================================
name                                media type              what
==================================  ======================  ==============================================
``layout/inbc.json``                ``application/json``    the Foxglove layout (``layouts/inbc.json``)
``calibration/<key><suffix>``       ``application/yaml``    each ``[calibration]`` file the configuration
                                                            names; ``camera_info`` and ``extrinsics``
                                                            also when unset (the simulated camera's)
``learner/fleet_prior<suffix>``     ``application/octet-stream``  the fleet prior (``learner.fleet_prior``)
==================================  ======================  ==============================================

:func:`restore_moved_files` is replay's side: a file the recorded configuration names that is no
longer where it was (the fleet prior moved, the calibration folder renamed) is taken from the
recording's attachment instead, written under ``OUT/attached/``.
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["run_attachments", "read_attachments", "restore_moved_files", "LAYOUT_NAME"]

LAYOUT_NAME = "layout/inbc.json"
_CALIBRATION_KEYS = ("camera_info", "extrinsics", "imu_bias", "wheel_radius")


def _file(name: str, media_type: str, path: Path) -> tuple[str, str, bytes, int]:
    return name, media_type, path.read_bytes(), path.stat().st_mtime_ns


def run_attachments(config: Any) -> list[tuple[str, str, bytes, int]]:
    """``(name, media type, data, create time ns)`` of the files a run of ``config`` attaches."""
    from calibration import default_camera_info, default_extrinsics
    from onboard.recording.live_view import LAYOUT

    out = [_file(LAYOUT_NAME, "application/json", LAYOUT)] if LAYOUT.is_file() else []
    defaults = {"camera_info": default_camera_info, "extrinsics": default_extrinsics}
    for key in _CALIBRATION_KEYS:
        path = getattr(config.calibration, key) or (defaults[key]() if key in defaults else None)
        if path is not None and Path(path).is_file():
            out.append(_file(f"calibration/{key}{Path(path).suffix}", "application/yaml", Path(path)))
    prior = config.learner.fleet_prior
    if prior and Path(prior).is_file():
        out.append(_file(f"learner/fleet_prior{Path(prior).suffix}", "application/octet-stream", Path(prior)))
    return out


def read_attachments(path: str | Path) -> dict[str, bytes]:
    """The attachments of a recording by name (a truncated file: those before the cut)."""
    from mcap.exceptions import McapError
    from mcap.records import Attachment
    from mcap.stream_reader import StreamReader

    found: dict[str, bytes] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Attachment):
                    found.setdefault(record.name, bytes(record.data))
        except (McapError, EOFError, ValueError):  # a cut or garbled tail: what came before stands
            pass
    return found


def _write_once(folder: Path, name: str, data: bytes) -> Path:
    """``folder/name`` written whole (a temporary file renamed into place)."""
    target = folder / name
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, target)
    return target


def restore_moved_files(config: dict[str, Any], recording: str | Path, out_dir: Path,
                        say: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """The recorded configuration (``to_dict`` form) with each file it names that is missing
    replaced by the recording's attached copy (written under ``out_dir/attached``)."""
    wanted = [("calibration", key) for key in _CALIBRATION_KEYS] + [("learner", "fleet_prior")]
    missing = [(table, key) for table, key in wanted
               if (value := config.get(table, {}).get(key)) and not Path(value).is_file()]
    if not missing:
        return config
    attached = read_attachments(recording)
    out = {table: dict(section) if isinstance(section, dict) else section for table, section in config.items()}
    for table, key in missing:
        original = Path(out[table][key])
        name = f"{table}/{key}{original.suffix}"
        if name not in attached:
            continue  # replay refuses it as a missing file, naming the key
        copy = _write_once(out_dir / "attached", name, attached[name])
        say(f"{table}.{key}: {original} not found; using the copy attached to the recording ({copy})")
        out[table][key] = str(copy)
    return out
