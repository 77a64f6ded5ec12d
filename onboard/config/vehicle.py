"""The onboard configuration: one TOML (or YAML) file whose tables are the rooms' own dataclasses.

=================  =====================================================  ===========================
table              dataclass (the one declaration of its options)          set from other tables
=================  =====================================================  ===========================
``[vehicle]``      ``estimation.vehicle.VehicleGeometry``
``[camera]``       :class:`CameraSection`
``[calibration]``  :class:`CalibrationSection` (files of ``python -m calibration``)
``[imu]``          ``drivers.vectornav.VectorNavConfig`` or                ``protocol`` picks one
                   ``drivers.witmotion.WitMotionConfig``
``[gnss]``         ``drivers.gnss.GnssConfig`` (``enabled = false``: none)
``[bumper]``       ``drivers.bumper.BumperConfig`` (``enabled = false``: none)
``[wheels]``       ``drivers.can_wheels.CanWheelsConfig``,                 ``ticks_per_rev``,
                   ``[wheels.mapping]`` ``SignalMapping``                  ``wheel_radius_m``
``[estimator]``    ``estimation.estimator.EstimatorConfig``                ``track_width``; the IMU
                                                                           calibration
``[slip]``         ``estimation.slip.SlipConfig``                          ``track_width``
``[bumper_events]`` ``estimation.events.BumperEventConfig``
``[tracking]``     ``estimation.velocity_tracking.TrackingConfig``
``[footprint]``    ``perception.footprint.FootprintConfig``                the body, frame limits
``[features]``     ``perception.features.FeatureConfig``
``[perception]``   :class:`PerceptionSection` (superpixels, labelling)
``[learner]``, ``[grid]``, ``[output]``, ``[sim]``: the sections below; ``[runtime]``: ``RuntimeSection``
=================  =====================================================  ===========================

Constraints are declared beside each field (``metadata={"range": ..., "unit": ...}``) and read by
the one loader, :mod:`onboard.config.loader`. Missing keys take the defaults, which are the
simulated vehicle's, so an empty file is a valid configuration. Every problem is a
:class:`ConfigError` naming the file and the key. ``onboard/vehicle.example.toml`` lists every key.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from drivers.bumper import BumperConfig
from drivers.can_wheels import CanWheelsConfig
from drivers.gnss import GnssConfig
from drivers.settings import check_settings
from drivers.vectornav import VectorNavConfig
from drivers.witmotion import WitMotionConfig
from estimation.estimator import EstimatorConfig
from estimation.events import BumperEventConfig
from estimation.slip import SlipConfig
from estimation.vehicle import VehicleGeometry
from estimation.velocity_tracking import TrackingConfig
from onboard.config import legacy as config_legacy
from onboard.config.loader import ConfigError, build, dump, read_tables
from onboard.config.runtime_section import RuntimeSection
from onboard.config.sim_section import SimSection
from perception.features import FeatureConfig
from perception.footprint import FootprintConfig
from perception.superpixels import BACKENDS

__all__ = [
    "CalibrationSection", "CameraSection", "Config", "ConfigError", "DEVICES", "GridSection", "IMU_PROTOCOLS",
    "LearnerSection", "MAX_GRID_CELLS", "MAX_LABEL_FRAMES", "OutputSection", "PerceptionSection", "SimSection",
    "config_from_dict", "load_config", "to_dict",
]

#: device names a configuration may list in ``perception.require_fresh``
DEVICES = ("imu", "wheels", "bumper", "gnss", "camera", "cmd_vel")
IMU_PROTOCOLS: dict[str, type] = {"vectornav": VectorNavConfig, "witmotion": WitMotionConfig}
MAX_GRID_CELLS = 1_000_000  # the grid lookup holds ~40 bytes a cell (40 MB); the default grid is 10,000
MAX_MAP_CELLS = 4_000_000  # the world map holds 24 bytes a cell (96 MB); the default map is 1,000,000
MAX_LABEL_FRAMES = 2_000  # frames the labeller keeps (each holds its (H, W) superpixel map: 0.6 MB at 640x480)

#: memory horizons at most (each is a learner with its own memory, INBC model and kNN)
MAX_MEMORIES = 16

@dataclass(frozen=True)
class CameraSection:
    """The camera: a V4L2 device index, a video file/URL or a folder of images."""

    source: str = field(default="0", metadata={"doc": "a V4L2 device index, a video file/URL, or a folder of images"})
    fps: float = field(default=5.0, metadata={"range": (0.1, 120.0), "unit": "Hz"})
    # the camera driver's options (its own defaults; tests/test_onboard_config.py checks they agree)
    loop: bool = field(default=False, metadata={"doc": "a video file or image folder starts over at its end"})
    stale_timeout_s: float = field(default=1.0, metadata={"range": (0.01, 60.0), "unit": "s"})
    max_retries: int = field(default=5, metadata={"range": (0, 1000), "doc": "reopen attempts of a failed device"})

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True)
class CalibrationSection:
    """Files written by ``python -m calibration`` (unset: the simulated vehicle's camera, no IMU or
    wheel correction). Relative paths are from the configuration file's folder."""

    camera_info: Path | None = field(default=None, metadata={"file": True, "doc": "ROS camera_info YAML (intrinsics)"})
    extrinsics: Path | None = field(default=None, metadata={"file": True, "doc": "camera-to-base YAML"})
    imu_bias: Path | None = field(default=None, metadata={
        "file": True, "doc": "imu-bias YAML: gyro/accel bias and tilt -> estimator"})
    wheel_radius: Path | None = field(default=None, metadata={
        "file": True, "doc": "wheel-radius YAML: radius_m -> the wheel decoder"})


@dataclass(frozen=True)
class PerceptionSection:
    """Superpixels, labelling rate and the scoring region."""

    superpixel_size: int = field(default=30, metadata={"range": (4, 400), "unit": "px", "doc": "grid step s"})
    # fast-slic: the most accurate backend and the cheapest (docs/perception.md), and on the
    # simulated drive the better one (docs/onboard.md); installed by `make venv`, not by pip alone
    superpixel_backend: str = field(default="fast-slic", metadata={"choices": BACKENDS})
    superpixel_iterations: int = field(default=0, metadata={
        "range": (0, 100), "doc": "0: the backend's usual (fast-slic and SLIC 10, SEEDS 4)"})
    superpixel_scale: float = field(default=0.5, metadata={"range": (0.05, 1.0),
                                                           "doc": "segment at this fraction of the resolution"})
    # where the runtime computes the next frame's superpixels and features while the pipeline feeds
    # this one: a thread of the process, or a process of their own, sharing no interpreter lock with
    # the pipeline and the drivers (onboard.run.presegment_process; docs/onboard.md)
    presegment_worker: str = field(default="thread", metadata={
        "choices": ("thread", "process"), "doc": "the next frame's superpixels and features: a thread or a process"})
    # frames per second the labeller keeps (0: every frame). Consecutive frames of a fast camera
    # see the same ground: a 30 Hz camera would label each patch in ~150 frames and multiply the
    # learners' samples (and cost) by 7 over 4 Hz for the same evidence. Every frame is classified.
    label_fps: float = field(default=4.0, metadata={"range": (0.0, 120.0), "unit": "Hz"})
    position_bins: int = field(default=2, metadata={"range": (0, 64),
                                                    "doc": "position block next to the histograms (0: none)"})
    # what the position block bins (perception.position): "ground", the flat-ground distance ahead
    # of each superpixel's centroid through the camera model, the same for any camera; "row", the
    # centroid's image row (one camera's meaning: model files written before the ground block).
    # 1 to 8 m (as far as the footprint labels): of far bins at 20, 12, 8 and 5 m, the best on the
    # simulated drive over both robots' memories together (docs/any-robot.md)
    position_block: str = field(default="ground", metadata={
        "choices": ("ground", "row"), "doc": "the ground distance ahead (any camera) or the image row"})
    position_near_m: float = field(default=1.0, metadata={"range": (0.05, 100.0), "unit": "m",
                                                          "doc": "ground: the near bin's distance ahead"})
    position_far_m: float = field(default=8.0, metadata={
        "range": (0.1, 1000.0), "unit": "m", "doc": "ground: the far bin's (beyond it and above the horizon: far)"})
    smoothing: float = field(default=0.5, metadata={"range": (0.0, 0.99),
                                                    "doc": "neighbours' share when p is smoothed (0: off)"})
    # label spreading over the frame's look-alike superpixels (perception.feature_spreading); 0.99
    # and a weight of 0.25 raise both memories on the simulated drive (docs/onboard.md), where the
    # YCOR benchmark's 0.5 cost the 5 s memory 0.005
    spreading: float = field(default=0.99, metadata={
        "range": (0.0, 0.9999), "doc": "how far scores spread over look-alike superpixels (0: off)"})
    spreading_k: int = field(default=10, metadata={"range": (1, 200), "doc": "neighbours in the look-alike graph"})
    spreading_weight: float = field(default=0.25, metadata={"range": (0.0, 1.0),
                                                            "doc": "share of the spread seeds in the log-odds"})
    require_fresh: tuple[str, ...] = field(default=(), metadata={
        "choices": DEVICES, "doc": "labelling pauses while one is stale (empty: every configured input labelling "
                                   "uses, onboard.core.labelling_inputs)"})
    score_max_distance_m: float = field(default=12.0, metadata={"range": (0.0, 200.0), "unit": "m",
                                                                "doc": "metrics: the near field (0: all)"})

    def __post_init__(self) -> None:
        check_settings(self)
        if len(set(self.require_fresh)) != len(self.require_fresh):
            raise ValueError(f"require_fresh lists a device twice: {list(self.require_fresh)}")
        if self.position_far_m <= self.position_near_m:
            raise ValueError(f"position_far_m ({self.position_far_m:g}) must be beyond position_near_m "
                             f"({self.position_near_m:g})")


@dataclass(frozen=True)
class LearnerSection:
    """The learners: one INBC + Bhattacharyya kNN per memory horizon, all on the same stream.

    The first memory is the primary one (its map drives the overlay and the grid).
    """

    memories_s: tuple[float, ...] = field(default=(5.0, 100.0), metadata={"range": (0.5, 3600.0), "unit": "s",
                                                                          "max_items": MAX_MEMORIES})
    alpha: float = field(default=1.0, metadata={"range": (1e-3, 1e3), "doc": "Dirichlet-process concentration"})
    n_components: int = field(default=8, metadata={"range": (1, 50), "doc": "PCA dimensions INBC clusters"})
    warmup_frames: int = field(default=3, metadata={"range": (1, 1000)})
    k: int = field(default=5, metadata={"range": (1, 100), "doc": "kNN neighbours"})
    prior_weight: float = field(default=10.0, metadata={"range": (0.0, 1e4)})
    representation: str = field(default="members", metadata={"choices": ("members", "mean")})
    max_references: int = field(default=1500, metadata={"range": (10, 100_000)})
    max_pending_samples: int = field(default=2000, metadata={"range": (1, 1_000_000)})
    covariance_type: str = field(default="auto", metadata={"choices": ("auto", "full", "diag")})
    # INBC consolidates when adds + removes reach this x the held samples (0: never). 1, not INBC's
    # 0.25: in a sliding window the held set turns over all the time, and 0.25 cost time every
    # frame for no AUC (docs/onboard.md)
    consolidate: float = field(default=1.0, metadata={"range": (0.0, 100.0)})
    split_growth: float = field(default=0.25, metadata={
        "range": (0.0, 100.0), "doc": "INBC: a cluster's next split test once it has grown by this share"})
    # the classifier of each memory: "knn_pu" (the default: the kNN below and the PU learner in
    # log-odds, the kNN's weight set from the ground, inbc.blend; the one learner that leads on the
    # simulated drive and YCOR's tune frames, docs/onboard.md), "knn" (eq. 22 cluster labels +
    # Bhattacharyya kNN, the paper's) or "pu" (inbc.PULogistic on the held samples and the
    # unlabelled near-field superpixels of the memory's frames; docs/ycor-benchmarks.md)
    classifier: str = field(default="knn_pu", metadata={"choices": ("knn", "pu", "knn_pu")})
    knn_weight: float = field(default=0.5, metadata={
        "range": (0.0, 1.0),
        "doc": "knn_pu: the kNN's share of the log-odds (the PU learner's is the rest) when knn_weight_gain is 0, "
               "or while there is no unlabelled near field to set it from"})
    knn_weight_gain: float = field(default=3.0, metadata={
        "range": (0.0, 100.0),
        "doc": "knn_pu: > 0 sets the kNN's share at each PU refit to this x the share of the unlabelled near field "
               "that looks like the footprint, in [0.05, 0.95] (inbc.blend.adaptive_knn_weight); 0: knn_weight"})
    pu_c: float = field(default=0.1, metadata={"range": (1e-4, 1e4), "doc": "pu: inverse L2 penalty"})
    unlabelled_weight: float = field(default=0.5, metadata={
        "range": (0.0, 100.0), "doc": "pu: an unlabelled superpixel's weight against a labelled negative"})
    pu_refit_s: float = field(default=1.0, metadata={
        "range": (0.0, 60.0), "unit": "s",
        "doc": "pu, and knn_pu's PU learner: refit at most this often, in message time (0: whenever the labelled "
               "samples change)"})
    knn_refit_s: float = field(default=0.25, metadata={
        "range": (0.0, 60.0), "unit": "s",
        "doc": "knn, and knn_pu's blend: rebuilt at most this often, in message time (0: whenever the held samples "
               "change)"})
    unlabelled_max_distance_m: float = field(default=12.0, metadata={
        "range": (0.0, 1000.0), "unit": "m",
        "doc": "pu: unlabelled = superpixels below the row of ground this far (0: all)"})
    fleet_prior: str = field(default="", metadata={
        "doc": "the long-term memory: a model file (e.g. fleet.safetensors) kept as a frozen fleet prior that "
               "every learner's kNN consults where its window has no evidence; \"\" = none (docs/fleet-model.md)"})

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.memories_s:
            raise ValueError("memories_s must list at least one horizon")
        if len(self.memories_s) > MAX_MEMORIES:  # each is a learner: its own memory, model and kNN
            raise ValueError(f"memories_s lists {len(self.memories_s)} horizons (at most {MAX_MEMORIES})")
        if len(set(self.memories_s)) != len(self.memories_s):
            raise ValueError(f"memories_s must not repeat a horizon, got {list(self.memories_s)}")


@dataclass(frozen=True)
class GridSection:
    """The bird's-eye traversability grid in the base frame (what a planner consumes)."""

    x_min_m: float = field(default=0.0, metadata={"range": (-100.0, 100.0), "unit": "m"})
    x_max_m: float = field(default=10.0, metadata={"range": (-100.0, 200.0), "unit": "m"})
    y_half_m: float = field(default=5.0, metadata={"range": (0.1, 100.0), "unit": "m"})
    resolution_m: float = field(default=0.1, metadata={"range": (0.01, 10.0), "unit": "m"})
    # the map that remembers (onboard.core.world_map); 0.8 and full weight to 4 m: the best of
    # bench.map_memory's sweep on the simulated drive (docs/onboard.md)
    map_forgetting: float = field(default=0.8, metadata={
        "range": (0.0, 1.0), "doc": "world map: the discount of a cell's earlier evidence at a new view (0: no map)"})
    map_reference_m: float = field(default=4.0, metadata={
        "range": (0.1, 100.0), "unit": "m", "doc": "world map: full evidence weight up to this ground range"})
    map_half_extent_m: float = field(default=100.0, metadata={
        "range": (1.0, 5000.0), "unit": "m", "doc": "world map: from -this to +this around the odometry origin"})
    map_resolution_m: float = field(default=0.2, metadata={"range": (0.01, 10.0), "unit": "m"})

    @property
    def map_cells(self) -> int:  # on a side of the world map
        return math.ceil(2 * self.map_half_extent_m / self.map_resolution_m)

    @property
    def shape(self) -> tuple[int, int]:
        """``(X, Y)`` cells (as ``numpy.arange`` makes them)."""
        r = self.resolution_m
        return math.ceil((self.x_max_m - self.x_min_m - r / 2) / r), math.ceil((2 * self.y_half_m - r / 2) / r)

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.x_max_m > self.x_min_m:
            raise ValueError(f"x_max_m ({self.x_max_m}) must be > x_min_m ({self.x_min_m})")
        nx, ny = self.shape
        if nx * ny > MAX_GRID_CELLS:
            raise ValueError(f"resolution_m = {self.resolution_m:g} makes {nx} x {ny} = {nx * ny:,} cells "
                             f"(at most {MAX_GRID_CELLS:,}); raise resolution_m or shrink the extent")
        if self.map_forgetting > 0 and self.map_cells ** 2 > MAX_MAP_CELLS:
            raise ValueError(f"map_half_extent_m {self.map_half_extent_m:g} at resolution {self.map_resolution_m:g}:"
                             f" {self.map_cells ** 2:,} cells, at most {MAX_MAP_CELLS:,} (raise or shrink one)")


@dataclass(frozen=True)
class OutputSection:
    directory: str = field(default="out", metadata={"doc": "everything is written here"})
    record: bool = True  # MCAP recording (Foxglove opens it)
    video: bool = True  # overlay video
    video_every: int = field(default=1, metadata={"range": (1, 10_000), "doc": "every n-th frame to the video"})
    model: str = field(default="model.safetensors", metadata={
        "doc": "saved at the end, inside directory unless absolute"})
    checkpoint_s: float = field(default=60.0, metadata={"range": (0.0, 86_400.0), "unit": "s",
                                                        "doc": "live modes also save the model this often (0: off)"})
    record_split_mb: float = field(default=0.0, metadata={
        "range": (0.0, 1e6), "unit": "MB", "doc": "start a new recording part at this size; 0: one file"})
    record_split_s: float = field(default=0.0, metadata={
        "range": (0.0, 604_800.0), "unit": "s", "doc": "start a new recording part after this long; 0: one file"})
    record_min_free_mb: float = field(default=200.0, metadata={
        "range": (0.0, 1e7), "unit": "MB", "doc": "stop recording (and say so) below this free space"})
    record_flush_s: float = field(default=1.0, metadata={"range": (0.0, 3600.0), "unit": "s", "doc":
                                  "what a kill or a power cut loses of the recording at most: each input is on "
                                  "the disk (its chunk closed, the file fsynced) within this long of its "
                                  "arrival; 0: only when a chunk is full"})

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.directory:
            raise ValueError("directory must be non-empty")


def _label_frames(footprint_horizon_s: float, label_fps: float, camera_fps: float) -> tuple[float, int]:
    """``(min_frame_interval_s, max_frames)`` of the labeller: at most ``label_fps`` frames a second
    (10 % slack so that a camera at exactly that rate with jittered stamps keeps every frame),
    enough of them for the horizon."""
    rate = min(camera_fps, label_fps) if label_fps > 0 else camera_fps
    return (0.9 / label_fps if label_fps > 0 else 0.0), max(10, int(footprint_horizon_s * rate * 1.5) + 2)


#: derived fields: (section, field) -> the keys that set it (named in the error for a stray key)
DERIVED: dict[str, dict[str, str]] = {
    "wheels": {
        "ticks_per_rev": "vehicle.ticks_per_rev",
        "wheel_radius_m": "vehicle.wheel_radius_m (or calibration.wheel_radius)",
    },
    "bumper": {"emit_every_message": "the pipeline (it reads every message)"},
    "estimator": {"track_width": "vehicle.track_m"},
    "slip": {"track_width": "vehicle.track_m"},
    "footprint": {
        "length_m": "vehicle.length_m",
        "width_m": "vehicle.width_m",
        "rear_overhang_m": "vehicle.rear_overhang_m",
        "min_frame_interval_s": "perception.label_fps",
        "max_frames": "footprint.horizon_s and perception.label_fps",
    },
}


def _derive(v: VehicleGeometry, wheel_radius_m: float) -> dict[str, dict[str, Any]]:
    """The values of :data:`DERIVED` (the labeller's frame limits are set after its table is read:
    they depend on its ``horizon_s``, so placeholders here)."""
    return {
        "wheels": {"ticks_per_rev": float(v.ticks_per_rev), "wheel_radius_m": wheel_radius_m},
        "bumper": {"emit_every_message": True},
        "estimator": {"track_width": v.track_m},
        "slip": {"track_width": v.track_m},
        "footprint": {"length_m": v.length_m, "width_m": v.width_m, "rear_overhang_m": v.rear_overhang_m,
                      "min_frame_interval_s": 0.0, "max_frames": 1},
    }


def _default_footprint() -> FootprintConfig:
    interval, frames = _label_frames(FootprintConfig().horizon_s, PerceptionSection().label_fps, CameraSection().fps)
    return FootprintConfig(min_frame_interval_s=interval, max_frames=frames)


@dataclass(frozen=True)
class Config:
    """Every section (see the module docstring); build from a file with :func:`load_config`."""

    vehicle: VehicleGeometry = field(default_factory=VehicleGeometry)
    camera: CameraSection = field(default_factory=CameraSection)
    calibration: CalibrationSection = field(default_factory=CalibrationSection)
    imu: VectorNavConfig | WitMotionConfig = field(default_factory=lambda: VectorNavConfig(port="/dev/ttyUSB0"),
                                                   metadata={"tag": "protocol", "variants": IMU_PROTOCOLS})
    gnss: GnssConfig | None = field(default_factory=lambda: GnssConfig(port="/dev/ttyUSB1"),
                                    metadata={"switch": "enabled"})
    bumper: BumperConfig | None = field(
        default_factory=lambda: BumperConfig(port="/dev/ttyACM0", emit_every_message=True),
        metadata={"switch": "enabled"},
    )
    wheels: CanWheelsConfig = field(default_factory=lambda: CanWheelsConfig(
        ticks_per_rev=float(VehicleGeometry().ticks_per_rev), wheel_radius_m=VehicleGeometry().wheel_radius_m))
    estimator: EstimatorConfig = field(default_factory=lambda: EstimatorConfig.small_robot(
        track_width=VehicleGeometry().track_m))
    slip: SlipConfig = field(default_factory=lambda: SlipConfig(track_width=VehicleGeometry().track_m))
    bumper_events: BumperEventConfig = field(default_factory=BumperEventConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    footprint: FootprintConfig = field(default_factory=_default_footprint)
    features: FeatureConfig = field(default_factory=FeatureConfig.realtime)
    perception: PerceptionSection = field(default_factory=PerceptionSection)
    learner: LearnerSection = field(default_factory=LearnerSection)
    grid: GridSection = field(default_factory=GridSection)
    output: OutputSection = field(default_factory=OutputSection)
    sim: SimSection = field(default_factory=SimSection)
    runtime: RuntimeSection = field(default_factory=RuntimeSection)
    #: ``[estimator]`` as written, before ``calibration.imu_bias`` was applied (what :func:`to_dict`
    #: records, so that a recorded configuration loads to the same one)
    estimator_table: Mapping[str, Any] | None = field(default=None, compare=False, repr=False,
                                                      metadata={"toml": False})

    def replace(self, **sections: Any) -> Config:
        """A copy with whole sections or ``section={"key": value}`` overrides (validated)."""
        data = to_dict(self)
        for name, value in sections.items():
            if name not in data:
                raise ConfigError(f"unknown section [{name}] (known: {', '.join(sorted(data))})")
            tag = Config.__dataclass_fields__[name].metadata.get("tag")
            if dataclasses.is_dataclass(value) or value is None:
                data[name] = _section_dump(name, value)
            elif tag in value and value[tag] != data[name].get(tag):
                data[name] = dict(value)  # another variant (e.g. IMU protocol): its own defaults
            else:
                data[name] = {**data[name], **value}
        return config_from_dict(data)


SECTIONS = tuple(f.name for f in fields(Config) if f.metadata.get("toml", True))


def _section_dump(name: str, value: Any) -> Any:
    meta = Config.__dataclass_fields__[name].metadata
    if "switch" in meta and value is None:
        return {meta["switch"]: False}
    out = dump(value, skip=frozenset(DERIVED.get(name, ())))
    if "switch" in meta:
        out = {meta["switch"]: True, **out}
    if "variants" in meta:
        tag = next(k for k, cls in meta["variants"].items() if type(value) is cls)
        out = {meta["tag"]: tag, **out}
    return out


def to_dict(cfg: Config) -> dict[str, Any]:
    """A configuration as the plain tables :func:`config_from_dict` reads (for recording); the
    calibration files are named, not their applied numbers."""
    out = {name: _section_dump(name, getattr(cfg, name)) for name in SECTIONS}
    if cfg.calibration.imu_bias is not None and cfg.estimator_table is not None:
        out["estimator"] = dict(cfg.estimator_table)
    return out


def _build_section(name: str, table: Any, derived: Mapping[str, Any], ctx: Mapping[str, Any]) -> Any:
    f = Config.__dataclass_fields__[name]
    assert callable(f.default_factory)  # every section has a default factory
    default = f.default_factory()
    if not isinstance(table, Mapping):
        raise ConfigError(f"{name}: must be a table, got {table!r}")
    meta = f.metadata
    if "switch" in meta:
        table = dict(table)
        enabled = table.pop(meta["switch"], True)
        if not isinstance(enabled, bool):
            raise ConfigError(f"{name}.{meta['switch']}: must be true or false, got {enabled!r}")
        if not enabled:
            return None
    base = default
    if "variants" in meta:
        table = dict(table)
        tag = table.pop(meta["tag"], next(k for k, c in meta["variants"].items() if type(default) is c))
        cls = meta["variants"].get(tag) if isinstance(tag, str) else None
        if cls is None:
            raise ConfigError(
                f"{name}.{meta['tag']}: must be one of {', '.join(map(repr, meta['variants']))}, got {tag!r}"
            )
        if type(default) is not cls:
            base = cls(port=default.port)
    ctx = {**ctx, "derived_from": {(name, k): v for k, v in DERIVED.get(name, {}).items()}}
    return build(type(base), table, name, base=base, derived=derived, ctx=ctx)


def config_from_dict(data: Mapping[str, Any], *, base_dir: str | Path | None = None,
                     legacy: bool = False) -> Config:
    """Build and validate a :class:`Config` from nested mappings (the file's tables); relative
    calibration and DBC paths are taken from ``base_dir``. ``legacy``: keys of earlier layouts
    (a recording's configuration) are read at their new place (``onboard.config.legacy``);
    otherwise such a key is refused with the key it moved to."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"configuration must be a table, got {type(data).__name__}")
    data = config_legacy.rename_tables(data, warn=not legacy)
    if legacy:
        data = config_legacy.upgrade(data)
    for table, section in data.items():
        for key in section if isinstance(section, Mapping) else ():
            if (new := config_legacy.moved_to(f"{table}.{key}")) is not None:
                raise ConfigError(f"{table}.{key}: moved to {new}")
    for key in data:
        if key not in SECTIONS:
            raise ConfigError(f"unknown section [{key}] (known: {', '.join(SECTIONS)})")
    ctx = {"base_dir": base_dir}
    plain = {n: _build_section(n, data.get(n, {}), {}, ctx)
             for n in ("vehicle", "camera", "calibration", "perception")}
    wheel_radius = plain["vehicle"].wheel_radius_m
    if plain["calibration"].wheel_radius is not None:
        wheel_radius = _wheel_radius(plain["calibration"].wheel_radius, plain["vehicle"])
    derived = _derive(plain["vehicle"], wheel_radius)
    sections = dict(plain)
    for name in SECTIONS:
        if name not in sections:
            sections[name] = _build_section(name, data.get(name, {}), derived.get(name, {}), ctx)
    sections["footprint"] = _with_label_frames(sections["footprint"], sections["perception"], sections["camera"])
    estimator_table: Mapping[str, Any] | None = None
    if sections["calibration"].imu_bias is not None:
        estimator_table = _section_dump("estimator", sections["estimator"])
        sections["estimator"] = _apply_imu_calibration(sections["estimator"], sections["calibration"].imu_bias)
    _check_devices(sections)
    _check_can(sections["wheels"])
    return Config(**sections, estimator_table=estimator_table)


def _with_label_frames(fp: FootprintConfig, p: PerceptionSection, camera: CameraSection) -> FootprintConfig:
    interval, frames = _label_frames(fp.horizon_s, p.label_fps, camera.fps)
    if frames > MAX_LABEL_FRAMES:
        raise ConfigError(f"footprint.horizon_s = {fp.horizon_s:g} s at perception.label_fps / camera.fps "
                          f"keeps {frames:,} frames (at most {MAX_LABEL_FRAMES:,}); lower one of them")
    return dataclasses.replace(fp, min_frame_interval_s=interval, max_frames=frames)


def _check_devices(s: Mapping[str, Any]) -> None:
    absent = {name for name in ("gnss", "bumper") if s[name] is None}
    for dev in s["perception"].require_fresh:
        if dev in absent:
            raise ConfigError(f"perception.require_fresh: {dev!r} is listed but [{dev}] enabled = false "
                              "(labelling would pause for the whole run)")
    if s["estimator"].world_frame == "enu" and "gnss" in absent:  # nothing would anchor it
        raise ConfigError("estimator.world_frame: 'enu' needs GNSS fixes, but [gnss] enabled = false "
                          "(set world_frame = 'odom', or enable [gnss])")


def _wheel_radius(path: Path, vehicle: VehicleGeometry) -> float:
    from calibration.files import load_wheel_calibration

    try:
        calib = load_wheel_calibration(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"calibration.wheel_radius: {_one_line(exc)}") from None
    if not math.isclose(calib.ticks_per_rev, vehicle.ticks_per_rev):
        raise ConfigError(f"calibration.wheel_radius: {path} was measured with ticks_per_rev = "
                          f"{calib.ticks_per_rev:g} but vehicle.ticks_per_rev = {vehicle.ticks_per_rev}")
    lo, hi = VehicleGeometry.__dataclass_fields__["wheel_radius_m"].metadata["range"]
    if not lo <= calib.radius_m <= hi:
        raise ConfigError(f"calibration.wheel_radius: radius_m = {calib.radius_m:g} m is outside [{lo:g}, {hi:g}] m")
    return float(calib.radius_m)


def _apply_imu_calibration(est: EstimatorConfig, path: Path) -> EstimatorConfig:
    """The IMU levelled by its measured tilt and its biases as the filter's starting biases.

    The file's biases and tilt are in the IMU's axes after ``imu_to_base`` (forward-left-up), so
    the rotation sensor -> base becomes ``R_level @ imu_to_base`` with ``R_level = Ry(pitch) Rx(roll)``
    (the tilt that gravity showed while the vehicle stood on level ground).
    """
    import numpy as np
    from scipy.spatial.transform import Rotation

    from calibration.files import load_imu_calibration

    try:
        calib = load_imu_calibration(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"calibration.imu_bias: {_one_line(exc)}") from None
    level = Rotation.from_euler("xyz", [calib.roll_deg, calib.pitch_deg, 0.0], degrees=True).as_matrix()
    rot = level @ np.asarray(est.imu_to_base, dtype=float)
    gyro, accel = level @ calib.gyro_bias, level @ calib.accel_bias
    try:
        return dataclasses.replace(est, imu_to_base=tuple((float(a), float(b), float(c)) for a, b, c in rot),
                                   initial_gyro_bias=float(gyro[2]), initial_accel_bias=float(accel[0]))
    except ValueError as exc:
        raise ConfigError(f"calibration.imu_bias: {path}: {_one_line(exc)}") from None


@functools.lru_cache(maxsize=16)
def _dbc_problem(path: str, strict: bool, mtime: float, mapping: Any, encoder_message: str) -> str | None:
    """Why the wheel decoder could not start from this DBC and mapping (None: it can)."""
    from drivers.can_protocol import load_dbc
    from drivers.can_wheels import CanDriverStats, EncoderFrameDecoder, MappedSpeedDecoder

    try:
        db = load_dbc(path, strict=strict)
    except Exception as exc:  # cantools raises many kinds (ParseError, overlapping signals, ...)
        hint = "; production DBCs often overlap signals: set wheels.strict = false" if strict else ""
        return f"wheels.dbc: {path}: {_one_line(exc)}{hint}"
    cfg = CanWheelsConfig(dbc=path, dbc_strict=strict, mapping=mapping, encoder_message=encoder_message)
    try:
        (MappedSpeedDecoder if mapping is not None else EncoderFrameDecoder)(cfg, CanDriverStats(), db)
    except ValueError as exc:
        where = "wheels.mapping" if mapping is not None else "wheels.encoder_message"
        fix = "" if mapping is not None else "; for a vehicle DBC add a [wheels.mapping] table"
        return f"{where}: {_one_line(exc)}{fix}"
    return None


def _check_can(c: CanWheelsConfig) -> None:
    path = Path(c.dbc)
    problem = _dbc_problem(str(path), c.dbc_strict, path.stat().st_mtime, c.mapping, c.encoder_message)
    if problem:
        raise ConfigError(problem)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML (or ``.yaml``/``.yml``) configuration file; :class:`ConfigError`
    with one line ``<file>: <key>: <problem>`` for anything wrong."""
    path = Path(path)
    data = read_tables(path)
    try:
        return config_from_dict(data, base_dir=path.resolve().parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
