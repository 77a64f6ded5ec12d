"""Replay a recorded CAN log (candump, ASC, BLF, TRC, ...) onto a bus with python-can's own tools.

``can.LogReader`` picks the reader from the file suffix (``.log``: candump ``-l`` text);
``can.MessageSync`` paces the frames by their recorded timestamps. ``speed`` scales the pacing:
``1.0`` preserves the recorded timing, ``10.0`` plays ten times faster, ``None`` sends as fast as
the bus accepts. With ``preserve_timestamps`` (the default) the frames keep their *recorded*
timestamps on python-can's virtual bus, so a receiver sees the log's clock in ``msg.timestamp``.

In-process on the virtual bus (tests)::

    replay_log("rav4-bus0.candump.log", channel="rav4", speed=None)

From the command line onto a real interface (e.g. SocketCAN ``vcan0`` where it exists)::

    python -m hil_mocks.can_replay LOG --interface socketcan --channel vcan0 --speed 1
"""
from __future__ import annotations

import argparse
import threading
from collections import deque
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can


def _scaled(messages: Iterable[can.Message], speed: float, originals: deque[float]) -> Iterator[can.Message]:
    """Messages with timestamps compressed by ``speed`` (for MessageSync's pacing); the recorded
    timestamps are queued in ``originals`` in the same order, to be put back before sending."""
    t0: float | None = None
    for msg in messages:
        if t0 is None:
            t0 = msg.timestamp
        originals.append(msg.timestamp)
        msg.timestamp = t0 + (msg.timestamp - t0) / speed
        yield msg


def iter_replay(path: str | Path, speed: float | None = 1.0) -> Iterator[can.Message]:
    """The log's frames, yielded at the recorded pace divided by ``speed`` (``None``: no pacing),
    each with its recorded timestamp."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CAN log not found: {path}")
    if speed is not None and not speed > 0:
        raise ValueError(f"speed must be > 0 or None, got {speed!r}")
    reader = can.LogReader(path)
    try:
        if speed is None:
            yield from reader
            return
        originals: deque[float] = deque()
        for msg in can.MessageSync(_scaled(reader, speed, originals), timestamps=True, skip=1.0):
            msg.timestamp = originals.popleft()
            yield msg
    finally:
        reader.stop()


def replay_log(
    path: str | Path,
    *,
    bus: can.BusABC | None = None,
    channel: str | int = "replay",
    interface: str = "virtual",
    speed: float | None = 1.0,
    preserve_timestamps: bool = True,
    stop_event: threading.Event | None = None,
) -> int:
    """Send every frame of the log to ``bus`` (or a new bus on ``interface``/``channel``).

    Returns the number of frames sent. ``stop_event`` ends the replay early.
    """
    own = bus is None
    if bus is None:
        kwargs: dict[str, Any] = {"preserve_timestamps": preserve_timestamps} if interface == "virtual" else {}
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    sent = 0
    try:
        for msg in iter_replay(path, speed):
            if stop_event is not None and stop_event.is_set():
                break
            bus.send(msg)
            sent += 1
    finally:
        if own:
            bus.shutdown()
    return sent


class CanReplayer:
    """:func:`replay_log` on a thread: ``start()``, then ``join()`` or ``stop()``; ``sent`` counts."""

    def __init__(self, path: str | Path, **kwargs: Any) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"CAN log not found: {self.path}")
        self.kwargs = kwargs
        self.sent: int | None = None
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name="can-replay", daemon=True)

    def _main(self) -> None:
        try:
            self.sent = replay_log(self.path, stop_event=self._stop, **self.kwargs)
        except BaseException as exc:  # reported through .error, not lost in a thread
            self.error = exc

    def start(self) -> CanReplayer:
        self._thread.start()
        return self

    def join(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--interface", default="socketcan")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--speed", type=float, default=1.0, help="pacing factor; 0 = as fast as possible")
    a = ap.parse_args(argv)
    n = replay_log(a.log, interface=a.interface, channel=a.channel, speed=a.speed or None)
    print(f"sent {n} frames from {a.log}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
