"""MemoryWindow keeps the last T seconds and reports exactly the keys it forgets."""
from __future__ import annotations

import numpy as np
import pytest

from perception.memory import LabelledSample, MemoryWindow


def sample(t, label=1, dim=4, frame_id=0):
    return LabelledSample(np.full(dim, t, np.float32), label, t, frame_id)


def test_expire_forgets_samples_older_than_the_horizon():
    window = MemoryWindow(horizon_s=2.0)
    keys = window.add([sample(t) for t in (0.0, 1.0, 2.0, 3.0, 4.0)])
    assert keys.tolist() == [0, 1, 2, 3, 4]
    gone = window.expire(now=4.5)  # keeps t >= 2.5
    assert gone.tolist() == [0, 1, 2]
    assert len(window) == 2
    assert window.times.tolist() == [3.0, 4.0]
    np.testing.assert_array_equal(window.features[:, 0], [3.0, 4.0])
    assert window.expire(now=4.5).size == 0  # nothing twice
    assert window.expire(now=5.5).tolist() == [3]


@pytest.mark.parametrize("horizon", [5.0, 100.0])
def test_window_holds_exactly_the_last_horizon_seconds_of_a_stream(horizon):
    window = MemoryWindow(horizon_s=horizon)
    forgotten = []
    rng = np.random.default_rng(0)
    for step in range(2000):  # 200 s at 10 Hz, one or two samples a step, labels mixed
        now = step * 0.1
        window.add([sample(now, label=int(rng.integers(0, 2))) for _ in range(1 + step % 2)])
        forgotten.extend(window.expire(now).tolist())
        assert window.times.min() >= now - horizon - 1e-9
    kept = set(window.keys.tolist())
    assert not kept & set(forgotten)
    assert len(kept) + len(forgotten) == sum(1 + s % 2 for s in range(2000))
    expected_kept = sum(1 + s % 2 for s in range(2000) if s * 0.1 >= 199.9 - horizon - 1e-9)
    assert len(window) == expected_kept


def test_late_samples_are_forgotten_by_their_own_time():
    window = MemoryWindow(horizon_s=5.0)
    window.add([sample(10.0), sample(11.0)])
    late = window.add([sample(4.0, label=0)])  # an event label for an old frame arrives late
    assert window.expire(now=11.0).tolist() == late.tolist()
    assert window.labels.tolist() == [1, 1]


def test_caller_keys_and_views():
    window = MemoryWindow(horizon_s=5.0)
    keys = window.add([sample(1.0, frame_id=7), sample(2.0, label=0, frame_id=8)], keys=[40, 12])
    assert keys.tolist() == [40, 12]
    assert window.keys.tolist() == [40, 12]
    assert window.frame_ids.tolist() == [7, 8] and window.labels.tolist() == [1, 0]
    assert window.add([sample(3.0)]).tolist() == [41]  # generated keys never collide
    with pytest.raises(ValueError):
        window.features[0, 0] = 5.0  # read-only view
    assert window.remove([12]).tolist() == [12] and len(window) == 2


@pytest.mark.parametrize("bad, match", [
    ([sample(1.0, label=2)], "label"),
    ([LabelledSample(np.zeros(4), 1, float("nan"), 0)], "t must be finite"),
    ([sample(1.0, dim=3)], "dimension"),
    ([LabelledSample(np.array([np.inf, 0, 0, 0]), 1, 1.0, 0)], "NaN or inf"),
])
def test_bad_samples_are_refused_and_nothing_is_stored(bad, match):
    window = MemoryWindow(horizon_s=5.0)
    window.add([sample(0.5)])
    with pytest.raises(ValueError, match=match):
        window.add([sample(1.0)] + bad)
    assert len(window) == 1


def test_duplicate_keys_and_bad_horizon_are_refused():
    window = MemoryWindow(horizon_s=5.0)
    window.add([sample(0.0)], keys=[3])
    with pytest.raises(ValueError, match="duplicate"):
        window.add([sample(1.0)], keys=[3])
    with pytest.raises(ValueError, match="duplicate"):
        window.add([sample(1.0), sample(2.0)], keys=[5, 5])
    with pytest.raises(ValueError, match="keys"):
        window.add([sample(1.0)], keys=[6, 7])
    assert len(window) == 1
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError, match="horizon_s"):
            MemoryWindow(bad)


def test_views_are_read_only_snapshots_that_later_changes_do_not_touch():
    from perception.memory import LabelledSample, MemoryWindow

    w = MemoryWindow(10.0)
    w.add([LabelledSample(np.full(3, float(i)), 1, float(i), frame_id=i) for i in range(5)])
    feats, times = w.features, w.times
    with pytest.raises(ValueError):
        feats[0, 0] = 99.0
    w.add([LabelledSample(np.full(3, 7.0), 0, 12.0, frame_id=7)])
    w.expire(13.0)
    assert feats.shape == (5, 3) and times.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert w.times.tolist() == [3.0, 4.0, 12.0]
