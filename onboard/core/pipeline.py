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
  each superpixel (eq. 22 cluster labels + Bhattacharyya kNN, ``inbc.classifier``), the scores
  spread over the frame's look-alike superpixels (``perception.feature_spreading``; the config key
  ``perception.spreading``, 0 turns it off), then are smoothed over the superpixel graph (module
  ``perception.smoothing``; ``perception.smoothing`` is the neighbours' share, 0 turns it off); the frame is
  handed to the labeller for later labelling. Out comes a :class:`FrameResult`: per-superpixel
  p(traversable) per learner, the primary learner's bird's-eye grid in the base frame.
- ``SegmentedFrame``: a ``CameraFrame`` with its superpixels (and optionally their features,
  adjacency and look-alikes) computed ahead; as the frame.
- ``VelocityCommand``: the event detector's velocity tracking (told to go, did not: an event).
- ``DeviceStatus``: link states. Labelling pauses (new samples are discarded, counted in
  ``stats``) while an input of ``required_inputs`` (``onboard.core.labelling_inputs``: the configured
  ones labelling uses, or ``perception.require_fresh``) is stale or disconnected: by its
  driver's word once the driver has spoken (its first message is an OK), else (a stream without
  statuses: the direct drive, a recording of messages only) because its last message is older
  than ``stale_after_s`` in message time.

Observers (``observers``, :class:`FeedObserver`) see every message with what it produced and may
add outputs of their own; the pipeline knows nothing of them. Ground-truth scoring is one
(``onboard.core.scoring.Evaluator``): where truth exists (the simulated drive, a labelled
recording) the caller attaches it, and a ``FrameTruth`` sent after its frame comes out as that
frame's ``FrameMetrics``. Without an observer that takes it, a ``FrameTruth`` is ignored.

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
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
import scipy.sparse as sp
import torch

from drivers.messages import (
    BumperState,
    CameraFrame,
    DeviceStatus,
    GnssFix,
    ImuSample,
    LinkState,
    VelocityCommand,
    WheelSpeeds,
)
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator
from estimation.events import EventDetector
from estimation.state import VehicleState
from inbc.pu_classifier import hellinger_embedding
from onboard.config.vehicle import Config
from onboard.core.fleet_prior import DEFAULT_MARGIN, FleetPrior
from onboard.core.frames import FrameResult, SegmentedFrame
from onboard.core.learner import Learner
from onboard.core.model_io import UNLABELLED
from onboard.core.scoring import near_field_row
from perception.feature_spreading import SpreadingSolver, look_alike_graph, spread_scores, spreading_solver
from perception.features import SuperpixelFeatures, superpixel_features
from perception.footprint import FootprintLabeller
from perception.geometry import CameraModel
from perception.grid import GroundGrid
from perception.memory import LabelledSample
from perception.position import with_ground_position, with_position
from perception.projection import FeatureProjector
from perception.smoothing import smooth_probabilities, superpixel_adjacency
from perception.superpixels import USUAL_ITERATIONS, Backend, fast_slic_available, segment

__all__ = ["FeedObserver", "Pipeline", "PipelineStats", "position_layout"]


class FeedObserver(Protocol):
    """Sees each message fed with the outputs it caused; returns outputs of its own (appended)."""

    def observe(self, message: Any, outputs: list[Any], /) -> list[Any]: ...


def position_layout(config: Config) -> str:
    """What a configuration's position block means, in words: a model file carries it
    (``onboard.core.persistence``), so that samples of one meaning never load as another's."""
    p = config.perception
    if not p.position_bins:
        return "none"
    if p.position_block == "row":
        return f"image row, {p.position_bins} bins"
    return f"ground distance ahead {p.position_near_m:g}-{p.position_far_m:g} m (log), {p.position_bins} bins"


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


class Pipeline:
    """The onboard loop's core. Build it from a :class:`~onboard.config.vehicle.Config` and a camera."""

    def __init__(self, config: Config, camera: CameraModel, *, stale_after_s: float = 0.5,
                 estimator: EstimatorConfig | None = None, inputs: tuple[str, ...] | None = None,
                 observers: Sequence[FeedObserver] = ()) -> None:
        """``inputs``: the input names the robot has (default: the configuration's,
        ``onboard.core.labelling_inputs.configured_inputs``); labelling waits for those it uses.
        ``observers``: see every message and its outputs (ground-truth scoring, for one)."""
        from onboard.core.labelling_inputs import configured_inputs, labelling_inputs

        self.config = config
        self.required_inputs = labelling_inputs(config, configured_inputs(config) if inputs is None else inputs)
        self.camera = camera
        self.stale_after_s = float(stale_after_s)
        p, lc = config.perception, config.learner
        # the rooms' own configs, as the configuration holds them (onboard.config.vehicle)
        self.features_config = config.features
        self.estimator = SpeedPoseEstimator(estimator or config.estimator)
        self.events = EventDetector(slip=config.slip, bumper=config.bumper_events, tracking=config.tracking)
        self.labeller = FootprintLabeller(camera, config.footprint)
        self.position_bins = p.position_bins
        self.position_layout = position_layout(config)  # what the position block means (model files carry it)
        if p.superpixel_backend == "fast-slic" and not fast_slic_available():
            raise ValueError("perception.superpixel_backend = 'fast-slic' is not installed: `make venv` installs it "
                             "(requirements-fast-slic.lock), or set superpixel_backend = 'seeds'")
        self._usual_iterations = USUAL_ITERATIONS[p.superpixel_backend]
        self.smoothing = p.smoothing
        self.spreading, self.spreading_k, self.spreading_weight = p.spreading, p.spreading_k, p.spreading_weight
        blocks = self.features_config.block_slices()
        if self.position_bins:
            blocks["position"] = slice(self.features_config.dim, self.features_config.dim + self.position_bins)
        self.feature_dim = self.features_config.dim + self.position_bins  # D of the histograms learned
        self.learners = [Learner(f"{m:g}s", m, lc, blocks, seed=i)
                         for i, m in enumerate(lc.memories_s)]
        self.projector = FeatureProjector(lc.n_components)
        self._warmup_left = lc.warmup_frames
        self._pending: list[LabelledSample] = []  # labelled before the projector was fitted
        self.stats = PipelineStats()
        self.link: dict[str, LinkState] = {}
        self.status_log: deque[DeviceStatus] = deque(maxlen=1000)  # the link changes seen, in order
        self._last_seen: dict[str, float] = {}
        self._now = -math.inf
        self._last_frame_t = -math.inf
        self.last_state: VehicleState | None = None
        g = config.grid
        self.ground_grid = GroundGrid(camera, g.x_min_m, g.x_max_m, g.y_half_m, g.resolution_m)
        self.observers: list[FeedObserver] = list(observers)
        # pu: the superpixels below the row of ground this far ahead are its unlabelled samples
        self._unlabelled_row = near_field_row(camera, lc.unlabelled_max_distance_m)
        self._restore: list[tuple] = []  # samples of a loaded model, added at the first message
        if lc.fleet_prior:
            self.set_fleet_prior(self.fleet_prior_from_file(lc.fleet_prior))

    def grid(self, prob_map: np.ndarray) -> np.ndarray:
        """``(X, Y)`` float32 bird's-eye grid of an ``(H, W)`` map (:class:`~perception.grid.GroundGrid`)."""
        return self.ground_grid.from_map(prob_map)

    # -- staleness --------------------------------------------------------------------------------

    @property
    def pause_reason(self) -> str:
        """Why labelling is paused now, "" when it is not: each input of
        ``required_inputs`` that is stale or disconnected by its driver's word, or, for a
        device whose driver has not spoken (a stream without statuses: the direct drive, messages
        fed by hand), whose last message is older than ``stale_after_s`` in message time (or never
        came). Once a driver has spoken its word decides: it judges silence in its reader's own
        time, so a late consumer or a starved process never makes a device stale."""
        why = []
        for dev in self.required_inputs:
            state = self.link.get(dev)
            if state in (LinkState.STALE, LinkState.DISCONNECTED):
                why.append(f"{dev} {state.value}")
            if state is not None:
                continue
            seen = self._last_seen.get(dev)
            if seen is None or self._now - seen > self.stale_after_s:
                why.append(f"{dev} silent")
        return ", ".join(why)

    @property
    def labelling_paused(self) -> bool:
        return bool(self.pause_reason)

    # -- the core -----------------------------------------------------------------------------------

    def check_image(self, frame: CameraFrame) -> tuple[int, int, int]:
        """Raise ``ValueError`` unless the frame's image is the calibrated camera's ``(H, W, 3)``
        uint8; returns that shape."""
        shape = (self.camera.height, self.camera.width, 3)
        if not isinstance(frame.image, np.ndarray) or frame.image.shape != shape or frame.image.dtype != np.uint8:
            got = getattr(frame.image, "shape", type(frame.image).__name__)
            hint = ""
            if isinstance(got, tuple) and len(got) == 3 and got[2] == 3:  # another size: say what to do
                from calibration.files import resize_fix

                hint = "; " + resize_fix(self.camera.info, got[1], got[0])
            raise ValueError(f"CameraFrame {frame.frame_id}: image must be {shape} uint8 (the calibrated camera's), "
                             f"got {got}{hint}")
        return shape

    def segment(self, image: np.ndarray) -> np.ndarray:
        """``(H, W)`` int32 superpixels of a frame's image, as :meth:`feed` makes them.

        A pure function of the image (no pipeline state; OpenCV engines are per thread), so a
        runtime may compute it ahead on another thread and feed a :class:`SegmentedFrame`.
        """
        p = self.config.perception
        return segment(image, p.superpixel_size, iterations=p.superpixel_iterations or self._usual_iterations,
                       backend=cast(Backend, p.superpixel_backend),  # one of BACKENDS: the config checks it
                       scale=p.superpixel_scale)

    def feed(self, message: Any) -> list[Any]:
        """Process one message; returns what it produced (``FrameResult``, ``TerrainEvent``), then
        what the observers added (``FrameMetrics`` from the evaluator). Messages that neither the
        pipeline nor an observer made anything of are counted in ``stats.ignored``."""
        self.stats.messages += 1
        t = getattr(message, "t_host", None)
        if t is not None and math.isfinite(t):
            self._now = max(self._now, float(t))
            if self._restore:
                self._restore_memory(self._now)
        handler = self._handlers.get(type(message))
        outputs: list[Any] = [] if handler is None else handler(self, message)
        for observer in self.observers:
            outputs += observer.observe(message, outputs)
        if handler is None and not outputs:
            self.stats.ignored += 1
        return outputs

    def _on_camera(self, frame: CameraFrame) -> list[Any]:
        return [self._on_frame(frame, None)]

    def _on_segmented(self, message: SegmentedFrame) -> list[Any]:
        return [self._on_frame(message.frame, message.segments, message.features, message.adjacency,
                               message.look_alikes)]

    def _on_status(self, status: DeviceStatus) -> list[Any]:
        self.link[status.device] = status.state
        self.status_log.append(status)
        return []

    def _on_sensor(self, message: ImuSample | WheelSpeeds | GnssFix | BumperState | VelocityCommand) -> list[Any]:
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

    _handlers: dict[type, Any] = {
        CameraFrame: _on_camera, SegmentedFrame: _on_segmented, DeviceStatus: _on_status,
        ImuSample: _on_sensor, WheelSpeeds: _on_sensor, GnssFix: _on_sensor, BumperState: _on_sensor,
        VelocityCommand: _on_sensor,
    }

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
        (``perception.position_bins``) the position block: the flat-ground distance ahead of each
        centroid through the camera model (``perception.position_block = "ground"``, the same for
        any camera), or its image row (``"row"``); ``hist`` is ``(S, feature_dim)``.
        A pure function of the image and superpixels, like :meth:`segment` (a runtime may compute
        it ahead on another thread and feed it in a :class:`SegmentedFrame`)."""
        with torch.inference_mode():
            feats = superpixel_features(image, segments, self.features_config)
        p = self.config.perception
        if self.position_bins and p.position_block == "ground":
            feats = with_ground_position(feats, self.camera, self.position_bins, p.position_near_m, p.position_far_m)
        elif self.position_bins:
            feats = with_position(feats, image.shape[0], self.position_bins)
        return feats

    def adjacency(self, segments: np.ndarray, n: int) -> sp.csr_matrix | None:
        """The ``(n, n)`` boundary lengths between the superpixels the map is smoothed over; None
        when smoothing is off. A pure function of the superpixels, like :meth:`features`."""
        return superpixel_adjacency(segments, n) if self.smoothing > 0 else None

    def look_alikes(self, feats: SuperpixelFeatures) -> SpreadingSolver | None:
        """The spreading over the frame's look-alike superpixels (their colour and texture blocks,
        not the position block), factorised; None when spreading is off. A pure function of the
        features, like :meth:`adjacency`."""
        if self.spreading <= 0:
            return None
        colour_texture = feats.hist[:, : self.features_config.dim]
        graph = look_alike_graph(hellinger_embedding(colour_texture, self.features_config.block_slices()),
                                 self.spreading_k)
        return spreading_solver(graph, self.spreading)

    def _spread_and_smooth(self, frame: CameraFrame, probs: dict[str, np.ndarray], feats: SuperpixelFeatures,
                           segments: np.ndarray, adjacency: sp.csr_matrix | None,
                           look_alikes: SpreadingSolver | None) -> dict[str, np.ndarray]:
        """Each learner's ``(S,)`` p spread over the look-alikes, then smoothed over the adjacency
        (either step when on); a learner that knows nothing yet (all NaN) is left as it is."""
        n = len(feats.hist)
        if self.spreading > 0:
            if look_alikes is None:
                look_alikes = self.look_alikes(feats)
            elif look_alikes.n != n:
                raise ValueError(f"CameraFrame {frame.frame_id}: look_alikes must be for {n} superpixels, "
                                 f"one per superpixel; got {look_alikes.n}")
            assert look_alikes is not None  # spreading is on
            probs = {name: spread_scores(p, look_alikes, self.spreading_weight) if np.isfinite(p).all() else p
                     for name, p in probs.items()}
        if self.smoothing > 0:
            if adjacency is None:
                adjacency = self.adjacency(segments, n)
            elif adjacency.shape != (n, n):
                raise ValueError(f"CameraFrame {frame.frame_id}: adjacency must be ({n}, {n}), "
                                 f"one row per superpixel; got {adjacency.shape}")
            probs = {name: smooth_probabilities(p, adjacency, self.smoothing) if np.isfinite(p).all() else p
                     for name, p in probs.items()}
        return probs

    def _on_frame(self, frame: CameraFrame, segments: np.ndarray | None = None,
                  feats: SuperpixelFeatures | None = None, adjacency: sp.csr_matrix | None = None,
                  look_alikes: SpreadingSolver | None = None) -> FrameResult:
        start = time.perf_counter()
        shape = self.check_image(frame)
        if frame.t_host < self._last_frame_t:
            raise ValueError(f"CameraFrame {frame.frame_id}: t_host {frame.t_host} is older than the previous frame's")
        if segments is None:
            segments = self.segment(frame.image)
        elif not (isinstance(segments, np.ndarray) and segments.shape == shape[:2] and segments.dtype == np.int32):
            got = getattr(segments, "shape", type(segments).__name__)
            raise ValueError(f"CameraFrame {frame.frame_id}: segments must be {shape[:2]} int32, got {got}")
        t = float(frame.t_host)
        if feats is None:
            feats = self.features(frame.image, segments)
        elif feats.hist.shape != (int(segments.max()) + 1, self.feature_dim):
            raise ValueError(f"CameraFrame {frame.frame_id}: features must be ({int(segments.max()) + 1}, "
                             f"{self.feature_dim}), one row per superpixel; got {tuple(feats.hist.shape)}")
        hist = feats.hist
        near = hist if self._unlabelled_row is None else hist[feats.centroids[:, 1] >= self._unlabelled_row]
        for learner in self.learners:
            learner.expire(t)
            learner.observe(t, near)  # what the pu classifier takes as unlabelled (after this frame is scored)
        probs = self._spread_and_smooth(frame, {lr.name: lr.p_traversable(hist) for lr in self.learners},
                                        feats, segments, adjacency, look_alikes)
        if self.labeller.add_frame(frame.frame_id, t, segments, hist):
            above = self.labeller.label_above_horizon(frame.frame_id)
            self.stats.samples_above_horizon += len(above)
            self._learn(above)
        if self._warmup_left > 0:
            self.projector.partial_fit(hist)
            self._warmup_left -= 1
            if self._warmup_left == 0:
                self._learn([])  # nothing new; pending samples go in with the next batch
        grid = self.ground_grid.from_segments(segments, probs[self.learners[0].name])
        why = self.pause_reason
        paused = bool(why)
        state = self.last_state
        self.stats.frames += 1
        self.stats.paused_frames += int(paused)
        result = FrameResult(
            frame_id=frame.frame_id, t=t, image=frame.image, segments=segments, p=probs, grid=grid,
            n_held={lr.name: len(lr.memory) for lr in self.learners},
            n_clusters={lr.name: lr.n_clusters for lr in self.learners},
            labelling_paused=paused, pause_reason=why,
            pose=None if state is None else (state.x, state.y, state.yaw), state=state,
            process_s=time.perf_counter() - start)
        self._last_frame_t = t
        return result

    # -- the model ------------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything learned, as tensors: the projector, and per learner its INBC model, the
        samples of its memory (histograms, labels, ids) and the unlabelled near-field rows its
        classifier learns from, so the next start classifies at once, as this one does."""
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
            unlabelled = lr.unlabelled_rows(self.feature_dim)
            if len(unlabelled):
                out[f"{lr.name}.{UNLABELLED}"] = torch.from_numpy(unlabelled)  # a fresh array
        return out

    def restore(self, projector: FeatureProjector, parts: list[tuple]) -> None:
        """Take a saved model's projector, and per learner ``(learner, model, features, labels,
        keys, frames, unlabelled)`` (``unlabelled`` may be None) to refill its memory with at the
        first message fed
        (:func:`onboard.core.persistence.load_model` checks them first)."""
        self.projector = projector
        self._warmup_left = 0
        self._restore = parts

    def set_fleet_prior(self, prior: FleetPrior) -> None:
        """Keep ``prior`` as every learner's frozen long-term memory (one kNN, a
        :class:`~onboard.core.fleet_prior.FleetPrior` each: its ``last_`` is per learner)."""
        for lr in self.learners:
            lr.prior = FleetPrior(prior.knn, prior.margin, prior.source)

    def fleet_prior_from_file(self, path: str | Path, margin: float | None = None) -> FleetPrior:
        """The fleet prior a model file makes for this pipeline's features and learner settings;
        raises ``inbc.model_file.ModelFileError`` naming the file."""
        lc = self.config.learner
        return FleetPrior.from_file(path, self.feature_dim, self.position_layout, k=lc.k, prior_weight=lc.prior_weight,
                                    blocks=self.learners[0].blocks, representation=lc.representation,
                                    max_references=lc.max_references,
                                    margin=DEFAULT_MARGIN if margin is None else margin)

    def _restore_memory(self, t: float) -> None:
        for lr, model, feats, labels, keys, frames, unlabelled in self._restore:
            samples = [LabelledSample(f, int(lab), t, int(fr)) for f, lab, fr in zip(feats, labels, frames)]
            lr.restore(model, samples, keys, unlabelled=unlabelled, t=t)
        self._restore = []
