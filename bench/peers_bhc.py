"""Bayesian hierarchical clustering (Heller and Ghahramani, ICML 2005) as a benchmark peer.

Written here because no maintained library implements it: the PyPI packages named ``bhc`` /
``bhclustering`` date from 2018-2019, are unmaintained, and loop in Python over pairs. This one is
vectorised numpy, O(n^2) pair scores in memory (n x n float64: 26 MB for digits' 1797 points) and
one batched Cholesky per merge; about a second or two for 1000 points in 10 dimensions here.

Model: each cluster is Gaussian with a conjugate Normal-Wishart prior, the same family and settings
INBC uses by default: ``mu0`` = the data mean, ``kappa0 = 0.01``, ``nu0 = d + 2``,
``Psi0 = 0.25 * diag(Var(data))`` (prior expected cluster covariance a quarter of each feature's
variance), DP concentration ``alpha = 1``. Greedy agglomeration merges the pair with the largest
posterior merge probability ``r_k = pi_k p(D_k | H1) / p(D_k | T_k)``, with
``d_k = alpha Gamma(n_k) + d_i d_j`` and ``pi_k = alpha Gamma(n_k) / d_k`` (the paper's eq. 1-3,
in log space). The flat clustering is the paper's cut: descending from the root, a node with
``r_k > 0.5`` is one cluster.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import gammaln, multigammaln

from bench.peers import Peer

BHC_ALPHA = 1.0
BHC_KAPPA0 = 0.01
BHC_PRIOR_SCALE = 0.25
_PAIR_CHUNK = 20_000


class _NIW:
    """Log marginal likelihood of Gaussian data under a Normal-Wishart prior, from (n, mean, scatter)."""

    def __init__(self, X: np.ndarray, kappa0: float, prior_scale: float) -> None:
        n, d = X.shape
        self.d = d
        self.mu0 = X.mean(axis=0)
        self.kappa0 = kappa0
        self.nu0 = d + 2.0
        var = X.var(axis=0)
        var = np.where(var > 0, var, 1.0)
        self.psi0 = np.diag(prior_scale * var)
        self.logdet_psi0 = float(np.log(np.diag(self.psi0)).sum())
        self.const0 = -multigammaln(self.nu0 / 2, d) + self.nu0 / 2 * self.logdet_psi0 + d / 2 * math.log(kappa0)

    def log_marginal(self, n: np.ndarray, mean: np.ndarray, scatter: np.ndarray) -> np.ndarray:
        """``n (m,)``, ``mean (m, d)``, ``scatter (m, d, d)`` -> ``log p(D | H1) (m,)``."""
        d, k0 = self.d, self.kappa0
        kn = k0 + n
        nun = self.nu0 + n
        diff = mean - self.mu0
        psin = self.psi0 + scatter + (k0 * n / kn)[:, None, None] * diff[:, :, None] * diff[:, None, :]
        logdet = 2.0 * np.log(np.diagonal(np.linalg.cholesky(psin), axis1=1, axis2=2)).sum(axis=1)
        lmvg = _multigammaln_vec(nun / 2, d)
        return -n * d / 2 * math.log(math.pi) + lmvg + self.const0 - nun / 2 * logdet - d / 2 * np.log(kn)


def _multigammaln_vec(a: np.ndarray, d: int) -> np.ndarray:
    return d * (d - 1) / 4 * math.log(math.pi) + gammaln(a[:, None] - np.arange(d)[None, :] / 2).sum(axis=1)


def bhc(
    X: np.ndarray, alpha: float = BHC_ALPHA, kappa0: float = BHC_KAPPA0, prior_scale: float = BHC_PRIOR_SCALE
) -> np.ndarray:
    """Flat BHC clustering of ``X (n, d)``: cluster index ``(n,)`` of each row (0..K-1)."""
    X = np.asarray(X, dtype=np.float64)
    n, d = X.shape
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    niw = _NIW(X, kappa0, prior_scale)
    log_alpha = math.log(alpha)

    # per slot (a slot holds one current cluster; a merge reuses the lower slot)
    cnt = np.ones(n)
    mean = X.copy()
    scat = np.zeros((n, d, d))
    log_ph1 = niw.log_marginal(cnt, mean, scat)
    log_d = np.full(n, log_alpha)
    log_pt = log_ph1.copy()
    node = np.arange(n)  # tree node held by each slot; leaves are 0..n-1
    children: dict[int, tuple[int, int]] = {}
    node_log_r: dict[int, float] = {}

    def merged(i: np.ndarray, j: np.ndarray):
        ni, nj = cnt[i], cnt[j]
        nk = ni + nj
        diff = mean[i] - mean[j]
        mk = (ni[:, None] * mean[i] + nj[:, None] * mean[j]) / nk[:, None]
        sk = scat[i] + scat[j] + (ni * nj / nk)[:, None, None] * diff[:, :, None] * diff[:, None, :]
        ph1 = niw.log_marginal(nk, mk, sk)
        a = log_alpha + gammaln(nk)
        dk = np.logaddexp(a, log_d[i] + log_d[j])
        log_pi = a - dk
        log_1mpi = log_d[i] + log_d[j] - dk
        pt = np.logaddexp(log_pi + ph1, log_1mpi + log_pt[i] + log_pt[j])
        return nk, mk, sk, ph1, dk, pt, log_pi + ph1 - pt

    # pair scores (log r), -inf where not a live pair
    L = np.full((n, n), -np.inf)
    iu, ju = np.triu_indices(n, k=1)
    for s in range(0, iu.size, _PAIR_CHUNK):
        rows, cols = iu[s : s + _PAIR_CHUNK], ju[s : s + _PAIR_CHUNK]
        L[rows, cols] = merged(rows, cols)[-1]
    L = np.maximum(L, L.T)
    alive = np.ones(n, dtype=bool)
    row_arg = L.argmax(axis=1)
    row_max = L[np.arange(n), row_arg]

    next_node = n
    for _ in range(n - 1):
        i = int(np.argmax(np.where(alive, row_max, -np.inf)))
        j = int(row_arg[i])
        i, j = min(i, j), max(i, j)
        nk, mk, sk, ph1, dk, pt, lr = (v[0] for v in merged(np.array([i]), np.array([j])))
        children[next_node] = (int(node[i]), int(node[j]))
        node_log_r[next_node] = float(lr)
        cnt[i], mean[i], scat[i], log_ph1[i], log_d[i], log_pt[i] = nk, mk, sk, ph1, dk, pt
        node[i] = next_node
        next_node += 1
        alive[j] = False
        L[j, :] = L[:, j] = -np.inf
        row_max[j] = -np.inf
        others = np.flatnonzero(alive & (np.arange(n) != i))
        L[i, :] = -np.inf
        if others.size:
            L[i, others] = merged(np.full(others.size, i), others)[-1]
        L[:, i] = L[i, :]
        row_arg[i] = int(np.argmax(L[i]))
        row_max[i] = L[i, row_arg[i]]
        # rows whose best partner was i or j: rescan; others: the new column may beat their best
        stale = others[(row_arg[others] == i) | (row_arg[others] == j)]
        for r in stale:
            row_arg[r] = int(np.argmax(L[r]))
            row_max[r] = L[r, row_arg[r]]
        better = others[L[others, i] > row_max[others]]
        row_arg[better] = i
        row_max[better] = L[better, i]

    # the paper's cut: from the root down, a node with r > 0.5 is one cluster
    labels = np.empty(n, dtype=np.int64)
    stack, k = [next_node - 1], 0
    log_half = math.log(0.5)
    while stack:
        v = stack.pop()
        if v < n or node_log_r[v] > log_half:
            leaves, todo = [], [v]
            while todo:
                u = todo.pop()
                if u < n:
                    leaves.append(u)
                else:
                    todo.extend(children[u])
            labels[leaves] = k
            k += 1
        else:
            stack.extend(children[v])
    return labels


BHC_PEER = Peer(
    "BHC",
    lambda X, k, seed: bhc(X),
    f"Heller & Ghahramani BHC (numpy, bench/peers_bhc.py), Normal-Wishart prior mu0=mean, kappa0={BHC_KAPPA0}, "
    f"nu0=d+2, Psi0={BHC_PRIOR_SCALE}*diag(Var), alpha={BHC_ALPHA}, cut at r_k > 0.5",
    deterministic=True,
    params={"alpha": BHC_ALPHA, "kappa0": BHC_KAPPA0, "prior_scale": BHC_PRIOR_SCALE},
)
