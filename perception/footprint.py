"""Self-supervised labels from where the robot drove (traversable) and where it hit or slipped.

``FootprintLabeller`` keeps a bounded history of recent camera frames (id, time, superpixel label
map, per-superpixel features, and the pose of ``base`` at the frame time, interpolated from the
pose stream). As the robot drives, its footprint rectangle swept between consecutive poses is
projected into every earlier frame that saw that ground (the frame is older than the footprint,
within ``horizon_s``, the ground within ``max_distance_m`` of that frame's camera, and in front
of the camera and inside the image, which ``CameraModel.ground_polygon_to_pixels`` clips); the
pixels accumulate in a per-frame *driven* mask, and a superpixel whose covered fraction reaches
``min_coverage`` becomes one traversable ``LabelledSample``. A ``TerrainEvent`` (bumper or slip)
projects the zone just ahead of the robot at the event's pose into the frames captured before
the event, giving non-traversable samples the same way.

Each (frame, superpixel) yields at most one sample per label. A superpixel can get both (the
robot drove over ground that it then slipped on); both go out and the learner's clusters vote.

Everything is a deterministic function of the call sequence (no clocks): times come from the
messages. See ``docs/footprint.md``.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from drivers.settings import check_settings
from perception.geometry import CameraModel, Pose2D, base_to_world
from perception.memory import NON_TRAVERSABLE, TRAVERSABLE, LabelledSample

_FILL_SHIFT = 4


@dataclass(frozen=True)
class FootprintConfig:
    """Robot shape and labelling horizons (metres, seconds, fractions).

    The footprint rectangle spans ``x`` in ``[-rear_overhang_m, length_m - rear_overhang_m]`` and
    ``y`` in ``[-width_m/2, width_m/2]`` in ``base`` (whose origin is under the rear axle). The
    event zone starts ``event_gap_m`` ahead of the footprint's front edge and is
    ``event_length_m`` long and ``event_width_m`` wide (the robot's width when ``None``).
    """

    # the body: the defaults are estimation.vehicle.VehicleGeometry's (onboard sets them from [vehicle])
    length_m: float = field(default=0.9, metadata={"range": (0.1, 20.0), "unit": "m"})
    width_m: float = field(default=0.6, metadata={"range": (0.1, 5.0), "unit": "m"})
    rear_overhang_m: float = field(default=0.15, metadata={"range": (0.0, 5.0), "unit": "m"})
    event_length_m: float = field(default=0.5, metadata={"range": (0.05, 10.0), "unit": "m",
                                                         "doc": "length of the zone a bumper or slip event labels"})
    event_width_m: float | None = field(default=None, metadata={"range": (0.05, 10.0), "unit": "m",
                                                                "doc": "unset: the vehicle's width"})
    event_gap_m: float = field(default=0.0, metadata={"range": (0.0, 10.0), "unit": "m",
                                                      "doc": "from the body's front edge to the event zone"})
    min_coverage: float = field(default=0.5, metadata={"range": (0.01, 1.0),
                                                       "doc": "share of a superpixel the footprint must cover"})
    event_min_coverage: float = field(default=0.5, metadata={"range": (0.01, 1.0)})
    max_distance_m: float = field(default=8.0, metadata={"range": (0.5, 100.0), "unit": "m",
                                                         "doc": "ground farther from the camera is not labelled"})
    horizon_s: float = field(default=10.0, metadata={"range": (0.1, 600.0), "unit": "s",
                                                     "doc": "how far back frames are labelled by the footprint"})
    max_frames: int = field(default=100, metadata={"range": (1, 10_000)})
    sweep_step_m: float = field(default=0.2, metadata={"range": (0.01, 5.0), "unit": "m"})
    sweep_step_rad: float = field(default=0.1, metadata={"range": (0.001, 1.0), "unit": "rad"})
    max_pose_gap_s: float = field(default=0.5, metadata={"range": (0.01, 10.0), "unit": "s"})
    #: frames closer than this to the last kept one are not kept (0: every frame): consecutive
    #: frames of a fast camera see the same ground, and labelling each would multiply the samples
    #: for the same evidence
    min_frame_interval_s: float = field(default=0.0, metadata={"range": (0.0, 60.0), "unit": "s"})
    #: non-traversable samples drawn per kept frame from the superpixels above the horizon (0: none)
    horizon_samples: int = field(default=2, metadata={"range": (0, 1000)})
    #: how far above the plane of ``base`` (degrees) a pixel's ray must rise to count as above the
    #: horizon: on flat ground no such ray meets the ground; the margin covers pitch and slopes
    horizon_margin_deg: float = field(default=5.0, metadata={"range": (-89.0, 89.0), "unit": "deg"})

    def __post_init__(self) -> None:
        check_settings(self)

    def footprint_base(self) -> np.ndarray:
        """``(4, 2)`` the robot's rectangle in ``base``, counter-clockwise."""
        x0, x1 = -self.rear_overhang_m, self.length_m - self.rear_overhang_m
        return _rectangle(x0, x1, self.width_m)

    def event_zone_base(self) -> np.ndarray:
        """``(4, 2)`` the zone just ahead of the robot, in ``base``."""
        x0 = self.length_m - self.rear_overhang_m + self.event_gap_m
        width = self.width_m if self.event_width_m is None else self.event_width_m
        return _rectangle(x0, x0 + self.event_length_m, width)


def _rectangle(x0: float, x1: float, width: float) -> np.ndarray:
    h = width / 2
    return np.array([[x0, -h], [x1, -h], [x1, h], [x0, h]], dtype=np.float64)


class PoseTrack:
    """The recent pose stream ``(t, x, y, yaw)``, interpolated linearly (yaw unwrapped)."""

    def __init__(self, keep_s: float) -> None:
        self.keep_s = keep_s
        self._t: list[float] = []
        self._xyyaw: list[tuple[float, float, float]] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def last(self) -> tuple[float, Pose2D] | None:
        return (self._t[-1], self._xyyaw[-1]) if self._t else None

    def append(self, t: float, x: float, y: float, yaw: float) -> None:
        if not all(math.isfinite(v) for v in (t, x, y, yaw)):
            raise ValueError(f"pose: t, x, y, yaw must be finite, got {(t, x, y, yaw)}")
        if self._t and t < self._t[-1]:
            raise ValueError(f"pose: time went backwards ({t} after {self._t[-1]})")
        if self._t:  # unwrap so that interpolation never goes the long way round
            yaw = self._xyyaw[-1][2] + math.remainder(yaw - self._xyyaw[-1][2], math.tau)
        if self._t and t == self._t[-1]:
            self._xyyaw[-1] = (x, y, yaw)
        else:
            self._t.append(t)
            self._xyyaw.append((x, y, yaw))
        if self._t[-1] - self._t[0] > 2 * self.keep_s:  # trim in batches
            cut = bisect.bisect_left(self._t, self._t[-1] - self.keep_s)
            del self._t[:cut], self._xyyaw[:cut]

    def interpolate(self, t: float, max_gap_s: float) -> Pose2D | None:
        """Pose at ``t``, or ``None`` when ``t`` is not bracketed by poses ``max_gap_s`` apart
        (exact hits on a stored pose need no bracket)."""
        i = bisect.bisect_left(self._t, t)
        if i < len(self._t) and self._t[i] == t:
            return self._xyyaw[i]
        if i == 0 or i == len(self._t):
            return None
        t0, t1 = self._t[i - 1], self._t[i]
        if t1 - t0 > max_gap_s:
            return None
        a = (t - t0) / (t1 - t0)
        p0, p1 = np.array(self._xyyaw[i - 1]), np.array(self._xyyaw[i])
        x, y, yaw = p0 + a * (p1 - p0)
        return float(x), float(y), float(yaw)

    def covers(self, t: float) -> bool:
        """True once a pose at or after ``t`` has arrived."""
        return bool(self._t) and self._t[-1] >= t


class _Frame:
    """A past frame and what has been labelled in it so far (masks allocated on first use)."""

    __slots__ = ("frame_id", "t", "segments", "features", "_sizes", "pose", "masks", "counts", "emitted")

    def __init__(self, frame_id: int, t: float, segments: np.ndarray, features: np.ndarray) -> None:
        self.frame_id = frame_id
        self.t = t
        self.segments = segments
        self.features = features
        self._sizes: np.ndarray | None = None
        self.pose: Pose2D | None = None
        self.masks: dict[int, np.ndarray] = {}  # label -> (H, W) uint8 covered pixels
        self.counts: dict[int, np.ndarray] = {}  # label -> (S,) covered pixels per superpixel
        self.emitted: dict[int, np.ndarray] = {}  # label -> (S,) bool, a sample already went out

    def sizes(self) -> np.ndarray:
        """``(S,)`` pixels per superpixel (counted on first use: most frames are never driven over)."""
        if self._sizes is None:
            self._sizes = np.bincount(self.segments.ravel(), minlength=len(self.features))
        return self._sizes

    def state(self, label: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if label not in self.masks:
            self.masks[label] = np.zeros(self.segments.shape, np.uint8)
            self.counts[label] = np.zeros(len(self.features), np.int64)
            self.emitted[label] = np.zeros(len(self.features), bool)
        return self.masks[label], self.counts[label], self.emitted[label]


class FootprintLabeller:
    """Turns poses, frames and terrain events into labelled superpixel samples.

    Args:
        camera: the calibrated camera (``CameraModel``); frames must be its size.
        config: robot shape and horizons (``FootprintConfig``).

    Feed it in time order: ``add_frame`` for each segmented frame, ``add_state`` for each
    ``VehicleState`` (anything with ``t, x, y, yaw``), ``add_event`` for each ``TerrainEvent``
    (anything with ``t`` and ``state``). ``add_state`` and ``add_event`` return the samples they
    label.
    """

    def __init__(self, camera: CameraModel, config: FootprintConfig | None = None) -> None:
        self.camera = camera
        self.config = config or FootprintConfig()
        self._frames: deque[_Frame] = deque()
        self._track = PoseTrack(keep_s=self.config.horizon_s + self.config.max_pose_gap_s)
        self._swept: tuple[float, Pose2D] | None = None  # last pose the footprint was swept to
        self._latest_t = -math.inf
        self._last_kept_t = -math.inf
        self._above_horizon: np.ndarray | None = None  # (H, W) uint8, computed on first use

    # -- inputs ---------------------------------------------------------------------------------

    def add_frame(self, frame_id: int, t: float, segments: np.ndarray, features: np.ndarray) -> bool:
        """Remember a frame: ``segments`` ``(H, W)`` superpixel ids in ``[0, S)``, ``features``
        ``(S, D)`` (row ``i`` describes superpixel ``i``). Returns False (and keeps nothing) for a
        frame within ``min_frame_interval_s`` of the last one kept, or older than ``horizon_s``
        before the latest pose (a pipeline running behind its poses: nothing left to label in it)."""
        segments = np.asarray(segments)
        features = np.asarray(features)
        if segments.shape != (self.camera.height, self.camera.width):
            raise ValueError(f"segments: shape {segments.shape} does not match the camera's "
                             f"{self.camera.height}x{self.camera.width}")
        if not np.issubdtype(segments.dtype, np.integer):
            raise ValueError(f"segments: expected integer superpixel ids, got {segments.dtype}")
        if features.ndim != 2:
            raise ValueError(f"features: expected (S, D), got shape {features.shape}")
        if segments.min() < 0 or segments.max() >= len(features):
            raise ValueError(f"segments: ids must lie in [0, {len(features)}) (one features row each), "
                             f"got [{segments.min()}, {segments.max()}]")
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t}")
        if self._frames and t < self._frames[-1].t:
            raise ValueError(f"t: frame {frame_id} at {t} is older than the previous frame ({self._frames[-1].t})")
        if t - self._last_kept_t < self.config.min_frame_interval_s:
            return False
        if t < self._latest_t - self.config.horizon_s:  # a late frame: already out of the history
            return False
        self._last_kept_t = float(t)
        # copies: a segmenter may reuse its output buffers for the next frame; the label map in
        # the smallest integer type that holds its ids (int16 for the usual few hundred superpixels:
        # the history holds tens of frames, 0.6 MB each at 640x480 instead of 1.2)
        ids = np.int16 if len(features) <= np.iinfo(np.int16).max + 1 else np.int32
        frame = _Frame(int(frame_id), float(t), segments.astype(ids), np.array(features))
        frame.pose = self._track.interpolate(frame.t, self.config.max_pose_gap_s)
        self._frames.append(frame)
        self._latest_t = max(self._latest_t, frame.t)
        self._forget_old_frames()
        return True

    def add_state(self, state) -> list[LabelledSample]:
        """Append a pose; when the robot has moved a sweep step, label what its footprint covered."""
        t = float(state.t)
        self._track.append(t, float(state.x), float(state.y), float(state.yaw))
        self._latest_t = max(self._latest_t, t)
        self._resolve_frame_poses()
        self._forget_old_frames()
        last = self._track.last
        assert last is not None  # a pose was just appended
        t_now, pose_now = last
        if self._swept is None:
            self._swept = (t_now, pose_now)
            return []
        t_prev, pose_prev = self._swept
        moved = math.hypot(pose_now[0] - pose_prev[0], pose_now[1] - pose_prev[1])
        turned = abs(pose_now[2] - pose_prev[2])
        if moved < self.config.sweep_step_m and turned < self.config.sweep_step_rad:
            return []
        self._swept = (t_now, pose_now)
        polygon = self._swept_polygon(pose_prev, pose_now)
        return self._label(polygon, before_t=t_prev, label=TRAVERSABLE,
                           min_coverage=self.config.min_coverage)

    def label_above_horizon(self, frame_id: int) -> list[LabelledSample]:
        """Non-traversable samples of a kept frame from geometry alone: up to ``horizon_samples``
        superpixels with at least ``min_coverage`` of their pixels above the horizon (rays rising
        ``horizon_margin_deg`` or more above the plane of ``base``), drawn with a seed made from
        the frame id (deterministic). What lies there (sky, tree tops, the far side of a valley)
        is not ground the vehicle can reach from here; it teaches the learner what such things
        look like, so that the same appearance lower in the image is not taken for ground.
        Events never label there (they project ground within ``max_distance_m``), so the two
        sources do not overlap."""
        frame = self._frame(frame_id)
        n = self.config.horizon_samples
        if n == 0:
            return []
        if self._above_horizon is None:
            self._above_horizon = self.camera.above_horizon_mask(self.config.horizon_margin_deg).astype(np.uint8)
        above = np.bincount(frame.segments.ravel(), weights=self._above_horizon.ravel(), minlength=len(frame.features))
        candidates = np.flatnonzero(above >= self.config.min_coverage * frame.sizes())
        if candidates.size > n:
            rng = np.random.default_rng(frame.frame_id & 0xFFFFFFFF)
            candidates = np.sort(rng.choice(candidates, n, replace=False))
        return [LabelledSample(np.asarray(frame.features[i]), NON_TRAVERSABLE, frame.t, frame.frame_id, int(i))
                for i in candidates]

    def add_event(self, event) -> list[LabelledSample]:
        """Label the zone ahead of the robot at ``event.state`` non-traversable in earlier frames."""
        pose = (float(event.state.x), float(event.state.y), float(event.state.yaw))
        zone = base_to_world(self.config.event_zone_base(), pose)
        return self._label(zone, before_t=float(event.t), label=NON_TRAVERSABLE,
                           min_coverage=self.config.event_min_coverage)

    # -- inspection -------------------------------------------------------------------------------

    @property
    def frame_ids(self) -> list[int]:
        return [f.frame_id for f in self._frames]

    def frame_pose(self, frame_id: int) -> Pose2D | None:
        return self._frame(frame_id).pose

    def frame_segments(self, frame_id: int) -> np.ndarray:
        """``(H, W)`` superpixel ids of a frame in the history (read-only view)."""
        view = self._frame(frame_id).segments.view()
        view.flags.writeable = False
        return view

    def mask(self, frame_id: int, label: int = TRAVERSABLE) -> np.ndarray:
        """``(H, W)`` uint8: the pixels of ``frame_id`` labelled ``label`` so far (a copy)."""
        frame = self._frame(frame_id)
        if label in frame.masks:
            return frame.masks[label].copy()
        return np.zeros(frame.segments.shape, np.uint8)

    def _frame(self, frame_id: int) -> _Frame:
        for frame in self._frames:
            if frame.frame_id == frame_id:
                return frame
        raise KeyError(f"frame {frame_id} is not in the history")

    # -- internals --------------------------------------------------------------------------------

    def _resolve_frame_poses(self) -> None:
        for frame in reversed(self._frames):
            if frame.pose is not None:
                break
            if self._track.covers(frame.t):
                frame.pose = self._track.interpolate(frame.t, self.config.max_pose_gap_s)

    def _forget_old_frames(self) -> None:
        cutoff = self._latest_t - self.config.horizon_s
        while self._frames and (len(self._frames) > self.config.max_frames or self._frames[0].t < cutoff):
            self._frames.popleft()

    def _swept_polygon(self, pose_a: Pose2D, pose_b: Pose2D) -> np.ndarray:
        """``(K, 2)`` world polygon: convex hull of the footprint at two nearby poses.

        Exact for a straight step; on a curve it overestimates the true sweep by the sagitta of
        one step (about 2 mm at the default 0.2 m / 0.1 rad steps on a 1 m radius turn).
        """
        rect = self.config.footprint_base()
        corners = np.vstack([base_to_world(rect, pose_a), base_to_world(rect, pose_b)])
        centre = corners.mean(axis=0)
        hull = cv2.convexHull((corners - centre).astype(np.float32)).reshape(-1, 2)
        return hull.astype(np.float64) + centre

    def _label(
        self, polygon_world: np.ndarray, before_t: float, label: int, min_coverage: float
    ) -> list[LabelledSample]:
        """Project a world ground polygon into the eligible past frames and cover their superpixels."""
        frames = [f for f in self._frames if f.pose is not None and f.t < before_t
                  and before_t - f.t <= self.config.horizon_s]
        if not frames:
            return []
        poses = np.array([f.pose for f in frames])  # (F, 3)
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        cx, cy = self.camera.position[:2]
        camera_xy = poses[:, :2] + np.c_[cos * cx - sin * cy, sin * cx + cos * cy]
        near = np.hypot(*(polygon_world.mean(axis=0) - camera_xy).T) <= self.config.max_distance_m
        if not near.any():
            return []
        # the polygon in each frame's base: (F, K, 2)
        d = polygon_world[None] - poses[near, None, :2]
        c, s = cos[near, None], sin[near, None]
        in_base = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)
        pixel_polys = self.camera.ground_polygons_to_pixels(in_base)
        samples: list[LabelledSample] = []
        for frame, pixels in zip((f for f, ok in zip(frames, near) if ok), pixel_polys):
            if len(pixels) >= 3:
                samples.extend(self._cover(frame, pixels, label, min_coverage))
        return samples

    def _cover(self, frame: _Frame, pixels: np.ndarray, label: int, min_coverage: float) -> list[LabelledSample]:
        """Rasterise a pixel polygon into ``frame``'s mask for ``label``; emit newly covered superpixels."""
        h, w = frame.segments.shape
        x0, y0 = np.floor(pixels.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(pixels.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x0 >= x1 or y0 >= y1:
            return []
        patch = np.zeros((y1 - y0, x1 - x0), np.uint8)
        pts = np.round((pixels - [x0, y0]) * (1 << _FILL_SHIFT)).astype(np.int32)
        cv2.fillPoly(patch, [pts], 1, lineType=cv2.LINE_8, shift=_FILL_SHIFT)
        mask, counts, emitted = frame.state(label)
        window = mask[y0:y1, x0:x1]
        fresh = patch > window  # covered now, not before
        if not fresh.any():
            return []
        np.bitwise_or(window, patch, out=window)
        touched_ids = frame.segments[y0:y1, x0:x1][fresh]
        added = np.bincount(touched_ids, minlength=len(counts))
        counts += added
        touched = np.flatnonzero(added)
        ready = touched[~emitted[touched] & (counts[touched] >= min_coverage * frame.sizes()[touched])]
        emitted[ready] = True
        return [LabelledSample(np.asarray(frame.features[i]), label, frame.t, frame.frame_id, int(i)) for i in ready]
