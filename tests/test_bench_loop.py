"""bench.loop's per-thread CPU accounting and its command line."""
from __future__ import annotations

import os
import threading
import time

import pytest

from bench import loop


def _spin(seconds: float) -> None:
    end = time.thread_time() + seconds  # this thread's own CPU, whatever else the process runs
    x = 0
    while time.thread_time() < end:
        x += 1
    time.sleep(0.3)  # idle before it ends: sampled at least once more with all its CPU


def test_thread_cpu_counts_each_group_including_threads_that_ended():
    cpu = loop.ThreadCpu(every_s=0.05)
    cpu.start()
    worker = threading.Thread(target=_spin, args=(0.4,), name="presegment_0")
    worker.start()
    worker.join()  # ended before the stop: counted up to its last sample
    time.sleep(0.2)
    groups = cpu.stop()
    assert groups.get("worker", 0.0) >= 0.38  # its 0.4 s, to the 10 ms clock tick
    assert groups.get("simulator", 0.0) == 0.0 and groups.get("drivers", 0.0) == 0.0
    assert groups.get("pipeline", 0.0) < 0.2  # the main thread slept and joined


def test_a_bad_variant_is_named_on_the_command_line_before_the_process_is_set_up(capsys, monkeypatch):
    def untouched() -> None:
        raise AssertionError("malloc set up before the arguments were checked")

    monkeypatch.setattr(loop, "limit_malloc_arenas", untouched)
    with pytest.raises(SystemExit):
        loop.main(["--variant", "learner.no_such_key=1", "--long-s", "0"])
    assert "no_such_key" in capsys.readouterr().err


def test_busy_processes_burn_cpu_while_the_row_runs_and_are_reaped_after():
    def cpu_s(pid: int) -> float:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    with loop.busy(2) as procs:
        time.sleep(1.0)
        assert all(p.poll() is None for p in procs)
        burnt = [cpu_s(p.pid) for p in procs]
    assert all(b > 0.05 for b in burnt), burnt  # CPU-bound, not sleeping
    assert all(p.returncode is not None for p in procs)


def test_a_negative_load_is_refused_on_the_command_line(capsys):
    with pytest.raises(SystemExit):
        loop.main(["--load", "-1", "--long-s", "0"])
    assert "--load must be at least 0" in capsys.readouterr().err


def test_set_niceness_reaches_every_thread_and_the_busy_processes_stay_at_zero():
    """In a child process (a lowered niceness cannot be raised back without root): a thread
    started before the call and one started after both run at the niceness set; with root, the
    process below 0 and its busy processes at 0."""
    import subprocess
    import sys

    code = """
import os, threading, time
from bench import loop
stop = threading.Event()
early = threading.Thread(target=stop.wait); early.start()
loop.set_niceness(7)
late = threading.Thread(target=stop.wait); late.start()
tids = [os.getpid(), early.native_id, late.native_id]
print([os.getpriority(os.PRIO_PROCESS, t) for t in tids])
if os.geteuid() == 0:
    loop.set_niceness(-5)
    with loop.busy(1) as procs:
        time.sleep(0.5)
        print(os.getpriority(os.PRIO_PROCESS, os.getpid()), os.getpriority(os.PRIO_PROCESS, procs[0].pid))
stop.set()
"""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.split("\n")
    assert lines[0] == "[7, 7, 7]"
    if os.geteuid() == 0:
        assert lines[1] == "-5 0"
