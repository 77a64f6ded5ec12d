"""The runtime's worker in a process of its own (``perception.presegment_worker = "process"``).

The worker (:func:`onboard.run.runtime.presegment`: superpixels, features, adjacency, look-alikes)
makes a few dozen short numpy, torch and OpenCV calls per frame, and each gives the interpreter
lock up and then has to win it back from the pipeline thread and the drivers. Here the same
function runs in a child process, which shares no interpreter lock with them.

Transport: shared memory for what is large, the pipe for what is small.

- Each frame's image goes to the child through one of :data:`SLOTS` slots of anonymous shared
  memory (``os.memfd_create``, its descriptor handed to the child), not pickled through the pipe.
  A recorded frame's JPEG (tens of kB) goes on the pipe instead; the child decodes it, as replay
  will, and writes the decoded image back into the slot.
- The ``(H, W)`` label map comes back in the same slot.
- The features, the adjacency and the spreading's factor (about 1 MB at 640x480) are pickled on the pipe.

The child is a fresh interpreter (forking a process whose driver threads hold locks is unsafe, and
multiprocessing's ``spawn`` would import the parent's main module again). It builds its own
:class:`~onboard.core.pipeline.Pipeline` from the same configuration and camera, so there is one
wiring and one configuration, and it computes exactly what the thread would (it inherits the
environment, so its BLAS pools have the parent's thread count, ``OPENBLAS_NUM_THREADS`` from
``onboard/__init__.py``, and their rounding). It ignores SIGINT, SIGTERM and SIGHUP: the parent
decides when it stops. It ends when the parent closes the pipe, which also happens when the parent
is killed.

A job the child cannot do (a bad frame, the child gone) fails, and the runtime then feeds the plain
frame: the pipeline segments it itself and says what is wrong, as it does when the worker thread
fails. A dead child is not restarted; each later frame is segmented on the pipeline thread.
"""
from __future__ import annotations

import dataclasses
import mmap
import os
import signal
import socket
import subprocess
import sys
import tempfile
import weakref
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from drivers.messages import CameraFrame
from onboard.run.presegment import Ahead, presegment

__all__ = ["SLOTS", "START_TIMEOUT_S", "PresegmentProcess"]

#: shared-memory slots: frames on their way to the child or back (the runtime has at most two
#: jobs out: the frame it feeds next and the one after it)
SLOTS = 3
_NONE = np.empty(0, np.uint8)  # in place of the arrays a slot carries
#: seconds the child may take to start (a fresh interpreter importing torch and OpenCV)
START_TIMEOUT_S = 60.0


class _Slot:
    """Views of one shared-memory slot: an ``(H, W, 3)`` uint8 image and an ``(H, W)`` int32 label map."""

    def __init__(self, memory: mmap.mmap, index: int, height: int, width: int) -> None:
        pixels = height * width
        start = index * _slot_bytes(height, width)
        self.image = np.frombuffer(memory, np.uint8, pixels * 3, start).reshape(height, width, 3)
        self.labels = np.frombuffer(memory, np.int32, pixels, start + pixels * 3).reshape(height, width)


def _slot_bytes(height: int, width: int) -> int:
    return height * width * 7  # three bytes of image and an int32 label a pixel


def _child(conn_fd: int, memory_fd: int) -> None:
    """The child's loop: its settings first, then a job at a time until the pipe closes or says stop."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    conn = Connection(conn_fd)
    config, camera = conn.recv()
    import torch

    from onboard.core.pipeline import Pipeline

    torch.set_num_threads(1)
    pipeline = Pipeline(config, camera)
    memory = mmap.mmap(memory_fd, SLOTS * _slot_bytes(camera.height, camera.width))
    slots = [_Slot(memory, i, camera.height, camera.width) for i in range(SLOTS)]
    conn.send(("ready",))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if job[0] == "stop":
            return
        _, job_id, index, frame, jpeg = job
        slot = slots[index]
        reply: tuple[Any, ...]
        try:
            ahead = presegment(pipeline, dataclasses.replace(frame, image=slot.image), jpeg).segmented
            if jpeg is not None:
                slot.image[...] = ahead.frame.image  # the decoded JPEG, which the parent has not got
            slot.labels[...] = ahead.segments
            reply = ("ok", job_id, dataclasses.replace(ahead, frame=dataclasses.replace(ahead.frame, image=_NONE),
                                                       segments=_NONE))
        except Exception as exc:  # the parent's pipeline says what is wrong with the frame
            reply = ("error", job_id, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


class _Job:
    """One frame's job: :meth:`result` waits for the child's reply (jobs finish in order)."""

    def __init__(self, owner: PresegmentProcess | None, job_id: int, slot: int, error: str | None = None,
                 image: np.ndarray | None = None) -> None:
        self._owner, self.job_id, self.slot = owner, job_id, slot
        self.image = image  # the frame's own image when it is fed as it is (no JPEG round trip)
        self._reply: Any = None
        self._error = error
        self.done = error is not None

    def settle(self, reply: Any = None, error: str | None = None) -> None:
        self._reply, self._error, self.done = reply, error, True

    def result(self) -> Any:
        """The :class:`~onboard.run.runtime.Ahead` of the frame; RuntimeError when it failed."""
        while not self.done:
            assert self._owner is not None
            self._owner.receive_one()
        if self._error is not None:
            raise RuntimeError(self._error)
        return self._reply

    def cancel(self) -> bool:
        return False  # the child works on it already; its reply is read or dropped at close


class PresegmentProcess:
    """A child process running :func:`~onboard.run.runtime.presegment`; :meth:`submit` takes the place
    of ``ThreadPoolExecutor.submit(presegment, pipeline, frame, jpeg)``.

    Start it early (the child imports for a few seconds) and :meth:`wait_ready` before the first frame;
    :meth:`close` ends it (also at interpreter exit, or when the object is collected).
    """

    def __init__(self, pipeline: Any) -> None:
        height, width = pipeline.camera.height, pipeline.camera.width
        self._check_image = pipeline.check_image
        # anonymous shared memory, handed to the child as a descriptor: nothing named to clean up
        memory_fd = os.memfd_create("presegment") if hasattr(os, "memfd_create") else tempfile.TemporaryFile().fileno()
        os.ftruncate(memory_fd, SLOTS * _slot_bytes(height, width))
        self._memory = mmap.mmap(memory_fd, SLOTS * _slot_bytes(height, width))
        self._slots = [_Slot(self._memory, i, height, width) for i in range(SLOTS)]
        ours, theirs = socket.socketpair()
        # a module of its own run by the interpreter (not multiprocessing's spawn, which imports the
        # parent's main module again, and fork, which copies the drivers' held locks)
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from onboard.run.presegment_process import _child; _child({theirs.fileno()}, "
                                   f"{memory_fd})"],
            pass_fds=(theirs.fileno(), memory_fd), stdin=subprocess.DEVNULL)
        theirs.close()
        os.close(memory_fd)
        self._conn = Connection(ours.detach())
        config = pipeline.config.replace(learner={"fleet_prior": ""})  # the child learns nothing
        self._conn.send((config, pipeline.camera))
        self._ready = False
        self.failure: str | None = None  # why the child is gone, once it is
        self._next_id = 0
        self._out: dict[int, _Job] = {}  # submitted, not yet replied to, by job id
        self._finalizer = weakref.finalize(self, _stop, self._conn, self._process)

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> bool:
        """Wait for the child to have started; False (and :attr:`failure` set) if it did not, or
        has gone since (each later job then fails at once, nothing sent)."""
        if self.failure is not None:
            return False
        if self._ready:
            return True
        try:
            if not self._conn.poll(timeout_s):
                raise TimeoutError(f"not ready within {timeout_s:g} s")
            self._ready = self._conn.recv() == ("ready",)
        except (EOFError, OSError, TimeoutError) as exc:
            self._fail(f"the presegment process did not start: {exc}")
        return self._ready

    def submit(self, _fn: Any, _pipeline: Any, frame: CameraFrame, jpeg: bytes | None = None) -> _Job:
        """Start the child on ``frame`` (with ``jpeg``: on its JPEG round trip); ``_fn`` and
        ``_pipeline`` are the thread pool's call (``presegment``, the pipeline), taken as given."""
        job_id = self._next_id
        self._next_id += 1
        if not self.wait_ready():
            return _Job(None, job_id, -1, self.failure)
        try:
            self._check_image(frame)
        except ValueError as exc:
            return _Job(None, job_id, -1, str(exc))
        slot = job_id % SLOTS
        for other in list(self._out.values()):  # the slot's last job must be read before it is reused
            if other.slot == slot:
                while not other.done:
                    self.receive_one()
        if jpeg is None:
            self._slots[slot].image[...] = frame.image
        job = _Job(self, job_id, slot, image=frame.image if jpeg is None else None)
        try:
            self._conn.send(("job", job_id, slot, dataclasses.replace(frame, image=_NONE), jpeg))
        except (BrokenPipeError, OSError) as exc:
            self._fail(f"the presegment process is gone: {exc}")
            job.settle(error=self.failure)
            return job
        self._out[job_id] = job
        return job

    def receive_one(self) -> None:
        """Read the child's next reply and settle its job (every outstanding job fails if the child is gone)."""
        try:
            reply = self._conn.recv()
        except (EOFError, OSError) as exc:
            self._fail(f"the presegment process is gone: {exc or 'its pipe closed'}")
            return
        job = self._out.pop(reply[1])
        if reply[0] != "ok":
            job.settle(error=reply[2])
            return
        slot = self._slots[job.slot]
        seg = reply[2]
        image = job.image if job.image is not None else slot.image.copy()
        frame = dataclasses.replace(seg.frame, image=image)
        job.settle(Ahead(dataclasses.replace(seg, frame=frame, segments=slot.labels.copy())))

    def _fail(self, why: str) -> None:
        self.failure = self.failure or why
        for job in self._out.values():
            job.settle(error=self.failure)
        self._out.clear()

    def close(self) -> None:
        self._finalizer()

    def shutdown(self, wait: bool = True) -> None:
        """``ThreadPoolExecutor.shutdown``'s name for :meth:`close`."""
        self.close()


def _stop(conn: Connection, process: subprocess.Popen, timeout_s: float = 5.0) -> None:
    try:
        conn.send(("stop",))
    except (BrokenPipeError, OSError):
        pass
    conn.close()
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout_s)
