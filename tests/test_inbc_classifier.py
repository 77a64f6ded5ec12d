"""Cluster labels (eq. 22), Bhattacharyya distance (eq. 23) and the kNN classifier."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image
from skimage.feature import local_binary_pattern

from inbc.classifier import BhattacharyyaKNN, bhattacharyya_distance, cluster_labels

# ---------------------------------------------------------------- eq. 22


def test_cluster_labels_hand_counts_and_exact_half_boundary() -> None:
    # cluster 0: 3 traversable, 1 obstacle (0.25) -> traversable
    # cluster 1: 2 traversable, 2 obstacle (exactly 0.5) -> non-traversable (eq. 22 uses >=)
    # cluster 2: 0 traversable, 1 obstacle -> non-traversable
    # cluster 3: no samples -> unknown
    # cluster 4: 1 traversable, 0 obstacle -> traversable
    clusters = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 4])
    labels = np.array([1, 1, 1, 0, 1, 0, 1, 0, 0, 1])
    out = cluster_labels(clusters, labels, n_clusters=5)
    np.testing.assert_array_equal(out.labels, [1, 0, 0, -1, 1])
    np.testing.assert_array_equal(out.counts, [4, 4, 1, 0, 1])
    np.testing.assert_allclose(out.nontraversable_fraction[[0, 1, 2, 4]], [0.25, 0.5, 1.0, 0.0])
    assert np.isnan(out.nontraversable_fraction[3])


def test_cluster_labels_boundary_just_below_half_is_traversable() -> None:
    # 49 obstacle of 99 is 0.4949... -> traversable; 50 of 100 -> non-traversable
    c = np.zeros(99, dtype=int)
    y = np.r_[np.zeros(49, int), np.ones(50, int)]
    assert cluster_labels(c, y).labels[0] == 1
    c = np.zeros(100, dtype=int)
    y = np.r_[np.zeros(50, int), np.ones(50, int)]
    assert cluster_labels(c, y).labels[0] == 0


def test_cluster_labels_accepts_torch() -> None:
    out = cluster_labels(torch.tensor([1, 1, 0]), torch.tensor([0, 0, 1]))
    np.testing.assert_array_equal(out.labels, [1, 0])


@pytest.mark.parametrize(
    "clusters, labels, kwargs, match",
    [
        ([0, 1], [1], {}, "entries"),
        ([0, -1], [1, 0], {}, "negative"),
        ([0, 1], [1, 2], {}, "sample_labels"),
        ([0, 3], [1, 0], {"n_clusters": 2}, "out of range"),
        ([0.5, 1], [1, 0], {}, "integer"),
        ([[0, 1]], [[1, 0]], {}, "1-D"),
        ([0, 1], [1, 0], {"threshold": 0.0}, "threshold"),
    ],
)
def test_cluster_labels_bad_input(clusters, labels, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        cluster_labels(np.array(clusters), np.array(labels), **kwargs)


# ---------------------------------------------------------------- eq. 23


def _random_hist(rng: np.random.Generator, n: int, sizes: tuple[int, ...]) -> np.ndarray:
    parts = [rng.dirichlet(np.full(s, 0.5), size=n) for s in sizes]
    return np.concatenate(parts, axis=1)


def test_distance_zero_for_identical_and_symmetric() -> None:
    rng = np.random.default_rng(0)
    P = _random_hist(rng, 7, (16, 10))
    Q = _random_hist(rng, 5, (16, 10))
    d_pp = bhattacharyya_distance(P, P, blocks=[16, 10])
    np.testing.assert_allclose(np.diag(d_pp), 0.0, atol=1e-6)
    d_pq = bhattacharyya_distance(P, Q, blocks=[16, 10])
    d_qp = bhattacharyya_distance(Q, P, blocks=[16, 10])
    np.testing.assert_allclose(d_pq, d_qp.T, atol=1e-12)
    assert d_pq.shape == (7, 5)
    assert (d_pq > 0).all() and (d_pq <= 1).all()


def test_distance_matches_opencv_compare_hist() -> None:
    rng = np.random.default_rng(1)
    P = rng.random((4, 32)) * 10  # unnormalized: both normalize by the totals
    Q = rng.random((3, 32)) * 3
    d = bhattacharyya_distance(P, Q)
    for i in range(4):
        for j in range(3):
            ref = cv2.compareHist(P[i].astype(np.float32), Q[j].astype(np.float32), cv2.HISTCMP_BHATTACHARYYA)
            assert d[i, j] == pytest.approx(ref, abs=1e-5)


def test_distance_blocks_is_mean_of_per_block_distances() -> None:
    rng = np.random.default_rng(2)
    P, Q = _random_hist(rng, 3, (8, 5)), _random_hist(rng, 2, (8, 5))
    direct = np.zeros((3, 2))
    for s in (slice(0, 8), slice(8, 13)):
        bc = np.sqrt(P[:, None, s] * Q[None, :, s]).sum(-1)
        direct += np.sqrt(np.maximum(1 - bc, 0)) / 2
    np.testing.assert_allclose(bhattacharyya_distance(P, Q, blocks=[8, 5]), direct, atol=1e-12)
    np.testing.assert_allclose(bhattacharyya_distance(P, Q, blocks=[slice(0, 8), slice(8, 13)]), direct, atol=1e-12)
    np.testing.assert_allclose(bhattacharyya_distance(P, Q, blocks=[(0, 8), (8, 13)]), direct, atol=1e-12)


def test_distance_disjoint_is_one_and_torch_in_torch_out() -> None:
    P = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    Q = torch.tensor([[0.0, 0.5, 0.5, 0.0], [1.0, 0.0, 0.0, 0.0]])
    d = bhattacharyya_distance(P, Q)
    assert isinstance(d, torch.Tensor) and d.dtype == torch.float32
    torch.testing.assert_close(d, torch.tensor([[1.0, 0.0]]))


@settings(max_examples=40, deadline=None)
@given(
    arrays(np.float64, (3, 6), elements=st.floats(0, 1e3)),
    arrays(np.float64, (2, 6), elements=st.floats(0, 1e3)),
)
def test_distance_never_nan_and_bounded(P: np.ndarray, Q: np.ndarray) -> None:
    P[:, 0] += 1e-3  # every row needs some mass
    Q[:, 0] += 1e-3
    d = bhattacharyya_distance(P, Q)
    assert np.isfinite(d).all() and (d >= 0).all() and (d <= 1 + 1e-12).all()


@pytest.mark.parametrize(
    "P, Q, blocks, match",
    [
        (np.ones((2, 4)), np.ones((2, 5)), None, "bins"),
        (np.array([[1.0, -0.1, 0.5]]), np.ones((1, 3)), None, "negative"),
        (np.array([[1.0, np.nan, 0.5]]), np.ones((1, 3)), None, "NaN"),
        (np.ones((1, 3)), np.array([[np.inf, 0, 0]]), None, "NaN or inf"),
        (np.array([[0.0, 0.0, 1.0]]), np.ones((1, 3)), [2, 1], "no mass"),
        (np.ones((1, 3)), np.ones((1, 3)), [2, 2], "bins"),
        (np.ones((1, 2, 3)), np.ones((1, 3)), None, "shape"),
        (np.array([["a", "b"]]), np.ones((1, 2)), None, "numeric"),
    ],
)
def test_distance_bad_input(P, Q, blocks, match) -> None:
    with pytest.raises(ValueError, match=match):
        bhattacharyya_distance(P, Q, blocks=blocks)


# ---------------------------------------------------------------- the classifier


def test_knn_uniform_vote_fraction_and_distance_weights() -> None:
    # references on a 3-bin simplex; query nearest to ref 0, then 1, then 2
    refs = np.array([[1.0, 0, 0], [0.8, 0.2, 0], [0, 0, 1.0], [0, 1.0, 0]])
    y = np.array([1, 0, 1, 0])
    q = np.array([[0.95, 0.05, 0.0]])
    d = bhattacharyya_distance(q, refs)[0]
    order = np.argsort(d)
    clf = BhattacharyyaKNN(k=2).fit(refs, y)
    assert clf.predict_proba(q)[0, 1] == pytest.approx(y[order[:2]].mean())
    clf3 = BhattacharyyaKNN(k=3, weights="distance").fit(refs, y)
    w = 1 / (d[order[:3]] + 1e-6)
    assert clf3.predict_proba(q)[0, 1] == pytest.approx((w * y[order[:3]]).sum() / w.sum(), rel=1e-5)
    # k larger than the number of references: all vote
    assert BhattacharyyaKNN(k=50).fit(refs, y).predict_proba(q)[0, 1] == pytest.approx(0.5)


def test_knn_prior_weight_pulls_unfamiliar_queries_to_half() -> None:
    refs = np.array([[1.0, 0, 0], [0.9, 0.1, 0]])
    y = np.array([1, 1])
    near, far = np.array([[0.95, 0.05, 0.0]]), np.array([[0.1, 0.1, 0.8]])
    plain = BhattacharyyaKNN(k=2, weights="distance").fit(refs, y)
    assert plain.predict_proba(near)[0, 1] == 1.0 and plain.predict_proba(far)[0, 1] == 1.0  # a tie
    smooth = BhattacharyyaKNN(k=2, weights="distance", prior_weight=2.0).fit(refs, y)
    p_near, p_far = smooth.predict_proba(near)[0, 1], smooth.predict_proba(far)[0, 1]
    assert 0.5 < p_far < p_near < 1.0
    d = bhattacharyya_distance(far, refs)[0]
    w = 1 / (d + 1e-6)
    assert p_far == pytest.approx((w.sum() + 1.0) / (w.sum() + 2.0))
    # uniform weights: (n_traversable + a/2) / (k + a)
    uni = BhattacharyyaKNN(k=2, prior_weight=2.0).fit(refs, y)
    assert uni.predict_proba(far)[0, 1] == pytest.approx(3 / 4)


def test_knn_mean_representation_uses_cluster_means_and_eq22_labels() -> None:
    X = np.array([[1.0, 0], [0.9, 0.1], [0.8, 0.2], [0, 1.0], [0.1, 0.9]])
    y = np.array([1, 1, 0, 0, 0])  # cluster 0: 1/3 obstacle -> traversable; cluster 1 -> obstacle
    clusters = np.array([0, 0, 0, 1, 1])
    clf = BhattacharyyaKNN(k=1, representation="mean").fit(X, y, clusters=clusters)
    np.testing.assert_allclose(clf.references_.numpy(), [[0.9, 0.1], [0.05, 0.95]], atol=1e-6)
    np.testing.assert_array_equal(clf.reference_labels_, [1, 0])
    np.testing.assert_array_equal(clf.predict(np.array([[0.8, 0.2], [0.2, 0.8]])), [1, 0])
    # members: the mislabelled member at [0.8, 0.2] votes with its cluster's label (traversable)
    mem = BhattacharyyaKNN(k=1, representation="members").fit(X, y, clusters=clusters)
    assert mem.references_.shape == (5, 2)
    np.testing.assert_array_equal(mem.reference_labels_, [1, 1, 1, 0, 0])
    assert mem.predict_proba(np.array([[0.8, 0.2]]))[0, 1] == 1.0


class _FakeINBC:
    """Just the attributes ``from_inbc`` reads: held ids and their cluster indices."""

    def __init__(self, point_ids: np.ndarray, labels: np.ndarray) -> None:
        self.point_ids_, self.labels_ = point_ids, labels


def test_from_inbc_aligns_ids_and_rejects_unknown_ids() -> None:
    model = _FakeINBC(np.array([10, 3, 7, 5]), np.array([0, 1, 0, 1]))
    hist = np.array([[0.0, 1.0], [1.0, 0.0], [0.9, 0.1], [0.1, 0.9]])
    ids = np.array([3, 7, 10, 5])  # ids 3, 5 in cluster 1; 7, 10 in cluster 0
    y = np.array([1, 1, 0, 0])
    clf = BhattacharyyaKNN.from_inbc(model, hist, y, ids=ids, k=1)
    np.testing.assert_array_equal(clf.cluster_labels_.counts, [2, 2])
    np.testing.assert_array_equal(clf.cluster_labels_.labels, [0, 0])  # each cluster 1 of 2 obstacle
    with pytest.raises(ValueError, match="not held"):
        BhattacharyyaKNN.from_inbc(model, hist, y, ids=np.array([3, 7, 10, 99]))


def test_from_inbc_with_the_real_clusterer() -> None:
    """INBC clusters a projection of two kinds of histograms; the classifier built from its
    clusters labels new histograms of each kind by the kind's majority label."""
    from inbc import INBC

    rng = np.random.default_rng(4)
    base_a, base_b = rng.dirichlet(np.ones(12)), rng.dirichlet(np.ones(12))

    def draw(base: np.ndarray, n: int) -> np.ndarray:
        return np.array([rng.dirichlet(200 * base + 0.5) for _ in range(n)])

    H = np.r_[draw(base_a, 60), draw(base_b, 60)]
    y = np.r_[np.ones(60, int), np.zeros(60, int)]
    y[[0, 1, 60]] = [0, 0, 1]  # a few wrong labels on each side
    order = rng.permutation(len(H))
    sq = np.sqrt(H)
    _, _, vt = np.linalg.svd(sq - sq.mean(0), full_matrices=False)
    Z = (sq - sq.mean(0)) @ vt[:3].T
    model = INBC(random_state=0).partial_fit(Z[order])
    ids = np.asarray(model.last_ids_)
    clf = BhattacharyyaKNN.from_inbc(model, H[order], y[order], ids=ids, k=1, representation="mean")
    assert clf.cluster_labels_.counts.sum() == len(H)
    new_a, new_b = draw(base_a, 20), draw(base_b, 20)
    np.testing.assert_array_equal(clf.predict(new_a), np.ones(20, int))
    np.testing.assert_array_equal(clf.predict(new_b), np.zeros(20, int))


@pytest.mark.parametrize(
    "params, match",
    [({"k": 0}, "k must"), ({"k": 2.5}, "k must"), ({"representation": "median"}, "representation"),
     ({"weights": "gauss"}, "weights"), ({"prior_weight": -1.0}, "prior_weight"),
     ({"prior_weight": float("nan")}, "prior_weight")],
)
def test_knn_bad_params(params, match) -> None:
    with pytest.raises(ValueError, match=match):
        BhattacharyyaKNN(**params).fit(np.eye(3), np.array([1, 0, 1]))


def test_knn_bad_input_leaves_fitted_state() -> None:
    clf = BhattacharyyaKNN(k=1).fit(np.eye(3), np.array([1, 0, 1]))
    before = clf.references_.clone()
    with pytest.raises(ValueError, match="y must"):
        clf.fit(np.eye(3), np.array([1, 0]))
    with pytest.raises(ValueError, match="negative"):
        clf.fit(-np.eye(3), np.array([1, 0, 1]))
    with pytest.raises(ValueError, match="clusters"):
        clf.fit(np.eye(3), np.array([1, 0, 1]), clusters=np.array([0, 1]))
    torch.testing.assert_close(clf.references_, before)
    with pytest.raises(ValueError, match="bins"):
        clf.predict_proba(np.ones((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        clf.predict_proba(np.array([[np.nan, 0, 1]]))
    with pytest.raises(ValueError, match="not fitted"):
        BhattacharyyaKNN().predict_proba(np.eye(3))


# ---------------------------------------------------------------- real textures (YCOR)

PATCH = 32
SMOOTH_TRAIL, HIGH_VEGETATION = 1, 7


def _hsv_lbp_histogram(rgb: np.ndarray) -> np.ndarray:
    """HSV (8x4x4) colour + rotation-invariant uniform LBP (P=8, R=1) histograms, each sums to 1."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    colour = cv2.calcHist([hsv], [0, 1, 2], None, [8, 4, 4], [0, 180, 0, 256, 0, 256]).ravel()
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    lbp = local_binary_pattern(gray, 8, 1, method="uniform")[1:-1, 1:-1]
    texture = np.bincount(lbp.astype(int).ravel(), minlength=10).astype(np.float64)
    return np.r_[colour / colour.sum(), texture / texture.sum()]


def _checkerboard_patches(frame_dir: Path, cls: int) -> tuple[np.ndarray, np.ndarray]:
    """Histograms of the 32x32 cells at least 95% of class ``cls``, split like a checkerboard:
    (cells to teach, the interleaved cells to test)."""
    rgb = np.asarray(Image.open(frame_dir / "rgb.jpg").convert("RGB"))
    lab = np.asarray(Image.open(frame_dir / "labels.png"))
    teach, test = [], []
    for i, r in enumerate(range(0, lab.shape[0] - PATCH, PATCH)):
        for j, c in enumerate(range(0, lab.shape[1] - PATCH, PATCH)):
            if (lab[r : r + PATCH, c : c + PATCH] == cls).mean() >= 0.95:
                h = _hsv_lbp_histogram(np.ascontiguousarray(rgb[r : r + PATCH, c : c + PATCH]))
                (teach if (i + j) % 2 == 0 else test).append(h)
    return np.array(teach), np.array(test)


def _three_clusters_per_class(hist: np.ndarray, offset: int) -> np.ndarray:
    """Stand-in for INBC's clusters: k-means (k=3) inside one class, on sqrt-histograms."""
    from sklearn.cluster import KMeans

    return offset + KMeans(3, n_init=3, random_state=0).fit_predict(np.sqrt(hist))


@pytest.mark.parametrize("frame", ["iid000000", "iid000010"])
@pytest.mark.parametrize("representation, k", [("mean", 1), ("members", 5)])
def test_separates_trail_from_trees_on_real_frames(shared_data: Path, frame: str, representation: str, k: int) -> None:
    """Taught smooth trail (traversable) and trees (not) on half the cells of a real YCOR frame,
    it classifies the other, interleaved half."""
    frame_dir = shared_data / "ycor" / "train" / frame
    trail_teach, trail_test = _checkerboard_patches(frame_dir, SMOOTH_TRAIL)
    trees_teach, trees_test = _checkerboard_patches(frame_dir, HIGH_VEGETATION)
    assert min(len(trail_teach), len(trees_teach), len(trail_test), len(trees_test)) >= 15
    X = np.r_[trail_teach, trees_teach]
    y = np.r_[np.ones(len(trail_teach), int), np.zeros(len(trees_teach), int)]
    clusters = np.r_[_three_clusters_per_class(trail_teach, 0), _three_clusters_per_class(trees_teach, 3)]
    y[:2] = 0  # a couple of mislabelled footprint samples: the clusters' majority outvotes them
    clf = BhattacharyyaKNN(k=k, representation=representation, blocks=[128, 10]).fit(X, y, clusters=clusters)
    np.testing.assert_array_equal(clf.cluster_labels_.labels, [1, 1, 1, 0, 0, 0])
    acc_trail = clf.predict(trail_test).mean()
    acc_trees = 1 - clf.predict(trees_test).mean()
    assert acc_trail >= 0.85 and acc_trees >= 0.85, (acc_trail, acc_trees)


def test_texture_block_separates_same_colours() -> None:
    """Stripes and the same pixels shuffled have identical colour histograms; the LBP block alone
    must tell them apart, and the per-block mean distance must be half the LBP distance."""
    rng = np.random.default_rng(3)
    samples, labels = [], []
    for i in range(20):
        row = rng.integers(60, 200, size=(1, 64, 3), dtype=np.uint8)
        stripes = np.repeat(np.roll(row, i, axis=1), PATCH, axis=0)[:, :PATCH]  # vertical stripes
        shuffled = rng.permutation(stripes.reshape(-1, 3)).reshape(stripes.shape)
        samples += [_hsv_lbp_histogram(np.ascontiguousarray(stripes)), _hsv_lbp_histogram(shuffled)]
        labels += [1, 0]
    H, y = np.array(samples), np.array(labels)
    colour_d = bhattacharyya_distance(H[0::2, :128], H[1::2, :128])
    np.testing.assert_allclose(np.diag(colour_d), 0.0, atol=1e-6)  # the same pixels, so the same colours
    d_all = bhattacharyya_distance(H[:2], H[:2], blocks=[128, 10])
    d_lbp = bhattacharyya_distance(H[:2, 128:], H[:2, 128:])
    assert d_all[0, 1] == pytest.approx((colour_d[0, 0] + d_lbp[0, 1]) / 2)
    clf = BhattacharyyaKNN(k=3, representation="members", blocks=[128, 10]).fit(H[:20], y[:20], clusters=y[:20])
    np.testing.assert_array_equal(clf.predict(H[20:]), y[20:])
