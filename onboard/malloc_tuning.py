"""glibc's malloc in a process that runs for hours: a cap on its arenas, and its statistics.

Arenas: glibc gives each thread that allocates under contention its own arena (up to 8 per core)
and keeps the freed memory of every arena mapped. The onboard process starts driver threads (and
restarts them when a device reconnects), so without a cap its resident memory creeps up arena by
arena while the live Python objects stay flat. Two arenas keep that away at no measurable cost to
the frame rate. This is what ``MALLOC_ARENA_MAX=2`` does from the environment; ``mallopt`` sets it
from inside, before the threads start, so ``python -m onboard`` gets it without a wrapper.

Statistics: ``mallinfo2`` tells the memory in use from the free memory the arenas hold, so a
growing resident set can be told apart as allocations kept or as fragmentation (``bench.soak``
samples it; docs/onboard.md, "Soak").

No maintained Python library exposes ``mallopt`` or ``mallinfo2``; ``ctypes`` calls glibc
directly. Elsewhere (musl, macOS) both functions do nothing and say so.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os

M_ARENA_MAX = -8  # <malloc.h>
DEFAULT_ARENAS = 2

__all__ = ["DEFAULT_ARENAS", "heap_stats", "limit_malloc_arenas"]


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


@functools.cache
def _libc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt.argtypes, libc.mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
        if hasattr(libc, "mallinfo2"):  # glibc 2.33 and later
            libc.mallinfo2.restype = _Mallinfo2
    except (OSError, AttributeError):  # not glibc
        return None
    return libc


def limit_malloc_arenas(arenas: int = DEFAULT_ARENAS) -> int | None:
    """Cap glibc's malloc arenas at ``arenas``; returns the cap in force, or None where the C
    library is not glibc. ``MALLOC_ARENA_MAX`` in the environment wins (glibc has read it at
    start-up) and is returned as it is."""
    if arenas < 1:
        raise ValueError(f"arenas must be >= 1, got {arenas}")
    if os.environ.get("MALLOC_ARENA_MAX", "").strip().isdigit():
        return int(os.environ["MALLOC_ARENA_MAX"])
    libc = _libc()
    if libc is None:
        return None
    return arenas if libc.mallopt(M_ARENA_MAX, arenas) == 1 else None


def heap_stats() -> dict[str, float] | None:
    """glibc's heap in MB (``mallinfo2``, over all arenas): ``in_use`` (allocated from the
    arenas), ``free`` (held by the arenas, not in use), ``mmapped`` (large blocks mapped on their
    own); None where the C library is not glibc or too old (before 2.33)."""
    libc = _libc()
    if libc is None or not hasattr(libc, "mallinfo2"):
        return None
    info, mb = libc.mallinfo2(), float(1 << 20)
    return {"in_use": info.uordblks / mb, "free": info.fordblks / mb, "mmapped": info.hblkhd / mb}
