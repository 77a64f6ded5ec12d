"""bench.cores: the same work timed alone and beside a twin process, per kind of work."""
from __future__ import annotations

import pytest

from bench import cores


@pytest.mark.parametrize("kind", cores.KINDS)
def test_each_kind_of_work_runs_and_costs_cpu(kind):
    assert cores.cpu_s(kind, {"interpreter": 200_000, "small numpy": 2_000, "torch matrix": 20}[kind]) > 0


def test_the_repeats_are_scaled_to_the_seconds_asked(monkeypatch):
    """A run is lengthened until it takes 0.2 s, then scaled to the CPU seconds asked (a fake
    clock: 1 microsecond a repeat)."""
    monkeypatch.setattr(cores, "cpu_s", lambda kind, n: n * 1e-6)
    assert cores.repeats_for("interpreter", 1.5) == 1_500_000  # 100,000 grown to 400,000 (0.4 s), then scaled
    assert cores.repeats_for("torch matrix", 0.5) == 500_000


def test_measure_times_each_kind_alone_and_beside_its_twin(monkeypatch):
    monkeypatch.setattr(cores, "KINDS", ("interpreter",))
    out = cores.measure(rounds=1, seconds=0.05)
    m = out["interpreter"]
    assert len(m["alone_s"]) == len(m["paired_s"]) == 1
    assert m["ratio_median"] == pytest.approx(m["paired_s"][0] / m["alone_s"][0])
    assert min(m["alone_s"] + m["paired_s"]) > 0
