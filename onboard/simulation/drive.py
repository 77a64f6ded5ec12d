"""The simulated drive: the vehicle in the textured T1/T2/T3 world, its sensors and its camera.

Two ways to feed the pipeline from the same simulated world:

- :func:`direct_drive` yields the drivers' message types straight from the truth, in time order,
  with sim time as ``t_host`` (no ptys, no bus): deterministic and as fast as the CPU allows; what
  the pipeline's unit tests use.
- :class:`SimulatedDrive` runs the drive in real time over the real drivers: the encoder ECU
  on python-can's virtual bus (stepped by the sim thread), the VectorNav IMU, NMEA GNSS and bumper
  emulators on pseudo-terminals (their own threads, reading the latest truth), each read by its
  real driver into one shared :class:`~drivers.base.MessageSink`. Camera frames go into the same
  sink directly as ``CameraFrame`` (a camera over USB has no wire protocol worth emulating here),
  each followed by its ``FrameTruth`` for the metrics. Faults can be scheduled during the drive.

The simulated camera has two sources (``SimulatedDrive(camera_source=...)``), with the same
capture schedule (:class:`CaptureSchedule`) and the same frames:

- ``"live"`` (the default, what ``python -m onboard`` runs): :class:`LiveCamera` renders each
  frame in the sim thread when it is due. Rendering costs CPU that a real camera does not take
  (a large share of a core at 30 Hz; docs/onboard.md).
- ``"prerendered"``: :class:`PrerenderedCamera` renders the frames of the whole drive (and their
  truth) before the clock starts, from the same deterministic vehicle truth at the same capture
  times, then a camera thread hands each one to the sink at its capture time on the host clock,
  as a camera driver does. What the whole-loop benchmark uses to measure the robot's own cost.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drivers.messages import CameraFrame, Message, VelocityCommand
from drivers.settings import check_number
from hil_mocks.render import FrameRenderer
from hil_mocks.sim_sensors import SensorModel, direct_messages
from hil_mocks.terrain import Terrain, TextureSet, load_textures, traversable_mask
from hil_mocks.vehicle import VehicleGeometry, VehicleSimulator, VehicleTruth
from hil_mocks.world import Route, TerrainWorld, build_route_world, route_order
from onboard.config.vehicle import Config
from onboard.core.frames import FrameTruth
from onboard.core.wiring import build_drivers, camera_model
from perception.geometry import CameraModel

if TYPE_CHECKING:
    from drivers.base import Driver
    from hil_mocks.serial_emulators import SerialEmulator

__all__ = ["CAMERA_SOURCES", "CaptureSchedule", "LiveCamera", "PrerenderedCamera", "PrerenderedFrame", "Scene",
           "SimulatedDrive", "build_scene", "emulated", "direct_drive", "frame_truth", "light_at", "start_vehicle"]


def light_at(t: float) -> float:
    """Global brightness over time: slow drifts like passing clouds (T1's lighting changes)."""
    return float(1.0 + 0.12 * math.sin(2 * math.pi * t / 37.0) + 0.05 * math.sin(2 * math.pi * t / 11.0))


def frame_truth(kinds: np.ndarray) -> np.ndarray:
    """``(H, W)`` int8 ground truth: 1 traversable, 0 not, -1 sky (ignored)."""
    out = traversable_mask(kinds).astype(np.int8)
    out[kinds == Terrain.SKY] = -1
    return out


@dataclass
class Scene:
    """Everything the simulated drive is made of."""

    world: TerrainWorld
    route: Route
    camera: CameraModel
    renderer: FrameRenderer
    geometry: VehicleGeometry = field(default_factory=VehicleGeometry)
    robot: str = "car"  # hil_mocks.small_robot.SIMULATORS
    brushes_per_min: float = 0.0  # spurious bumper closures (sim.bumper_brushes_per_min)
    seed: int = 0  # draws the brushes' times

    def vehicle(self) -> VehicleSimulator:
        from hil_mocks.small_robot import SIMULATORS

        return SIMULATORS[self.robot](self.world, self.route, self.geometry, brushes_per_min=self.brushes_per_min,
                                      seed=self.seed)


def default_camera(config: Config) -> CameraModel:
    """The configured camera (:func:`onboard.core.wiring.camera_model`)."""
    return camera_model(config)


def emulated(config: Config, ports: dict[str, str], channel: str, *, gnss: bool = True) -> Config:
    """``config`` as the simulated vehicle's devices need it: the serial devices on the emulators'
    ``ports`` (by device name), the IMU a VN-100, the bumper on (its own settings, or the
    defaults; off for a robot without one), GNSS on when ``gnss``, the wheels the reference encoder ECU on python-can's
    ``virtual`` bus ``channel``. Every other setting of those sections is the configuration's."""
    from drivers.bumper import BumperConfig
    from drivers.can_protocol import ENCODER_DBC, ENCODER_MESSAGE
    from drivers.gnss import GnssConfig
    from drivers.vectornav import VectorNavConfig

    c = config
    imu = c.imu if isinstance(c.imu, VectorNavConfig) else VectorNavConfig(port=ports["imu"])
    bumper: BumperConfig | None = c.bumper or BumperConfig(port=ports["bumper"], emit_every_message=True)
    if c.bumper is None and c.sim.robot != "car":  # a robot without a bumper (onboard.simulation.robots)
        bumper = None
    nmea = (c.gnss or GnssConfig(port=ports["gnss"])) if gnss else None
    return dataclasses.replace(
        c, imu=dataclasses.replace(imu, port=ports["imu"]),
        bumper=dataclasses.replace(bumper, port=ports["bumper"]) if bumper is not None else None,
        gnss=dataclasses.replace(nmea, port=ports["gnss"]) if nmea is not None else None,
        wheels=dataclasses.replace(c.wheels, channel=channel, interface="virtual", bus_kwargs={}, dbc=ENCODER_DBC,
                                   dbc_strict=True, mapping=None, encoder_message=ENCODER_MESSAGE, emit_ticks=False))


def build_scene(config: Config, textures: TextureSet | None = None, ycor_root: Path | None = None,
                camera: CameraModel | None = None) -> Scene:
    """World, route, camera and renderer for ``config.sim`` (textures from YCOR, cached): ``sim.seed``
    draws the layout and the textures' YCOR patches, ``sim.route`` orders the environments."""
    s, v = config.sim, config.vehicle
    if textures is None:
        from datasets.paths import SHARED_DATA

        textures = load_textures(ycor_root or SHARED_DATA / "ycor" / s.textures, seed=s.seed)
    world, route = build_route_world(env_length_m=s.env_length_m, speed_mps=s.speed_mps, seed=s.seed,
                                     order=route_order(s.route, s.seed))
    camera = camera or default_camera(config)
    return Scene(world, route, camera, FrameRenderer(camera, world, textures, seed=s.seed), v, s.robot,
                 s.bumper_brushes_per_min, s.seed)


def _render(scene: Scene, truth: VehicleTruth, t: float, frame_id: int,
            t_sim: float | None = None) -> tuple[CameraFrame, FrameTruth]:
    """Frame and truth stamped ``t``; the light follows the drive time ``t_sim`` (default ``t``)."""
    # plain floats: a numpy float64 pose would promote the renderer's float32 maps to float64
    pose = (float(truth.x), float(truth.y), float(truth.yaw))
    rendered = scene.renderer.render(pose, light=light_at(t if t_sim is None else t_sim))
    frame = CameraFrame(t_host=t, image=rendered.image, frame_id=frame_id, source="camera")
    return frame, FrameTruth(t_host=t, frame_id=frame_id, traversable=frame_truth(rendered.truth),
                             environment=truth.environment)


def start_vehicle(scene: Scene) -> tuple[VehicleSimulator, VehicleTruth]:
    """A fresh vehicle at the route's start and its first truth, as the real-time drive makes it
    (one 1 us step, so that the truth exists before the first 10 ms step)."""
    vehicle = scene.vehicle()
    return vehicle, vehicle.step(1e-6)


class CaptureSchedule:
    """When the simulated camera captures, on the drive's clock: the first step at or after each
    multiple of ``1 / fps``. After steps that came late (the sim thread lagged) it owes at most one
    frame: the missed ones are not made up in a burst."""

    def __init__(self, fps: float) -> None:
        check_number("fps", fps, positive=True)
        self.period = 1.0 / float(fps)
        self.next_t = 0.0

    def due(self, t_sim: float) -> bool:
        """True (and the schedule moves on) when a frame is to be captured at ``t_sim``."""
        if t_sim < self.next_t:
            return False
        self.next_t = max(self.next_t + self.period, t_sim)
        return True


class LiveCamera:
    """Renders a frame in the caller's thread whenever the schedule is due (``camera_source="live"``)."""

    def __init__(self, scene: Scene, fps: float) -> None:
        self.scene = scene
        self.schedule = CaptureSchedule(fps)
        self.next_id = 0

    def capture(self, truth: VehicleTruth, t_sim: float, t_host: float) -> tuple[CameraFrame, FrameTruth] | None:
        """The frame and truth seen at ``truth`` (drive time ``t_sim``, stamped ``t_host``), or
        None when no frame is due."""
        if not self.schedule.due(t_sim):
            return None
        out = _render(self.scene, truth, t_host, self.next_id, t_sim=t_sim)
        self.next_id += 1
        return out


@dataclass(frozen=True, eq=False)
class PrerenderedFrame:
    """One frame of a pre-rendered drive: capture time ``t_sim`` on the drive's clock."""

    t_sim: float
    frame_id: int
    image: np.ndarray = field(repr=False)  # (H, W, 3) uint8
    traversable: np.ndarray = field(repr=False)  # (H, W) int8, as FrameTruth
    environment: str = ""


class PrerenderedCamera:
    """The frames of a drive rendered ahead of time, delivered at their capture times.

    Construction steps a fresh vehicle (:func:`start_vehicle`) by ``dt`` up to ``duration_s`` (or
    the route's end) exactly as the real-time drive does and renders a frame with
    :class:`LiveCamera` at every capture, so the frames, their truth and their capture times are
    those a live drive without lag renders. :meth:`run` (the camera thread) then puts each
    ``CameraFrame`` (a fresh copy of the image, as a driver hands out a new buffer) and its
    ``FrameTruth`` into the sink at ``t0 + t_sim`` on the host clock, stamped with that time.

    Memory: a 640x480 frame and its truth take 1.2 MB, 30 s at 30 Hz about 1.1 GB; above
    ``max_mb`` construction raises ``ValueError`` before rendering anything.
    """

    def __init__(self, scene: Scene, fps: float, duration_s: float, *, dt: float = 0.01,
                 max_mb: float = 2048.0) -> None:
        check_number("duration_s", duration_s, positive=True)
        camera = LiveCamera(scene, fps)
        per_frame = scene.camera.width * scene.camera.height * 4  # RGB + int8 truth
        need_mb = (duration_s * fps + 1) * per_frame / 2**20
        if need_mb > max_mb:
            raise ValueError(f"prerendered camera: {duration_s:g} s at {fps:g} Hz needs {need_mb:.0f} MB of frames, "
                             f"more than max_mb={max_mb:g}; shorten the drive (max_duration_s) or raise max_mb")
        self.fps = float(fps)
        self.frames: list[PrerenderedFrame] = []
        vehicle, _ = start_vehicle(scene)
        while not vehicle.done and vehicle.t + dt <= duration_s:
            truth = vehicle.step(dt)
            shot = camera.capture(truth, vehicle.t, vehicle.t)
            if shot is not None:
                frame, frame_truth_ = shot
                self.frames.append(PrerenderedFrame(vehicle.t, frame.frame_id, frame.image,
                                                    frame_truth_.traversable, frame_truth_.environment))
        self.delivered = 0

    def __len__(self) -> int:
        return len(self.frames)

    @staticmethod
    def messages(frame: PrerenderedFrame, t_host: float) -> tuple[CameraFrame, FrameTruth]:
        """The frame as the camera delivers it, stamped ``t_host``."""
        return (CameraFrame(t_host=t_host, image=frame.image.copy(), frame_id=frame.frame_id, source="camera"),
                FrameTruth(t_host=t_host, frame_id=frame.frame_id, traversable=frame.traversable,
                           environment=frame.environment))

    def run(self, sink, t0: float, stop: threading.Event, until_s: float = math.inf,
            clock: Callable[[], float] = time.monotonic) -> None:
        """Deliver every frame at ``t0 + t_sim`` (host clock) until ``stop`` is set, the frames run
        out or a frame's time passes ``until_s`` (drive time)."""
        for frame in self.frames:
            if frame.t_sim > until_s:
                return
            due = t0 + frame.t_sim
            while (wait := due - clock()) > 0:
                if stop.wait(wait):
                    return
            if stop.is_set():
                return
            for msg in self.messages(frame, due):
                sink.put(msg)
            self.delivered += 1


def direct_drive(scene: Scene, config: Config, *, dt: float = 0.01, imu_hz: float = 100.0,
                 wheel_hz: float = 50.0, bumper_hz: float = 20.0, gnss_hz: float = 0.0, t_start: float = 0.0,
                 t_end: float | None = None, stop: Callable[[VehicleTruth], bool] | None = None,
                 seed: int = 0) -> Iterator[Message | FrameTruth]:
    """The drive's messages in time order, straight from the truth (sim time = ``t_host``).

    Frames are rendered only from ``t_start`` on (the vehicle drives from the route's start; what
    comes before is proprioception only). Ends when the route is done, at ``t_end`` or when
    ``stop(truth)`` is true. A robot without a bumper (``config.bumper`` None) sends none; one that
    publishes its velocity command sends it at 20 Hz. GNSS fixes at ``gnss_hz`` (0, the default:
    none; their noise comes from the generator the IMU's does, so the IMU's noise changes with them).
    """
    vehicle = scene.vehicle()
    kinds = ("imu", "wheels", *(("bumper",) if config.bumper is not None else ()), *(("gnss",) if gnss_hz else ()))
    sensors = SensorModel(seed=seed)
    every = {name: max(1, round(1.0 / (hz * dt))) for name, hz in
             (("imu", imu_hz), ("wheels", wheel_hz), ("bumper", bumper_hz), ("camera", config.sim.camera_fps),
              ("cmd_vel", 20.0), ("gnss", gnss_hz or 1.0))}
    frame_id, step = 0, 0
    while not vehicle.done:
        truth = vehicle.step(dt)
        step += 1
        t = round(step * dt, 9)
        if (t_end is not None and t > t_end) or (stop is not None and stop(truth)):
            return
        for kind in kinds:
            if step % every[kind] == 0:
                yield from direct_messages(truth, t, sensors, imu=kind == "imu", wheels=kind == "wheels",
                                           bumper=kind == "bumper", gnss=kind == "gnss", seq=step)
        if vehicle.commands and step % every["cmd_vel"] == 0:
            yield VelocityCommand(t_host=t, linear_mps=truth.command_mps)
        if step % every["camera"] == 0 and t >= t_start:
            yield from _render(scene, truth, t, frame_id)
            frame_id += 1


@dataclass(frozen=True)
class SimFaults:
    """Faults injected during a simulated drive (sim seconds from the start; ``None``: none).

    ``imu_stall``: (start, duration) the IMU stays connected but sends nothing.
    ``bumper_unplug``: (start, duration) the bumper's serial adapter vanishes and comes back.
    ``can_garbage``: times at which ``can_garbage_frames`` garbage frames hit the CAN bus.
    """

    imu_stall: tuple[float, float] | None = None
    bumper_unplug: tuple[float, float] | None = None
    can_garbage: tuple[float, ...] = ()
    can_garbage_frames: int = 40

    @classmethod
    def default_for(cls, duration_s: float) -> SimFaults:
        """One of each, spread over the first half of a drive."""
        d = duration_s
        return cls(imu_stall=(0.22 * d, 2.0), bumper_unplug=(0.36 * d, 2.0), can_garbage=(0.15 * d, 0.30 * d))


CAMERA_SOURCES = ("live", "prerendered")


class SimulatedDrive:
    """The simulated vehicle on the real drivers, in real time (see the module docstring).

    ``start()`` opens the pseudo-terminals and the virtual bus, starts emulators and drivers and
    the sim thread; every driver delivers into ``sink``. ``done`` is set when the route is driven
    (or ``max_duration_s`` has passed). ``stop()`` ends everything.

    ``camera_source``: ``"live"`` renders each frame in the sim thread when it is due;
    ``"prerendered"`` renders the whole drive's frames in ``start()`` before the clock starts
    (:class:`PrerenderedCamera`, at most ``max_prerender_mb`` of frames) and a camera thread
    delivers them at their capture times. ``frames_rendered`` counts the frames put into the
    sink either way.
    """

    def __init__(self, scene: Scene, config: Config, sink, *, faults: SimFaults | None = None,
                 dt: float = 0.01, max_duration_s: float | None = None, channel: str | None = None,
                 seed: int = 0, camera_source: str = "live", max_prerender_mb: float = 2048.0) -> None:
        if camera_source not in CAMERA_SOURCES:
            raise ValueError(f"camera_source must be one of {CAMERA_SOURCES}, got {camera_source!r}")
        self.camera_source = camera_source
        self.max_prerender_mb = float(max_prerender_mb)
        self.prerendered: PrerenderedCamera | None = None
        self._camera_thread: threading.Thread | None = None
        self.scene, self.config, self.sink = scene, config, sink
        self.faults = faults or SimFaults()
        self.dt = dt
        self.max_duration_s = max_duration_s if max_duration_s is not None else config.sim.max_duration_s
        self.channel = channel or f"inbc-sim-{id(self):x}"
        self.sensors = SensorModel(seed=seed)
        self.done = threading.Event()
        self._frames_live = 0
        self.t_sim = 0.0
        self.environment = ""
        self.injected: dict[str, int] = {"imu_stall": 0, "bumper_unplug": 0, "can_garbage_frames": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closers: list[Callable[[], None]] = []
        self.drivers: dict[str, Driver] = {}
        self.emulators: dict[str, SerialEmulator] = {}
        self.has_bumper = config.bumper is not None or config.sim.robot == "car"  # as emulated() wires it

    # -- wiring -----------------------------------------------------------------------------------

    def _build(self) -> None:
        from hil_mocks.encoder_ecu import EncoderEcu
        from hil_mocks.faults import Fault, FaultKind, FaultSchedule
        from hil_mocks.pty_device import PtyDevice
        from hil_mocks.serial_emulators import BumperEmulator, GnssEmulator, ImuEmulator
        from hil_mocks.sim_sensors import TruthTrack

        c = self.config
        self.vehicle, first = start_vehicle(self.scene)
        self.track = TruthTrack(first)
        track, sensors = self.track, self.sensors
        f = self.faults

        imu_faults = [Fault(FaultKind.STALL, *f.imu_stall)] if f.imu_stall else []
        bumper_faults = [Fault(FaultKind.VANISH, *f.bumper_unplug)] if f.bumper_unplug else []
        devices = {name: PtyDevice() for name in ("imu", "bumper", "gnss")}
        for dev in devices.values():
            self._closers.append(dev.close)
        self.emulators["imu"] = ImuEmulator(
            devices["imu"], rate_hz=c.sim.imu_rate_hz,
            accel=lambda t: sensors.imu_device_axes(track.latest)[0],
            gyro=lambda t: sensors.imu_device_axes(track.latest)[1],
            faults=FaultSchedule(imu_faults, seed=1))
        if self.has_bumper:
            self.emulators["bumper"] = BumperEmulator(
                devices["bumper"], mask=lambda t: int(track.latest.bumper), heartbeat_hz=20.0, rate_hz=50.0,
                faults=FaultSchedule(bumper_faults, seed=2))
        if c.sim.gnss and c.gnss is not None:
            self.emulators["gnss"] = GnssEmulator(
                devices["gnss"], rate_hz=c.sim.gnss_rate_hz,
                lat=lambda t: sensors.gnss(track.latest)["lat"], lon=lambda t: sensors.gnss(track.latest)["lon"],
                speed_mps=lambda t: sensors.gnss(track.latest)["speed_mps"],
                course_deg=lambda t: sensors.gnss(track.latest)["course_deg"])
        v = c.vehicle
        self.ecu = EncoderEcu(self.channel, speeds=lambda t: track.latest.wheel_mps, rate_hz=c.sim.can_rate_hz,
                              ticks_per_rev=float(v.ticks_per_rev), wheel_radius_m=v.wheel_radius_m)
        self._closers.append(self.ecu.close)

        # the drivers are wired as on a real vehicle (onboard.core.wiring); only the configuration differs
        ports = {name: dev.path for name, dev in devices.items()}
        self.drivers.update(build_drivers(emulated(c, ports, self.channel, gnss="gnss" in self.emulators), self.sink))

    def prerender(self) -> PrerenderedCamera:
        """Render the drive's frames now (``camera_source="prerendered"``; ``start()`` calls it)."""
        if self.prerendered is None:
            if not math.isfinite(self.max_duration_s):
                raise ValueError("camera_source='prerendered' needs a finite max_duration_s")
            self.prerendered = PrerenderedCamera(self.scene, self.config.sim.camera_fps, self.max_duration_s,
                                                 dt=self.dt, max_mb=self.max_prerender_mb)
        return self.prerendered

    def start(self) -> SimulatedDrive:
        from drivers.can_wheels import CanWheelsDriver

        if self.camera_source == "prerendered":
            self.prerender()  # before any clock or thread starts
        self._build()
        for d in self.drivers.values():
            d.start()
        # the CAN driver only sees frames sent after its bus is open
        wheels = self.drivers["wheels"]
        assert isinstance(wheels, CanWheelsDriver)
        wheels.connected.wait(2.0)
        self._t0 = time.monotonic()
        for e in self.emulators.values():
            e.start()
        self._thread = threading.Thread(target=self._loop, name="sim-vehicle", daemon=True)
        self._thread.start()
        if self.prerendered is not None:
            self._camera_thread = threading.Thread(target=self._camera_loop, name="sim-camera", daemon=True)
            self._camera_thread.start()
        return self

    def _camera_loop(self) -> None:
        camera = self.prerendered
        assert camera is not None  # made by start()
        camera.run(self.sink, self._t0, self._stop, until_s=self.max_duration_s)

    @property
    def frames_rendered(self) -> int:
        """Camera frames put into the sink so far (rendered live, or delivered pre-rendered)."""
        return self._frames_live + (self.prerendered.delivered if self.prerendered is not None else 0)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._camera_thread is not None:
            self._camera_thread.join(5.0)
        for e in self.emulators.values():
            e.stop()
        for d in self.drivers.values():
            d.stop()
        for close in reversed(self._closers):
            try:
                close()
            except Exception:
                pass
        self.done.set()

    def __enter__(self) -> SimulatedDrive:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def status(self) -> str:
        parts = [f"sim t={self.t_sim:5.1f}s {self.environment}"]
        for name, d in self.drivers.items():
            s = d.stats.snapshot()
            bad = sum(v for k, v in s.items() if k not in ("messages", "frames"))
            parts.append(f"{name} {s.get('messages', 0)} ok/{bad} bad")
        return ", ".join(parts)

    # -- the sim thread -----------------------------------------------------------------------------

    def _loop(self) -> None:
        import random

        c = self.config
        camera = LiveCamera(self.scene, c.sim.camera_fps) if self.camera_source == "live" else None
        ecu_period = 1.0 / c.sim.can_rate_hz
        next_ecu = next_cmd = 0.0
        garbage = sorted(self.faults.can_garbage)
        rng = random.Random(7)
        vehicle = self.vehicle
        try:
            while not self._stop.is_set():
                target = time.monotonic() - self._t0
                if target > self.max_duration_s or vehicle.done:
                    break
                truth = None
                while vehicle.t + self.dt <= target:  # keep the truth on the host clock
                    truth = vehicle.step(self.dt)
                if truth is None:
                    self._stop.wait(self.dt / 2)
                    continue
                self.track.update(truth)
                self.t_sim, self.environment = vehicle.t, truth.environment
                while next_ecu <= vehicle.t:
                    self.ecu.step()
                    next_ecu += ecu_period
                while garbage and garbage[0] <= vehicle.t:
                    garbage.pop(0)
                    self.ecu.send_garbage(self.faults.can_garbage_frames, rng)
                    self.injected["can_garbage_frames"] += self.faults.can_garbage_frames
                if vehicle.commands and vehicle.t >= next_cmd:  # the planner's command, in-process at 20 Hz
                    self.sink.put(VelocityCommand(t_host=self._t0 + vehicle.t, linear_mps=truth.command_mps))
                    next_cmd = vehicle.t + 0.05
                shot = camera.capture(truth, vehicle.t, self._t0 + vehicle.t) if camera is not None else None
                if shot is not None:
                    self._frames_live += 1
                    for msg in shot:
                        self.sink.put(msg)
        finally:
            f = self.faults
            self.injected["imu_stall"] = int(f.imu_stall is not None and self.t_sim > f.imu_stall[0])
            self.injected["bumper_unplug"] = int(f.bumper_unplug is not None and self.t_sim > f.bumper_unplug[0])
            self.done.set()
