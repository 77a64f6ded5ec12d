"""The simulated camera's two sources: frames rendered live in the sim thread, and the same frames
rendered before the drive and delivered at their capture times."""
from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from drivers.base import MessageSink
from drivers.messages import CameraFrame, ImuSample, WheelSpeeds
from onboard.config.vehicle import Config
from onboard.core.frames import FrameTruth
from onboard.simulation.drive import (
    CaptureSchedule,
    LiveCamera,
    PrerenderedCamera,
    SimulatedDrive,
    build_scene,
    start_vehicle,
)

FPS = 10.0
DT = 0.01


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": 8.0, "camera_fps": FPS}, camera={"fps": FPS})


@pytest.fixture(scope="module")
def scene(config, shared_data):
    return build_scene(config, ycor_root=shared_data / "ycor" / "train")


def test_prerendered_frames_are_the_live_cameras_at_the_same_capture_times(config, scene, shared_data):
    duration = 1.5
    pre = PrerenderedCamera(scene, FPS, duration, dt=DT)
    # the live camera on a scene of its own (its renderer's noise draws start afresh), driven as
    # the sim thread drives it: a fresh vehicle stepped by dt, the camera asked at every step
    other = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    live_cam = LiveCamera(other, FPS)
    vehicle, _ = start_vehicle(other)
    t0 = 1000.0  # host clock at the drive's start
    live = []
    while vehicle.t + DT <= duration:
        truth = vehicle.step(DT)
        shot = live_cam.capture(truth, vehicle.t, t0 + vehicle.t)
        if shot is not None:
            live.append(shot)
    assert len(pre) == len(live) == 15
    for p, (frame, truth) in zip(pre.frames, live):
        got_frame, got_truth = pre.messages(p, t0 + p.t_sim)
        assert got_frame.t_host == frame.t_host and got_frame.frame_id == frame.frame_id
        assert np.array_equal(got_frame.image, frame.image)
        assert np.array_equal(got_truth.traversable, truth.traversable)
        assert got_truth.environment == truth.environment and got_truth.frame_id == truth.frame_id
    assert len({p.image.tobytes() for p in pre.frames}) == len(pre)  # the vehicle moved: no repeats
    # captures on the 10 ms steps: one per period
    assert np.allclose(np.diff([p.t_sim for p in pre.frames]), 1.0 / FPS, atol=DT)


def test_capture_schedule_after_a_late_step():
    s = CaptureSchedule(10.0)
    assert s.due(0.0) and not s.due(0.05) and s.due(0.1)
    # late steps (the sim thread lagged): 0.2 and 0.3 were missed; one of them is caught up at
    # the next step, the rest is not made up
    assert s.due(0.35) and s.due(0.36)
    assert not s.due(0.4) and s.due(0.46) and not s.due(0.5) and s.due(0.56)
    with pytest.raises(ValueError, match="fps"):
        CaptureSchedule(0.0)


def test_prerendered_camera_delivers_at_the_capture_times_on_the_host_clock(scene):
    pre = PrerenderedCamera(scene, FPS, 0.8, dt=DT)
    got: list[tuple[float, object]] = []
    sink = MessageSink(callback=lambda m: got.append((time.monotonic(), m)))
    stop = threading.Event()
    t0 = time.monotonic() + 0.05
    pre.run(sink, t0, stop)
    frames = [(t, m) for t, m in got if isinstance(m, CameraFrame)]
    truths = [m for _, m in got if isinstance(m, FrameTruth)]
    assert [m.frame_id for _, m in frames] == [p.frame_id for p in pre.frames] == [m.frame_id for m in truths]
    assert pre.delivered == len(pre) == 8
    for (put_at, m), p in zip(frames, pre.frames):
        assert m.t_host == pytest.approx(t0 + p.t_sim, abs=1e-9)  # stamped with its capture time
        assert put_at >= m.t_host  # never before it was captured
        assert np.array_equal(m.image, p.image) and m.image is not p.image  # a fresh buffer
    # a set stop ends the delivery at once; frames after until_s are not delivered
    again = MessageSink(callback=lambda m: got.append((0.0, m)))
    stop.set()
    n = len(got)
    pre.run(again, time.monotonic() + 10.0, stop)
    assert len(got) == n
    pre.run(again, time.monotonic() - 10.0, threading.Event(), until_s=0.25)  # all due: at once
    assert [m.frame_id for _, m in got[n:] if isinstance(m, CameraFrame)] == [0, 1, 2]


def test_prerendered_memory_is_bounded_and_sources_are_checked(scene, config):
    with pytest.raises(ValueError, match="max_mb"):
        PrerenderedCamera(scene, 30.0, 60.0, max_mb=100.0)
    with pytest.raises(ValueError, match="duration_s"):
        PrerenderedCamera(scene, 30.0, float("inf"))
    with pytest.raises(ValueError, match="camera_source"):
        SimulatedDrive(scene, config, MessageSink(), camera_source="webcam")


def test_simulated_vehicle_with_the_prerendered_camera(scene, config):
    """All drivers running, the camera thread delivering the pre-rendered frames at the rate."""
    drive_s = 2.0
    got: list[tuple[float, object]] = []
    sink = MessageSink(callback=lambda m: got.append((time.monotonic(), m)))
    vehicle = SimulatedDrive(scene, config, sink, max_duration_s=drive_s, camera_source="prerendered")
    pre = vehicle.prerender()
    assert vehicle.prerender() is pre and len(pre) == 20  # rendered once, before the start
    with vehicle:
        t0 = vehicle._t0
        vehicle.done.wait(drive_s + 5.0)
        time.sleep(0.3)  # the last frame is due at the end of the drive
    frames = [m for _, m in got if isinstance(m, CameraFrame)]
    assert vehicle.frames_rendered == len(frames) == len(pre)
    assert [round(m.t_host - t0, 6) for m in frames] == [round(p.t_sim, 6) for p in pre.frames]
    assert all(np.array_equal(m.image, p.image) for m, p in zip(frames, pre.frames))
    assert sum(isinstance(m, ImuSample) for _, m in got) > 50  # the drivers ran alongside
    assert sum(isinstance(m, WheelSpeeds) for _, m in got) > 20


def test_renderer_noise_by_saturating_cv2_passes_is_numpys_clip(scene):
    """The renderer adds its noise as cv2.add(up) then cv2.subtract(down): exactly
    clip(image + noise, 0, 255), saturated pixels included."""
    r = scene.renderer
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (r.camera.height, r.camera.width, 3), dtype=np.uint8)
    image[:40] = 255
    image[40:80] = 0
    assert len(r._noise_parts) == 4
    for up, down in r._noise_parts:
        noise = up.astype(np.int16) - down.astype(np.int16)  # each pixel has one part or none
        want = np.clip(image.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        assert np.array_equal(cv2.subtract(cv2.add(image, up), down), want)
        assert np.abs(noise).max() > 0 and not ((up > 0) & (down > 0)).any()
