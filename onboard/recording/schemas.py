"""JSON Schemas of the project's own recording channels: what no Foxglove schema describes.

Each schema is embedded in the MCAP file (encoding ``jsonschema``) with its channel, so a reader
knows every field without this code. ``t_host`` is the host's monotonic receive time in seconds
(the clock the pipeline runs on); the message's log time in the file is wall-clock
(``t_host`` + the recording's ``clock_offset_ns``, see :mod:`onboard.recording.recorder`).
"""
from __future__ import annotations

from typing import Any

from drivers.messages import LinkState

__all__ = ["PROJECT_SCHEMAS", "schema"]

_NUM = {"type": "number"}
_OPT_NUM = {"type": ["number", "null"]}
_STR = {"type": "string"}
_INT = {"type": "integer"}


def _vec(n: int, nullable: bool = False) -> dict[str, Any]:
    v: dict[str, Any] = {"type": ["array", "null"] if nullable else "array", "items": _NUM,
                         "minItems": n, "maxItems": n}
    return v


def _obj(title: str, description: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": props,
            "required": required}


PROJECT_SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for s in [
    _obj("inbc.ImuSample", "IMU reading: specific force (m/s^2) and angular rate (rad/s), x forward, y left, z up",
         {"t_host": _NUM, "accel": _vec(3), "gyro": _vec(3), "t_device": _OPT_NUM, "mag": _vec(3, True),
          "ypr": _vec(3, True), "source": _STR}, ["t_host", "accel", "gyro"]),
    _obj("inbc.WheelSpeeds", "per-wheel surface speed (m/s) and angular speed (rad/s), order FL FR RL RR",
         {"t_host": _NUM, "wheel_mps": _vec(4), "t_device": _OPT_NUM, "omega": _vec(4, True), "source": _STR},
         ["t_host", "wheel_mps"]),
    _obj("inbc.WheelTicks", "raw encoder counters as the ECU sent them (wrapping at modulus), order FL FR RL RR",
         {"t_host": _NUM, "ticks": {"type": "array", "items": _INT, "minItems": 4, "maxItems": 4},
          "counter": _INT, "t_device": _OPT_NUM, "modulus": _INT, "source": _STR}, ["t_host", "ticks", "counter"]),
    _obj("inbc.BumperState", "debounced bumper switches, one bit per switch in mask",
         {"t_host": _NUM, "mask": _INT, "seq": _INT, "t_device": _OPT_NUM, "source": _STR},
         ["t_host", "mask", "seq"]),
    _obj("inbc.VelocityCommand", "the velocity the robot was told to drive: m/s along x, rad/s about z",
         {"t_host": _NUM, "linear_mps": _NUM, "angular_rps": _NUM, "t_device": _OPT_NUM, "source": _STR},
         ["t_host", "linear_mps"]),
    _obj("inbc.DeviceStatus", "a change of a device's link state",
         {"t_host": _NUM, "device": _STR, "state": {"enum": [s.value for s in LinkState]},
          "detail": _STR}, ["t_host", "device", "state"]),
    _obj("inbc.CameraFrameInfo", "the stamps of the /camera image that follows it in the file",
         {"t_host": _NUM, "t_device": _OPT_NUM, "frame_index": _INT, "source": _STR}, ["t_host", "frame_index"]),
    _obj("inbc.FrameTruth", "simulation ground truth of a frame: PNG of traversable + 1 (0 unknown, 1 no, 2 yes)",
         {"t_host": _NUM, "frame_id": _INT, "environment": _STR, "source": _STR,
          "png": {"type": "string", "contentEncoding": "base64"}}, ["t_host", "frame_id", "png"]),
    _obj("inbc.FrameMetrics", "a frame's map scored against its ground truth: ROC AUC per memory",
         {"t_host": _NUM, "frame_id": _INT, "environment": _STR,
          "auc": {"type": "array", "items": {"type": "object", "properties": {"memory": _STR, "value": _OPT_NUM}}},
          "auc_full": {"type": "array", "items": {"type": "object", "properties": {"memory": _STR, "value": _OPT_NUM}}},
          "n": _INT, "positives": _INT}, ["t_host", "frame_id", "auc"]),
    _obj("inbc.VehicleState", "the estimator's state at a frame: pose in odom (m, rad CCW), speed along base x (m/s), "
         "yaw rate (rad/s) and the state covariance, row-major, rows and columns in state_order (null: unknown)",
         {"t_host": _NUM, "x": _NUM, "y": _NUM, "yaw": _NUM, "speed": _NUM, "yaw_rate": _NUM,
          "state_order": {"type": "array", "items": _STR},
          "cov": {"type": ["array", "null"], "items": _NUM}}, ["t_host", "x", "y", "yaw", "speed"]),
    _obj("inbc.Health", "the runtime's health each second: per device its state, message rate, age of the last "
         "message (s), stale events, disconnects and resets; frames, process CPU ms per frame, queue depth",
         {"t": _NUM, "period_s": _NUM, "frames": _INT, "cpu_ms_per_frame": _OPT_NUM,
          "labelling_paused": {"type": "boolean"}, "queue_depth": _INT,
          "devices": {"type": "object", "additionalProperties": {"type": "object", "properties": {
              "state": _STR, "messages": _INT, "rate_hz": _NUM, "age_s": _OPT_NUM, "stale_events": _INT,
              "disconnects": _INT, "resets": _INT}}}}, ["t", "devices", "frames"]),
]}


def schema(name: str) -> dict[str, Any]:
    """The JSON Schema of a project channel, by title (``inbc.ImuSample``)."""
    return PROJECT_SCHEMAS[name]
