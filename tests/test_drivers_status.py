"""Device status travels apart from data: a burst never evicts a link change."""
from __future__ import annotations

import pytest

from drivers.base import MessageSink
from drivers.messages import DeviceStatus, ImuSample, LinkState


def imu(t: float) -> ImuSample:
    return ImuSample(t_host=t, accel=(0.0, 0.0, 9.8), gyro=(0.0, 0.0, 0.0))


def status(t: float, state: LinkState, device: str = "imu") -> DeviceStatus:
    return DeviceStatus(t_host=t, device=device, state=state)


def test_a_burst_does_not_evict_status_changes():
    sink = MessageSink(maxsize=16)
    sink.put(status(0.0, LinkState.STALE))
    for k in range(1000):
        sink.put(imu(1.0 + k))
    sink.put(status(2000.0, LinkState.OK, "wheels"))
    sink.put(status(2001.0, LinkState.OK))
    for k in range(1000):
        sink.put(imu(3000.0 + k))
    got = sink.drain()
    states = [(m.device, m.state) for m in got if isinstance(m, DeviceStatus)]
    # on today's main the burst evicted STALE and OK: the consumer saw nothing of them
    assert states == [("imu", LinkState.STALE), ("wheels", LinkState.OK), ("imu", LinkState.OK)]
    data = [m for m in got if isinstance(m, ImuSample)]
    assert len(data) == 16 and data[-1].t_host == 3999.0  # data still bounded, newest kept
    assert sink.stats.drops == 2000 - 16


def test_status_order_among_data_is_kept():
    sink = MessageSink(maxsize=100)
    sink.put(imu(1.0))
    sink.put(status(2.0, LinkState.STALE))
    sink.put(imu(3.0))
    assert [m.t_host for m in sink.drain()] == [1.0, 2.0, 3.0]


def test_a_flapping_device_is_coalesced_to_its_latest_states():
    sink = MessageSink(maxsize=4, status_backlog=3)
    for k in range(50):
        sink.put(status(float(k), LinkState.STALE if k % 2 == 0 else LinkState.OK))
    sink.put(status(100.0, LinkState.DISCONNECTED, "gnss"))
    got = sink.drain()
    assert [(m.device, m.t_host) for m in got] == [("imu", 47.0), ("imu", 48.0), ("imu", 49.0), ("gnss", 100.0)]
    assert got[2].state is LinkState.OK  # the last state of each device survives
    assert sink.status_coalesced == 47


def test_get_and_qsize_account_for_both_channels():
    sink = MessageSink(maxsize=2)
    sink.put(status(0.0, LinkState.OK))
    sink.put(imu(1.0))
    sink.put(imu(2.0))
    sink.put(imu(3.0))
    assert len(sink) == 3
    assert isinstance(sink.get(timeout=0.1), DeviceStatus)
    assert [m.t_host for m in (sink.get(timeout=0.1), sink.get(timeout=0.1))] == [2.0, 3.0]
    sink.put(imu(4.0))
    sink.put(imu(5.0))
    sink.put(imu(6.0))  # full again: counts are right after get()
    assert [m.t_host for m in sink.drain()] == [5.0, 6.0]


def test_latest_status_per_device_is_readable_in_callback_mode_too():
    got = []
    sink = MessageSink(callback=got.append)
    sink.put(status(1.0, LinkState.STALE))
    sink.put(status(2.0, LinkState.OK))
    assert sink.status["imu"].state is LinkState.OK and len(got) == 2


def test_status_backlog_is_validated():
    with pytest.raises(ValueError, match="status_backlog"):
        MessageSink(status_backlog=0)
