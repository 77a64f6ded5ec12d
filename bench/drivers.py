"""Throughput and latency of every driver, all running at once, at ten times the real rates.

Real rates: IMU 200 Hz, each wheel 100 Hz (one CAN FD frame carries all four), bumper 20 Hz
(heartbeat), GNSS 10 Hz epochs; the benchmark runs them at ``--factor`` (default 10) times that:
VN-100 ``$VNYMR`` at 2000 Hz and the bumper at 200 Hz over pseudo-terminals (the serial emulators
of ``hil_mocks.serial_emulators``), the encoder ECU at 1000 frames/s on python-can's virtual bus,
and NMEA epochs (RMC+VTG+GGA) at 100 Hz, all at once in one process.

Latency is emulator write -> message delivered to the driver's callback (both ``time.monotonic()``):

- CAN: the ECU records ``t_write`` just before ``bus.send`` keyed by the frame's ECU timestamp
  (unique for 71 min); the delivered ``WheelTicks.t_device`` gives that key back.
- bumper: the line's sequence number (``BumperState.seq``) indexes the emulator's write log
  (``emit_every_message=True`` so each heartbeat is delivered).
- IMU: VNYMR has no sequence number, so the emulator writes the line's index into the yaw field
  (``yaw = index * 0.001 deg``, modulo 100 deg) and ``ImuSample.ypr[0]`` gives it back.
- GNSS: fixes are matched to epochs in order (the k-th fix to the k-th GGA line written); valid
  only when no epoch was lost, which the table reports.

The serial emulators stamp ``t_write`` right *after* ``write()`` returns, the CAN ECU right
*before* ``send()``; the difference (one syscall, tens of microseconds) is within the noise here.

Two setups, interleaved run by run so both see the same background load: all drivers at once,
and the CAN driver alone (its peer without the serial load). Run ``python -m bench.drivers
[--seconds 5] [--repeats 3] [--factor 10] [--can-only]``. Each figure is the median over repeats.
Prints a markdown table and writes ``bench/results/drivers.json``.

``--parsers``: only each driver's parser (``feed`` on bytes, the CAN decoder on frames), no
ports, 20,000 lines each; writes ``bench/results/drivers_parsers.json``.
"""
from __future__ import annotations

import argparse
import statistics
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench._common import SHARED_DATA, markdown_table, single_thread, write_json
from drivers.can_wheels import CanWheelsConfig, CanWheelsDriver, SignalMapping
from drivers.messages import BumperState, GnssFix, ImuSample, WheelSpeeds, WheelTicks
from hil_mocks.encoder_ecu import EncoderEcu

REAL_HZ = {"imu": 200.0, "wheels": 100.0, "bumper": 20.0, "gnss": 10.0}


@dataclass
class Probe:
    """Delivered messages of one driver (``(t_delivered, msg)``) and how to find their write time."""

    name: str
    target_hz: float
    kind: type
    write_time: Callable[[Any], float | None]
    written: Callable[[], int]
    got: list[tuple[float, Any]] = field(default_factory=list)
    driver: Any = None

    def callback(self, msg: Any) -> None:
        t = time.monotonic()
        if isinstance(msg, self.kind):
            self.got.append((t, msg))

    def result(self, seconds: float) -> dict[str, Any]:
        lat = [t - tw for t, m in self.got if (tw := self.write_time(m)) is not None]
        lat_ms = np.array(lat) * 1e3
        stats = self.driver.stats.snapshot()
        written = self.written()
        return {
            "driver": self.name,
            "target_hz": self.target_hz,
            "written_per_s": written / seconds,
            "delivered_per_s": len(self.got) / seconds,
            "written": written,
            "delivered": len(self.got),
            "matched": len(lat),
            "latency_median_ms": float(np.median(lat_ms)) if lat else float("nan"),
            "latency_p99_ms": float(np.percentile(lat_ms, 99)) if lat else float("nan"),
            "latency_max_ms": float(lat_ms.max()) if lat else float("nan"),
            "drops": stats["drops"],
            "errors": stats["checksum_errors"] + stats["parse_errors"],
        }


def _can_probe(factor: float, channel: str) -> tuple[Probe, EncoderEcu]:
    writes: dict[int, float] = {}
    ecu = EncoderEcu(channel, (2.0, 2.0, 2.0, 2.0), rate_hz=REAL_HZ["wheels"] * factor,
                     on_send=lambda t_us, _c, t: writes.__setitem__(t_us, t))
    probe = Probe("can_wheels (encoder ECU)", REAL_HZ["wheels"] * factor, WheelTicks,
                  lambda m: writes.get(round(m.t_device * 1e6) % 2**32), lambda: ecu.sent)
    cfg = CanWheelsConfig(channel=channel, interface="virtual", queue_size=4096, stale_timeout_s=1.0)
    probe.driver = CanWheelsDriver(cfg, callback=probe.callback)
    return probe, ecu


def _serial_probes(factor: float) -> tuple[list[Probe], list[Any], list[Any]]:
    from drivers.bumper import BumperConfig, BumperDriver
    from drivers.gnss import GnssConfig, GnssDriver
    from drivers.vectornav import VectorNavConfig, VectorNavDriver
    from hil_mocks import signals
    from hil_mocks.pty_device import PtyDevice
    from hil_mocks.serial_emulators import BumperEmulator, GnssEmulator, ImuEmulator

    devices = [PtyDevice() for _ in range(3)]
    imu_dev, bmp_dev, gnss_dev = devices

    index = iter(range(10**9))
    imu = ImuEmulator(imu_dev, rate_hz=REAL_HZ["imu"] * factor,
                      ypr=lambda t: (next(index) % 100_000 * 0.001, 0.0, 0.0),
                      gyro=signals.vector(0.01, 0.0, 0.0))
    # poll the switches 5x faster than the heartbeat so that heartbeats leave on time (the
    # emulator sends one when a poll finds a period elapsed: polling at the heartbeat rate
    # itself skips every other one to jitter)
    bumper = BumperEmulator(bmp_dev, heartbeat_hz=REAL_HZ["bumper"] * factor, rate_hz=5 * REAL_HZ["bumper"] * factor)
    gnss = GnssEmulator(gnss_dev, rate_hz=REAL_HZ["gnss"] * factor)

    def imu_write(m: ImuSample) -> float | None:
        # the yaw field carries the line index modulo 100000 (runs here are far shorter)
        assert m.ypr is not None  # VNYMR carries attitude
        i = round(m.ypr[0] * 1000)
        return imu.write_times[i] if i < len(imu.write_times) else None

    def nth(times: list[float], i: int) -> float | None:
        return times[i] if 0 <= i < len(times) else None

    p_imu = Probe("vectornav (VN-100 $VNYMR)", REAL_HZ["imu"] * factor, ImuSample, imu_write,
                  lambda: len(imu.write_times))
    p_imu.driver = VectorNavDriver(VectorNavConfig(port=imu_dev.path), callback=p_imu.callback)
    p_bmp = Probe("bumper ($BMP heartbeat)", REAL_HZ["bumper"] * factor, BumperState,
                  lambda m: nth(bumper.write_times, m.seq), lambda: len(bumper.write_times))
    p_bmp.driver = BumperDriver(BumperConfig(port=bmp_dev.path, emit_every_message=True), callback=p_bmp.callback)
    gnss_fix_index: dict[int, int] = {}

    def gnss_write(m: GnssFix) -> float | None:
        k = gnss_fix_index.setdefault(id(m), len(gnss_fix_index))
        return nth(gnss.write_times, 3 * k + 2)  # RMC, VTG, GGA: the fix completes on GGA

    p_gnss = Probe("gnss (NMEA RMC+VTG+GGA epoch)", REAL_HZ["gnss"] * factor, GnssFix, gnss_write,
                   lambda: len(gnss.write_times) // 3)
    p_gnss.driver = GnssDriver(GnssConfig(port=gnss_dev.path), callback=p_gnss.callback)
    return [p_imu, p_bmp, p_gnss], [imu, bumper, gnss], devices


def run_once(seconds: float, factor: float, serial: bool) -> list[dict[str, Any]]:
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    can_probe, ecu = _can_probe(factor, channel)
    probes: list[Probe] = [can_probe]
    emulators: list[Any] = [ecu]
    devices: list[Any] = []
    if serial:
        sp, se, devices = _serial_probes(factor)
        probes += sp
        emulators += se
    for p in probes:
        p.driver.start()
    for p in probes:
        if not p.driver.connected.wait(5.0):
            raise RuntimeError(f"{p.name} did not connect")
    t0 = time.monotonic()
    for e in emulators:
        e.start()
    time.sleep(seconds)
    for e in emulators:
        e.stop()
    elapsed = time.monotonic() - t0
    time.sleep(0.5)  # let the drivers read what is still on the wire
    for p in probes:
        p.driver.stop()
    ecu.close()
    for d in devices:
        d.close()
    return [p.result(elapsed) for p in probes]


def can_flood(repeats: int, n: int = 20_000) -> dict[str, Any]:
    """Capacity of the encoder path: ``n`` ECU frames sent back to back, time until all decoded."""
    rates = []
    for _ in range(repeats):
        channel = f"flood-{uuid.uuid4().hex[:8]}"
        cfg = CanWheelsConfig(channel=channel, interface="virtual", queue_size=64, stale_timeout_s=30.0)
        drv = CanWheelsDriver(cfg, callback=lambda m: None).start()
        drv.connected.wait(5.0)
        with EncoderEcu(channel, (2.0,) * 4) as ecu:
            t0 = time.perf_counter()
            ecu.flood(n)
            while drv.stats.frames < n:
                time.sleep(0.001)
            rates.append(n / (time.perf_counter() - t0))
        drv.stop()
    return {"frames_per_s": statistics.median(rates), "frames": n}


def decoder_only(repeats: int, n: int = 20_000) -> dict[str, Any]:
    """Cost of :class:`EncoderFrameDecoder.decode` alone (CRC, cantools decode, wrap, messages)."""
    import can

    from drivers.can_protocol import encode_encoder_frame
    from drivers.can_wheels import CanDriverStats, EncoderFrameDecoder

    frames = [can.Message(arbitration_id=0x1A0, data=encode_encoder_frame((5 * k,) * 4, 1000 * k, k), is_fd=True)
              for k in range(n)]
    rates = []
    for _ in range(repeats):
        dec = EncoderFrameDecoder(CanWheelsConfig(channel="x", interface="virtual"), CanDriverStats())
        t0 = time.perf_counter()
        for m in frames:
            dec.decode(m, 0.0)
        rates.append(n / (time.perf_counter() - t0))
    return {"frames_per_s": statistics.median(rates), "us_per_frame": 1e6 / statistics.median(rates)}


def rav4_unpaced(repeats: int) -> dict[str, Any]:
    """Decode throughput of the signal-mapping path: the RAV4 log replayed with no pacing."""
    from hil_mocks.can_replay import replay_log

    d = SHARED_DATA / "vehicle-logs" / "comma2k19-rav4"
    rates = []
    for _ in range(repeats):
        channel = f"rav4-{uuid.uuid4().hex[:8]}"
        n_wheel = 0

        def count(m: Any) -> None:
            nonlocal n_wheel
            n_wheel += isinstance(m, WheelSpeeds)

        mapping = SignalMapping(
            "WHEEL_SPEEDS", ("WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR")
        )
        cfg = CanWheelsConfig(channel=channel, interface="virtual", dbc=SHARED_DATA / "dbc" / "_toyota_2017.dbc",
                              dbc_strict=False, mapping=mapping, stale_timeout_s=30.0)
        drv = CanWheelsDriver(cfg, callback=count).start()
        drv.connected.wait(5.0)
        t0 = time.perf_counter()
        sent = replay_log(d / "rav4-bus0.candump.log", channel=channel, speed=None)
        while drv.stats.frames + drv.stats.ignored < sent:
            time.sleep(0.001)
        dt = time.perf_counter() - t0
        drv.stop()
        rates.append((sent / dt, n_wheel / dt))
    return {"frames_per_s": statistics.median(r[0] for r in rates),
            "wheel_speeds_per_s": statistics.median(r[1] for r in rates), "frames": sent}


def parsers(repeats: int, n: int = 20_000) -> list[dict[str, Any]]:
    """Lines (or samples, or frames) per second through each driver's ``feed`` / decoder alone:
    framing, checksum, strict field checks and message construction, no port."""
    from drivers.bumper import BumperConfig, BumperDriver, encode_bumper
    from drivers.gnss import GnssConfig, GnssDriver
    from drivers.vectornav import VectorNavConfig, VectorNavDriver, encode_vnymr
    from drivers.witmotion import WitMotionConfig, WitMotionDriver, encode_wit_sample
    from hil_mocks.serial_emulators import GnssEmulator

    gnss_emu = GnssEmulator(None)  # type: ignore[arg-type]  # only its line builder is used: no pty
    gnss_lines = b"".join(gnss_emu._make_line(k / 30.0, False, 0) for k in range(n))
    cases = [
        ("VectorNavDriver.feed, $VNYMR", "lines",
         lambda: VectorNavDriver(VectorNavConfig(port="/dev/null"), maxsize=n + 8),
         b"".join(encode_vnymr((k * 0.001, 0.0, 0.0), (0.2, 0.0, 0.45), (0.1, 0.0, -9.8), (0.0, 0.0, 0.01))
                  for k in range(n)), n),
        ("BumperDriver.feed, $BMP", "lines",
         lambda: BumperDriver(BumperConfig(port="/dev/null"), maxsize=n + 8),
         b"".join(encode_bumper(k, (k // 10) & 1, 1000 + 50 * k) for k in range(n)), n),
        ("GnssDriver.feed, RMC/VTG/GGA (pynmeagps dominates)", "lines",
         lambda: GnssDriver(GnssConfig(port="/dev/null"), maxsize=n + 8), gnss_lines, n),
        ("WitMotionDriver.feed, samples of 3 frames", "samples",
         lambda: WitMotionDriver(WitMotionConfig(port="/dev/null"), maxsize=n + 8),
         b"".join(encode_wit_sample((0.0, 0.0, 9.8), (0.0, 0.0, 0.01), (0.0, 0.0, 1.0)) for _ in range(n)), n),
    ]
    out = []
    for name, unit, make, data, count in cases:
        rates = []
        for _ in range(repeats):
            drv = make()
            t0 = time.perf_counter()
            for i in range(0, len(data), 4096):  # chunks as a port read delivers them
                drv.feed(data[i:i + 4096], 1.0)
            rates.append(count / (time.perf_counter() - t0))
            assert drv.stats.messages > 0, name
        out.append({"path": name, "unit": unit, "per_s_median": statistics.median(rates),
                    "per_s_min": min(rates), "per_s_max": max(rates)})
    dec = decoder_only(repeats, n)
    out.append({"path": "EncoderFrameDecoder.decode (CAN)", "unit": "frames", "per_s_median": dec["frames_per_s"],
                "per_s_min": dec["frames_per_s"], "per_s_max": dec["frames_per_s"]})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--factor", type=float, default=10.0, help="multiple of the real device rates")
    ap.add_argument("--can-only", action="store_true", help="only the CAN-alone setup (no serial drivers)")
    ap.add_argument("--parsers", action="store_true", help="only the parsers' feed() rates, no ports (seconds)")
    a = ap.parse_args(argv)
    single_thread()
    if a.parsers:
        rates = parsers(max(a.repeats, 1))
        print(f"parsers alone, median of {a.repeats} (min to max), 1 torch thread:\n")
        print(markdown_table(["path", "per s, median (min to max)"],
                             [[r["path"], f"{r['per_s_median']:,.0f} {r['unit']} ({r['per_s_min']:,.0f} to "
                                          f"{r['per_s_max']:,.0f})"] for r in rates]))
        print(f"\nwrote {write_json('drivers_parsers', {'repeats': a.repeats, 'parsers': rates})}")
        return 0

    # interleave the two setups so that both see the same background load on this shared machine
    runs, alone = [], []
    for _ in range(a.repeats):
        if not a.can_only:
            runs.append(run_once(a.seconds, a.factor, serial=True))
        alone.append(run_once(a.seconds, a.factor, serial=False))
    keys = ["written_per_s", "delivered_per_s", "latency_median_ms", "latency_p99_ms", "latency_max_ms"]
    rows: list[list[Any]] = []
    summary: list[dict[str, Any]] = []
    for setup, rs in (("all at once", runs), ("CAN alone", alone)):
        for i, first in enumerate(rs[0] if rs else []):
            med = {k: statistics.median(r[i][k] for r in rs) for k in keys}
            lost = sum(r[i]["written"] - r[i]["delivered"] for r in rs)
            unmatched = sum(r[i]["delivered"] - r[i]["matched"] for r in rs)
            errors = sum(r[i]["errors"] for r in rs)
            drops = sum(r[i]["drops"] for r in rs)
            summary.append({"setup": setup, "driver": first["driver"], "target_hz": first["target_hz"], **med,
                            "lost_total": lost, "unmatched_total": unmatched, "errors_total": errors,
                            "drops_total": drops})
            rows.append([setup, first["driver"], first["target_hz"], med["written_per_s"], med["delivered_per_s"],
                         med["latency_median_ms"], med["latency_p99_ms"], med["latency_max_ms"], lost, errors])
    rav4 = rav4_unpaced(a.repeats)
    flood = can_flood(a.repeats)
    dec = decoder_only(a.repeats)
    headers = ["setup", "driver", "target Hz", "written/s", "delivered/s", "latency median ms", "latency p99 ms",
               "latency max ms", "lost (all runs)", "errors (all runs)"]
    print(f"{a.factor:g}x real rates, {a.seconds:g} s x {a.repeats} runs per setup (medians), "
          f"1 torch thread:\n")
    print(markdown_table(headers, rows))
    print(f"\nRAV4 log replayed unpaced through the signal mapping: {rav4['frames_per_s']:.0f} frames/s "
          f"({rav4['wheel_speeds_per_s']:.0f} WheelSpeeds/s), median of {a.repeats}.")
    print(f"Encoder ECU frames sent back to back (capacity, sender and driver sharing the GIL): "
          f"{flood['frames_per_s']:.0f} frames/s decoded, median of {a.repeats}.")
    print(f"EncoderFrameDecoder.decode alone: {dec['us_per_frame']:.1f} us/frame "
          f"({dec['frames_per_s']:.0f} frames/s), median of {a.repeats}.")
    path = write_json("drivers", {"factor": a.factor, "seconds": a.seconds, "repeats": a.repeats,
                                  "serial_included": not a.can_only, "drivers": summary,
                                  "runs_all_at_once": runs, "runs_can_alone": alone,
                                  "rav4_unpaced": rav4, "can_flood": flood,
                                  "decoder_only": dec})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
