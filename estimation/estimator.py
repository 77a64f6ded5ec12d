"""Planar pose-and-speed estimator: an extended Kalman filter (filterpy) on IMU, wheels and GNSS.

State (``estimation.state.STATE_ORDER``)::

    x = [x, y, yaw, speed, accel_bias, gyro_bias]      (m, m, rad, m/s, m/s^2, rad/s)

Prediction (driven by the IMU, zero-order hold on the latest sample, sub-stepped to ``max_dt``)::

    a = a_x,meas - accel_bias        w = w_z,meas - gyro_bias
    x' = x + v cos(yaw) dt     y' = y + v sin(yaw) dt     yaw' = yaw + w dt     v' = v + a dt
    biases: random walks

``accel_bias`` absorbs the IMU's own bias *and* the gravity component from road pitch and mount
misalignment (a slowly varying term the forward accelerometer cannot tell apart from a bias), so
its random walk is sized for grade changes, not for the sensor's bias stability.

Updates:

* wheel ``i`` (one scalar update per wheel, ``wheel_mps = r * omega``)::

      h_i = v + side_i * (w_z,meas - gyro_bias) * track_width / 2     side: left -1, right +1

  (the gyro-bias column of ``H`` is used only with ``wheel_yaw_aiding``: a 0.3 % left/right
  radius mismatch already reads as a few mrad/s of yaw rate, comparable to a MEMS gyro bias),
  applied only when its innovation passes a chi-square gate: ``d^2 = y' S^-1 y`` (filterpy's
  ``y`` and ``S``) must stay below ``chi2.ppf(gate_probability, 1)``; a slipping (spinning)
  wheel gives a large ``d^2`` and is rejected, so it cannot drag the speed estimate. If every
  wheel has been rejected for ``gate_reset_s`` the filter has lost track: the speed variance is
  opened to the disagreement and that reading is applied ungated (``stats.gate_resets``).
* GNSS speed over ground: ``h = |v|``; GNSS position (``world_frame="enu"`` only): ``h = (x, y)``
  in a local tangent plane (``lla_to_local``); GNSS course (enu only, above
  ``gnss_min_course_speed``): ``h = yaw`` with ``yaw = pi/2 - course``, wrapped residual.

Why the gate is applied by snapshot/restore: filterpy's ``update`` writes the posterior at once and
exposes ``y``, ``S`` and ``SI`` afterwards, so the filter keeps a copy of ``x, P`` and puts it back
when the Mahalanobis distance fails the gate (the gated-out update costs one 6x6 copy).
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from drivers.messages import GnssFix, ImuSample, WheelSpeeds
from drivers.settings import check_settings
from estimation.state import STATE_ORDER, VehicleState

IX, IY, IYAW, IV, IBA, IBG = range(6)
WHEEL_SIDE = (-1.0, 1.0, -1.0, 1.0)  # fl, fr, rl, rr: left wheels are inside a CCW turn
WHEEL_NAMES = ("fl", "fr", "rl", "rr")

# WGS84, for the local tangent plane.
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def lla_to_local(lat: float, lon: float, lat0: float, lon0: float) -> tuple[float, float]:
    """East and north metres of ``(lat, lon)`` from the origin ``(lat0, lon0)`` (degrees).

    A local tangent plane by the WGS84 radii of curvature at the origin (meridional ``M`` and
    prime vertical ``N``): good to centimetres within a few kilometres, which is the range of a
    robot's drive; written out because it is two lines and avoids a geodesy dependency.
    """
    phi0 = math.radians(lat0)
    s2 = math.sin(phi0) ** 2
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * s2)
    m = _WGS84_A * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2) ** 1.5
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
    return math.radians(dlon) * n * math.cos(phi0), math.radians(lat - lat0) * m


def wrap_angle(a: float) -> float:
    """Angle in ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise model and behaviour of ``SpeedPoseEstimator``; every field is validated.

    Noise densities are continuous-time (per sqrt(Hz) / sqrt(s)) so they do not depend on the IMU
    rate. The defaults were chosen for a car-sized IMU on a vehicle and checked on the RAV4 drive
    (see docs/estimation.md).
    """

    # ranges: what a physical IMU, wheel or GNSS receiver can mean (drivers.settings checks them)
    accel_noise: float = field(default=0.3, metadata={"range": (1e-4, 10.0), "unit": "(m/s^2)/sqrt(Hz)",
                                                      "doc": "forward accel white noise incl. vibration"})
    gyro_noise: float = field(default=0.002, metadata={"range": (1e-5, 1.0), "unit": "(rad/s)/sqrt(Hz)"})
    accel_bias_walk: float = field(default=0.05, metadata={"range": (1e-5, 10.0), "unit": "(m/s^2)/sqrt(s)",
                                                           "doc": "bias + road grade changes"})
    gyro_bias_walk: float = field(default=2e-4, metadata={"range": (1e-7, 1.0), "unit": "(rad/s)/sqrt(s)"})
    position_noise: float = field(default=0.05, metadata={"range": (1e-4, 10.0), "unit": "m/sqrt(s)",
                                                          "doc": "lateral slip and model error in x, y"})
    wheel_speed_std: float = field(default=0.05, metadata={"range": (1e-4, 10.0), "unit": "m/s",
                                                           "doc": "per reading (quantisation, bumps)"})
    wheel_speed_rel_std: float = field(default=0.005, metadata={"range": (0.0, 1.0),
                                                                "doc": "fraction of |wheel speed| (radius mismatch)"})
    track_width: float = field(default=0.5, metadata={"range": (0.0, 5.0), "unit": "m"})
    wheel_yaw_aiding: bool = False  # True: left/right wheel difference also estimates gyro bias
    gate_probability: float = field(default=0.999, metadata={
        "range": (0.5, 0.999999), "doc": "chi-square gate on each wheel's innovation (1 dof)"})
    wheel_gate: bool = True  # False: every wheel reading updates (for comparison only)
    wheel_updates: bool = True  # False: IMU (and GNSS) only; wheels still initialise speed
    gate_reset_s: float = field(default=3.0, metadata={
        "range": (0.1, 600.0), "unit": "s", "doc": "all wheels rejected this long -> next reading resets the speed"})
    gnss_speed_std: float = field(default=0.15, metadata={"range": (1e-3, 100.0), "unit": "m/s"})
    gnss_position_std: float = field(default=2.5, metadata={"range": (1e-3, 1000.0), "unit": "m",
                                                            "doc": "at hdop 1 (scaled by hdop when given)"})
    gnss_course_std_deg: float = field(default=5.0, metadata={"range": (1e-3, 180.0), "unit": "deg"})
    gnss_min_course_speed: float = field(default=1.5, metadata={"range": (0.0, 100.0), "unit": "m/s",
                                                                "doc": "course over ground is noise below this"})
    world_frame: str = field(default="odom", metadata={"choices": ("odom", "enu"),
                                                       "doc": "odom: start at (0, 0, yaw 0); enu: GNSS east/north"})
    initial_speed: float | None = field(default=None, metadata={
        "range": (-100.0, 100.0), "unit": "m/s", "doc": "unset: the first wheel (or GNSS) speed initialises"})
    initial_speed_std: float = field(default=0.3, metadata={"range": (1e-3, 100.0), "unit": "m/s"})
    initial_accel_bias: float = field(default=0.0, metadata={"range": (-10.0, 10.0), "unit": "m/s^2"})
    initial_accel_bias_std: float = field(default=1.0, metadata={"range": (1e-4, 10.0), "unit": "m/s^2",
                                                                 "doc": "up to ~6 deg of pitch"})
    initial_gyro_bias: float = field(default=0.0, metadata={"range": (-1.0, 1.0), "unit": "rad/s",
                                                            "doc": "about base z (an imu_bias calibration sets it)"})
    initial_gyro_bias_std: float = field(default=0.01, metadata={"range": (1e-6, 1.0), "unit": "rad/s"})
    imu_to_base: tuple[tuple[float, float, float], ...] = field(
        default=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        metadata={"range": (-1.0, 1.0), "doc": "rotation sensor -> base (rows); an imu_bias calibration levels it"})
    imu_timeout_s: float = field(default=0.2, metadata={
        "range": (1e-3, 10.0), "unit": "s", "doc": "older IMU input: predict with zero accel/rate and stale noise"})
    stale_accel_noise: float = field(default=2.0, metadata={"range": (1e-3, 100.0), "unit": "(m/s^2)/sqrt(Hz)"})
    stale_gyro_noise: float = field(default=0.2, metadata={"range": (1e-4, 10.0), "unit": "(rad/s)/sqrt(Hz)"})
    max_lag_s: float = field(default=0.05, metadata={
        "range": (0.0, 10.0), "unit": "s",
        "doc": "late messages within this are applied at the filter time; older dropped"})
    max_dt: float = field(default=0.02, metadata={"range": (1e-4, 1.0), "unit": "s", "doc": "prediction sub-step"})
    max_gap_s: float = field(default=5.0, metadata={
        "range": (0.01, 3600.0), "unit": "s", "doc": "a longer silence is not integrated: pose kept, variances opened"})

    @classmethod
    def small_robot(cls, **overrides: Any) -> EstimatorConfig:
        """The simulated VN-100 on a 0.9 m robot (the onboard default): less accel noise and bias
        walk than a car's defaults. Too much accel noise lets the wheel gate reopen within a
        second of a slip, and slip (eq. 21, the 1 s rule) is never detected."""
        return cls(**{"accel_noise": 0.05, "accel_bias_walk": 0.01, **overrides})

    def __post_init__(self) -> None:
        check_settings(self)
        rot = np.asarray(self.imu_to_base, dtype=float)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ValueError("EstimatorConfig.imu_to_base must be a 3x3 rotation matrix (sensor -> base)")

    @property
    def gate_threshold(self) -> float:
        """Chi-square threshold on a wheel innovation's squared Mahalanobis distance."""
        return float(chi2.ppf(self.gate_probability, df=1))

    def replace(self, **changes: object) -> EstimatorConfig:
        """A copy with ``changes`` (validated)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise ValueError(f"EstimatorConfig has no field(s) {sorted(unknown)}")
        values.update(changes)
        return EstimatorConfig(**values)


class _PlanarEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear unicycle motion model as ``predict_x``."""

    dt: float = 0.0

    def predict_x(self, u: np.ndarray) -> None:  # u: (accel, yaw rate); filterpy always passes it
        a_meas, w_meas = float(u[0]), float(u[1])
        x = self.x
        yaw, v = x[IYAW, 0], x[IV, 0]
        x[IX, 0] += v * math.cos(yaw) * self.dt
        x[IY, 0] += v * math.sin(yaw) * self.dt
        x[IYAW, 0] = wrap_angle(yaw + (w_meas - x[IBG, 0]) * self.dt)
        x[IV, 0] = v + (a_meas - x[IBA, 0]) * self.dt


@dataclass
class EstimatorStats:
    """Counters a caller can log: what the estimator did with the messages it was fed."""

    predictions: int = 0
    wheel_accepted: int = 0
    wheel_rejected: int = 0
    gate_resets: int = 0
    gnss_updates: int = 0
    dropped_late: int = 0
    dropped_duplicate: int = 0
    dropped_invalid: int = 0
    stale_imu_steps: int = 0
    time_jumps: int = 0
    wheel_rejected_per_wheel: list[int] = field(default_factory=lambda: [0, 0, 0, 0])


class SpeedPoseEstimator:
    """Streaming EKF: ``feed(message) -> list[VehicleState]`` (one state per processed message).

    Messages are ``ImuSample``, ``WheelSpeeds`` and ``GnssFix`` (others are ignored and return
    ``[]``); time is ``t_host``. Nothing is emitted until the speed is initialised (from
    ``config.initial_speed``, or the first wheel reading or GNSS speed). Messages older than the
    filter time by more than ``max_lag_s`` are dropped (counted in ``stats``), slightly late ones
    (behind another stream) are applied at the filter time; within one stream (message type and
    ``source``) time must increase: an exact repeat is dropped as a duplicate, an older or
    same-time reading as late.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config if config is not None else EstimatorConfig()
        self._rot = np.asarray(self.config.imu_to_base, dtype=float)
        self._gate = self.config.gate_threshold
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget everything (the next message starts a new track)."""
        self._kf: _PlanarEKF | None = None
        self._t: float | None = None
        self._u = np.zeros(2)  # held (a_x, w_z) in base frame
        self._t_u: float | None = None  # time of the held IMU input
        self._last_by_stream: dict[tuple[type, str], ImuSample | WheelSpeeds | GnssFix] = {}
        self._t_last_wheel_accept: float | None = None
        self._gnss_origin: tuple[float, float] | None = None
        self.stats = EstimatorStats()
        self.last_mahalanobis_sq: tuple[float | None, ...] = (None, None, None, None)
        self.last_wheel_accepted: tuple[bool | None, ...] = (None, None, None, None)
        self.state: VehicleState | None = None

    @property
    def initialised(self) -> bool:
        return self._kf is not None

    @property
    def gnss_origin(self) -> tuple[float, float] | None:
        """``(lat, lon)`` of the ``enu`` frame's origin: the first GNSS fix used (None before one)."""
        return self._gnss_origin

    def feed(self, message: object) -> list[VehicleState]:
        """Process one message; return the state(s) it produced (empty when none)."""
        if not isinstance(message, (ImuSample, WheelSpeeds, GnssFix)):
            return []
        t = float(message.t_host)
        if not math.isfinite(t):
            self.stats.dropped_invalid += 1
            return []
        key = (type(message), message.source)  # one stream per message type and source
        last = self._last_by_stream.get(key)
        if last is not None and t <= last.t_host:
            # a stream's own clock must move forward: an exact repeat is a duplicate, anything
            # else at or before the stream's last time is a reordering
            if last == message:
                self.stats.dropped_duplicate += 1
            else:
                self.stats.dropped_late += 1
            return []
        if self._t is not None and t < self._t - self.config.max_lag_s:
            self.stats.dropped_late += 1
            return []
        if isinstance(message, ImuSample):
            handled = self._on_imu(message, t)
        elif isinstance(message, WheelSpeeds):
            handled = self._on_wheels(message, t)
        else:
            handled = self._on_gnss(message, t)
        if not handled:
            return []
        self._last_by_stream[key] = message
        if self._kf is None:
            return []
        self.state = self._make_state()
        return [self.state]

    def fit_stream(self, messages: Iterable[object]) -> list[VehicleState]:
        """Feed every message in order; return all emitted states."""
        out: list[VehicleState] = []
        for m in messages:
            out.extend(self.feed(m))
        return out

    # ------------------------------------------------------------------ internals
    def _init_filter(self, t: float, speed: float) -> None:
        c = self.config
        kf = _PlanarEKF(dim_x=6, dim_z=1)
        kf.x = np.array([[0.0], [0.0], [0.0], [speed], [c.initial_accel_bias], [c.initial_gyro_bias]])
        pos_var = 1e6 if c.world_frame == "enu" else 1e-6
        yaw_var = math.pi**2 if c.world_frame == "enu" else 1e-6
        kf.P = np.diag([pos_var, pos_var, yaw_var, c.initial_speed_std**2,
                        c.initial_accel_bias_std**2, c.initial_gyro_bias_std**2])
        self._kf = kf
        self._t = t

    def _input_at(self, t: float) -> tuple[np.ndarray, bool]:
        """The held IMU input, or the bias (zero true accel/rate) when it is stale."""
        fresh = self._t_u is not None and t - self._t_u <= self.config.imu_timeout_s
        if fresh:
            return self._u, False
        kf = self._kf
        assert kf is not None
        return np.array([kf.x[IBA, 0], kf.x[IBG, 0]]), True

    def _predict_to(self, t: float) -> None:
        kf = self._kf
        assert kf is not None and self._t is not None
        c = self.config
        while t - self._t > 1e-9:
            dt = min(c.max_dt, t - self._t)
            u, stale = self._input_at(self._t + dt)
            yaw, v = kf.x[IYAW, 0], kf.x[IV, 0]
            F = np.eye(6)
            F[IX, IYAW] = -v * math.sin(yaw) * dt
            F[IX, IV] = math.cos(yaw) * dt
            F[IY, IYAW] = v * math.cos(yaw) * dt
            F[IY, IV] = math.sin(yaw) * dt
            F[IYAW, IBG] = -dt
            F[IV, IBA] = -dt
            qa = c.stale_accel_noise if stale else c.accel_noise
            qg = c.stale_gyro_noise if stale else c.gyro_noise
            kf.F = F
            kf.Q = np.diag([c.position_noise**2 * dt, c.position_noise**2 * dt, qg**2 * dt,
                            qa**2 * dt, c.accel_bias_walk**2 * dt, c.gyro_bias_walk**2 * dt])
            kf.dt = dt
            kf.predict(u=u)
            self._t += dt
            self.stats.predictions += 1
            if stale:
                self.stats.stale_imu_steps += 1

    def _advance(self, t: float) -> None:
        """Predict to ``t`` (late-but-tolerated messages are applied at the filter time)."""
        if self._kf is None or self._t is None or t <= self._t:
            return
        gap = t - self._t
        if gap > self.config.max_gap_s:
            # Integrating a long silence open-loop is meaningless (and slow): keep the pose, make
            # the speed and the accel bias as uncertain as at start, and carry on from ``t``.
            c, kf = self.config, self._kf
            kf.P[IX, IX] += c.position_noise**2 * gap
            kf.P[IY, IY] += c.position_noise**2 * gap
            kf.P[IYAW, IYAW] += c.stale_gyro_noise**2 * gap
            kf.P[IV, IV] = max(kf.P[IV, IV], c.initial_speed_std**2) + c.stale_accel_noise**2 * gap
            kf.P[IBA, IBA] = max(kf.P[IBA, IBA], c.initial_accel_bias_std**2)
            self._t = t
            self.stats.time_jumps += 1
            return
        self._predict_to(t)

    def _on_imu(self, m: ImuSample, t: float) -> bool:
        acc = self._rot @ np.asarray(m.accel, dtype=float)
        gyr = self._rot @ np.asarray(m.gyro, dtype=float)
        if acc.shape != (3,) or gyr.shape != (3,) or not (np.isfinite(acc).all() and np.isfinite(gyr).all()):
            self.stats.dropped_invalid += 1
            return False
        if self._kf is None and self.config.initial_speed is not None:
            self._init_filter(t, self.config.initial_speed)
        self._advance(t)  # integrate the interval with the previous (held) sample
        if self._t_u is None or t >= self._t_u:
            self._u = np.array([acc[0], gyr[2]])
            self._t_u = t
        return True

    def _on_wheels(self, m: WheelSpeeds, t: float) -> bool:
        w = np.asarray(m.wheel_mps, dtype=float)
        if w.shape != (4,) or not np.isfinite(w).all():
            self.stats.dropped_invalid += 1
            return False
        if self._kf is None:
            self._init_filter(t, self.config.initial_speed if self.config.initial_speed is not None
                              else float(np.median(w)))
            self._t_last_wheel_accept = t
            return True
        self._advance(t)
        if not self.config.wheel_updates:
            return True
        c = self.config
        kf = self._kf
        half_track = 0.5 * c.track_width
        assert self._t is not None  # advanced to t
        w_meas = float(self._input_at(self._t)[0][1])
        bypass = (self._t_last_wheel_accept is not None and t - self._t_last_wheel_accept > c.gate_reset_s)
        if bypass:
            # lost track: open the speed variance to the disagreement so the wheels pull it back
            disagreement = float(np.median(w)) - kf.x[IV, 0]
            kf.P[IV, IV] = max(kf.P[IV, IV], disagreement**2 + c.initial_speed_std**2)
        d2s: list[float | None] = []
        accepted: list[bool] = []
        for i, z in enumerate(w):
            side = WHEEL_SIDE[i]
            H = np.zeros((1, 6))
            H[0, IV] = 1.0
            if c.wheel_yaw_aiding:
                H[0, IBG] = -side * half_track

            def hx(x: np.ndarray, side: float = side) -> np.ndarray:
                return np.array([[x[IV, 0] + side * (w_meas - x[IBG, 0]) * half_track]])

            r = (c.wheel_speed_std + c.wheel_speed_rel_std * abs(z)) ** 2
            x0, p0 = kf.x.copy(), kf.P.copy()
            kf.update(np.array([[z]]), lambda _x, H=H: H, hx, R=np.array([[r]]))
            d2 = float((kf.y.T @ kf.SI @ kf.y).item())
            ok = d2 <= self._gate or bypass or not c.wheel_gate
            if not ok:
                kf.x, kf.P = x0, p0  # gated out: undo
                self.stats.wheel_rejected += 1
                self.stats.wheel_rejected_per_wheel[i] += 1
            else:
                self.stats.wheel_accepted += 1
            d2s.append(d2)
            accepted.append(ok)
        if bypass and any(accepted):
            self.stats.gate_resets += 1
        if any(accepted):
            self._t_last_wheel_accept = t
        self.last_mahalanobis_sq = tuple(d2s)
        self.last_wheel_accepted = tuple(accepted)
        return True

    def _on_gnss(self, m: GnssFix, t: float) -> bool:
        c = self.config
        if not m.valid or m.fix_quality <= 0:
            self.stats.dropped_invalid += 1
            return False
        speed_ok = m.speed_mps is not None and math.isfinite(m.speed_mps) and m.speed_mps >= 0
        if self._kf is None:
            if c.initial_speed is not None:
                self._init_filter(t, c.initial_speed)
            elif speed_ok:
                assert m.speed_mps is not None
                self._init_filter(t, float(m.speed_mps))
            else:
                return False
        self._advance(t)
        kf = self._kf
        assert kf is not None
        used = False
        if speed_ok:
            sign = 1.0 if kf.x[IV, 0] >= 0 else -1.0
            H = np.zeros((1, 6))
            H[0, IV] = sign
            kf.update(np.array([[m.speed_mps]]), lambda _x: H, lambda x: np.array([[abs(x[IV, 0])]]),
                      R=np.array([[c.gnss_speed_std**2]]))
            used = True
        if c.world_frame == "enu" and m.lat is not None and m.lon is not None \
                and math.isfinite(m.lat) and math.isfinite(m.lon):
            if self._gnss_origin is None:
                self._gnss_origin = (m.lat, m.lon)
            e, n = lla_to_local(m.lat, m.lon, *self._gnss_origin)
            std = c.gnss_position_std * (m.hdop if m.hdop and m.hdop > 0 else 1.0)
            H = np.zeros((2, 6))
            H[0, IX] = H[1, IY] = 1.0
            kf.dim_z = 2
            kf.update(np.array([[e], [n]]), lambda _x: H, lambda x: x[[IX, IY], :],
                      R=np.eye(2) * std**2)
            kf.dim_z = 1
            used = True
            if (m.course_deg is not None and math.isfinite(m.course_deg) and speed_ok
                    and m.speed_mps is not None and m.speed_mps >= c.gnss_min_course_speed):
                yaw_meas = wrap_angle(math.pi / 2 - math.radians(m.course_deg))
                H = np.zeros((1, 6))
                H[0, IYAW] = 1.0
                kf.update(np.array([[yaw_meas]]), lambda _x: H, lambda x: x[[IYAW], :],
                          R=np.array([[math.radians(c.gnss_course_std_deg) ** 2]]),
                          residual=lambda a, b: np.array([[wrap_angle(float(a[0, 0] - b[0, 0]))]]))
                kf.x[IYAW, 0] = wrap_angle(kf.x[IYAW, 0])
        if used:
            self.stats.gnss_updates += 1
        return True

    def _make_state(self) -> VehicleState:
        kf = self._kf
        assert kf is not None and self._t is not None
        u, _ = self._input_at(self._t)
        x = kf.x[:, 0]
        return VehicleState(t=self._t, x=float(x[IX]), y=float(x[IY]), yaw=float(x[IYAW]),
                            speed=float(x[IV]), yaw_rate=float(u[1] - x[IBG]), cov=kf.P.copy())


def estimate(messages: Iterable[object], config: EstimatorConfig | None = None) -> list[VehicleState]:
    """Batch helper: sort ``messages`` by ``t_host`` (stable) and run a fresh estimator over them."""
    ordered = sorted(messages, key=lambda m: getattr(m, "t_host", math.inf))
    return SpeedPoseEstimator(config).fit_stream(ordered)


def states_to_array(states: Iterable[VehicleState]) -> np.ndarray:
    """``(N, 6)`` array of ``[t, x, y, yaw, speed, yaw_rate]`` rows."""
    rows = [(s.t, s.x, s.y, s.yaw, s.speed, s.yaw_rate) for s in states]
    return np.asarray(rows, dtype=float).reshape(-1, 6)


__all__ = ["EstimatorConfig", "EstimatorStats", "SpeedPoseEstimator", "estimate", "lla_to_local",
           "states_to_array", "wrap_angle", "STATE_ORDER", "WHEEL_NAMES"]
