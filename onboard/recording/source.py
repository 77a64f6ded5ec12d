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
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from drivers.messages import (
    BumperState, CameraFrame, DeviceStatus, GnssFix, ImuSample, LinkState, VelocityCommand, WheelSpeeds, WheelTicks,
)
from onboard.core.frames import FrameTruth
from onboard.recording.jpeg import decode_jpeg

__all__ = ["RecordingError", "RecordingInfo", "check_recording", "read_inputs", "read_metadata", "iter_messages"]

MAGIC = b"\x89MCAP0\r\n"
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
    end_byte: int = 0  # where reading stopped
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name

    @property
    def span_s(self) -> float:
        return 0.0 if self.t_first is None else (self.t_last - self.t_first) / 1e9

    def describe(self) -> str:
        return f"{self.messages} messages ({self.inputs} inputs) covering {self.span_s:.2f} s"


def _records(path: Path, info: RecordingInfo | None = None) -> Iterator[Any]:
    """The file's records in order; stops quietly where a truncated file ends (``info.complete``
    set to False), raises :class:`RecordingError` on a CRC failure or a record that does not parse."""
    f = path.open("rb")
    try:
        reader = StreamReader(f, validate_crcs=True)
        for record in reader.records:
            yield record
            if isinstance(record, Footer):
                return
        if info is not None:  # the stream ended cleanly but without a footer
            info.complete = False
    except EndOfFile:
        if info is not None:
            info.complete, info.end_byte = False, f.tell()
    except CRCValidationError as exc:
        raise RecordingError(f"{path}: corrupt recording, a chunk fails its CRC near byte {f.tell()} ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - McapError, struct.error and the like from a garbled record
        raise RecordingError(f"{path}: corrupt recording near byte {f.tell()}: {type(exc).__name__}: {exc}") from None
    finally:
        f.close()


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


def check_recording(path: str | Path) -> RecordingInfo:
    """Read ``path`` through once (CRCs checked) and say what it holds; see the module docstring."""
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
    if not info.end_byte:
        info.end_byte = path.stat().st_size
    if info.metadata.get("program") == "inbc-onboard" and info.metadata.get("format") == "2":
        info.format = "2"
    elif library == "inbc-onboard":
        info.format = "1"
    else:
        raise RecordingError(f"{path}: not a recording of inbc-onboard (written by {library or 'an unnamed program'!r}, "
                             "no inbc metadata); export it to this program's topics or replay a rosbag2 with --topics")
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
    return FrameTruth(t_host=d["t_host"], frame_id=d["frame_id"], traversable=(mask.astype(np.int16) - 1).astype(np.int8),
                      environment=d["environment"], source=d["source"])


class _Protobuf:
    """Decoders of the protobuf schemas in a file (mcap-protobuf-support), one per schema."""

    def __init__(self) -> None:
        from mcap_protobuf.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._decoders: dict[int, Any] = {}

    def __call__(self, schema: Schema, data: bytes) -> Any:
        dec = self._decoders.get(schema.id)
        if dec is None:
            dec = self._decoders[schema.id] = self._factory.decoder_for("protobuf", schema)
        return dec(data)


def read_inputs(path: str | Path, fmt: str | None = None) -> Iterator[Any]:
    """The pipeline inputs of a recording, in the order they were consumed."""
    fmt = fmt or check_recording(path).format
    protobuf = _Protobuf()
    frame_info: dict[str, Any] | None = None
    for topic, schema, msg in iter_messages(path):
        if topic not in INPUT_TOPICS:
            continue
        if fmt == "1":
            d = json.loads(msg.data)
            if topic == "/camera":
                yield CameraFrame(t_host=d["t_host"], image=decode_jpeg(base64.b64decode(d["data"])),
                                  frame_id=d["frame_index"], t_device=d.get("t_device"), source=d["frame_id"])
            elif topic == "/truth":
                yield _truth(d)
            elif topic == "/gnss":
                yield _plain(GnssFix, d)
            else:
                yield _plain(_PLAIN[topic], d)
            continue
        if topic == "/camera/frame":
            frame_info = json.loads(msg.data)
        elif topic == "/camera":
            if frame_info is None:
                raise RecordingError(f"{path}: a /camera image without its /camera/frame stamps")
            image = protobuf(schema, msg.data)
            yield CameraFrame(t_host=frame_info["t_host"], image=decode_jpeg(image.data),
                              frame_id=frame_info["frame_index"], t_device=frame_info.get("t_device"),
                              source=frame_info.get("source", "camera"))
            frame_info = None
        elif topic == "/gnss":
            fix = protobuf(schema, msg.data)
            meta = {kv.key: kv.value for kv in fix.metadata}
            yield _plain(GnssFix, json.loads(meta["fix"]))
        elif topic == "/truth":
            yield _truth(json.loads(msg.data))
        else:
            yield _plain(_PLAIN[topic], json.loads(msg.data))
