"""The deterministic, message-driven core of the onboard loop: ``Pipeline.feed(message) -> outputs``.

One message in, the outputs it caused out; no clocks, no threads, no I/O, so a recording replays
to the same outputs and a test can feed a drive faster than real time.

What each message does:

- ``ImuSample`` / ``WheelSpeeds`` / ``GnssFix``: the EKF (``estimation.estimator``) turns it into
  ``VehicleState``s; the event detector (``estimation.events``) turns wheels and states into slip
  events; every state goes to the footprint labeller, which labels the superpixels of earlier
  frames the robot has now driven over (traversable samples).
- ``BumperState``: the event detector confirms presses; each ``TerrainEvent`` (bumper or slip)
  labels the zone ahead of the robot in earlier frames non-traversable.
- ``CameraFrame``: superpixels (``perception.superpixels``), HSV + LBP histograms
  (``perception.features``); every learner forgets what left its memory window, then classifies
  each superpixel (eq. 22 cluster labels + Bhattacharyya kNN, ``inbc.classifier``), and the scores
  are smoothed over the superpixel graph (module ``perception.smoothing``; the config key
  ``perception.smoothing`` is the neighbours' share, 0 turns it off); the frame is
  handed to the labeller for later labelling. Out comes a :class:`FrameResult`: per-superpixel
  p(traversable) per learner, the primary learner's bird's-eye grid in the base frame.
- ``FrameTruth`` (simulation only, sent right after its frame): scores that frame's map against
  the rendered ground truth (:class:`FrameMetrics`, ROC AUC per learner on superpixels, sky
  ignored).
- ``DeviceStatus``: link states. Labelling pauses (new samples are discarded, counted in
  ``stats``) while a device in ``perception.require_fresh`` is stale or disconnected, by its
  driver's word or because its last message is older than ``stale_after_s`` in message time.

Learners: one per memory horizon (the paper's 5 s and 100 s), each an INBC clusterer on the
projected features (``perception.projection.FeatureProjector``, fitted label-free on the first
``warmup_frames`` frames and then frozen, so held points and new ones share axes), a
``MemoryWindow`` keyed by INBC point ids (``expire`` -> ``INBC.remove``), and a kNN classifier
rebuilt on the held samples when they changed. A sample's memory time is the time it was
labelled (the robot learned it then), not the capture time of the frame it came from: with a 5 s
memory, ground seen 6 s before being driven over is still learned.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from drivers.messages import BumperState, CameraFrame, DeviceStatus, GnssFix, ImuSample, LinkState, WheelSpeeds
from inbc import INBC, BhattacharyyaKNN
from onboard.config import Config
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator
from estimation.events import EventDetector
from perception.features import FeatureConfig, SuperpixelFeatures, superpixel_features
from perception.position import with_position
from perception.footprint import FootprintConfig, FootprintLabeller
from perception.geometry import CameraModel
from perception.memory import LabelledSample, MemoryWindow
from perception.overlay import probability_map
from perception.projection import FeatureProjector
from estimation.slip import SlipConfig
from perception.smoothing import smooth_probabilities, superpixel_adjacency
from estimation.state import TerrainEvent, VehicleState
from perception.superpixels import segment

__all__ = ["FrameMetrics", "FrameResult", "FrameTruth", "Learner", "Pipeline", "PipelineStats", "roc_auc",
           "superpixel_truth"]

IGNORE = -1


@dataclass(frozen=True, slots=True, eq=False)
class FrameTruth:
    """Ground truth of a camera frame (simulation): ``traversable`` ``(H, W)`` int8, 1 traversable,
    0 not, -1 ignored (sky); ``environment`` the stretch of the world (T1, T2, T3)."""

    t_host: float
    frame_id: int
    traversable: np.ndarray = field(repr=False)
    environment: str = ""
    source: str = "truth"


@dataclass(eq=False)
class FrameResult:
    """What the pipeline made of one camera frame."""

    frame_id: int
    t: float
    image: np.ndarray = field(repr=False)  # (H, W, 3) uint8, the frame itself
    segments: np.ndarray = field(repr=False)  # (H, W) int32 superpixel ids
    p: dict[str, np.ndarray] = field(repr=False)  # learner -> (S,) p(traversable), NaN = unknown
    grid: np.ndarray = field(repr=False)  # (X, Y) float32 primary learner's p in the base grid, NaN = unseen
    n_held: dict[str, int] = field(default_factory=dict)  # samples in each learner's memory
    n_clusters: dict[str, int] = field(default_factory=dict)
    labelling_paused: bool = False
    process_s: float = 0.0  # wall time spent on this frame (not part of the deterministic output)

    def prob_map(self, learner: str | None = None) -> np.ndarray:
        """``(H, W)`` float32 p(traversable) of a learner (default: the primary one)."""
        name = learner or next(iter(self.p))
        return probability_map(self.segments, self.p[name])


@dataclass(eq=False)
class FrameMetrics:
    """A frame's map scored against its ground truth (superpixels, sky ignored)."""

    frame_id: int
    t: float
    environment: str
    y: np.ndarray = field(repr=False)  # (n,) int8 truth of the scored superpixels
    p: dict[str, np.ndarray] = field(repr=False)  # learner -> (n,) p(traversable)
    auc: dict[str, float | None] = field(default_factory=dict)  # scored region (near field)
    auc_full: dict[str, float | None] = field(default_factory=dict)  # whole frame, sky ignored


@dataclass
class PipelineStats:
    messages: int = 0
    frames: int = 0
    states: int = 0
    events: int = 0
    samples_traversable: int = 0
    samples_non_traversable: int = 0
    samples_discarded_stale: int = 0
    samples_above_horizon: int = 0  # of the non-traversable ones, from the horizon rule (before any discard)
    paused_frames: int = 0
    ignored: int = 0


def superpixel_truth(segments: np.ndarray, traversable: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` int8 per-superpixel truth: majority of its non-ignored pixels (ties traversable),
    ``IGNORE`` when most of its pixels are ignored (sky)."""
    counts = _truth_counts(segments, traversable, n)
    return _majority(counts)


def _truth_counts(segments: np.ndarray, traversable: np.ndarray, n: int) -> np.ndarray:
    """``(n, 3)`` int64 pixel counts per superpixel of truth -1 (ignored), 0 and 1: one
    ``bincount`` of ``3 * segment + truth + 1`` instead of one weighted pass per class."""
    seg = np.asarray(segments).ravel()
    t = np.asarray(traversable).ravel()
    if t.shape != seg.shape:
        raise ValueError(f"traversable has {t.size} pixels but segments have {seg.size}")
    if t.dtype.kind not in "iub":
        raise ValueError(f"traversable must be an integer mask (-1, 0, 1), got dtype {t.dtype}")
    if t.size and (int(t.min()) < IGNORE or int(t.max()) > 1):
        raise ValueError(f"traversable must hold -1 (ignored), 0 or 1, got {int(t.min())}..{int(t.max())}")
    code = seg.astype(np.intp) * 3
    code += t
    code += 1
    return np.bincount(code, minlength=3 * n).reshape(n, 3)


def _majority(counts: np.ndarray) -> np.ndarray:
    ignored, pos = counts[:, 0], counts[:, 2]
    total = counts.sum(1)
    valid = total - ignored
    out = np.where(pos >= 0.5 * valid, 1, 0).astype(np.int8)
    out[ignored > 0.5 * total] = IGNORE
    return out


def roc_auc(y: np.ndarray, score: np.ndarray) -> float:
    """ROC AUC of ``score`` for the binary truth ``y`` (1 positive, 0 negative), ties counted half.

    The Mann-Whitney form: the positives' mid-ranks (``scipy.stats.rankdata``), so one sort
    instead of the ROC curve ``sklearn.metrics.roc_auc_score`` builds (with its input checks,
    about 4 ms a call, it was the pipeline's largest simulation-only cost); equal to it to
    rounding (tested to 1e-12, ties included). Rank sums are exact in float64, so the only
    rounding is the final division.

    Raises:
        ValueError: when ``y`` holds other values than 0 and 1, or only one of them, or the
            shapes differ.
    """
    from scipy.stats import rankdata

    y = np.asarray(y)
    score = np.asarray(score, dtype=np.float64)
    if y.shape != score.shape or y.ndim != 1:
        raise ValueError(f"y and score must be 1-D of one length, got {y.shape} and {score.shape}")
    pos = y == 1
    n_pos = int(pos.sum())
    n_neg = int((y == 0).sum())
    if n_pos + n_neg != y.size:
        raise ValueError("y must hold 0 (negative) and 1 (positive) only")
    if n_pos == 0 or n_neg == 0:
        raise ValueError("ROC AUC needs both classes in y")
    rank_sum = float(rankdata(score)[pos].sum())
    return (rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)


def _auc(y: np.ndarray, p: np.ndarray) -> float | None:
    keep = np.isfinite(p)
    y, p = y[keep], p[keep]
    if y.size == 0 or y.min() == y.max():
        return None
    return roc_auc(y, p)


class Learner:
    """One memory horizon: INBC on projected features + MemoryWindow + Bhattacharyya kNN."""

    def __init__(self, name: str, horizon_s: float, alpha: float, k: int, prior_weight: float,
                 blocks: dict[str, slice], seed: int = 0, representation: str = "mean",
                 max_references: int = 1500, covariance_type: str = "auto", consolidate: float = 1.0) -> None:
        self.representation = representation
        self.max_references = max_references
        self.name = name
        self.memory = MemoryWindow(horizon_s)
        self.model = INBC(alpha=alpha, seed=seed, covariance_type=covariance_type, consolidate=consolidate)
        self.k, self.prior_weight, self.blocks = k, prior_weight, list(blocks.values())
        self._clf: BhattacharyyaKNN | None = None
        self._dirty = True

    def learn(self, samples: list[LabelledSample], projected: np.ndarray) -> None:
        if not samples:
            return
        self.model.partial_fit(np.asarray(projected, dtype=np.float64))
        self.memory.add(samples, keys=self.model.last_ids_)
        self._dirty = True

    def expire(self, now: float) -> None:
        gone = self.memory.expire(now)
        if len(gone):
            self.model.remove(gone)
            self._dirty = True

    def classifier(self) -> BhattacharyyaKNN | None:
        if self._dirty:
            self._dirty = False
            self._clf = None
            if len(self.memory):
                feats, labels, keys = self.memory.features, self.memory.labels, self.memory.keys
                if self.representation == "members" and len(keys) > self.max_references:
                    # evenly spaced references (deterministic) of each label: the non-traversable
                    # ones, rarer and worth more, all of them up to half the budget
                    pick = np.zeros(len(keys), bool)
                    neg, pos = np.flatnonzero(labels == 0), np.flatnonzero(labels != 0)
                    n_neg = min(len(neg), self.max_references // 2)
                    for rows, n in ((neg, n_neg), (pos, self.max_references - n_neg)):
                        if len(rows) and n > 0:
                            pick[rows[np.linspace(0, len(rows) - 1, min(n, len(rows))).astype(np.int64)]] = True
                    feats, labels, keys = feats[pick], labels[pick], keys[pick]
                else:
                    feats = np.array(feats)  # a writable copy for torch.from_numpy
                self._clf = BhattacharyyaKNN.from_inbc(
                    self.model, feats, labels, ids=keys, k=self.k,
                    representation=self.representation, weights="distance", prior_weight=self.prior_weight,
                    blocks=self.blocks)
        return self._clf

    def predict_proba(self, hist: np.ndarray) -> np.ndarray:
        clf = self.classifier()
        if clf is None:
            return np.full(len(hist), np.nan)
        return clf.predict_proba(hist)

    @property
    def n_clusters(self) -> int:
        return int(self.model.n_clusters_) if len(self.memory) else 0


class Pipeline:
    """The onboard loop's core. Build it from a :class:`~onboard.config.Config` and a camera."""

    def __init__(self, config: Config, camera: CameraModel, *, stale_after_s: float = 0.5,
                 estimator: EstimatorConfig | None = None) -> None:
        self.config = config
        self.camera = camera
        self.stale_after_s = float(stale_after_s)
        p, lc, v = config.perception, config.learner, config.vehicle
        self.features_config = FeatureConfig(lbp_interpolation=p.lbp_interpolation, color_backend=p.color_backend)
        e = config.estimator
        self.estimator = SpeedPoseEstimator(estimator or EstimatorConfig(
            track_width=v.track_m, accel_noise=e.accel_noise, gyro_noise=e.gyro_noise,
            accel_bias_walk=e.accel_bias_walk, gate_probability=e.gate_probability))
        self.events = EventDetector(SlipConfig(track_width=v.track_m))
        label_rate = min(config.camera.fps, p.label_fps) if p.label_fps > 0 else config.camera.fps
        self.labeller = FootprintLabeller(camera, FootprintConfig(
            length_m=v.length_m, width_m=v.width_m, rear_overhang_m=v.rear_overhang_m,
            min_coverage=p.min_coverage, event_min_coverage=p.min_coverage,
            max_distance_m=p.label_max_distance_m, horizon_s=p.label_horizon_s,
            # at most label_fps frames a second, with 10 % slack so that a camera at exactly that
            # rate with jittered stamps keeps every frame
            min_frame_interval_s=0.9 / p.label_fps if p.label_fps > 0 else 0.0,
            max_frames=max(10, int(p.label_horizon_s * label_rate * 1.5) + 2),
            horizon_samples=p.horizon_samples, horizon_margin_deg=p.horizon_margin_deg))
        self.position_bins = p.position_bins
        self.smoothing = p.smoothing
        blocks = self.features_config.block_slices()
        if self.position_bins:
            blocks["position"] = slice(self.features_config.dim, self.features_config.dim + self.position_bins)
        self.feature_dim = self.features_config.dim + self.position_bins  # D of the histograms learned
        self.learners = [Learner(f"{m:g}s", m, lc.alpha, lc.k, lc.prior_weight, blocks, seed=i,
                                 representation=lc.representation, max_references=lc.max_references,
                                 covariance_type=lc.covariance_type, consolidate=lc.consolidate)
                         for i, m in enumerate(lc.memories_s)]
        self.projector = FeatureProjector(lc.n_components)
        self._warmup_left = lc.warmup_frames
        self._pending: list[LabelledSample] = []  # labelled before the projector was fitted
        self.stats = PipelineStats()
        self.link: dict[str, LinkState] = {}
        self.status_log: deque[DeviceStatus] = deque(maxlen=1000)  # the link changes seen, in order
        self._last_seen: dict[str, float] = {}
        self._now = -math.inf
        self._recent: deque[FrameResult] = deque(maxlen=16)
        self.last_state: VehicleState | None = None
        self._grid_index = self._grid_lookup()
        self._restore: list[tuple] = []  # samples of a loaded model, added at the first message
        self._score_row = self._near_field_row(p.score_max_distance_m)
        self._row_of_pixel = np.repeat(np.arange(camera.height, dtype=np.float64), camera.width)

    def _near_field_row(self, distance_m: float) -> float | None:
        """Image row (centre column) of flat ground ``distance_m`` ahead of the camera; superpixels
        whose centroid lies below it are scored (None: score the whole frame)."""
        if distance_m <= 0:
            return None
        cam = self.camera.position
        pixels, valid = self.camera.ground_to_pixels(np.array([[cam[0] + distance_m, cam[1]]]))
        return float(pixels[0, 1]) if valid[0] else None

    # -- grid ---------------------------------------------------------------------------------

    def _grid_lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
        """Pixel of each grid cell centre (flat ground), computed once: the grid is a gather."""
        g = self.config.grid
        xs = np.arange(g.x_min_m + g.resolution_m / 2, g.x_max_m, g.resolution_m)
        ys = np.arange(-g.y_half_m + g.resolution_m / 2, g.y_half_m, g.resolution_m)
        xx, yy = np.meshgrid(xs, ys, indexing="ij")
        pixels, valid = self.camera.ground_to_pixels(np.c_[xx.ravel(), yy.ravel()])
        u = np.clip(np.round(pixels[:, 0]).astype(np.int64), 0, self.camera.width - 1)
        v = np.clip(np.round(pixels[:, 1]).astype(np.int64), 0, self.camera.height - 1)
        return u, v, valid, (len(xs), len(ys))

    def grid(self, prob_map: np.ndarray) -> np.ndarray:
        """``(X, Y)`` float32 bird's-eye grid in base: cell ``[i, j]`` at ``x = x_min + (i + .5) res``,
        ``y = -y_half + (j + .5) res`` (y left); NaN where the camera does not see the ground."""
        u, v, valid, shape = self._grid_index
        out = np.where(valid, prob_map[v, u], np.nan).astype(np.float32)
        return out.reshape(shape)

    def _grid_of_segments(self, segments: np.ndarray, p: np.ndarray) -> np.ndarray:
        """:meth:`grid` of ``probability_map(segments, p)``, gathering only the grid's pixels."""
        u, v, valid, shape = self._grid_index
        out = np.where(valid, np.asarray(p, dtype=np.float32)[segments[v, u]], np.nan).astype(np.float32)
        return out.reshape(shape)

    # -- staleness --------------------------------------------------------------------------------

    @property
    def labelling_paused(self) -> bool:
        for dev in self.config.perception.require_fresh:
            if self.link.get(dev) in (LinkState.STALE, LinkState.DISCONNECTED):
                return True
            seen = self._last_seen.get(dev)
            if seen is None or self._now - seen > self.stale_after_s:
                return True
        return False

    # -- the core -----------------------------------------------------------------------------------

    def check_image(self, frame: CameraFrame) -> tuple[int, int, int]:
        """Raise ``ValueError`` unless the frame's image is the calibrated camera's ``(H, W, 3)``
        uint8; returns that shape."""
        shape = (self.camera.height, self.camera.width, 3)
        if not isinstance(frame.image, np.ndarray) or frame.image.shape != shape or frame.image.dtype != np.uint8:
            got = getattr(frame.image, "shape", type(frame.image).__name__)
            raise ValueError(f"CameraFrame {frame.frame_id}: image must be {shape} uint8 (the calibrated camera's), got {got}")
        return shape

    def segment(self, image: np.ndarray) -> np.ndarray:
        """``(H, W)`` int32 superpixels of a frame's image, as :meth:`feed` makes them.

        A pure function of the image (no pipeline state; OpenCV engines are per thread), so a
        runtime may compute it ahead on another thread and hand it to ``feed(frame, segments=)``.
        """
        p = self.config.perception
        return segment(image, p.superpixel_size, iterations=p.superpixel_iterations,
                       backend=p.superpixel_backend, scale=p.superpixel_scale)

    def feed(self, message: Any, *, segments: np.ndarray | None = None) -> list[Any]:
        """Process one message; returns what it produced (``FrameResult``, ``FrameMetrics``,
        ``TerrainEvent``).

        ``segments``: for a ``CameraFrame`` only, its superpixels computed ahead by
        :meth:`segment` on this very image (the results are those of computing them here).
        """
        self.stats.messages += 1
        t = getattr(message, "t_host", None)
        if t is not None and math.isfinite(t):
            self._now = max(self._now, float(t))
            if self._restore:
                self._restore_memory(self._now)
        if isinstance(message, CameraFrame):
            return [self._on_frame(message, segments)]
        if segments is not None:
            raise ValueError(f"segments are for a CameraFrame, not a {type(message).__name__}")
        if isinstance(message, FrameTruth):
            m = self._on_truth(message)
            return [m] if m is not None else []
        if isinstance(message, DeviceStatus):
            self.link[message.device] = message.state
            self.status_log.append(message)
            return []
        if isinstance(message, (ImuSample, WheelSpeeds, GnssFix, BumperState)):
            self._last_seen[message.source] = float(message.t_host)
            states = self.estimator.feed(message) if not isinstance(message, BumperState) else []
            events = self.events.feed(message, states)
            samples: list[LabelledSample] = []
            for s in states:
                samples += self.labeller.add_state(s)
            self.stats.states += len(states)
            if states:
                self.last_state = states[-1]
            for ev in events:
                samples += self.labeller.add_event(ev)
            self.stats.events += len(events)
            self._learn(samples)
            return list(events)
        self.stats.ignored += 1
        return []

    def _learn(self, samples: list[LabelledSample]) -> None:
        if not samples:
            return
        if self.labelling_paused:
            self.stats.samples_discarded_stale += len(samples)
            return
        now = self._now
        samples = [dataclasses.replace(s, t=now) for s in samples]
        self._pending.extend(samples)
        if self._warmup_left > 0:
            self._pending = self._pending[-self.config.learner.max_pending_samples:]
            return
        batch, self._pending = self._pending, []
        n_pos = sum(s.label == 1 for s in batch)
        self.stats.samples_traversable += n_pos
        self.stats.samples_non_traversable += len(batch) - n_pos
        hist = np.stack([np.asarray(s.feature, dtype=np.float64) for s in batch])
        projected = self.projector.transform(hist)
        for learner in self.learners:
            learner.learn(batch, projected)

    def features(self, image: np.ndarray, segments: np.ndarray) -> SuperpixelFeatures:
        """What the learners see of a frame's superpixels: the colour and texture histograms, then
        (``perception.position_bins``) the image-row block; ``hist`` is ``(S, feature_dim)``."""
        with torch.inference_mode():
            feats = superpixel_features(image, segments, self.features_config)
        if self.position_bins:
            feats = with_position(feats, image.shape[0], self.position_bins)
        return feats

    def _on_frame(self, frame: CameraFrame, segments: np.ndarray | None = None) -> FrameResult:
        start = time.perf_counter()
        shape = self.check_image(frame)
        if self._recent and frame.t_host < self._recent[-1].t:
            raise ValueError(f"CameraFrame {frame.frame_id}: t_host {frame.t_host} is older than the previous frame's")
        if segments is None:
            segments = self.segment(frame.image)
        elif not (isinstance(segments, np.ndarray) and segments.shape == shape[:2] and segments.dtype == np.int32):
            got = getattr(segments, "shape", type(segments).__name__)
            raise ValueError(f"CameraFrame {frame.frame_id}: segments must be {shape[:2]} int32, got {got}")
        t = float(frame.t_host)
        hist = self.features(frame.image, segments).hist
        for learner in self.learners:
            learner.expire(t)
        probs = {lr.name: lr.predict_proba(hist) for lr in self.learners}
        if self.smoothing > 0:
            adjacency = superpixel_adjacency(segments, len(hist))
            probs = {name: smooth_probabilities(p, adjacency, self.smoothing) if np.isfinite(p).all() else p
                     for name, p in probs.items()}  # all NaN: the learner knows nothing yet
        if self.labeller.add_frame(frame.frame_id, t, segments, hist):
            above = self.labeller.label_above_horizon(frame.frame_id)
            self.stats.samples_above_horizon += len(above)
            self._learn(above)
        if self._warmup_left > 0:
            self.projector.partial_fit(hist)
            self._warmup_left -= 1
            if self._warmup_left == 0:
                self._learn([])  # nothing new; pending samples go in with the next batch
        grid = self._grid_of_segments(segments, probs[self.learners[0].name])
        paused = self.labelling_paused
        self.stats.frames += 1
        self.stats.paused_frames += int(paused)
        result = FrameResult(
            frame_id=frame.frame_id, t=t, image=frame.image, segments=segments, p=probs, grid=grid,
            n_held={lr.name: len(lr.memory) for lr in self.learners},
            n_clusters={lr.name: lr.n_clusters for lr in self.learners},
            labelling_paused=paused, process_s=time.perf_counter() - start)
        self._recent.append(result)
        return result

    def _on_truth(self, truth: FrameTruth) -> FrameMetrics | None:
        result = next((r for r in self._recent if r.frame_id == truth.frame_id), None)
        if result is None:
            self.stats.ignored += 1
            return None
        n = len(next(iter(result.p.values())))
        counts = _truth_counts(result.segments, truth.traversable, n)
        y_all = _majority(counts)
        known = y_all != IGNORE
        full = {name: _auc(y_all[known], p[known]) for name, p in result.p.items()}
        keep = known
        if self._score_row is not None:
            # centroid row of each superpixel (row sums are whole numbers: exact in any order)
            rows = np.bincount(result.segments.ravel(), weights=self._row_of_pixel, minlength=n)
            keep = known & (rows / np.maximum(counts.sum(1), 1) >= self._score_row)
        y = y_all[keep]
        ps = {name: p[keep] for name, p in result.p.items()}
        return FrameMetrics(frame_id=truth.frame_id, t=result.t, environment=truth.environment, y=y, p=ps,
                            auc={name: _auc(y, p) for name, p in ps.items()}, auc_full=full)

    # -- the model ------------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything learned, as tensors: the projector, and per learner its INBC model and the
        samples of its memory (histograms, labels, ids), so the next start classifies at once."""
        if self.projector.components_ is None:
            raise ValueError("nothing learned yet: the feature projector is not fitted")
        out = {f"projector.{k}": v for k, v in self.projector.state_dict().items()}
        for lr in self.learners:
            if not len(lr.memory):
                continue
            out.update({f"{lr.name}.inbc.{k}": v for k, v in lr.model.state_dict().items()})
            out[f"{lr.name}.memory.features"] = torch.from_numpy(np.array(lr.memory.features))
            out[f"{lr.name}.memory.labels"] = torch.from_numpy(lr.memory.labels.astype(np.int64))
            out[f"{lr.name}.memory.keys"] = torch.from_numpy(lr.memory.keys.astype(np.int64))
            out[f"{lr.name}.memory.frames"] = torch.from_numpy(lr.memory.frame_ids.astype(np.int64))
        return out

    def save_model(self, path) -> Path:
        """Write :meth:`state_dict` as one safetensors file, atomically (temporary file + rename)."""
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        save_file({k: v.contiguous() for k, v in self.state_dict().items()}, str(tmp),
                  metadata={"learners": ",".join(lr.name for lr in self.learners)})
        os.chmod(tmp, 0o644)  # safetensors creates 0600; a model is meant to be shared
        os.replace(tmp, path)
        return path

    def load_model(self, path) -> None:
        """Resume from :meth:`save_model`: the projector is fixed, each learner's memory refilled.

        Restored samples take the time of the first message fed after loading (they age out of
        the memory window from then on). Learners absent from the file start empty; a file from
        another feature layout raises ``ValueError``.
        """
        from safetensors.torch import load_file

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"model file not found: {path}")
        sd = load_file(str(path))
        proj = {k.split(".", 1)[1]: v for k, v in sd.items() if k.startswith("projector.")}
        if not proj:
            raise ValueError(f"{path}: not an onboard model (no projector)")
        projector = FeatureProjector.from_state_dict(proj)
        if projector.n_features_in_ != self.feature_dim:
            raise ValueError(f"{path}: model features have {projector.n_features_in_} bins, "
                             f"this configuration makes {self.feature_dim}")
        self.projector = projector
        self._warmup_left = 0
        self._restore = []
        for lr in self.learners:
            pre = f"{lr.name}."
            inbc_sd = {k[len(pre) + 5:]: v for k, v in sd.items() if k.startswith(pre + "inbc.")}
            if not inbc_sd:
                continue
            lr.model = INBC().load_state_dict(inbc_sd)
            feats = sd[pre + "memory.features"].numpy()
            labels = sd[pre + "memory.labels"].numpy()
            keys = sd[pre + "memory.keys"].numpy()
            frames = sd[pre + "memory.frames"].numpy()
            self._restore.append((lr, feats, labels, keys, frames))

    def _restore_memory(self, t: float) -> None:
        for lr, feats, labels, keys, frames in self._restore:
            samples = [LabelledSample(f, int(lab), t, int(fr)) for f, lab, fr in zip(feats, labels, frames)]
            lr.memory.add(samples, keys=keys)
            lr._dirty = True
        self._restore = []
