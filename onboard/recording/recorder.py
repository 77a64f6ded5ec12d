"""Recording the loop (MCAP, and live to Foxglove with ``--live``) in standard schemas.

Format 2 (this module; format 1, JSON with ``inbc.*`` schemas and monotonic log times, is still
read by :mod:`onboard.recording.source`). Foxglove schemas (protobuf, written by foxglove-sdk) where
one exists, the project's JSON Schemas (:mod:`onboard.recording.schemas`, embedded in the file) elsewhere:

==========================  ============================  ==========================================
topic                       schema                        content
==========================  ============================  ==========================================
``/camera``                 ``foxglove.CompressedImage``  the camera frame (JPEG), frame ``camera``
``/camera/frame``           ``inbc.CameraFrameInfo``      stamps of the ``/camera`` image after it
``/camera/calibration``     ``foxglove.CameraCalibration``  intrinsics (once a second)
``/imu``                    ``inbc.ImuSample``            IMU readings
``/wheels``                 ``inbc.WheelSpeeds``          wheel speeds
``/wheel_ticks``            ``inbc.WheelTicks``           raw encoder counters
``/bumper``                 ``inbc.BumperState``          bumper switches
``/gnss``                   ``foxglove.LocationFix``      GNSS fix; metadata ``fix``: every field
``/status``                 ``inbc.DeviceStatus``         device link changes (also on ``/log``)
``/truth``                  ``inbc.FrameTruth``           simulation ground truth (PNG mask)
``/truth/image``            ``foxglove.CompressedImage``  the same truth as a colour PNG Foxglove shows
``/tf``                     ``foxglove.FrameTransforms``  REP-105: ``odom -> base_link -> camera``
``/pose``                   ``foxglove.PoseInFrame``      the estimator's pose in ``odom``
``/state``                  ``inbc.VehicleState``         the estimator's pose, speed, covariance per frame
``/path``                   ``foxglove.PosesInFrame``     the last 200 m driven (every 0.5 m; every 2 s)
``/overlay``                ``foxglove.CompressedImage``  the overlay with the grid panel (JPEG q75), frame ``overlay``
``/traversability/grid``    ``foxglove.Grid``             p(traversable) float32 + RGBA, in ``odom``
``/traversability/map``     ``foxglove.Grid``             the world map 20 m around the vehicle, every 5 s, ``odom``
``/vehicle``                ``foxglove.SceneUpdate``      body, footprint, event zone in ``base_link`` (1 Hz)
``/metrics``                ``inbc.FrameMetrics``         per-frame ROC AUC per memory
``/health``                 ``inbc.Health``               devices (state, rate, staleness), CPU per frame
``/log``                    ``foxglove.Log``              device events, terrain events, pauses
==========================  ============================  ==========================================

Log times are wall-clock: ``t_host`` (monotonic seconds) plus ``clock_offset_ns`` from the
``inbc`` metadata record; the monotonic stamp stays a field (``t_host``; for the GNSS fix in
its metadata, for the camera in ``/camera/frame``). Inputs are written in the order the
pipeline is fed them (the live runtime writes each as it takes it off the queue, before the
pipeline reaches it: :mod:`onboard.run.runtime`), and replay reads the file in that order. So
that replay gives *the same* outputs, :meth:`Recorder.write_input` returns the message as it
will be read back (the decoded JPEG, ``t_host`` rounded to the nanosecond), and the live
pipeline is fed that.
The layout, the calibration files and the fleet prior are attached (:mod:`onboard.recording.attachments`).
"""
from __future__ import annotations

import base64
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import fields, replace
from enum import Enum
from pathlib import Path
from typing import Any

import cv2
import foxglove
import numpy as np
from foxglove import channels as fch
from foxglove import messages as fm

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
from estimation.state import TerrainEvent
from onboard.core.frames import FrameMetrics, FrameResult, FrameTruth
from onboard.core.world_map import WorldMapView
from onboard.recording.jpeg import decode_jpeg, encode_jpeg
from onboard.recording.schemas import schema
from onboard.recording.sinks import Sinks
from onboard.recording.vehicle_scene import vehicle_scene

__all__ = ["Recorder", "recorder_for", "FORMAT", "PLAIN_TOPICS", "quantize_t"]

FORMAT = "2"
PLAIN_TOPICS: dict[type, str] = {
    ImuSample: "/imu", WheelSpeeds: "/wheels", WheelTicks: "/wheel_ticks", BumperState: "/bumper",
    DeviceStatus: "/status", VelocityCommand: "/cmd_vel",
}


def _recordable(msg: Any) -> bool:
    return isinstance(msg, (CameraFrame, FrameTruth, GnssFix, *PLAIN_TOPICS))


def quantize_t(t: float) -> float:
    """``t`` as it is read back from a recording: whole nanoseconds (a non-finite ``t`` as it is)."""
    return round(t * 1e9) / 1e9 if math.isfinite(t) else t


def plain(msg: Any) -> dict[str, Any]:
    """A message dataclass as JSON-ready fields (enums as values, tuples as lists)."""
    out = {}
    for f in fields(msg):
        v = getattr(msg, f.name)
        out[f.name] = v.value if isinstance(v, Enum) else list(v) if isinstance(v, tuple) else v
    return out


def _json_channel(title: str) -> Callable[..., foxglove.Channel]:
    def make(topic: str, context: foxglove.Context) -> foxglove.Channel:
        return foxglove.Channel(topic, schema=schema(title), context=context)
    return make


def _quat_yaw(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _quat(matrix: np.ndarray) -> fm.Quaternion:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return fm.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def grid_rgba(grid: np.ndarray) -> np.ndarray:
    """``(..., 4)`` uint8 RGBA of p(traversable): red (0) to green (1), unseen transparent."""
    known = np.isfinite(grid)
    p = np.where(known, grid, 0.0)[..., None]
    rgb = np.clip(p * np.array([0, 220, 0]) + (1 - p) * np.array([230, 0, 0]), 0, 255)
    return np.concatenate([rgb, np.where(known, 200, 0)[..., None]], axis=-1).astype(np.uint8)


class Recorder:
    """Writes a run's inputs and outputs to an MCAP file and/or a live Foxglove view.

    Args:
        path: the MCAP file (``None``: live view only).
        jpeg_quality: of the recorded camera frames (what replay feeds the pipeline).
        overlay_quality: of the overlay frames (an output for people; nothing reads it back).
        metadata: the ``inbc`` metadata record (the configuration, the mode).
        live: ``(host, port)`` of the Foxglove WebSocket server, or ``None``.
        camera: the camera model, for ``/camera/calibration`` and the ``base_link -> camera`` transform.
        split_bytes, split_s, min_free_bytes, disk_free, flush_s: see :class:`~onboard.recording.sinks.Sinks`.
        warn: where one-line warnings go besides ``/log`` (default: stderr).
        footprint: the vehicle's :class:`~perception.footprint.FootprintConfig`, drawn on ``/vehicle``
            (``None``: no ``/vehicle``).
        clock_offset_ns: wall-clock ns minus host-time ns (default: this machine's, now; a
            simulated drive whose host time starts at 0 gives the wall-clock time of its start).
    """

    def __init__(self, path: str | Path | None, *, jpeg_quality: int = 90, overlay_quality: int = 75,
                 metadata: dict[str, str] | None = None,
                 live: tuple[str, int] | None = None, camera: Any = None, split_bytes: int | None = None,
                 split_s: float | None = None, min_free_bytes: int = 0, disk_free: Callable[[Path], int] | None = None,
                 warn: Callable[[str], None] | None = None, flush_s: float = 1.0,
                 clock_offset_ns: int | None = None, footprint: Any = None) -> None:
        self.path = Path(path) if path is not None else None
        self.jpeg_quality, self.overlay_quality = jpeg_quality, overlay_quality
        self.clock_offset_ns = time.time_ns() - time.monotonic_ns() if clock_offset_ns is None else int(clock_offset_ns)
        self._warn = warn or (lambda line: print(f"[onboard] {line}", file=sys.stderr, flush=True))
        meta = {**{k: str(v) for k, v in (metadata or {}).items()}, "format": FORMAT,
                "clock_offset_ns": str(self.clock_offset_ns), "program": "inbc-onboard"}
        kw: dict[str, Any] = {} if disk_free is None else {"disk_free": disk_free}
        self.sinks = Sinks(self.path, live=live, metadata=meta, split_bytes=split_bytes, split_s=split_s,
                           min_free_bytes=min_free_bytes, on_warning=self._on_sink_warning, flush_s=flush_s, **kw)
        self.camera = camera
        self.footprint = footprint
        self._last_calibration = self._last_scene = -math.inf
        self._path_poses: list[fm.Pose] = []
        self._path_xy: list[tuple[float, float]] = []
        self._last_path_t = -math.inf
        self._paused = False
        self.closed = False

    @property
    def paths(self) -> list[Path]:
        """The files written (one, or the parts of a split recording)."""
        return list(self.sinks.paths)

    def _ns(self, t: float) -> int:
        """Wall-clock nanoseconds of host time ``t`` (the file's log time; 0 for a non-finite ``t``)."""
        return max(0, round(t * 1e9) + self.clock_offset_ns) if math.isfinite(t) else 0

    def _stamp(self, t: float) -> fm.Timestamp:
        ns = self._ns(t)
        return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _json(self, topic: str, title: str, payload: dict, t: float) -> None:
        self.sinks.log(topic, _json_channel(title), json.dumps(payload, separators=(",", ":")).encode(), self._ns(t))

    def _on_sink_warning(self, line: str) -> None:
        self._warn(line)
        if hasattr(self, "sinks"):  # not while the sinks are being made (a disk full from the start)
            self.log(fm.LogLevel.Warning, line, time.monotonic(), name="recorder")

    def log(self, level: fm.LogLevel, message: str, t: float, name: str = "onboard") -> None:
        """A line on ``/log`` (wall-clock stamp of host time ``t``)."""
        self.sinks.log("/log", fch.LogChannel, fm.Log(timestamp=self._stamp(t), level=level, message=message,
                                                     name=name), self._ns(t))

    # -- inputs ---------------------------------------------------------------------------------

    def write_input(self, msg: Any, jpeg: bytes | None = None) -> Any:
        """Record one pipeline input; returns the message as replay will read it back.

        ``jpeg``: a camera frame's image already encoded by :func:`encode_jpeg` at this
        recorder's ``jpeg_quality`` (the runtime's worker encodes it ahead): recorded as it is,
        and the frame is returned undecoded (the caller holds the decoded image).

        The input is on the disk within ``flush_s`` of its arrival (its log time, wall-clock),
        however long it waited before it was written (:class:`~onboard.recording.chunk_flush.ChunkFlusher`)."""
        if not _recordable(msg):
            raise ValueError(f"cannot record a {type(msg).__name__}")
        msg = replace(msg, t_host=quantize_t(msg.t_host))
        out = self._write_input(msg, jpeg)
        if math.isfinite(msg.t_host):
            self.sinks.flusher.written((time.time_ns() - self._ns(msg.t_host)) / 1e9)
        return out

    def _write_input(self, msg: Any, jpeg: bytes | None) -> Any:
        t = msg.t_host
        if isinstance(msg, CameraFrame):
            return self._write_camera(msg, jpeg)
        if isinstance(msg, FrameTruth):
            ok, png = cv2.imencode(".png", (np.asarray(msg.traversable, np.int16) + 1).astype(np.uint8))
            self._json("/truth", "inbc.FrameTruth", {
                "t_host": t, "frame_id": msg.frame_id, "environment": msg.environment, "source": msg.source,
                "png": base64.b64encode(png.tobytes()).decode()}, t)
            self._write_truth_image(msg)
            return msg
        if isinstance(msg, GnssFix):
            self._write_gnss(msg)
            return msg
        self._json(PLAIN_TOPICS[type(msg)], f"inbc.{type(msg).__name__}", plain(msg), t)
        if isinstance(msg, DeviceStatus):
            level = fm.LogLevel.Info if msg.state in (LinkState.OK, LinkState.RECONNECTED) else fm.LogLevel.Warning
            self.log(level, f"{msg.device}: {msg.state.value}{f' ({msg.detail})' if msg.detail else ''}", t,
                     name=msg.device)
        return msg

    def _write_camera(self, msg: CameraFrame, jpeg: bytes | None = None) -> CameraFrame:
        t = msg.t_host
        data = encode_jpeg(msg.image, self.jpeg_quality) if jpeg is None else jpeg
        self._json("/camera/frame", "inbc.CameraFrameInfo", {"t_host": t, "t_device": msg.t_device,
                                                              "frame_index": msg.frame_id, "source": msg.source}, t)
        self.sinks.log("/camera", fch.CompressedImageChannel, fm.CompressedImage(
            timestamp=self._stamp(t), frame_id="camera", data=data, format="jpeg"), self._ns(t))
        if self.camera is not None and t - self._last_calibration >= 1.0:
            self._last_calibration = t
            self._write_calibration(t)
        return replace(msg, image=decode_jpeg(data)) if jpeg is None else msg

    def _write_truth_image(self, truth: FrameTruth) -> None:
        """``/truth/image``: traversable green, non-traversable red, unlabelled grey (PNG)."""
        rgb = np.array([[128, 128, 128], [200, 30, 30], [30, 180, 30]], np.uint8)  # truth -1, 0, 1
        colour = rgb[np.clip(np.asarray(truth.traversable, np.int16) + 1, 0, 2)]
        ok, png = cv2.imencode(".png", np.ascontiguousarray(colour[..., ::-1]))
        self.sinks.log("/truth/image", fch.CompressedImageChannel, fm.CompressedImage(
            timestamp=self._stamp(truth.t_host), frame_id="camera", data=png.tobytes(), format="png"),
            self._ns(truth.t_host))

    def write_state(self, t: float, state: Any) -> None:
        """``/state``: the estimator's :class:`~estimation.state.VehicleState` at frame time ``t``."""
        from estimation.state import STATE_ORDER

        cov = None if state.cov is None else [float(v) for v in np.ravel(state.cov)]
        self._json("/state", "inbc.VehicleState", {
            "t_host": t, "x": state.x, "y": state.y, "yaw": state.yaw, "speed": state.speed,
            "yaw_rate": state.yaw_rate, "state_order": list(STATE_ORDER), "cov": cov}, t)

    def write_vehicle(self, t: float, footprint: Any) -> None:
        """``/vehicle`` (:func:`onboard.recording.vehicle_scene.vehicle_scene`), at most once a second."""
        if t - self._last_scene >= 1.0:
            self._last_scene = t
            self.sinks.log("/vehicle", fch.SceneUpdateChannel, vehicle_scene(footprint, self._stamp(t)), self._ns(t))

    def _write_calibration(self, t: float) -> None:
        c = self.camera
        P = c.info.P if c.info.P is not None else np.hstack([c.K, np.zeros((3, 1))])
        self.sinks.log("/camera/calibration", fch.CameraCalibrationChannel, fm.CameraCalibration(
            timestamp=self._stamp(t), frame_id="camera", width=c.width, height=c.height,
            distortion_model=c.info.distortion_model, D=[float(v) for v in c.dist],
            K=[float(v) for v in np.ravel(c.K)], R=[float(v) for v in np.ravel(c.info.R)],
            P=[float(v) for v in np.ravel(P)]), self._ns(t))

    def _write_gnss(self, fix: GnssFix) -> None:
        t = fix.t_host
        self.sinks.log("/gnss", fch.LocationFixChannel, fm.LocationFix(
            timestamp=self._stamp(t), frame_id="gnss",
            latitude=fix.lat if fix.lat is not None else math.nan,
            longitude=fix.lon if fix.lon is not None else math.nan,
            altitude=fix.alt if fix.alt is not None else math.nan,
            metadata=[fm.KeyValuePair(key="fix", value=json.dumps(plain(fix)))]), self._ns(t))

    # -- outputs --------------------------------------------------------------------------------

    def write_outputs(self, outs: list[Any], grid: Any, view: np.ndarray | None = None) -> None:
        """Everything :meth:`Pipeline.feed` returned for one input; ``grid``: the configuration's
        ``[grid]`` section (the map's geometry), ``view``: the frame's overlay."""
        for out in outs:
            if isinstance(out, FrameResult):
                pose = out.pose if out.pose is not None else (0.0, 0.0, 0.0)
                self.write_frame(out, pose, grid.x_min_m, grid.y_half_m, grid.resolution_m)
                if self.footprint is not None:
                    self.write_vehicle(out.t, self.footprint)
                if out.state is not None:
                    self.write_state(out.t, out.state)
                if view is not None:
                    self.write_overlay(out.t, view)
                if out.labelling_paused != self._paused:
                    self._paused = out.labelling_paused
                    self.log(fm.LogLevel.Warning if self._paused else fm.LogLevel.Info,
                             f"labelling paused: {out.pause_reason}" if self._paused else "labelling resumed",
                             out.t, "labeller")
            elif isinstance(out, FrameMetrics):
                self.write_metrics(out)
            elif isinstance(out, WorldMapView):
                self.write_world_map(out)
            elif isinstance(out, TerrainEvent):
                self.log(fm.LogLevel.Warning, f"{out.kind.value} event at x={out.state.x:.1f} y={out.state.y:.1f}"
                         f"{f': {out.detail}' if out.detail else ''}", out.t_detected or out.t, "events")

    def write_frame(self, result: FrameResult, pose: tuple[float, float, float], x_min: float, y_half: float,
                    resolution: float) -> None:
        """``/tf``, ``/pose``, ``/path`` and ``/traversability/grid`` of one frame; ``pose``:
        the vehicle's ``(x, y, yaw)`` in ``odom``."""
        t = result.t
        x, y, yaw = pose
        stamp, ns = self._stamp(t), self._ns(t)
        transforms = [fm.FrameTransform(timestamp=stamp, parent_frame_id="odom", child_frame_id="base_link",
                                        translation=fm.Vector3(x=x, y=y, z=0.0), rotation=_quat_yaw(yaw))]
        if self.camera is not None:
            e = self.camera.extrinsics
            tr = [float(v) for v in e.translation]
            transforms.append(fm.FrameTransform(
                timestamp=stamp, parent_frame_id="base_link", child_frame_id="camera",
                translation=fm.Vector3(x=tr[0], y=tr[1], z=tr[2]), rotation=_quat(e.R_base_optical)))
        self.sinks.log("/tf", fch.FrameTransformsChannel, fm.FrameTransforms(transforms=transforms), ns)
        base_pose = fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=_quat_yaw(yaw))
        self.sinks.log("/pose", fch.PoseInFrameChannel, fm.PoseInFrame(timestamp=stamp, frame_id="odom",
                                                                      pose=base_pose), ns)
        self._write_path(t, x, y, base_pose)
        # the grid's origin (its cell (0, 0) corner) in odom: base_link (x, y, yaw) + (x_min, -y_half)
        c, s = math.cos(yaw), math.sin(yaw)
        origin = fm.Vector3(x=x + c * x_min + s * y_half, y=y + s * x_min - c * y_half, z=0.0)
        self._write_grid("/traversability/grid", t, result.grid, origin, _quat_yaw(yaw), resolution)

    def write_world_map(self, view: WorldMapView) -> None:
        """``/traversability/map``: the world map around the vehicle (``onboard.core.world_map``), in ``odom``."""
        self._write_grid("/traversability/map", view.t, view.p, fm.Vector3(x=view.x_min, y=view.y_min, z=0.0),
                         fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), view.resolution_m)

    def _write_grid(self, topic: str, t: float, grid_xy: np.ndarray, origin: Any, orientation: Any,
                    resolution: float) -> None:
        """An ``(X, Y)`` grid of p as a ``foxglove.Grid`` (p float32 + RGBA), cell (0, 0)'s corner at ``origin``."""
        grid = np.ascontiguousarray(grid_xy.T.astype(np.float32))  # rows along y, columns along x
        cells = np.zeros(grid.shape, dtype=[("p", "<f4"), ("rgba", "u1", 4)])
        cells["p"], cells["rgba"] = grid, grid_rgba(grid)
        u8, f32 = fm.PackedElementFieldNumericType.Uint8, fm.PackedElementFieldNumericType.Float32
        self.sinks.log(topic, fch.GridChannel, fm.Grid(
            timestamp=self._stamp(t), frame_id="odom", pose=fm.Pose(position=origin, orientation=orientation),
            column_count=int(grid.shape[1]), cell_size=fm.Vector2(x=resolution, y=resolution),
            row_stride=int(grid.shape[1]) * 8, cell_stride=8,
            fields=[fm.PackedElementField(name="p_traversable", offset=0, type=f32),
                    *(fm.PackedElementField(name=n, offset=4 + i, type=u8)
                      for i, n in enumerate(("red", "green", "blue", "alpha")))],
            data=cells.tobytes()), self._ns(t))

    def _write_path(self, t: float, x: float, y: float, pose: fm.Pose) -> None:
        last = self._path_xy[-1] if self._path_xy else None
        if last is None or math.hypot(x - last[0], y - last[1]) >= 0.5:
            self._path_xy.append((x, y))
            self._path_poses.append(pose)
            del self._path_poses[:-400], self._path_xy[:-400]  # the last 200 m (about 28 KB a message)
        if t - self._last_path_t >= 2.0:
            self._last_path_t = t
            self.sinks.log("/path", fch.PosesInFrameChannel, fm.PosesInFrame(
                timestamp=self._stamp(t), frame_id="odom", poses=self._path_poses), self._ns(t))

    def write_overlay(self, t: float, image: np.ndarray) -> None:
        self.sinks.log("/overlay", fch.CompressedImageChannel, fm.CompressedImage(
            timestamp=self._stamp(t), frame_id="overlay", data=encode_jpeg(image, self.overlay_quality),
            format="jpeg"), self._ns(t))

    def write_metrics(self, m: FrameMetrics) -> None:
        def pairs(d: dict[str, float | None]) -> list[dict[str, Any]]:
            return [{"memory": k, "value": v} for k, v in d.items()]

        self._json("/metrics", "inbc.FrameMetrics", {
            "t_host": m.t, "frame_id": m.frame_id, "environment": m.environment, "auc": pairs(m.auc),
            "auc_full": pairs(m.auc_full), "n": int(m.y.size), "positives": int(m.y.sum())}, m.t)

    def write_health(self, record: dict) -> None:
        """The runtime's health record (``onboard.service.health.DeviceMonitor.health``) on ``/health``."""
        self._json("/health", "inbc.Health", record, float(record["t"]))

    def close(self) -> None:
        if not self.closed:
            self.sinks.close()
            self.closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def recorder_for(config: Any, out_dir: Path, mode: str, camera: Any = None,
                 live: tuple[str, int] | None = None) -> Recorder | None:
    """The recorder a run's configuration asks for: ``out_dir/drive.mcap`` (``output.record``,
    split and stopped per ``output.record_*``) and/or the live view; ``None`` when neither."""
    from onboard.config.vehicle import to_dict
    from onboard.recording.attachments import run_attachments
    from onboard.recording.live_view import announce

    o = config.output
    if not o.record and live is None:
        return None
    recorder = Recorder(out_dir / "drive.mcap" if o.record else None, live=live, camera=camera,
                        footprint=config.footprint, metadata={"config": json.dumps(to_dict(config)), "mode": mode},
                        split_bytes=int(o.record_split_mb * 1e6) or None, split_s=o.record_split_s or None,
                        min_free_bytes=int(o.record_min_free_mb * 1e6), flush_s=o.record_flush_s)
    for attachment in run_attachments(config):
        recorder.sinks.attach(*attachment)
    announce(recorder.sinks)
    return recorder

