"""bench.worker_stages: every stage timed on real frames, and the peer graph is the same graph."""
from __future__ import annotations

import numpy as np

from bench.worker_stages import run, sklearn_graph
from perception.feature_spreading import look_alike_graph


def test_the_stages_and_both_workers_are_timed(shared_data):
    out = run(2, 1)
    med = out["median_cpu_ms"]
    for stage in ("superpixels, fast-slic", "superpixels, seeds", "features", "look-alike graph, own neighbours",
                  "look-alike graph, scikit-learn neighbours", "spreading factor", "adjacency"):
        assert med[stage] > 0, stage
    assert med["worker, defaults (fast-slic, own neighbours)"] == med["superpixels, fast-slic"] + med["features"] + \
        med["spreading factor"] + med["adjacency"] + med["look-alike graph, own neighbours"]


def test_the_peer_builds_the_same_graph():
    z = np.random.default_rng(1).random((80, 12))
    np.testing.assert_allclose(sklearn_graph(z, 6).toarray(), look_alike_graph(z, 6).toarray(), rtol=1e-9)
