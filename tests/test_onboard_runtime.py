"""The live runtime: newest-frame-wins batches, and superpixels computed ahead on a worker thread
give the outputs (and the recording) of a run without them."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from batch_sink import BatchSink

from drivers.messages import CameraFrame
from onboard.config.vehicle import Config, to_dict
from onboard.core.frames import FrameMetrics, FrameResult, FrameTruth, SegmentedFrame
from onboard.core.wiring import build_pipeline
from onboard.recording.recorder import Recorder
from onboard.recording.source import read_inputs
from onboard.run.runtime import Runtime
from onboard.simulation.drive import build_scene, direct_drive


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": 12.0, "camera_fps": 4.0}, camera={"fps": 4.0})


@pytest.fixture(scope="module")
def batches(config, shared_data):
    """Drive messages cut into batches of 0.7 s, so each batch holds two or three frames."""
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    out: list[list] = [[]]
    for msg in direct_drive(scene, config, t_start=18.0, t_end=24.0):
        if msg.t_host >= 0.7 * len(out):
            out.append([])
        out[-1].append(msg)
    return scene, out


def _run(config, scene, batches, tmp_path, presegment: bool, name: str):
    pipe = build_pipeline(config, scene.camera, scored=True)
    outs: list = []
    path = tmp_path / f"{name}.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(config)), "mode": "sim"}) as rec:
        runtime = Runtime(pipe, BatchSink(batches), recorder=rec, progress=None, collect=outs,
                          presegment=presegment, presegment_worker=config.perception.presegment_worker)
        runtime.run(done=lambda: True, drain_s=0.0)
    return runtime, outs, path


def test_presegmented_run_equals_the_plain_one_and_its_recording(config, batches, tmp_path):
    scene, cut = batches
    plain_rt, plain, plain_path = _run(config, scene, cut, tmp_path, False, "plain")
    ahead_rt, ahead, ahead_path = _run(config, scene, cut, tmp_path, True, "ahead")
    a = [o for o in plain if isinstance(o, FrameResult)]
    b = [o for o in ahead if isinstance(o, FrameResult)]
    # newest frame wins in each batch: one frame per batch with a frame, the rest dropped
    n_with_frames = sum(any(isinstance(m, CameraFrame) for m in batch) for batch in cut[1:])
    n_frames = sum(isinstance(m, CameraFrame) for batch in cut for m in batch)
    assert len(a) == len(b) == n_with_frames > 5
    assert ahead_rt.stats.frames_dropped == plain_rt.stats.frames_dropped == n_frames - n_with_frames > 0
    # every kept frame was fed the worker's superpixels (of its JPEG round trip); none without it
    assert ahead_rt.stats.frames_presegmented == len(b) and plain_rt.stats.frames_presegmented == 0
    for x, y in zip(a, b):
        assert x.frame_id == y.frame_id
        np.testing.assert_array_equal(x.segments, y.segments)
        for learner in x.p:
            np.testing.assert_array_equal(x.p[learner], y.p[learner])
    ma = [o.auc for o in plain if isinstance(o, FrameMetrics)]
    assert ma == [o.auc for o in ahead if isinstance(o, FrameMetrics)] and len(ma) == len(a)
    # the recordings hold the same inputs (the kept frames' JPEGs, the truth of kept frames only)
    ra, rb = list(read_inputs(plain_path)), list(read_inputs(ahead_path))
    assert [type(m) for m in ra] == [type(m) for m in rb]
    frames_a = [m for m in ra if isinstance(m, CameraFrame)]
    frames_b = [m for m in rb if isinstance(m, CameraFrame)]
    assert [m.frame_id for m in frames_a] == [m.frame_id for m in frames_b] == [r.frame_id for r in a]
    assert all(np.array_equal(m.image, n.image) for m, n in zip(frames_a, frames_b))
    assert {m.frame_id for m in rb if isinstance(m, FrameTruth)} == {r.frame_id for r in b}


def test_presegmented_frames_are_segmented_from_the_image_the_pipeline_is_fed(config, batches):
    """Without a recorder the worker segments the frame itself; a frame the worker cannot
    segment reaches the pipeline, which names the problem."""
    scene, cut = batches
    pipe = build_pipeline(config, scene.camera, scored=True)
    frame = next(m for batch in cut for m in batch if isinstance(m, CameraFrame))
    outs: list = []
    runtime = Runtime(pipe, BatchSink([[frame]]), progress=None, collect=outs)
    runtime.run(done=lambda: True, drain_s=0.0)
    (result,) = outs
    assert runtime.stats.frames_presegmented == 1
    np.testing.assert_array_equal(result.segments, pipe.segment(frame.image))
    bad = CameraFrame(t_host=frame.t_host + 1.0, image=np.zeros((4, 4, 3), np.uint8), frame_id=99)
    with pytest.raises(ValueError, match="image must be"):
        Runtime(pipe, BatchSink([[bad]]), progress=None).run(done=lambda: True, drain_s=0.0)
    with pytest.raises(ValueError, match="segments must be"):
        pipe.feed(SegmentedFrame(CameraFrame(t_host=frame.t_host + 2.0, image=frame.image, frame_id=100),
                                 np.zeros((4, 4), np.int32)))


def test_features_computed_ahead_are_the_pipelines_and_wrong_ones_are_refused(config, batches):
    """The worker's features equal the pipeline's own for the same image and superpixels, the
    frame fed with them gives the same map, and features that do not fit the superpixels are
    refused with the frame named."""
    from onboard.run.runtime import presegment

    scene, cut = batches
    frame = next(m for batch in cut for m in batch if isinstance(m, CameraFrame))
    pipe = build_pipeline(config, scene.camera, scored=True)
    ahead = presegment(pipe, frame, None).segmented
    assert ahead.features is not None
    np.testing.assert_array_equal(ahead.features.hist, pipe.features(frame.image, ahead.segments).hist)
    plain, fed = build_pipeline(config, scene.camera, scored=True).feed(frame), pipe.feed(ahead)
    np.testing.assert_array_equal(plain[0].p["5s"], fed[0].p["5s"])
    wrong = SegmentedFrame(CameraFrame(t_host=frame.t_host + 1.0, image=frame.image, frame_id=101), ahead.segments,
                           dataclasses.replace(ahead.features, hist=ahead.features.hist[:-1]))
    with pytest.raises(ValueError, match="CameraFrame 101: features must be"):
        pipe.feed(wrong)
    # the adjacency the map is smoothed over, computed ahead too; one of another frame is refused
    from perception.smoothing import superpixel_adjacency

    n = len(ahead.features.hist)
    assert ahead.adjacency is not None and ahead.adjacency.shape == (n, n)
    assert (ahead.adjacency != superpixel_adjacency(ahead.segments, n)).nnz == 0
    other = dataclasses.replace(ahead, frame=CameraFrame(t_host=frame.t_host + 2.0, image=frame.image, frame_id=102),
                                adjacency=superpixel_adjacency(ahead.segments, n + 1))
    with pytest.raises(ValueError, match="CameraFrame 102: adjacency must be"):
        pipe.feed(other)


def test_look_alikes_computed_ahead_are_the_pipelines_and_wrong_ones_refused(config, batches):
    from onboard.run.runtime import presegment

    scene, cut = batches
    frame = next(m for batch in cut for m in batch if isinstance(m, CameraFrame))
    spreading = config.replace(perception={"spreading": 0.9})  # not the default 0.99: the settings are followed
    pipe = build_pipeline(spreading, scene.camera, scored=True)
    ahead = presegment(pipe, frame, None).segmented
    n = len(ahead.features.hist)
    assert ahead.look_alikes.alpha == 0.9
    assert ahead.look_alikes is not None and ahead.look_alikes.n == n
    np.testing.assert_array_equal(ahead.look_alikes.degree, pipe.look_alikes(ahead.features).degree)
    plain, fed = build_pipeline(spreading, scene.camera, scored=True).feed(frame), pipe.feed(ahead)
    np.testing.assert_array_equal(plain[0].p["5s"], fed[0].p["5s"])
    off = build_pipeline(config.replace(perception={"spreading": 0.0}), scene.camera, scored=True)
    assert presegment(off, frame, None).segmented.look_alikes is None  # spreading off: nothing to build
    other_frame = dataclasses.replace(ahead.features, hist=ahead.features.hist[:-1])
    other = dataclasses.replace(ahead, frame=CameraFrame(t_host=frame.t_host + 2.0, image=frame.image, frame_id=103),
                                look_alikes=pipe.look_alikes(other_frame))
    with pytest.raises(ValueError, match="CameraFrame 103: look_alikes must be for"):
        pipe.feed(other)


class ArrivalSink(BatchSink):
    """Messages arriving in chunks: ``get`` starts the next chunk; ``drain`` hands the rest of the
    current one, or when it is handed already, the next whole chunk (time has passed)."""

    def drain(self) -> list:
        if self._rest:
            return super().drain()
        return self._batches.pop(0) if self._batches else []


def test_the_worker_segments_the_next_frame_while_this_one_is_fed(monkeypatch, config, batches):
    """Pipelined: before a frame is fed, the worker has started on the frame that arrived
    meanwhile (it would wait here forever if it had not); the outputs are those of a run
    without the worker, and of the frames arriving together only the newest is kept."""
    import threading

    import onboard.run.runtime as runtime_module
    scene, cut = batches
    chunks = [list(b) for b in cut if any(isinstance(m, CameraFrame) for m in b)][:7]
    frame_ids = [[m.frame_id for m in c if isinstance(m, CameraFrame)] for c in chunks]
    kept = [ids[-1] for ids in frame_ids if ids]
    started: list[int] = []
    seen = threading.Condition()
    real_presegment = runtime_module.presegment

    def logged_presegment(pipeline, frame, jpeg=None):
        with seen:
            started.append(frame.frame_id)
            seen.notify_all()
        return real_presegment(pipeline, frame, jpeg)

    def run(presegment: bool):
        pipe = build_pipeline(config, scene.camera, scored=True)
        real_feed = pipe.feed

        def feed(msg):
            if presegment and isinstance(msg, SegmentedFrame) and msg.frame.frame_id != kept[-1]:
                following = kept[kept.index(msg.frame.frame_id) + 1]
                with seen:
                    assert seen.wait_for(lambda: following in started, timeout=30.0), \
                        f"frame {msg.frame.frame_id} fed before the worker started on {following}"
            return real_feed(msg)

        pipe.feed = feed
        outs: list = []
        runtime = Runtime(pipe, ArrivalSink(chunks), progress=None, collect=outs, presegment=presegment)
        runtime.run(done=lambda: True, drain_s=0.0)
        return runtime, [o for o in outs if isinstance(o, FrameResult)]

    monkeypatch.setattr(runtime_module, "presegment", logged_presegment)
    ahead_rt, ahead = run(True)
    plain_rt, plain = run(False)
    assert started == kept and [r.frame_id for r in ahead] == [r.frame_id for r in plain] == kept
    assert ahead_rt.stats.frames_dropped == plain_rt.stats.frames_dropped == sum(
        len(ids) - 1 for ids in frame_ids) > 5
    for x, y in zip(ahead, plain):
        for learner in x.p:
            np.testing.assert_array_equal(x.p[learner], y.p[learner])


def test_a_run_keeps_a_bounded_record_of_latencies(monkeypatch, config, batches):
    import onboard.run.runtime as runtime_module

    scene, cut = batches

    def run(kept: int) -> Runtime:
        monkeypatch.setattr(runtime_module, "LATENCIES_KEPT", kept)
        runtime = Runtime(build_pipeline(config, scene.camera, scored=True), BatchSink(cut), progress=None,
                          presegment=False, clock=lambda: 100.0)  # latency = 100 - the frame's time: one per frame
        runtime.run(done=lambda: True, drain_s=0.0)
        return runtime

    everything, bounded = run(1000), run(3)
    assert bounded.stats.frames == everything.stats.frames == len(everything.stats.latency_s) > 5
    assert list(bounded.stats.latency_s) == list(everything.stats.latency_s)[-3:]  # the latest three
    assert len(set(everything.stats.latency_s)) == len(everything.stats.latency_s)


@pytest.mark.parametrize("period_s, trims", [(1e-9, True), (0.0, False)])
def test_the_runtime_trims_the_heap_each_period(config, batches, monkeypatch, period_s, trims):
    """The loop gives the heap's free pages back once per loop turn when the period has passed,
    and never with a period of 0."""
    import onboard.service.malloc_tuning as mt

    calls: list[int] = []
    monkeypatch.setattr(mt, "trim_heap", lambda: calls.append(1) or True)
    scene, cut = batches
    runtime = Runtime(build_pipeline(config, scene.camera, scored=True), BatchSink(cut), progress=None,
                      presegment=False, heap_trim_s=period_s)
    runtime.run(done=lambda: True, drain_s=0.0)
    assert runtime.stats.frames > 0
    assert (len(calls) > 0) is trims and runtime.heap.trims == len(calls)


def test_a_worker_process_gives_the_outputs_and_recording_of_the_thread(config, batches, tmp_path):
    """perception.presegment_worker = "process": the same superpixels, maps, metrics and recording
    as the worker thread, every kept frame presegmented in the child."""
    scene, cut = batches
    thread_rt, thread, thread_path = _run(config, scene, cut, tmp_path, True, "thread")
    in_process = config.replace(perception={"presegment_worker": "process"})
    process_rt, process, process_path = _run(in_process, scene, cut, tmp_path, True, "process")
    a = [o for o in thread if isinstance(o, FrameResult)]
    b = [o for o in process if isinstance(o, FrameResult)]
    assert len(a) == len(b) > 5 and process_rt.stats.frames_presegmented == len(b)
    for x, y in zip(a, b):
        assert x.frame_id == y.frame_id
        np.testing.assert_array_equal(x.segments, y.segments)
        for learner in x.p:
            np.testing.assert_array_equal(x.p[learner], y.p[learner])
    assert [o.auc for o in thread if isinstance(o, FrameMetrics)] == [o.auc for o in process
                                                                      if isinstance(o, FrameMetrics)]
    frames_a = [m for m in read_inputs(thread_path) if isinstance(m, CameraFrame)]
    frames_b = [m for m in read_inputs(process_path) if isinstance(m, CameraFrame)]
    assert [m.frame_id for m in frames_a] == [m.frame_id for m in frames_b]
    assert all(np.array_equal(m.image, n.image) for m, n in zip(frames_a, frames_b))
    assert process_rt._process is not None and process_rt._process._process.poll() is not None  # reaped


def test_a_dead_worker_process_leaves_the_frames_to_the_pipeline_thread(config, batches):
    """The child killed: its jobs fail, every frame is still processed (segmented on the pipeline
    thread), and a frame the pipeline refuses is named as without the worker."""
    import signal

    scene, cut = batches
    frames = [m for batch in cut for m in batch if isinstance(m, CameraFrame)][:4]
    in_process = config.replace(perception={"presegment_worker": "process"})
    pipe = build_pipeline(in_process, scene.camera, scored=True)
    outs: list = []
    runtime = Runtime(pipe, BatchSink([[f] for f in frames]), progress=None, collect=outs,
                      presegment_worker="process")
    assert runtime.ready()
    child = runtime._process._process
    child.send_signal(signal.SIGTERM)  # ignored: the parent decides when the child stops
    child.kill()
    child.wait(10)
    runtime.run(done=lambda: True, drain_s=0.0)
    results = [o for o in outs if isinstance(o, FrameResult)]
    assert [r.frame_id for r in results] == [f.frame_id for f in frames]
    assert runtime.stats.frames_presegmented == 0 and "gone" in runtime._process.failure
    assert not runtime.ready()  # a dead child is not sent more frames
    np.testing.assert_array_equal(results[0].segments, pipe.segment(frames[0].image))
    bad = CameraFrame(t_host=frames[-1].t_host + 1.0, image=np.zeros((4, 4, 3), np.uint8), frame_id=99)
    alive = Runtime(build_pipeline(in_process, scene.camera), BatchSink([[bad]]), progress=None,
                    presegment_worker="process")
    with pytest.raises(ValueError, match="image must be"):
        alive.run(done=lambda: True, drain_s=0.0)


def test_a_frame_arriving_while_another_is_fed_goes_to_the_worker_at_once(monkeypatch):
    """Live queue, worker on: a frame that arrives while the pipeline is inside another is taken
    and started on the worker then, not when the pipeline is done (the two cores overlap); once
    the worker has a frame ahead, newer ones wait in the queue, newest kept."""
    import threading
    import time
    from types import SimpleNamespace

    import onboard.run.runtime as runtime_module
    from onboard.run.live_queue import live_sink

    image = np.zeros((48, 64, 3), np.uint8)
    started: list[int] = []
    seen = threading.Condition()

    def logged_presegment(pipeline, frame, jpeg=None):
        with seen:
            started.append(frame.frame_id)
            seen.notify_all()
        return SimpleNamespace(segmented=frame)

    class StuckOnFirst:
        """Frame 0 blocks until ``release``; ``fed``: the frame ids fed, in order."""

        def __init__(self) -> None:
            self.fed: list[int] = []
            self.entered, self.release = threading.Event(), threading.Event()
            self.config = SimpleNamespace(grid=None)

        def check_image(self, frame) -> None:
            pass

        def feed(self, msg):
            if msg.frame_id == 0:
                self.entered.set()
                assert self.release.wait(30.0), "the test never released frame 0"
            self.fed.append(msg.frame_id)
            return []

    monkeypatch.setattr(runtime_module, "presegment", logged_presegment)
    sink, pipe = live_sink(), StuckOnFirst()
    sink.put(CameraFrame(t_host=time.monotonic(), image=image, frame_id=0))
    runtime = Runtime(pipe, sink, progress=None, presegment=True)
    thread = threading.Thread(target=runtime.run, kwargs={"done": lambda: len(pipe.fed) >= 3, "drain_s": 0.0},
                              daemon=True)
    thread.start()
    try:
        assert pipe.entered.wait(30.0)
        sink.put(CameraFrame(t_host=time.monotonic(), image=image, frame_id=1))
        with seen:
            assert seen.wait_for(lambda: 1 in started, timeout=10.0), "frame 1 waited for frame 0 to be done"
        assert pipe.fed == []  # the pipeline is still inside frame 0
        for i in (2, 3):
            sink.put(CameraFrame(t_host=time.monotonic(), image=image, frame_id=i))
        time.sleep(0.3)  # the early taker woke for both frames, and at three of its 0.1 s turns
        assert started == [0, 1] and len(sink) == 1  # frame 3 queued, frame 2 superseded by it
    finally:
        pipe.release.set()
        thread.join(30.0)
    assert not thread.is_alive()
    assert pipe.fed == [0, 1, 3] and started == [0, 1, 3] and runtime.stats.frames_dropped == 1
