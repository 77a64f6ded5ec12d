"""Recording the loop to MCAP (Foxglove opens it) and reading it back for replay.

Layout (JSON message encoding, a JSON Schema per channel):

===========================  =========================  ==============================================
topic                        schema                     content
===========================  =========================  ==============================================
``/imu``                     ``inbc.ImuSample``         the message's fields (tuples as lists)
``/wheels``                  ``inbc.WheelSpeeds``       idem
``/wheel_ticks``             ``inbc.WheelTicks``        idem
``/bumper``                  ``inbc.BumperState``       idem
``/gnss``                    ``inbc.GnssFix``           idem
``/status``                  ``inbc.DeviceStatus``      device link changes
``/camera``                  ``foxglove.CompressedImage``  JPEG frame + ``t_host``, ``frame_index``
``/truth``                   ``inbc.FrameTruth``        simulation ground truth (PNG mask, +1 offset)
``/overlay``                 ``foxglove.CompressedImage``  the traversability overlay (output)
``/traversability/grid``     ``foxglove.Grid``          bird's-eye p(traversable), base frame (output)
``/metrics``                 ``inbc.FrameMetrics``      per-frame AUC per learner (output)
===========================  =========================  ==============================================

Inputs are written in the order the pipeline consumed them (``sequence`` counts them), so replay
feeds exactly the same stream: a reader iterates in file order, not log-time order (driver
threads deliver slightly out of time order). Camera frames are stored as JPEG; so that replay
gives *the same* outputs, :meth:`Recorder.write_input` returns the frame as it will be read back
(the decoded JPEG), and the live pipeline is fed that.
"""
from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from dataclasses import fields
from enum import Enum
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from drivers.messages import (
    BumperState, CameraFrame, DeviceStatus, GnssFix, ImuSample, LinkState, WheelSpeeds, WheelTicks,
)
from onboard.evaluation import FrameMetrics, FrameTruth
from onboard.pipeline import FrameResult

__all__ = ["Recorder", "read_inputs", "INPUT_TOPICS"]

_PLAIN: dict[type, str] = {
    ImuSample: "/imu", WheelSpeeds: "/wheels", WheelTicks: "/wheel_ticks", BumperState: "/bumper",
    GnssFix: "/gnss", DeviceStatus: "/status",
}
INPUT_TOPICS = (*_PLAIN.values(), "/camera", "/truth")
_BY_TOPIC = {topic: cls for cls, topic in _PLAIN.items()}

_COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
_GRID_SCHEMA = {
    "title": "foxglove.Grid", "type": "object",
    "properties": {
        "timestamp": {"type": "object"}, "frame_id": {"type": "string"}, "pose": {"type": "object"},
        "column_count": {"type": "integer"}, "cell_size": {"type": "object"},
        "row_stride": {"type": "integer"}, "cell_stride": {"type": "integer"},
        "fields": {"type": "array"}, "data": {"type": "string", "contentEncoding": "base64"},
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


def _from_plain(cls: type, d: dict[str, Any]) -> Any:
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
    if cls is DeviceStatus:
        kw["state"] = LinkState(kw["state"])
    return cls(**kw)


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


class Recorder:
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

    def write_input(self, msg: Any) -> Any:
        """Record one pipeline input; returns the message as replay will read it back."""
        if isinstance(msg, CameraFrame):
            data = encode_jpeg(msg.image, self.jpeg_quality)
            self._add("/camera", "foxglove.CompressedImage", {
                "timestamp": _stamp(msg.t_host), "frame_id": msg.source, "format": "jpeg",
                "data": base64.b64encode(data).decode(), "t_host": msg.t_host, "frame_index": msg.frame_id,
                "t_device": msg.t_device}, msg.t_host, _COMPRESSED_IMAGE_SCHEMA)
            return CameraFrame(t_host=msg.t_host, image=decode_jpeg(data), frame_id=msg.frame_id,
                               t_device=msg.t_device, source=msg.source)
        if isinstance(msg, FrameTruth):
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

    # -- outputs --------------------------------------------------------------------------------

    def write_overlay(self, t: float, image: np.ndarray) -> None:
        self._add("/overlay", "foxglove.CompressedImage", {
            "timestamp": _stamp(t), "frame_id": "camera", "format": "jpeg",
            "data": base64.b64encode(encode_jpeg(image, self.jpeg_quality)).decode()}, t, _COMPRESSED_IMAGE_SCHEMA)

    def write_grid(self, result: FrameResult, x_min: float, y_half: float, resolution: float) -> None:
        grid = np.ascontiguousarray(result.grid.T.astype(np.float32))  # rows along base y, columns along x
        self._add("/traversability/grid", "foxglove.Grid", {
            "timestamp": _stamp(result.t), "frame_id": "base",
            "pose": {"position": {"x": x_min, "y": -y_half, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "column_count": int(grid.shape[1]), "cell_size": {"x": resolution, "y": resolution},
            "row_stride": int(grid.shape[1] * 4), "cell_stride": 4,
            "fields": [{"name": "p_traversable", "offset": 0, "type": 7}],
            "data": base64.b64encode(grid.tobytes()).decode()}, result.t, _GRID_SCHEMA)

    def write_metrics(self, m: FrameMetrics) -> None:
        self._add("/metrics", "inbc.FrameMetrics", {
            "frame_id": m.frame_id, "t": m.t, "environment": m.environment, "auc": m.auc,
            "n": int(m.y.size), "positives": int(m.y.sum())}, m.t)

    def close(self) -> None:
        if not self.closed:
            self._writer.finish()
            self._file.close()
            self.closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_inputs(path: str | Path) -> Iterator[Any]:
    """The pipeline inputs of a recording, in the order they were consumed."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"recording not found: {path}")
    with path.open("rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(topics=list(INPUT_TOPICS), log_time_order=False):
            d = json.loads(message.data)
            if channel.topic == "/camera":
                yield CameraFrame(t_host=d["t_host"], image=decode_jpeg(base64.b64decode(d["data"])),
                                  frame_id=d["frame_index"], t_device=d.get("t_device"), source=d["frame_id"])
            elif channel.topic == "/truth":
                mask = cv2.imdecode(np.frombuffer(base64.b64decode(d["png"]), np.uint8), cv2.IMREAD_UNCHANGED)
                yield FrameTruth(t_host=d["t_host"], frame_id=d["frame_id"],
                                 traversable=(mask.astype(np.int16) - 1).astype(np.int8),
                                 environment=d["environment"], source=d["source"])
            else:
                yield _from_plain(_BY_TOPIC[channel.topic], d)


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``inbc`` metadata record of a recording (the configuration, the mode)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"recording not found: {path}")
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == "inbc":
                return dict(record.metadata)
    return {}
