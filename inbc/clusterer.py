"""INBC: incremental nonparametric Bayesian clustering (a Dirichlet-process mixture of Gaussians
with Normal-Wishart priors, fitted one point at a time with split and merge tests).

Per new point ``x`` (the paper's Algorithm 1, as interpreted here; docs/inbc.md has the reasons and
the measurements behind each choice):

1. **Prior update** (``prior="online"``): the NIW prior is re-derived from the points already held
   (before ``x``): ``mu0`` their mean; ``Psi0 = prior_scale * diag(W)`` with ``W`` the *pooled
   within-cluster* covariance of the current clusters (``prior_spread="pooled"``, default) or the
   data's total covariance (``"total"``); ``kappa0 = 0.01``, ``nu0 = d + 2``, so the prior's expected
   cluster covariance ``Psi0 / (nu0 - d - 1)`` is ``prior_scale * W`` (``prior_scale = 2``). Both
   are computed from the cluster statistics, so they cost nothing per point.
   *Interpretation*: Algorithm 1 says "update parameters for NIW prior" each step; with
   ``realloc="full"`` we do exactly that; with ``"local"`` the prior is refreshed when the held
   set has changed by ``prior_refresh`` (10 %) since the last refresh (every point while fewer
   than 50 are held), because a refresh re-factorises every cluster (O(K d^3)).
   ``prior="frozen"`` refreshes like ``"online"`` during the first ``warmup`` points, then never.
2. **Decision** (eq. 15): ``k* = argmax_k N_k p(x | X_k)``, ``F = N_k* p(x | X_k*) / (alpha p(x | prior))``
   with Student-t posterior predictives; ``F > 1`` adds ``x`` to ``k*``, otherwise ``x`` opens a
   cluster of its own.
3. **Split test after a join** (eq. 19): ``k*`` is bisected by 2-means (started from the sign of
   the projection on the cluster's principal axis, then Lloyd iterations), refined by a few
   hard-EM steps with the two halves' NIW predictives (``split_refine``; 2-means alone cuts
   correlated or unequal clusters badly), and split when
   ``R_s = Γ(n) p(X) / (alpha Γ(n1) Γ(n2) p(X1) p(X2)) < 1``. *Interpretation*: the garbled ratio
   of eq. 19 is read as the reciprocal of the merge ratio (the standard DP split/merge posterior
   odds with marginal likelihoods). After a split each half is tested for a merge with any other
   cluster (Algorithm 1's "test each half").
4. **Merge test after a new cluster** (eq. 20): over cluster pairs,
   ``R_m = alpha Γ(n1) Γ(n2) / Γ(n1 + n2) · p(X1) p(X2) / p(X1 ∪ X2)``; the pair with the smallest
   ``R_m`` is merged when ``R_m < 1``. For the new singleton itself ``R_m = 1 / F``, so it is never
   merged back at once; the test matters for the *other* pairs, whose clusters grew since they
   were last compared.
5. **Reallocation** of points to "the cluster with the nearest mean", then the statistics of the
   clusters involved are recomputed from their members. *Interpretation*: ``reassign="map"``
   (default) reads "nearest" as the most probable cluster (``N_k p(x | X_k)``, the same score as
   the decision step); ``reassign="mean"`` is the literal Euclidean nearest sample mean, which
   measured worse on correlated clusters (docs/inbc.md).

Component model (``covariance_type``): the paper's clusters are full-covariance Gaussians with a
Normal-Wishart prior (``"full"``). The default ``"auto"`` gives each cluster the Bayesian average
of that model and a diagonal one (independent dimensions, a Normal-Gamma prior per dimension with
``a0 = (nu0 - d + 1) / 2``, ``b0 = diag(Psi0) / 2``, the Normal-Wishart's marginal of each
variance), prior weight 1/2 each: ``p(X_k) = (p_full(X_k) + p_diag(X_k)) / 2`` in the split and
merge ratios, and the predictive of eq. 15 is the posterior-weighted mixture of the two Student-t
predictives. Why: with full covariances every extra cluster pays for d (d - 1) / 2 correlations it
may not need, and that price made the exact eq. 19/20 posterior prefer merging true components of
the benchmark sets (docs/inbc.md has the log posteriors); the average keeps that price only where
the data show correlation. Both conjugate models share the count, mean and scatter, so the
diagonal one costs O(d) per update; a cluster whose diagonal weight falls below e^-50 skips it
until its next exact refactorisation (``_DORMANT_LOGW``).

Cost variants (``realloc``):

- ``"full"`` (faithful): prior refreshed every point, split test after every join, merge test over
  all pairs after every new cluster (one merge per step), every point reallocated every step. The
  cost of a step grows with the number of points N.
- ``"local"`` (default): cost per point independent of N. Split tests follow a geometric
  schedule (a cluster is re-tested when it has grown by ``split_growth`` = 25 % since its last
  test) and bisect at most ``_SPLIT_SAMPLE`` sampled members, so their amortised cost per point is
  constant; merge tests only score pairs in which a cluster changed (was created, split, merged,
  reallocated, shrunk, or grew by ``split_growth``) since it was last compared, and merges cascade
  (rescoring only the merged cluster's row) until no pair has ``R_m < 1``; a merge test also follows
  each prior refresh; only the members of the clusters that a split or merge produced are
  reallocated. The paper's reallocation of *every* point is kept on a geometric schedule
  (``consolidate``): when the points added and removed since the last consolidation reach 25 % of
  the held set, every held point goes to its most probable cluster, every cluster gets a split test
  with ``consolidate_tries`` bisections (principal axis and a seeded k-means++ start), then the
  merge test runs; the schedule makes it O(1) amortised per point.

Numerics: each cluster caches ``Psi_n^-1``, ``log|Psi_n|``, its posterior mean, the constant of its
Student-t predictive and its log marginal likelihood. Adding or removing a point updates them in
O(d^2) (Sherman-Morrison, determinant lemma, and the chain rule ``log p(X ∪ x) = log p(X) + log p(x|X)``);
every ``refactor_every`` rank-one changes a cluster is re-factorised exactly from its statistics
(count, mean, centred scatter), which bounds floating-point drift.

Why numpy on the hot path: the per-point work is ~20 tiny array operations on (K, d) and (d, d)
arrays. torch's per-op dispatch (5-10 µs on small CPU tensors) would alone exceed the budget of
~100 µs per point, so the per-point code operates on numpy *views* of the CPU torch tensors that
hold the cluster table (same memory, no copies). The held points live in a torch tensor on
``device``; the bulk work (bisection, statistics recomputed from members, reallocation,
``predict``) runs in torch on that device.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.special import gammaln

_LOG_PI = math.log(math.pi)
_PRIOR_MODES = ("online", "frozen")
_REALLOC_MODES = ("local", "full")
_COV_MODES = ("diag", "full")
_COVARIANCE_TYPES = ("full", "diag", "auto")
_REASSIGN_MODES = ("mean", "map")
_SPREAD_MODES = ("pooled", "total")
# a cluster whose other component model has a posterior log weight below this is "dormant" for that
# model until its next exact refactorisation (at most refactor_every joins later): the model is
# dropped from its predictive and marginal likelihood (a relative change below e^-50), and the
# per-point updates skip it
_DORMANT_LOGW = -50.0
_SPLIT_SAMPLE = 1000
_CONSOLIDATE_SPLIT_SAMPLE = 300  # members a consolidation's bisections are fitted on
_SWEEP_BATCH = 8
_FIT_CONSOLIDATIONS = 3  # passes at the end of fit()
_CONSOLIDATE_MIN = 20  # held points before the first consolidation  # members a bisection is fitted on (the rest are assigned to the nearer half)
_TABLE_FIELDS = {  # name -> (trailing shape kind, dtype)
    "n": ("", torch.float64),
    "mean": ("d", torch.float64),
    "scatter": ("dd", torch.float64),
    "inv_psi": ("dd", torch.float64),
    "logdet_psi": ("", torch.float64),
    "mu_n": ("d", torch.float64),
    "pred_const": ("", torch.float64),
    "lml": ("", torch.float64),
    "n_split_test": ("", torch.float64),
    "n_merge_test": ("", torch.float64),
    "dirty": ("", torch.float64),
    "n_rank_one": ("", torch.int64),
    # derived from n, cached for the per-point path: log n, kappa_n / (kappa_n + 1), (nu_n + 1) / 2
    "log_n": ("", torch.float64),
    "kappa_ratio": ("", torch.float64),
    "half_nu1": ("", torch.float64),
    # the diagonal (Normal-Gamma) component model, kept only for covariance_type "diag" / "auto":
    # its log marginal likelihood, b_n, 1 / v_j with v_j = 2 b_n,j (kappa_n + 1) / kappa_n the
    # per-dimension scale of its Student-t predictive, a_n + 1/2, the predictive's constant, and
    # both models' posterior log weights
    "lml_diag": ("", torch.float64),
    "diag_bn": ("d", torch.float64),
    "diag_inv_v": ("d", torch.float64),
    "diag_a1": ("", torch.float64),
    "diag_const": ("", torch.float64),
    "logw_full": ("", torch.float64),
    "logw_diag": ("", torch.float64),
}
_DIAG_FIELDS = ("lml_diag", "diag_bn", "diag_inv_v", "diag_a1", "diag_const", "logw_full", "logw_diag")


def _lmvgamma(a: np.ndarray, d: int) -> np.ndarray:
    """``log Gamma_d(a)`` elementwise (numpy)."""
    j = np.arange(d) / 2.0
    return d * (d - 1) / 4.0 * _LOG_PI + gammaln(np.asarray(a, dtype=np.float64)[..., None] - j).sum(-1)


def _logdet_spd(A: np.ndarray) -> np.ndarray:
    """``log|A|`` of SPD matrices ``(..., d, d)`` via Cholesky (faster here than ``slogdet``)."""
    L = np.linalg.cholesky(A)
    return 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)


def _principal_axis(S: np.ndarray, iters: int = 30) -> np.ndarray:
    """Leading eigenvector of the symmetric PSD ``S (d, d)`` by power iteration.

    Why not ``eigh``: LAPACK's symmetric eigensolver took 0.2-1.6 ms for d = 32 on these shared
    cores (thread start-up), 30 matrix-vector products take ~30 µs, and the bisection only needs a
    direction to start 2-means from.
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



def _umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc/self/status``)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # elsewhere: set and restored at once
    os.umask(mask)
    return mask

class INBC:
    """Incremental nonparametric Bayesian clustering (scikit-learn / river style estimator).

    Args:
        alpha: Dirichlet-process concentration.
        kappa0: prior mean scaling (the paper's tau).
        nu0: prior degrees of freedom; ``None`` -> ``d + 2`` (the paper).
        prior: ``"online"`` (the paper: re-derived from the data as it arrives) or ``"frozen"``
            (re-derived during the first ``warmup`` points, then fixed).
        realloc: ``"local"`` (default; cost per point independent of N) or ``"full"`` (the paper).
        seed: seed of the random choices (bisection samples and fallbacks); results are deterministic.
        device: torch device of the held points and of the bulk computations.
        prior_scale: ``Psi0 = prior_scale * Cov(data)``.
        prior_cov: ``"diag"`` (per-dimension variances) or ``"full"`` covariance for ``Psi0``.
        warmup: points after which a ``"frozen"`` prior stops changing.
        split_growth: relative growth of a cluster that triggers its next split test (``"local"``).
        prior_refresh: relative change of the held set that triggers a prior refresh (``"local"``).
        refactor_every: rank-one updates of a cluster between exact re-factorisations.
        reassign: reallocation target, ``"map"`` (most probable cluster) or ``"mean"`` (nearest mean).
        split_refine: refine the 2-means bisection by hard-EM with the halves' predictives.
        prior_spread: ``"pooled"`` (within-cluster covariance) or ``"total"`` (data covariance) for ``Psi0``.
        split_tries: bisections tried per split test (the first from the principal axis, the
            others from seeded k-means++ starts); the best ratio is used.
        sweep: held points revisited (round robin) and moved to their most probable cluster per
            step in ``"local"`` mode; 0 disables.
        covariance_type: the component model. ``"full"`` (the paper): Normal-Wishart, full
            covariance. ``"diag"``: independent dimensions, a Normal-Gamma prior per dimension
            matched to the Normal-Wishart's marginals. ``"auto"``: each cluster's model is the
            Bayesian average of both (prior weight 1/2 each): marginal likelihoods and predictives
            are mixtures weighted by how well each structure explains the cluster's points, so
            clusters with independent dimensions do not pay for d (d - 1) / 2 unneeded
            correlations in the split and merge tests.

    Attributes (after fitting): ``point_ids_``, ``labels_``, ``n_clusters_``, ``cluster_sizes_``,
    ``cluster_means_``, ``last_ids_``.
    """

    def __init__(
        self,
        alpha: float = 1.0,
        kappa0: float = 0.01,
        nu0: float | None = None,
        prior: str = "online",
        realloc: str = "local",
        seed: int = 0,
        device: str | torch.device = "cpu",
        *,
        prior_scale: float = 2.0,
        prior_cov: str = "diag",
        warmup: int = 100,
        split_growth: float = 0.25,
        prior_refresh: float = 0.1,
        refactor_every: int = 32,
        reassign: str = "map",
        split_refine: bool = True,
        prior_spread: str = "pooled",
        split_tries: int = 1,
        sweep: int = 8,
        covariance_type: str = "auto",
        consolidate: float = 0.25,
        consolidate_tries: int = 2,
    ) -> None:
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0, got {alpha}")
        if not kappa0 > 0:
            raise ValueError(f"kappa0 must be > 0, got {kappa0}")
        if prior not in _PRIOR_MODES:
            raise ValueError(f"prior must be one of {_PRIOR_MODES}, got {prior!r}")
        if realloc not in _REALLOC_MODES:
            raise ValueError(f"realloc must be one of {_REALLOC_MODES}, got {realloc!r}")
        if prior_cov not in _COV_MODES:
            raise ValueError(f"prior_cov must be one of {_COV_MODES}, got {prior_cov!r}")
        if not prior_scale > 0:
            raise ValueError(f"prior_scale must be > 0, got {prior_scale}")
        if warmup < 2:
            raise ValueError(f"warmup must be >= 2, got {warmup}")
        if split_growth < 0 or prior_refresh < 0:
            raise ValueError("split_growth and prior_refresh must be >= 0")
        if refactor_every < 1:
            raise ValueError(f"refactor_every must be >= 1, got {refactor_every}")
        self.alpha = float(alpha)
        self.kappa0 = float(kappa0)
        self.nu0 = None if nu0 is None else float(nu0)
        self.prior = prior
        self.realloc = realloc
        self.seed = int(seed)
        self.device = torch.device(device)
        self.prior_scale = float(prior_scale)
        self.prior_cov = prior_cov
        self.warmup = int(warmup)
        self.split_growth = float(split_growth)
        self.prior_refresh = float(prior_refresh)
        self.refactor_every = int(refactor_every)
        if reassign not in _REASSIGN_MODES:
            raise ValueError(f"reassign must be one of {_REASSIGN_MODES}, got {reassign!r}")
        self.reassign = reassign
        self.split_refine = bool(split_refine)
        if prior_spread not in _SPREAD_MODES:
            raise ValueError(f"prior_spread must be one of {_SPREAD_MODES}, got {prior_spread!r}")
        self.prior_spread = prior_spread
        if split_tries < 1:
            raise ValueError(f"split_tries must be >= 1, got {split_tries}")
        self.split_tries = int(split_tries)
        if sweep < 0:
            raise ValueError(f"sweep must be >= 0, got {sweep}")
        self.sweep = int(sweep)
        if covariance_type not in _COVARIANCE_TYPES:
            raise ValueError(f"covariance_type must be one of {_COVARIANCE_TYPES}, got {covariance_type!r}")
        self.covariance_type = covariance_type
        # log prior weights of the (full, diagonal) component models
        self._log_prior_w = {"full": (0.0, -math.inf), "diag": (-math.inf, 0.0),
                             "auto": (-math.log(2.0), -math.log(2.0))}[covariance_type]
        self._has_diag = covariance_type != "full"
        if consolidate < 0:
            raise ValueError(f"consolidate must be >= 0, got {consolidate}")
        if consolidate_tries < 1:
            raise ValueError(f"consolidate_tries must be >= 1, got {consolidate_tries}")
        self.consolidate = float(consolidate)
        self.consolidate_tries = int(consolidate_tries)
        self._reset()

    # ------------------------------------------------------------------ state

    def _reset(self) -> None:
        self._d = 0
        self._K = 0
        self._nrows = 0
        self._next_id = 0
        self._seen = 0
        self._changes = 0
        self._since_consolidation = 0
        self._split_sample = _SPLIT_SAMPLE
        self._sweep_due = 0
        self._n_held = 0
        self._frozen = False
        self._rand_calls = 0
        self._cursor = 0
        self._ct: dict[str, torch.Tensor] = {}
        self._cv: dict[str, np.ndarray] = {}
        self._X = torch.zeros(0, 0, dtype=torch.float64, device=self.device)
        self._pid_t = torch.zeros(0, dtype=torch.int64)
        self._lab_t = torch.zeros(0, dtype=torch.int64)
        self._bind_points()
        self.last_ids_ = np.zeros(0, dtype=np.int64)

    def _init_dim(self, d: int) -> None:
        self._d = d
        self._nu0 = float(d + 2) if self.nu0 is None else self.nu0
        if self._nu0 <= d - 1:
            raise ValueError(f"nu0 must be > d - 1 = {d - 1}, got {self._nu0}")
        self._alloc_table(8)
        self._X = torch.zeros(0, d, dtype=torch.float64, device=self.device)
        self._set_prior(np.zeros(d), np.eye(d))

    def _alloc_table(self, cap: int) -> None:
        d = self._d
        old = self._ct
        new: dict[str, torch.Tensor] = {}
        for name, (kind, dtype) in _TABLE_FIELDS.items():
            shape = (cap,) + {"": (), "d": (d,), "dd": (d, d)}[kind]
            t = torch.zeros(shape, dtype=dtype)
            if name in old:
                t[: self._K] = old[name][: self._K]
            new[name] = t
        self._ct = new
        self._cv = {k: v.numpy() for k, v in new.items()}

    def _bind_points(self) -> None:
        self._Xnp = self._X.numpy() if self._X.device.type == "cpu" else None
        self._pid = self._pid_t.numpy()
        self._lab = self._lab_t.numpy()

    def _ensure_rows(self, extra: int) -> None:
        need = self._nrows + extra
        cap = self._X.shape[0]
        if need <= cap:
            return
        cap = max(need, 2 * cap, 64)
        X = torch.zeros(cap, self._d, dtype=torch.float64, device=self.device)
        X[: self._nrows] = self._X[: self._nrows]
        pid = torch.zeros(cap, dtype=torch.int64)
        pid[: self._nrows] = self._pid_t[: self._nrows]
        lab = torch.full((cap,), -1, dtype=torch.int64)
        lab[: self._nrows] = self._lab_t[: self._nrows]
        self._X, self._pid_t, self._lab_t = X, pid, lab
        self._bind_points()

    def _points(self, rows: np.ndarray) -> torch.Tensor:
        """Rows of the held points as a float64 tensor on ``device``."""
        if self._Xnp is not None:
            return torch.from_numpy(self._Xnp[rows])
        return self._X[torch.from_numpy(rows).to(self.device)]

    # ------------------------------------------------------------------ prior

    def _set_prior(self, mu0: np.ndarray, psi0: np.ndarray) -> None:
        d = self._d
        self._mu0 = np.array(mu0, dtype=np.float64)
        self._psi0 = np.array(psi0, dtype=np.float64)
        L = np.linalg.cholesky(self._psi0)
        self._ld0 = 2.0 * float(np.log(np.diag(L)).sum())
        inv = np.linalg.inv(self._psi0)
        self._inv0 = 0.5 * (inv + inv.T)
        k0, nu0 = self.kappa0, self._nu0
        self._const0 = (
            math.lgamma((nu0 + 1) / 2) - math.lgamma((nu0 - d + 1) / 2)
            - 0.5 * d * math.log(math.pi * (k0 + 1) / k0) - 0.5 * self._ld0
        )
        self._lmvg_nu0 = float(_lmvgamma(np.array(nu0 / 2), d))
        # the diagonal model's Normal-Gamma prior per dimension, matched to the NIW prior's marginal
        # of each variance: Sigma_jj ~ InvGamma((nu0 - d + 1) / 2, Psi0_jj / 2)
        self._a0 = 0.5 * (nu0 - d + 1)
        self._b0 = 0.5 * np.diag(self._psi0).copy()
        self._log_b0_sum = float(np.log(self._b0).sum())
        self._diag_v0 = 2.0 * self._b0 * (k0 + 1) / k0
        self._diag_const0 = d * (math.lgamma(self._a0 + 0.5) - math.lgamma(self._a0)) - 0.5 * float(
            np.log(math.pi * self._diag_v0).sum())

    def _prior_from_data(self) -> None:
        from inbc.normal_wishart import data_scale_matrix

        n, mean, scatter, pooled = self._held_stats()
        if self.prior_spread == "pooled" and n - self._K >= 2:
            # empirical Bayes: the spread *within* the current clusters, not the data's total spread
            n, scatter = n - self._K + 1, pooled
        psi0 = data_scale_matrix(n, torch.from_numpy(scatter), self.prior_scale, self.prior_cov)
        self._set_prior(mean if n >= 1 else np.zeros(self._d), psi0.numpy())

    def _held_stats(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Count, mean, centred scatter and within-cluster scatter of the held points, from the
        cluster statistics (every held point is in exactly one cluster), so nothing per point."""
        K, cv, d = self._K, self._cv, self._d
        if K == 0:
            return 0.0, np.zeros(d), np.zeros((d, d)), np.zeros((d, d))
        n = cv["n"][:K]
        N = float(n.sum())
        mean = (n[:, None] * cv["mean"][:K]).sum(0) / N
        dm = cv["mean"][:K] - mean
        pooled = cv["scatter"][:K].sum(0)
        return N, mean, pooled + (dm * n[:, None]).T @ dm, pooled

    def _tracking_data(self) -> bool:
        return self.prior == "online" or not self._frozen

    def _refresh_prior(self) -> None:
        """Re-derive the prior from the held data and re-factorise every cluster."""
        self._prior_from_data()
        self._changes = 0
        K = self._K
        if K:
            self._refactor(np.arange(K))
            self._cv["dirty"][:K] = 1.0
            if self.realloc == "local" and K > 1:
                self._merge_and_reallocate()

    def _maybe_refresh(self) -> None:
        if self.prior == "frozen":
            if self._frozen:
                return
            if self._seen >= self.warmup:
                self._frozen = True
                self._refresh_prior()
                return
        rate = 0.0 if self.realloc == "full" or self._n_held < 50 else self.prior_refresh
        if self._changes >= max(1.0, rate * self._n_held):
            self._refresh_prior()

    # ------------------------------------------------------------ cluster table

    def _refactor(self, idx: np.ndarray) -> None:
        """Exact posterior factors, predictive constants and marginal likelihoods of clusters ``idx``."""
        if len(idx) == 0:
            return
        cv, d, k0 = self._cv, self._d, self.kappa0
        n = cv["n"][idx]
        m = cv["mean"][idx]
        kap = k0 + n
        nu = self._nu0 + n
        dm = m - self._mu0
        psi = self._psi0 + cv["scatter"][idx] + (k0 * n / kap)[:, None, None] * dm[:, :, None] * dm[:, None, :]
        ld = _logdet_spd(psi)
        # one matrix at a time: numpy's batched inverse ran ~3x slower per matrix than single calls here
        inv = np.stack([np.linalg.inv(p) for p in psi])
        cv["inv_psi"][idx] = 0.5 * (inv + np.swapaxes(inv, 1, 2))
        cv["logdet_psi"][idx] = ld
        cv["mu_n"][idx] = (k0 * self._mu0 + n[:, None] * m) / kap[:, None]
        cv["pred_const"][idx] = (
            gammaln((nu + 1) / 2) - gammaln((nu - d + 1) / 2) - 0.5 * d * np.log(math.pi * (kap + 1) / kap) - 0.5 * ld
        )
        cv["lml"][idx] = self._lml(n, ld)
        cv["n_rank_one"][idx] = 0
        cv["log_n"][idx] = np.log(n)
        cv["kappa_ratio"][idx] = kap / (kap + 1)
        cv["half_nu1"][idx] = 0.5 * (nu + 1)
        self._diag_update(idx)

    # ------------------------------------------------- diagonal / mixed components

    def _diag_lml(self, n: np.ndarray, mean: np.ndarray, scatter_diag: np.ndarray):
        """Normal-Gamma log marginal likelihood ``(m,)`` of clusters from their count ``(m,)``, mean
        ``(m, d)`` and the diagonal of their scatter ``(m, d)``; also ``a_n``, ``b_n`` and ``kappa_n``."""
        k0, d = self.kappa0, self._d
        kap = k0 + n
        an = self._a0 + 0.5 * n
        bn = self._b0 + 0.5 * scatter_diag + (0.5 * k0 * n / kap)[:, None] * (mean - self._mu0) ** 2
        lml = (d * (gammaln(an) - math.lgamma(self._a0)) + self._a0 * self._log_b0_sum - an * np.log(bn).sum(1)
               + 0.5 * d * (math.log(k0) - np.log(kap)) - 0.5 * n * d * math.log(2.0 * math.pi))
        return lml, an, bn, kap

    def _diag_update(self, idx: np.ndarray) -> None:
        """Diagonal model terms and the posterior weights of both component models for clusters
        ``idx``, in O(d) each from (count, mean, scatter diagonal); no-op for ``"full"``."""
        if not self._has_diag:
            return
        if isinstance(idx, int):
            self._diag_update_one(idx)
            return
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if len(idx) == 0:
            return
        cv = self._cv
        lml, an, bn, kap = self._diag_lml(cv["n"][idx], cv["mean"][idx],
                                          np.diagonal(cv["scatter"][idx], axis1=1, axis2=2))
        v = 2.0 * bn * ((kap + 1) / kap)[:, None]
        cv["diag_bn"][idx] = bn
        cv["diag_inv_v"][idx] = 1.0 / v
        cv["diag_a1"][idx] = an + 0.5
        cv["diag_const"][idx] = self._d * (gammaln(an + 0.5) - gammaln(an)) - 0.5 * np.log(math.pi * v).sum(1)
        cv["lml_diag"][idx] = lml
        pf, pdg = self._log_prior_w
        lf, ld = cv["lml"][idx] + pf, lml + pdg
        tot = np.logaddexp(lf, ld)
        cv["logw_full"][idx] = lf - tot
        cv["logw_diag"][idx] = ld - tot

    def _diag_update_one(self, k: int) -> None:
        """:meth:`_diag_update` of one cluster with scalar maths (the per-point path: numpy's
        per-call overhead on 1-element arrays cost ~50 µs per point)."""
        cv, k0 = self._cv, self.kappa0
        n = float(cv["n"][k])
        kap = k0 + n
        dm = cv["mean"][k] - self._mu0
        bn = cv["diag_bn"][k]
        np.add(self._b0, 0.5 * np.diagonal(cv["scatter"][k]), out=bn)
        bn += (0.5 * k0 * n / kap) * (dm * dm)
        self._diag_finish_one(k)

    def _diag_finish_one(self, k: int) -> None:
        """The diagonal model's terms of cluster ``k`` from its ``diag_bn`` and count."""
        cv, k0, d = self._cv, self.kappa0, self._d
        n = float(cv["n"][k])
        kap = k0 + n
        an = self._a0 + 0.5 * n
        bn = cv["diag_bn"][k]
        sum_log_bn = float(np.log(bn).sum())
        lg_an = math.lgamma(an)
        lml = (d * (lg_an - math.lgamma(self._a0)) + self._a0 * self._log_b0_sum - an * sum_log_bn
               + 0.5 * d * (math.log(k0) - math.log(kap)) - 0.5 * n * d * math.log(2.0 * math.pi))
        r = 2.0 * (kap + 1) / kap
        np.divide(1.0 / r, bn, out=cv["diag_inv_v"][k])
        cv["diag_a1"][k] = an + 0.5
        # log(pi v_j) = log(pi r) + log b_n,j
        cv["diag_const"][k] = d * (math.lgamma(an + 0.5) - lg_an) - 0.5 * (d * math.log(math.pi * r) + sum_log_bn)
        cv["lml_diag"][k] = lml
        pf, pdg = self._log_prior_w
        lf, ld = float(cv["lml"][k]) + pf, lml + pdg
        tot = max(lf, ld) + math.log1p(math.exp(-abs(lf - ld))) if lf > -math.inf and ld > -math.inf else max(lf, ld)
        cv["logw_full"][k] = lf - tot
        cv["logw_diag"][k] = ld - tot

    def _cluster_lml(self, idx: np.ndarray | int) -> np.ndarray:
        """The component model's log marginal likelihood of clusters ``idx``: the full NIW one, the
        diagonal one, or (``"auto"``) their average with prior weights 1/2."""
        cv = self._cv
        if not self._has_diag:
            return cv["lml"][idx]
        pf, pdg = self._log_prior_w
        return np.logaddexp(cv["lml"][idx] + pf, cv["lml_diag"][idx] + pdg)

    def _mix_logpred(self, logpred_full: np.ndarray, diff: np.ndarray, K: int) -> np.ndarray:
        """Component-model predictive from the full model's ``(K, ...)`` and ``diff = x - mu_n``
        ``(K, ..., d)``: ``log sum_m w_m p_m(x | X_k)``; the full predictive for ``"full"``."""
        if not self._has_diag:
            return logpred_full
        cv = self._cv
        if cv["logw_diag"][:K].max() < _DORMANT_LOGW:  # every cluster is dormant for the diagonal model
            lw = cv["logw_full"][:K]
            return logpred_full + (lw if diff.ndim == 2 else lw[:, None])
        t = diff * diff
        if diff.ndim == 2:  # one point against K clusters
            t *= cv["diag_inv_v"][:K]
            np.log1p(t, out=t)
            lpd = cv["diag_const"][:K] - cv["diag_a1"][:K] * t.sum(1)
            return np.logaddexp(cv["logw_full"][:K] + logpred_full, cv["logw_diag"][:K] + lpd)
        t *= cv["diag_inv_v"][:K, None, :]  # (K, r, d): r points against K clusters
        np.log1p(t, out=t)
        lpd = cv["diag_const"][:K, None] - cv["diag_a1"][:K, None] * t.sum(2)
        return np.logaddexp(cv["logw_full"][:K, None] + logpred_full, cv["logw_diag"][:K, None] + lpd)

    def _prior_logpred(self, x: np.ndarray, logpred0_full: float) -> float:
        """The component model's prior predictive ``log p(x | prior)``."""
        if not self._has_diag:
            return logpred0_full
        d0 = x - self._mu0
        diag = self._diag_const0 - (self._a0 + 0.5) * float(np.log1p(d0 * d0 / self._diag_v0).sum())
        pf, pdg = self._log_prior_w
        return float(np.logaddexp(pf + logpred0_full, pdg + diag))

    def _lml(self, n: np.ndarray, logdet: np.ndarray) -> np.ndarray:
        d, nu0, k0 = self._d, self._nu0, self.kappa0
        return (
            -0.5 * n * d * _LOG_PI + _lmvgamma((nu0 + n) / 2, d) - self._lmvg_nu0
            + 0.5 * nu0 * self._ld0 - 0.5 * (nu0 + n) * logdet + 0.5 * d * (math.log(k0) - np.log(k0 + n))
        )

    def _new_cluster_slot(self) -> int:
        if self._K == self._ct["n"].shape[0]:
            self._alloc_table(2 * self._K)
        k = self._K
        self._K += 1
        for v in self._cv.values():
            v[k] = 0
        return k

    def _drop_cluster(self, j: int) -> None:
        """Remove cluster ``j`` (must hold no points) by moving the last cluster into its slot."""
        last = self._K - 1
        if j != last:
            for v in self._cv.values():
                v[j] = v[last]
            lab = self._lab[: self._nrows]
            lab[lab == last] = j
        self._K -= 1

    def _set_stats(self, k: int, n: float, mean: np.ndarray, scatter: np.ndarray) -> None:
        cv = self._cv
        cv["n"][k] = n
        cv["mean"][k] = mean
        cv["scatter"][k] = 0.5 * (scatter + scatter.T)

    def _recompute_from_members(self, clusters: np.ndarray) -> None:
        """Exact statistics of ``clusters`` from their members, then exact factors."""
        clusters = np.unique(np.asarray(clusters, dtype=np.int64))
        if len(clusters) == 0:
            return
        lab = self._lab[: self._nrows]
        for k in clusters:
            rows = np.flatnonzero(lab == k)
            if len(rows) == 0:
                self._cv["n"][k] = 0
                continue
            Xk = self._points(rows)
            mean = Xk.mean(0)
            C = Xk - mean
            self._set_stats(int(k), float(len(rows)), mean.cpu().numpy(), (C.T @ C).cpu().numpy())
        live = clusters[self._cv["n"][clusters] > 0]
        self._refactor(live)
        self._cv["dirty"][live] = 1.0
        for k in sorted(clusters[self._cv["n"][clusters] == 0].tolist(), reverse=True):
            self._drop_cluster(k)

    # ----------------------------------------------------------- per point

    def _add_point(self, row: int, x: np.ndarray) -> None:
        self._seen += 1
        if self._tracking_data():
            self._maybe_refresh()  # the prior from the points held before x
            self._changes += 1
        self._n_held += 1
        cv, K, k0 = self._cv, self._K, self.kappa0
        d0 = x - self._mu0
        p0d0 = self._inv0 @ d0
        q0 = float(d0 @ p0d0)
        nu0 = self._nu0
        logpred0 = self._const0 - 0.5 * (nu0 + 1) * math.log1p(k0 / (k0 + 1) * q0)
        if K:
            diff = x - cv["mu_n"][:K]
            pd = np.matmul(cv["inv_psi"][:K], diff[:, :, None])[:, :, 0]
            q = np.einsum("kd,kd->k", pd, diff)
            logpred = cv["pred_const"][:K] - cv["half_nu1"][:K] * np.log1p(cv["kappa_ratio"][:K] * q)
            score = cv["log_n"][:K] + self._mix_logpred(logpred, diff, K)
            k = int(np.argmax(score))
            if score[k] - math.log(self.alpha) - self._prior_logpred(x, logpred0) > 0.0:
                self._join(k, x, pd[k], float(q[k]), float(logpred[k]))
                self._lab[row] = k
                self._after_join(k)
                self._sweep()
                return
        k = self._new_cluster_slot()
        cv = self._cv  # the table may have been reallocated
        c = k0 / (k0 + 1)
        cv["inv_psi"][k] = self._inv0 - (c / (1 + c * q0)) * np.outer(p0d0, p0d0)
        cv["logdet_psi"][k] = self._ld0 + math.log1p(c * q0)
        cv["mu_n"][k] = (k0 * self._mu0 + x) / (k0 + 1)
        cv["n"][k] = 1.0
        cv["mean"][k] = x
        cv["lml"][k] = logpred0
        cv["n_split_test"][k] = 1.0
        cv["dirty"][k] = 1.0
        self._set_pred_const(k)
        self._diag_update(int(k))
        self._lab[row] = k
        self._merge_and_reallocate()
        if self.realloc == "full":
            self._reallocate(None)
        self._sweep()

    def _sweep(self) -> None:
        """Revisit the next ``sweep`` held points (round robin) and move each to its most probable
        cluster with O(d^2) downdate/update ("local" only): a constant-cost stand-in for the
        paper's reallocation of every point at every step."""
        K, nrows = self._K, self._nrows
        if self.sweep <= 0 or K < 2 or self.realloc == "full" or nrows == 0:
            return
        # run every _SWEEP_BATCH steps over that many steps' share: the same points per step, a
        # fraction of the per-call overhead (~40 µs)
        self._sweep_due += 1
        if self._sweep_due < _SWEEP_BATCH:
            return
        self._sweep_due = 0
        start = self._cursor % nrows
        rows = np.arange(start, min(start + _SWEEP_BATCH * self.sweep, nrows))
        self._cursor = int(rows[-1]) + 1
        lab = self._lab
        rows = rows[lab[rows] >= 0]
        if len(rows) == 0:
            return
        X = self._Xnp[rows] if self._Xnp is not None else self._points(rows).cpu().numpy()
        cv = self._cv
        diff = X[None, :, :] - cv["mu_n"][:K, None, :]  # (K, r, d)
        q = (np.matmul(diff, cv["inv_psi"][:K]) * diff).sum(2)  # inv_psi is symmetric
        logpred = cv["pred_const"][:K, None] - cv["half_nu1"][:K, None] * np.log1p(cv["kappa_ratio"][:K, None] * q)
        score = cv["log_n"][:K, None] + self._mix_logpred(logpred, diff, K)
        new = score.argmax(0)
        for i in np.flatnonzero(new != lab[rows]):
            self._move(int(rows[i]), X[i], int(lab[rows[i]]), int(new[i]))

    def _move(self, row: int, x: np.ndarray, a: int, b: int) -> None:
        """Move the held point ``x`` (at ``row``) from cluster ``a`` to cluster ``b`` in O(d^2)."""
        cv = self._cv
        if a >= self._K or b >= self._K or a == b:
            return
        singleton = cv["n"][a] <= 1
        if not singleton:
            self._downdate_one(a, x)
        diff = x - cv["mu_n"][b]
        pd = cv["inv_psi"][b] @ diff
        q = float(diff @ pd)
        logpred = float(cv["pred_const"][b]) - float(cv["half_nu1"][b]) * math.log1p(float(cv["kappa_ratio"][b]) * q)
        self._join(b, x, pd, q, logpred)
        self._lab[row] = b
        cv["dirty"][[a, b]] = 1.0
        if singleton:
            cv["n"][a] = 0
            self._drop_cluster(a)

    def _set_pred_const(self, k: int) -> None:
        cv, d = self._cv, self._d
        n = float(cv["n"][k])
        kap, nu = self.kappa0 + n, self._nu0 + n
        cv["log_n"][k] = math.log(n)
        cv["kappa_ratio"][k] = kap / (kap + 1)
        cv["half_nu1"][k] = 0.5 * (nu + 1)
        cv["pred_const"][k] = (
            math.lgamma((nu + 1) / 2) - math.lgamma((nu - d + 1) / 2)
            - 0.5 * d * math.log(math.pi * (kap + 1) / kap) - 0.5 * float(cv["logdet_psi"][k])
        )

    def _join(self, k: int, x: np.ndarray, pd: np.ndarray, q: float, logpred: float) -> None:
        """Add ``x`` to cluster ``k`` in O(d^2); ``pd = Psi^-1 (x - mu_n)``, ``q = (x - mu_n)^T pd``."""
        cv = self._cv
        n = float(cv["n"][k])
        kap = self.kappa0 + n
        c = kap / (kap + 1)
        inv = cv["inv_psi"][k]
        inv -= np.multiply.outer((c / (1 + c * q)) * pd, pd)
        cv["logdet_psi"][k] += math.log1p(c * q)
        mu = cv["mu_n"][k]
        w = x - mu
        mu += w / (kap + 1)
        mean = cv["mean"][k]
        u = x - mean
        mean += u / (n + 1)
        cv["scatter"][k] += np.multiply.outer((n / (n + 1)) * u, u)
        cv["n"][k] = n + 1
        cv["lml"][k] += logpred
        cv["n_rank_one"][k] += 1
        if cv["n_rank_one"][k] >= self.refactor_every:
            self._refactor(np.array([k]))
        else:
            self._set_pred_const(k)
            if self._has_diag:
                if cv["logw_diag"][k] > _DORMANT_LOGW:
                    # Normal-Gamma sequential update b_n += kappa_n / (kappa_n + 1) (x - mu_n)^2 / 2,
                    # with mu_n before the join (w)
                    cv["diag_bn"][k] += (0.5 * c) * (w * w)
                    self._diag_finish_one(k)
                elif cv["lml_diag"][k] > -math.inf:  # dormant until the next refactorisation
                    cv["lml_diag"][k] = -math.inf
                    cv["logw_diag"][k] = -math.inf
                    cv["logw_full"][k] = 0.0
        if n + 1 >= (1 + self.split_growth) * cv["n_merge_test"][k]:
            cv["dirty"][k] = 1.0

    def _after_join(self, k: int) -> None:
        cv = self._cv
        n = float(cv["n"][k])
        if self.realloc == "full" or n >= max((1 + self.split_growth) * cv["n_split_test"][k], cv["n_split_test"][k] + 1):
            self._split_test(k)
        if self.realloc == "full":
            self._reallocate(None)

    # ------------------------------------------------------------- split

    def _bisect(self, rows: np.ndarray, k: int, attempt: int = 0) -> np.ndarray:
        """2-means bisection of cluster ``k``'s members: boolean mask of the second half.

        Attempt 0 starts from the sign of the projection on the principal axis; further attempts
        start from two members drawn with the seed (the second with k-means++ weights). A cluster
        larger than ``_SPLIT_SAMPLE`` is bisected on a seeded random sample of that size and every
        member then goes to the nearer half (by the refined halves' predictives, or by 2-means
        centres), which keeps the cost of a test O(n d^2) with a small constant.

        In numpy on the host whatever ``device`` is: a bisection is ~100 small array operations on
        at most ``_SPLIT_SAMPLE`` points, where torch's per-op dispatch cost more than the maths.
        """
        X_all = self._Xnp[rows] if self._Xnp is not None else self._points(rows).cpu().numpy()
        Xk = X_all
        if len(rows) > self._split_sample:
            rng = np.random.default_rng((self.seed, self._rand_calls))
            self._rand_calls += 1
            pick = np.sort(rng.choice(len(rows), self._split_sample, replace=False))
            Xk = X_all[pick]
        cv = self._cv
        if attempt == 0:
            mask = (Xk - cv["mean"][k]) @ _principal_axis(cv["scatter"][k]) > 0
        else:
            rng = np.random.default_rng((self.seed, self._rand_calls))
            self._rand_calls += 1
            i = int(rng.integers(len(Xk)))
            d2 = ((Xk - Xk[i]) ** 2).sum(1)
            j = int(rng.choice(len(Xk), p=d2 / d2.sum())) if d2.sum() > 0 else (i + 1) % len(Xk)
            mask = ((Xk - Xk[j]) ** 2).sum(1) < d2
        if mask.all() or not mask.any():
            rng = np.random.default_rng((self.seed, self._rand_calls))
            self._rand_calls += 1
            mask = rng.random(len(Xk)) < 0.5
            if mask.all() or not mask.any():
                mask[0] = ~mask[0]
        for _ in range(20):
            c1 = Xk[~mask].mean(0)
            c2 = Xk[mask].mean(0)
            new = Xk @ (c2 - c1) > 0.5 * float(c2 @ c2 - c1 @ c1)
            if new.all() or not new.any() or (new == mask).all():
                break
            mask = new
        if self.split_refine:
            for _ in range(10):
                new = self._half_scores(Xk, mask, Xk)
                if new is None or new.all() or not new.any() or (new == mask).all():
                    break
                mask = new
        if Xk is not X_all:
            full = self._half_scores(Xk, mask, X_all) if self.split_refine else None
            if full is None:
                c1, c2 = Xk[~mask].mean(0), Xk[mask].mean(0)
                full = X_all @ (c2 - c1) > 0.5 * float(c2 @ c2 - c1 @ c1)
            if full.all() or not full.any():
                full = np.zeros(len(rows), dtype=bool)
                full[pick] = mask
            mask = full
        return mask

    def _half_scores(self, Xfit: np.ndarray, mask: np.ndarray, Xeval: np.ndarray) -> np.ndarray | None:
        """Hard-EM step of a bisection: which points of ``Xeval`` have the larger ``n_h p(x | X_h)``
        for the second half of ``Xfit`` (``mask``) than for the first. None if a half is too small.
        (Full-covariance predictives whatever ``covariance_type``: this only proposes the halves.)"""
        d, k0, nu0 = self._d, self.kappa0, self._nu0
        mu0, psi0 = self._mu0, self._psi0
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
            const = (math.lgamma((nu + 1) / 2) - math.lgamma((nu - d + 1) / 2)
                     - 0.5 * d * math.log(math.pi * (kap + 1) / kap) - 0.5 * ld)
            scores.append(math.log(n) + const - 0.5 * (nu + 1) * np.log1p(kap / (kap + 1) * q))
        return scores[1] > scores[0]

    def _split_test(self, k: int) -> bool:
        cv = self._cv
        n = float(cv["n"][k])
        cv["n_split_test"][k] = n
        if n < 4:
            return False
        rows = np.flatnonzero(self._lab[: self._nrows] == k)
        best = None
        for attempt in range(self.split_tries):
            mask = self._bisect(rows, k, attempt)
            stats = []
            for r in (rows[~mask], rows[mask]):
                Xh = self._Xnp[r] if self._Xnp is not None else self._points(r).cpu().numpy()
                mean = Xh.mean(0)
                C = Xh - mean
                stats.append((float(len(r)), mean, C.T @ C))
            na, nb = stats[0][0], stats[1][0]
            lml_a, lml_b = self._lml_of_stats(np.array([na, nb]), np.stack([stats[0][1], stats[1][1]]),
                                              np.stack([stats[0][2], stats[1][2]]))
            log_rm = (math.log(self.alpha) + math.lgamma(na) + math.lgamma(nb) - math.lgamma(n)
                      + lml_a + lml_b - float(self._cluster_lml(k)))
            if best is None or log_rm > best[0]:
                best = (log_rm, mask, stats)
        log_rm, mask, stats = best
        rows_b = rows[mask]
        if log_rm <= 0.0:  # R_s = 1 / R_m >= 1: keep the cluster whole
            return False
        j = self._new_cluster_slot()
        cv = self._cv  # the table may have been reallocated
        self._set_stats(k, *stats[0])
        self._set_stats(j, *stats[1])
        self._lab[rows_b] = j
        both = np.array([k, j])
        self._refactor(both)
        cv["n_split_test"][both] = cv["n"][both]
        cv["dirty"][both] = 1.0
        merged = self._merge_test()
        if self.realloc == "local":
            self._reallocate(np.union1d(rows, self._member_rows(merged)))
        return True

    def _lml_of_stats(self, n: np.ndarray, mean: np.ndarray, scatter: np.ndarray) -> np.ndarray:
        k0 = self.kappa0
        kap = k0 + n
        dm = mean - self._mu0
        psi = self._psi0 + scatter + (k0 * n / kap)[:, None, None] * dm[:, :, None] * dm[:, None, :]
        lml = self._lml(n, _logdet_spd(psi))
        if not self._has_diag:
            return lml
        pf, pdg = self._log_prior_w
        lml_diag = self._diag_lml(n, mean, np.diagonal(scatter, axis1=1, axis2=2))[0]
        return np.logaddexp(lml + pf, lml_diag + pdg)

    # ------------------------------------------------------------- merge

    def _merge_scores(self, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
        """``log R_m`` of cluster pairs ``(ii, jj)`` (eq. 20), in chunks to bound memory."""
        cv = self._cv
        out = np.empty(len(ii))
        step = max(1, (1 << 22) // max(1, self._d * self._d))
        for s in range(0, len(ii), step):
            a, b = ii[s : s + step], jj[s : s + step]
            na, nb = cv["n"][a], cv["n"][b]
            n = na + nb
            delta = cv["mean"][b] - cv["mean"][a]
            mean = cv["mean"][a] + delta * (nb / n)[:, None]
            scat = cv["scatter"][a] + cv["scatter"][b] + (na * nb / n)[:, None, None] * delta[:, :, None] * delta[:, None, :]
            lml_ab = self._lml_of_stats(n, mean, scat)
            out[s : s + step] = (
                math.log(self.alpha) + gammaln(na) + gammaln(nb) - gammaln(n)
                + self._cluster_lml(a) + self._cluster_lml(b) - lml_ab
            )
        return out

    def _merge_test(self) -> np.ndarray:
        """Merge the best pair while its ``R_m < 1`` ("full": at most one merge per call).

        ``"full"`` scores every pair; ``"local"`` only pairs with a cluster that changed since it
        was last compared (``dirty``), keeps the scores in a (K, K) table during the cascade and
        after a merge rescores only the merged cluster's row. Returns the merged clusters' indices.
        """
        cv = self._cv
        K = self._K
        if K < 2:
            return np.zeros(0, dtype=np.int64)
        ii, jj = np.triu_indices(K, 1)
        if self.realloc == "local":
            dirty = cv["dirty"][:K] > 0
            keep = dirty[ii] | dirty[jj]
            ii, jj = ii[keep], jj[keep]
        cv["dirty"][:K] = 0.0
        cv["n_merge_test"][:K] = cv["n"][:K]
        if len(ii) == 0:
            return np.zeros(0, dtype=np.int64)
        table = np.full((K, K), np.inf)
        table[ii, jj] = self._merge_scores(ii, jj)
        merged: list[int] = []
        while self._K > 1:
            best = int(np.argmin(table))
            a, b = divmod(best, table.shape[1])
            if not table[a, b] < 0.0:
                break
            a, b = min(a, b), max(a, b)
            last = self._K - 1
            self._merge(a, b)  # b's slot now holds the old last cluster
            merged = [b if m == last else m for m in merged if m != b]
            merged.append(a)
            if self.realloc == "full":
                break
            if b != last:  # mirror the table move of _drop_cluster: the old last cluster now sits at b
                table[b, :], table[:, b] = table[last, :], table[:, last]
                table[b, b] = np.inf
            table = table[:last, :last]
            K = self._K
            others = np.array([j for j in range(K) if j != a], dtype=np.int64)
            if len(others) == 0:
                break
            lo, hi = np.minimum(others, a), np.maximum(others, a)
            table[a, :] = np.inf
            table[:, a] = np.inf
            table[lo, hi] = self._merge_scores(lo, hi)
            cv["dirty"][a] = 0.0
        return np.array(merged, dtype=np.int64)

    def _merge(self, a: int, b: int) -> None:
        """Merge cluster ``b`` into ``a`` (``a < b``)."""
        cv = self._cv
        na, nb = float(cv["n"][a]), float(cv["n"][b])
        n = na + nb
        delta = cv["mean"][b] - cv["mean"][a]
        mean = cv["mean"][a] + delta * (nb / n)
        scat = cv["scatter"][a] + cv["scatter"][b] + (na * nb / n) * np.outer(delta, delta)
        self._set_stats(a, n, mean, scat)
        lab = self._lab[: self._nrows]
        lab[lab == b] = a
        cv["n"][b] = 0
        self._refactor(np.array([a]))
        cv["dirty"][a] = 1.0
        cv["n_split_test"][a] = n
        cv["n_merge_test"][a] = n
        self._drop_cluster(b)

    # ------------------------------------------------------- reallocation

    def _member_rows(self, clusters: np.ndarray) -> np.ndarray:
        if len(clusters) == 0:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(np.isin(self._lab[: self._nrows], clusters))

    def _merge_and_reallocate(self) -> None:
        """Merge test; then ("local") reallocate the members of the clusters it merged."""
        merged = self._merge_test()
        if self.realloc == "local" and len(merged):
            self._reallocate(self._member_rows(merged))

    def _reallocate(self, rows: np.ndarray | None) -> None:
        """Move points (``None``: every held point) to the cluster with the nearest mean."""
        K = self._K
        if K < 2:
            return
        lab = self._lab[: self._nrows]
        if rows is None:
            rows = np.flatnonzero(lab >= 0)
        if len(rows) == 0:
            return
        X = self._points(rows)
        if self.reassign == "map":
            new = self._scores(X).argmax(1).cpu().numpy()
        else:
            means = torch.from_numpy(self._cv["mean"][:K]).to(X.device)
            dist = (means * means).sum(1) - 2.0 * (X @ means.T)
            new = dist.argmin(1).cpu().numpy()
        old = lab[rows]
        moved = new != old
        if not moved.any():
            return
        lab[rows[moved]] = new[moved]
        self._recompute_from_members(np.union1d(old[moved], new[moved]))

    # ------------------------------------------------------- consolidation

    def _maybe_consolidate(self) -> None:
        if (self.realloc == "local" and self.consolidate > 0 and self._K >= 1
                and self._n_held >= _CONSOLIDATE_MIN
                and self._since_consolidation >= max(1.0, self.consolidate * (self._n_held - self._since_consolidation))):
            self._consolidate()

    def _consolidate(self) -> None:
        """``"local"``'s stand-in for the paper's reallocation of every point at every step, on a
        geometric schedule (when adds + removes since the last one reach ``consolidate`` times
        the held set, so O(1) amortised per point): every held point to its most probable
        cluster, a split test of every cluster with ``consolidate_tries`` bisections, then the
        merge test."""
        self._since_consolidation = 0
        self._reallocate(None)
        tries, self.split_tries = self.split_tries, max(self.split_tries, self.consolidate_tries)
        self._split_sample = _CONSOLIDATE_SPLIT_SAMPLE
        try:
            for k in range(self._K - 1, -1, -1):  # a split appends, a merge may drop: go from the end
                if k < self._K:
                    self._split_test(k)
        finally:
            self.split_tries = tries
            self._split_sample = _SPLIT_SAMPLE
        self._merge_and_reallocate()

    # ------------------------------------------------------------ public API

    def _validate(self, X: Any, name: str = "X", check_dim: bool = True) -> np.ndarray:
        if isinstance(X, torch.Tensor):
            X = X.detach().cpu().numpy()
        try:
            arr = np.asarray(X, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array, got {type(X).__name__}: {exc}") from None
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2:
            raise ValueError(f"{name} must have shape (n, d) or (d,), got shape {arr.shape}")
        if arr.shape[0] == 0:
            raise ValueError(f"{name} is an empty batch (0 points)")
        if arr.shape[1] == 0:
            raise ValueError(f"{name} has 0 dimensions")
        if check_dim and self._d and arr.shape[1] != self._d:
            raise ValueError(f"{name} has {arr.shape[1]} dimensions, the model was fitted with d={self._d}")
        bad = ~np.isfinite(arr)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            kind = "NaN" if np.isnan(arr[r, c]) else "inf"
            raise ValueError(f"{name} contains {int(bad.sum())} non-finite value(s) ({kind} at row {r}, column {c})")
        return np.ascontiguousarray(arr)

    def partial_fit(self, X: Any) -> "INBC":
        """Add points ``X (n, d)`` or ``(d,)`` in order; ids of the new points go to ``last_ids_``."""
        arr = self._validate(X)
        if not self._d:
            self._init_dim(arr.shape[1])
        n = arr.shape[0]
        self._ensure_rows(n)
        start = self._nrows
        self._X[start : start + n] = torch.from_numpy(arr).to(self.device)
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._pid[start : start + n] = ids
        self._lab[start : start + n] = -1
        self._nrows += n
        self._next_id += n
        for i in range(n):
            self._add_point(start + i, arr[i])
            self._since_consolidation += 1
            self._maybe_consolidate()
        self.last_ids_ = ids
        return self

    @classmethod
    def from_partition(cls, X: Any, labels: Any, **params: Any) -> "INBC":
        """A model holding ``X (n, d)`` partitioned by ``labels (n,)`` (values 0..K-1, all used).

        The prior is derived from ``X`` as a refresh would; the points get ids ``0..n-1``. Useful to
        test a split or merge decision on a hand-built partition, or to continue from a batch
        clustering.
        """
        model = cls(**params)
        arr = model._validate(X)
        lab = np.asarray(labels, dtype=np.int64).ravel()
        if lab.shape[0] != arr.shape[0]:
            raise ValueError(f"labels has {lab.shape[0]} entries for {arr.shape[0]} points")
        K = int(lab.max()) + 1
        if lab.min() < 0 or len(np.unique(lab)) != K:
            raise ValueError("labels must use every value 0..K-1")
        model._init_dim(arr.shape[1])
        n = arr.shape[0]
        model._ensure_rows(n)
        model._X[:n] = torch.from_numpy(arr).to(model.device)
        model._pid[:n] = np.arange(n)
        model._lab[:n] = lab
        model._nrows = model._next_id = model._seen = n
        model._n_held = n
        model._frozen = model.prior == "frozen" and n >= model.warmup
        model._alloc_table(max(8, K))
        model._K = K
        lab_rows = np.arange(n)
        for k in range(K):
            Xk = arr[lab_rows[lab == k]]
            m = Xk.mean(0)
            model._set_stats(k, float(len(Xk)), m, (Xk - m).T @ (Xk - m))
        model._prior_from_data()
        model._recompute_from_members(np.arange(K))
        model._cv["n_split_test"][:K] = model._cv["n"][:K]
        return model

    def fit(self, X: Any) -> "INBC":
        """Forget everything, :meth:`partial_fit` ``X``, then consolidate until nothing moves.

        The last consolidation of the stream may lie up to ``consolidate`` x N points back; a
        batch fit ends as each of the paper's steps does, with every point reallocated and every
        cluster tested (``"local"`` with ``consolidate > 0``; at most ``_FIT_CONSOLIDATIONS``
        passes, O(N) each, stopping when a pass changes no label)."""
        arr = self._validate(X, check_dim=False)
        self._reset()
        self.partial_fit(arr)
        if self.realloc == "local" and self.consolidate > 0 and self._since_consolidation > 0 and self._K:
            for _ in range(_FIT_CONSOLIDATIONS):
                before = self._lab[: self._nrows].copy()
                self._consolidate()
                if np.array_equal(before, self._lab[: self._nrows]):
                    break
        return self

    def fit_predict(self, X: Any) -> np.ndarray:
        """:meth:`fit` then the cluster index ``(n,)`` of each point of ``X`` after fitting."""
        self.fit(X)
        return self._labels_of_ids(self.last_ids_)

    def _rows_of_ids(self, ids: np.ndarray) -> np.ndarray:
        if self._nrows == 0:
            raise ValueError(f"{len(ids)} id(s) are not held by the model (it holds no points)")
        pid = self._pid[: self._nrows]
        rows = np.minimum(np.searchsorted(pid, ids), self._nrows - 1)
        ok = (pid[rows] == ids) & (self._lab[rows] >= 0)
        if not np.all(ok):
            missing = ids[~ok]
            raise ValueError(f"{len(missing)} id(s) are not held by the model, e.g. {missing[:5].tolist()}")
        return rows

    def _labels_of_ids(self, ids: np.ndarray) -> np.ndarray:
        return self._lab[self._rows_of_ids(np.asarray(ids, dtype=np.int64))].copy()

    def predict(self, X: Any) -> np.ndarray:
        """Most probable cluster (``N_k p(x | X_k)``) of each point of ``X``; the model is not changed."""
        arr = self._validate(X)
        if self._K == 0:
            raise ValueError("the model holds no clusters yet; call partial_fit first")
        return self._scores(torch.from_numpy(arr).to(self.device)).argmax(1).cpu().numpy()

    def _scores(self, X: torch.Tensor) -> torch.Tensor:
        """``log N_k + log p(x | X_k)``, ``(n, K)``, one cluster at a time: ``(n, d) @ (d, d)``
        products (BLAS) instead of one (n, K, d) einsum, and the diagonal model only for the
        clusters where it is not dormant."""
        K, dev, cv = self._K, X.device, self._cv

        def col(name: str) -> torch.Tensor:
            return torch.from_numpy(cv[name][:K].copy()).to(dev)

        mu, inv, log_n, const = col("mu_n"), col("inv_psi"), col("log_n"), col("pred_const")
        half_nu1, kap_ratio = col("half_nu1"), col("kappa_ratio")
        if self._has_diag:
            inv_v, a1, dconst, wf, wd = col("diag_inv_v"), col("diag_a1"), col("diag_const"), col("logw_full"), col("logw_diag")
            live = cv["logw_diag"][:K] > _DORMANT_LOGW
        out = torch.empty(X.shape[0], K, dtype=X.dtype, device=dev)
        for k in range(K):
            D = X - mu[k]
            q = ((D @ inv[k]) * D).sum(1)
            lp = const[k] - half_nu1[k] * torch.log1p(kap_ratio[k] * q)
            if self._has_diag:
                if live[k]:
                    lpd = dconst[k] - a1[k] * torch.log1p(D * D * inv_v[k]).sum(1)
                    lp = torch.logaddexp(wf[k] + lp, wd[k] + lpd)
                else:
                    lp = lp + wf[k]
            out[:, k] = log_n[k] + lp
        return out

    def remove(self, ids: Any) -> "INBC":
        """Forget the points with these ids: downdate, drop empty clusters, re-test merges."""
        ids = np.asarray(ids.detach().cpu().numpy() if isinstance(ids, torch.Tensor) else ids)
        if ids.size == 0:
            return self
        if ids.ndim > 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"ids must be a 1-D array of integers, got dtype {ids.dtype} and shape {ids.shape}")
        ids = ids.astype(np.int64).ravel()
        if len(np.unique(ids)) != len(ids):
            raise ValueError("ids contain duplicates")
        rows = self._rows_of_ids(ids)
        cv = self._cv
        lab = self._lab
        ks = lab[rows]
        Xr = self._points(rows).cpu().numpy()
        affected = np.unique(ks)
        recompute = []  # clusters rebuilt from their remaining members (emptied ones are dropped)
        for k in affected:
            sel = ks == k
            m = int(sel.sum())
            n = float(cv["n"][k])
            if (n - m) * (1 + self.split_growth) <= cv["n_merge_test"][k]:
                cv["dirty"][k] = 1.0  # shrank by split_growth since last compared: re-test its merges
            if 2 * m > n:  # most of the cluster goes: a recompute is cheaper and exact
                recompute.append(int(k))
            elif m <= 2:
                for x in Xr[sel]:
                    self._downdate_one(int(k), x)
            else:
                Xs = Xr[sel]
                mean_s = Xs.mean(0)
                C = Xs - mean_s
                n1 = n - m
                m1 = (n * cv["mean"][k] - m * mean_s) / n1
                delta = mean_s - m1
                scat = cv["scatter"][k] - C.T @ C - (n1 * m / n) * np.outer(delta, delta)
                self._set_stats(int(k), n1, m1, scat)
                try:
                    self._refactor(np.array([k]))
                except np.linalg.LinAlgError:
                    recompute.append(int(k))
            if not np.isfinite(cv["logdet_psi"][k]):
                recompute.append(int(k))
        lab[rows] = -1
        self._n_held -= len(rows)
        self._recompute_from_members(np.array(recompute, dtype=np.int64))
        self._compact()
        if self._tracking_data():
            self._changes += len(rows)
            self._maybe_refresh_after_remove()
        self._merge_and_reallocate()
        self._since_consolidation += len(rows)
        self._maybe_consolidate()
        return self

    def _maybe_refresh_after_remove(self) -> None:
        if self.prior == "frozen" and self._frozen:
            return
        rate = 0.0 if self.realloc == "full" or self._n_held < 50 else self.prior_refresh
        if self._n_held >= 1 and self._changes >= max(1.0, rate * self._n_held):
            self._refresh_prior()

    def _downdate_one(self, k: int, x: np.ndarray) -> None:
        """Remove ``x`` from cluster ``k`` in O(d^2) (downdate of the cached factors)."""
        cv = self._cv
        n = float(cv["n"][k])
        kap = self.kappa0 + n
        mu = cv["mu_n"][k]
        u = x - mu
        inv = cv["inv_psi"][k]
        pu = inv @ u
        q = float(u @ pu)
        c = -kap / (kap - 1)
        denom = 1 + c * q
        mean = cv["mean"][k]
        v = x - mean
        new_mean = (n * mean - x) / (n - 1)
        cv["scatter"][k] -= (n / (n - 1)) * np.outer(v, v)
        cv["mean"][k] = new_mean
        cv["n"][k] = n - 1
        if denom <= 1e-8:
            self._refactor(np.array([k]))
            return
        inv -= (c / denom) * np.outer(pu, pu)
        cv["logdet_psi"][k] += math.log(denom)
        cv["mu_n"][k] = (kap * mu - x) / (kap - 1)
        self._set_pred_const(k)
        # chain rule: log p(X) = log p(X \ x) + log p(x | X \ x)
        nu = self._nu0 + n - 1
        kap1 = kap - 1
        u1 = x - cv["mu_n"][k]
        q1 = float(u1 @ (inv @ u1))
        cv["lml"][k] -= float(cv["pred_const"][k]) - 0.5 * (nu + 1) * math.log1p(kap1 / (kap1 + 1) * q1)
        cv["n_rank_one"][k] += 1
        if cv["n_rank_one"][k] >= self.refactor_every:
            self._refactor(np.array([k]))
        else:
            self._diag_update(int(k))

    def _compact(self) -> None:
        alive = self._lab[: self._nrows] >= 0
        dead = self._nrows - int(alive.sum())
        if dead < 1024 or dead < self._nrows // 2:
            return
        keep = np.flatnonzero(alive)
        m = len(keep)
        if self._Xnp is not None:
            self._Xnp[:m] = self._Xnp[keep]
        else:
            self._X[:m] = self._X[torch.from_numpy(keep).to(self.device)]
        self._pid[:m] = self._pid[keep]
        self._lab[:m] = self._lab[keep]
        self._lab[m : self._nrows] = -1
        self._nrows = m

    # ------------------------------------------------------------ attributes

    @property
    def n_features_in_(self) -> int:
        return self._d

    @property
    def point_ids_(self) -> np.ndarray:
        """Ids of the held points, ``(N,)`` int64, in arrival order."""
        lab = self._lab[: self._nrows]
        return self._pid[: self._nrows][lab >= 0].copy()

    @property
    def labels_(self) -> np.ndarray:
        """Cluster index ``0..K-1`` of each held point, aligned with ``point_ids_``."""
        lab = self._lab[: self._nrows]
        return lab[lab >= 0].copy()

    @property
    def n_clusters_(self) -> int:
        return self._K

    @property
    def cluster_sizes_(self) -> np.ndarray:
        return self._cv["n"][: self._K].astype(np.int64) if self._K else np.zeros(0, dtype=np.int64)

    @property
    def cluster_means_(self) -> np.ndarray:
        return self._cv["mean"][: self._K].copy() if self._K else np.zeros((0, self._d))

    @property
    def cluster_scatters_(self) -> np.ndarray:
        """Centred scatter matrices ``(K, d, d)`` of the clusters."""
        return self._cv["scatter"][: self._K].copy() if self._K else np.zeros((0, self._d, self._d))

    @property
    def prior_params_(self) -> dict[str, Any]:
        """Current NIW prior: ``mu0 (d,)``, ``kappa0``, ``nu0``, ``psi0 (d, d)``."""
        return {"mu0": self._mu0.copy(), "kappa0": self.kappa0, "nu0": self._nu0, "psi0": self._psi0.copy()}

    def members(self, k: int) -> np.ndarray:
        """Ids of the points in cluster ``k``."""
        if not 0 <= int(k) < self._K:
            raise ValueError(f"cluster index {k} out of range 0..{self._K - 1}")
        lab = self._lab[: self._nrows]
        return self._pid[: self._nrows][lab == int(k)].copy()

    # ------------------------------------------------------------ persistence

    def _config_tensor(self) -> dict[str, torch.Tensor]:
        f64 = torch.float64
        return {
            "config.alpha": torch.tensor(self.alpha, dtype=f64),
            "config.kappa0": torch.tensor(self.kappa0, dtype=f64),
            "config.nu0": torch.tensor(-1.0 if self.nu0 is None else self.nu0, dtype=f64),  # -1: None (d + 2)
            "config.prior": torch.tensor(_PRIOR_MODES.index(self.prior)),
            "config.realloc": torch.tensor(_REALLOC_MODES.index(self.realloc)),
            "config.seed": torch.tensor(self.seed),
            "config.prior_scale": torch.tensor(self.prior_scale, dtype=f64),
            "config.prior_cov": torch.tensor(_COV_MODES.index(self.prior_cov)),
            "config.warmup": torch.tensor(self.warmup),
            "config.split_growth": torch.tensor(self.split_growth, dtype=f64),
            "config.prior_refresh": torch.tensor(self.prior_refresh, dtype=f64),
            "config.refactor_every": torch.tensor(self.refactor_every),
            "config.reassign": torch.tensor(_REASSIGN_MODES.index(self.reassign)),
            "config.split_refine": torch.tensor(int(self.split_refine)),
            "config.prior_spread": torch.tensor(_SPREAD_MODES.index(self.prior_spread)),
            "config.split_tries": torch.tensor(self.split_tries),
            "config.sweep": torch.tensor(self.sweep),
            "config.covariance_type": torch.tensor(_COVARIANCE_TYPES.index(self.covariance_type)),
            "config.consolidate": torch.tensor(self.consolidate, dtype=f64),
            "config.consolidate_tries": torch.tensor(self.consolidate_tries),
        }

    @staticmethod
    def _config_from(sd: dict[str, torch.Tensor]) -> dict[str, Any]:
        nu0 = float(sd["config.nu0"])
        return {
            "alpha": float(sd["config.alpha"]),
            "kappa0": float(sd["config.kappa0"]),
            "nu0": None if nu0 < 0 else nu0,
            "prior": _PRIOR_MODES[int(sd["config.prior"])],
            "realloc": _REALLOC_MODES[int(sd["config.realloc"])],
            "seed": int(sd["config.seed"]),
            "prior_scale": float(sd["config.prior_scale"]),
            "prior_cov": _COV_MODES[int(sd["config.prior_cov"])],
            "warmup": int(sd["config.warmup"]),
            "split_growth": float(sd["config.split_growth"]),
            "prior_refresh": float(sd["config.prior_refresh"]),
            "refactor_every": int(sd["config.refactor_every"]),
            "reassign": _REASSIGN_MODES[int(sd["config.reassign"])],
            "split_refine": bool(int(sd["config.split_refine"])),
            "prior_spread": _SPREAD_MODES[int(sd["config.prior_spread"])],
            "split_tries": int(sd["config.split_tries"]),
            "sweep": int(sd["config.sweep"]),
            # files written before covariance_type existed hold full-covariance models
            "covariance_type": _COVARIANCE_TYPES[int(sd["config.covariance_type"])]
            if "config.covariance_type" in sd else "full",
            # ... and did not consolidate
            "consolidate": float(sd["config.consolidate"]) if "config.consolidate" in sd else 0.0,
            "consolidate_tries": int(sd["config.consolidate_tries"]) if "config.consolidate_tries" in sd else 4,
        }

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to continue exactly where the model stands, as CPU tensors."""
        sd = self._config_tensor()
        counters = [self._d, self._K, self._next_id, self._seen, self._changes, int(self._frozen), self._rand_calls,
                    self._n_held, self._cursor, self._since_consolidation, self._sweep_due]
        sd["state.counters"] = torch.tensor(counters, dtype=torch.int64)
        if not self._d:
            return sd
        alive = np.flatnonzero(self._lab[: self._nrows] >= 0)
        sd["points.x"] = self._X[torch.from_numpy(alive).to(self.device)].cpu().contiguous()
        sd["points.id"] = torch.from_numpy(self._pid[alive].copy())
        sd["points.label"] = torch.from_numpy(self._lab[alive].copy())
        for name, t in self._ct.items():
            sd[f"cluster.{name}"] = t[: self._K].clone()
        sd["prior.mu0"] = torch.from_numpy(self._mu0.copy())
        sd["prior.psi0"] = torch.from_numpy(self._psi0.copy())
        return sd

    def load_state_dict(self, sd: dict[str, torch.Tensor]) -> "INBC":
        """Restore a :meth:`state_dict` (configuration included); on a bad one, raise ``ValueError``
        and keep the current state."""
        try:
            fresh = INBC(**self._config_from(sd), device=self.device)
            fresh._restore(sd)
        except KeyError as exc:
            raise ValueError(f"state dict lacks {exc.args[0]!r}") from None
        except (RuntimeError, IndexError, TypeError) as exc:
            raise ValueError(f"state dict is inconsistent: {exc}") from None
        self.__dict__.clear()
        self.__dict__.update(fresh.__dict__)
        return self

    def _restore(self, sd: dict[str, torch.Tensor]) -> None:
        counters = sd["state.counters"].tolist()
        d, K, next_id, seen, changes, frozen, rand_calls, n_held, cursor = counters[:9]
        since_consolidation = counters[9] if len(counters) > 9 else 0
        sweep_due = counters[10] if len(counters) > 10 else 0
        if not d:
            return
        self._init_dim(int(d))
        x = sd["points.x"].to(torch.float64)
        self._ensure_rows(x.shape[0])
        self._X[: x.shape[0]] = x.to(self.device)
        self._pid[: x.shape[0]] = sd["points.id"].numpy()
        self._lab[: x.shape[0]] = sd["points.label"].numpy()
        self._nrows = x.shape[0]
        self._alloc_table(max(8, int(K)))
        for name in _TABLE_FIELDS:
            if name in _DIAG_FIELDS and f"cluster.{name}" not in sd:
                continue  # a file from before covariance_type: its "full" model never reads them
            self._ct[name][:K] = sd[f"cluster.{name}"]
        self._K = int(K)
        self._next_id, self._seen, self._changes = int(next_id), int(seen), int(changes)
        self._frozen, self._rand_calls, self._n_held = bool(frozen), int(rand_calls), int(n_held)
        self._cursor = int(cursor)
        self._since_consolidation = int(since_consolidation)
        self._sweep_due = int(sweep_due)
        self._set_prior(sd["prior.mu0"].numpy(), sd["prior.psi0"].numpy())

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model to ``path`` (safetensors, no pickle) atomically: temporary file + ``os.replace``."""
        from safetensors.torch import save_file

        path = Path(path)
        sd = {k: v.contiguous() for k, v in self.state_dict().items()}
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            save_file(sd, tmp, metadata={"format": "inbc", "version": "1"})
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp and safetensors create 0600: follow the umask
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> "INBC":
        """Read a model written by :meth:`save`."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            sd = load_file(str(path))
        except (SafetensorError, OSError) as exc:
            raise ValueError(f"cannot read an INBC model from {path}: {exc}") from None
        return cls(device=device).load_state_dict(sd)

    def __repr__(self) -> str:
        return (f"INBC(alpha={self.alpha}, kappa0={self.kappa0}, nu0={self.nu0}, prior={self.prior!r}, "
                f"realloc={self.realloc!r}, covariance_type={self.covariance_type!r}, seed={self.seed}, n_clusters={self._K}, n_points={len(self.point_ids_)})")
