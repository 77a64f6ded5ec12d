"""BhattacharyyaKNN keeps its references' square roots between queries: the answers are bit for bit
those of ``bhattacharyya_distance``, and a new fit, a new ``references_`` or other blocks are seen."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from inbc.classifier import BhattacharyyaKNN, bhattacharyya_distance

BLOCKS = [6, 4]


def _hist(rng: np.random.Generator, n: int) -> np.ndarray:
    h = rng.random((n, 10)) ** 3  # uneven bins, some near zero
    h[:, :6] /= h[:, :6].sum(1, keepdims=True)
    h[:, 6:] /= h[:, 6:].sum(1, keepdims=True)
    return h


def _brute_force(clf: BhattacharyyaKNN, query: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """What kneighbors computed before the cache: the public distance, recomputed every call."""
    d = bhattacharyya_distance(torch.from_numpy(query).to(torch.float32), clf.references_, clf.blocks)
    return torch.topk(d, min(clf.k, d.shape[1]), dim=1, largest=False)


def _plain_distance(P: np.ndarray, Q: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Eq. 23 per block as one plain float64 expression (what the in-place version must equal)."""
    p, q = torch.from_numpy(P), torch.from_numpy(Q)
    total = torch.zeros(len(P), len(Q), dtype=torch.float64)
    start = 0
    for size in sizes:
        pb, qb = p[:, start:start + size], q[:, start:start + size]
        bc = (pb.sqrt() @ qb.sqrt().T) / torch.sqrt(pb.sum(1)[:, None] * qb.sum(1)[None, :])
        total = total + (1.0 - bc).clamp_min(0.0).sqrt()
        start += size
    return (total / len(sizes)).numpy()


def test_distances_are_bit_for_bit_the_plain_expression():
    rng = np.random.default_rng(4)
    P = _hist(rng, 70) * rng.uniform(0.5, 3.0, (70, 1))  # unnormalised rows: the general path
    P[::7, 2] = 0.0  # empty bins
    Q = np.vstack([_hist(rng, 90) * 2.0, P[:20]])  # identical rows: 1 - BC rounds around 0, the clamp acts
    got = bhattacharyya_distance(P, Q, blocks=BLOCKS)
    want = _plain_distance(P, Q, BLOCKS)
    assert got.dtype == np.float64 and np.array_equal(got.view(np.int64), want.view(np.int64))
    assert (got[:20, 90:].diagonal() < 1e-7).all()  # a histogram against itself


@pytest.mark.parametrize("scale_q", [1.0, 2.0])
def test_normalised_blocks_take_the_short_path_and_equal_the_plain_expression(scale_q):
    rng = np.random.default_rng(5)
    P = _hist(rng, 60).astype(np.float32).astype(np.float64)  # float32 rounding: masses 1 +- 1e-7
    Q = np.vstack([_hist(rng, 50), P[:10]]) * scale_q  # 2.0: one side unit, the other not
    got = bhattacharyya_distance(P, Q, blocks=BLOCKS)
    want = _plain_distance(P, Q, BLOCKS)
    far = want > 1e-3  # sqrt(1 - BC) turns a 1e-16 rounding of BC into 1e-8 for identical rows
    np.testing.assert_allclose(got[far], want[far], rtol=1e-12)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)
    assert (got[:10, 50:].diagonal() < 1e-7).all()


def test_cached_references_give_the_distances_of_bhattacharyya_distance():
    rng = np.random.default_rng(0)
    refs, query = _hist(rng, 200), _hist(rng, 50)
    clf = BhattacharyyaKNN(k=5, weights="distance", blocks=BLOCKS, prior_weight=2.0).fit(
        refs, rng.integers(0, 2, 200))
    for _ in range(2):  # the first query prepares the references, the second reuses them
        dist, idx = clf.kneighbors(query)
        ref_dist, ref_idx = _brute_force(clf, query)
        assert torch.equal(dist, ref_dist) and torch.equal(idx, ref_idx)


def test_a_new_fit_replaces_the_cached_references():
    rng = np.random.default_rng(1)
    query = _hist(rng, 30)
    clf = BhattacharyyaKNN(k=3, blocks=BLOCKS).fit(_hist(rng, 40), rng.integers(0, 2, 40))
    first = clf.predict_proba(query)
    refs2, y2 = _hist(rng, 60), rng.integers(0, 2, 60)
    clf.fit(refs2, y2)
    fresh = BhattacharyyaKNN(k=3, blocks=BLOCKS).fit(refs2, y2)
    np.testing.assert_array_equal(clf.predict_proba(query), fresh.predict_proba(query))
    assert not np.array_equal(first, fresh.predict_proba(query))  # the refit did change the answer


def test_new_blocks_or_a_new_references_tensor_are_seen():
    rng = np.random.default_rng(2)
    refs, query = _hist(rng, 80), _hist(rng, 20)
    clf = BhattacharyyaKNN(k=4, blocks=BLOCKS).fit(refs, rng.integers(0, 2, 80))
    clf.kneighbors(query)
    clf.blocks = None  # one histogram over all bins now
    dist, idx = clf.kneighbors(query)
    ref_dist, ref_idx = _brute_force(clf, query)
    assert torch.equal(dist, ref_dist) and torch.equal(idx, ref_idx)
    clf.references_ = torch.from_numpy(_hist(rng, 80)).to(torch.float32)
    dist, idx = clf.kneighbors(query)
    ref_dist, ref_idx = _brute_force(clf, query)
    assert torch.equal(dist, ref_dist) and torch.equal(idx, ref_idx)


def test_a_query_without_mass_in_a_block_still_raises():
    rng = np.random.default_rng(3)
    clf = BhattacharyyaKNN(k=2, blocks=BLOCKS).fit(_hist(rng, 10), rng.integers(0, 2, 10))
    bad = _hist(rng, 2)
    bad[1, 6:] = 0.0
    with pytest.raises(ValueError, match=r"no mass in bins \[6, 10\)"):
        clf.predict_proba(bad)


def test_tensor_distances_run_in_float32_close_to_the_float64_ones():
    rng = np.random.default_rng(6)
    P = _hist(rng, 80).astype(np.float32)
    Q = np.vstack([_hist(rng, 60).astype(np.float32), P[:10]])
    got = bhattacharyya_distance(torch.from_numpy(P), torch.from_numpy(Q), blocks=BLOCKS)
    want = bhattacharyya_distance(P.astype(np.float64), Q.astype(np.float64), blocks=BLOCKS)
    assert got.dtype == torch.float32
    far = want > 1e-3  # away from identical rows, where sqrt(1 - BC) magnifies float32 rounding
    np.testing.assert_allclose(got.numpy()[far], want[far], rtol=0, atol=1e-4)
    assert (got[:10, 60:].diagonal() < 1e-3).all()  # a histogram against itself: near 0
    # the kNN ranks the references as the float64 distances do, up to near-ties
    clf = BhattacharyyaKNN(k=5, blocks=BLOCKS).fit(Q, rng.integers(0, 2, len(Q)))
    _, idx = clf.kneighbors(P)
    order64 = np.argsort(want, axis=1, kind="stable")[:, :5]
    agree = (idx.numpy() == order64).mean()
    assert agree > 0.97, agree


def test_queries_reuse_this_threads_scratch_and_answer_as_before():
    """A query's distances lie in the thread's scratch storage, kept between queries and grown when
    a query is larger; the answers stay bit for bit the public distance's, and another thread
    computes in storage of its own."""
    import threading

    from inbc import classifier

    rng = np.random.default_rng(7)
    clf = BhattacharyyaKNN(k=3, blocks=BLOCKS).fit(_hist(rng, 40), rng.integers(0, 2, 40))
    small, large = _hist(rng, 5), _hist(rng, 30)
    for q in (small, large, small):
        d, i = clf.kneighbors(q)
        want_d, want_i = _brute_force(clf, q)
        assert torch.equal(d, want_d) and torch.equal(i, want_i)
    storage = classifier._SCRATCH.storage[torch.float32]
    assert storage.numel() >= 2 * 30 * 40
    clf.kneighbors(small)
    assert classifier._SCRATCH.storage[torch.float32] is storage  # kept, not made again
    other: dict = {}

    def query() -> None:
        clf.kneighbors(small)
        other["storage"] = classifier._SCRATCH.storage[torch.float32]

    t = threading.Thread(target=query)
    t.start()
    t.join()
    assert other["storage"] is not storage
    public = bhattacharyya_distance(torch.from_numpy(small).to(torch.float32), clf.references_, clf.blocks)
    assert public.untyped_storage().data_ptr() != storage.untyped_storage().data_ptr()  # never the scratch



def test_a_query_too_large_for_the_scratch_gets_matrices_of_its_own(monkeypatch):
    from inbc import classifier

    rng = np.random.default_rng(8)
    clf = BhattacharyyaKNN(k=3, blocks=BLOCKS).fit(_hist(rng, 40), rng.integers(0, 2, 40))
    clf.kneighbors(_hist(rng, 5))
    kept = classifier._SCRATCH.storage[torch.float32]
    monkeypatch.setattr(classifier, "SCRATCH_MAX_ELEMENTS", 2 * 10 * 40)
    big = _hist(rng, 11)  # 2 x 11 x 40 elements: over the cap
    d, i = clf.kneighbors(big)
    want_d, want_i = _brute_force(clf, big)
    assert torch.equal(d, want_d) and torch.equal(i, want_i)
    assert classifier._SCRATCH.storage[torch.float32] is kept  # not grown to it
