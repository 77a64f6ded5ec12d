"""The whole loop over the real drivers: encoder ECU on python-can's virtual bus, VectorNav IMU,
NMEA GNSS and bumper emulators on pseudo-terminals, in real time, with faults during the drive."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.base import MessageSink
from drivers.messages import DeviceStatus, LinkState
from onboard.config.vehicle import Config
from onboard.core.frames import FrameResult
from onboard.core.wiring import build_pipeline
from onboard.run.runtime import Runtime
from onboard.simulation.drive import SimFaults, SimulatedDrive, build_scene

DRIVE_S = 24.0
STALL = (8.0, 2.0)
UNPLUG = (14.0, 2.0)
GARBAGE = (5.0, 17.0)


@pytest.fixture(scope="module")
def drive(shared_data):
    cfg = Config().replace(sim={"env_length_m": 8.0, "camera_fps": 3.0}, camera={"fps": 3.0})
    scene = build_scene(cfg, ycor_root=shared_data / "ycor" / "train")
    pipe = build_pipeline(cfg, scene.camera, scored=True)
    sink = MessageSink(maxsize=100_000)
    outs: list = []
    faults = SimFaults(imu_stall=STALL, bumper_unplug=UNPLUG, can_garbage=GARBAGE, can_garbage_frames=30)
    vehicle = SimulatedDrive(scene, cfg, sink, faults=faults, max_duration_s=DRIVE_S)
    feed = pipe.feed

    def feed_in_order(msg):  # the statuses and frames in the order the pipeline met them
        outs_of_msg = feed(msg)
        if isinstance(msg, DeviceStatus):
            pipe.met.append(msg)
        pipe.met.extend(o for o in outs_of_msg if isinstance(o, FrameResult))
        return outs_of_msg

    pipe.met, pipe.feed = [], feed_in_order
    runtime = Runtime(pipe, sink, progress=None, collect=outs)
    with vehicle:
        vehicle_start = vehicle._t0
        runtime.run(done=vehicle.done.is_set)
        alive = {name: d.running for name, d in vehicle.drivers.items()}
    return pipe, vehicle, runtime, outs, vehicle_start, alive


def _status(pipe, device, state):
    return [s.t_host for s in pipe.status_log if s.device == device and s.state is state]


def test_the_loop_runs_through_the_faults(drive):
    pipe, vehicle, runtime, outs, t0, alive = drive
    assert all(alive.values()), alive  # every driver thread still up at the end
    assert all(d.last_error is None for d in vehicle.drivers.values())
    assert vehicle.t_sim >= DRIVE_S - 1.0
    assert vehicle.injected == {"imu_stall": 1, "bumper_unplug": 1, "can_garbage_frames": 60}
    frames = [o for o in outs if isinstance(o, FrameResult)]
    assert len(frames) >= 15
    assert frames[-1].t - t0 > DRIVE_S - 3.0  # frames kept coming to the end
    assert pipe.stats.states > 1000 and pipe.stats.samples_traversable > 100


def test_faults_are_seen_and_reported(drive):
    pipe, vehicle, _, _, t0, _ = drive
    stale_imu = [t - t0 for t in _status(pipe, "imu", LinkState.STALE)]
    assert any(STALL[0] <= t <= STALL[0] + STALL[1] + 0.5 for t in stale_imu), stale_imu
    assert any(t - t0 > STALL[0] for t in _status(pipe, "imu", LinkState.OK))  # back after the stall
    gone = [t - t0 for t in _status(pipe, "bumper", LinkState.DISCONNECTED)]
    back = [t - t0 for t in _status(pipe, "bumper", LinkState.RECONNECTED)]
    assert gone and back and min(back) > min(gone) >= UNPLUG[0] - 0.1
    assert vehicle.drivers["bumper"].stats.reconnects >= 1
    wheels = vehicle.drivers["wheels"].stats.snapshot()
    assert wheels["checksum_errors"] + wheels["parse_errors"] + wheels["ignored"] > 0  # the garbage
    assert wheels["messages"] > 0.8 * DRIVE_S * 50  # yet wheel speeds kept flowing (50 Hz ECU)


def _bad_spans(pipe, devices) -> list[tuple[float, float]]:
    """When a driver said its device was stale or disconnected, until it said otherwise (host time)."""
    spans, since = [], {}
    for s in pipe.status_log:
        if s.device not in devices:
            continue
        bad = s.state in (LinkState.STALE, LinkState.DISCONNECTED)
        if bad and s.device not in since:
            since[s.device] = s.t_host
        elif not bad and s.device in since:
            spans.append((since.pop(s.device), s.t_host))
    return spans + [(t, np.inf) for t in since.values()]


def test_labelling_pauses_while_inputs_are_stale(drive):
    """Labelling pauses while a driver says a required device is stale or disconnected (the
    injected faults), and only then (or before every required device spoke), frame by frame in
    the order the pipeline met them. Asserted on the drivers' statuses, not on which frames a
    loaded machine managed to process: a busy machine may starve the emulators of this process
    (a real stale, said by the driver), never pause labelling by itself."""
    pipe, _, _, _, t0, _ = drive
    required = set(pipe.required_inputs)
    spans = [(a - t0, b - t0) for a, b in _bad_spans(pipe, required)]
    assert any(a <= STALL[0] + STALL[1] and b >= STALL[0] for a, b in spans), spans  # the IMU stall
    assert any(a <= UNPLUG[0] + UNPLUG[1] and b >= UNPLUG[0] for a, b in spans), spans  # the bumper unplug
    assert pipe.stats.samples_discarded_stale > 0
    state: dict[str, LinkState] = {}
    frames = 0
    for item in pipe.met:
        if isinstance(item, DeviceStatus):
            state[item.device] = item.state
            continue
        said_bad = any(state.get(d) in (LinkState.STALE, LinkState.DISCONNECTED, None) for d in required)
        assert item.labelling_paused == said_bad, (item.t - t0, state)
        frames += 1
    assert frames == pipe.stats.frames > 0


def test_the_map_adapts_to_a_new_environment_over_the_real_drivers(drive):
    """The paper's adaptation claim with every input through the real drivers: after entering T3
    (labelling paused for the bumper unplug right there), a 3-frame running mean of the 5 s
    learner's near-field AUC reaches 0.8 to stay within 10 s, and the AUC after adaptation is
    >= 0.9. "To stay": the first frames of T3 are scored by what T2 taught, and may touch 0.8 by
    chance before the dip that labelling the new ground ends; adaptation is the crossing after
    which the running mean no longer falls below 0.8."""
    from onboard.core.frames import FrameMetrics

    _, _, _, outs, t0, _ = drive
    t3 = [m for m in outs if isinstance(m, FrameMetrics) and m.environment == "T3" and m.auc["5s"] is not None]
    assert len(t3) >= 15, len(t3)
    start = t3[0].t
    run = np.convolve([m.auc["5s"] for m in t3], np.ones(3) / 3, mode="valid")
    below = np.flatnonzero(run < 0.8)
    first = 0 if not below.size else below[-1] + 1  # the running mean stays >= 0.8 from here
    assert first < run.size, np.round(run, 2)
    adapted_at = t3[first + 2].t
    assert adapted_at - start <= 10.0, adapted_at - start
    after = [m.auc["5s"] for m in t3 if m.t >= adapted_at]
    assert len(after) >= 6 and np.median(after) >= 0.9, np.round(after, 2)
