"""inbc's estimators keep scikit-learn's contract: its own estimator checks, clone / get_params /
set_params round trips, NotFittedError wherever a method needs a fit, one predict_proba."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline
from sklearn.utils.estimator_checks import parametrize_with_checks

from inbc import INBC, BhattacharyyaKNN, PULogistic, p_traversable
from inbc.pu_clusters import ClusterPU

NOT_HISTOGRAMS = "the check's data have negative values, which histograms refuse before the target is read"
BINARY_LABELS = ("the check's target has other classes than the traversability labels "
                 "1 (traversable), 0 (non-traversable), -1 (unknown)")
ONE_ROW = "a (B,) array is one histogram (one point for INBC), as the incremental API takes it"
CLASSIFIER_FAILURES = {
    "check_estimators_dtypes": BINARY_LABELS,
    "check_classifier_data_not_an_array": BINARY_LABELS,
    "check_classifiers_classes": BINARY_LABELS,
    "check_classifier_not_supporting_multiclass": NOT_HISTOGRAMS,
    "check_fit2d_1feature": "its one-bin rows of 0 have no mass: no distribution to compare",
    "check_dtype_object": "bad input is one ValueError here; the check asks for a TypeError",
}
EXPECTED_FAILURES = {
    "INBC": {"check_dtype_object": CLASSIFIER_FAILURES["check_dtype_object"],
             "check_fit1d": ONE_ROW, "check_fit2d_predict1d": ONE_ROW},
    "BhattacharyyaKNN": {**CLASSIFIER_FAILURES, "check_fit2d_predict1d": ONE_ROW},
    "PULogistic": {**CLASSIFIER_FAILURES,
                   "check_decision_proba_consistency": "it queries negative values, which are not histograms"},
    "ClusterPU": {**CLASSIFIER_FAILURES},
}


@parametrize_with_checks([INBC(), BhattacharyyaKNN(), PULogistic(), ClusterPU()],
                         expected_failed_checks=lambda est: EXPECTED_FAILURES[type(est).__name__],
                         xfail_strict=True)
def test_scikit_learn_estimator_checks(estimator, check) -> None:
    torch.set_num_threads(1)
    check(estimator)


def _histograms(rng: np.random.Generator, n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Two-block histograms ``(n, 8)`` (each block sums to 1) and labels: traversable where the
    first bin dominates."""
    H = rng.random((n, 8)) ** 2
    H[:, :4] /= H[:, :4].sum(1, keepdims=True)
    H[:, 4:] /= H[:, 4:].sum(1, keepdims=True)
    return H, (H[:, 0] > 0.3).astype(np.int64)


BLOCKS = [slice(0, 4), slice(4, 8)]
CLASSIFIERS = [BhattacharyyaKNN(k=4, weights="distance", prior_weight=1.0, blocks=BLOCKS),
               PULogistic(unlabelled_weight=0.3, C=0.5, blocks=BLOCKS)]


@pytest.mark.parametrize("clf", CLASSIFIERS, ids=lambda c: type(c).__name__)
def test_predict_proba_is_n_by_2_and_p_traversable_its_traversable_column(clf) -> None:
    H, y = _histograms(np.random.default_rng(0))
    clf = clone(clf).fit(H[:40], y[:40])
    proba = clf.predict_proba(H[40:])
    np.testing.assert_array_equal(clf.classes_, [0, 1])
    assert proba.shape == (20, 2)
    np.testing.assert_allclose(proba.sum(1), 1.0)
    p = p_traversable(clf, H[40:])
    np.testing.assert_array_equal(p, proba[:, 1])
    assert p.flags.c_contiguous and 0.0 < p.min() < p.max() < 1.0  # graded, not a constant
    np.testing.assert_array_equal(clf.predict(H[40:]), (p >= 0.5).astype(np.int64))


def test_p_traversable_takes_any_binary_classifier_and_refuses_one_without_class_1() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(40, 3))
    lr = LogisticRegression().fit(X, (X[:, 0] > 0).astype(int))
    np.testing.assert_array_equal(p_traversable(lr, X), lr.predict_proba(X)[:, 1])
    other = LogisticRegression().fit(X, np.where(X[:, 0] > 0, 2, 0))
    with pytest.raises(ValueError, match=r"classes \[0, 2\], none of them 1"):
        p_traversable(other, X)


@pytest.mark.parametrize("est", [INBC(alpha=2.0, random_state=5, covariance_type="full", sweep=3), *CLASSIFIERS],
                         ids=lambda e: type(e).__name__)
def test_clone_and_get_params_round_trip(est) -> None:
    params = est.get_params()
    assert params == est.get_params(deep=False)  # no nested estimators
    twin = clone(est)
    assert twin is not est and twin.get_params() == params
    assert type(est)(**params).get_params() == params
    # a clone of a fitted estimator is unfitted
    H, y = _histograms(np.random.default_rng(2))
    fitted = est.fit(H) if isinstance(est, INBC) else clone(est).fit(H, y)
    with pytest.raises(NotFittedError):
        clone(fitted).predict(H)


def test_get_params_deep_reaches_an_estimator_inside_a_pipeline() -> None:
    pipe = Pipeline([("knn", BhattacharyyaKNN(k=3))])
    assert pipe.get_params(deep=True)["knn__k"] == 3 and "knn__k" not in pipe.get_params(deep=False)
    pipe.set_params(knn__k=7, knn__weights="distance")
    assert pipe.named_steps["knn"].get_params()["k"] == 7 and pipe.named_steps["knn"].weights == "distance"


def test_init_only_stores_parameters_and_fit_names_a_bad_one() -> None:
    model = INBC(alpha=-1.0, device="no-such-device")  # stored as given, as scikit-learn's clone needs
    assert model.alpha == -1.0 and clone(model).device == "no-such-device"
    with pytest.raises(ValueError, match="alpha must be > 0"):
        model.fit(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="k must"):
        BhattacharyyaKNN(k=0).fit(*_histograms(np.random.default_rng(3)))
    with pytest.raises(ValueError, match="C must be"):
        PULogistic(C=-1.0).fit(*_histograms(np.random.default_rng(3)))
    with pytest.raises(ValueError, match="Invalid parameter 'seed'"):
        INBC().set_params(seed=1)


def _blobs(rng: np.random.Generator, n: int) -> np.ndarray:
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    return centres[rng.integers(0, 3, n)] + rng.normal(size=(n, 2))


def test_set_params_on_a_fitted_inbc_takes_effect_at_its_next_step() -> None:
    """A changed hyperparameter continues the fitted state as a state saved with that value would."""
    rng = np.random.default_rng(4)
    first, more = _blobs(rng, 150), _blobs(rng, 150) * 0.6
    model = INBC(random_state=1).fit(first)
    sd = model.state_dict()
    sd["config.alpha"] = torch.tensor(50.0, dtype=torch.float64)
    reference = INBC().load_state_dict(sd)
    unchanged = INBC().load_state_dict(model.state_dict())
    model.set_params(alpha=50.0).partial_fit(more)
    reference.partial_fit(more)
    unchanged.partial_fit(more)
    assert model.alpha == 50.0 and float(model.state_dict()["config.alpha"]) == 50.0
    np.testing.assert_array_equal(model.labels_, reference.labels_)
    assert not np.array_equal(model.labels_, unchanged.labels_)  # the new alpha did change the steps


def test_set_params_of_a_value_built_into_the_state_waits_for_fit() -> None:
    rng = np.random.default_rng(5)
    X = _blobs(rng, 120)
    model = INBC(covariance_type="full").fit(X)
    before = model.state_dict()
    model.set_params(covariance_type="diag", kappa0=0.5)
    with pytest.raises(ValueError, match="kappa0, covariance_type changed since the fitted state was made"):
        model.partial_fit(X[:5])
    with pytest.raises(ValueError, match="call fit"):  # nor does it save the state as if made with them
        model.state_dict()
    model.set_params(covariance_type="full", kappa0=0.01)  # set back: it continues
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    model.set_params(covariance_type="diag").fit(X)  # fit starts again with the new value
    assert model.state_dict()["config.covariance_type"].item() == 1  # ("full", "diag", "auto")


def test_random_state_replaces_seed_and_older_files_with_seed_still_load() -> None:
    X = _blobs(np.random.default_rng(6), 100)
    a, b = INBC(random_state=7).fit(X), INBC(random_state=7).fit(X)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    sd = a.state_dict()
    assert "config.random_state" in sd and "config.seed" not in sd
    sd["config.seed"] = sd.pop("config.random_state")  # what a model file written with `seed` holds
    old = INBC().load_state_dict(sd)
    assert old.random_state == 7
    old.partial_fit(X[:30])
    a.partial_fit(X[:30])
    np.testing.assert_array_equal(old.labels_, a.labels_)


def test_a_pickled_inbc_continues_as_the_original() -> None:
    X = _blobs(np.random.default_rng(7), 150)
    model = INBC(random_state=2).fit(X[:100])
    twin = pickle.loads(pickle.dumps(model))
    assert twin.get_params() == model.get_params()
    np.testing.assert_array_equal(twin.last_ids_, model.last_ids_)
    model.partial_fit(X[100:])
    twin.partial_fit(X[100:])
    assert all(torch.equal(v, twin.state_dict()[k]) for k, v in model.state_dict().items())


def test_every_method_that_needs_a_fit_raises_not_fitted_error() -> None:
    X, y = _histograms(np.random.default_rng(8), 10)
    model = INBC()
    calls = [lambda: model.predict(X), lambda: model.predict_proba(X), lambda: model.score_samples(X),
             lambda: model.score(X), lambda: model.remove([0]), lambda: model.members(0),
             lambda: model.consolidate_now(), lambda: model.n_features_in_, lambda: model.prior_params_,
             lambda: model.posterior_, lambda: model.store_]
    knn, pu = BhattacharyyaKNN(), PULogistic()
    calls += [lambda: knn.predict(X), lambda: knn.predict_proba(X), lambda: knn.kneighbors(X),
              lambda: p_traversable(knn, X)]
    calls += [lambda: pu.predict(X), lambda: pu.predict_proba(X), lambda: pu.decision_function(X),
              lambda: pu.state_dict()]
    for call in calls:
        with pytest.raises(NotFittedError):
            call()
    # and all of them work once fitted
    model.fit(X)
    knn.fit(X, y)
    pu.fit(X, y)
    for call in calls[:4] + calls[5:]:
        call()
