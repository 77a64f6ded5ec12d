"""The side-by-side drive benchmark: its variant syntax, and pipelines fed the same messages."""
from __future__ import annotations

import pytest

from bench.drive_ab import parse_variant, report, run


def test_variants_parse_into_config_sections():
    assert parse_variant("perception.smoothing=0, learner.consolidate=1.0") == {
        "perception": {"smoothing": 0}, "learner": {"consolidate": 1.0}}
    assert parse_variant("perception.superpixel_backend=slic") == {"perception": {"superpixel_backend": "slic"}}
    assert parse_variant("") == {}
    for bad in ("smoothing=0", "perception.smoothing", "=1"):
        with pytest.raises(ValueError, match="section.key=value"):
            parse_variant(bad)


def test_same_configuration_twice_scores_the_same_and_an_override_takes_effect(shared_data):
    variants = {"default": {}, "again": {}, "off": parse_variant("perception.smoothing=0.0")}
    res = run(variants, t_end=8.0)
    v = res["variants"]
    assert res["frames"] > 20
    assert v["default"]["summary"]["rows"] == v["again"]["summary"]["rows"]  # deterministic, side by side
    assert v["off"]["summary"]["rows"] != v["default"]["summary"]["rows"]  # the map is no longer smoothed
    assert all(x["cpu_ms_per_frame"] > 0 for x in v.values())
    assert "| all | 5s |" in report(res)
    with pytest.raises(ValueError, match="smoothing"):
        run({"bad": parse_variant("perception.smoothing=2.0")}, t_end=1.0)
