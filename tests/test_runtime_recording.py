"""The live runtime records what it takes off the queue, before the pipeline reaches it: inputs
queued behind a slow frame are in the file (what a kill leaves), proprioception arriving while a
frame is fed is taken from the live queue (the early taker), and a stop feeds what was taken, so
a stopped run's recording is exactly what the pipeline saw."""
from __future__ import annotations

import queue
import shutil
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from batch_sink import BatchSink

from drivers.messages import CameraFrame, ImuSample
from onboard.core.frames import FrameTruth
from onboard.recording.recorder import Recorder
from onboard.recording.source import check_recording, read_inputs
from onboard.run.live_queue import live_sink
from onboard.run.runtime import Runtime

IMAGE = np.zeros((48, 64, 3), np.uint8)


def _imu(t: float) -> ImuSample:
    return ImuSample(t_host=t, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.0))


def _frame(t: float, i: int) -> CameraFrame:
    return CameraFrame(t_host=t, image=IMAGE, frame_id=i)


class StuckPipeline:
    """A stand-in pipeline: a camera frame blocks until :attr:`release` is set (a frame the
    pipeline works on for as long as the test needs); ``fed``: what it was fed, in order."""

    def __init__(self) -> None:
        self.fed: list = []
        self.entered = threading.Event()
        self.release = threading.Event()
        self.config = SimpleNamespace(grid=None)

    def check_image(self, frame: CameraFrame) -> None:
        pass

    def feed(self, msg):
        if isinstance(msg, CameraFrame):
            self.entered.set()
            assert self.release.wait(30.0), "the test never released the frame"
        self.fed.append(msg)
        return []


def _key(msg) -> tuple:
    return type(msg).__name__, round(msg.t_host, 6), getattr(msg, "frame_id", None)


def _on_disk(path, tmp_path, want: int, timeout_s: float = 10.0) -> list:
    """The inputs of a copy of ``path`` taken as soon as it holds ``want`` of them (what a
    SIGKILL would leave)."""
    snapshot = tmp_path / "snapshot.mcap"
    deadline = time.monotonic() + timeout_s
    while True:
        shutil.copyfile(path, snapshot)
        if check_recording(snapshot).inputs >= want or time.monotonic() > deadline:
            return list(read_inputs(snapshot))
        time.sleep(0.05)


def _runtime_thread(runtime: Runtime, **run) -> threading.Thread:
    thread = threading.Thread(target=runtime.run, kwargs=run, daemon=True)
    thread.start()
    return thread


def test_inputs_queued_behind_a_slow_frame_are_in_the_file_before_it_is_done(tmp_path):
    """A kill while the pipeline works on a frame leaves the inputs taken with it in the file,
    though the pipeline never reached them; after the frame, the clean end's file is what it fed."""
    batch = [_imu(1.0), _frame(1.01, 0), _imu(1.02), _imu(1.03), FrameTruth(t_host=1.04, frame_id=0,
                                                                          traversable=np.zeros((48, 64), np.int8))]
    pipe = StuckPipeline()
    path = tmp_path / "drive.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.2) as rec:
        runtime = Runtime(pipe, BatchSink([batch], block=True), recorder=rec, progress=None, presegment=False)
        thread = _runtime_thread(runtime, done=lambda: pipe.release.is_set(), drain_s=0.0)
        assert pipe.entered.wait(30.0)
        held = _on_disk(path, tmp_path, want=len(batch))
        assert [_key(m) for m in held] == [_key(m) for m in batch]  # the frame and all behind it
        assert [_key(m) for m in pipe.fed] == [_key(batch[0])]  # the pipeline is still on the frame
        pipe.release.set()
        thread.join(30.0)
    assert not thread.is_alive()
    assert [_key(m) for m in read_inputs(path)] == [_key(m) for m in pipe.fed] == [_key(m) for m in batch]


def test_a_stop_feeds_what_was_taken_and_leaves_what_is_still_queued(tmp_path):
    """A live session's end (``late_s=0``) with inputs taken and not yet fed: they are fed, so
    the recording is what the pipeline saw; what is still queued is neither fed nor recorded.
    Without a recorder what was taken is left like the rest."""
    first = [_imu(1.0), _frame(1.01, 0), _imu(1.02), _imu(1.03)]
    later = [_imu(1.5), _frame(1.51, 1)]

    def run(recorder):
        pipe = StuckPipeline()
        pipe.release.set()
        sink = BatchSink([first, later], block=True)
        runtime = Runtime(pipe, sink, recorder=recorder, progress=None, presegment=False)
        runtime.run(done=lambda: len(pipe.fed) >= 1, drain_s=0.0, late_s=0.0)  # ends after the first input
        return pipe, sink, runtime

    path = tmp_path / "drive.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.0) as rec:
        pipe, sink, runtime = run(rec)
    assert [_key(m) for m in pipe.fed] == [_key(m) for m in first] == [_key(m) for m in read_inputs(path)]
    assert len(sink) == len(later) and runtime.stats.recorded_not_fed == 0
    pipe, sink, runtime = run(None)
    assert [_key(m) for m in pipe.fed] == [_key(first[0])] and runtime.stats.frames_dropped == 1


def test_proprioception_arriving_while_a_frame_is_fed_is_recorded_from_the_live_queue(tmp_path):
    """The early taker: while the pipeline is on a frame, what is queued ahead of the next frame
    is taken and recorded; what is queued behind a frame waits for that frame's fate (a newer one
    supersedes it: then it is taken, and the superseded frame is neither fed nor recorded)."""
    sink = live_sink()
    t0 = time.monotonic()
    sink.put(_imu(t0))
    sink.put(_frame(t0, 0))
    pipe = StuckPipeline()
    path = tmp_path / "drive.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.2) as rec:
        runtime = Runtime(pipe, sink, recorder=rec, progress=None, presegment=False)
        thread = _runtime_thread(runtime, done=lambda: pipe.release.is_set(), drain_s=0.0)
        assert pipe.entered.wait(30.0)
        during = [_imu(time.monotonic() + 0.001 * k) for k in range(5)]
        for m in during:
            sink.put(m)
        held = _on_disk(path, tmp_path, want=2 + len(during))
        assert [_key(m) for m in held] == [_key(m) for m in [_imu(t0), _frame(t0, 0), *during]]
        behind = [_frame(time.monotonic(), 1), *[_imu(time.monotonic() + 0.001 * k) for k in range(3)]]
        for m in behind:
            sink.put(m)
        time.sleep(0.3)  # more than ten of the early taker's turns
        assert len(sink) == len(behind)  # all behind the queued frame: its fate decides their place
        newest = _frame(time.monotonic(), 2)
        sink.put(newest)  # frame 1 superseded: what followed it is ahead of frame 2 now
        deadline = time.monotonic() + 10.0
        while len(sink) > 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(sink) == 1
        pipe.release.set()
        thread.join(30.0)
    assert not thread.is_alive()
    fed = [_key(m) for m in pipe.fed]
    assert fed == [_key(m) for m in [_imu(t0), _frame(t0, 0), *during, *behind[1:], newest]]
    assert [_key(m) for m in read_inputs(path)] == fed and runtime.stats.frames_dropped == 1


def test_the_live_queue_hands_out_what_no_frame_can_reorder():
    sink = live_sink()
    sink.put(_imu(0.0))
    sink.put(_imu(0.1))
    sink.put(_frame(0.2, 0))
    sink.put(_imu(0.3))
    assert [m.t_host for m in sink.drain_ahead_of_latest()] == [0.0, 0.1] and len(sink) == 2
    assert sink.drain_ahead_of_latest() == []  # the frame is next
    sink.put(_frame(0.4, 1))  # supersedes frame 0, queued behind the sample of 0.3
    assert [m.t_host for m in sink.drain_ahead_of_latest()] == [0.3] and len(sink) == 1
    assert sink.get(timeout=0.1).frame_id == 1 and len(sink) == 0
    sink.put(_imu(0.5))
    assert [m.t_host for m in sink.drain_ahead_of_latest()] == [0.5]  # no frame queued: all of it
    with pytest.raises(queue.Empty):
        sink.get(timeout=0.01)


def test_a_frame_the_worker_failed_on_is_fed_as_it_was_recorded(tmp_path):
    """The worker computes superpixels ahead of the frame (``presegment``); where it fails (this
    stand-in pipeline cannot segment) the frame is fed as recorded: the JPEG round trip replay
    reads back, not the camera's image."""
    image = np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8)
    frame = CameraFrame(t_host=1.0, image=image, frame_id=0)
    pipe = StuckPipeline()
    pipe.release.set()
    path = tmp_path / "drive.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.0) as rec:
        Runtime(pipe, BatchSink([[frame]], block=True), recorder=rec, progress=None, presegment=True).run(
            done=lambda: True, drain_s=0.0)
    (fed,), (recorded,) = pipe.fed, list(read_inputs(path))
    assert not np.array_equal(fed.image, image)  # JPEG is lossy: the camera's image was not fed
    np.testing.assert_array_equal(fed.image, recorded.image)
