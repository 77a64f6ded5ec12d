"""The clustering benchmark's data loaders: shapes, scaling, and clear errors on bad CSVs."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.clustering import presentation_order, run_method
from bench.datasets import Dataset, load_csv, real_set, synthetic_sets
from bench.peers import dbstream_threshold


def write(tmp_path: Path, text: str, name: str = "data.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_csv_features_and_labels(tmp_path):
    path = write(tmp_path, "a,b,label\n1.0,2.0,7\n3.0,4.5,3\n5.0,6.0,7\n")
    ds = load_csv(path)
    assert ds.name == "data"
    np.testing.assert_array_equal(ds.X, [[1.0, 2.0], [3.0, 4.5], [5.0, 6.0]])
    # labels are re-coded to 0..k-1 in sorted order
    np.testing.assert_array_equal(ds.y, [1, 0, 1])
    assert ds.X.dtype == np.float64 and ds.y.dtype == np.int64
    assert (ds.n, ds.d, ds.k) == (3, 2, 2)


def test_csv_label_column_can_be_anywhere_and_hold_strings(tmp_path):
    ds = load_csv(write(tmp_path, "label,x\ngrass,0.5\nrock,1.5\ngrass,2.5\n"))
    np.testing.assert_array_equal(ds.X[:, 0], [0.5, 1.5, 2.5])
    np.testing.assert_array_equal(ds.y, [0, 1, 0])


def test_csv_without_label_column_is_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"no 'label' column.*columns: a, b"):
        load_csv(write(tmp_path, "a,b\n1,2\n3,4\n"))


@pytest.mark.parametrize("cell", ["nan", "", "inf", "-inf"])
def test_csv_with_non_finite_feature_is_rejected(tmp_path, cell):
    path = write(tmp_path, f"a,b,label\n1,2,0\n3,{cell},1\n")
    with pytest.raises(ValueError, match=r"non-finite.*row 1, column 1"):
        load_csv(path)


def test_csv_with_missing_label_is_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"'label' has 1 missing value.*row 1"):
        load_csv(write(tmp_path, "a,label\n1,0\n2,\n3,1\n"))


def test_csv_with_fractional_labels_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="non-integer floats"):
        load_csv(write(tmp_path, "a,label\n1,0.5\n2,1\n"))


def test_csv_with_text_feature_is_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"not numeric: colour"):
        load_csv(write(tmp_path, "colour,b,label\nred,1,0\nblue,2,1\n"))


def test_csv_with_only_a_label_column_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="no feature column"):
        load_csv(write(tmp_path, "label\n0\n1\n"))


def test_csv_with_one_row_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="at least 2 rows"):
        load_csv(write(tmp_path, "a,label\n1,0\n"))


def test_empty_and_missing_files_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="cannot parse"):
        load_csv(write(tmp_path, ""))
    with pytest.raises(FileNotFoundError, match="no such CSV"):
        load_csv(tmp_path / "absent.csv")


def test_synthetic_sets_match_the_data_readme(shared_data):
    sets = synthetic_sets(root=shared_data / "synthetic")
    assert [d.name for d in sets] == [f"seed{s}/S{i}" for s in (1, 2, 3) for i in (1, 2, 3)]
    for ds in sets:
        assert ds.family == "synthetic"
        assert (ds.n, ds.d, ds.k) == (1000, 10, 7)
        assert np.isfinite(ds.X).all()


@pytest.mark.parametrize(
    ("name", "shape", "k"), [("iris", (150, 4), 3), ("wine", (178, 13), 3), ("digits", (1797, 16), 10)]
)
def test_real_sets_are_standardized(name, shape, k):
    ds = real_set(name)
    assert ds.X.shape == shape and ds.k == k and ds.family == "real"
    if name == "digits":
        # PCA scores: centred, variances decreasing
        var = ds.X.var(axis=0)
        assert np.all(np.diff(var) <= 1e-9) and ds.meta["pca_dims"] == 16
    else:
        np.testing.assert_allclose(ds.X.std(axis=0), 1.0, atol=1e-9)
    np.testing.assert_allclose(ds.X.mean(axis=0), 0.0, atol=1e-9)


def test_unknown_real_set_is_rejected():
    with pytest.raises(ValueError, match="unknown real data set 'mnist'"):
        real_set("mnist")


def test_presentation_orders_are_reproducible_permutations():
    a, b = presentation_order(50, 3), presentation_order(50, 3)
    np.testing.assert_array_equal(a, b)
    assert sorted(a.tolist()) == list(range(50))
    assert not np.array_equal(presentation_order(50, 4), a)


def test_run_method_scores_labels_in_the_original_order():
    """A method fed shuffled rows must have its labels mapped back before scoring."""
    X = np.repeat(np.arange(4.0), 5)[:, None]
    ds = Dataset("steps", X, np.repeat(np.arange(4), 5))
    # perfect "clusterer" that reads the feature: ARI 1 only if labels are un-permuted correctly
    perfect = run_method("x", ds, lambda Xp, r: Xp[:, 0].astype(int), orders=[0, 1, 2])
    assert perfect.aris == [1.0, 1.0, 1.0] and perfect.n_clusters == [4, 4, 4]
    # labelling by position in the presentation order ignores the data: ARI near 0
    blind = run_method("y", ds, lambda Xp, r: np.arange(len(Xp)) // 5, orders=[0, 1, 2])
    assert max(blind.aris) < 0.5


def test_run_method_records_a_failure_instead_of_raising():
    ds = Dataset("tiny", np.zeros((3, 1)), np.array([0, 1, 0]))

    def broken(X, r):
        raise RuntimeError("boom")

    score = run_method("broken", ds, broken, orders=[0, 1])
    assert not score.ok and "boom" in score.error


def test_dbstream_threshold_scales_with_the_data():
    X = np.random.default_rng(0).normal(size=(200, 3))
    assert dbstream_threshold(10 * X) == pytest.approx(10 * dbstream_threshold(X))


def test_bhc_niw_marginal_is_the_chain_of_student_t_predictives():
    """The BHC peer's log p(D | H1) equals the sum of posterior predictives (scipy's multivariate_t)."""
    from scipy.stats import multivariate_t

    from bench.peers_bhc import _NIW

    rng = np.random.default_rng(1)
    data = rng.normal(size=(40, 3)) @ np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.5], [0.0, 0.0, 0.7]])
    niw = _NIW(data, kappa0=0.5, prior_scale=0.25)
    X = data[:6]
    d, total = 3, 0.0
    for i in range(len(X)):
        prev = X[:i]
        n = len(prev)
        kn, nun = niw.kappa0 + n, niw.nu0 + n
        m = prev.mean(axis=0) if n else niw.mu0
        S = (prev - m).T @ (prev - m) if n else np.zeros((d, d))
        mun = (niw.kappa0 * niw.mu0 + n * m) / kn
        psin = niw.psi0 + S + niw.kappa0 * n / kn * np.outer(m - niw.mu0, m - niw.mu0)
        dof = nun - d + 1
        total += multivariate_t(loc=mun, shape=psin * (kn + 1) / (kn * dof), df=dof).logpdf(X[i])
    mean, scatter = X.mean(axis=0), (X - X.mean(axis=0)).T @ (X - X.mean(axis=0))
    got = niw.log_marginal(np.array([6.0]), mean[None], scatter[None])[0]
    assert got == pytest.approx(total, abs=1e-9)


def test_bhc_recovers_well_separated_blobs():
    from bench.peers_bhc import bhc

    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [6.0, 6.0], [0.0, 6.0]])
    X = np.concatenate([rng.normal(c, 0.3, size=(25, 2)) for c in centres])
    labels = bhc(X)
    truth = np.repeat(np.arange(3), 25)
    # the same partition up to renaming
    assert len(set(zip(labels.tolist(), truth.tolist()))) == 3 == len(set(labels.tolist()))


def test_targets_pass_and_fail_on_the_measured_numbers():
    from bench.clustering import Score, check_targets, mean_row

    def ds(name, family, n=1000, d=10):
        return Dataset(name, np.zeros((n, d)), np.arange(n) % 7, family=family)

    sets = [ds("seed1/S1", "synthetic"), ds("seed1/S2", "synthetic"), ds("iris", "real", 150, 4)]

    def score(method, name, ari, secs):
        return Score(method, name, aris=[ari], n_clusters=[7], seconds=[secs], cpu_seconds=[secs])

    scores = {
        "INBC": {"seed1/S1": score("INBC", "seed1/S1", 0.9, 0.2), "seed1/S2": score("INBC", "seed1/S2", 0.6, 0.4),
                 "iris": score("INBC", "iris", 0.7, 0.1)},
        "BGMM": {"seed1/S1": score("BGMM", "seed1/S1", 0.5, 1.0), "seed1/S2": score("BGMM", "seed1/S2", 0.8, 1.0),
                 "iris": score("BGMM", "iris", 0.6, 1.0)},
        "DBSTREAM": {"iris": score("DBSTREAM", "iris", 0.75, 0.1)},
    }
    means = [mean_row("mean over S1-S3", ["seed1/S1", "seed1/S2"], scores, ["INBC", "BGMM"])]
    assert means[0]["methods"]["INBC"]["ari_mean"] == pytest.approx(0.75)
    got = {t["target"]: t for t in check_targets(sets, scores, "INBC", means)}
    assert got["mean ARI over S1-S3 >= 0.8"]["pass"] is False
    assert got["above BGMM on every synthetic set"]["pass"] is False
    assert "not: seed1/S2" in got["above BGMM on every synthetic set"]["measured"]
    timing = next(t for name, t in got.items() if name.startswith("1000x10"))
    assert timing["pass"] is False  # median of 0.2 s and 0.4 s is 0.3 s, not under it
    assert got["above BGMM on each real set"]["pass"] is True
    assert got["above DBSTREAM on each real set"]["pass"] is False


def test_inbc_arguments_from_the_command_line():
    from bench.clustering import parse_kwargs

    assert parse_kwargs(["alpha=0.5", "prior=frozen", "nu0=None", "realloc='full'"]) == {
        "alpha": 0.5, "prior": "frozen", "nu0": None, "realloc": "full"
    }
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_kwargs(["alpha"])
