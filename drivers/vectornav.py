"""VectorNav VN-100 over serial: the ASCII asynchronous outputs ``$VNYMR`` and ``$VNIMU``.

Sentences (VN-100 user manual UM001, measurement registers 27 and 54)::

    $VNYMR,yaw,pitch,roll,magX,magY,magZ,accX,accY,accZ,gyrX,gyrY,gyrZ*HH
    $VNIMU,magX,magY,magZ,accX,accY,accZ,gyrX,gyrY,gyrZ,temp,pressure*HH

Units: degrees, gauss, m/s^2, rad/s, deg C, kPa. The register-read responses ``$VNRRG,27,...``
and ``$VNRRG,54,...`` carry the same fields and are accepted too (the manual's worked examples
are register reads). Appended SerialStatus (``S....``) and SerialCount (``T...``) fields are
tolerated and ignored. The 8-bit XOR checksum is required; ``*XX`` (VectorNav's "checksum
bypass", meant for typing commands at a terminal) and the 16-bit CRC variant are refused and
counted as checksum errors.

Axes: the VN-100 body frame is x forward, y right, z down. With ``frame="base"`` (the default)
accel, gyro and mag are turned into the project's convention x forward, y left, z up, i.e.
``(x, -y, -z)``: a level sensor at rest then reads accel z = +9.81. This is an axis *convention*
change only; the IMU's mounting rotation relative to ``base`` belongs to calibration. ``ypr`` is
passed through as the device reports it (3-2-1 Euler angles of the sensor w.r.t. North-East-Down).
``frame="sensor"`` leaves all vectors as the device sent them.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from drivers.imu_limits import G, ImuLimits
from drivers.messages import ImuSample, Vec3
from drivers.serial_port import FrameError, SerialConfig, SerialLineDriver, nmea_sentence

__all__ = [
    "G",
    "ImuLimits",
    "VectorNavConfig",
    "VectorNavDriver",
    "VnReading",
    "decode_vectornav",
    "encode_vnimu",
    "encode_vnymr",
    "frd_to_flu",
]


# Strict decimal numbers as VectorNav prints them (``+006.380``, ``-0.001218``, ``2.00E-08``).
# Python's float() would also take "nan", "inf", "1_0" and surrounding blanks.
_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


@dataclass(frozen=True, slots=True)
class VnReading:
    """One decoded VN-100 sentence, in the device's own (FRD) axes."""

    kind: Literal["YMR", "IMU"]
    mag: Vec3
    accel: Vec3
    gyro: Vec3
    ypr: Vec3 | None = None
    temp_c: float | None = None
    pressure_kpa: float | None = None


def _numbers(fields: Sequence[bytes], header: str) -> list[float]:
    out = []
    for i, f in enumerate(fields):
        if not _NUMBER.fullmatch(f):
            raise FrameError(f"{header} field {i + 1} {f[:16]!r} is not a number")
        out.append(float(f))
    return out


def decode_vectornav(payload: bytes) -> VnReading:
    """Decode a checked payload (text between ``$`` and ``*``); ``FrameError`` names what is wrong."""
    fields = payload.split(b",")
    header = fields[0]
    if header == b"VNRRG" and len(fields) > 1:
        register = fields[1]
        kind = {b"27": "YMR", b"54": "IMU"}.get(register)
        if kind is None:
            raise FrameError(f"VNRRG register {register[:8]!r} is not 27 (YMR) or 54 (IMU)")
        values = fields[2:]
    elif header in (b"VNYMR", b"VNIMU"):
        kind = header[2:].decode()
        values = fields[1:]
    else:
        raise FrameError(f"unsupported VectorNav header {header[:8]!r}")
    # SerialStatus / SerialCount appended fields (manual: "S0000", "T1162704")
    while values and values[-1][:1] in (b"S", b"T"):
        values = values[:-1]
    expected = 12 if kind == "YMR" else 11
    if len(values) != expected:
        raise FrameError(f"VN{kind} needs {expected} values, got {len(values)}")
    v = _numbers(values, f"VN{kind}")
    if kind == "YMR":
        return VnReading(
            "YMR", ypr=(v[0], v[1], v[2]), mag=(v[3], v[4], v[5]), accel=(v[6], v[7], v[8]), gyro=(v[9], v[10], v[11])
        )
    return VnReading(
        "IMU", mag=(v[0], v[1], v[2]), accel=(v[3], v[4], v[5]), gyro=(v[6], v[7], v[8]), temp_c=v[9],
        pressure_kpa=v[10],
    )


def _fmt(values: Sequence[float], spec: str) -> str:
    return ",".join(format(x, spec) for x in values)


def encode_vnymr(ypr: Sequence[float], mag: Sequence[float], accel: Sequence[float], gyro: Sequence[float]) -> bytes:
    """A ``$VNYMR`` line as the VN-100 prints it (device FRD axes)."""
    body = ",".join(("VNYMR", _fmt(ypr, "+08.3f"), _fmt(mag, "+07.4f"), _fmt(accel, "+07.3f"), _fmt(gyro, "+09.6f")))
    return nmea_sentence(body)


def encode_vnimu(
    mag: Sequence[float], accel: Sequence[float], gyro: Sequence[float], temp_c: float, pressure_kpa: float
) -> bytes:
    """A ``$VNIMU`` line as the VN-100 prints it (device FRD axes)."""
    body = ",".join(
        ("VNIMU", _fmt(mag, "+08.4f"), _fmt(accel, "+07.3f"), _fmt(gyro, "+09.6f"), f"{temp_c:+05.1f}",
         f"{pressure_kpa:+08.3f}")
    )
    return nmea_sentence(body)


def frd_to_flu(v: Sequence[float]) -> Vec3:
    """VectorNav body axes (x fwd, y right, z down) -> project axes (x fwd, y left, z up)."""
    return (v[0], -v[1], -v[2])


@dataclass(frozen=True)
class VectorNavConfig(SerialConfig):
    """Serial settings plus the output axes convention and plausibility limits.

    ``stale_timeout_s`` defaults to 0.3 s: 12 samples of the VN-100's default 40 Hz async output
    (0.2 s paused labelling on a loaded host's scheduling jitter).
    """

    stale_timeout_s: float = field(default=0.3, metadata={"range": (0.005, 60.0), "unit": "s"})
    frame: Literal["base", "sensor"] = field(default="base", metadata={"choices": ("base", "sensor")})
    limits: ImuLimits = ImuLimits()

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.limits, ImuLimits):
            raise ValueError(f"limits must be an ImuLimits, got {type(self.limits).__name__}")


class VectorNavDriver(SerialLineDriver):
    """Reads VN-100 ``$VNYMR`` / ``$VNIMU`` lines and emits :class:`ImuSample` (see module docstring)."""

    config: VectorNavConfig
    config_class = VectorNavConfig
    default_name = "imu"

    def _handle_line(self, line: bytes, t_host: float) -> list[ImuSample] | None:
        payload = self._checked_payload(line)
        if payload is None:
            return None
        try:
            r = decode_vectornav(payload)
        except FrameError:
            self.stats.incr("parse_errors")
            return None
        if self.config.limits.violation(r) is not None:
            self.stats.incr("out_of_range")
            return None
        if self.config.frame == "base":
            accel, gyro, mag = frd_to_flu(r.accel), frd_to_flu(r.gyro), frd_to_flu(r.mag)
        else:
            accel, gyro, mag = r.accel, r.gyro, r.mag
        return [
            ImuSample(
                t_host=t_host,
                accel=accel,
                gyro=gyro,
                mag=mag,
                ypr=r.ypr,
                temp_c=r.temp_c,
                pressure_kpa=r.pressure_kpa,
                source=self.name,
            )
        ]
