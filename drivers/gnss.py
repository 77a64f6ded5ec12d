"""GNSS receiver over serial: NMEA 0183 RMC, VTG and GGA through ``pynmeagps``, one fix per epoch.

Each line's framing and XOR checksum are checked first (so bad checksums and garbage are counted
apart from field errors); the sentence is then parsed with ``pynmeagps.NMEAReader.parse``. Any
talker (GP, GN, GL, GA, ...) is accepted; other sentence types (GSV, GSA, ...) are ignored.

Epochs. A receiver sends several sentences per solution, e.g. ``RMC, VTG, GGA`` (the usual u-blox
order). Sentences are grouped by their UTC time field (RMC, GGA); a VTG, which has no time, joins
the epoch currently open (or opens one that takes the time of the next timed sentence). A
:class:`~drivers.messages.GnssFix` is emitted as soon as every sentence type in
``epoch_sentences`` (default RMC and GGA) has arrived for the epoch; an incomplete epoch is
emitted when the next epoch's first timed sentence arrives, or ``epoch_timeout_s`` after its
first sentence, whichever comes first. Fields come from:

- position: GGA (with altitude) when it has one, else RMC;
- speed over ground: VTG knots, else VTG km/h, else RMC knots, converted to m/s;
- course over ground (true): VTG, else RMC;
- fix quality, satellites, HDOP: GGA (without GGA, quality 1 if RMC status is ``A``, else 0);
- ``valid``: a position is present, GGA quality > 0 and RMC status ``A`` (for those present), and
  the VTG/RMC mode indicator is not ``N`` (not valid);
- ``t_host``: the arrival time of the epoch's first sentence; ``t_device``: the POSIX time of the
  solution when a date is known (RMC date, remembered across epochs), else ``None``.

Strict fields: a sentence with a byte outside printable ASCII (``non_ascii``), a hemisphere letter
other than N/S, E/W (``bad_hemisphere``), an impossible time (``bad_time``: 25:61:99) or date
(``bad_date``: 32 February) is dropped and counted by reason. Implausible values (|lat| > 90,
|lon| > 180, a coordinate's minutes >= 60, a speed below 0 or above 600 m/s, and every field of
:data:`FIELD_RANGES`: course, altitude, HDOP, satellites, quality ...; NaN and infinity included)
drop the sentence and count ``out_of_range``.
"""
from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass, field
from typing import Any, Unpack

from pynmeagps import NMEAMessage, NMEAReader

from drivers.base import DriverOptions
from drivers.messages import GnssFix
from drivers.serial_port import SerialConfig, SerialLineDriver

__all__ = ["EpochAssembler", "GnssConfig", "GnssDriver", "KNOT_MPS"]

KNOT_MPS = 1852.0 / 3600.0
_SUPPORTED = ("RMC", "VTG", "GGA")
# Attributes pynmeagps must have produced: on a truncated sentence it silently leaves them out.
_REQUIRED_ATTRS = {
    "RMC": ("time", "status", "lat", "lon", "spd", "cog", "date"),
    "GGA": ("time", "lat", "lon", "quality", "numSV", "HDOP", "alt"),
    "VTG": ("cogt", "sogn", "sogk"),
}
MAX_SPEED_MPS = 600.0


class _BadSentence(ValueError):
    def __init__(self, counter: str, why: str) -> None:
        super().__init__(why)
        self.counter = counter


def _num(value: Any) -> float | None:
    """pynmeagps gives ``''`` for an empty field."""
    if value == "" or value is None:
        return None
    return float(value)


# Raw field positions (after the address field) that pynmeagps reads leniently: it turns an
# impossible time or date into '' and reads any hemisphere letter but S/W as N/E.
_RAW_FIELDS = {
    "RMC": {"time": 1, "lat": 3, "NS": 4, "lon": 5, "EW": 6, "date": 9, "mvEW": 11},
    "GGA": {"time": 1, "lat": 2, "NS": 3, "lon": 4, "EW": 5},
    "VTG": {},
}
_TIME = re.compile(rb"(\d{2})(\d{2})(\d{2})(?:\.\d{1,6})?")
_DATE = re.compile(rb"(\d{2})(\d{2})(\d{2})")
_LAT = re.compile(rb"(\d{2})(\d{2}(?:\.\d+)?)")
_LON = re.compile(rb"(\d{3})(\d{2}(?:\.\d+)?)")
_HEMISPHERES = {"NS": (b"N", b"S"), "EW": (b"E", b"W"), "mvEW": (b"E", b"W")}

#: Physical range of every numeric field the driver uses (inclusive); a value outside it, or not
#: finite, drops the sentence as ``out_of_range``. Altitude: the u-blox airborne ceiling of 50 km;
#: geoid separation: the geoid lies within -107..+86 m of the ellipsoid; HDOP: NMEA prints at most
#: 99.99; GGA quality 0..8 (NMEA 4.1), satellites 0..99 (two digits).
FIELD_RANGES: dict[str, tuple[float, float]] = {
    "cog": (0.0, 360.0), "cogt": (0.0, 360.0), "cogm": (0.0, 360.0), "mv": (0.0, 180.0),
    "alt": (-1000.0, 50_000.0), "sep": (-200.0, 200.0), "HDOP": (0.0, 99.99),
    "quality": (0, 8), "numSV": (0, 99), "diffAge": (0.0, 9999.0),
}


def _check_raw(kind: str, payload: bytes) -> None:
    """Raise ``_BadSentence`` for a time, date, hemisphere or position field pynmeagps would misread."""
    fields = payload.split(b",")
    positions = _RAW_FIELDS[kind]
    if len(fields) <= max((i for name, i in positions.items() if name != "mvEW"), default=0):
        return  # truncated: _check_sentence counts it as a parse error
    raw = {name: fields[i] if i < len(fields) else b"" for name, i in positions.items()}
    t = raw.get("time", b"")
    if t:
        m = _TIME.fullmatch(t)
        if m is None or int(m[1]) > 23 or int(m[2]) > 59 or int(m[3]) > 59:
            raise _BadSentence("bad_time", f"{kind} time {t[:12]!r} is not a valid hhmmss[.ss]")
    d = raw.get("date", b"")
    if d:
        m = _DATE.fullmatch(d)
        try:
            if m is None:
                raise ValueError
            dt.date(2000 + int(m[3]), int(m[2]), int(m[1]))
        except ValueError:
            raise _BadSentence("bad_date", f"{kind} date {d[:8]!r} is not a valid ddmmyy") from None
    for value, hemi, pattern, top in (("lat", "NS", _LAT, 90), ("lon", "EW", _LON, 180)):
        if value not in raw:
            continue
        v, h = raw[value], raw[hemi]
        if (h not in _HEMISPHERES[hemi]) if v else h:
            raise _BadSentence("bad_hemisphere", f"{kind} {hemi} {h[:4]!r} for {value} {v[:12]!r}")
        if v:
            m = pattern.fullmatch(v)
            if m is None:
                raise _BadSentence("parse_errors", f"{kind} {value} {v[:12]!r} is not d(d)dmm.mmm")
            if float(m[2]) >= 60.0 or int(m[1]) + float(m[2]) / 60.0 > top:
                raise _BadSentence("out_of_range", f"{kind} {value} {v[:12]!r}: minutes >= 60 or beyond {top} deg")
    mv_ew = raw.get("mvEW", b"")
    if mv_ew and mv_ew not in _HEMISPHERES["mvEW"]:
        raise _BadSentence("bad_hemisphere", f"{kind} magnetic variation direction {mv_ew[:4]!r}")


def _check_sentence(msg: NMEAMessage) -> None:
    """Raise ``_BadSentence`` if ``msg`` is truncated or physically implausible."""
    kind = msg.msgID
    missing = [a for a in _REQUIRED_ATTRS[kind] if not hasattr(msg, a)]
    if missing:
        raise _BadSentence("parse_errors", f"{kind} lacks {', '.join(missing)}")
    lat = _num(getattr(msg, "lat", ""))
    lon = _num(getattr(msg, "lon", ""))
    if lat is not None and not abs(lat) <= 90.0 or lon is not None and not abs(lon) <= 180.0:
        raise _BadSentence("out_of_range", f"{kind} position {lat}, {lon} outside the globe")
    for attr, scale in (("spd", KNOT_MPS), ("sogn", KNOT_MPS), ("sogk", 1 / 3.6)):
        v = _num(getattr(msg, attr, ""))
        if v is not None and not 0.0 <= v * scale <= MAX_SPEED_MPS:
            raise _BadSentence("out_of_range", f"{kind} speed {v} ({attr}) implausible")
    for attr, (lo, hi) in FIELD_RANGES.items():
        v = _num(getattr(msg, attr, ""))
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            raise _BadSentence("out_of_range", f"{kind} {attr} {v} outside [{lo}, {hi}]")


class EpochAssembler:
    """Groups RMC / VTG / GGA sentences into epochs and builds one :class:`GnssFix` per epoch.

    ``add(msg, t_host)`` returns the fixes completed by ``msg`` (zero, one, or two when an
    incomplete epoch is flushed and the new one completes at once). See the module docstring.
    """

    def __init__(self, epoch_sentences: tuple[str, ...] = ("RMC", "GGA"), source: str = "gnss") -> None:
        unknown = set(epoch_sentences) - set(_SUPPORTED)
        if not epoch_sentences or unknown:
            raise ValueError(f"epoch_sentences must be a non-empty subset of {_SUPPORTED}, got {epoch_sentences!r}")
        self.epoch_sentences = frozenset(epoch_sentences)
        self.source = source
        self._date: dt.date | None = None
        self.reset()

    def reset(self) -> None:
        self._parts: dict[str, NMEAMessage] = {}
        self._time: dt.time | None = None
        self._t_host: float | None = None

    def flush_older_than(self, now: float, timeout_s: float) -> list[GnssFix]:
        """Emit the open epoch if its first sentence came more than ``timeout_s`` before ``now``."""
        if self._parts and self._t_host is not None and now - self._t_host > timeout_s:
            return [self._flush()]
        return []

    def add(self, msg: NMEAMessage, t_host: float) -> list[GnssFix]:
        out: list[GnssFix] = []
        kind = msg.msgID
        t = getattr(msg, "time", "")
        t = t if isinstance(t, dt.time) else None
        if kind == "RMC" and isinstance(getattr(msg, "date", ""), dt.date):
            self._date = msg.date
        if self._parts and (kind in self._parts or (t is not None and self._time is not None and t != self._time)):
            out.append(self._flush())  # a new epoch begins: emit what the old one had
        if not self._parts:
            self._t_host = t_host
        self._parts[kind] = msg
        if t is not None:
            self._time = t
        if self.epoch_sentences.issubset(self._parts):
            out.append(self._flush())
        return out

    def _flush(self) -> GnssFix:
        parts, t_sol, t_host = self._parts, self._time, self._t_host
        self.reset()
        rmc, vtg, gga = parts.get("RMC"), parts.get("VTG"), parts.get("GGA")
        lat = lon = alt = None
        if gga is not None and _num(gga.lat) is not None and _num(gga.lon) is not None:
            lat, lon, alt = float(gga.lat), float(gga.lon), _num(gga.alt)
        elif rmc is not None and _num(rmc.lat) is not None and _num(rmc.lon) is not None:
            lat, lon = float(rmc.lat), float(rmc.lon)
        speed = None
        if vtg is not None:
            knots, kmh = _num(vtg.sogn), _num(vtg.sogk)
            speed = knots * KNOT_MPS if knots is not None else (kmh / 3.6 if kmh is not None else None)
        if speed is None and rmc is not None and _num(rmc.spd) is not None:
            speed = float(rmc.spd) * KNOT_MPS
        course = _num(vtg.cogt) if vtg is not None else None
        if course is None and rmc is not None:
            course = _num(rmc.cog)
        if gga is not None:
            quality = int(gga.quality) if gga.quality != "" else 0
            sats = int(gga.numSV) if gga.numSV != "" else None
            hdop = _num(gga.HDOP)
        else:
            quality = 1 if rmc is not None and rmc.status == "A" else 0
            sats = hdop = None
        modes = [getattr(m, "posMode", "") for m in (rmc, vtg) if m is not None]
        valid = (
            lat is not None
            and (gga is None or quality > 0)
            and (rmc is None or rmc.status == "A")
            and "N" not in modes
        )
        t_device = None
        if t_sol is not None and self._date is not None:
            t_device = dt.datetime.combine(self._date, t_sol, tzinfo=dt.UTC).timestamp()
        return GnssFix(
            t_host=t_host if t_host is not None else 0.0,
            lat=lat,
            lon=lon,
            t_device=t_device,
            alt=alt,
            speed_mps=speed,
            course_deg=course,
            fix_quality=quality,
            num_sats=sats,
            hdop=hdop,
            valid=bool(valid),
            source=self.source,
        )


@dataclass(frozen=True)
class GnssConfig(SerialConfig):
    """Serial settings for an NMEA receiver (9600 baud, 1-10 Hz epochs by default).

    ``epoch_sentences``: the sentence types that complete an epoch (see :class:`EpochAssembler`);
    ``epoch_timeout_s``: how long an incomplete epoch waits for the rest before it is emitted.
    """

    baudrate: int = field(default=9600, metadata={"range": (300, 4_000_000), "unit": "baud"})
    stale_timeout_s: float = field(default=2.0, metadata={"range": (0.005, 60.0), "unit": "s"})
    # NMEA 0183 caps a sentence at 82 characters
    max_line_bytes: int = field(default=128, metadata={"range": (8, 65536), "unit": "bytes"})
    epoch_sentences: tuple[str, ...] = field(default=("RMC", "GGA"), metadata={
        "choices": _SUPPORTED, "doc": "sentence types that complete an epoch"})
    epoch_timeout_s: float = field(default=0.2, metadata={"range": (0.001, 10.0), "unit": "s"})

    def __post_init__(self) -> None:
        super().__post_init__()
        if (
            not isinstance(self.epoch_sentences, tuple)
            or not self.epoch_sentences
            or not set(self.epoch_sentences) <= set(_SUPPORTED)
        ):
            raise ValueError(
                f"epoch_sentences must be a non-empty tuple drawn from {_SUPPORTED}, got {self.epoch_sentences!r}"
            )


class GnssDriver(SerialLineDriver):
    """Reads NMEA RMC / VTG / GGA and emits one :class:`GnssFix` per epoch (see module docstring).

    Rejects by reason, each its own counter: ``non_ascii`` (a byte outside printable ASCII, which
    the XOR checksum can miss: a NUL changes nothing), ``bad_hemisphere`` (a letter other than
    N/S or E/W, or one without its coordinate), ``bad_time`` (not a real hhmmss), ``bad_date`` (not
    a real ddmmyy), ``out_of_range`` (a coordinate's minutes >= 60, or any field outside
    :data:`FIELD_RANGES` or not finite).
    """

    counters = ("bad_hemisphere", "bad_time", "bad_date")

    config: GnssConfig
    config_class = GnssConfig
    default_name = "gnss"
    default_maxsize = 256

    def __init__(self, config: GnssConfig, **options: Unpack[DriverOptions]) -> None:
        super().__init__(config, **options)
        self.epochs = EpochAssembler(config.epoch_sentences, source=self.name)

    def _on_reconnect(self) -> None:
        self.epochs.reset()

    def _poll(self, now: float) -> list[GnssFix]:
        return self.epochs.flush_older_than(now, self.config.epoch_timeout_s)

    def _handle_line(self, line: bytes, t_host: float) -> list[GnssFix] | None:
        payload = self._checked_payload(line)
        if payload is None:
            return None
        sentence = line[line.rfind(b"$") :]
        kind = sentence[3:6]
        if kind not in (b"RMC", b"VTG", b"GGA"):
            return None  # a valid sentence we do not use (GSV, GSA, proprietary ...): no counter
        try:
            _check_raw(kind.decode(), payload)
        except _BadSentence as bad:
            self.stats.incr(bad.counter)
            return None
        try:
            msg = NMEAReader.parse(sentence)
        except Exception:  # pynmeagps raises NMEAParseError, NMEATypeError, ValueError ... on bad fields
            self.stats.incr("parse_errors")
            return None
        if msg is None or msg.msgID not in _SUPPORTED:
            self.stats.incr("parse_errors")
            return None
        try:
            _check_sentence(msg)
        except _BadSentence as bad:
            self.stats.incr(bad.counter)
            return None
        return self.epochs.add(msg, t_host)
