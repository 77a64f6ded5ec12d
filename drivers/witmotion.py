"""WitMotion IMUs (WT901, JY901, HWT905 ...) over serial: the binary ``0x55`` frames.

Every frame is 11 bytes: ``0x55``, a type byte, four little-endian ``int16`` values, and a
checksum that is the low byte of the sum of the first ten bytes. The types used here:

====== ============== ==========================================================================
type   content        scaling (standard ranges)
====== ============== ==========================================================================
0x51   acceleration   ``v / 32768 * 16 g`` for x, y, z; 4th value temperature ``/ 100`` deg C
0x52   angular rate   ``v / 32768 * 2000 deg/s`` for x, y, z (converted to rad/s)
0x53   angle          ``v / 32768 * 180 deg`` roll, pitch, yaw
0x54   magnetic field raw counts (a device-specific unit: accepted, not delivered as gauss)
====== ============== ==========================================================================

The device sends 0x51, 0x52, 0x53 (and optionally 0x54) back to back per sample. They are grouped
into one :class:`~drivers.messages.ImuSample`: an acceleration frame starts a sample (dropping an
unfinished one), the other types attach to it, and the sample is emitted when the frame of type
``complete_on`` (default 0x53, the angle) arrives with both acceleration and angular rate present.
A sample missing either (a frame lost to a bad checksum) is dropped, never completed with data
from another sample.

Framing: :class:`WitFrameScanner` looks for ``0x55``; bytes skipped to find it count as one
resync per run. A candidate with a known type but a wrong checksum counts as a checksum error and
the scan resumes one byte later (the real frame start may be inside it). Unknown types count as
resyncs. The scanner never holds more than 10 bytes.

Axes: ``ImuSample`` carries the **sensor's own axes** (as printed on the module; at rest and
level the WitMotion reports z = +1 g, i.e. z up). The mounting rotation into ``base`` belongs to
calibration. The int16 encoding cannot exceed the configured full-scale range and cannot be
non-finite, but it can carry what no sensor reads: a pitch beyond +-90 deg, a temperature of
300 deg C, an acceleration beyond the limits when the full scale is set wider. Samples outside
``config.limits`` (:class:`~drivers.imu_limits.ImuLimits`, the same limits as the VN-100's) are
dropped and counted as ``out_of_range``.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Unpack

from drivers.base import DriverOptions
from drivers.imu_limits import G, ImuLimits
from drivers.messages import ImuSample
from drivers.serial_port import SerialConfig, SerialDriver

__all__ = [
    "ACCEL",
    "ANGLE",
    "GYRO",
    "MAG",
    "WitFrameScanner",
    "WitMotionConfig",
    "WitMotionDriver",
    "encode_wit_frame",
    "encode_wit_sample",
]

HEADER = 0x55
ACCEL, GYRO, ANGLE, MAG = 0x51, 0x52, 0x53, 0x54
KNOWN_TYPES = frozenset(range(0x50, 0x5B))  # time, accel, gyro, angle, mag, port, baro, gps, ...
FRAME_LEN = 11
_INT16 = struct.Struct("<hhhh")


def encode_wit_frame(kind: int, values: Sequence[int]) -> bytes:
    """One frame from four raw int16 values."""
    body = bytes((HEADER, kind)) + _INT16.pack(*values)
    return body + bytes((sum(body) & 0xFF,))


def _raw(x: float, full_scale: float) -> int:
    return max(-32768, min(32767, round(x / full_scale * 32768)))


def encode_wit_sample(
    accel_mps2: Sequence[float],
    gyro_rps: Sequence[float],
    rpy_deg: Sequence[float],
    temp_c: float = 25.0,
    accel_range_g: float = 16.0,
    gyro_range_dps: float = 2000.0,
) -> bytes:
    """The 0x51, 0x52, 0x53 frames of one sample, as the device sends them."""
    t = round(temp_c * 100)
    a = [_raw(v / G, accel_range_g) for v in accel_mps2]
    w = [_raw(math.degrees(v), gyro_range_dps) for v in gyro_rps]
    r = [_raw(v, 180.0) for v in rpy_deg]
    return encode_wit_frame(ACCEL, (*a, t)) + encode_wit_frame(GYRO, (*w, t)) + encode_wit_frame(ANGLE, (*r, t))


class WitFrameScanner:
    """Split a byte stream into checked 11-byte frames (see the module docstring for counting)."""

    def __init__(self) -> None:
        self.resyncs = 0
        self.checksum_errors = 0
        self._buf = b""

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        self._buf = b""

    def feed(self, data: bytes) -> list[tuple[int, tuple[int, int, int, int]]]:
        buf = self._buf + data
        out = []
        i, n = 0, len(buf)
        while True:
            j = buf.find(HEADER, i)
            if j < 0:
                if i < n:
                    self.resyncs += 1
                i = n
                break
            if j > i:
                self.resyncs += 1
            if n - j < FRAME_LEN:
                i = j
                break
            kind = buf[j + 1]
            if kind not in KNOWN_TYPES:
                self.resyncs += 1
                i = j + 1
                continue
            if sum(buf[j : j + 10]) & 0xFF != buf[j + 10]:
                self.checksum_errors += 1
                i = j + 1
                continue
            out.append((kind, _INT16.unpack_from(buf, j + 2)))
            i = j + FRAME_LEN
        self._buf = buf[i:]
        return out


@dataclass(frozen=True)
class WitMotionConfig(SerialConfig):
    """Serial settings (WitMotion default 9600 baud; 115200 for 100-200 Hz) and scaling.

    ``accel_range_g`` / ``gyro_range_dps``: the full-scale ranges the device is set to.
    ``complete_on``: the frame type that ends a sample (0x53 angle, or 0x54 when mag is enabled).
    """

    baudrate: int = field(default=9600, metadata={"range": (300, 4_000_000), "unit": "baud"})
    stale_timeout_s: float = field(default=0.3, metadata={"range": (0.005, 60.0), "unit": "s"})
    accel_range_g: float = field(default=16.0, metadata={"range": (1.0, 64.0), "unit": "g"})
    gyro_range_dps: float = field(default=2000.0, metadata={"range": (100.0, 10_000.0), "unit": "deg/s"})
    complete_on: int = field(default=ANGLE, metadata={"choices": (GYRO, ANGLE, MAG), "range": (GYRO, MAG)})
    limits: ImuLimits = ImuLimits()

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.limits, ImuLimits):
            raise ValueError(f"limits must be an ImuLimits, got {type(self.limits).__name__}")


class WitMotionDriver(SerialDriver):
    """Reads WitMotion 0x55 frames and emits one :class:`ImuSample` per sample (sensor axes)."""

    config: WitMotionConfig
    config_class = WitMotionConfig
    default_name = "imu"

    def __init__(self, config: WitMotionConfig, **options: Unpack[DriverOptions]) -> None:
        super().__init__(config, **options)
        self.scanner = WitFrameScanner()
        self._seen = (0, 0)
        self._pending: dict[int, tuple[int, int, int, int]] = {}

    def _reset_stream(self) -> None:
        self.scanner.reset()
        self._pending = {}

    def feed(self, data: bytes, t_host: float | None = None) -> None:
        now = self.clock() if t_host is None else t_host
        sc = self.scanner
        frames = sc.feed(data)
        resyncs, checksums = sc.resyncs - self._seen[0], sc.checksum_errors - self._seen[1]
        self._seen = (sc.resyncs, sc.checksum_errors)
        if resyncs:
            self.stats.incr("resyncs", resyncs)
        if checksums:
            self.stats.incr("checksum_errors", checksums)
        for kind, values in frames:
            self.watchdog.feed(now)
            if kind == ACCEL:
                self._pending = {ACCEL: values}
            elif kind in (GYRO, ANGLE, MAG) and ACCEL in self._pending:
                self._pending[kind] = values
            else:
                continue  # other types, or a frame of a sample whose acceleration was lost
            if kind == self.config.complete_on:
                sample = self._sample(now)
                self._pending = {}
                if sample is None:
                    continue
                if self.config.limits.violation(sample) is not None:
                    self.stats.incr("out_of_range")
                    continue
                self._publish(sample)

    def _sample(self, t_host: float) -> ImuSample | None:
        p, cfg = self._pending, self.config
        if GYRO not in p:
            return None
        a, w = p[ACCEL], p[GYRO]
        ax, ay, az = (v / 32768 * cfg.accel_range_g * G for v in a[:3])
        wx, wy, wz = (math.radians(v / 32768 * cfg.gyro_range_dps) for v in w[:3])
        ypr = None
        if ANGLE in p:
            roll, pitch, yaw = (v / 32768 * 180.0 for v in p[ANGLE][:3])
            ypr = (yaw, pitch, roll)
        return ImuSample(t_host=t_host, accel=(ax, ay, az), gyro=(wx, wy, wz), ypr=ypr, temp_c=a[3] / 100.0,
                         source=self.name)
