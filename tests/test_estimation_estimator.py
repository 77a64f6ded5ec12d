"""The EKF speed/pose estimator on synthetic drives with known truth, and on a slice of the RAV4 log."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.messages import GnssFix, ImuSample, WheelSpeeds
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator, estimate, lla_to_local, states_to_array
from estimation.state import STATE_ORDER, VehicleState

TRACK = 0.5


@dataclass
class Drive:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    w: np.ndarray
    messages: list

    def at(self, t: np.ndarray, arr: np.ndarray) -> np.ndarray:
        return np.interp(t, self.t, arr)


def make_drive(v_of_t, w_of_t, duration: float, *, accel_bias: float = 0.2, accel_noise: float = 0.05,
               gyro_noise: float = 0.002, wheel_noise: float = 0.02, wheel_every: int = 2, seed: int = 0,
               wheels=True, imu=True, slip: tuple[float, float, float] | None = None) -> Drive:
    """Integrate a unicycle with speed ``v(t)`` and yaw rate ``w(t)``; emit 100 Hz IMU and 50 Hz wheels.

    ``slip = (start, duration, gain)`` multiplies the front wheels inside that window.
    """
    rng = np.random.default_rng(seed)
    dt = 0.01
    t = np.arange(0.0, duration, dt)
    v, w = np.vectorize(v_of_t)(t).astype(float), np.vectorize(w_of_t)(t).astype(float)
    yaw = np.concatenate([[0.0], np.cumsum(w[:-1] * dt)])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(yaw[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(yaw[:-1]) * dt)])
    acc = np.gradient(v, dt)
    msgs: list = []
    for i, ti in enumerate(t):
        if imu:
            msgs.append(
                ImuSample(
                    t_host=float(ti),
                    accel=(float(acc[i] + accel_bias + rng.normal(0, accel_noise)), 0.0, 9.81),
                    gyro=(0.0, 0.0, float(w[i] + rng.normal(0, gyro_noise))),
                )
            )
        if wheels and i % wheel_every == 0:
            left, right = v[i] - w[i] * TRACK / 2, v[i] + w[i] * TRACK / 2
            ws = np.array([left, right, left, right]) + rng.normal(0, wheel_noise, 4)
            if slip is not None and slip[0] <= ti < slip[0] + slip[1]:
                ws[:2] *= slip[2]
            msgs.append(WheelSpeeds(t_host=float(ti) + 1e-4, wheel_mps=tuple(float(s) for s in ws)))
    return Drive(t, x, y, yaw, v, w, msgs)


def config(**kw) -> EstimatorConfig:
    return EstimatorConfig(track_width=TRACK, **kw)


def speed_rmse(states: list[VehicleState], drive: Drive, t_from: float = 0.5) -> float:
    a = states_to_array(states)
    sel = a[:, 0] >= t_from
    return float(np.sqrt(np.mean((a[sel, 4] - drive.at(a[sel, 0], drive.v)) ** 2)))


def test_constant_speed_straight_tracks_speed_and_position() -> None:
    drive = make_drive(lambda t: 5.0, lambda t: 0.0, 20.0)
    est = SpeedPoseEstimator(config())
    states = est.fit_stream(drive.messages)
    assert speed_rmse(states, drive) < 0.05
    last = states[-1]
    assert last.x == pytest.approx(drive.x[-1], abs=1.0)
    assert abs(last.y) < 0.5 and abs(last.yaw) < 0.02
    assert last.cov is not None and last.cov.shape == (len(STATE_ORDER),) * 2
    assert est.stats.wheel_rejected <= 0.005 * (est.stats.wheel_accepted + est.stats.wheel_rejected)


def test_constant_acceleration_tracks_speed_and_learns_accel_bias() -> None:
    drive = make_drive(lambda t: 2.0 + 1.0 * t, lambda t: 0.0, 10.0, accel_bias=0.4)
    est = SpeedPoseEstimator(config())
    states = est.fit_stream(drive.messages)
    assert speed_rmse(states, drive, t_from=1.0) < 0.06
    ba_index = STATE_ORDER.index("accel_bias")
    assert states[-1].cov is not None
    assert est._kf is not None and est._kf.x[ba_index, 0] == pytest.approx(0.4, abs=0.1)


def test_circle_tracks_yaw_and_closes_the_loop() -> None:
    w = 0.3
    period = 2 * math.pi / w
    drive = make_drive(lambda t: 3.0, lambda t: w, period + 0.01)
    est = SpeedPoseEstimator(config())
    states = est.fit_stream(drive.messages)
    a = states_to_array(states)
    yaw_err = np.angle(np.exp(1j * (a[:, 3] - drive.at(a[:, 0], np.unwrap(drive.yaw)))))
    assert np.max(np.abs(yaw_err)) < 0.05
    assert np.median(a[len(a) // 4:, 5]) == pytest.approx(w, abs=0.01)
    assert math.hypot(states[-1].x - drive.x[-1], states[-1].y - drive.y[-1]) < 1.0
    assert speed_rmse(states, drive) < 0.05
    # the left/right wheel difference is in the model: normal turning readings pass the gate
    assert est.stats.wheel_rejected <= 0.005 * est.stats.wheel_accepted


def test_imu_alone_integrates_acceleration() -> None:
    drive = make_drive(lambda t: 1.0 + 0.5 * t, lambda t: 0.0, 8.0, accel_bias=0.0, accel_noise=0.0)
    states = SpeedPoseEstimator(config(wheel_updates=False)).fit_stream(drive.messages)
    assert states[-1].speed == pytest.approx(drive.v[-1], abs=0.05)  # the first wheel reading only initialises


def converged_estimator(v: float = 5.0) -> tuple[SpeedPoseEstimator, float]:
    drive = make_drive(lambda t: v, lambda t: 0.0, 5.0)
    est = SpeedPoseEstimator(config())
    est.fit_stream(drive.messages)
    return est, float(drive.t[-1])


def test_gate_rejects_a_slipping_wheel_reading_and_accepts_a_normal_one() -> None:
    est, t = converged_estimator()
    before = est.state
    assert before is not None
    (s,) = est.feed(WheelSpeeds(t_host=t + 0.01, wheel_mps=(6.5, 5.0, 5.0, 5.0)))  # fl spins: +30 %
    assert est.last_wheel_accepted == (False, True, True, True)
    d2 = est.last_mahalanobis_sq
    assert d2[0] is not None and d2[0] > est.config.gate_threshold
    assert all(d is not None and d < est.config.gate_threshold for d in d2[1:])
    assert s.speed == pytest.approx(5.0, abs=0.05)

    est.feed(WheelSpeeds(t_host=t + 0.02, wheel_mps=(5.02, 4.98, 5.01, 5.0)))
    assert est.last_wheel_accepted == (True, True, True, True)


def test_without_gate_the_slipping_wheel_drags_the_speed() -> None:
    drive = make_drive(lambda t: 5.0, lambda t: 0.0, 8.0, slip=(4.0, 2.0, 1.3))
    in_slip = [(4.5, 6.0)]
    errs = {}
    for gate in (True, False):
        states = SpeedPoseEstimator(config(wheel_gate=gate)).fit_stream(drive.messages)
        a = states_to_array(states)
        sel = (a[:, 0] >= in_slip[0][0]) & (a[:, 0] < in_slip[0][1])
        errs[gate] = float(np.sqrt(np.mean((a[sel, 4] - 5.0) ** 2)))
    assert errs[True] < 0.05
    assert errs[False] > 0.5


def test_gate_reopens_after_all_wheels_were_rejected_for_gate_reset_s() -> None:
    est, t = converged_estimator()
    # the wheels disagree with the IMU-propagated speed for longer than gate_reset_s (the filter
    # lost track: a collision, a long lift-off); the IMU keeps reporting the learnt bias only
    for k in range(1, 400):
        est.feed(ImuSample(t_host=t + 0.01 * k, accel=(0.2, 0.0, 9.81), gyro=(0.0, 0.0, 0.0)))
        if k % 2 == 0:
            est.feed(WheelSpeeds(t_host=t + 0.01 * k + 1e-4, wheel_mps=(2.0, 2.0, 2.0, 2.0)))
        if k == 250:
            assert est.stats.gate_resets == 0 and est.state is not None and est.state.speed > 4.5
    assert est.stats.gate_resets == 1
    assert est.state is not None and est.state.speed == pytest.approx(2.0, abs=0.2)


def test_duplicates_out_of_order_and_batch_sorting() -> None:
    drive = make_drive(lambda t: 4.0, lambda t: 0.1, 3.0)
    est = SpeedPoseEstimator(config())
    states = est.fit_stream(drive.messages[:200])
    n = len(states)
    assert est.feed(drive.messages[199]) == []  # exact duplicate
    assert est.stats.dropped_duplicate == 1
    assert est.feed(drive.messages[10]) == []  # far older than max_lag_s
    assert est.stats.dropped_late == 1
    rest = est.fit_stream(drive.messages[200:])
    assert n == 199 and len(rest) == len(drive.messages) - 200  # one state per processed message
    times = [s.t for s in states + rest]
    assert all(b >= a for a, b in zip(times, times[1:]))

    t_end = drive.messages[-1].t_host
    est.feed(ImuSample(t_host=t_end + 0.01, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.1)))
    late_same_stream = ImuSample(t_host=t_end + 0.005, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.1))
    assert est.feed(late_same_stream) == [] and est.stats.dropped_late == 2  # a stream never goes back
    (s,) = est.feed(WheelSpeeds(t_host=t_end + 0.005, wheel_mps=(4.0, 4.0, 4.0, 4.0)))  # behind the IMU: tolerated
    assert s.t == pytest.approx(t_end + 0.01)  # applied at the filter time

    shuffled = list(drive.messages)
    rng = np.random.default_rng(1)
    rng.shuffle(shuffled)
    batch = estimate(shuffled, config())
    ref = SpeedPoseEstimator(config()).fit_stream(drive.messages)
    assert np.allclose(states_to_array(batch), states_to_array(ref))


def test_stale_imu_falls_back_and_wheels_keep_the_speed() -> None:
    drive = make_drive(lambda t: 3.0, lambda t: 0.0, 10.0)
    msgs = [m for m in drive.messages if not (isinstance(m, ImuSample) and 4.0 <= m.t_host < 7.0)]
    est = SpeedPoseEstimator(config())
    states = est.fit_stream(msgs)
    assert est.stats.stale_imu_steps > 0
    assert speed_rmse(states, drive) < 0.06
    assert all(np.isfinite(s.speed) and np.all(np.isfinite(s.cov)) for s in states)


def test_nothing_is_emitted_before_initialisation_and_other_messages_are_ignored() -> None:
    est = SpeedPoseEstimator(config())
    assert est.feed(ImuSample(t_host=0.0, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, 0.0))) == []
    assert est.feed("not a message") == []
    (s,) = est.feed(WheelSpeeds(t_host=0.01, wheel_mps=(1.0, 1.0, 1.0, 1.0)))
    assert s.speed == pytest.approx(1.0)
    assert est.feed(WheelSpeeds(t_host=0.02, wheel_mps=(float("nan"), 1.0, 1.0, 1.0))) == []
    assert est.stats.dropped_invalid == 1


def test_lla_to_local_matches_known_degree_lengths() -> None:
    e, n = lla_to_local(45.001, 7.001, 45.0, 7.0)
    assert n == pytest.approx(111.132, rel=2e-3)  # ~111.13 km per degree of latitude at 45 deg
    assert e == pytest.approx(78.847, rel=2e-3)  # ~78.85 km per degree of longitude at 45 deg


def test_gnss_enu_frame_recovers_position_and_unknown_heading() -> None:
    heading = math.radians(30.0)  # yaw CCW from east
    v = 4.0
    lat0, lon0 = 48.0, 11.0
    m_per_deg_lat, m_per_deg_lon = 111_200.0, 111_200.0 * math.cos(math.radians(lat0))
    rng = np.random.default_rng(3)
    msgs: list = []
    for k in range(3000):  # 30 s
        t = k * 0.01
        msgs.append(
            ImuSample(
                t_host=t, accel=(float(rng.normal(0, 0.05)), 0.0, 9.81), gyro=(0.0, 0.0, float(rng.normal(0, 0.002)))
            )
        )
        if k % 20 == 0:  # 5 Hz GNSS
            east, north = 100.0 + v * t * math.cos(heading), -50.0 + v * t * math.sin(heading)
            msgs.append(GnssFix(t_host=t + 1e-4, lat=lat0 + (north + rng.normal(0, 1.0)) / m_per_deg_lat,
                                lon=lon0 + (east + rng.normal(0, 1.0)) / m_per_deg_lon,
                                speed_mps=v + float(rng.normal(0, 0.1)),
                                course_deg=math.degrees(math.pi / 2 - heading) + float(rng.normal(0, 2.0)),
                                fix_quality=1, valid=True, hdop=1.0))
    msgs.insert(5, GnssFix(t_host=0.035, lat=0.0, lon=0.0, valid=False))  # invalid: ignored
    est = SpeedPoseEstimator(EstimatorConfig(world_frame="enu", wheel_updates=False))
    states = est.fit_stream(msgs)
    last = states[-1]
    # origin = first valid fix, i.e. the start (within its noise)
    true_e, true_n = v * 30 * math.cos(heading), v * 30 * math.sin(heading)
    assert math.hypot(last.x - true_e, last.y - true_n) < 3.0
    assert abs(math.remainder(last.yaw - heading, 2 * math.pi)) < 0.05
    a = states_to_array(states)
    assert np.sqrt(np.mean((a[a[:, 0] > 5.0, 4] - v) ** 2)) < 0.15  # GNSS speed std 0.1 m/s at 5 Hz
    assert est.stats.dropped_invalid == 1


def test_imu_to_base_rotation_is_applied() -> None:
    drive = make_drive(lambda t: 2.0 + 0.5 * t, lambda t: 0.2, 6.0)
    frd = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    flipped = [
        ImuSample(
            t_host=m.t_host, accel=(m.accel[0], -m.accel[1], -m.accel[2]), gyro=(m.gyro[0], -m.gyro[1], -m.gyro[2])
        )
        if isinstance(m, ImuSample)
        else m
        for m in drive.messages
    ]
    a = states_to_array(SpeedPoseEstimator(config()).fit_stream(drive.messages))
    b = states_to_array(SpeedPoseEstimator(config(imu_to_base=frd)).fit_stream(flipped))
    assert np.allclose(a, b)
    c = states_to_array(SpeedPoseEstimator(config()).fit_stream(flipped))  # wrong frame: yaw turns the other way
    assert c[-1, 3] < 0 < a[-1, 3]


@pytest.mark.parametrize(("field", "value"), [
    ("accel_noise", -1.0), ("wheel_speed_std", 0.0), ("gate_probability", 1.5), ("world_frame", "ned"),
    ("track_width", float("nan")), ("imu_to_base", ((1, 0, 0), (0, 1, 0), (0, 0, -1))), ("initial_speed", float("inf")),
])
def test_bad_config_raises_value_error_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        EstimatorConfig(**{field: value})
    with pytest.raises(ValueError, match="no_such_field"):
        EstimatorConfig().replace(no_such_field=1)


def test_real_rav4_slice_speed_error(shared_data) -> None:
    from bench.estimator_rav4 import RAV4_CONFIG, load_rav4, rav4_messages, rmse, speed_error

    log = load_rav4(shared_data / "vehicle-logs" / "comma2k19-rav4", t_max=12.0)
    msgs = rav4_messages(log)
    on = speed_error(SpeedPoseEstimator(RAV4_CONFIG).fit_stream(msgs), log.ref)
    imu_alone = speed_error(SpeedPoseEstimator(RAV4_CONFIG.replace(wheel_updates=False)).fit_stream(msgs), log.ref)
    assert rmse(on) < 0.1  # measured 0.025 m/s on the full 60 s
    assert rmse(imu_alone) > 10 * rmse(on)  # the uncompensated bias + grade make the IMU alone drift


def test_a_long_silence_is_not_integrated_and_the_filter_recovers() -> None:
    drive = make_drive(lambda t: 3.0, lambda t: 0.0, 4.0)
    est = SpeedPoseEstimator(config(max_gap_s=5.0))
    before = est.fit_stream(drive.messages)[-1]
    later = make_drive(lambda t: 1.0, lambda t: 0.0, 2.0, seed=5)
    shifted = [
        type(m)(**{**{f: getattr(m, f) for f in m.__slots__}, "t_host": m.t_host + 3600.0}) for m in later.messages
    ]
    after = est.fit_stream(shifted)
    assert est.stats.time_jumps == 1
    assert est.stats.predictions < 10_000  # the hour (180,000 sub-steps) was not integrated
    assert after[0].x == pytest.approx(before.x, abs=0.5)  # pose kept across the gap
    assert after[-1].speed == pytest.approx(1.0, abs=0.1)  # wheels pull the speed back
