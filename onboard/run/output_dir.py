"""The output folder checked before a run starts: a file in its place, or a folder nothing can be
written to (read-only, on a read-only file system, not allowed), is one line naming it, not a
traceback at the first write (``PermissionError``, ``FileExistsError``). The check writes and
removes a probe file, since permissions alone do not say (root, read-only mounts)."""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["check_output_dir"]


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """Make ``path`` (and its parents) if needed and check a file can be created in it; returns
    it. Raises ``ValueError`` (one line naming ``option`` and the folder)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: a file, not a folder (name a folder for the outputs)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".inbc-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    return path
