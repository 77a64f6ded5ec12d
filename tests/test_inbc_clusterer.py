"""INBC clusterer: cached statistics, recovery, split/merge decisions, forgetting, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sklearn.metrics import adjusted_rand_score

from inbc import INBC
from inbc import normal_wishart as nw
from inbc.split_merge import Draws, merge_test, split_cluster


def _blobs(n: int, centers: np.ndarray, seed: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = rng.integers(0, len(centers), n)
    return centers[y] + scale * rng.normal(size=(n, centers.shape[1])), y


def _prior_of(model: INBC) -> nw.NIWPrior:
    p = model.prior_params_
    return nw.NIWPrior(torch.from_numpy(p["mu0"]), p["kappa0"], p["nu0"], torch.from_numpy(p["psi0"]))


def _held_points(model: INBC, X_all: np.ndarray) -> np.ndarray:
    return X_all[model.point_ids_]


def _assert_consistent(model: INBC, X_all: np.ndarray) -> None:
    """Every cached per-cluster quantity equals a recompute from the cluster's members."""
    K = model.n_clusters_
    labels = model.labels_
    assert sorted(set(labels.tolist())) == list(range(K)), "labels must be contiguous 0..K-1"
    prior = _prior_of(model)
    cv = model.posterior_.table  # the cluster table's columns of the live clusters
    for k in range(K):
        ids = model.members(k)
        assert len(ids) == model.cluster_sizes_[k] > 0
        n, m, S = nw.stats_from_points(torch.from_numpy(X_all[ids]))
        np.testing.assert_allclose(model.cluster_means_[k], m.numpy(), atol=1e-9)
        np.testing.assert_allclose(model.cluster_scatters_[k], S.numpy(), atol=1e-7 * max(1.0, float(S.abs().max())))
        kap, nu, mu_n, psi_n = nw.posterior(prior, n, m, S)
        np.testing.assert_allclose(cv["mu_n"][k], mu_n.numpy(), atol=1e-9)
        np.testing.assert_allclose(cv["inv_psi"][k] @ psi_n.numpy(), np.eye(model.n_features_in_), atol=1e-7)
        assert cv["logdet_psi"][k] == pytest.approx(float(nw.logdet_spd(psi_n)), abs=1e-7)
        assert cv["lml"][k] == pytest.approx(float(nw.log_marginal_likelihood(prior, n, m, S)), abs=1e-6, rel=1e-9)
        x = torch.from_numpy(X_all[ids[0]])
        kap_, q = float(kap), float((x - mu_n) @ torch.linalg.solve(psi_n, x - mu_n))
        fast = cv["pred_const"][k] - 0.5 * (float(nu) + 1) * math.log1p(kap_ / (kap_ + 1) * q)
        assert fast == pytest.approx(float(nw.log_predictive(prior, n, m, S, x)), abs=1e-7)


OPS = st.lists(
    st.one_of(
        st.tuples(st.just("add"), st.integers(1, 30), st.integers(0, 3)),
        st.tuples(st.just("remove"), st.floats(0.0, 0.7), st.integers(0, 10**6)),
    ),
    min_size=1,
    max_size=8,
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=OPS, realloc=st.sampled_from(["local", "full"]), prior=st.sampled_from(["online", "frozen"]))
def test_statistics_after_any_sequence_equal_a_recompute(ops, realloc: str, prior: str) -> None:
    centers = np.array([[0.0, 0.0], [8.0, 0.0], [0.0, 8.0], [3.0, 3.0]])
    X_all, _ = _blobs(400, centers, seed=7)
    model = INBC(realloc=realloc, prior=prior, warmup=20, refactor_every=5)
    cursor = 0
    for op, a, b in ops:
        if op == "add":
            # b picks which blobs feed this batch: a stream that drifts makes splits and merges happen
            batch = X_all[cursor : cursor + a] + (b == 3) * np.array([1.5, -1.5])
            X_all[cursor : cursor + a] = batch
            model.partial_fit(batch)
            cursor += a
        elif len(model.point_ids_):
            rng = np.random.default_rng(b)
            held = model.point_ids_
            drop = held[rng.random(len(held)) < a]
            model.remove(drop)
        if len(model.point_ids_):
            _assert_consistent(model, X_all)
        else:
            assert model.n_clusters_ == 0


def test_splits_and_merges_happen_and_keep_statistics_exact() -> None:
    """A drifting stream with removals: the split and merge paths run and the caches stay exact."""
    centers = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 0.0], [0.0, 6.0, 0.0]])
    X, _ = _blobs(600, centers, seed=3)
    model = INBC(refactor_every=4, prior_scale=0.5)  # a narrow prior over-segments: merges must follow
    for s in range(0, 600, 50):
        model.partial_fit(X[s : s + 50])
        if s >= 200:
            model.remove(model.point_ids_[:40])
        _assert_consistent(model, X)
    assert model.n_splits_ > 0 and model.n_merges_ > 0


@pytest.mark.parametrize("realloc", ["local", "full"])
@pytest.mark.parametrize("prior", ["online", "frozen"])
def test_well_separated_mixture_is_recovered_exactly(realloc: str, prior: str) -> None:
    rng = np.random.default_rng(11)
    centers = rng.normal(scale=30.0, size=(5, 4))
    X, y = _blobs(300 if realloc == "full" else 600, centers, seed=12)
    labels = INBC(realloc=realloc, prior=prior, random_state=1).fit_predict(X)
    assert adjusted_rand_score(y, labels) == 1.0


def test_same_seed_and_input_give_the_same_result() -> None:
    X, _ = _blobs(400, np.array([[0.0, 0], [5, 0], [0, 5]]), seed=2)
    a = INBC(random_state=3).fit(X)
    b = INBC(random_state=3).fit(X)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.cluster_means_, b.cluster_means_)


def _split(model: INBC, k: int):
    """The split test of cluster ``k`` alone (no merge test or reallocation after it)."""
    return split_cluster(model.posterior_, model.store_, k, alpha=model.alpha, tries=model.split_tries,
                         draws=Draws(model.random_state), sample=1000, refine=model.split_refine)


def _merge(model: INBC, **schedule) -> np.ndarray:
    return merge_test(model.posterior_, model.store_, model.alpha, **schedule)


def _log_rm(model: INBC, A: np.ndarray, B: np.ndarray) -> float:
    prior = _prior_of(model)
    lml = [
        nw.log_marginal_likelihood(prior, *nw.stats_from_points(torch.from_numpy(Z))) for Z in (A, B, np.vstack([A, B]))
    ]
    return float(nw.log_split_ratio(model.alpha, len(A), len(B), *lml))


def test_split_decision_follows_eq19() -> None:
    rng = np.random.default_rng(5)
    A = rng.normal(size=(60, 2))
    B = rng.normal(size=(60, 2)) + np.array([9.0, 0.0])
    X = np.vstack([A, B])
    # one cluster holding two separated blobs: R_s = 1/R_m < 1, so it is split along the blobs
    model = INBC.from_partition(X, np.zeros(120, dtype=np.int64), prior="frozen", warmup=2)
    assert _log_rm(model, A, B) > 0
    assert _split(model, 0) is not None
    assert model.n_clusters_ == 2
    assert adjusted_rand_score(np.r_[np.zeros(60), np.ones(60)], model.labels_) == 1.0
    # one cluster holding one blob: the bisection's R_s >= 1, the cluster stays whole
    one = INBC.from_partition(A, np.zeros(60, dtype=np.int64), prior="frozen", warmup=2)
    assert _split(one, 0) is None
    assert one.n_clusters_ == 1


def test_merge_decision_follows_eq20() -> None:
    rng = np.random.default_rng(6)
    A, B = rng.normal(size=(40, 2)), rng.normal(size=(40, 2))
    C = rng.normal(size=(40, 2)) + np.array([0.0, 12.0])
    X = np.vstack([A, B, C])
    labels = np.repeat([0, 1, 2], 40)
    model = INBC.from_partition(X, labels, prior="frozen", warmup=2, realloc="full")
    assert _log_rm(model, A, B) < 0 and _log_rm(model, A, C) > 0 and _log_rm(model, B, C) > 0
    merged = _merge(model, dirty_only=False, at_most_one=True)  # realloc="full"'s merge test
    assert len(merged) == 1 and model.n_clusters_ == 2
    assert adjusted_rand_score(np.repeat([0, 0, 1], 40), model.labels_) == 1.0
    # nothing left whose R_m < 1: a second test merges nothing
    assert len(_merge(model, dirty_only=False, at_most_one=True)) == 0 and model.n_clusters_ == 2


def test_decision_step_follows_eq15() -> None:
    """A point joins k* exactly when N_k* p(x | X_k*) > alpha p(x | prior)."""
    rng = np.random.default_rng(8)
    A = rng.normal(size=(50, 2))
    for alpha, far in [(1.0, 0.5), (1.0, 40.0), (1e-6, 40.0)]:
        model = INBC.from_partition(A, np.zeros(50, dtype=np.int64), prior="frozen", warmup=2, alpha=alpha)
        prior = _prior_of(model)
        x = np.array([far, 0.0])
        stats = nw.stats_from_points(torch.from_numpy(A))
        log_f = (
            math.log(50)
            + float(nw.log_predictive(prior, *stats, torch.from_numpy(x)))
            - math.log(alpha)
            - float(
                nw.log_predictive(
                    prior,
                    torch.tensor(0.0, dtype=torch.float64),
                    torch.zeros(2, dtype=torch.float64),
                    torch.zeros(2, 2, dtype=torch.float64),
                    torch.from_numpy(x),
                )
            )
        )
        model.partial_fit(x)
        joined = model.n_clusters_ == 1
        assert joined == (log_f > 0), (alpha, far, log_f)
    # the three cases above cover both outcomes
    assert (
        INBC.from_partition(A, np.zeros(50, dtype=np.int64), prior="frozen", warmup=2)
        .partial_fit([40.0, 0])
        .n_clusters_
        == 2
    )


def test_remove_forgets_points_drops_empty_clusters_and_retests_merges() -> None:
    rng = np.random.default_rng(9)
    A = rng.normal(size=(80, 2))
    B = rng.normal(size=(80, 2)) + np.array([25.0, 0.0])
    model = INBC(prior="frozen", warmup=50).fit(np.vstack([A, B]))
    assert model.n_clusters_ == 2
    k_b = int(model.labels_[-1])
    model.remove(model.members(k_b))
    assert model.n_clusters_ == 1
    np.testing.assert_array_equal(model.point_ids_, np.arange(80))
    with pytest.raises(ValueError, match="not held"):
        model.remove([100])  # already forgotten
    model.remove([])  # nothing to forget is fine
    assert len(model.point_ids_) == 80


def test_sliding_window_keeps_the_window_and_exact_statistics() -> None:
    centers = np.array([[0.0, 0.0], [7.0, 0.0], [0.0, 7.0]])
    X, _ = _blobs(900, centers, seed=4)
    model = INBC()
    window = 200
    for i in range(0, 900, 25):
        model.partial_fit(X[i : i + 25])
        held = model.point_ids_
        if len(held) > window:
            model.remove(held[: len(held) - window])
    np.testing.assert_array_equal(model.point_ids_, np.arange(700, 900))
    _assert_consistent(model, X)


def test_predict_leaves_the_model_unchanged_and_agrees_on_separated_data() -> None:
    centers = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    X, _ = _blobs(300, centers, seed=5)
    model = INBC().fit(X)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    np.testing.assert_array_equal(model.predict(X), model.labels_)
    after = model.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert model.predict(X[0]).shape == (1,)


def test_frozen_prior_stops_changing_after_warmup_and_online_does_not() -> None:
    X, _ = _blobs(300, np.array([[0.0, 0], [6, 0]]), seed=6)
    frozen = INBC(prior="frozen", warmup=100).partial_fit(X[:150])
    p = frozen.prior_params_
    frozen.partial_fit(X[150:] + 3.0)
    np.testing.assert_array_equal(frozen.prior_params_["mu0"], p["mu0"])
    online = INBC(prior="online").partial_fit(X[:150])
    q = online.prior_params_
    online.partial_fit(X[150:] + 3.0)
    assert not np.allclose(online.prior_params_["mu0"], q["mu0"])


def test_ids_and_last_ids() -> None:
    model = INBC()
    model.partial_fit(np.zeros((3, 2)) + np.arange(3)[:, None])
    np.testing.assert_array_equal(model.last_ids_, [0, 1, 2])
    model.partial_fit([5.0, 5.0])
    np.testing.assert_array_equal(model.last_ids_, [3])
    assert model.last_ids_.dtype == np.int64 and model.point_ids_.dtype == np.int64
    assert len(model.labels_) == 4 and model.labels_.dtype == np.int64


def _snapshot(model: INBC) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.array([[1.0, np.nan]]), "NaN"),
        (np.array([[1.0, np.inf]]), "inf"),
        (np.array([[-np.inf, 0.0]]), "inf"),
        (np.zeros((2, 3)), "dimensions"),
        (np.zeros((0, 2)), "empty"),
        (np.zeros((2, 2, 2)), "shape"),
        ([["a", "b"]], "numeric"),
    ],
)
def test_bad_input_is_rejected_and_the_model_is_unchanged(bad, match: str) -> None:
    X, _ = _blobs(100, np.array([[0.0, 0], [8, 0]]), seed=1)
    model = INBC().fit(X)
    before = _snapshot(model)
    with pytest.raises(ValueError, match=match):
        model.partial_fit(bad)
    assert _same(before, _snapshot(model))
    if match != "empty":
        with pytest.raises(ValueError, match=match):
            model.predict(bad)
    model.partial_fit(X[:5])  # still usable
    assert len(model.point_ids_) == 105


def test_bad_input_in_a_batch_adds_none_of_it() -> None:
    model = INBC().fit(np.random.default_rng(0).normal(size=(50, 2)))
    before = _snapshot(model)
    batch = np.random.default_rng(1).normal(size=(10, 2))
    batch[7, 1] = np.nan
    with pytest.raises(ValueError, match=r"row 7, column 1"):
        model.partial_fit(batch)
    assert _same(before, _snapshot(model))


def test_bad_ids_and_parameters_are_rejected() -> None:
    model = INBC().fit(np.random.default_rng(0).normal(size=(30, 2)))
    before = _snapshot(model)
    for ids, match in [([0, 0], "duplicates"), ([0, 999], "not held"), ([[0, 1]], "1-D"), ([0.5], "integers")]:
        with pytest.raises(ValueError, match=match):
            model.remove(ids)
        assert _same(before, _snapshot(model))
    for kw in [dict(alpha=0), dict(kappa0=-1), dict(prior="x"), dict(realloc="x"), dict(prior_cov="x")]:
        with pytest.raises(ValueError, match=next(iter(kw))):  # checked when fitting starts
            INBC(**kw).fit(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="no clusters"):
        INBC().predict([0.0, 1.0])
    with pytest.raises(ValueError, match="out of range"):
        model.members(model.n_clusters_)
