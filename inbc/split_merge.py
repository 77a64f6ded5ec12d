"""The split test (eq. 19) and the merge test (eq. 20) on a cluster table.

Each function changes the table and the point store and returns what it changed (a
:class:`Split`, the merged clusters), so the estimator decides what to reallocate afterwards.

Split: the cluster is bisected by 2-means (started from the sign of the projection on its principal
axis, or from seeded k-means++ starts), refined by hard-EM with the halves' Normal-Wishart
predictives, and split when ``R_s = 1 / R_m < 1`` with
``log R_m = log alpha + log Γ(n1) + log Γ(n2) - log Γ(n) + log p(X1) + log p(X2) - log p(X)``.
Merge: the pair with the smallest ``R_m`` is merged while ``R_m < 1``.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy.special import gammaln

from inbc.posterior import Posterior, student_t_const
from inbc.table import PointStore


class Draws:
    """Numbered seeded draws: draw ``i`` uses ``default_rng((seed, i))``, so a reloaded model
    continues the same sequence (``calls`` is saved with it)."""

    def __init__(self, seed: int, calls: int = 0) -> None:
        self.seed, self.calls = seed, calls

    def rng(self) -> np.random.Generator:
        rng = np.random.default_rng((self.seed, self.calls))
        self.calls += 1
        return rng


class Split(NamedTuple):
    """A split of cluster ``k``: its second half is the new cluster ``j``; ``rows`` held both."""

    k: int
    j: int
    rows: np.ndarray


def principal_axis(S: np.ndarray, iters: int = 30) -> np.ndarray:
    """Leading eigenvector of the symmetric PSD ``S (d, d)`` by power iteration.

    Why not ``eigh``: LAPACK's symmetric eigensolver costs many times the few matrix-vector
    products needed here (thread start-up on small matrices; docs/inbc.md has the figures), and
    the bisection only needs a direction to start 2-means from.
    """
    v = S[:, int(np.argmax(np.diag(S)))].copy()
    norm = np.linalg.norm(v)
    if norm == 0.0:
        v = np.ones(S.shape[0])
        norm = np.linalg.norm(v)
    v /= norm
    for _ in range(iters):
        w = S @ v
        norm = np.linalg.norm(w)
        if norm == 0.0:
            break
        w /= norm
        if np.abs(w - v).max() < 1e-6:
            v = w
            break
        v = w
    return v


def half_scores(post: Posterior, Xfit: np.ndarray, mask: np.ndarray, Xeval: np.ndarray) -> np.ndarray | None:
    """Hard-EM step of a bisection: which points of ``Xeval`` have the larger ``n_h p(x | X_h)``
    for the second half of ``Xfit`` (``mask``) than for the first. None if a half is too small.
    (Full-covariance predictives whatever the component model: this only proposes the halves.)"""
    p = post.prior
    d, k0, nu0, mu0, psi0 = p.d, p.kappa0, p.nu0, p.mu0, p.psi0
    scores = []
    for half in (~mask, mask):
        Xh = Xfit[half]
        n = Xh.shape[0]
        if n < 2:
            return None
        mean = Xh.mean(0)
        C = Xh - mean
        kap, nu = k0 + n, nu0 + n
        dm = mean - mu0
        psi = psi0 + C.T @ C + (k0 * n / kap) * np.outer(dm, dm)
        L = np.linalg.cholesky(psi)
        mu_n = (k0 * mu0 + n * mean) / kap
        D = Xeval - mu_n
        q = ((D @ np.linalg.inv(psi)) * D).sum(1)
        ld = 2.0 * float(np.log(np.diagonal(L)).sum())
        const = student_t_const(nu, kap, d, ld)
        scores.append(math.log(n) + const - 0.5 * (nu + 1) * np.log1p(kap / (kap + 1) * q))
    return scores[1] > scores[0]


def _two_means(Xk: np.ndarray, mask: np.ndarray) -> np.ndarray:
    for _ in range(20):
        c1 = Xk[~mask].mean(0)
        c2 = Xk[mask].mean(0)
        new = Xk @ (c2 - c1) > 0.5 * float(c2 @ c2 - c1 @ c1)
        if new.all() or not new.any() or (new == mask).all():
            break
        mask = new
    return mask


def bisect(post: Posterior, store: PointStore, rows: np.ndarray, k: int, attempt: int, draws: Draws,
           sample: int, refine: bool) -> np.ndarray:
    """2-means bisection of cluster ``k``'s member ``rows``: boolean mask ``(len(rows),)`` of the second half.

    Attempt 0 starts from the sign of the projection on the principal axis; further attempts
    start from two members drawn with the seed (the second with k-means++ weights). A cluster
    larger than ``sample`` is bisected on a seeded random sample of that size and every member then
    goes to the nearer half (by the refined halves' predictives, or by 2-means centres), which keeps
    the cost of a test O(n d^2) with a small constant.

    In numpy on the host whatever the device: a bisection is ~100 small array operations on at
    most ``sample`` points, where torch's per-op dispatch cost more than the maths.
    """
    X_all = store.host(rows)
    Xk = X_all
    if len(rows) > sample:
        pick = np.sort(draws.rng().choice(len(rows), sample, replace=False))
        Xk = X_all[pick]
    cv = post.table.cv
    if attempt == 0:
        mask = (Xk - cv["mean"][k]) @ principal_axis(cv["scatter"][k]) > 0
    else:
        rng = draws.rng()
        i = int(rng.integers(len(Xk)))
        d2 = ((Xk - Xk[i]) ** 2).sum(1)
        j = int(rng.choice(len(Xk), p=d2 / d2.sum())) if d2.sum() > 0 else (i + 1) % len(Xk)
        mask = ((Xk - Xk[j]) ** 2).sum(1) < d2
    if mask.all() or not mask.any():
        mask = draws.rng().random(len(Xk)) < 0.5
        if mask.all() or not mask.any():
            mask[0] = ~mask[0]
    mask = _two_means(Xk, mask)
    if refine:
        for _ in range(10):
            new = half_scores(post, Xk, mask, Xk)
            if new is None or new.all() or not new.any() or (new == mask).all():
                break
            mask = new
    if Xk is not X_all:
        full = half_scores(post, Xk, mask, X_all) if refine else None
        if full is None:
            c1, c2 = Xk[~mask].mean(0), Xk[mask].mean(0)
            full = X_all @ (c2 - c1) > 0.5 * float(c2 @ c2 - c1 @ c1)
        if full.all() or not full.any():
            full = np.zeros(len(rows), dtype=bool)
            full[pick] = mask
        mask = full
    return mask


def split_cluster(post: Posterior, store: PointStore, k: int, *, alpha: float, tries: int, draws: Draws,
                  sample: int, refine: bool) -> Split | None:
    """Split test of cluster ``k`` with ``tries`` bisections (the best ratio counts); the split
    made, or None when the cluster stays whole (``R_s >= 1``, or fewer than 4 points)."""
    table = post.table
    cv = table.cv
    n = float(cv["n"][k])
    cv["n_split_test"][k] = n
    if n < 4:
        return None
    rows = np.flatnonzero(store.labels == k)
    best: tuple[float, np.ndarray, list[tuple[float, Any, Any]]] | None = None
    for attempt in range(tries):
        mask = bisect(post, store, rows, k, attempt, draws, sample, refine)
        stats = []
        for r in (rows[~mask], rows[mask]):
            Xh = store.host(r)
            mean = Xh.mean(0)
            C = Xh - mean
            stats.append((float(len(r)), mean, C.T @ C))
        na, nb = stats[0][0], stats[1][0]
        lml_a, lml_b = post.lml_of_stats(np.array([na, nb]), np.stack([stats[0][1], stats[1][1]]),
                                         np.stack([stats[0][2], stats[1][2]]))
        log_rm = (math.log(alpha) + math.lgamma(na) + math.lgamma(nb) - math.lgamma(n)
                  + lml_a + lml_b - float(post.cluster_lml(k)))
        if best is None or log_rm > best[0]:
            best = (log_rm, mask, stats)
    assert best is not None  # tries >= 1
    log_rm, mask, stats = best
    if log_rm <= 0.0:  # R_s = 1 / R_m >= 1: keep the cluster whole
        return None
    j = table.new_slot()
    cv = table.cv  # the table may have been reallocated
    table.set_stats(k, *stats[0])
    table.set_stats(j, *stats[1])
    store.lab[rows[mask]] = j
    both = np.array([k, j])
    post.refactor(both)
    cv["n_split_test"][both] = cv["n"][both]
    cv["dirty"][both] = 1.0
    return Split(k, j, rows)


def merge_scores(post: Posterior, alpha: float, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
    """``log R_m`` of cluster pairs ``(ii, jj)`` (eq. 20), in chunks to bound memory."""
    cv = post.table.cv
    out = np.empty(len(ii))
    step = max(1, (1 << 22) // max(1, post.prior.d * post.prior.d))
    for s in range(0, len(ii), step):
        a, b = ii[s : s + step], jj[s : s + step]
        na, nb = cv["n"][a], cv["n"][b]
        n = na + nb
        delta = cv["mean"][b] - cv["mean"][a]
        mean = cv["mean"][a] + delta * (nb / n)[:, None]
        scat = (
            cv["scatter"][a] + cv["scatter"][b] + (na * nb / n)[:, None, None] * delta[:, :, None] * delta[:, None, :]
        )
        lml_ab = post.lml_of_stats(n, mean, scat)
        out[s : s + step] = (
            math.log(alpha) + gammaln(na) + gammaln(nb) - gammaln(n)
            + post.cluster_lml(a) + post.cluster_lml(b) - lml_ab
        )
    return out


def merge_test(post: Posterior, store: PointStore, alpha: float, *, dirty_only: bool, at_most_one: bool) -> np.ndarray:
    """Merge the best pair while its ``R_m < 1``; returns the merged clusters' indices.

    ``dirty_only`` scores only pairs with a cluster that changed since it was last compared
    (``dirty``) and, during the cascade, rescores only the merged cluster's row of the (K, K)
    score table; ``at_most_one`` stops after one merge (the paper's step).
    """
    table = post.table
    cv = table.cv
    K = table.K
    if K < 2:
        return np.zeros(0, dtype=np.int64)
    ii, jj = np.triu_indices(K, 1)
    if dirty_only:
        dirty = cv["dirty"][:K] > 0
        keep = dirty[ii] | dirty[jj]
        ii, jj = ii[keep], jj[keep]
    cv["dirty"][:K] = 0.0
    cv["n_merge_test"][:K] = cv["n"][:K]
    if len(ii) == 0:
        return np.zeros(0, dtype=np.int64)
    scores = np.full((K, K), np.inf)
    scores[ii, jj] = merge_scores(post, alpha, ii, jj)
    merged: list[int] = []
    while table.K > 1:
        best = int(np.argmin(scores))
        a, b = divmod(best, scores.shape[1])
        if not scores[a, b] < 0.0:
            break
        a, b = min(a, b), max(a, b)
        last = table.K - 1
        merge(post, store, a, b)  # b's slot now holds the old last cluster
        merged = [b if m == last else m for m in merged if m != b]
        merged.append(a)
        if at_most_one:
            break
        if b != last:  # mirror the slot move of ClusterTable.drop: the old last cluster now sits at b
            scores[b, :], scores[:, b] = scores[last, :], scores[:, last]
            scores[b, b] = np.inf
        scores = scores[:last, :last]
        K = table.K
        others = np.array([j for j in range(K) if j != a], dtype=np.int64)
        if len(others) == 0:
            break
        lo, hi = np.minimum(others, a), np.maximum(others, a)
        scores[a, :] = np.inf
        scores[:, a] = np.inf
        scores[lo, hi] = merge_scores(post, alpha, lo, hi)
        cv["dirty"][a] = 0.0
    return np.array(merged, dtype=np.int64)


def merge(post: Posterior, store: PointStore, a: int, b: int) -> None:
    """Merge cluster ``b`` into ``a`` (``a < b``); the last cluster moves into ``b``'s slot."""
    table = post.table
    cv = table.cv
    na, nb = float(cv["n"][a]), float(cv["n"][b])
    n = na + nb
    delta = cv["mean"][b] - cv["mean"][a]
    mean = cv["mean"][a] + delta * (nb / n)
    scat = cv["scatter"][a] + cv["scatter"][b] + (na * nb / n) * np.outer(delta, delta)
    table.set_stats(a, n, mean, scat)
    lab = store.labels
    lab[lab == b] = a
    cv["n"][b] = 0
    post.refactor(np.array([a]))
    cv["dirty"][a] = 1.0
    cv["n_split_test"][a] = n
    cv["n_merge_test"][a] = n
    table.drop(b, store)
