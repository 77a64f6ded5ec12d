"""Wheel encoders over CAN: DBC round trip, checksum, wraps, counters, faults on a virtual bus."""
from __future__ import annotations

import itertools
import math
import random
import time
import uuid

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can_protocol import (
    ENCODER_DBC,
    TICK_MODULUS,
    crc8_j1850,
    encode_encoder_frame,
    encoder_checksum,
    encoder_message,
    wrap_delta,
)
from drivers.can_wheels import (
    CanDriverStats,
    CanWheelsConfig,
    CanWheelsDriver,
    EncoderFrameDecoder,
    MappedSpeedDecoder,
    SignalMapping,
)
from drivers.messages import DeviceStatus, LinkState, WheelSpeeds, WheelTicks
from drivers.registry import make_config
from drivers.settings_tables import build
from hil_mocks.encoder_ecu import EncoderEcu, UnpluggableAdapter

TPR = 2048.0
RADIUS = 0.165
FID = encoder_message().frame_id


def wait_until(pred, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


@pytest.fixture
def channel() -> str:
    return f"test-can-{uuid.uuid4().hex[:8]}"


def config(channel: str = "unused", **kw) -> CanWheelsConfig:
    kw.setdefault("stale_timeout_s", 0.15)
    return CanWheelsConfig(channel=channel, interface="virtual", ticks_per_rev=TPR, wheel_radius_m=RADIUS, **kw)


def frame(ticks, t_us, counter, faults=(0, 0, 0, 0)) -> can.Message:
    return can.Message(arbitration_id=FID, data=encode_encoder_frame(ticks, t_us, counter, faults), is_fd=True)


class Driver(CanWheelsDriver):
    """The driver under test; ``start`` returns once its bus is open (no frame is missed)."""

    def start(self):
        super().start()
        assert self.connected.wait(5.0)
        return self


def of(msgs, kind):
    return [m for m in msgs if isinstance(m, kind)]


# ------------------------------------------------------------------------------ protocol


def test_crc8_matches_the_autosar_check_value_and_covers_the_id():
    assert crc8_j1850(b"123456789") == 0x4B  # AUTOSAR SWS CRC library, CRC8 SAE J1850 check
    data = bytes(range(15))
    assert encoder_checksum(0x1A0, data) != encoder_checksum(0x1A1, data)


@given(old=st.integers(0, TICK_MODULUS - 1), delta=st.integers(-TICK_MODULUS // 2, TICK_MODULUS // 2 - 1))
def test_wrap_delta_inverts_modular_addition(old, delta):
    assert wrap_delta((old + delta) % TICK_MODULUS, old, TICK_MODULUS) == delta


@settings(max_examples=60)
@given(
    ticks=st.tuples(*[st.integers(0, 65535)] * 4),
    t_us=st.integers(0, 2**32 - 1),
    counter=st.integers(0, 255),
    faults=st.tuples(*[st.integers(0, 1)] * 4),
)
def test_dbc_round_trip(ticks, t_us, counter, faults):
    data = encode_encoder_frame(ticks, t_us, counter, faults)
    assert len(data) == 16
    db = cantools.database.load_file(str(ENCODER_DBC))  # the shipped file, independently loaded
    msg = db.get_message_by_name("WHEEL_ENCODERS")
    assert msg.is_fd and msg.frame_id == 0x1A0
    sig = msg.decode(data)
    assert tuple(sig[f"TICKS_{w}"] for w in ("FL", "FR", "RL", "RR")) == ticks
    assert (sig["ECU_TIME"], sig["COUNTER"]) == (t_us, counter)
    assert tuple(sig[f"FAULT_{w}"] for w in ("FL", "FR", "RL", "RR")) == faults
    assert sig["CHECKSUM"] == encoder_checksum(0x1A0, data)


# ------------------------------------------------------------------------------ decoder rules


def decoder(**kw) -> tuple[EncoderFrameDecoder, CanDriverStats]:
    stats = CanDriverStats()
    return EncoderFrameDecoder(config(**kw), stats), stats


def omega_of(dticks: float, dt: float) -> float:
    return 2 * math.pi * dticks / (TPR * dt)


def test_ticks_to_omega_and_speed_across_a_tick_wrap():
    dec, stats = decoder()
    outs = []
    for k in range(8):  # front-left wraps 65500 -> 44 -> ...; rear-right runs backwards through 0
        ticks = ((65500 + 24 * k) % 65536, 100 + 10 * k, 7, (30 - 12 * k) % 65536)
        outs += dec.decode(frame(ticks, 10_000 * k, k), t_host=float(k))
    speeds = of(outs, WheelSpeeds)
    assert len(of(outs, WheelTicks)) == 8 and len(speeds) == 7
    for s in speeds:
        expect = (omega_of(24, 0.01), omega_of(10, 0.01), 0.0, omega_of(-12, 0.01))
        assert s.omega == pytest.approx(expect)
        assert s.wheel_mps == pytest.approx(tuple(w * RADIUS for w in expect))
    assert speeds[-1].t_device == pytest.approx(0.07)
    assert stats.snapshot()["resyncs"] == 0


def test_ecu_clock_wrap_keeps_speeds_and_device_time_continuous():
    dec, _ = decoder()
    t0 = 2**32 - 25_000
    outs = [m for k in range(6) for m in dec.decode(frame((50 * k, 0, 0, 0), (t0 + 10_000 * k) % 2**32, k), 0.0)]
    speeds = of(outs, WheelSpeeds)
    assert [s.omega[0] for s in speeds] == pytest.approx([omega_of(50, 0.01)] * 5)
    times = [s.t_device for s in speeds]
    assert all(b - a == pytest.approx(0.01) for a, b in itertools.pairwise(times))


def test_counter_jump_is_counted_and_speed_spans_the_gap():
    dec, stats = decoder()
    outs = dec.decode(frame((0, 0, 0, 0), 0, 10), 0.0)
    outs += dec.decode(frame((100, 100, 100, 100), 40_000, 14), 0.0)  # 3 frames lost
    assert stats.resyncs == 1 and stats.seq_gaps == 3
    (s,) = of(outs, WheelSpeeds)
    assert s.omega[0] == pytest.approx(omega_of(100, 0.04))


def test_counter_wrap_255_to_0_is_not_a_jump():
    dec, stats = decoder()
    dec.decode(frame((0,) * 4, 0, 255), 0.0)
    dec.decode(frame((5,) * 4, 10_000, 0), 0.0)
    assert stats.resyncs == 0 and stats.seq_gaps == 0


def test_repeated_counter_with_new_content_is_a_stale_counter():
    dec, stats = decoder()
    dec.decode(frame((0,) * 4, 0, 3), 0.0)
    assert dec.decode(frame((9,) * 4, 10_000, 3), 0.0) == []
    assert stats.stale_counters == 1 and stats.frames == 1


def test_exact_duplicate_is_a_resync():
    dec, stats = decoder()
    dec.decode(frame((0,) * 4, 0, 3), 0.0)
    assert dec.decode(frame((0,) * 4, 0, 3), 0.0) == []
    assert stats.resyncs == 1 and stats.stale_counters == 0 and stats.frames == 1


def test_bad_checksum_is_dropped_and_counted():
    dec, stats = decoder()
    good = frame((1, 2, 3, 4), 0, 0)
    bad = bytearray(good.data)
    bad[0] ^= 0x01  # a bit flipped on the wire
    assert dec.decode(can.Message(arbitration_id=FID, data=bad, is_fd=True), 0.0) == []
    bad = bytearray(good.data)
    bad[15] ^= 0x80  # a corrupted checksum byte
    assert dec.decode(can.Message(arbitration_id=FID, data=bad, is_fd=True), 0.0) == []
    assert stats.checksum_errors == 2 and stats.frames == 0
    assert len(dec.decode(good, 0.0)) == 1  # and the next good frame is accepted


def test_long_ecu_gap_restarts_the_baseline():
    dec, stats = decoder(max_gap_s=0.5)
    dec.decode(frame((0,) * 4, 0, 0), 0.0)
    outs = dec.decode(frame((40_000,) * 4, 2_000_000, 1), 2.0)  # 2 s: ticks may have wrapped
    assert of(outs, WheelSpeeds) == [] and len(of(outs, WheelTicks)) == 1 and stats.resyncs == 1
    outs = dec.decode(frame((40_010,) * 4, 2_010_000, 2), 2.01)
    assert of(outs, WheelSpeeds)[0].omega[0] == pytest.approx(omega_of(10, 0.01))


def test_encoder_fault_flag_suppresses_speed():
    dec, stats = decoder()
    dec.decode(frame((0,) * 4, 0, 0), 0.0)
    outs = dec.decode(frame((10,) * 4, 10_000, 1, faults=(0, 1, 0, 0)), 0.0)
    assert of(outs, WheelSpeeds) == [] and stats.encoder_faults == 1


def test_implausible_tick_jump_is_out_of_range_and_not_published():
    dec, stats = decoder(max_abs_omega=50.0)
    dec.decode(frame((0,) * 4, 0, 0), 0.0)
    outs = dec.decode(frame((1000, 0, 0, 0), 10_000, 1), 0.0)  # 307 rad/s
    assert outs == [] and stats.out_of_range == 1 and stats.frames == 1
    # the stream goes on from the last good frame
    (t, s) = dec.decode(frame((10, 0, 0, 0), 20_000, 2), 0.0)
    assert t.ticks[0] == 10 and s.omega[0] == pytest.approx(omega_of(10, 0.02))


# ------------------------------------------------------------------------------ configuration


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"interface": "no-such-bus"}, "interface"),
        ({"ticks_per_rev": 0}, "ticks_per_rev"),
        ({"wheel_radius_m": -0.1}, "wheel_radius_m"),
        ({"stale_timeout_s": float("nan")}, "stale_timeout_s"),
        ({"queue_size": 0}, "queue_size"),
        ({"dbc": "/nonexistent/x.dbc"}, "dbc"),
        ({"bus_kwargs": {"channel": "x"}}, "bus_kwargs"),
    ],
)
def test_config_errors_name_the_field(kw, field):
    base = {"channel": "c", "interface": "virtual"} | kw
    with pytest.raises(ValueError, match=field):
        CanWheelsConfig(**base)


def test_mapping_errors_name_the_problem(shared_data):
    toyota = shared_data / "dbc" / "_toyota_2017.dbc"
    sigs = ("WHEEL_SPEED_FL", "WHEEL_SPEED_FR", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR")
    with pytest.raises(ValueError, match="mapping.signals"):
        SignalMapping("WHEEL_SPEEDS", sigs[:3])
    with pytest.raises(ValueError, match="mapping.unit"):
        SignalMapping("WHEEL_SPEEDS", sigs, unit="furlongs/fortnight")
    for mapping, what in [
        (SignalMapping("NO_SUCH_MESSAGE", sigs), "mapping.message"),
        (SignalMapping("WHEEL_SPEEDS", ("WHEEL_SPEED_FL", "X", "WHEEL_SPEED_RL", "WHEEL_SPEED_RR")), "mapping.signals"),
    ]:
        cfg = CanWheelsConfig(channel="c", interface="virtual", dbc=toyota, dbc_strict=False, mapping=mapping)
        with pytest.raises(ValueError, match=what):
            CanWheelsDriver(cfg)


def test_signal_mapping_converts_units_from_any_dbc(shared_data):
    """Encode a Toyota WHEEL_SPEEDS frame with cantools and decode it through mappings."""
    db = cantools.database.load_file(str(shared_data / "dbc" / "_toyota_2017.dbc"), strict=False)
    msg = db.get_message_by_name("WHEEL_SPEEDS")
    kmh = {"WHEEL_SPEED_FL": 36.0, "WHEEL_SPEED_FR": 72.0, "WHEEL_SPEED_RL": 18.0, "WHEEL_SPEED_RR": 0.0}
    data = msg.encode(kmh | {f"{k}_FAULT": 0 for k in kmh}, strict=False)
    frame_ = can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False, timestamp=12.5)
    order = tuple(kmh)
    for mapping, expect in [
        (SignalMapping("WHEEL_SPEEDS", order), (10.0, 20.0, 5.0, 0.0)),  # km/h read from the DBC
        (SignalMapping(0xAA, order, unit="mph", scale=2.0), tuple(2 * 0.44704 * v for v in kmh.values())),
    ]:
        cfg = make_config(
            "can_wheels", {"channel": "c", "interface": "virtual", "dbc": str(shared_data / "dbc" / "_toyota_2017.dbc"),
                           "strict": False, "mapping": mapping}
        )
        (s,) = MappedSpeedDecoder(cfg, CanDriverStats()).decode(frame_, t_host=1.0)
        assert s.wheel_mps == pytest.approx(expect, abs=0.01 * 0.45)  # DBC resolution 0.01 km/h
        assert s.t_device == 12.5 and s.omega is None
    rad = build(SignalMapping, {"message": "WHEEL_SPEEDS", "signals": dict(zip(("fl", "fr", "rl", "rr"), order)),
                                "unit": "rad/s"}, "mapping")
    cfg = CanWheelsConfig(channel="c", interface="virtual", dbc=shared_data / "dbc" / "_toyota_2017.dbc",
                          dbc_strict=False, mapping=rad, wheel_radius_m=0.5)
    (s,) = MappedSpeedDecoder(cfg, CanDriverStats()).decode(frame_, t_host=1.0)
    assert s.omega == pytest.approx((36.0, 72.0, 18.0, 0.0), abs=0.01)
    assert s.wheel_mps == pytest.approx((18.0, 36.0, 9.0, 0.0), abs=0.01)


# ------------------------------------------------------------------------------ over the virtual bus


def test_driver_decodes_the_ecu_over_the_virtual_bus(channel):
    speeds = (1.0, 1.2, -0.5, 2.0)
    with (
        Driver(config(channel)) as drv,
        EncoderEcu(channel, speeds, ticks_per_rev=TPR, wheel_radius_m=RADIUS, start_ticks=(65000, 0, 5, 65535)) as ecu,
    ):
        ecu.step(200)  # 2 s of ECU time; the front-left counter wraps on the way
        assert wait_until(lambda: drv.stats.frames == 200)
    out = drv.sink.drain()
    ticks, sp = of(out, WheelTicks), of(out, WheelSpeeds)
    assert [t.counter for t in ticks] == [(k + 1) % 256 for k in range(200)]
    assert len(sp) == 199
    # quantisation: one tick per 10 ms frame; over all frames the mean is exact to a tick
    for w in range(4):
        mean = sum(s.wheel_mps[w] for s in sp) / len(sp)
        assert mean == pytest.approx(speeds[w], abs=2 * math.pi * RADIUS / TPR / 1.99)
        assert all(abs(s.wheel_mps[w] - speeds[w]) < 2 * math.pi * RADIUS / TPR / 0.01 for s in sp)
    assert of(out, DeviceStatus)[0].state is LinkState.OK
    assert drv.stats.checksum_errors == drv.stats.parse_errors == drv.stats.resyncs == 0


def test_ecu_faults_on_the_bus_are_counted_and_nothing_fabricated(channel):
    with Driver(config(channel)) as drv, EncoderEcu(channel, (1.0,) * 4) as ecu:
        ecu.step(5)
        ecu.corrupt_next(3)
        ecu.step(3)
        ecu.drop_next(4)
        ecu.step(6)  # 4 lost, then 2 with a jump on the first
        ecu.repeat_last()
        kinds = ecu.send_garbage(300, random.Random(7))
        ecu.step(5)
        assert wait_until(lambda: drv.stats.frames == 5 + 2 + 5)
        assert wait_until(lambda: drv.stats.ignored == kinds["unknown_id"])
        assert drv.running
    s = drv.stats.snapshot()
    assert s["checksum_errors"] == 3 + kinds["bad_payload"]
    assert s["parse_errors"] == kinds["wrong_dlc"]
    # the 3 corrupted frames also read as lost: one counter jump 5 -> 13 (7 missing), one repeat
    assert s["resyncs"] == 2 and s["seq_gaps"] == 3 + 4
    ticks = of(drv.sink.drain(), WheelTicks)
    assert [t.counter for t in ticks] == [1, 2, 3, 4, 5, 13, 14, 15, 16, 17, 18, 19]


def test_stale_on_silence_and_ok_when_the_ecu_resumes(channel):
    ecu = EncoderEcu(channel, (0.5,) * 4, rate_hz=200.0)
    with Driver(config(channel, stale_timeout_s=0.25)) as drv:  # 50 frame periods: no false alarm
        ecu.start()
        assert wait_until(lambda: drv.stats.frames > 10)
        ecu.pause()
        assert wait_until(lambda: drv.stats.stale_events == 1)
        n = drv.stats.frames
        ecu.resume()
        assert wait_until(lambda: drv.stats.frames > n + 10)
        ecu.close()
    states = [m.state for m in drv.sink.drain() if isinstance(m, DeviceStatus)]
    assert states == [LinkState.OK, LinkState.STALE, LinkState.OK]
    # the ECU's counter kept running while it was silent: one jump, the frames it never sent
    assert drv.stats.resyncs == 1 and drv.stats.seq_gaps > 0


def test_stale_when_the_bus_was_always_silent(channel):
    with Driver(config(channel, stale_timeout_s=0.05)) as drv:
        assert wait_until(lambda: drv.stats.stale_events == 1)
    (status,) = drv.sink.drain()
    assert status.state is LinkState.STALE


def test_flood_keeps_the_queue_bounded_and_counts_drops(channel):
    with (
        Driver(config(channel, queue_size=64, emit_ticks=False, stale_timeout_s=5.0)) as drv,
        EncoderEcu(channel, (1.0,) * 4) as ecu,
    ):
        ecu.flood(3000)
        ecu.flood(2000, frame_id=0x123)  # another ECU hammering the bus
        assert wait_until(lambda: drv.stats.frames == 3000 and drv.stats.ignored == 2000, timeout=20)
        assert len(drv.sink) == 64 + 1  # 64 data messages and the OK status, which data never evicts
        assert drv.stats.drops == drv.stats.messages - 64
        queued = drv.sink.drain()
    assert [m.state for m in queued if isinstance(m, DeviceStatus)] == [LinkState.OK]
    assert queued[-1].t_device == pytest.approx(3000 * 0.01)  # the newest survived


def test_reconnects_when_the_adapter_vanishes(channel):
    adapter = UnpluggableAdapter(channel)
    cfg = config(channel, reconnect_initial_s=0.01, reconnect_max_s=0.05, stale_timeout_s=5.0)
    with Driver(cfg, bus_factory=adapter.open) as drv, EncoderEcu(channel, (1.0,) * 4) as ecu:
        assert wait_until(lambda: adapter.opens == 1)
        ecu.step(3)
        assert wait_until(lambda: drv.stats.frames == 3)
        adapter.unplug()
        time.sleep(0.2)  # several failed reopen attempts
        adapter.replug()
        assert wait_until(lambda: drv.stats.reconnects == 1)
        ecu.step(3)
        assert wait_until(lambda: drv.stats.frames == 6)
        assert drv.running
    states = [m.state for m in drv.sink.drain() if isinstance(m, DeviceStatus)]
    assert states == [LinkState.OK, LinkState.DISCONNECTED, LinkState.RECONNECTED]
    assert adapter.opens == 2


def test_clean_stop_releases_the_bus(channel):
    from can.interfaces import virtual

    drv = Driver(config(channel)).start()
    assert wait_until(lambda: channel in virtual.channels)
    drv.stop()
    assert not drv.running and channel not in virtual.channels
    assert drv.last_error is None


def test_callback_delivery(channel):
    got: list = []
    with Driver(config(channel), callback=got.append), EncoderEcu(channel, (1.0,) * 4) as ecu:
        ecu.step(4)
        assert wait_until(lambda: len(of(got, WheelSpeeds)) == 3)
    assert len(of(got, WheelTicks)) == 4


@settings(max_examples=300, deadline=None)
@given(
    frames=st.lists(
        st.tuples(st.sampled_from([FID, FID, 0x0AA, 0x7FF, 0x000]), st.binary(min_size=0, max_size=64)),
        max_size=20,
    )
)
def test_fuzzed_frames_never_raise_never_pass_a_bad_crc_and_the_next_good_frame_decodes(frames):
    got: list = []
    drv = CanWheelsDriver(config(), callback=got.append)  # not started: frames fed to its listener entry
    for ident, data in frames:
        drv._on_frame(can.Message(arbitration_id=ident, data=data, is_fd=len(data) > 8))
    valid = sum(ident == FID and len(data) == 16 and encoder_checksum(FID, data) == data[15] for ident, data in frames)
    s = drv.stats.snapshot()
    assert s["frames"] <= valid  # nothing accepted that failed its checksum (repeats may drop some)
    rejected = s["stale_counters"] + s["out_of_range"] + 1  # + 1: a frame held for the next one to judge
    assert s["frames"] + s["checksum_errors"] + s["parse_errors"] + s["ignored"] + s["resyncs"] + rejected >= len(
        frames
    )
    before = s["frames"]
    drv.decoder.reset()
    drv._on_frame(frame((1, 2, 3, 4), 5, 6))
    assert drv.stats.frames == before + 1
    assert of(got, WheelTicks)[-1].ticks == (1, 2, 3, 4)
