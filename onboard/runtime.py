"""The live loop: driver threads put messages on one queue; one thread runs the pipeline.

Every driver (and the simulated camera) delivers into one shared, bounded
:class:`~drivers.base.MessageSink`. :class:`Runtime` takes messages off it on the calling thread
(the only thread that touches torch, with ``torch.set_num_threads(1)``), records each one as it
will be replayed, feeds it to the :class:`~onboard.pipeline.Pipeline` and hands the outputs to
:class:`~onboard.outputs.RunOutputs` and the recorder.

Camera frames that queue up while the pipeline is busy are dropped, all but the newest
(proprioception is never dropped: it is cheap and the estimator needs all of it); dropped frames
are counted and are not recorded, so the recording holds exactly what the pipeline saw and a
replay reproduces the run's outputs.

Superpixels ahead (``presegment``, on by default): when a batch taken off the queue holds a
frame, a worker thread segments it (OpenCV, which releases the GIL; no torch) while the pipeline
thread works through the messages queued before it, so on two cores the segmentation mostly
overlaps the learning those messages cause. Segmentation is a pure function of the image, and
with a recorder the worker segments the JPEG round trip that the pipeline will be fed, so the
outputs and the recording are those of a run without it.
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
from onboard.outputs import RunOutputs
from onboard.evaluation import FrameTruth
from onboard.pipeline import FrameResult, Pipeline, SegmentedFrame
from onboard.recording import Recorder, decode_jpeg, encode_jpeg, quantize_t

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
    """``frame`` as :func:`process` will feed it, with its superpixels: the frame itself, or with a
    recorder its JPEG round trip (what replay reads back; the recorder encodes the same way, so
    recording the original writes the same bytes)."""
    pipeline.check_image(frame)  # a bad frame is left to the pipeline, which says what is wrong
    if recorder is not None:
        frame = dataclasses.replace(frame, t_host=quantize_t(frame.t_host),
                                    image=decode_jpeg(encode_jpeg(frame.image, recorder.jpeg_quality)))
    return SegmentedFrame(frame, pipeline.segment(frame.image))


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
    """Runs the pipeline on messages from ``sink`` until ``done()`` or ``stop()``."""

    def __init__(self, pipeline: Pipeline, sink: MessageSink, *, recorder: Recorder | None = None,
                 outputs: RunOutputs | None = None, clock: Callable[[], float] = time.monotonic,
                 progress: TextIO | None = STDERR, progress_every_s: float = 2.0,
                 status: Callable[[], str] | None = None, collect: list | None = None,
                 presegment: bool = True) -> None:
        self.pipeline, self.sink, self.recorder, self.outputs = pipeline, sink, recorder, outputs
        self.presegment = presegment
        self.clock = clock
        self.progress = sys.stderr if progress is STDERR else progress
        self.progress_every_s = progress_every_s
        self.status = status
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
        last_report = self.clock()
        finishing_at: float | None = None
        while not self._stop:
            if finishing_at is None and done():
                finishing_at = self.clock() + drain_s  # let the last messages in flight arrive
            if finishing_at is not None and self.clock() >= finishing_at and not len(self.sink):
                break
            try:
                first = self.sink.get(timeout=0.05)
            except queue.Empty:
                continue
            batch = self._select([first, *self.sink.drain()])
            frame = next((m for m in batch if isinstance(m, CameraFrame)), None)  # the one kept
            ahead: Future | None = None
            if workers is not None and frame is not None:
                ahead = workers.submit(presegment, self.pipeline, frame, self.recorder)
            for msg in batch:
                self.stats.messages += 1
                pre = _result(ahead) if ahead is not None and msg is frame else None
                outs = process(self.pipeline, msg, self.recorder, self.outputs, pre, self.stats)
                if self.collect is not None:
                    self.collect.extend(outs)
                for out in outs:
                    if isinstance(out, FrameResult):
                        self.stats.frames += 1
                        self.stats.latency_s.append(self.clock() - out.t)
            now = self.clock()
            if self.progress is not None and now - last_report >= self.progress_every_s:
                last_report = now
                self.report()
        return self.stats

    def report(self) -> None:
        p = self.pipeline
        auc = ""
        if self.outputs is not None and self.outputs.metrics:
            m = self.outputs.metrics[-1]
            auc = f" {m.environment} AUC " + " ".join(
                f"{k}={'-' if v is None else f'{v:.2f}'}" for k, v in m.auc.items())
        held = " ".join(f"{lr.name}:{len(lr.memory)}/{lr.n_clusters}c" for lr in p.learners)
        extra = f" | {self.status()}" if self.status is not None else ""
        print(f"[onboard] frames {self.stats.frames} (dropped {self.stats.frames_dropped}) "
              f"samples +{p.stats.samples_traversable}/-{p.stats.samples_non_traversable} "
              f"events {p.stats.events} held {held}{auc}"
              f"{' PAUSED' if p.labelling_paused else ''}{extra}", file=self.progress, flush=True)
