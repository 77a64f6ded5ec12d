"""onboard.service.malloc_tuning: glibc's malloc arenas are capped in the onboard process, and the heap's
statistics tell memory in use from free memory.

Each arena probe runs in a fresh interpreter (the cap must be set before threads allocate), starts
8 threads that allocate at once and counts the heaps that glibc's ``malloc_info`` reports. The
statistics probe, in a fresh interpreter too, fills the heap and frees most of it."""
from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import pytest

from onboard.service.malloc_tuning import FREE_CHUNK_CLASSES, heap_free_by_size, heap_stats, limit_malloc_arenas

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="malloc arenas are glibc's")

PROBE = r"""
import ctypes, ctypes.util, re, sys, threading
{setup}
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
barrier = threading.Barrier(8)
def work():
    barrier.wait()
    for p in [libc.malloc(256) for _ in range(20000)]:
        libc.free(p)
threads = [threading.Thread(target=work) for _ in range(8)]
for t in threads: t.start()
for t in threads: t.join()
buf, size = ctypes.c_char_p(), ctypes.c_size_t()
libc.open_memstream.restype = ctypes.c_void_p
stream = libc.open_memstream(ctypes.byref(buf), ctypes.byref(size))
libc.malloc_info.argtypes, libc.fclose.argtypes = [ctypes.c_int, ctypes.c_void_p], [ctypes.c_void_p]
libc.malloc_info(0, stream)
libc.fclose(stream)
print("heaps", len(re.findall(r"<heap nr=", buf.value.decode())))
"""


def heaps(setup: str, env: dict[str, str] | None = None) -> int:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"} | (env or {})
    out = subprocess.run([sys.executable, "-c", PROBE.format(setup=setup)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120, check=True).stdout
    return int(re.search(r"heaps (\d+)", out).group(1))


def test_without_the_cap_threads_take_more_arenas():
    assert heaps("") > 2  # the probe can tell: glibc's own limit is 8 per core


def test_the_cap_holds_the_arenas():
    capped = ("from onboard.service.malloc_tuning import heap_stats, limit_malloc_arenas; "
              "assert limit_malloc_arenas(2) == 2")
    assert heaps(capped) <= 2


def test_the_onboard_entry_point_sets_the_cap():
    setup = ("from onboard.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert heaps(setup) <= 2


def test_the_environment_wins(monkeypatch):
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    assert limit_malloc_arenas(2) == 4


def test_bad_cap_is_refused():
    with pytest.raises(ValueError, match="arenas must be >= 1"):
        limit_malloc_arenas(0)


STATS_PROBE = r"""
import ctypes, ctypes.util, json
from onboard.service.malloc_tuning import heap_stats
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
before = heap_stats()
blocks = [libc.malloc(4000) for _ in range(50000)]  # 200 MB of small blocks, on the heap
full = heap_stats()
for i, p in enumerate(blocks):
    if i % 64:  # keep one block in 64: holes the heap cannot give back from its top
        libc.free(p)
print(json.dumps({"before": before, "full": full, "holes": heap_stats()}))
"""


def test_heap_stats_tell_memory_in_use_from_free_memory():
    import json
    out = subprocess.run([sys.executable, "-c", STATS_PROBE], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    r = json.loads(out)
    assert set(r["full"]) == {"in_use", "free", "mmapped"}
    assert r["full"]["in_use"] > r["before"]["in_use"] + 185  # MB: the 50,000 blocks of 4,000 bytes
    # freed in the middle of the heap: no longer in use, held by the arenas as free memory
    assert r["holes"]["in_use"] < r["full"]["in_use"] - 180
    assert r["holes"]["free"] > r["full"]["free"] + 180


SIZES_PROBE = r"""
import ctypes, ctypes.util, json
from onboard.service.malloc_tuning import heap_free_by_size
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.mallopt(-3, 1 << 22)  # M_MMAP_THRESHOLD: blocks below 4 MB from the heap
before = heap_free_by_size()
pairs = [(libc.malloc(200_000), libc.malloc(8192)) for _ in range(200)]  # an 8 KB block after each large one
for big, small in pairs:
    libc.free(big)  # 200 holes of 200 KB, each held apart from the next by a small block in use
print(json.dumps({"before": before, "holes": heap_free_by_size()}))
"""


def test_heap_free_by_size_puts_the_holes_in_their_class():
    import json
    out = subprocess.run([sys.executable, "-c", SIZES_PROBE], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    r = json.loads(out)
    assert list(r["holes"]) == [name for name, _, _ in FREE_CHUNK_CLASSES] + ["top and unsorted"]
    grown = {k: r["holes"][k] - r["before"][k] for k in r["holes"]}
    # 200 x 200 KB = 38 MB freed; the holes stay in chunks of 64 KB-1 MB (the last ones may join
    # the top chunk and go back to the system)
    assert grown["64 KB-1 MB"] > 30.0
    assert abs(grown["below 4 KB"]) < 1.0 and abs(grown["4-64 KB"]) < 1.0  # (a few neighbours may coalesce)


def test_heap_free_by_size_matches_the_free_total():
    sizes, stats = heap_free_by_size(), heap_stats()
    assert sizes is not None and stats is not None
    assert abs(sum(sizes.values()) - stats["free"]) < 0.05 * stats["free"] + 1.0


THRESHOLD_PROBE = r"""
import ctypes, ctypes.util, json
{setup}
from onboard.service.malloc_tuning import heap_stats
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.free(libc.malloc(8 << 20))  # a large temporary: glibc's own threshold rises to 8 MB
before = heap_stats()["mmapped"]
block = libc.malloc(3 << 19)  # 1.5 MB, like a frame's superpixel map
print(json.dumps({{"mapped_mb": heap_stats()["mmapped"] - before}}))
"""


def mapped_mb(setup: str) -> float:
    import json
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_MMAP_THRESHOLD_"}
    out = subprocess.run([sys.executable, "-c", THRESHOLD_PROBE.format(setup=setup)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])["mapped_mb"]  # after what the probe's setup prints


def test_without_a_fixed_threshold_a_large_temporary_sends_later_blocks_to_the_heap():
    assert mapped_mb("") < 0.1  # the probe can tell: the 1.5 MB block came from the heap


def test_the_fixed_threshold_maps_large_blocks_after_large_temporaries():
    setup = "from onboard.service.malloc_tuning import fix_mmap_threshold; assert fix_mmap_threshold() == 1 << 20"
    assert 1.4 < mapped_mb(setup) < 1.6


def test_the_onboard_entry_point_leaves_glibcs_threshold():
    """Fixed at 1 MB the loop loses a third of its frames (docs/onboard.md, "Soak"); the entry
    point leaves glibc's threshold to rise, and the runtime trims the heap instead."""
    setup = ("from onboard.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert mapped_mb(setup) < 0.1


def test_the_environment_threshold_wins(monkeypatch):
    from onboard.service.malloc_tuning import fix_mmap_threshold

    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "262144")
    assert fix_mmap_threshold() == 262144
    with pytest.raises(ValueError, match="nbytes must be >= 1"):
        fix_mmap_threshold(0)


TRIM_PROBE = r"""
import ctypes, ctypes.util, json
from onboard.service.malloc_tuning import heap_stats, trim_heap
def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.mallopt(-3, 1 << 22)  # M_MMAP_THRESHOLD: blocks below 4 MB from the heap
pairs = [(libc.malloc(200_000), libc.malloc(8192)) for _ in range(200)]
for big, _ in pairs:
    ctypes.memset(big, 1, 200_000)  # resident
for big, _ in pairs:
    libc.free(big)  # 38 MB of holes between small blocks in use: no trim of the top reaches them
held, heap = rss_mb(), heap_stats()
released = trim_heap()
print(json.dumps({"held": held, "trimmed": rss_mb(), "released": released, "heap": heap, "after": heap_stats()}))
"""


def test_trim_heap_gives_back_the_pages_of_the_holes():
    import json
    out = subprocess.run([sys.executable, "-c", TRIM_PROBE], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    r = json.loads(out)
    assert r["released"] is True
    assert r["trimmed"] < r["held"] - 30.0  # MB: the holes' pages are no longer resident
    assert abs(r["after"]["in_use"] - r["heap"]["in_use"]) < 1.0  # nothing in use was touched


def test_heap_trimmer_trims_once_per_period(monkeypatch):
    import onboard.service.malloc_tuning as mt

    calls: list[float] = []
    now = [100.0]
    monkeypatch.setattr(mt, "trim_heap", lambda: calls.append(now[0]) or True)
    trimmer = mt.HeapTrimmer(10.0, clock=lambda: now[0])
    for t in (100.0, 105.0, 109.9, 110.0, 115.0, 120.5, 121.0):
        now[0] = t
        trimmer.maybe_trim()
    assert calls == [110.0, 120.5]  # 10 s after the start, then 10 s after the last trim
    assert trimmer.trims == 2
    never = mt.HeapTrimmer(0.0, clock=lambda: now[0])
    now[0] = 1e6
    assert never.maybe_trim() is False and never.trims == 0
    with pytest.raises(ValueError, match="period_s must be >= 0"):
        mt.HeapTrimmer(-1.0)
