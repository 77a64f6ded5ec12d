"""The onboard configuration: a validated TOML file (``vehicle.toml``), read with ``tomllib``.

Every section is a frozen dataclass; :func:`load_config` / :func:`config_from_dict` build them
from the TOML tables and raise ``ValueError`` naming the field (``camera.fps``) for an unknown key,
a value of the wrong type or a value out of range. Missing keys take the defaults, which are the
simulated vehicle's (so ``[sim]`` alone, or an empty file, is a valid configuration).

See ``onboard/vehicle.example.toml`` for every key with a comment.
"""
from __future__ import annotations

import math
import tomllib
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "BumperSection", "CameraSection", "CanSection", "Config", "EstimatorSection", "GnssSection", "GridSection",
    "ImuSection", "LearnerSection", "OutputSection", "PerceptionSection", "SimSection",
    "VehicleSection", "config_from_dict", "load_config",
]


def _positive(name: str, v: float) -> None:
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def _non_negative(name: str, v: float) -> None:
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class VehicleSection:
    """Body and wheels (base frame under the rear axle)."""

    length_m: float = 0.9
    width_m: float = 0.6
    rear_overhang_m: float = 0.15
    track_m: float = 0.5
    wheel_radius_m: float = 0.15
    ticks_per_rev: int = 1024

    def check(self, p: str) -> None:
        for n in ("length_m", "width_m", "track_m", "wheel_radius_m"):
            _positive(f"{p}.{n}", getattr(self, n))
        _non_negative(f"{p}.rear_overhang_m", self.rear_overhang_m)
        if self.ticks_per_rev < 1:
            raise ValueError(f"{p}.ticks_per_rev must be >= 1, got {self.ticks_per_rev}")


@dataclass(frozen=True)
class CameraSection:
    """The camera: a device index, a video file/URL or an image folder, and its calibration files.

    Empty ``camera_info`` / ``extrinsics`` take the simulated camera's (``calibration/defaults``).
    """

    source: str = "0"
    fps: float = 5.0
    camera_info: str = ""
    extrinsics: str = ""

    def check(self, p: str) -> None:
        _positive(f"{p}.fps", self.fps)
        if self.fps > 120:
            raise ValueError(f"{p}.fps must be <= 120, got {self.fps!r}")
        for n in ("camera_info", "extrinsics"):
            v = getattr(self, n)
            if v and not Path(v).is_file():
                raise ValueError(f"{p}.{n}: file not found: {v}")


@dataclass(frozen=True)
class ImuSection:
    port: str = "/dev/ttyUSB0"
    baudrate: int = 115200
    rate_hz: float = 100.0  # the rate the device is set to (the simulated one sends this)
    stale_timeout_s: float = 0.3

    def check(self, p: str) -> None:
        if not self.port:
            raise ValueError(f"{p}.port must be a non-empty path")
        if self.baudrate <= 0:
            raise ValueError(f"{p}.baudrate must be > 0, got {self.baudrate}")
        _positive(f"{p}.rate_hz", self.rate_hz)
        _positive(f"{p}.stale_timeout_s", self.stale_timeout_s)


@dataclass(frozen=True)
class GnssSection:
    enabled: bool = True
    port: str = "/dev/ttyUSB1"
    baudrate: int = 9600
    rate_hz: float = 5.0

    def check(self, p: str) -> None:
        if self.enabled and not self.port:
            raise ValueError(f"{p}.port must be a non-empty path when {p}.enabled")
        if self.baudrate <= 0:
            raise ValueError(f"{p}.baudrate must be > 0, got {self.baudrate}")
        _positive(f"{p}.rate_hz", self.rate_hz)


@dataclass(frozen=True)
class BumperSection:
    port: str = "/dev/ttyACM0"
    baudrate: int = 115200
    stale_timeout_s: float = 0.3

    def check(self, p: str) -> None:
        if not self.port:
            raise ValueError(f"{p}.port must be a non-empty path")
        if self.baudrate <= 0:
            raise ValueError(f"{p}.baudrate must be > 0, got {self.baudrate}")
        _positive(f"{p}.stale_timeout_s", self.stale_timeout_s)


@dataclass(frozen=True)
class CanSection:
    """The wheel-encoder bus; ``dbc`` empty = the reference encoder ECU's DBC."""

    interface: str = "socketcan"
    channel: str = "can0"
    dbc: str = ""
    rate_hz: float = 50.0  # the simulated ECU's frame rate
    stale_timeout_s: float = 0.2

    def check(self, p: str) -> None:
        import can

        if self.interface not in can.interfaces.VALID_INTERFACES:
            raise ValueError(f"{p}.interface {self.interface!r} is not a python-can interface")
        if not self.channel:
            raise ValueError(f"{p}.channel must be non-empty")
        if self.dbc and not Path(self.dbc).is_file():
            raise ValueError(f"{p}.dbc: file not found: {self.dbc}")
        _positive(f"{p}.rate_hz", self.rate_hz)
        _positive(f"{p}.stale_timeout_s", self.stale_timeout_s)


@dataclass(frozen=True)
class EstimatorSection:
    """The EKF's IMU noise model (``estimation.estimator.EstimatorConfig``; densities per sqrt(Hz)).

    The defaults match the simulated VN-100; a car-sized vehicle with vibration wants more
    (the estimator's own defaults, 0.3 and 0.05). Too much accel noise lets the wheel gate
    reopen within a second of a slip, and slip (eq. 21, the 1 s rule) is never detected.
    """

    accel_noise: float = 0.05
    gyro_noise: float = 0.002
    accel_bias_walk: float = 0.01
    gate_probability: float = 0.999

    def check(self, p: str) -> None:
        for n in ("accel_noise", "gyro_noise", "accel_bias_walk"):
            _positive(f"{p}.{n}", getattr(self, n))
        if not 0 < self.gate_probability < 1:
            raise ValueError(f"{p}.gate_probability must be in (0, 1), got {self.gate_probability!r}")


@dataclass(frozen=True)
class PerceptionSection:
    """Superpixels and the footprint labeller."""

    superpixel_size: int = 30
    superpixel_backend: str = "seeds"
    superpixel_iterations: int = 4
    superpixel_scale: float = 0.5  # segment at this fraction of the resolution, labels brought back
    color_backend: str = "opencv"  # HSV conversion: "opencv" (uint8, cheaper) or "kornia"
    lbp_interpolation: str = "nearest"
    label_horizon_s: float = 10.0
    label_max_distance_m: float = 8.0
    # frames per second the labeller keeps (0: every frame). Consecutive frames of a fast camera
    # see the same ground: a 30 Hz camera would label each patch in ~150 frames and multiply the
    # learners' samples (and cost) by 7 over 4 Hz for the same evidence. Every frame is classified.
    label_fps: float = 4.0
    min_coverage: float = 0.5
    # non-traversable samples per labelled frame from the superpixels above the horizon (rays
    # rising horizon_margin_deg above the vehicle's plane: not ground it can reach); 0: none
    horizon_samples: int = 2
    horizon_margin_deg: float = 5.0
    # bins of the image-row block appended to the colour and texture histograms (0: none)
    position_bins: int = 2
    # neighbours' share when each frame's p(traversable) is smoothed over the superpixel graph
    # (perception.smoothing; 0: each superpixel alone)
    smoothing: float = 0.5
    require_fresh: tuple[str, ...] = ("imu", "wheels", "bumper")
    score_max_distance_m: float = 12.0  # metrics: superpixels below the image row of ground this far (0: all)

    def check(self, p: str) -> None:
        from perception.superpixels import BACKENDS

        _non_negative(f"{p}.score_max_distance_m", self.score_max_distance_m)
        if self.superpixel_size < 4:
            raise ValueError(f"{p}.superpixel_size must be >= 4, got {self.superpixel_size}")
        if self.superpixel_backend not in BACKENDS:
            raise ValueError(f"{p}.superpixel_backend must be one of {BACKENDS}, got {self.superpixel_backend!r}")
        if self.superpixel_iterations < 1:
            raise ValueError(f"{p}.superpixel_iterations must be >= 1, got {self.superpixel_iterations}")
        if not 0 < self.superpixel_scale <= 1:
            raise ValueError(f"{p}.superpixel_scale must be in (0, 1], got {self.superpixel_scale!r}")
        if self.color_backend not in ("opencv", "kornia"):
            raise ValueError(f"{p}.color_backend must be 'opencv' or 'kornia', got {self.color_backend!r}")
        if self.lbp_interpolation not in ("nearest", "bilinear"):
            raise ValueError(f"{p}.lbp_interpolation must be 'nearest' or 'bilinear', got {self.lbp_interpolation!r}")
        _positive(f"{p}.label_horizon_s", self.label_horizon_s)
        _positive(f"{p}.label_max_distance_m", self.label_max_distance_m)
        _non_negative(f"{p}.label_fps", self.label_fps)
        if self.horizon_samples < 0:
            raise ValueError(f"{p}.horizon_samples must be >= 0, got {self.horizon_samples!r}")
        if not -90 < self.horizon_margin_deg < 90:
            raise ValueError(f"{p}.horizon_margin_deg must be in (-90, 90), got {self.horizon_margin_deg!r}")
        if not 0 <= self.position_bins <= 64:
            raise ValueError(f"{p}.position_bins must be in [0, 64], got {self.position_bins!r}")
        if not 0 <= self.smoothing < 1:
            raise ValueError(f"{p}.smoothing must be in [0, 1), got {self.smoothing!r}")
        if not 0 < self.min_coverage <= 1:
            raise ValueError(f"{p}.min_coverage must be in (0, 1], got {self.min_coverage!r}")


@dataclass(frozen=True)
class LearnerSection:
    """The learners: one INBC + Bhattacharyya kNN per memory horizon, all on the same stream.

    The first memory is the primary one (its map drives the overlay and the grid).
    """

    memories_s: tuple[float, ...] = (5.0, 100.0)
    alpha: float = 1.0
    n_components: int = 8
    warmup_frames: int = 3
    k: int = 5
    prior_weight: float = 10.0
    representation: str = "members"  # kNN references: "members" (samples, cluster-labelled) or "mean"
    max_references: int = 1500  # members: at most this many, evenly spaced per label, non-traversable ones up to half
    max_pending_samples: int = 2000  # kept while the projector warms up (oldest dropped)
    covariance_type: str = "auto"  # INBC's component model: "auto" (full/diagonal average), "full" (the paper), "diag"
    # INBC consolidates when adds + removes reach this x the held samples (0: never). 1, not INBC's
    # 0.25: in a sliding window the held set turns over all the time, and 0.25 cost 15 ms a frame
    # for no AUC (docs/onboard.md, fourth session)
    consolidate: float = 1.0
    # the long-term memory: a model file (e.g. fleet.safetensors) kept as a frozen fleet prior
    # that every learner's kNN consults where its window has no evidence; "" = none
    # (onboard.fleet_prior, docs/fleet-model.md)
    fleet_prior: str = ""

    def check(self, p: str) -> None:
        if not self.memories_s:
            raise ValueError(f"{p}.memories_s must list at least one horizon")
        for m in self.memories_s:
            _positive(f"{p}.memories_s", m)
        if len(set(self.memories_s)) != len(self.memories_s):
            raise ValueError(f"{p}.memories_s must not repeat a horizon, got {self.memories_s}")
        _positive(f"{p}.alpha", self.alpha)
        if not 1 <= self.n_components <= 50:
            raise ValueError(f"{p}.n_components must be in 1..50, got {self.n_components}")
        if self.warmup_frames < 1:
            raise ValueError(f"{p}.warmup_frames must be >= 1, got {self.warmup_frames}")
        if self.k < 1:
            raise ValueError(f"{p}.k must be >= 1, got {self.k}")
        _non_negative(f"{p}.prior_weight", self.prior_weight)
        if self.representation not in ("mean", "members"):
            raise ValueError(f"{p}.representation must be 'mean' or 'members', got {self.representation!r}")
        if self.max_references < 10:
            raise ValueError(f"{p}.max_references must be >= 10, got {self.max_references}")
        if self.max_pending_samples < 1:
            raise ValueError(f"{p}.max_pending_samples must be >= 1, got {self.max_pending_samples}")
        if self.covariance_type not in ("auto", "full", "diag"):
            raise ValueError(f"{p}.covariance_type must be 'auto', 'full' or 'diag', got {self.covariance_type!r}")
        _non_negative(f"{p}.consolidate", self.consolidate)


@dataclass(frozen=True)
class GridSection:
    """The bird's-eye traversability grid in the base frame (what a planner consumes)."""

    x_min_m: float = 0.0
    x_max_m: float = 10.0
    y_half_m: float = 5.0
    resolution_m: float = 0.1

    def check(self, p: str) -> None:
        if not self.x_max_m > self.x_min_m:
            raise ValueError(f"{p}.x_max_m must be > {p}.x_min_m")
        _positive(f"{p}.y_half_m", self.y_half_m)
        _positive(f"{p}.resolution_m", self.resolution_m)


@dataclass(frozen=True)
class OutputSection:
    directory: str = "out"
    record: bool = True
    video: bool = True
    video_every: int = 1  # write every n-th processed frame to the overlay video
    model: str = "model.safetensors"  # saved at the end, inside ``directory`` unless absolute

    def check(self, p: str) -> None:
        if not self.directory:
            raise ValueError(f"{p}.directory must be non-empty")
        if self.video_every < 1:
            raise ValueError(f"{p}.video_every must be >= 1, got {self.video_every}")


@dataclass(frozen=True)
class SimSection:
    """The simulated drive (the embedded default)."""

    env_length_m: float = 28.0
    speed_mps: float = 1.5
    camera_fps: float = 4.0
    max_duration_s: float = 170.0
    seed: int = 0
    faults: bool = True
    gnss: bool = True

    def check(self, p: str) -> None:
        if not self.env_length_m > 5:
            raise ValueError(f"{p}.env_length_m must be > 5, got {self.env_length_m!r}")
        _positive(f"{p}.speed_mps", self.speed_mps)
        _positive(f"{p}.camera_fps", self.camera_fps)
        _positive(f"{p}.max_duration_s", self.max_duration_s)


@dataclass(frozen=True)
class Config:
    vehicle: VehicleSection = field(default_factory=VehicleSection)
    camera: CameraSection = field(default_factory=CameraSection)
    imu: ImuSection = field(default_factory=ImuSection)
    gnss: GnssSection = field(default_factory=GnssSection)
    bumper: BumperSection = field(default_factory=BumperSection)
    can: CanSection = field(default_factory=CanSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    perception: PerceptionSection = field(default_factory=PerceptionSection)
    learner: LearnerSection = field(default_factory=LearnerSection)
    grid: GridSection = field(default_factory=GridSection)
    output: OutputSection = field(default_factory=OutputSection)
    sim: SimSection = field(default_factory=SimSection)

    def replace(self, **sections: Any) -> Config:
        """A copy with whole sections or ``section={"key": value}`` overrides (validated)."""
        data = to_dict(self)
        for name, value in sections.items():
            if name not in data:
                raise ValueError(f"unknown section {name!r}")
            data[name] = to_dict(value) if is_dataclass(value) else {**data[name], **value}
        return config_from_dict(data)


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """Check ``value`` against the type hint; ints are accepted for floats, lists for tuples."""
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name} must be a list, got {value!r}")
        (item, _) = typing.get_args(hint)
        return tuple(_coerce(f"{name}[{i}]", v, item) for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):  # pragma: no cover - no optional fields yet
        raise NotImplementedError(name)
    raise TypeError(f"{name}: unsupported type {hint!r}")  # pragma: no cover


def _section(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{prefix} must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            raise ValueError(f"unknown key {prefix}.{key} (known: {', '.join(sorted(known))})")
    values = {k: _coerce(f"{prefix}.{k}", v, hints[k]) for k, v in data.items()}
    section = cls(**values)
    section.check(prefix)
    return section


def config_from_dict(data: dict[str, Any]) -> Config:
    """Build and validate a :class:`Config` from nested mappings (TOML tables)."""
    if not isinstance(data, dict):
        raise ValueError(f"configuration must be a table, got {type(data).__name__}")
    hints = typing.get_type_hints(Config)
    names = {f.name for f in fields(Config)}
    for key in data:
        if key not in names:
            raise ValueError(f"unknown section [{key}] (known: {', '.join(sorted(names))})")
    return Config(**{k: _section(hints[k], v, k) for k, v in data.items()})


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    try:
        return config_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def to_dict(obj: Any) -> Any:
    """A config (or section) as plain nested dicts/lists (for printing and recording)."""
    if is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj
