"""glibc's malloc in a process that runs for hours: arenas capped, large blocks mapped, free pages trimmed, statistics.

Arenas: glibc gives each thread that allocates under contention its own arena (up to 8 per core)
and keeps the freed memory of every arena mapped. The onboard process starts driver threads (and
restarts them when a device reconnects), so without a cap its resident memory creeps up arena by
arena while the live Python objects stay flat. Two arenas keep that away at no measurable cost to
the frame rate. This is what ``MALLOC_ARENA_MAX=2`` does from the environment; ``mallopt`` sets it
from inside, before the threads start, so ``python -m onboard`` gets it without a wrapper.

Free pages: glibc raises its threshold for mapping a block on its own as large blocks are freed,
so the frames' large arrays come from the heap, and the heap keeps the holes between the
long-lived ones resident; at full frame rate its size grows by steps with the memory in use
flat. :func:`trim_heap` (``malloc_trim``) gives their pages back, and the runtime calls it every
10 s (:class:`HeapTrimmer`): the soak's resident memory is flat (docs/onboard.md, "Soak").

Mapped blocks: :func:`fix_mmap_threshold` keeps the threshold fixed (``bench.soak`` and
``bench.loop`` ``--mmap-threshold``). ``python -m onboard`` leaves glibc's own: fixed at 1 MB,
every frame's temporaries of 1 MB and more are mapped and faulted in afresh, and the loop
processes a third fewer frames at 30 Hz offered (``bench.loop``).

Statistics: ``mallinfo2`` tells the memory in use from the free memory the arenas hold, so a
growing resident set can be told apart as allocations kept or as fragmentation; ``malloc_info``
sorts the free memory by the size of its free chunks (``bench.soak`` samples both;
docs/onboard.md, "Soak").

No maintained Python library exposes ``mallopt``, ``malloc_trim``, ``mallinfo2`` or
``malloc_info``; ``ctypes`` calls glibc directly. Elsewhere (musl, macOS) every function does
nothing and returns None, and a :class:`HeapTrimmer` keeps its schedule without effect.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable

M_ARENA_MAX = -8  # <malloc.h>
M_MMAP_THRESHOLD = -3
DEFAULT_ARENAS = 2
#: blocks of this size and larger are mapped on their own and unmapped when freed (1 MB)
DEFAULT_MMAP_THRESHOLD = 1 << 20

__all__ = ["DEFAULT_ARENAS", "DEFAULT_MMAP_THRESHOLD", "FREE_CHUNK_CLASSES", "HEAP_TRIM_S", "HeapTrimmer",
           "fix_mmap_threshold", "heap_free_by_size", "heap_stats", "limit_malloc_arenas", "trim_heap"]

#: ``heap_free_by_size`` classes: (name, smallest chunk in bytes, largest + 1)
FREE_CHUNK_CLASSES = (("below 4 KB", 0, 4096), ("4-64 KB", 4096, 65536), ("64 KB-1 MB", 65536, 1 << 20),
                      ("1 MB and more", 1 << 20, 1 << 62))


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
        libc.open_memstream.restype = ctypes.c_void_p
        libc.open_memstream.argtypes = (ctypes.POINTER(ctypes.c_char_p), ctypes.POINTER(ctypes.c_size_t))
        libc.malloc_info.argtypes, libc.malloc_info.restype = (ctypes.c_int, ctypes.c_void_p), ctypes.c_int
        libc.fclose.argtypes, libc.free.argtypes = (ctypes.c_void_p,), (ctypes.c_void_p,)
        libc.malloc_trim.argtypes, libc.malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int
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


def fix_mmap_threshold(nbytes: int = DEFAULT_MMAP_THRESHOLD) -> int | None:
    """Map blocks of ``nbytes`` and more on their own, for good; returns the threshold in force,
    or None where the C library is not glibc. ``MALLOC_MMAP_THRESHOLD_`` in the environment wins
    (glibc has read it at start-up) and is returned as it is.

    glibc starts at 128 KB and raises the threshold to the size of each mapped block freed (up to
    32 MB), so after the first large temporary array every block below that size comes from the
    heap. The frames' superpixel maps (1.2 MB at 640x480) live for seconds in the labeller and
    the metrics while the frames' temporaries come and go around them, and the heap keeps the
    holes between them. Fixed at 1 MB, the soak's resident memory is 50-80 MB lower, but the
    loop at 30 Hz offered processes a third fewer frames, and it still grows until the heap is
    trimmed (:func:`trim_heap`); ``python -m onboard`` does not fix it (docs/onboard.md, "Soak")."""
    if nbytes < 1:
        raise ValueError(f"nbytes must be >= 1, got {nbytes}")
    env = os.environ.get("MALLOC_MMAP_THRESHOLD_", "").strip()
    if env.isdigit():
        return int(env)
    libc = _libc()
    if libc is None:
        return None
    return nbytes if libc.mallopt(M_MMAP_THRESHOLD, nbytes) == 1 else None


def heap_stats() -> dict[str, float] | None:
    """glibc's heap in MB (``mallinfo2``, over all arenas): ``in_use`` (allocated from the
    arenas), ``free`` (held by the arenas, not in use), ``mmapped`` (large blocks mapped on their
    own); None where the C library is not glibc or too old (before 2.33)."""
    libc = _libc()
    if libc is None or not hasattr(libc, "mallinfo2"):
        return None
    info, mb = libc.mallinfo2(), float(1 << 20)
    return {"in_use": info.uordblks / mb, "free": info.fordblks / mb, "mmapped": info.hblkhd / mb}


def heap_free_by_size() -> dict[str, float] | None:
    """The free memory of glibc's arenas in MB, by the size of its free chunks
    (:data:`FREE_CHUNK_CLASSES`), plus ``"top and unsorted"``: each arena's top chunk (free memory
    at the end of the heap, given back to the system once it passes the trim threshold) and the
    chunks freed since the last sort. From ``malloc_info``'s XML, summed over the arenas; None
    where the C library is not glibc.

    Free memory in small chunks between chunks in use is fragmentation no trim gives back; free
    memory in large chunks is memory a burst used and the heap keeps for the next one."""
    libc = _libc()
    if libc is None:
        return None
    buf, size = ctypes.c_char_p(), ctypes.c_size_t()
    stream = libc.open_memstream(ctypes.byref(buf), ctypes.byref(size))
    if not stream:
        return None
    try:
        libc.malloc_info(0, stream)
    finally:
        libc.fclose(stream)  # flushes into buf
    try:
        root = ET.fromstring(ctypes.string_at(buf, size.value))
    finally:
        libc.free(ctypes.cast(buf, ctypes.c_void_p))
    out = dict.fromkeys([name for name, _, _ in FREE_CHUNK_CLASSES] + ["top and unsorted"], 0.0)
    mb = float(1 << 20)
    for heap in root.iter("heap"):
        binned = 0
        for chunk in heap.iterfind("sizes/size"):
            low, total = int(chunk.attrib["from"]), int(chunk.attrib["total"])
            binned += total
            out[next(name for name, a, b in FREE_CHUNK_CLASSES if a <= low < b)] += total / mb
        free = sum(int(t.attrib["size"]) for t in heap.iterfind("total") if t.get("type") in ("fast", "rest"))
        out["top and unsorted"] += max(free - binned, 0) / mb
    return out


def trim_heap() -> bool | None:
    """Give the free pages of every arena back to the system (glibc's ``malloc_trim(0)``): the
    top of each heap and every whole page inside its free chunks (``madvise(MADV_DONTNEED)``; the
    addresses stay the heap's, and a page reused later is faulted in again, zeroed). Returns
    whether memory was released, or None where the C library is not glibc.

    The heap keeps holes of 64 KB-1 MB between the frames' long-lived arrays and grows by steps
    at full frame rate, with its memory in use flat; the holes' pages are what this releases."""
    libc = _libc()
    if libc is None:
        return None
    return bool(libc.malloc_trim(0))


#: seconds between two trims of the heap's free pages (``Runtime(heap_trim_s=...)``; 0: never)
HEAP_TRIM_S = 10.0


class HeapTrimmer:
    """Calls :func:`trim_heap` at most every ``period_s`` seconds, from the loop that calls
    :meth:`maybe_trim` (the runtime's, once per loop turn); ``period_s`` of 0 never trims.
    ``trims`` counts the calls and ``trim_s`` sums their time."""

    def __init__(self, period_s: float, clock: Callable[[], float] | None = None) -> None:
        if not period_s >= 0:
            raise ValueError(f"period_s must be >= 0, got {period_s}")
        self.period_s, self.clock = period_s, clock or time.monotonic
        self._last = self.clock()
        self.trims, self.trim_s = 0, 0.0

    def maybe_trim(self) -> bool:
        """Trim when ``period_s`` has passed since the last trim (or the start); returns whether it trimmed."""
        if self.period_s <= 0:
            return False
        now = self.clock()
        if now - self._last < self.period_s:
            return False
        trim_heap()
        self._last = self.clock()
        self.trims += 1
        self.trim_s += self._last - now
        return True
