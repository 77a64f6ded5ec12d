"""A cap on glibc's malloc arenas for the onboard process.

glibc gives each thread that allocates under contention its own arena (up to 8 per core) and keeps
the freed memory of every arena mapped. The onboard process starts driver threads (and restarts
them when a device reconnects), so its resident memory creeps up arena by arena while the live
Python objects stay flat (docs/onboard.md, "Soak"). Two arenas keep that growth away at no
measurable cost to the frame rate. This is what ``MALLOC_ARENA_MAX=2`` does from the environment;
``mallopt(M_ARENA_MAX)`` sets it from inside, before the threads start, so ``python -m onboard``
gets it without a wrapper. No maintained Python library exposes ``mallopt``; ``ctypes`` calls
glibc directly.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

M_ARENA_MAX = -8  # <malloc.h>
DEFAULT_ARENAS = 2


def limit_malloc_arenas(arenas: int = DEFAULT_ARENAS) -> int | None:
    """Cap glibc's malloc arenas at ``arenas``; returns the cap in force, or None where the C
    library is not glibc. ``MALLOC_ARENA_MAX`` in the environment wins (glibc has read it at
    start-up) and is returned as it is."""
    if arenas < 1:
        raise ValueError(f"arenas must be >= 1, got {arenas}")
    if os.environ.get("MALLOC_ARENA_MAX", "").strip().isdigit():
        return int(os.environ["MALLOC_ARENA_MAX"])
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to cap
        return None
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return arenas if mallopt(M_ARENA_MAX, arenas) == 1 else None
