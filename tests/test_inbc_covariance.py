"""INBC's component models (``covariance_type``) and its consolidation schedule.

The diagonal model is checked against an independent reference: a Normal-Gamma prior on one
dimension is the 1-D Normal-Wishart, so its marginal likelihood and predictive are the products of
``inbc.normal_wishart``'s 1-D ones.
"""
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
from inbc.engine import Engine
from inbc.split_merge import merge_scores, merge_test


def _t(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float64))


def _priors(model: INBC) -> tuple[nw.NIWPrior, list[nw.NIWPrior]]:
    """The model's Normal-Wishart prior and the 1-D priors of its diagonal model."""
    p = model.prior_params_
    d = len(p["mu0"])
    full = nw.NIWPrior(_t(p["mu0"]), p["kappa0"], p["nu0"], _t(p["psi0"]))
    a0 = 0.5 * (p["nu0"] - d + 1)
    diag = [nw.NIWPrior(_t(p["mu0"][j : j + 1]), p["kappa0"], 2 * a0, _t([[p["psi0"][j, j]]])) for j in range(d)]
    return full, diag


def _ref_lml(model: INBC, X: np.ndarray, covariance_type: str) -> float:
    full, diag = _priors(model)
    lf = float(nw.log_marginal_likelihood(full, *nw.stats_from_points(_t(X))))
    ld = sum(
        float(nw.log_marginal_likelihood(p, *nw.stats_from_points(_t(X[:, j : j + 1])))) for j, p in enumerate(diag)
    )
    return {"full": lf, "diag": ld, "auto": float(np.logaddexp(lf, ld) - math.log(2))}[covariance_type]


def _ref_logpred(model: INBC, X: np.ndarray, x: np.ndarray, covariance_type: str) -> float:
    """``log p(x | X)`` of the component model; ``X`` may be empty (the prior predictive)."""
    full, diag = _priors(model)
    d = len(x)

    def stats(Z: np.ndarray):
        if len(Z) == 0:
            return _t(0.0), _t(np.zeros(Z.shape[1])), _t(np.zeros((Z.shape[1], Z.shape[1])))
        return nw.stats_from_points(_t(Z))

    X = X.reshape(-1, d)
    pf = float(nw.log_predictive(full, *stats(X), _t(x)))
    pd = sum(float(nw.log_predictive(p, *stats(X[:, j : j + 1]), _t(x[j : j + 1]))) for j, p in enumerate(diag))
    if covariance_type != "auto":
        return pf if covariance_type == "full" else pd
    if len(X) == 0:
        return float(np.logaddexp(pf, pd) - math.log(2))
    lf, ld = _ref_lml(model, X, "full"), _ref_lml(model, X, "diag")
    wf, wd = lf - np.logaddexp(lf, ld), ld - np.logaddexp(lf, ld)  # posterior weights of the two models
    return float(np.logaddexp(wf + pf, wd + pd))


def _blobs(n: int, centers: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = rng.integers(0, len(centers), n)
    return centers[y] + rng.normal(size=(n, centers.shape[1])), y


@pytest.mark.parametrize("covariance_type", ["full", "diag", "auto"])
def test_cluster_marginal_likelihood_equals_the_reference(covariance_type: str) -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(40, 3)) @ np.array([[1.0, 0.8, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    model = INBC.from_partition(
        X, np.zeros(40, dtype=np.int64), prior="frozen", warmup=2, covariance_type=covariance_type
    )
    assert float(model.posterior_.cluster_lml(0)) == pytest.approx(_ref_lml(model, X, covariance_type), abs=1e-8)


@pytest.mark.parametrize("covariance_type", ["diag", "auto"])
def test_marginal_likelihood_is_the_chain_of_predictives(covariance_type: str) -> None:
    """log p(X) = sum_i log p(x_i | x_<i): the mixture's weights and predictive are consistent."""
    rng = np.random.default_rng(2)
    X = rng.normal(size=(25, 3)) * np.array([1.0, 3.0, 0.5])
    model = INBC.from_partition(
        X, np.zeros(25, dtype=np.int64), prior="frozen", warmup=2, covariance_type=covariance_type
    )
    chain = sum(_ref_logpred(model, X[:i], X[i], covariance_type) for i in range(len(X)))
    assert chain == pytest.approx(_ref_lml(model, X, covariance_type), abs=1e-8)


@pytest.mark.parametrize("covariance_type", ["diag", "auto"])
def test_decision_step_uses_the_component_models_predictive(covariance_type: str) -> None:
    """eq. 15 with the mixture: x joins iff log N + log p(x | X) - log alpha - log p(x | prior) > 0."""
    rng = np.random.default_rng(8)
    A = rng.normal(size=(50, 2)) * np.array([1.0, 4.0])
    outcomes = set()
    for far in (0.5, 6.0, 9.0, 40.0):
        model = INBC.from_partition(A, np.zeros(50, dtype=np.int64), prior="frozen", warmup=2,
                                    covariance_type=covariance_type)
        x = np.array([far, 0.0])
        log_f = (math.log(50) + _ref_logpred(model, A, x, covariance_type)
                 - _ref_logpred(model, np.zeros((0, 2)), x, covariance_type))
        joined = model.partial_fit(x).n_clusters_ == 1
        assert joined == (log_f > 0), (far, log_f)
        outcomes.add(joined)
    assert outcomes == {True, False}


def test_auto_keeps_apart_independent_blobs_that_the_full_model_merges() -> None:
    """Two spherical blobs 5 sd apart in 10-d: with full covariances the merged cluster is cheaper
    than paying for two sets of 45 correlations (eq. 20: R_m < 1); the averaged model keeps them."""
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(100, 10)), rng.normal(size=(100, 10))
    B[:, 0] += 5.0
    X, lab = np.vstack([A, B]), np.repeat([0, 1], 100)
    scores = {}
    for ct in ("full", "auto"):
        model = INBC.from_partition(X, lab, prior="frozen", warmup=2, covariance_type=ct)
        ref = (math.log(model.alpha) + math.lgamma(100) * 2 - math.lgamma(200)
               + _ref_lml(model, A, ct) + _ref_lml(model, B, ct) - _ref_lml(model, X, ct))
        scores[ct] = float(merge_scores(model.posterior_, model.alpha, np.array([0]), np.array([1]))[0])
        assert scores[ct] == pytest.approx(ref, abs=1e-6)
        merged = merge_test(model.posterior_, model.store_, model.alpha, dirty_only=True, at_most_one=False)
        assert model.n_clusters_ == (1 if ct == "full" else 2)
        assert len(merged) == (1 if ct == "full" else 0)
    assert scores["full"] < 0 < scores["auto"]


def _assert_diag_terms_exact(model: INBC, X_all: np.ndarray) -> None:
    """The cached diagonal-model terms of every cluster equal a recompute from its members; a
    dormant cluster's diagonal weight is negligible."""
    cv = model.posterior_.table  # the cluster table's columns of the live clusters
    for k in range(model.n_clusters_):
        Xk = X_all[model.members(k)]
        ref_d = _ref_lml(model, Xk, "diag")
        ref_f = _ref_lml(model, Xk, "full")
        if cv["lml_diag"][k] == -math.inf:  # dormant: the diagonal model was dropped for now
            assert ref_d - ref_f < -40.0
            continue
        assert cv["lml_diag"][k] == pytest.approx(ref_d, abs=1e-6, rel=1e-9)
        ref_w = 0.0 if model.covariance_type == "diag" else ref_d - np.logaddexp(ref_d, ref_f)
        assert cv["logw_diag"][k] == pytest.approx(ref_w, abs=1e-6)
        x = Xk[0]
        full, diag = _priors(model)
        n, m, S = nw.stats_from_points(_t(Xk))
        ref_pred = sum(float(nw.log_predictive(p, n, m[j : j + 1], S[j : j + 1, j : j + 1], _t(x[j : j + 1])))
                       for j, p in enumerate(diag))
        fast = cv["diag_const"][k] - cv["diag_a1"][k] * np.log1p((x - cv["mu_n"][k]) ** 2 * cv["diag_inv_v"][k]).sum()
        assert fast == pytest.approx(ref_pred, abs=1e-7)


OPS = st.lists(
    st.one_of(
        st.tuples(st.just("add"), st.integers(1, 40), st.integers(0, 3)),
        st.tuples(st.just("remove"), st.floats(0.0, 0.7), st.integers(0, 10**6)),
    ),
    min_size=1,
    max_size=8,
)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=OPS, covariance_type=st.sampled_from(["diag", "auto"]))
def test_diagonal_terms_after_any_sequence_equal_a_recompute(ops, covariance_type: str) -> None:
    centers = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0], [0.0, 8.0, 0.0], [3.0, 3.0, 3.0]])
    X_all, _ = _blobs(500, centers, seed=4)
    X_all[:, 2] += 0.9 * X_all[:, 0]  # some correlation, so both models carry weight somewhere
    model = INBC(covariance_type=covariance_type, refactor_every=5)
    cursor = 0
    for op, a, b in ops:
        if op == "add":
            batch = X_all[cursor : cursor + a] + (b == 3) * np.array([1.5, -1.5, 0.0])
            X_all[cursor : cursor + a] = batch
            model.partial_fit(batch)
            cursor += a
        elif len(model.point_ids_):
            held = model.point_ids_
            model.remove(held[np.random.default_rng(b).random(len(held)) < a])
        if len(model.point_ids_):
            _assert_diag_terms_exact(model, X_all)


def test_consolidation_follows_its_geometric_schedule(monkeypatch) -> None:
    """A consolidation runs when adds + removes since the last reach ``consolidate`` x the held
    set: O(log N) of them for N points, none with ``consolidate=0``."""
    X, _ = _blobs(2000, np.array([[0.0, 0.0], [9.0, 0.0], [0.0, 9.0]]), seed=5)
    at = []
    model = INBC(consolidate=0.25)
    orig = Engine.consolidate
    monkeypatch.setattr(Engine, "consolidate", lambda eng: (at.append(eng.n_held), orig(eng))[1])
    model.partial_fit(X)
    assert at[0] == 20
    for prev, cur in zip(at, at[1:]):
        assert cur == max(prev + 1, math.ceil(1.25 * prev))
    assert len(at) <= math.ceil(math.log(2000 / 20) / math.log(1.25)) + 1
    # in a sliding window the held set stays put: removals count as changes
    n_before = len(at)
    for s in range(0, 1500, 100):
        model.remove(model.point_ids_[:100])
        model.partial_fit(X[s : s + 100])
    assert len(at) > n_before
    off = INBC(consolidate=0.0)
    monkeypatch.setattr(Engine, "consolidate", lambda eng: pytest.fail("consolidate=0 must never consolidate"))
    off.partial_fit(X[:500])


def test_consolidation_reallocates_every_point_to_its_most_probable_cluster(monkeypatch) -> None:
    """Right after a consolidation's reallocation step, every held point is in its most probable
    cluster (the paper's reallocation), and the statistics are exact."""
    X, y = _blobs(600, np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0], [5.0, 5.0]]), seed=6)
    model = INBC(consolidate=0.25, random_state=2)
    checked = []
    orig = Engine.reallocate

    def reallocate(eng, rows):
        orig(eng, rows)
        if rows is None:  # the consolidation's step
            held = X[model.point_ids_]
            checked.append(float(np.mean(model.predict(held) == model.labels_)))

    monkeypatch.setattr(Engine, "reallocate", reallocate)
    model.partial_fit(X)
    assert len(checked) >= 5
    # one pass of moves can create new best clusters for a few points (the means move), not many
    assert min(checked) > 0.97
    assert adjusted_rand_score(y, model.labels_) > 0.9


def test_old_state_dicts_load_as_full_covariance_without_consolidation() -> None:
    """Files written before these options existed keep their meaning."""
    X, _ = _blobs(300, np.array([[0.0, 0.0], [6.0, 0.0]]), seed=7)
    model = INBC(covariance_type="full", consolidate=0.0).fit(X[:200])
    sd = model.state_dict()
    for key in [k for k in sd if k.startswith("cluster.") and ("diag" in k or "logw" in k)]:
        del sd[key]
    del sd["config.covariance_type"], sd["config.consolidate"], sd["config.consolidate_tries"]
    # the counters as the vector those files held: d, K, next_id, seen, changes, frozen, rand_calls, n_held, cursor
    legacy = ["d", "n_clusters", "next_id", "seen", "changes", "frozen", "rand_calls", "n_held", "cursor"]
    sd["state.counters"] = torch.stack([sd[f"state.{n}"] for n in legacy])
    for key in [k for k in sd if k.startswith("state.") and k != "state.counters"]:
        del sd[key]
    old = INBC().load_state_dict(sd)
    assert old.covariance_type == "full" and old.consolidate == 0.0
    old.partial_fit(X[200:])
    model.partial_fit(X[200:])
    np.testing.assert_array_equal(old.labels_, model.labels_)
    np.testing.assert_allclose(old.cluster_means_, model.cluster_means_)


def test_bad_component_options_are_rejected() -> None:
    X = np.zeros((3, 2))
    with pytest.raises(ValueError, match="covariance_type"):
        INBC(covariance_type="spherical").fit(X)
    with pytest.raises(ValueError, match="consolidate must be"):
        INBC(consolidate=-0.1).partial_fit(X)
    with pytest.raises(ValueError, match="consolidate_tries"):
        INBC.from_partition(X, np.zeros(3, np.int64), consolidate_tries=0)


def test_fit_ends_consolidated_and_finds_a_split_the_stream_left_pending() -> None:
    """Real data (scikit-learn's wine, standardized): streamed in this order, two of the three
    cultivars are still one cluster when the points run out, because the last consolidation lies
    23 points back; fit() consolidates at the end and splits them (eq. 19 then holds: R_s < 1)."""
    from sklearn.datasets import load_wine

    X, y = load_wine(return_X_y=True)
    X = (X - X.mean(0)) / X.std(0)
    perm = np.random.default_rng(2).permutation(len(X))
    X, y = X[perm], y[perm]
    streamed = INBC(random_state=2).partial_fit(X)
    fitted = INBC(random_state=2).fit(X)
    since = "state.since_consolidation"
    assert int(streamed.state_dict()[since]) > 0 and int(fitted.state_dict()[since]) == 0
    assert adjusted_rand_score(y, streamed.labels_) < 0.6 < 0.85 < adjusted_rand_score(y, fitted.labels_)
    # and nothing is left for another pass to do
    again = fitted.labels_.copy()
    fitted.consolidate_now()
    np.testing.assert_array_equal(again, fitted.labels_)
