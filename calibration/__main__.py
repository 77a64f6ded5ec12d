"""``python -m calibration intrinsics|extrinsics|wheel-radius|imu-bias ...``

Each subcommand prints a report and writes one validated YAML file atomically. On bad input it
prints ``error: ...`` to stderr, exits with status 2, and writes nothing (an earlier file at the
output path is left as it was).
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import cv2

from calibration.extrinsics import BoardPlacement, calibrate_extrinsics
from calibration.files import (
    load_camera_info,
    save_camera_info,
    save_extrinsics,
    save_imu_calibration,
    save_wheel_calibration,
)
from calibration.imu_bias import StationaryThresholds, imu_bias, load_imu_log
from calibration.intrinsics import Checkerboard, calibrate_intrinsics, load_images
from calibration.wheel_radius import gnss_distance, load_gnss_log, load_tick_log, wheel_radius


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}") from None
    return a, b


def _board_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pattern", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square", type=float, required=True, help="square size in metres")


def _intrinsics(args) -> None:
    board = Checkerboard.parse(args.pattern, args.square)
    result = calibrate_intrinsics(load_images(args.images), board, min_images=args.min_images,
                                  max_rms_px=args.max_rms, camera_name=args.camera_name,
                                  fix_k3=not args.fit_k3)
    print(result.report())
    save_camera_info(args.output, result.camera_info)


def _extrinsics(args) -> None:
    info = load_camera_info(args.camera_info)
    image = cv2.imread(str(args.image), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"{args.image}: cannot be read as an image")
    board = Checkerboard.parse(args.pattern, args.square)
    x, y = args.board_center
    placement = BoardPlacement(x, y, args.board_yaw, args.board_z)
    result = calibrate_extrinsics(image, info, board, placement, expected_yaw_deg=args.expected_yaw,
                                  max_rms_px=args.max_rms)
    print(result.report())
    save_extrinsics(args.output, result.extrinsics, derived=result.derived())


def _wheel_radius(args) -> None:
    t, ticks = load_tick_log(args.ticks)
    if args.gnss:
        distance, method = gnss_distance(*load_gnss_log(args.gnss), t[0], t[-1]), "gnss"
    else:
        distance, method = args.distance, "distance"
    result = wheel_radius(ticks, distance, args.ticks_per_rev, modulus=args.modulus or None,
                          wheels=args.wheels.split(","), max_spread=args.max_spread, method=method)
    print(result.report())
    save_wheel_calibration(args.output, result.calibration)


def _imu_bias(args) -> None:
    t, accel, gyro = load_imu_log(args.log)
    thresholds = StationaryThresholds(max_gyro_std=args.max_gyro_std, max_accel_std=args.max_accel_std)
    calib = imu_bias(t, accel, gyro, gravity=args.gravity, level=args.level, axes=args.axes, thresholds=thresholds)
    print(f"imu bias from {calib.samples} samples over {calib.duration_s:.1f} s\n"
          f"  gyro bias   {' '.join(f'{v:+.6f}' for v in calib.gyro_bias)} rad/s\n"
          f"  accel bias  {' '.join(f'{v:+.5f}' for v in calib.accel_bias)} m/s^2\n"
          f"  roll pitch  {calib.roll_deg:+.3f} {calib.pitch_deg:+.3f} deg")
    save_imu_calibration(args.output, calib)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m calibration", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("intrinsics", help="camera intrinsics from checkerboard images -> camera_info YAML")
    p.add_argument("--images", required=True, help="folder of checkerboard images")
    _board_args(p)
    p.add_argument("--output", required=True)
    p.add_argument("--camera-name", default="camera")
    p.add_argument("--min-images", type=int, default=5)
    p.add_argument("--max-rms", type=float, default=1.0, help="refuse a fit above this reprojection RMS (px)")
    p.add_argument("--fit-k3", action="store_true", help="also fit k3 (default: fixed at 0)")
    p.set_defaults(run=_intrinsics)

    p = sub.add_parser("extrinsics", help="camera pose in base from a checkerboard on the ground")
    p.add_argument("--camera-info", required=True)
    p.add_argument("--image", required=True)
    _board_args(p)
    p.add_argument("--board-center", type=_pair, required=True, help="board centre X,Y in base (m)")
    p.add_argument("--board-yaw", type=float, default=0.0, help="direction of the board's rows in base (deg)")
    p.add_argument("--board-z", type=float, default=0.0, help="board thickness (m)")
    p.add_argument("--expected-yaw", type=float, default=0.0, help="roughly where the camera looks (deg)")
    p.add_argument("--max-rms", type=float, default=1.0)
    p.add_argument("--output", required=True)
    p.set_defaults(run=_extrinsics)

    p = sub.add_parser("wheel-radius", help="wheel radius from a straight drive against encoder ticks")
    p.add_argument("--ticks", required=True, help="CSV t,front_left,front_right,rear_left,rear_right")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--distance", type=float, help="measured straight-line distance (m)")
    how.add_argument("--gnss", help="CSV t,lat,lon covering the drive")
    p.add_argument("--ticks-per-rev", type=float, required=True)
    p.add_argument("--modulus", type=int, default=1 << 16, help="counter wrap (0: none)")
    p.add_argument("--wheels", default="front_left,front_right,rear_left,rear_right")
    p.add_argument("--max-spread", type=float, default=0.03)
    p.add_argument("--output", required=True)
    p.set_defaults(run=_wheel_radius)

    p = sub.add_parser("imu-bias", help="IMU bias and gravity alignment from a stationary log")
    p.add_argument("--log", required=True, help="CSV t,ax,ay,az,gx,gy,gz")
    p.add_argument("--axes", choices=("flu", "frd"), default="flu")
    p.add_argument("--level", action="store_true", help="the IMU sits level: all of f - g is bias")
    p.add_argument("--gravity", type=float, default=9.80665)
    p.add_argument("--max-gyro-std", type=float, default=StationaryThresholds.max_gyro_std)
    p.add_argument("--max-accel-std", type=float, default=StationaryThresholds.max_accel_std)
    p.add_argument("--output", required=True)
    p.set_defaults(run=_imu_bias)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except (ValueError, OSError) as exc:  # bad input, missing or unwritable files
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
