"""``python -m hil_mocks``: the simulated vehicle's devices as a process (see :mod:`hil_mocks.hil`)."""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from hil_mocks.faults import FaultKind
from hil_mocks.hil import CAMERA, DEFAULT_GROUP, DEVICES, IMU_PROTOCOLS, HilVehicle, config_fragment, options_from_args
from hil_mocks.stop_flag import StopFlag, stop_on_signals


def _fault_kinds() -> str:
    """The --help epilog: every fault kind and what it does."""
    width = max(len(k.value) for k in FaultKind)
    lines = [f"  {k.value:<{width}}  {'(state, needs DUR) ' if k.is_state else ''}{k.description}" for k in FaultKind]
    return (f"fault kinds (--fault DEVICE:KIND:START[:DUR[:EVERY[:COUNT]]], DEVICE one of {', '.join(DEVICES)};\n"
            "the fault acts on every EVERY-th message of its window):\n" + "\n".join(lines))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m hil_mocks", epilog=_fault_kinds(), formatter_class=argparse.RawDescriptionHelpFormatter,
        description="The simulated vehicle's devices (IMU, GNSS, bumper on pseudo-terminals; the wheel-encoder "
                    "ECU on a CAN bus that crosses processes), driven along the simulated route.")
    ap.add_argument("--devices", default=",".join((*DEVICES, CAMERA)),
                    help=f"comma-separated subset of {','.join((*DEVICES, CAMERA))}")
    ap.add_argument("--imu-protocol", default="vectornav", choices=IMU_PROTOCOLS)
    ap.add_argument("--link-dir", type=Path, default=None, help="where the serial symlinks go (default: a temp dir)")
    ap.add_argument("--can-interface", default="udp_multicast", help="python-can interface for the ECU")
    ap.add_argument("--can-channel", default=DEFAULT_GROUP, help="CAN channel (udp_multicast: the multicast group)")
    ap.add_argument("--can-port", type=int, default=None, help="udp_multicast UDP port (default: a free one)")
    ap.add_argument("--imu-rate", type=float, default=100.0, help="IMU samples per second")
    ap.add_argument("--gnss-rate", type=float, default=5.0, help="GNSS epochs per second")
    ap.add_argument("--can-rate", type=float, default=50.0, help="encoder frames per second")
    ap.add_argument("--env-length-m", type=float, default=45.0, help="length of each environment of the route")
    ap.add_argument("--speed-mps", type=float, default=1.5, help="the vehicle's cruising speed")
    ap.add_argument("--seed", type=int, default=0, help="world, route and sensor noise seed")
    ap.add_argument("--duration", type=float, default=None, help="seconds to run (default: until SIGTERM/SIGINT)")
    ap.add_argument("--camera-s", type=float, default=20.0,
                    help="seconds of the route's camera frames rendered ahead into LINK_DIR/camera (looped)")
    ap.add_argument("--camera-fps", type=float, default=4.0, help="camera frames per second")
    ap.add_argument("--fault", action="append", default=[], metavar="DEVICE:KIND:START[:DUR[:EVERY[:COUNT]]]",
                    help="inject a fault, e.g. imu:vanish:5:1 or wheels:reset:8 (repeatable; kinds below)")
    ap.add_argument("--print-config", default=None, metavar="FILE",
                    help="write the endpoints as a configuration python -m onboard run --config runs "
                         "(TOML; JSON for *.json; '-' for stdout) before 'ready'")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    try:
        options = options_from_args(args, args.fault)
    except ValueError as exc:
        ap.error(str(exc))
    stop = StopFlag()  # set by SIGTERM/SIGINT; the process exits within a few seconds whatever it is doing
    stop_on_signals(stop)
    try:
        hil = HilVehicle(options).start()
    except Exception as exc:
        print(f"hil_mocks: cannot start the devices: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    try:
        endpoints = hil.endpoints()
        for name, where in endpoints.items():
            if name not in ("vehicle", "sim"):
                print(f"{name} " + " ".join(f"{k}={v}" for k, v in where.items()), flush=True)
        if args.print_config:
            fmt = "json" if args.print_config.endswith(".json") else "toml"
            text = config_fragment(endpoints, fmt)
            if args.print_config == "-":
                sys.stdout.write(text)
            else:
                Path(args.print_config).write_text(text)
        print("ready " + json.dumps(endpoints), flush=True)
        hil.run(stop, args.duration)
    finally:
        summary = hil.summary()
        hil.close()
    print("done " + json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
