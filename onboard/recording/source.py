"""Reading recordings back: checked first, then their inputs in the order they were consumed.

A recording is read with the ``mcap`` stream reader (file order, chunk CRCs checked), so a file
cut short (a killed run, a full disk: no summary, no footer) still gives every complete record
before the cut. :func:`check_recording` reads a file through once and says what it is:

- not a file, not MCAP (no magic), a chunk failing its CRC, a record that does not parse, or an
  MCAP file of another program (no ``inbc`` metadata) -> :class:`RecordingError` (one line);
- complete or truncated (``complete=False``, with the number of messages and the time span
  recovered) -> a :class:`RecordingInfo`.

Both formats are read: format 2 (:mod:`onboard.recording.recorder`: Foxglove protobuf schemas where one
exists, wall-clock log times) and format 1 (JSON ``inbc.*`` schemas, monotonic log times, written
before format 2; its writer is kept in ``tests/legacy_recording.py``).
"""
from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Header, Message, Metadata, Schema

from drivers.messages import (
    BumperState,
    CameraFrame,
    DeviceStatus,
    GnssFix,
    ImuSample,
    LinkState,
    VelocityCommand,
    WheelSpeeds,
    WheelTicks,
)
from onboard.core.frames import FrameTruth
from onboard.recording.jpeg import decode_jpeg
from onboard.recording.mcap_salvage import MAGIC, CorruptMcap, WalkState, walk
from onboard.recording.message_checks import BadMessage, checked_json, finite_time

__all__ = ["RecordingError", "RecordingInfo", "check_recording", "read_inputs", "read_metadata", "iter_messages"]

_PLAIN = {"/imu": ImuSample, "/wheels": WheelSpeeds, "/wheel_ticks": WheelTicks, "/bumper": BumperState,
          "/status": DeviceStatus, "/cmd_vel": VelocityCommand}
INPUT_TOPICS = frozenset({*_PLAIN, "/gnss", "/camera", "/camera/frame", "/truth"})


class RecordingError(ValueError):
    """A file that is not a recording this program can replay (the message names it and why)."""


@dataclass
class RecordingInfo:
    path: Path
    format: str  # "1" or "2"
    metadata: dict[str, str]
    messages: int = 0
    inputs: int = 0
    t_first: float | None = None  # log times of the first and last message (s)
    t_last: float | None = None
    complete: bool = True  # False: the file ends early (no footer); what came before is read
    end_byte: int = 0  # the end of the last whole record read
    stop: str = ""  # why reading stopped early (where the file was cut)
    messages_done: bool = False  # the file was cut in its summary: every message is in
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name

    @property
    def span_s(self) -> float:
        if self.t_first is None or self.t_last is None:  # set together
            return 0.0
        return (self.t_last - self.t_first) / 1e9

    def describe(self) -> str:
        return f"{self.messages} messages ({self.inputs} inputs) covering {self.span_s:.2f} s"

    def truncation(self) -> str:
        """The one-line note of a cut file: where, why and what was recovered ("" when complete)."""
        if self.complete:
            return ""
        every = " (every message: the cut is in the summary)" if self.messages_done else ""
        return (f"{self.path}: truncated (no footer) at byte {self.end_byte} of {self.path.stat().st_size} "
                f"({self.stop}): recovered {self.describe()}{every}")


def _records(path: Path, info: RecordingInfo | None = None) -> Iterator[Any]:
    """The file's records in order (:func:`onboard.recording.mcap_salvage.walk`); stops quietly where a
    cut file ends (``info.complete`` False, ``info.stop`` why), raises :class:`RecordingError`
    on corruption."""
    state = WalkState(path.stat().st_size)
    with path.open("rb") as f:
        try:
            yield from walk(f, state)
        except CorruptMcap as exc:
            raise RecordingError(f"{path}: corrupt recording near byte {exc.byte}: {exc}") from None
    if info is not None:
        info.complete, info.end_byte, info.stop = state.complete, state.end_byte, state.stop
        info.messages_done = state.messages_done


def _open(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        raise RecordingError(f"{path}: a folder, not an MCAP recording (a rosbag2? replay it with --topics FILE.toml)")
    if not path.is_file():
        raise RecordingError(f"recording not found: {path}")
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise RecordingError(f"{path}: not an MCAP recording (the file does not start with the MCAP magic)")
    return path


def check_recording(path: str | Path, *, messages: bool = True) -> RecordingInfo:
    """Read ``path`` through (CRCs checked) and say what it holds; see the module docstring.
    ``messages``: a format-2 file is read a second time, its inputs checked against their
    schemas (:func:`read_inputs` without decoding images), so a malformed message is refused
    before anything is replayed."""
    path = _open(path)
    info = RecordingInfo(path, "", {})
    library = ""
    channels: dict[int, str] = {}
    schemas: dict[int, str] = {}
    for rec in _records(path, info):
        if isinstance(rec, Header):
            library = rec.library
        elif isinstance(rec, Metadata) and rec.name == "inbc":
            info.metadata = dict(rec.metadata)
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            channels[rec.id] = rec.topic
            info.topics[rec.topic] = schemas.get(rec.schema_id, "")
        elif isinstance(rec, Message):
            info.messages += 1
            info.inputs += channels.get(rec.channel_id) in INPUT_TOPICS and channels[rec.channel_id] != "/camera/frame"
            info.t_first = rec.log_time if info.t_first is None else min(info.t_first, rec.log_time)
            info.t_last = rec.log_time if info.t_last is None else max(info.t_last, rec.log_time)
    if info.metadata.get("program") == "inbc-onboard" and info.metadata.get("format") == "2":
        info.format = "2"
    elif library == "inbc-onboard":
        info.format = "1"
    elif not info.complete and not info.metadata:
        raise RecordingError(f"{path}: truncated at byte {info.end_byte} ({info.stop}), before its inbc metadata "
                             "record: nothing to recover")
    else:
        raise RecordingError(
            f"{path}: not a recording of inbc-onboard (written by {library or 'an unnamed program'!r}, "
            "no inbc metadata); export it to this program's topics or replay a rosbag2 with --topics"
        )
    if messages and info.format == "2":
        for _ in read_inputs(path, "2", images=False):
            pass
    return info


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``inbc`` metadata record of a recording (the configuration, the mode, the format)."""
    path = _open(path)
    for rec in _records(path):
        if isinstance(rec, Metadata) and rec.name == "inbc":
            return dict(rec.metadata)
        if isinstance(rec, Message):  # metadata comes first in both formats
            break
    return {}


def iter_messages(path: str | Path) -> Iterator[tuple[str, Schema | None, Message]]:
    """``(topic, schema, message)`` of every message in file order (stops where a file is cut)."""
    path = _open(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for rec in _records(path):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message) and rec.channel_id in channels:
            ch = channels[rec.channel_id]
            yield ch.topic, schemas.get(ch.schema_id), rec


def _plain(cls: type, d: dict[str, Any]) -> Any:
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
    if cls is DeviceStatus:
        kw["state"] = LinkState(kw["state"])
    return cls(**kw)


def _truth(d: dict[str, Any]) -> FrameTruth:
    mask = cv2.imdecode(np.frombuffer(base64.b64decode(d["png"]), np.uint8), cv2.IMREAD_UNCHANGED)
    if mask is None or mask.ndim != 2:
        raise BadMessage("png is not a one-channel PNG image")
    return FrameTruth(
        t_host=d["t_host"],
        frame_id=d["frame_id"],
        traversable=(mask.astype(np.int16) - 1).astype(np.int8),
        environment=d.get("environment", ""),
        source=d.get("source", "truth"),
    )


class _Protobuf:
    """Decoders of the protobuf schemas in a file (mcap-protobuf-support), one per schema."""

    def __init__(self) -> None:
        from mcap_protobuf.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._decoders: dict[int, Any] = {}

    def __call__(self, schema: Schema | None, data: bytes) -> Any:
        if schema is None:
            raise RecordingError("a protobuf message without its schema")
        dec = self._decoders.get(schema.id)
        if dec is None:
            dec = self._decoders[schema.id] = self._factory.decoder_for("protobuf", schema)
            if dec is None:
                raise RecordingError(f"no protobuf decoder for schema {schema.name!r}")
        return dec(data)


#: format 2: the schema each input topic's messages must have
INPUT_SCHEMAS = {"/imu": "inbc.ImuSample", "/wheels": "inbc.WheelSpeeds", "/wheel_ticks": "inbc.WheelTicks",
                 "/bumper": "inbc.BumperState", "/status": "inbc.DeviceStatus", "/cmd_vel": "inbc.VelocityCommand",
                 "/camera/frame": "inbc.CameraFrameInfo",
                 "/truth": "inbc.FrameTruth", "/camera": "foxglove.CompressedImage", "/gnss": "foxglove.LocationFix"}


def _format_1(topic: str, data: bytes) -> Any:
    d = json.loads(data)
    if topic == "/camera":
        return CameraFrame(t_host=d["t_host"], image=decode_jpeg(base64.b64decode(d["data"])),
                           frame_id=d["frame_index"], t_device=d.get("t_device"), source=d["frame_id"])
    if topic == "/truth":
        return _truth(d)
    return _plain(GnssFix if topic == "/gnss" else _PLAIN[topic], d)


class _Format2:
    """Format-2 messages to pipeline inputs, each checked (:mod:`onboard.recording.message_checks`)."""

    def __init__(self, images: bool = True) -> None:
        self.protobuf = _Protobuf()
        self.images = images  # False: camera frames checked up to the JPEG, which is not decoded
        self.frame_info: dict[str, Any] | None = None

    def __call__(self, topic: str, schema: Schema | None, data: bytes) -> Any:
        name = schema.name if schema is not None else ""
        if name != INPUT_SCHEMAS[topic]:
            raise BadMessage(f"schema {name or 'none'!r}, expected {INPUT_SCHEMAS[topic]}")
        if topic == "/camera/frame":
            self.frame_info = finite_time(checked_json(data, name))
            return None
        if topic == "/camera":
            info, self.frame_info = self.frame_info, None
            if info is None:
                raise BadMessage("a /camera image without its /camera/frame stamps")
            image = self.protobuf(schema, data)
            if not self.images:
                return None
            return CameraFrame(t_host=info["t_host"], image=decode_jpeg(image.data), frame_id=info["frame_index"],
                               t_device=info.get("t_device"), source=info.get("source", "camera"))
        if topic == "/gnss":
            meta = {kv.key: kv.value for kv in self.protobuf(schema, data).metadata}
            return _plain(GnssFix, finite_time(json.loads(meta["fix"])))
        payload = finite_time(checked_json(data, name))
        return _truth(payload) if topic == "/truth" else _plain(_PLAIN[topic], payload)


def read_inputs(path: str | Path, fmt: str | None = None, *, images: bool = True) -> Iterator[Any]:
    """The pipeline inputs of a recording, in the order they were consumed. A message that is
    not what its channel says is a :class:`RecordingError` naming the file, the topic and the
    message's index in the file. ``images=False`` (format 2): every message checked, camera
    frames not decoded nor yielded."""
    fmt = fmt or check_recording(path).format
    format2 = None if fmt == "1" else _Format2(images)
    for index, (topic, schema, msg) in enumerate(iter_messages(path)):
        if topic not in INPUT_TOPICS:
            continue
        try:
            out = _format_1(topic, msg.data) if format2 is None else format2(topic, schema, msg.data)
        except Exception as exc:
            why = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
            raise RecordingError(f"{path}: message {index} on {topic} is malformed: {why}") from None
        if out is not None:
            yield out
