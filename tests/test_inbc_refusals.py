"""The learner refuses what it cannot represent: all-or-nothing batches, out-of-range queries."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from inbc import INBC, BhattacharyyaKNN, bhattacharyya_distance


def _snapshot(model: INBC) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("scale", [1e150, 1e300])
def test_a_batch_that_breaks_the_statistics_is_refused_whole(scale: float) -> None:
    rng = np.random.default_rng(0)
    model = INBC().fit(rng.normal(size=(200, 4)))
    before = _snapshot(model)
    with pytest.raises(ValueError, match="refused, the model is unchanged"):
        model.partial_fit(rng.normal(size=(2000, 4)) * scale)
    assert _same(before, _snapshot(model))
    assert len(model.point_ids_) == 200
    model.partial_fit(rng.normal(size=(10, 4)))  # still usable, and the ids continue
    np.testing.assert_array_equal(model.last_ids_, np.arange(200, 210))


def test_a_first_batch_that_is_refused_leaves_an_empty_model() -> None:
    model = INBC()
    with pytest.raises(ValueError, match="refused"):
        model.partial_fit(np.random.default_rng(1).normal(size=(500, 3)) * 1e150)
    assert model.n_clusters_ == 0 and len(model.point_ids_) == 0
    model.partial_fit(np.random.default_rng(1).normal(size=(50, 3)))
    np.testing.assert_array_equal(model.point_ids_, np.arange(50))


@pytest.mark.parametrize("query", ["predict", "predict_proba", "score_samples", "score"])
def test_queries_outside_the_models_range_are_refused(query: str) -> None:
    model = INBC().fit(np.random.default_rng(2).normal(size=(300, 3)))
    before = _snapshot(model)
    bad = np.zeros((4, 3))
    bad[2, 1] = 1e308  # finite, but its predictive is not
    with pytest.raises(ValueError, match="row 2 is outside the model's range"):
        getattr(model, query)(bad)
    with pytest.raises(ValueError, match="NaN"):
        getattr(model, query)(np.array([[0.0, np.nan, 0.0]]))
    ok = getattr(model, query)(bad[:2])
    assert np.all(np.isfinite(ok))
    assert _same(before, _snapshot(model))


def test_predict_proba_and_score_agree_with_predict() -> None:
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal(size=(100, 2)), rng.normal(size=(100, 2)) + 20.0])
    model = INBC().fit(X)
    proba = model.predict_proba(X)
    assert proba.shape == (200, model.n_clusters_)
    np.testing.assert_allclose(proba.sum(1), 1.0)
    np.testing.assert_array_equal(proba.argmax(1), model.predict(X))
    # points of the data score higher than points far from it
    assert model.score(X) > model.score(X + 100.0)


def test_classifier_refuses_histograms_its_float32_passes_cannot_hold() -> None:
    rng = np.random.default_rng(4)
    H = rng.random((20, 6))
    y = np.r_[np.ones(10), np.zeros(10)].astype(np.int64)
    clf = BhattacharyyaKNN(k=3).fit(H, y)
    with pytest.raises(ValueError, match="X holds bins up to .*above 1e\\+18"):
        clf.predict_proba(H * 1e150)
    with pytest.raises(ValueError, match="X holds bins up to"):
        BhattacharyyaKNN(k=3).fit(H * 1e150, y)
    with pytest.raises(ValueError, match="X holds bins up to"):
        bhattacharyya_distance(torch.from_numpy(H * 1e150), torch.from_numpy(H))
    p = clf.predict_proba(H * 1e6)  # large counts are fine
    assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= 1))
