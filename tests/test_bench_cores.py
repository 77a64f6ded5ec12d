"""bench.cores: the same work timed alone and beside a twin process, per kind of work."""
from __future__ import annotations

import pytest

from bench import cores


@pytest.mark.parametrize("kind", cores.KINDS)
def test_each_kind_of_work_costs_cpu_in_proportion_to_its_repeats(kind):
    n = cores.repeats_for(kind, 0.05)
    assert n >= 1
    one, four = cores.cpu_s(kind, n), cores.cpu_s(kind, 4 * n)
    assert four > 2 * one > 0


def test_measure_times_each_kind_alone_and_beside_its_twin(monkeypatch):
    monkeypatch.setattr(cores, "KINDS", ("interpreter",))
    out = cores.measure(rounds=1, seconds=0.05)
    m = out["interpreter"]
    assert len(m["alone_s"]) == len(m["paired_s"]) == 1
    assert m["ratio_median"] == pytest.approx(m["paired_s"][0] / m["alone_s"][0])
    assert min(m["alone_s"] + m["paired_s"]) > 0
