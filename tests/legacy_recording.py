"""The MCAP writer of format 1 (JSON inputs with ``inbc.*`` schemas, monotonic log times), kept
as it was on main (commit 2ef58b5) so that tests write recordings exactly as older versions of
the program did and check that replay still reads them. Inputs only: replay reads nothing else.
"""
from __future__ import annotations

import base64
import json
from dataclasses import fields
from enum import Enum
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import Writer

from drivers.messages import (
    BumperState,
    CameraFrame,
    DeviceStatus,
    GnssFix,
    ImuSample,
    WheelSpeeds,
    WheelTicks,
)

__all__ = ["LegacyRecorder"]

_PLAIN: dict[type, str] = {
    ImuSample: "/imu", WheelSpeeds: "/wheels", WheelTicks: "/wheel_ticks", BumperState: "/bumper",
    GnssFix: "/gnss", DeviceStatus: "/status",
}

_COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
def _stamp(t: float) -> dict[str, int]:
    ns = max(0, int(round(t * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _plain(msg: Any) -> dict[str, Any]:
    out = {}
    for f in fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, Enum):
            v = v.value
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def encode_jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV failure
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG image")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


class LegacyRecorder:
    """Writes inputs and outputs of a run to an MCAP file (use as a context manager)."""

    def __init__(self, path: str | Path, *, jpeg_quality: int = 90, metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="inbc-onboard")
        if metadata:
            self._writer.add_metadata("inbc", {k: str(v) for k, v in metadata.items()})
        self.jpeg_quality = jpeg_quality
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.closed = False

    def _channel(self, topic: str, schema_name: str, schema: dict | None = None) -> int:
        if topic not in self._channels:
            body = schema or {"title": schema_name, "type": "object"}
            sid = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                               data=json.dumps(body).encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                                  schema_id=sid)
        return self._channels[topic]

    def _add(self, topic: str, schema_name: str, payload: dict, t: float, schema: dict | None = None) -> None:
        ch = self._channel(topic, schema_name, schema)
        ns = max(0, int(round(t * 1e9)))
        self._writer.add_message(channel_id=ch, log_time=ns, publish_time=ns, sequence=self._seq,
                                 data=json.dumps(payload, separators=(",", ":")).encode())
        self._seq += 1

    # -- inputs ---------------------------------------------------------------------------------

    def write_input(self, msg: Any, jpeg: bytes | None = None) -> Any:
        """Record one pipeline input; returns the message as replay will read it back (``jpeg``:
        the frame already encoded, as the runtime's worker hands it)."""
        if isinstance(msg, CameraFrame):
            data = encode_jpeg(msg.image, self.jpeg_quality) if jpeg is None else jpeg
            self._add("/camera", "foxglove.CompressedImage", {
                "timestamp": _stamp(msg.t_host), "frame_id": msg.source, "format": "jpeg",
                "data": base64.b64encode(data).decode(), "t_host": msg.t_host, "frame_index": msg.frame_id,
                "t_device": msg.t_device}, msg.t_host, _COMPRESSED_IMAGE_SCHEMA)
            return CameraFrame(t_host=msg.t_host, image=decode_jpeg(data), frame_id=msg.frame_id,
                               t_device=msg.t_device, source=msg.source)
        if type(msg).__name__ == "FrameTruth":
            ok, png = cv2.imencode(".png", (np.asarray(msg.traversable, np.int16) + 1).astype(np.uint8))
            self._add("/truth", "inbc.FrameTruth", {
                "t_host": msg.t_host, "frame_id": msg.frame_id, "environment": msg.environment,
                "source": msg.source, "png": base64.b64encode(png.tobytes()).decode()}, msg.t_host)
            return msg
        topic = _PLAIN.get(type(msg))
        if topic is None:
            raise ValueError(f"cannot record a {type(msg).__name__}")
        self._add(topic, f"inbc.{type(msg).__name__}", _plain(msg), msg.t_host)
        return msg

    def write_outputs(self, outs: list, pipeline: object, view: object = None) -> None:
        """Outputs are not read back by replay; this writer records inputs only."""

    def close(self) -> None:
        if not self.closed:
            self._writer.finish()
            self._file.close()
            self.closed = True

    def __enter__(self) -> LegacyRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


