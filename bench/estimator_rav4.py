"""Estimator and slip detection on the real RAV4 drive (comma2k19, 60 s of highway at 8-20 m/s).

    .venv/bin/python -m bench.estimator_rav4

1. Speed RMSE against the car's own speed signal (``vehicle_speed.csv``) with the wheel updates on,
   and with the IMU alone (bias from a 5 s wheel-aided start, and with no bias estimate at all).
2. Slip injected into the driven (front) wheels: +30 % for 2 s at five times (must fire) and
   0.3-0.8 s spells at five other times (must not): detections, timing error
   ``t_detected - (injection start + 1 s)``, and the speed error during the slip spells with the
   chi-square gate and without it.

Writes ``bench/results/estimator_rav4.json`` and ``bench/results/estimator_rav4.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench._common import RESULTS, SHARED_DATA, markdown_table, single_thread, write_json
from drivers.messages import ImuSample, WheelSpeeds
from estimation.estimator import EstimatorConfig, SpeedPoseEstimator, states_to_array
from estimation.events import EventDetector
from estimation.slip import SlipConfig
from estimation.state import TerrainEvent

RAV4_DIR = SHARED_DATA / "vehicle-logs" / "comma2k19-rav4"
# The log's IMU axes are forward/right/down; the base frame is forward/left/up.
FRD_TO_FLU = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
RAV4_TRACK_M = 1.6  # 2019 RAV4 track, about 1.6 m front and rear
RAV4_CONFIG = EstimatorConfig(imu_to_base=FRD_TO_FLU, track_width=RAV4_TRACK_M)
DRIVEN_WHEELS = (0, 1)  # front-wheel drive: fl, fr
CALIBRATION_S = 5.0


@dataclass(frozen=True)
class Rav4Log:
    """The drive as arrays: ``imu`` (N, 7) t + FRD accel + FRD gyro; ``wheels`` (M, 5) t + fl..rr;
    ``ref`` (K, 2) t + the car's speed. Times in the logger's boot seconds."""

    imu: np.ndarray
    wheels: np.ndarray
    ref: np.ndarray

    @property
    def t0(self) -> float:
        return float(min(self.imu[0, 0], self.wheels[0, 0]))


def load_rav4(directory: Path = RAV4_DIR, t_max: float | None = None) -> Rav4Log:
    """Read the three CSVs (``t_max``: keep the first ``t_max`` seconds only)."""
    def read(name: str, cols: int) -> np.ndarray:
        a = np.loadtxt(directory / name, delimiter=",", skiprows=1)
        if a.ndim != 2 or a.shape[1] != cols:
            raise ValueError(f"{name}: expected {cols} columns, got shape {a.shape}")
        return a
    imu, wheels, ref = read("imu_accel_gyro.csv", 7), read("wheel_speeds.csv", 5), read("vehicle_speed.csv", 2)
    if t_max is not None:
        t0 = min(imu[0, 0], wheels[0, 0])
        imu, wheels, ref = (a[a[:, 0] < t0 + t_max] for a in (imu, wheels, ref))
    return Rav4Log(imu, wheels, ref)


def rav4_messages(log: Rav4Log, wheels: np.ndarray | None = None, wheels_until: float | None = None) -> list:
    """Time-ordered ``ImuSample``/``WheelSpeeds`` (IMU raw FRD: the config rotates it).

    ``wheels`` replaces the wheel array (slip injection); ``wheels_until`` drops wheel readings
    from that (absolute) time on, so the filter runs on the IMU alone after it.
    """
    w = log.wheels if wheels is None else wheels
    msgs: list = [ImuSample(t_host=float(r[0]), accel=(float(r[1]), float(r[2]), float(r[3])),
                            gyro=(float(r[4]), float(r[5]), float(r[6]))) for r in log.imu]
    msgs += [WheelSpeeds(t_host=float(r[0]), wheel_mps=(float(r[1]), float(r[2]), float(r[3]), float(r[4])))
             for r in w if wheels_until is None or r[0] < wheels_until]
    msgs.sort(key=lambda m: (m.t_host, 0 if isinstance(m, ImuSample) else 1))
    return msgs


def speed_error(states: list, ref: np.ndarray) -> np.ndarray:
    """Estimated minus reference speed at the reference's times (states interpolated)."""
    a = states_to_array(states)
    return np.interp(ref[:, 0], a[:, 0], a[:, 4]) - ref[:, 1]


def rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else float("nan")


def inject_slip(wheels: np.ndarray, spells: list[tuple[float, float]], gain: float = 1.3,
                driven: tuple[int, ...] = DRIVEN_WHEELS) -> np.ndarray:
    """Copy of ``wheels`` with the driven wheels' speeds times ``gain`` inside each (start, duration)."""
    out = wheels.copy()
    for start, dur in spells:
        sel = (out[:, 0] >= start) & (out[:, 0] < start + dur)
        for i in driven:
            out[sel, 1 + i] *= gain
    return out


def run_with_events(
    msgs: list, config: EstimatorConfig, slip: SlipConfig
) -> tuple[list, list[TerrainEvent], SpeedPoseEstimator]:
    est, det = SpeedPoseEstimator(config), EventDetector(slip=slip)
    states: list = []
    for m in msgs:
        s = est.feed(m)
        states.extend(s)
        det.feed(m, s)
    return states, det.events, est


def score_detections(events: list[TerrainEvent], long_spells: list[tuple[float, float]],
                     short_spells: list[tuple[float, float]], min_duration: float) -> dict:
    """Match events to injected spells: TP (long spell hit), FP (anything else), misses."""
    matched: set[int] = set()
    timing, start_err, fps = [], [], []
    for ev in events:
        hit = next((i for i, (s, d) in enumerate(long_spells) if s - 0.2 <= ev.t <= s + d and i not in matched), None)
        if hit is None:
            fps.append(ev.t)
            continue
        matched.add(hit)
        s = long_spells[hit][0]
        assert ev.t_detected is not None  # a slip event is stamped when it is confirmed
        timing.append(float(ev.t_detected) - (s + min_duration))
        start_err.append(ev.t - s)
    short_fired = sum(any(s - 0.2 <= t <= s + d for t in fps) for s, d in short_spells)
    return {
        "true_positives": len(matched), "false_positives": len(fps), "misses": len(long_spells) - len(matched),
        "short_spells_fired": int(short_fired),
        "timing_error_s": timing, "start_error_s": start_err,
        "timing_error_median_s": float(np.median(timing)) if timing else None,
        "timing_error_max_abs_s": float(np.max(np.abs(timing))) if timing else None,
    }


def main() -> None:
    single_thread()
    log = load_rav4()
    t0, ref = log.t0, log.ref
    rows, payload = [], {"data": str(RAV4_DIR.relative_to(SHARED_DATA.parent)), "config": RAV4_CONFIG.__dict__}

    # ---- 1. speed RMSE, wheel updates on / IMU alone
    msgs = rav4_messages(log)
    timings = []
    for _ in range(3):
        tic = time.perf_counter()
        est = SpeedPoseEstimator(RAV4_CONFIG)
        on_states = est.fit_stream(msgs)
        timings.append(time.perf_counter() - tic)
    on_stats = est.stats
    imu_cal_states = SpeedPoseEstimator(RAV4_CONFIG).fit_stream(rav4_messages(log, wheels_until=t0 + CALIBRATION_S))
    imu_raw_states = SpeedPoseEstimator(RAV4_CONFIG.replace(wheel_updates=False)).fit_stream(msgs)
    after = ref[:, 0] >= t0 + CALIBRATION_S
    runs = {
        "wheels_on": on_states,
        f"imu_alone_bias_from_first_{CALIBRATION_S:g}s": imu_cal_states,
        "imu_alone_no_bias_estimate": imu_raw_states,
    }
    speed_results = {}
    for name, states in runs.items():
        e = speed_error(states, ref)
        speed_results[name] = {"rmse_mps": rmse(e), f"rmse_after_{CALIBRATION_S:g}s_mps": rmse(e[after]),
                               "max_abs_mps": float(np.max(np.abs(e))), "final_error_mps": float(e[-1])}
        rows.append([name, rmse(e), rmse(e[after]), float(np.max(np.abs(e))), float(e[-1])])
    n_msgs = len(msgs)
    payload["speed"] = speed_results
    payload["wheels_on_stats"] = on_stats.__dict__
    payload["runtime"] = {"messages": n_msgs, "median_s": float(np.median(timings)),
                          "median_us_per_message": float(np.median(timings)) / n_msgs * 1e6, "repeats": len(timings)}
    print("## Speed against the car's speed signal (RMSE, m/s)\n")
    print(markdown_table(["run", "RMSE", f"RMSE after {CALIBRATION_S:g} s", "max |err|", "final err"], rows))
    print(f"\nwheel updates: {on_stats.wheel_accepted} accepted, {on_stats.wheel_rejected} gated out "
          f"(per wheel {on_stats.wheel_rejected_per_wheel}); {n_msgs} messages in "
          f"{np.median(timings):.2f} s median of 3 ({np.median(timings) / n_msgs * 1e6:.0f} us/message, 1 thread)")

    # ---- 2. injected slip
    long_spells = [(t0 + s, 2.0) for s in (6.0, 16.0, 26.0, 36.0, 46.0)]
    short_spells = [(t0 + s, d) for s, d in ((11.0, 0.3), (21.0, 0.5), (31.0, 0.8), (41.0, 0.6), (51.0, 0.4))]
    slipped = inject_slip(log.wheels, long_spells + short_spells)
    slip_msgs = rav4_messages(log, wheels=slipped)
    slip_cfg = SlipConfig(threshold=0.2, min_duration_s=1.0, track_width=RAV4_TRACK_M)
    slip_rows, slip_results, slip_runs = [], {}, {}
    in_slip = np.zeros(len(ref), bool)
    in_long = np.zeros(len(ref), bool)
    for s, d in long_spells + short_spells:
        in_slip |= (ref[:, 0] >= s) & (ref[:, 0] < s + d)
    for s, d in long_spells:
        in_long |= (ref[:, 0] >= s) & (ref[:, 0] < s + d)
    for name, cfg in (("gate", RAV4_CONFIG), ("no_gate", RAV4_CONFIG.replace(wheel_gate=False))):
        states, events, est = run_with_events(slip_msgs, cfg, slip_cfg)
        e = speed_error(states, ref)
        score = score_detections(events, long_spells, short_spells, slip_cfg.min_duration_s)
        slip_results[name] = {"speed_rmse_in_slip_mps": rmse(e[in_slip]),
                              "speed_rmse_in_2s_spells_mps": rmse(e[in_long]),
                              "speed_rmse_outside_mps": rmse(e[~in_slip]),
                              "speed_max_abs_in_slip_mps": float(np.max(np.abs(e[in_slip]))),
                              "wheel_rejected": est.stats.wheel_rejected,
                              "wheel_rejected_per_wheel": est.stats.wheel_rejected_per_wheel,
                              "events": [{"t_rel": ev.t - t0, "t_detected_rel": (ev.t_detected or 0) - t0,
                                          "x": ev.state.x, "y": ev.state.y, "detail": ev.detail} for ev in events],
                              **score}
        slip_runs[name] = (states, events)
        tim = score["timing_error_s"]
        slip_rows.append([name, rmse(e[in_slip]), rmse(e[in_long]), rmse(e[~in_slip]), score["true_positives"],
                          score["false_positives"], score["misses"], score["short_spells_fired"],
                          f"{np.median(tim):+.3f}" if tim else "-", f"{np.max(np.abs(tim)):.3f}" if tim else "-"])
    payload["slip"] = {"gain": 1.3, "driven_wheels": ["fl", "fr"], "threshold": slip_cfg.threshold,
                       "long_spells_rel": [(s - t0, d) for s, d in long_spells],
                       "short_spells_rel": [(s - t0, d) for s, d in short_spells], **slip_results}
    print("\n## Injected slip: +30 % on fl, fr; five 2 s spells (must fire), five 0.3-0.8 s (must not)\n")
    print(markdown_table(["estimator", "speed RMSE in all spells", "in 2 s spells", "outside spells", "TP", "FP",
                          "miss", "short fired", "timing err median (s)", "timing err max |.| (s)"], slip_rows))
    # ---- 3. how the +gain relates to the 0.2 threshold (ratio 1 - 1/gain)
    sweep_rows, sweep = [], {}
    for gain in (1.2, 1.25, 1.3, 1.5, 2.0):
        msgs_g = rav4_messages(log, wheels=inject_slip(log.wheels, long_spells + short_spells, gain=gain))
        states, events, _ = run_with_events(msgs_g, RAV4_CONFIG, slip_cfg)
        score = score_detections(events, long_spells, short_spells, slip_cfg.min_duration_s)
        e = speed_error(states, ref)
        sweep[str(gain)] = {"ideal_ratio": 1 - 1 / gain, "speed_rmse_in_slip_mps": rmse(e[in_slip]), **score}
        sweep_rows.append([f"x{gain:g}", 1 - 1 / gain, rmse(e[in_slip]), score["true_positives"],
                           score["false_positives"], score["misses"], score["short_spells_fired"]])
    payload["slip_gain_sweep"] = sweep
    print("\n## Slip gain sweep (gate on, threshold 0.2)\n")
    sweep_headers = ["gain", "ideal ratio", "speed RMSE in spells", "TP", "FP", "miss", "short fired"]
    print(markdown_table(sweep_headers, sweep_rows))
    write_json("estimator_rav4", payload)
    plot_path = plot(log, runs, slip_runs, long_spells, short_spells)
    print(f"\nwrote {RESULTS / 'estimator_rav4.json'} and {plot_path}")


def plot(log: Rav4Log, runs: dict, slip_runs: dict, long_spells: list, short_spells: list) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0, ref = log.t0, log.ref
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 8), sharex=True)
    ax1.plot(ref[:, 0] - t0, ref[:, 1], "k", lw=2, label="car speed signal (reference)")
    for name, states in runs.items():
        a = states_to_array(states)
        ax1.plot(a[:, 0] - t0, a[:, 4], lw=1, label=name)
    ax1.set_ylim(-5, 35)
    ax1.set_ylabel("speed (m/s)")
    ax1.legend(loc="upper left", fontsize=8)
    ax1.set_title("RAV4 drive: EKF speed, wheel updates on vs IMU alone")
    ax2.plot(ref[:, 0] - t0, ref[:, 1], "k", lw=2, label="reference")
    ax2.plot(log.wheels[:, 0] - t0, inject_slip(log.wheels, long_spells + short_spells)[:, 1], color="0.6",
             lw=0.8, label="fl wheel (slip injected)")
    for (name, (states, events)), col in zip(slip_runs.items(), ("tab:blue", "tab:red")):
        a = states_to_array(states)
        ax2.plot(a[:, 0] - t0, a[:, 4], color=col, lw=1, label=f"EKF {name}")
        for ev in events:
            ax2.axvline((ev.t_detected or ev.t) - t0, color=col, ls="--", lw=0.8)
    for s, d in long_spells:
        ax2.axvspan(s - t0, s + d - t0, color="tab:orange", alpha=0.25)
    for s, d in short_spells:
        ax2.axvspan(s - t0, s + d - t0, color="tab:green", alpha=0.25)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("speed (m/s)")
    ax2.legend(loc="upper left", fontsize=8)
    ax2.set_title("injected slip (orange 2 s, green short); dashed: slip events fired")
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "estimator_rav4.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
