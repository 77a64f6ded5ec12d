"""An emulated wheel-encoder ECU on a python-can bus, speaking ``drivers/dbc/encoder_ecu.dbc``.

:class:`EncoderEcu` integrates scripted wheel speeds (m/s) into four quadrature counters and
sends one ``WHEEL_ENCODERS`` frame per period, encoded with cantools from the same DBC the driver
decodes with (:func:`drivers.can_protocol.encode_encoder_frame`). It runs either stepped
(:meth:`EncoderEcu.step`: no sleeping, deterministic; what tests use) or in real time on its own
thread (:meth:`EncoderEcu.start`).

Faults, as a real ECU and bus produce them: frames lost on the wire (a counter jump,
:meth:`drop_next`), a repeated frame (:meth:`repeat_last`), counters and clock that wrap
(``start_ticks``/``start_time_us`` near the top), corrupted checksums (:meth:`corrupt_next`),
garbage frames (unknown ids, wrong length, random payload: :meth:`send_garbage`), encoder fault
flags (:attr:`faults`), silence (:meth:`pause`/:meth:`resume`, or simply not stepping), a flooded
bus (:meth:`flood`), and a CAN adapter that vanishes (:class:`UnpluggableAdapter`).

python-can's ``virtual`` interface connects buses of the same channel name inside one process,
so in tests the ECU runs in-process beside the driver. Across processes it runs on any other
python-can interface (``interface=``, ``bus_kwargs=``): ``udp_multicast`` over loopback here,
SocketCAN ``vcan0`` where the kernel has it (docs/drivers-can.md). As a process of its own::

    python -m hil_mocks.encoder_ecu --interface udp_multicast --channel 239.74.163.2 --port 43113 \
        --speed 1.5 --fault reset:5 --fault garbage:2:0:1:20 --duration 30

It prints ``ready <interface>:<channel>`` once the bus is open, runs until ``--duration`` or
SIGTERM/SIGINT, and prints the faults it injected as JSON (``done {...}``) before exiting 0.
:class:`EcuRunner` applies a :class:`~hil_mocks.faults.FaultSchedule` to the ECU.
"""
from __future__ import annotations

import errno
import math
import random
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can

from drivers.can_protocol import TICK_MODULUS, encode_encoder_frame, encoder_checksum, encoder_message
from hil_mocks.faults import Fault, FaultKind, FaultSchedule
from hil_mocks.stop_flag import StopFlag, stop_on_signals

TICK_HALF = TICK_MODULUS // 2 - 1

SpeedScript = Callable[[float], Sequence[float]]
"""Wheel speeds in m/s (fl, fr, rl, rr) as a function of the ECU's time in seconds."""


def _as_script(speeds: SpeedScript | Sequence[float]) -> SpeedScript:
    if callable(speeds):
        return speeds
    const = tuple(float(v) for v in speeds)
    if len(const) != 4:
        raise ValueError(f"speeds must give 4 wheel speeds (fl, fr, rl, rr), got {speeds!r}")
    return lambda t: const


class EncoderEcu:
    """The reference encoder ECU.

    ``speeds``: constant (fl, fr, rl, rr) m/s or a script ``t -> speeds`` (e.g. built with
    :func:`hil_mocks.signals.vector`). ``on_send(ecu_time_us, counter, t_write)`` is called after
    each encoder frame is written to the bus, with the host's ``time.monotonic()`` taken just before
    the write (benchmarks correlate deliveries by the ECU time, unique for 71 minutes).
    """

    def __init__(
        self,
        channel: str,
        speeds: SpeedScript | Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        *,
        interface: str = "virtual",
        bus: can.BusABC | None = None,
        bus_kwargs: dict[str, Any] | None = None,
        rate_hz: float = 100.0,
        ticks_per_rev: float = 2048.0,
        wheel_radius_m: float = 0.165,
        start_ticks: Sequence[int] = (0, 0, 0, 0),
        start_time_us: int = 0,
        start_counter: int = 0,
        on_send: Callable[[int, int, float], None] | None = None,
    ) -> None:
        if rate_hz <= 0 or ticks_per_rev <= 0 or wheel_radius_m <= 0:
            raise ValueError("rate_hz, ticks_per_rev and wheel_radius_m must be > 0")
        self.bus = bus if bus is not None else can.Bus(interface=interface, channel=channel, **(bus_kwargs or {}))
        self._own_bus = bus is None
        self.message = encoder_message()
        self.script = _as_script(speeds)
        self.period_us = round(1e6 / rate_hz)
        self.ticks_per_m = ticks_per_rev / (2.0 * math.pi * wheel_radius_m)
        self.position = [float(t) for t in start_ticks]  # ticks, unwrapped, fractional
        self.time_us = int(start_time_us)
        self.counter = int(start_counter)
        self.faults = (0, 0, 0, 0)
        self.on_send = on_send
        self.sent = 0
        self._drop = 0
        self._corrupt = 0
        self._last: can.Message | None = None
        self._paused = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ---------------------------------------------------------------- frames
    @property
    def ticks(self) -> tuple[int, int, int, int]:
        fl, fr, rl, rr = (math.floor(p) for p in self.position)
        return (fl, fr, rl, rr)

    def _advance(self) -> None:
        dt = self.period_us * 1e-6
        t_mid = (self.time_us + self.period_us / 2) * 1e-6
        v = self.script(t_mid)
        self.position = [p + float(vi) * self.ticks_per_m * dt for p, vi in zip(self.position, v)]
        self.time_us += self.period_us
        self.counter = (self.counter + 1) % 256

    def current_frame(self) -> can.Message:
        data = bytearray(encode_encoder_frame(self.ticks, self.time_us, self.counter, self.faults, self.message))
        if self._corrupt:
            self._corrupt -= 1
            data[-1] ^= 0x5A
        return can.Message(arbitration_id=self.message.frame_id, data=data, is_extended_id=False, is_fd=True)

    def _send(self, msg: can.Message) -> None:
        t_write = time.monotonic()  # taken before the write: a receiver cannot beat it
        self.bus.send(msg)
        self.sent += 1
        if self.on_send is not None:
            self.on_send(self.time_us, self.counter, t_write)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` periods and send a frame for each (unless dropped by :meth:`drop_next`)."""
        with self._lock:
            for _ in range(n):
                self._advance()
                msg = self.current_frame()
                if self._drop:
                    self._drop -= 1
                    continue
                self._last = msg
                self._send(msg)

    # ---------------------------------------------------------------- faults
    def drop_next(self, n: int = 1) -> None:
        """The next ``n`` frames are lost on the wire: the driver sees a counter jump of ``n``."""
        self._drop += n

    def repeat_last(self) -> None:
        """Send the last frame again (same counter): a duplicate."""
        with self._lock:
            if self._last is not None:
                self.bus.send(self._last)

    def corrupt_next(self, n: int = 1) -> None:
        """The next ``n`` frames carry a wrong CHECKSUM."""
        self._corrupt += n

    def send_garbage(self, n: int, rng: random.Random | None = None) -> dict[str, int]:
        """Send ``n`` garbage frames: unknown ids, the encoder id with a wrong length, and the
        encoder id with random bytes whose checksum is guaranteed wrong. Returns counts per kind."""
        rng = rng or random.Random(0)
        fid = self.message.frame_id
        kinds = {"unknown_id": 0, "wrong_dlc": 0, "bad_payload": 0}
        for _ in range(n):
            kind = rng.choice(tuple(kinds))
            if kind == "unknown_id":
                ident = rng.choice([i for i in range(0x000, 0x7FF) if i != fid])
                fd = rng.random() < 0.5
                size = rng.choice([0, 1, 8, 12, 16, 64] if fd else list(range(9)))
                msg = can.Message(arbitration_id=ident, data=rng.randbytes(size), is_fd=fd, is_extended_id=False)
            elif kind == "wrong_dlc":
                size = rng.choice([0, 1, 7, 8, 12, 20, 24, 32, 48, 64])
                msg = can.Message(arbitration_id=fid, data=rng.randbytes(size), is_fd=size > 8, is_extended_id=False)
            else:
                data = bytearray(rng.randbytes(16))
                good = encoder_checksum(fid, data)
                data[-1] = good ^ rng.randrange(1, 256)  # never the right value
                msg = can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False)
            self.bus.send(msg)
            kinds[kind] += 1
        return kinds

    def flood(self, n: int, frame_id: int | None = None) -> None:
        """``n`` frames back to back with no pause: encoder frames (advancing the state), or, with
        ``frame_id``, another ECU's 8-byte traffic that the driver must ignore."""
        if frame_id is None:
            self.step(n)
            return
        data = bytes(8)
        for _ in range(n):
            self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def restart(self) -> None:
        """The ECU resets: its clock, rolling counter and tick counters start again from 0."""
        with self._lock:
            self.time_us, self.counter = 0, 0
            self.position = [0.0] * 4

    def pause(self) -> None:
        """Stop sending (the ECU goes silent) while the real-time thread keeps its clock."""
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    def send_impossible(self) -> None:
        """One frame with a valid CRC whose ticks jump half a counter turn: no wheel turns that fast."""
        with self._lock:
            self._advance()
            fl, fr, rl, rr = (t + TICK_HALF for t in self.ticks)
            ticks = (fl, fr, rl, rr)
            data = encode_encoder_frame(ticks, self.time_us, self.counter, self.faults, self.message)
            self._send(can.Message(arbitration_id=self.message.frame_id, data=data, is_extended_id=False, is_fd=True))

    # ---------------------------------------------------------------- real time
    def start(self) -> EncoderEcu:
        """Send at ``rate_hz`` on a thread (absolute schedule, so jitter does not accumulate)."""
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("ECU already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="encoder-ecu", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        period = self.period_us * 1e-6
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -0.1:  # fell far behind (machine busy): do not burst to catch up
                next_t = time.monotonic()
            if self._paused.is_set():
                with self._lock:
                    self._advance()  # time passes, nothing is sent
                continue
            try:
                self.step()
            except can.CanError:
                pass  # bus gone; a real ECU keeps running

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        if self._own_bus:
            self.bus.shutdown()

    def __enter__(self) -> EncoderEcu:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _AdapterBus(can.BusABC):
    """A virtual bus that fails like an unplugged USB adapter while its :class:`UnpluggableAdapter`
    is unplugged (``recv``/``send`` raise ``can.CanOperationError`` from ``OSError(ENODEV)``)."""

    def __init__(self, adapter: UnpluggableAdapter, **kwargs: Any) -> None:
        self._adapter = adapter
        self._inner = can.Bus(interface="virtual", channel=adapter.channel, **kwargs)
        super().__init__(channel=adapter.channel)
        self.channel_info = f"unpluggable adapter on {adapter.channel}"

    def _check(self) -> None:
        if not self._adapter.plugged:
            raise can.CanOperationError("adapter unplugged") from OSError(errno.ENODEV, "No such device")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check()
        msg = self._inner.recv(timeout)
        self._check()
        return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check()
        self._inner.send(msg, timeout)

    def shutdown(self) -> None:
        super().shutdown()
        self._inner.shutdown()


class UnpluggableAdapter:
    """A CAN adapter that can be unplugged: pass :meth:`open` as the driver's ``bus_factory``.

    While unplugged, open buses raise on ``recv`` and :meth:`open` raises ``OSError(ENODEV)``;
    after :meth:`replug` the driver's next reconnect attempt succeeds.
    """

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.plugged = True
        self.opens = 0

    def open(self) -> can.BusABC:
        if not self.plugged:
            raise OSError(errno.ENODEV, f"No such device: adapter for {self.channel}")
        self.opens += 1
        return _AdapterBus(self)

    def unplug(self) -> None:
        self.plugged = False

    def replug(self) -> None:
        self.plugged = True


class EcuRunner:
    """Runs an :class:`EncoderEcu` under a :class:`~hil_mocks.faults.FaultSchedule`: call
    :meth:`tick` with the emulator time once per frame period; it applies the faults due and
    sends the frame (or, while the ECU is silent, lets its clock run on).

    ``bad_checksum``: the next ``count`` frames carry a wrong CRC; ``counter_jump``: ``count``
    frames lost on the wire; ``garbage``: ``count`` garbage frames; ``burst``: ``count`` extra
    encoder frames back to back; ``reset``: the ECU restarts (clock, counter and ticks from 0);
    ``out_of_range``: one frame whose ticks jump further than any wheel turns; ``stall`` and
    ``vanish`` (state faults): the ECU is silent for the window; ``flood``: ``count`` frames of
    another ECU's traffic per tick.
    """

    def __init__(
        self, ecu: EncoderEcu, schedule: FaultSchedule | None = None, rng: random.Random | None = None
    ) -> None:
        self.ecu = ecu
        self.schedule = schedule if schedule is not None else FaultSchedule()
        self.rng = rng or random.Random(0)
        self._silent = False

    def tick(self, t: float) -> None:
        ecu, sched = self.ecu, self.schedule
        silent = sched.active(FaultKind.STALL, t) is not None or sched.active(FaultKind.VANISH, t) is not None
        if silent and not self._silent:
            sched.note(FaultKind.STALL)
        self._silent = silent
        try:
            flood = sched.active(FaultKind.FLOOD, t)
            if flood is not None:
                ecu.flood(flood.count, frame_id=0x7E0)
            for f in sched.fire(t):
                self._apply(f)
            if silent:
                with ecu._lock:
                    ecu._advance()  # time passes, nothing is sent
            else:
                ecu.step()
        except can.CanError:
            pass  # bus gone; a real ECU keeps running

    def _apply(self, f: Fault) -> None:
        ecu = self.ecu
        if f.kind is FaultKind.BAD_CHECKSUM:
            ecu.corrupt_next(f.count)
        elif f.kind is FaultKind.COUNTER_JUMP:
            ecu.drop_next(f.count)
        elif f.kind is FaultKind.GARBAGE:
            ecu.send_garbage(f.count, self.rng)
        elif f.kind is FaultKind.BURST:
            ecu.step(f.count)
        elif f.kind is FaultKind.RESET:
            ecu.restart()
        elif f.kind is FaultKind.OUT_OF_RANGE:
            ecu.send_impossible()


def run_paced(period_s: float, tick: Callable[[float], None], stop: threading.Event | StopFlag,
              duration: float | None) -> None:
    """Call ``tick(t)`` every ``period_s`` on the calling thread until ``stop`` or ``duration``
    (an absolute schedule; after a long stall it resumes rather than catching up in a burst)."""
    t0 = time.monotonic()
    k = 0
    while not stop.is_set():
        t = time.monotonic() - t0
        if duration is not None and t >= duration:
            break
        tick(t)
        k += 1
        delay = t0 + k * period_s - time.monotonic()
        if delay > 0:
            stop.wait(delay)
        elif delay < -0.1:
            k = int((time.monotonic() - t0) / period_s)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil_mocks.encoder_ecu``: the ECU on a bus of its own, as a process."""
    import argparse
    import json

    from hil_mocks.faults import parse_fault

    ap = argparse.ArgumentParser(prog="python -m hil_mocks.encoder_ecu", description="the reference wheel-encoder ECU")
    ap.add_argument("--interface", default="udp_multicast", help="python-can interface (default udp_multicast)")
    ap.add_argument("--channel", default="239.74.163.2", help="bus channel (udp_multicast: the multicast group)")
    ap.add_argument("--port", type=int, default=None, help="udp_multicast UDP port (python-can's default 43113)")
    ap.add_argument("--speed", type=float, default=1.0, help="constant speed of all four wheels, m/s")
    ap.add_argument("--rate", type=float, default=100.0, help="frames per second")
    ap.add_argument("--ticks-per-rev", type=float, default=2048.0)
    ap.add_argument("--wheel-radius", type=float, default=0.165)
    ap.add_argument("--duration", type=float, default=None, help="seconds to run (default: until SIGTERM)")
    ap.add_argument("--fault", action="append", default=[], metavar="KIND:START[:DUR[:EVERY[:COUNT]]]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        schedule = FaultSchedule([parse_fault(s) for s in args.fault], seed=args.seed)
    except ValueError as exc:
        ap.error(str(exc))
    kwargs = {"port": args.port} if args.port is not None else {}
    try:
        ecu = EncoderEcu(args.channel, (args.speed,) * 4, interface=args.interface, bus_kwargs=kwargs,
                         rate_hz=args.rate, ticks_per_rev=args.ticks_per_rev, wheel_radius_m=args.wheel_radius)
    except (can.CanError, OSError, ImportError, ValueError) as exc:
        print(f"encoder_ecu: cannot open {args.interface}:{args.channel}: {exc}", file=sys.stderr)
        return 2
    stop = StopFlag()  # set by SIGTERM/SIGINT (hil_mocks.stop_flag: a handler must not take a lock)
    stop_on_signals(stop)
    runner = EcuRunner(ecu, schedule, random.Random(args.seed))
    print(f"ready {args.interface}:{args.channel}", flush=True)
    with ecu:
        run_paced(ecu.period_us * 1e-6, runner.tick, stop, args.duration)
    print("done " + json.dumps({"frames": ecu.sent, "injected": dict(schedule.injected)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
