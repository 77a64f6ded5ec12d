"""The live loop: driver threads put messages on one queue; one thread runs the pipeline.

Every driver (and the simulated camera) delivers into one shared, bounded
:class:`~drivers.base.MessageSink`. :class:`Runtime` takes messages off it on the calling thread
(with ``torch.set_num_threads(1)``), feeds them to the :class:`~onboard.core.pipeline.Pipeline`
and hands the outputs to :class:`~onboard.report.outputs.RunOutputs` and the recorder.

Camera frames that queue up while the pipeline is busy are dropped, all but the newest
(proprioception is never dropped: it is cheap and the estimator needs all of it); dropped frames
are counted and are not recorded, nor their truth.

Recorded as taken: each message the loop takes off the queue to be fed (the decision that it is
fed, not dropped) is recorded then, as it will be replayed, in the order it will be fed, before
the pipeline reaches it. While the pipeline feeds a message, the early taker
(:mod:`onboard.run.taker`; with the live queue, and a recorder or the worker) takes what is
queued ahead of the next frame, whose place no decision on frames changes. So a kill loses only
what was still in the queue (what arrived since the newest queued frame, at most a camera
period, or without the early taker what arrived while the pipeline worked on one frame) and
what the recorder had not flushed (:mod:`onboard.recording.chunk_flush`: each input on the disk
within ``output.record_flush_s`` of its arrival), not the backlog behind a slow pipeline. A stop
(``done``, a signal, the supervisor) takes nothing more and feeds what was taken, so a stopped
run's recording holds exactly what the pipeline saw and a replay reproduces the run's outputs;
at a kill the recording may end with inputs the pipeline never reached.

Superpixels and features ahead (``presegment``, on by default): a worker thread segments each
kept frame (OpenCV), computes its superpixel features (Kornia on CPU tensors; both release the
GIL in their kernels) and the superpixels' adjacency the map is smoothed over, as soon as it is
taken off the queue. While the pipeline thread feeds anything (a frame or proprioception) and
no frame is taken ahead of it, the early taker takes the next frame as it arrives and starts the
worker on it; when the pipeline reaches a frame, it also takes what arrived meanwhile. So the two
cores work on consecutive frames, and the pipeline waits for the worker only on a frame that
arrived late in the one before (``python -m bench.loop``: docs/onboard.md, "Frames ahead"). All
three are pure functions of the image, and with a recorder the worker works on the JPEG round
trip that the pipeline will be fed (the loop encodes the JPEG as it records the frame, the worker
decodes it), so the outputs and the recording are those of a run without it.

The heap's free pages (``heap_trim_s``, every 10 s by default): glibc keeps the holes between the
frames' long-lived arrays mapped and resident, so at full frame rate the resident memory grows
by steps while the memory in use stays flat; the loop gives those pages back
(:class:`~onboard.service.malloc_tuning.HeapTrimmer`, docs/onboard.md, "Soak").
"""
from __future__ import annotations

import math
import queue
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Any, Protocol, TextIO

import torch

from drivers.base import MessageSink
from drivers.messages import CameraFrame
from onboard.core.frames import FrameResult, FrameTruth
from onboard.core.pipeline import Pipeline
from onboard.recording.jpeg import encode_jpeg
from onboard.recording.recorder import Recorder
from onboard.report.outputs import RunOutputs
from onboard.run.lag import LagMonitor
from onboard.run.presegment import Ahead as Ahead
from onboard.run.presegment import as_replayed
from onboard.run.presegment import presegment as presegment
from onboard.run.presegment_process import PresegmentProcess
from onboard.run.taker import FRAMES_ONLY_EVERY_S, TAKE_EVERY_S, EarlyTaker
from onboard.service.health import fmt_eta
from onboard.service.malloc_tuning import HEAP_TRIM_S, HeapTrimmer
from onboard.service.supervisor import Supervisor

__all__ = ["FINISH_S", "HEAP_TRIM_S", "LATENCIES_KEPT", "Ahead", "Runtime", "RuntimeStats", "presegment", "process"]

#: frame-to-map latencies a run keeps (the latest; its summary's median is theirs): 100,000 frames
#: are 1.9 hours at 15 frames/s and 3 MB, so a run of any length holds a bounded record
LATENCIES_KEPT = 100_000
#: seconds a stop may take to feed what was taken and recorded (in a live run a frame and the
#: messages around it, well under a second; a pipeline slower than its proprioception holds more)
FINISH_S = 5.0


class Job(Protocol):
    """The worker's job on one frame (a ``Future``, or the process worker's own)."""

    def result(self) -> Any: ...

    def cancel(self) -> bool: ...


class Workers(Protocol):
    """Where the worker runs: a ``ThreadPoolExecutor`` of one thread, or a
    :class:`~onboard.run.presegment_process.PresegmentProcess`."""

    def submit(self, fn: Any, /, *args: Any) -> Any: ...

    def shutdown(self, wait: bool = True) -> None: ...


class Collector(Protocol):
    """Where the runtime hands every pipeline output when asked to (a list is one)."""

    def extend(self, outputs: Iterable[Any], /) -> None: ...


@dataclass
class RuntimeStats:
    messages: int = 0
    frames: int = 0
    frames_dropped: int = 0
    frames_presegmented: int = 0  # frames fed with the superpixels the worker computed ahead
    recorded_not_fed: int = 0  # taken and recorded, left unfed when the stop ran out of FINISH_S
    # frame capture (t_host) -> its map, host clock, of the latest LATENCIES_KEPT frames; a caller
    # may pass its own container (anything with append)
    latency_s: deque[float] | list[float] = field(default_factory=lambda: deque(maxlen=LATENCIES_KEPT))


def process(pipeline: Pipeline, msg: Any, recorder: Recorder | None, outputs: RunOutputs | None,
            ahead: Ahead | None = None, stats: RuntimeStats | None = None, *, recorded: bool = False) -> list[Any]:
    """Record one input, feed it, hand its outputs on (shared by live runs and replay).

    ``recorded``: the input is in the recording already, as ``msg`` (the runtime records what it
    takes, :meth:`Runtime._take`); only its outputs are written. ``ahead``: :func:`presegment`
    of this camera frame (with a recorder, of its JPEG), fed in its place (counted in ``stats``).
    """
    if recorder is not None and not recorded:
        msg = recorder.write_input(msg)
    if ahead is not None:
        msg = ahead.segmented
        if stats is not None:
            stats.frames_presegmented += 1
    outs = pipeline.feed(msg)
    for out in outs:
        view = outputs.add(out) if outputs is not None else None
        if recorder is not None:
            recorder.write_outputs([out], pipeline.config.grid, view)
    return outs


def _frame_waiter(sink: Any) -> Callable[[float], None]:
    """``wait(timeout)``: returns as a new frame is put on ``sink`` (or after ``timeout``)."""
    seen = sink.latest_puts

    def wait(timeout: float) -> None:
        nonlocal seen
        seen = sink.wait_for_latest(seen, timeout)
    return wait


def _result(job: Job) -> Ahead | None:
    try:
        return job.result()
    except Exception:
        return None


#: Default for ``progress``: the ``sys.stderr`` of the moment the runtime is made, not of import
#: time (a default argument of ``sys.stderr`` would keep a stream that was replaced since, e.g. by
#: pytest's capture, and write to it after it closed).
STDERR: Any = object()


class Runtime:
    """Runs the pipeline on messages from ``sink`` until ``done()`` or ``stop()``.

    ``supervisor`` (:class:`~onboard.service.supervisor.Supervisor`): sees every message and output and
    is ticked once per loop turn (device events, health, checkpoints, the watchdog); the loop
    ends when it says so (a stop signal, a required device silent). ``duration_s``: the run's
    expected length, for the progress line's ETA. ``heap_trim_s``: seconds between two trims of
    the heap's free pages, once per loop turn (:data:`HEAP_TRIM_S`; 0: never); ``heap`` counts them.
    ``presegment_worker`` (``perception.presegment_worker``): ``"thread"``, or ``"process"`` for a
    :class:`~onboard.run.presegment_process.PresegmentProcess` (started with the runtime; :meth:`ready`).
    """

    def __init__(self, pipeline: Pipeline, sink: MessageSink, *, recorder: Recorder | None = None,
                 outputs: RunOutputs | None = None, clock: Callable[[], float] = time.monotonic,
                 progress: TextIO | None = STDERR, progress_every_s: float = 2.0,
                 collect: Collector | None = None,
                 presegment: bool = True, supervisor: Supervisor | None = None,
                 duration_s: float | None = None, heap_trim_s: float = HEAP_TRIM_S,
                 presegment_worker: str = "thread") -> None:
        self.pipeline, self.sink, self.recorder, self.outputs = pipeline, sink, recorder, outputs
        self.presegment = presegment
        if presegment_worker not in ("thread", "process"):
            raise ValueError(f"presegment_worker must be 'thread' or 'process', got {presegment_worker!r}")
        # the worker's process starts now: it imports for a few seconds while the devices start
        self._process = PresegmentProcess(pipeline) if presegment and presegment_worker == "process" else None
        self.clock = clock
        self.progress = sys.stderr if progress is STDERR else progress
        self.progress_every_s = progress_every_s
        self.supervisor = supervisor
        self.duration_s = duration_s
        self.collect = collect  # when given, every pipeline output is appended to it
        self.stats = RuntimeStats()
        self.heap = HeapTrimmer(heap_trim_s, clock)
        self._stop = False
        self._kept_ids: deque[int] = deque(maxlen=8)  # the latest frames taken to be fed (their truth follows)
        self._taker: EarlyTaker | None = None  # with a live queue, and a recorder or a worker (onboard.run.taker)
        self._superseded = 0  # of the sink's superseded frames, those counted in stats.frames_dropped
        say = (lambda text: print(f"[onboard] {text}", file=self.progress, flush=True)) if self.progress else print
        self.lag = LagMonitor(say=say if self.progress is not None else (lambda text: None), clock=clock)

    def stop(self) -> None:
        self._stop = True

    def ready(self) -> bool:
        """Wait for the worker to take frames (a worker process imports for a few seconds after the
        runtime is made: a session calls this before it starts the devices); False when the worker
        process did not start or has gone (the pipeline thread then segments every frame)."""
        return self._process is None or self._process.wait_ready()

    def _take(self, msgs: list[Any], pending: deque[Any], ahead: dict[int, Job],
              workers: Workers | None) -> None:
        """Queue ``msgs`` behind ``pending``, all camera frames but the newest dropped (with their
        truth), each kept one recorded now, as it will be fed, and start the worker on that newest
        frame. ``pending`` holds no frame when ``msgs`` may hold one: the loop takes when
        ``pending`` is empty and as the frame it held is fed; the early taker's ``msgs`` hold one
        only when ``pending`` holds none (:meth:`_early_drain`)."""
        frames = [m for m in msgs if isinstance(m, CameraFrame)]
        self.stats.frames_dropped += len(frames[:-1])
        superseded = getattr(self.sink, "superseded", 0)  # dropped at the source, newest kept
        self.stats.frames_dropped += superseded - self._superseded
        self._superseded = superseded
        if frames:
            self._kept_ids.append(frames[-1].frame_id)
        for m in msgs:
            if (isinstance(m, CameraFrame) and m is not frames[-1]) or self._dropped_truth(m):
                continue
            pending.append(self._record(m, ahead, workers))

    def _record(self, msg: Any, ahead: dict[int, Job], workers: Workers | None) -> Any:
        """``msg`` recorded (with a recorder) and returned as it is to be fed; a camera frame's
        superpixels started on the worker (with a recorder, on the JPEG the loop encodes and
        records: the worker decodes it, the round trip replay reads back)."""
        rec = self.recorder
        if isinstance(msg, CameraFrame):
            if rec is not None:
                self.pipeline.check_image(msg)  # a frame the pipeline refuses is refused before it is recorded
            if workers is not None:
                jpeg = None
                if rec is not None:
                    jpeg = encode_jpeg(msg.image, rec.jpeg_quality)
                    rec.write_input(msg, jpeg=jpeg)
                ahead[id(msg)] = workers.submit(presegment, self.pipeline, msg, jpeg)
                return msg
        return msg if rec is None else rec.write_input(msg)

    def _dropped_truth(self, msg: Any) -> bool:
        """The truth of a frame that was dropped (here or at the source): not fed, not recorded."""
        return isinstance(msg, FrameTruth) and msg.frame_id not in self._kept_ids

    def run(self, done: Callable[[], bool] = lambda: False, drain_s: float = 0.5,
            late_s: float = math.inf) -> RuntimeStats:
        """Feed messages until ``stop()`` or the supervisor ends the run, or ``done()`` (looked at
        every message) is true: then for ``drain_s`` more (the messages in flight arrive), and
        while messages are still queued, for at most ``late_s`` more. A live session passes
        ``late_s=0``: its duration is exact even when the pipeline is behind (what is still queued
        then is past its use: it is neither fed nor recorded). Then what was taken off the queue
        is fed when it was recorded (a recorder; for at most :data:`FINISH_S`), so the recording
        is what the pipeline saw."""
        torch.set_num_threads(1)
        workers: Workers | None = None
        if self._process is not None:
            workers = self._process
            if not self.ready():
                print(f"[onboard] {self._process.failure}; superpixels on the pipeline thread", file=self.progress
                      or sys.stderr, flush=True)
        elif self.presegment:
            workers = ThreadPoolExecutor(1, thread_name_prefix="presegment")
        try:
            return self._run(done, drain_s, late_s, workers)
        finally:
            if workers is not None:
                workers.shutdown(wait=True)

    def _run(self, done: Callable[[], bool], drain_s: float, late_s: float,
             workers: Workers | None) -> RuntimeStats:
        self._t_start = self.clock()
        pending: deque[Any] = deque()  # taken off the queue (and recorded), not yet fed, in order
        ahead: dict[int, Job] = {}  # id(frame) -> the worker's job on it
        # a live queue (newest frames only, MessageSink) and something to take early for
        live = CameraFrame in getattr(self.sink, "latest", ()) and hasattr(self.sink, "drain_ahead_of_latest")
        self._taker = None
        if live and (self.recorder is not None or workers is not None):
            wake = _frame_waiter(self.sink) if workers is not None else None
            self._taker = EarlyTaker(lambda: self._early_drain(pending, workers),
                                     lambda msgs: self._take(msgs, pending, ahead, workers),
                                     every_s=TAKE_EVERY_S if self.recorder is not None else FRAMES_ONLY_EVERY_S,
                                     wake=wake)
        with self._taker if self._taker is not None else nullcontext():
            return self._loop(done, drain_s, late_s, workers, pending, ahead)

    def _early_drain(self, pending: deque[Any], workers: Workers | None) -> list[Any]:
        """What the early taker takes while the loop feeds a message: with a worker and no frame
        taken ahead yet, everything queued, the newest frame with it (the worker is idle: it
        starts on that frame now); else what is queued ahead of the queued frame (its fate, fed
        or superseded, is decided when the pipeline is ready for it)."""
        if workers is not None and not any(isinstance(m, CameraFrame) for m in pending):
            return self.sink.drain()
        return self.sink.drain_ahead_of_latest()

    def _loop(self, done: Callable[[], bool], drain_s: float, late_s: float, workers: Workers | None,
              pending: deque[Any], ahead: dict[int, Job]) -> RuntimeStats:
        last_report = self._t_start
        finishing_at: float | None = None
        sup = self.supervisor
        try:
            while not self._stop:
                if finishing_at is None and done():  # looked at every turn: the duration is exact
                    finishing_at = self.clock() + drain_s  # let the last messages in flight arrive
                    if sup is not None:
                        sup.monitor.ending = True  # devices going quiet now is the end, not a fault
                if finishing_at is not None and self.clock() >= finishing_at and (
                        (not pending and not len(self.sink)) or self.clock() >= finishing_at + late_s):
                    break  # what is still queued is past its use: not fed (its frames count as dropped)
                if not pending:
                    try:
                        first = self.sink.get(timeout=0.05)
                    except queue.Empty:
                        if sup is not None and sup.tick(0, self.line):
                            break
                        continue
                    self._take([first, *self.sink.drain()], pending, ahead, workers)
                msg = pending.popleft()
                self._feed(msg, pending, ahead, workers, take=True)
                if pending and not isinstance(msg, CameraFrame):
                    continue  # a loop turn ends after each frame and when the queue is worked through
                now = self.clock()
                if self.progress is not None and now - last_report >= self.progress_every_s:
                    last_report = now
                    self.report()
                self.heap.maybe_trim()
                if sup is not None and sup.tick(len(self.sink), self.line):
                    break
            self._finish(pending, ahead)
        finally:
            # what was taken and not fed (an error; a stop without a recorder) counts as dropped, as what is left queued
            self.stats.frames_dropped += sum(isinstance(m, CameraFrame) for m in pending)
            self.stats.frames_dropped += getattr(self.sink, "superseded", 0) - self._superseded
            for job in ahead.values():
                job.cancel()
        return self.stats

    def _feed(self, msg: Any, pending: deque[Any], ahead: dict[int, Job],
              workers: Workers | None, take: bool) -> None:
        """Feed ``msg`` (taken and recorded). With ``take``: a frame of the worker's first takes
        what arrived meanwhile, and while a frame is fed the early taker takes what is queued
        ahead of the next frame (:mod:`onboard.run.taker`); without it nothing more is taken."""
        job = ahead.pop(id(msg), None)
        if job is not None and take and workers is not None:
            # one frame ahead: what arrived meanwhile is queued now, and the worker starts on
            # its newest frame while this one is fed (both cores busy)
            self._take(self.sink.drain(), pending, ahead, workers)
        self.stats.messages += 1
        if self.supervisor is not None:
            self.supervisor.on_message(msg)
        pre = _result(job) if job is not None else None
        if job is not None and pre is None and self.recorder is not None:
            msg = self._round_trip(msg)  # the worker failed: fed what was recorded (the pipeline says what is wrong)
        with self._taker.busy() if take and self._taker is not None else nullcontext():
            outs = process(self.pipeline, msg, self.recorder, self.outputs, pre, self.stats, recorded=True)
        self._outputs(outs)

    def _round_trip(self, frame: CameraFrame) -> CameraFrame:
        """``frame`` as it was recorded and replay reads it back (the JPEG encoding is deterministic)."""
        assert self.recorder is not None
        return as_replayed(frame, encode_jpeg(frame.image, self.recorder.jpeg_quality))

    def _finish(self, pending: deque[Any], ahead: dict[int, Job]) -> None:
        """The run stops: nothing more is taken; what was taken was recorded, so it is fed (for at
        most :data:`FINISH_S`; what is left then is in the recording, not fed, as at a kill).
        Without a recorder it is left, like what is still queued."""
        if self.recorder is None:
            return
        end = self.clock() + FINISH_S
        while pending and self.clock() < end:
            self._feed(pending.popleft(), pending, ahead, None, take=False)
        self.stats.recorded_not_fed = len(pending)

    def _outputs(self, outs: list[Any]) -> None:
        """What a message produced: collected, seen by the supervisor, frames counted and timed."""
        if self.collect is not None:
            self.collect.extend(outs)
        for out in outs:
            if self.supervisor is not None:
                self.supervisor.on_output(out)
            if isinstance(out, FrameResult):
                self.stats.frames += 1
                self.stats.latency_s.append(self.clock() - out.t)
                self.lag.update(self.stats.frames + self.stats.frames_dropped, self.stats.frames_dropped)

    def line(self) -> str:
        """The progress line (under 120 characters with its ``[onboard]`` prefix): elapsed of the
        total and the ETA where the duration is known, frames processed (and dropped, when any), samples
        (+traversable/-non-traversable), the latest AUC per memory where there is truth,
        PAUSED, CPU per frame and the devices that are not OK."""
        p = self.pipeline
        elapsed = self.clock() - getattr(self, "_t_start", self.clock())
        parts = [f"t {fmt_eta(elapsed, self.duration_s)}",
                 f"frames {self.stats.frames}" + (f" ({self.stats.frames_dropped} dropped)"
                                                   if self.stats.frames_dropped else ""),
                 f"+{p.stats.samples_traversable}/-{p.stats.samples_non_traversable}"]
        if self.outputs is not None and self.outputs.metrics:
            m = self.outputs.metrics[-1]
            parts.append(f"{m.environment} " + " ".join(
                f"{k}:{'-' if v is None else f'{v:.2f}'}" for k, v in m.auc.items()))
        if p.labelling_paused:
            parts.append("PAUSED")
        health = self.supervisor.health_text() if self.supervisor is not None else ""
        if health:
            parts.append(health)
        return " | ".join(parts)[:109]  # the device list is what a very long line loses

    def report(self) -> None:
        print(f"[onboard] {self.line()}", file=self.progress, flush=True)
