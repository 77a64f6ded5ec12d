"""Real time on a busy machine: staleness judged in the reader's own time, camera frames newest-only
at the source, the run's duration exact under a pipeline that cannot keep up, the process falling
behind said as its own condition."""
from __future__ import annotations

import threading
import time

import numpy as np

from drivers.base import DriverStats, MessageSink, StaleWatchdog
from drivers.messages import CameraFrame, DeviceStatus, ImuSample, LinkState
from onboard.core.frames import FrameTruth
from onboard.run.lag import LagMonitor
from onboard.run.live_queue import live_sink
from onboard.run.runtime import Runtime

IMAGE = np.zeros((4, 4, 3), np.uint8)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _imu(t: float) -> ImuSample:
    return ImuSample(t_host=t, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.0))


def _frame(t: float, i: int) -> CameraFrame:
    return CameraFrame(t_host=t, image=IMAGE, frame_id=i)


def _watchdog(clock: FakeClock) -> tuple[StaleWatchdog, list[DeviceStatus], DriverStats]:
    seen: list[DeviceStatus] = []
    stats = DriverStats()
    return StaleWatchdog("imu", 0.3, seen.append, clock=clock, stats=stats), seen, stats


def test_a_reader_that_could_not_run_does_not_make_its_device_stale():
    clock = FakeClock()
    dog, seen, stats = _watchdog(clock)
    for k in range(1, 51):  # 100 Hz messages, a check every 10 ms
        clock.t = 0.01 * k
        dog.feed()
        dog.check()
    clock.t = 1.5  # the reader did not run for 1 s (the process starved); the device was fine
    dog.check()
    assert [s.state for s in seen] == [LinkState.OK] and stats.reader_stalls == 1
    dog.feed()  # what waited in the port is read now


def test_a_check_right_after_reading_the_port_counts_the_whole_gap():
    clock = FakeClock()
    dog, seen, stats = _watchdog(clock)
    dog.feed()
    clock.t = 1.0  # the reader was late, but it read everything the port held: nothing came
    dog.check(just_read=True)
    assert [s.state for s in seen] == [LinkState.OK, LinkState.STALE] and stats.reader_stalls == 0


def test_a_silent_device_is_stale_after_its_timeout_in_the_readers_time():
    clock = FakeClock()
    dog, seen, stats = _watchdog(clock)
    dog.feed()
    for k in range(1, 40):  # checks every 10 ms, nothing arrives
        clock.t = 0.01 * k
        dog.check()
        if len(seen) == 2:
            break
    assert [s.state for s in seen] == [LinkState.OK, LinkState.STALE]
    assert 0.3 < clock.t <= 0.32 and stats.stale_events == 1
    # a dead device under a starving process is still reported: half the timeout per late check
    clock2 = FakeClock()
    dog2, seen2, stats2 = _watchdog(clock2)
    dog2.feed()
    for k in range(1, 6):
        clock2.t = 1.0 * k  # every check a second late
        dog2.check()
    assert [s.state for s in seen2] == [LinkState.OK, LinkState.STALE] and stats2.reader_stalls == 5


def test_camera_frames_are_kept_newest_only_at_the_source_and_proprioception_in_order():
    sink = MessageSink(maxsize=1000, latest=(CameraFrame,))
    for k in range(50):
        sink.put(_imu(0.01 * k))
        if k % 10 == 9:
            sink.put(_frame(0.01 * k, k // 10))
    sink.put(DeviceStatus(t_host=0.5, device="imu", state=LinkState.OK))
    assert len(sink) == 52 and sink.superseded == 4
    got = [sink.get(timeout=0.1) for _ in range(52)]
    frames = [m for m in got if isinstance(m, CameraFrame)]
    assert [f.frame_id for f in frames] == [4]  # the newest: one frame waited, not five
    assert [m.t_host for m in got if isinstance(m, ImuSample)] == [0.01 * k for k in range(50)]
    assert got.index(frames[0]) == 50  # in its place in the stream
    assert len(sink) == 0 and sink.drain() == []


def test_a_newest_only_queue_stays_bounded_and_drains_without_superseded_frames():
    sink = MessageSink(maxsize=3, latest=(CameraFrame,))
    for i in range(100):
        sink.put(_frame(float(i), i))
    assert len(sink) == 1 and sink.superseded == 99
    sink.put(_imu(100.0))
    sink.put(_imu(101.0))
    sink.put(_imu(102.0))  # full: the oldest live data (the frame) is evicted
    assert [type(m).__name__ for m in sink.drain()] == ["ImuSample"] * 3
    sink.put(_frame(103.0, 103))
    assert sink.get(timeout=0.1).frame_id == 103


def test_a_thread_waiting_for_the_next_frame_wakes_as_it_is_put_and_not_for_other_messages():
    """``wait_for_latest``: the early taker's wait for a frame; a sample does not wake it, and a
    thread in ``get`` is still woken by the sample (the two wait on conditions of their own)."""
    import threading

    sink = MessageSink(maxsize=100, latest=(CameraFrame,))
    assert sink.wait_for_latest(0, timeout=0.05) == 0  # nothing put: the timeout
    woke: list[tuple[int, float]] = []

    def waiter():
        seen = sink.wait_for_latest(0, timeout=30.0)
        woke.append((seen, time.monotonic()))

    got: list = []
    frame_waiter = threading.Thread(target=waiter)
    frame_waiter.start()
    getter = threading.Thread(target=lambda: got.append(sink.get(timeout=30.0)))
    getter.start()
    time.sleep(0.1)
    sink.put(_imu(0.0))
    getter.join(10.0)
    assert [type(m).__name__ for m in got] == ["ImuSample"] and not woke  # the sample woke the getter only
    t_put = time.monotonic()
    sink.put(_frame(0.1, 0))
    frame_waiter.join(10.0)
    assert woke and woke[0][0] == 1 and woke[0][1] - t_put < 5.0
    assert sink.wait_for_latest(0, timeout=30.0) == 1  # already more than 0: at once


class SlowPipeline:
    """A stand-in pipeline that needs ``cost_s`` per message (``frame_cost_s`` per camera frame);
    ``waited``: how long each frame it was fed had been waiting since its capture."""

    def __init__(self, cost_s: float, frame_cost_s: float = 0.0) -> None:
        self.cost_s, self.frame_cost_s = cost_s, frame_cost_s
        self.fed: list = []
        self.waited: list[float] = []

    def feed(self, msg):
        if isinstance(msg, CameraFrame):
            self.waited.append(time.monotonic() - msg.t_host)
        time.sleep(self.frame_cost_s if isinstance(msg, CameraFrame) else self.cost_s)
        self.fed.append(msg)
        return []


def _produce(sink: MessageSink, stop: threading.Event, period_s: float, frames_every: int = 0,
             max_s: float = 5.0) -> threading.Thread:
    """Messages every ``period_s`` until ``stop`` (or ``max_s``, so a runtime that waits for the
    queue to empty ends late instead of never)."""
    def loop() -> None:
        k, end = 0, time.monotonic() + max_s
        while not stop.wait(period_s) and time.monotonic() < end:
            t = time.monotonic()
            sink.put(_imu(t))
            if frames_every and k % frames_every == 0:
                sink.put(_frame(t, k))
                sink.put(FrameTruth(t_host=t, frame_id=k, traversable=np.zeros((4, 4), np.int8)))
            k += 1

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return thread


def test_the_duration_is_exact_when_the_pipeline_cannot_keep_up():
    sink = live_sink()
    stop = threading.Event()
    producer = _produce(sink, stop, 0.001)  # the devices go on delivering until they are stopped
    pipe = SlowPipeline(0.01)
    runtime = Runtime(pipe, sink, progress=None, presegment=False)
    t0 = time.monotonic()
    try:
        runtime.run(done=lambda: time.monotonic() - t0 >= 1.0, drain_s=0.5, late_s=0.0)  # as a live session
    finally:
        stop.set()
        producer.join(5)
    took = time.monotonic() - t0
    assert 1.5 <= took < 2.0, took  # the duration, the drain, one message: not the backlog
    assert len(sink) > 0 and len(pipe.fed) < 160  # what was still queued was left, past its use


def test_a_slow_pipeline_gets_the_newest_frame_and_never_the_truth_of_a_dropped_one():
    sink = live_sink()
    stop = threading.Event()
    producer = _produce(sink, stop, 0.002, frames_every=5)  # 100 frames/s with their truth
    pipe = SlowPipeline(0.0, frame_cost_s=0.05)  # 20 frames/s at most
    runtime = Runtime(pipe, sink, progress=None, presegment=False)
    t0 = time.monotonic()
    try:
        runtime.run(done=lambda: time.monotonic() - t0 >= 1.0, drain_s=0.1, late_s=0.0)
    finally:
        stop.set()
        producer.join(5)
    frames = [m.frame_id for m in pipe.fed if isinstance(m, CameraFrame)]
    truths = [m.frame_id for m in pipe.fed if isinstance(m, FrameTruth)]
    assert frames and sink.superseded > 0 and runtime.stats.frames_dropped > 0
    assert set(truths) <= set(frames)  # a dropped frame's truth is dropped with it
    # each frame fed is the newest: it waited about one frame's cost, never a backlog of frames
    assert float(np.median(pipe.waited)) < 0.15, np.round(pipe.waited, 3)


def test_falling_behind_is_said_once_as_its_own_condition_and_its_end_too():
    clock, said = FakeClock(), []
    lag = LagMonitor(window_s=5.0, say=said.append, clock=clock, cpu=lambda: clock.t * 0.4, load=lambda: 6.0)
    offered = dropped = 0
    for second in range(1, 31):
        clock.t = float(second)
        offered += 30
        dropped += 25 if 5 < second <= 20 else 2  # 5 of 30 frames a second processed from 5 s to 20 s
        lag.update(offered, dropped)
    assert lag.events == 1 and len(said) == 2, said
    assert said[0].startswith("the process is falling behind: 125 of 150 camera frames dropped in 5 s")
    assert "0.40 CPU cores" in said[0] and "load average 6.0" in said[0] and "devices are not at fault" in said[0]
    assert said[1].startswith("the process caught up") and not lag.behind
