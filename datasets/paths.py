"""Where the real data lives: ``../shared/data`` beside the project, or ``INBC_SHARED_DATA``."""
from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("INBC_SHARED_DATA", PROJECT_ROOT.parent / "shared" / "data"))


def shared_data() -> Path:
    """The read-only real data folder; ``FileNotFoundError`` saying how to point at it."""
    if not SHARED_DATA.is_dir():
        raise FileNotFoundError(f"shared data not found at {SHARED_DATA}; set INBC_SHARED_DATA")
    return SHARED_DATA
