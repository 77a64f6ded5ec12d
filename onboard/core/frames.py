"""What flows through the feed besides the drivers' messages: a frame with its superpixels computed
ahead (:class:`SegmentedFrame`), what the pipeline made of a frame (:class:`FrameResult`), and,
in simulation and labelled replays, a frame's ground truth and its score (:class:`FrameTruth`,
:class:`FrameMetrics`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from drivers.messages import CameraFrame
from estimation.state import VehicleState
from perception.feature_spreading import SpreadingSolver
from perception.features import SuperpixelFeatures
from perception.overlay import probability_map

__all__ = ["IGNORE", "FrameMetrics", "FrameResult", "FrameTruth", "SegmentedFrame"]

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
class FrameMetrics:
    """A frame's map scored against its ground truth (superpixels, sky ignored)."""

    frame_id: int
    t: float
    environment: str
    y: np.ndarray = field(repr=False)  # (n,) int8 truth of the scored superpixels
    p: dict[str, np.ndarray] = field(repr=False)  # learner -> (n,) p(traversable)
    auc: dict[str, float | None] = field(default_factory=dict)  # scored region (near field)
    auc_full: dict[str, float | None] = field(default_factory=dict)  # whole frame, sky ignored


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
    pause_reason: str = ""  # why labelling is paused (the required inputs stale or silent), "" when not
    pose: tuple[float, float, float] | None = (
        None  # the vehicle's (x, y, yaw) in odom at the frame; None before any state
    )
    state: VehicleState | None = None  # the estimator's whole state at the frame (speed, covariance); None before any
    process_s: float = 0.0  # wall time spent on this frame (not part of the deterministic output)

    def prob_map(self, learner: str | None = None) -> np.ndarray:
        """``(H, W)`` float32 p(traversable) of a learner (default: the primary one)."""
        name = learner or next(iter(self.p))
        return probability_map(self.segments, self.p[name])


@dataclass(frozen=True, slots=True, eq=False)
class SegmentedFrame:
    """A camera frame with its superpixels computed ahead (by :meth:`Pipeline.segment` on this
    very image, e.g. on a worker thread) and, optionally, their features (by
    :meth:`Pipeline.features` on the same image and superpixels), their adjacency (by
    :meth:`Pipeline.adjacency`) and the spreading over their look-alikes (by
    :meth:`Pipeline.look_alikes`); fed like the frame, with the same results."""

    frame: CameraFrame
    segments: np.ndarray = field(repr=False)  # (H, W) int32
    features: SuperpixelFeatures | None = field(default=None, repr=False)
    adjacency: sp.csr_matrix | None = field(default=None, repr=False)  # (S, S), with smoothing on
    look_alikes: SpreadingSolver | None = field(default=None, repr=False)  # for S superpixels, with spreading on

    @property
    def t_host(self) -> float:
        return self.frame.t_host
