"""The real RAV4 drive through the vehicle path: ``onboard/rav4.example.toml`` builds the drivers,
the CAN log plays on a python-can bus, the IMU CSV through a VN-100 serial emulator.

    .venv/bin/python -m bench.rav4_vehicle [--speed 1.0]

The candump log (``rav4-bus0.candump.log``) is replayed by python-can's log player
(``can.LogReader`` + ``can.MessageSync``, ``hil_mocks.can_replay``) on a ``virtual`` bus in place
of ``can0``; the IMU rows (``imu_accel_gyro.csv``, forward-right-down) are sent as ``$VNYMR`` lines
on a pseudo-terminal in place of ``/dev/ttyUSB0``, each at its logged time. The configured drivers
(``onboard.core.wiring.build_drivers``: the Toyota DBC with ``strict = false`` and the
``[wheels.mapping]`` table, the VectorNav driver) decode them; the configured estimator
(``[estimator]``, track width from ``[vehicle]``) runs on what they delivered, in arrival order,
and its speed is compared with the car's own speed signal (``vehicle_speed.csv``).

``--speed`` plays the drive that many times faster; the host receive times are then stretched
back by the same factor before the estimator sees them. Prints the table; ``--json rav4_vehicle``
also writes ``bench/results/rav4_vehicle.json`` (the committed figures).
"""
from __future__ import annotations

import argparse
import dataclasses
import time
import uuid
from pathlib import Path

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json
from drivers.base import MessageSink
from drivers.can_wheels import CanWheelsDriver
from drivers.messages import ImuSample, WheelSpeeds
from drivers.serial_port import SerialDriver
from drivers.vectornav import encode_vnymr
from hil_mocks.can_replay import CanReplayer
from hil_mocks.pty_device import PtyDevice
from hil_mocks.serial_emulators import SerialEmulator
from onboard.config.vehicle import Config, load_config

ROOT = Path(__file__).resolve().parents[1]
RAV4_DIR = SHARED_DATA / "vehicle-logs" / "comma2k19-rav4"
RAV4_TOML = ROOT / "onboard" / "rav4.example.toml"


class ImuCsvEmulator(SerialEmulator):
    """A VN-100 that sends each row of an IMU log (device axes, forward-right-down) as a ``$VNYMR``
    line at its logged time divided by ``speed``, then stops (``done``)."""

    def __init__(self, device: PtyDevice, rows: np.ndarray, speed: float = 1.0, tick_hz: float = 500.0) -> None:
        super().__init__(device, tick_hz)
        self.rows, self.speed = rows, float(speed)
        self.offsets = (rows[:, 0] - rows[0, 0]) / self.speed
        self.next = 0

    @property
    def done(self) -> bool:
        return self.next >= len(self.rows)

    def _messages_due(self, t: float) -> int:
        due = int(np.searchsorted(self.offsets, t, side="right")) - self.next
        if self.next + due >= len(self.rows):
            self.request_stop()
        return max(due, 0)

    def _make_line(self, t: float, out_of_range: bool, counter_jump: int) -> bytes:
        r = self.rows[self.next]
        self.next += 1
        return encode_vnymr((0.0, 0.0, 0.0), (0.2, 0.0, 0.45), r[1:4], r[4:7])


def rav4_config(path: Path = RAV4_TOML) -> Config:
    """The RAV4 example, its DBC read from wherever the shared data lives on this host."""
    import tempfile

    text = path.read_text().replace("../../shared/data", str(SHARED_DATA))
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        copy.write_text(text)
        return load_config(copy)


def play(config: Config, speed: float = 1.0, directory: Path = RAV4_DIR, timeout_s: float = 300.0) -> dict:
    """Play the drive through the drivers ``config`` builds; returns their messages (arrival
    order, host times stretched back by ``speed``), the driver counters and the frames sent."""
    from onboard.core.wiring import build_drivers

    imu_rows = np.loadtxt(directory / "imu_accel_gyro.csv", delimiter=",", skiprows=1)
    channel = f"rav4-{uuid.uuid4().hex[:8]}"
    device = PtyDevice()
    cfg = config.replace(wheels={"interface": "virtual", "channel": channel, "queue_size": 20_000,
                                 "stale_timeout_s": 30.0}, imu={"port": device.path})
    sink = MessageSink(maxsize=500_000)
    drivers = build_drivers(cfg, sink)
    try:
        for d in drivers.values():
            d.start()
        wheels, imu = drivers["wheels"], drivers["imu"]
        assert isinstance(wheels, CanWheelsDriver) and isinstance(imu, SerialDriver)
        if not (wheels.connected.wait(5.0) and imu.connected.wait(5.0)):
            raise RuntimeError("the drivers did not open the bus and the pseudo-terminal")
        emulator = ImuCsvEmulator(device, imu_rows, speed)
        replayer = CanReplayer(directory / "rav4-bus0.candump.log", channel=channel, speed=speed)
        t0 = time.monotonic()
        emulator.start()
        replayer.start()
        if not replayer.join(timeout_s) or replayer.error is not None:
            raise RuntimeError(f"CAN replay did not finish: {replayer.error}")
        while not emulator.done and time.monotonic() - t0 < timeout_s:
            time.sleep(0.05)
        emulator.stop()
        deadline = time.monotonic() + 5.0
        imu = drivers["imu"]
        while imu.stats.snapshot()["messages"] < emulator.lines_sent and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)
    finally:
        for d in drivers.values():
            d.stop()
        device.close()
    msgs = [m for m in sink.drain() if isinstance(m, (ImuSample, WheelSpeeds))]
    msgs.sort(key=lambda m: m.t_host)
    if speed != 1.0:
        msgs = [dataclasses.replace(m, t_host=t0 + (m.t_host - t0) * speed) for m in msgs]
    return {"messages": msgs, "drivers": {n: d.stats.snapshot() for n, d in drivers.items()},
            "can_frames": replayer.sent, "imu_lines": emulator.lines_sent, "imu_rows": imu_rows}


def speed_rmse(config: Config, msgs: list, directory: Path = RAV4_DIR) -> dict:
    """The configured estimator on the delivered messages against ``vehicle_speed.csv``: the
    estimate at each reference time (the log clock, through the wheel frames' logged stamps)."""
    from estimation.estimator import SpeedPoseEstimator

    ref = np.loadtxt(directory / "vehicle_speed.csv", delimiter=",", skiprows=1)
    # host time -> log time, from the wheel readings (mapped speeds carry the frame's log stamp)
    wheels = [m for m in msgs if isinstance(m, WheelSpeeds)]
    host = np.array([m.t_host for m in wheels])
    log = np.array([m.t_device for m in wheels])
    offset = float(np.median(log - host))
    est = SpeedPoseEstimator(config.estimator)
    states = est.fit_stream(msgs)
    t = np.array([s.t for s in states]) + offset
    v = np.array([s.speed for s in states])
    inside = (ref[:, 0] >= t[0]) & (ref[:, 0] <= t[-1])
    err = np.interp(ref[inside, 0], t, v) - ref[inside, 1]
    after5 = ref[inside, 0] >= ref[0, 0] + 5.0
    return {"rmse_mps": float(np.sqrt(np.mean(err**2))), "rmse_after_5s_mps": float(np.sqrt(np.mean(err[after5] ** 2))),
            "max_abs_err_mps": float(np.abs(err).max()), "n_ref": int(inside.sum()),
            "host_jitter_ms": float(np.std(log - host - offset) * 1e3), "estimator": dataclasses.asdict(est.stats)
            if dataclasses.is_dataclass(est.stats) else {}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speed", type=float, default=1.0, help="play the drive this many times faster")
    ap.add_argument("--json", metavar="NAME", default=None,
                    help="also write bench/results/NAME.json (the committed figures: --json rav4_vehicle); "
                         "default: the table only, nothing tracked is rewritten")
    args = ap.parse_args(argv)
    single_thread()
    config = rav4_config()
    start = time.monotonic()
    run = play(config, args.speed)
    wall = time.monotonic() - start
    result = speed_rmse(config, run["messages"])
    n_imu = sum(isinstance(m, ImuSample) for m in run["messages"])
    n_wheels = sum(isinstance(m, WheelSpeeds) for m in run["messages"])
    print(markdown_table(["speed", "CAN frames", "wheel readings", "IMU lines", "IMU samples", "speed RMSE (m/s)",
                          "after 5 s", "max abs err", "wall s"],
                         [[f"{args.speed:g}x", run["can_frames"], n_wheels, run["imu_lines"], n_imu,
                           f"{result['rmse_mps']:.3f}", f"{result['rmse_after_5s_mps']:.3f}",
                           f"{result['max_abs_err_mps']:.3f}", f"{wall:.0f}"]]))
    if args.json is None:
        return 0
    write_json(args.json, {"speed": args.speed, "wall_s": wall, "can_frames": run["can_frames"],
                                "wheel_readings": n_wheels, "imu_lines": run["imu_lines"], "imu_samples": n_imu,
                                "drivers": run["drivers"], **{k: v for k, v in result.items() if k != "estimator"}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
