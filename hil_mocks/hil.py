"""Hardware in the loop across processes: the simulated vehicle's devices, served by one process.

``python -m hil_mocks`` drives the simulated vehicle along the route through the terrain world
(the same :func:`~hil_mocks.world.build_route_world` and :class:`~hil_mocks.vehicle.VehicleSimulator`
as the in-process drive) and serves what its sensors read over their real wire protocols:

- the IMU (VectorNav ``$VNYMR``, or WitMotion ``0x55`` frames), the NMEA GNSS receiver and the
  bumper controller on pseudo-terminals, published as stable symlinks in ``--link-dir``;
- the wheel-encoder ECU on a CAN bus that crosses processes: python-can's ``udp_multicast``
  interface over loopback (group ``--can-channel``, UDP ``--can-port``; a free port by default,
  so parallel runs on one host do not hear each other), or any other python-can interface
  (``--can-interface socketcan --can-channel vcan0`` where the kernel has vcan).

- the camera as a folder of the route's frames rendered ahead (``--camera-s`` seconds at
  ``--camera-fps``, :mod:`hil_mocks.hil_camera`), which ``camera.source`` reads and loops.

``--devices`` picks a subset, so the devices can run as separate processes, each with the same
world, route and seed. The process prints one line per device, then ``ready {json}`` (the
endpoints) once every device is up; ``--print-config FILE`` first writes the endpoints as a TOML
configuration (JSON when FILE ends in ``.json``; ``-`` for stdout) that ``python -m onboard run
--config`` runs as it is when every device is served. It runs until ``--duration`` s or SIGTERM/SIGINT,
then prints ``done {json}`` (frames and lines sent, faults injected per device) and exits 0. After the route's end the
vehicle stands still and the devices keep talking.

Faults: ``--fault DEVICE:KIND:START[:DURATION[:EVERY[:COUNT]]]`` (``hil_mocks.faults`` kinds;
for the ECU see :class:`~hil_mocks.encoder_ecu.EcuRunner`, ``reset`` included), any number.
"""
from __future__ import annotations

import json
import socket
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.settings import check_number
from hil_mocks.encoder_ecu import EcuRunner, EncoderEcu, run_paced
from hil_mocks.faults import Fault, FaultKind, FaultSchedule, parse_fault
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import BumperEmulator, GnssEmulator, ImuEmulator, SerialEmulator, WitMotionEmulator
from hil_mocks.sim_sensors import SensorModel, TruthTrack
from hil_mocks.stop_flag import StopFlag
from hil_mocks.vehicle import VehicleGeometry, VehicleSimulator, VehicleTruth
from hil_mocks.world import build_route_world

__all__ = ["CAMERA", "DEVICES", "HilOptions", "HilVehicle", "config_fragment", "free_udp_port", "parse_device_fault"]

DEVICES = ("imu", "gnss", "bumper", "wheels")  # the devices faults can be injected into
CAMERA = "camera"  # the route's frames rendered ahead into an image folder (hil_mocks.hil_camera)
IMU_PROTOCOLS = ("vectornav", "witmotion")
DEFAULT_GROUP = "239.74.163.2"  # python-can's default IPv4 group for udp_multicast


def parse_device_fault(spec: str) -> tuple[str, Fault]:
    """``device:kind:start[:duration[:every[:count]]]`` -> (device, Fault)."""
    device, _, rest = spec.partition(":")
    if device not in DEVICES:
        raise ValueError(f"fault {spec!r}: device must be one of {', '.join(DEVICES)}")
    fault = parse_fault(rest)
    if fault.kind is FaultKind.RESET and device != "wheels":
        raise ValueError(f"fault {spec!r}: reset is a fault of the wheel-encoder ECU (wheels)")
    return device, fault


def free_udp_port() -> int:
    """A UDP port nobody holds now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


@dataclass
class HilOptions:
    """What ``python -m hil_mocks`` serves (see the module docstring)."""

    devices: tuple[str, ...] = DEVICES
    imu_protocol: str = "vectornav"
    link_dir: Path | None = None
    can_interface: str = "udp_multicast"
    can_channel: str = DEFAULT_GROUP
    can_port: int | None = None  # udp_multicast only; None: a free port
    imu_rate_hz: float = 100.0
    gnss_rate_hz: float = 5.0
    can_rate_hz: float = 50.0
    env_length_m: float = 45.0
    speed_mps: float = 1.5
    seed: int = 0
    faults: dict[str, list[Fault]] = field(default_factory=dict)
    camera_s: float = 20.0  # seconds of the route's camera frames rendered ahead
    camera_fps: float = 4.0

    def __post_init__(self) -> None:
        unknown = [d for d in self.devices if d not in (*DEVICES, CAMERA)]
        if unknown or not self.devices:
            raise ValueError(f"devices must be a non-empty subset of {', '.join((*DEVICES, CAMERA))}, "
                             f"got {self.devices!r}")
        if self.imu_protocol not in IMU_PROTOCOLS:
            raise ValueError(f"imu protocol must be one of {', '.join(IMU_PROTOCOLS)}, got {self.imu_protocol!r}")
        for name in ("imu_rate_hz", "gnss_rate_hz", "can_rate_hz", "env_length_m", "speed_mps", "camera_s",
                     "camera_fps"):
            check_number(name, getattr(self, name), positive=True)


class HilVehicle:
    """The world, the vehicle and the devices of :class:`HilOptions`, in this process."""

    def __init__(self, options: HilOptions) -> None:
        self.options = o = options
        world, route = build_route_world(env_length_m=o.env_length_m, speed_mps=o.speed_mps, seed=o.seed)
        self.world, self.route = world, route
        self.vehicle = VehicleSimulator(world, route, VehicleGeometry())
        self.track = TruthTrack(self.vehicle.step(1e-6))
        self.sensors = SensorModel(seed=o.seed)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if o.link_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="hil-")
            self.link_dir = Path(self._tmp.name)
        else:
            self.link_dir = Path(o.link_dir)
        self.link_dir.mkdir(parents=True, exist_ok=True)
        self.schedules = {d: FaultSchedule(o.faults.get(d, []), seed=o.seed + i) for i, d in enumerate(DEVICES)}
        self.ptys: dict[str, PtyDevice] = {}
        self.emulators: dict[str, SerialEmulator] = {}
        self.ecu: EncoderEcu | None = None
        self.can_kwargs: dict[str, Any] = {}
        self._ecu_runner: EcuRunner | None = None

    # -- devices --------------------------------------------------------------------------------

    def start(self) -> HilVehicle:
        o, track, sensors = self.options, self.track, self.sensors
        serial = [d for d in ("imu", "gnss", "bumper") if d in o.devices]
        for d in serial:
            self.ptys[d] = PtyDevice(self.link_dir / d)
        if "imu" in self.ptys:
            if o.imu_protocol == "vectornav":
                self.emulators["imu"] = ImuEmulator(
                    self.ptys["imu"], rate_hz=o.imu_rate_hz, faults=self.schedules["imu"],
                    accel=lambda t: sensors.imu_device_axes(track.latest)[0],
                    gyro=lambda t: sensors.imu_device_axes(track.latest)[1])
            else:  # WitMotion reports z up, like the base frame
                self.emulators["imu"] = WitMotionEmulator(
                    self.ptys["imu"], rate_hz=o.imu_rate_hz, faults=self.schedules["imu"],
                    accel=lambda t: sensors.imu_base_axes(track.latest)[0],
                    gyro=lambda t: sensors.imu_base_axes(track.latest)[1])
        if "gnss" in self.ptys:
            self.emulators["gnss"] = GnssEmulator(
                self.ptys["gnss"], rate_hz=o.gnss_rate_hz, faults=self.schedules["gnss"],
                lat=lambda t: sensors.gnss(track.latest)["lat"], lon=lambda t: sensors.gnss(track.latest)["lon"],
                speed_mps=lambda t: sensors.gnss(track.latest)["speed_mps"],
                course_deg=lambda t: sensors.gnss(track.latest)["course_deg"])
        if "bumper" in self.ptys:
            self.emulators["bumper"] = BumperEmulator(
                self.ptys["bumper"], mask=lambda t: int(track.latest.bumper), heartbeat_hz=20.0, rate_hz=50.0,
                faults=self.schedules["bumper"])
        if "wheels" in o.devices:
            if o.can_interface == "udp_multicast":
                self.can_kwargs = {"port": o.can_port if o.can_port is not None else free_udp_port()}
            geo = self.vehicle.geometry
            self.ecu = EncoderEcu(o.can_channel, speeds=lambda t: track.latest.wheel_mps, interface=o.can_interface,
                                  bus_kwargs=self.can_kwargs, rate_hz=o.can_rate_hz,
                                  ticks_per_rev=float(geo.ticks_per_rev), wheel_radius_m=geo.wheel_radius_m)
            self._ecu_runner = EcuRunner(self.ecu, self.schedules["wheels"])
        if CAMERA in o.devices:
            from hil_mocks.hil_camera import render_route_frames

            render_route_frames(self.world, self.route, self.link_dir / CAMERA, seconds=o.camera_s,
                                fps=o.camera_fps, seed=o.seed)
        for emu in self.emulators.values():
            emu.start()
        return self

    def endpoints(self) -> dict[str, dict[str, Any]]:
        """Where each device can be reached, keyed as the onboard configuration's sections."""
        out: dict[str, dict[str, Any]] = {}
        rates: dict[str, float] = {}  # the emulated devices' rates: [sim] keys of the onboard configuration
        if "imu" in self.ptys:
            out["imu"] = {"port": self.ptys["imu"].path, "protocol": self.options.imu_protocol}
            rates["imu_rate_hz"] = self.options.imu_rate_hz
        if "gnss" in self.ptys:
            out["gnss"] = {"enabled": True, "port": self.ptys["gnss"].path}
            rates["gnss_rate_hz"] = self.options.gnss_rate_hz
        if "bumper" in self.ptys:
            out["bumper"] = {"port": self.ptys["bumper"].path}
        if self.ecu is not None:
            geo = self.vehicle.geometry
            out["wheels"] = {"interface": self.options.can_interface, "channel": self.options.can_channel,
                             "bus_kwargs": dict(self.can_kwargs)}
            rates["can_rate_hz"] = self.options.can_rate_hz
            out["vehicle"] = {"ticks_per_rev": geo.ticks_per_rev, "wheel_radius_m": geo.wheel_radius_m}
        if CAMERA in self.options.devices:
            out["camera"] = {"source": str(self.link_dir / CAMERA), "fps": self.options.camera_fps, "loop": True}
        if rates:
            out["sim"] = rates
        return out

    # -- the drive ------------------------------------------------------------------------------

    def run(self, stop: threading.Event | StopFlag, duration: float | None = None) -> None:
        """Drive in real time until ``stop`` or ``duration`` s: the vehicle steps every 10 ms,
        the ECU sends at its rate (serial emulators run on their own threads)."""
        dt = 0.01
        ecu_period = 1.0 / self.options.can_rate_hz
        next_ecu = [0.0]

        def tick(t: float) -> None:
            vehicle = self.vehicle
            truth = None
            while not vehicle.done and vehicle.t + dt <= t:
                truth = vehicle.step(dt)
            if truth is not None:
                self.track.update(truth)
            elif vehicle.done:
                self.track.update(_standing(self.track.latest))
            while self._ecu_runner is not None and next_ecu[0] <= t:
                self._ecu_runner.tick(next_ecu[0])
                next_ecu[0] += ecu_period

        run_paced(min(dt, ecu_period), tick, stop, duration)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, emu in self.emulators.items():
            out[name] = {"lines": emu.lines_sent, "injected": dict(self.schedules[name].injected)}
        if self.ecu is not None:
            out["wheels"] = {"frames": self.ecu.sent, "injected": dict(self.schedules["wheels"].injected)}
        return out

    def close(self) -> None:
        for emu in self.emulators.values():
            emu.stop()
        if self.ecu is not None:
            self.ecu.close()
        for dev in self.ptys.values():
            dev.close()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> HilVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _standing(truth: VehicleTruth) -> VehicleTruth:  # the route is driven: the vehicle stands still
    return replace(truth, speed=0.0, yaw_rate=0.0, accel=0.0, wheel_mps=(0.0, 0.0, 0.0, 0.0), bumper=False)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return json.dumps(str(v))  # a JSON string is a TOML basic string


def config_fragment(endpoints: dict[str, dict[str, Any]], fmt: str = "toml") -> str:
    """The endpoints as a configuration fragment: TOML tables (``fmt="toml"``) or JSON."""
    if fmt == "json":
        return json.dumps(endpoints, indent=2) + "\n"
    if fmt != "toml":
        raise ValueError(f"fmt must be 'toml' or 'json', got {fmt!r}")
    lines = ["# written by python -m hil_mocks: where the emulated devices are"]
    for section, values in endpoints.items():
        lines.append(f"\n[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def parse_devices(text: str) -> tuple[str, ...]:
    return tuple(d.strip() for d in text.split(",") if d.strip())


def options_from_args(args: Any, faults: Sequence[str]) -> HilOptions:
    by_device: dict[str, list[Fault]] = {}
    for spec in faults:
        device, fault = parse_device_fault(spec)
        by_device.setdefault(device, []).append(fault)
    return HilOptions(devices=parse_devices(args.devices), imu_protocol=args.imu_protocol, link_dir=args.link_dir,
                      can_interface=args.can_interface, can_channel=args.can_channel, can_port=args.can_port,
                      imu_rate_hz=args.imu_rate, gnss_rate_hz=args.gnss_rate, can_rate_hz=args.can_rate,
                      env_length_m=args.env_length_m, speed_mps=args.speed_mps, seed=args.seed, faults=by_device,
                      camera_s=args.camera_s, camera_fps=args.camera_fps)
