"""The live loop: driver threads put messages on one queue; one thread runs the pipeline.

Every driver (and the simulated camera) delivers into one shared, bounded
:class:`~drivers.base.MessageSink`. :class:`Runtime` takes messages off it on the calling thread
(with ``torch.set_num_threads(1)``), records each one as it will be replayed, feeds it to the
:class:`~onboard.pipeline.Pipeline` and hands the outputs to :class:`~onboard.outputs.RunOutputs`
and the recorder.

Camera frames that queue up while the pipeline is busy are dropped, all but the newest
(proprioception is never dropped: it is cheap and the estimator needs all of it); dropped frames
are counted and are not recorded, so the recording holds exactly what the pipeline saw and a
replay reproduces the run's outputs.

Superpixels and features ahead (``presegment``, on by default): when a batch taken off the queue
holds a frame, a worker thread segments it (OpenCV) and computes its superpixel features (Kornia on
CPU tensors; both release the GIL in their kernels) while the pipeline thread works through the
messages queued before it, so on two cores they mostly overlap the learning those messages cause.
Both are pure functions of the image, and with a recorder the worker works on the JPEG round trip
that the pipeline will be fed, so the outputs and the recording are those of a run without it.
"""
from __future__ import annotations

import dataclasses
import queue
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TextIO

import torch

from drivers.base import MessageSink
from drivers.messages import CameraFrame
from onboard.health import fmt_eta
from onboard.outputs import RunOutputs
from onboard.evaluation import FrameTruth
from onboard.pipeline import FrameResult, Pipeline, SegmentedFrame
from onboard.recording import Recorder, decode_jpeg, encode_jpeg, quantize_t
from onboard.supervisor import Supervisor

__all__ = ["Runtime", "RuntimeStats", "presegment", "process"]


@dataclass
class RuntimeStats:
    messages: int = 0
    frames: int = 0
    frames_dropped: int = 0
    frames_presegmented: int = 0  # frames fed with the superpixels the worker computed ahead
    latency_s: list[float] | None = None  # frame capture (t_host) -> its map, host clock

    def __post_init__(self) -> None:
        self.latency_s = [] if self.latency_s is None else self.latency_s


def process(pipeline: Pipeline, msg: Any, recorder: Recorder | None, outputs: RunOutputs | None,
            ahead: SegmentedFrame | None = None, stats: RuntimeStats | None = None) -> list[Any]:
    """Record one input, feed it, hand its outputs on (shared by live runs and replay).

    ``ahead``: :func:`presegment` of this camera frame; the frame is recorded as it came and
    ``ahead`` is fed in its place (counted in ``stats``).
    """
    if recorder is not None:
        msg = recorder.write_input(msg)
    if ahead is not None:
        msg = ahead
        if stats is not None:
            stats.frames_presegmented += 1
    outs = pipeline.feed(msg)
    if outputs is not None:
        outputs.add_input(msg)
    for out in outs:
        view = outputs.add(out) if outputs is not None else None
        if recorder is not None:
            recorder.write_outputs([out], pipeline, view)
    return outs


def presegment(pipeline: Pipeline, frame: CameraFrame, recorder: Recorder | None) -> SegmentedFrame:
    """``frame`` as :func:`process` will feed it, with its superpixels and their features: the
    frame itself, or with a recorder its JPEG round trip (what replay reads back; the recorder
    encodes the same way, so recording the original writes the same bytes)."""
    pipeline.check_image(frame)  # a bad frame is left to the pipeline, which says what is wrong
    if recorder is not None:
        frame = dataclasses.replace(frame, t_host=quantize_t(frame.t_host),
                                    image=decode_jpeg(encode_jpeg(frame.image, recorder.jpeg_quality)))
    segments = pipeline.segment(frame.image)
    return SegmentedFrame(frame, segments, pipeline.features(frame.image, segments))


def _result(job: Future) -> SegmentedFrame | None:
    try:
        return job.result()
    except Exception:  # noqa: BLE001 - a bad frame: the pipeline meets it again and says what is wrong
        return None


#: Default for ``progress``: the ``sys.stderr`` of the moment the runtime is made, not of import
#: time (a default argument of ``sys.stderr`` would keep a stream that was replaced since, e.g. by
#: pytest's capture, and write to it after it closed).
STDERR: Any = object()


class Runtime:
    """Runs the pipeline on messages from ``sink`` until ``done()`` or ``stop()``.

    ``supervisor`` (:class:`~onboard.supervisor.Supervisor`): sees every message and output and
    is ticked once per loop turn (device events, health, checkpoints, the watchdog); the loop
    ends when it says so (a stop signal, a required device silent). ``duration_s``: the run's
    expected length, for the progress line's ETA.
    """

    def __init__(self, pipeline: Pipeline, sink: MessageSink, *, recorder: Recorder | None = None,
                 outputs: RunOutputs | None = None, clock: Callable[[], float] = time.monotonic,
                 progress: TextIO | None = STDERR, progress_every_s: float = 2.0,
                 collect: list | None = None,
                 presegment: bool = True, supervisor: Supervisor | None = None,
                 duration_s: float | None = None) -> None:
        self.pipeline, self.sink, self.recorder, self.outputs = pipeline, sink, recorder, outputs
        self.presegment = presegment
        self.clock = clock
        self.progress = sys.stderr if progress is STDERR else progress
        self.progress_every_s = progress_every_s
        self.supervisor = supervisor
        self.duration_s = duration_s
        self.collect = collect  # when given, every pipeline output is appended to it
        self.stats = RuntimeStats()
        self._stop = False
        self._dropped_ids: set[int] = set()

    def stop(self) -> None:
        self._stop = True

    def _select(self, batch: list[Any]) -> list[Any]:
        """Drop every queued camera frame but the newest (and the truth of dropped frames)."""
        frames = [i for i, m in enumerate(batch) if isinstance(m, CameraFrame)]
        keep = []
        for i, m in enumerate(batch):
            if isinstance(m, CameraFrame) and i != frames[-1]:
                self.stats.frames_dropped += 1
                self._dropped_ids.add(m.frame_id)
                continue
            if isinstance(m, FrameTruth) and m.frame_id in self._dropped_ids:
                self._dropped_ids.discard(m.frame_id)
                continue
            keep.append(m)
        return keep

    def run(self, done: Callable[[], bool] = lambda: False, drain_s: float = 0.5) -> RuntimeStats:
        torch.set_num_threads(1)
        workers = ThreadPoolExecutor(1, thread_name_prefix="presegment") if self.presegment else None
        try:
            return self._run(done, drain_s, workers)
        finally:
            if workers is not None:
                workers.shutdown(wait=True)

    def _run(self, done: Callable[[], bool], drain_s: float, workers: ThreadPoolExecutor | None) -> RuntimeStats:
        self._t_start = self.clock()
        last_report = self._t_start
        finishing_at: float | None = None
        sup = self.supervisor
        while not self._stop:
            if finishing_at is None and done():
                finishing_at = self.clock() + drain_s  # let the last messages in flight arrive
                if sup is not None:
                    sup.monitor.ending = True  # devices going quiet now is the end, not a fault
            if finishing_at is not None and self.clock() >= finishing_at and not len(self.sink):
                break
            try:
                first = self.sink.get(timeout=0.05)
            except queue.Empty:
                if sup is not None and sup.tick(0, self.line):
                    break
                continue
            batch = self._select([first, *self.sink.drain()])
            frame = next((m for m in batch if isinstance(m, CameraFrame)), None)  # the one kept
            ahead: Future | None = None
            if workers is not None and frame is not None:
                ahead = workers.submit(presegment, self.pipeline, frame, self.recorder)
            for msg in batch:
                self.stats.messages += 1
                if sup is not None:
                    sup.on_message(msg)
                pre = _result(ahead) if ahead is not None and msg is frame else None
                outs = process(self.pipeline, msg, self.recorder, self.outputs, pre, self.stats)
                if self.collect is not None:
                    self.collect.extend(outs)
                for out in outs:
                    if sup is not None:
                        sup.on_output(out)
                    if isinstance(out, FrameResult):
                        self.stats.frames += 1
                        self.stats.latency_s.append(self.clock() - out.t)
            now = self.clock()
            if self.progress is not None and now - last_report >= self.progress_every_s:
                last_report = now
                self.report()
            if sup is not None and sup.tick(len(self.sink), self.line):
                break
        return self.stats

    def line(self) -> str:
        """The progress line (under 120 characters with its ``[onboard]`` prefix): elapsed of the
        total and the ETA where the duration is known, frames processed (dropped), samples
        (+traversable/-non-traversable), the latest AUC per memory where there is truth,
        PAUSED, CPU per frame and the devices that are not OK."""
        p = self.pipeline
        elapsed = self.clock() - getattr(self, "_t_start", self.clock())
        parts = [f"t {fmt_eta(elapsed, self.duration_s)}",
                 f"frames {self.stats.frames} (-{self.stats.frames_dropped})",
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
