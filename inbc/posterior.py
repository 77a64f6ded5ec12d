"""The conjugate posterior of INBC's clusters: the Normal-Wishart (full) and Normal-Gamma (diagonal)
models, their cached factors in the cluster table, and the Student-t predictive.

``Prior`` is the Normal-inverse-Wishart prior with the constants every update reuses, and the
diagonal model's Normal-Gamma prior per dimension matched to it: ``a0 = (nu0 - d + 1) / 2``,
``b0 = diag(Psi0) / 2`` (the Normal-Wishart's marginal of each variance).

``Posterior`` keeps, per cluster of a :class:`~inbc.table.ClusterTable`, ``Psi_n^-1``,
``log|Psi_n|``, ``mu_n``, the predictive's constant (:func:`student_t_const`) and the log marginal
likelihood, and the diagonal model's terms and both models' posterior weights. Adding or removing a
point updates them in O(d^2) (Sherman-Morrison, the determinant lemma, and the chain rule
``log p(X ∪ x) = log p(X) + log p(x | X)``); every ``refactor_every`` rank-one changes a cluster is
re-factorised exactly from its statistics. ``covariance_type="auto"`` averages both models with
prior weight 1/2: ``p(X_k) = (p_full + p_diag) / 2`` and the predictive is the posterior-weighted
mixture. A cluster whose diagonal weight falls below ``e^DORMANT_LOGW`` skips the diagonal model
until its next exact refactorisation.

``inbc.normal_wishart`` is the independent torch reference these fast paths are tested against.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from scipy.special import gammaln

from inbc.table import ClusterTable, PointStore

LOG_PI = math.log(math.pi)
# a model whose posterior log weight is below this is dropped from a cluster's predictive and
# marginal likelihood (a relative change below e^-50) until the cluster's next refactorisation
DORMANT_LOGW = -50.0
# log prior weights of the (full, diagonal) component models per covariance_type
LOG_PRIOR_WEIGHTS = {"full": (0.0, -math.inf), "diag": (-math.inf, 0.0), "auto": (-math.log(2.0), -math.log(2.0))}


def lmvgamma(a: np.ndarray, d: int) -> np.ndarray:
    """``log Gamma_d(a)`` elementwise (numpy)."""
    j = np.arange(d) / 2.0
    return d * (d - 1) / 4.0 * LOG_PI + gammaln(np.asarray(a, dtype=np.float64)[..., None] - j).sum(-1)


def logdet_spd(A: np.ndarray) -> np.ndarray:
    """``log|A|`` of SPD matrices ``(..., d, d)`` via Cholesky (faster here than ``slogdet``)."""
    L = np.linalg.cholesky(A)
    return 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)


def student_t_const(nu, kap, d: int, logdet):
    """Constant of the Normal-Wishart Student-t predictive, ``log p(x | X) = const - (nu + 1) / 2
    log(1 + kap / (kap + 1) q)`` with ``q = (x - mu_n)^T Psi_n^-1 (x - mu_n)``.

    Python floats take ``math`` (the per-point path), arrays ``(m,)`` scipy (the batched one).
    """
    if isinstance(nu, np.ndarray):
        return (
            gammaln((nu + 1) / 2)
            - gammaln((nu - d + 1) / 2)
            - 0.5 * d * np.log(math.pi * (kap + 1) / kap)
            - 0.5 * logdet
        )
    return (math.lgamma((nu + 1) / 2) - math.lgamma((nu - d + 1) / 2)
            - 0.5 * d * math.log(math.pi * (kap + 1) / kap) - 0.5 * logdet)


class Prior:
    """NIW prior ``mu0 (d,)``, ``psi0 (d, d)``, ``kappa0``, ``nu0`` and the diagonal model's
    Normal-Gamma prior, with the constants of both predictives and marginal likelihoods."""

    def __init__(self, mu0: np.ndarray, psi0: np.ndarray, kappa0: float, nu0: float) -> None:
        self.mu0 = np.array(mu0, dtype=np.float64)
        self.psi0 = np.array(psi0, dtype=np.float64)
        d = self.d = self.mu0.shape[0]
        self.kappa0, self.nu0 = kappa0, nu0
        L = np.linalg.cholesky(self.psi0)
        self.ld0 = 2.0 * float(np.log(np.diag(L)).sum())
        inv = np.linalg.inv(self.psi0)
        self.inv0 = 0.5 * (inv + inv.T)
        k0 = kappa0
        self.const0 = student_t_const(nu0, k0, d, self.ld0)
        self.lmvg_nu0 = float(lmvgamma(np.array(nu0 / 2), d))
        # Sigma_jj ~ InvGamma((nu0 - d + 1) / 2, Psi0_jj / 2), the NIW prior's marginal of each variance
        self.a0 = 0.5 * (nu0 - d + 1)
        self.b0 = 0.5 * np.diag(self.psi0).copy()
        self.log_b0_sum = float(np.log(self.b0).sum())
        self.diag_v0 = 2.0 * self.b0 * (k0 + 1) / k0
        self.diag_const0 = d * (math.lgamma(self.a0 + 0.5) - math.lgamma(self.a0)) - 0.5 * float(
            np.log(math.pi * self.diag_v0).sum())

    def niw_lml(self, n: np.ndarray, logdet: np.ndarray) -> np.ndarray:
        """Normal-Wishart log marginal likelihood from the count and ``log|Psi_n|``."""
        d, nu0, k0 = self.d, self.nu0, self.kappa0
        return (
            -0.5 * n * d * LOG_PI + lmvgamma((nu0 + n) / 2, d) - self.lmvg_nu0
            + 0.5 * nu0 * self.ld0 - 0.5 * (nu0 + n) * logdet + 0.5 * d * (math.log(k0) - np.log(k0 + n))
        )

    def diag_lml(self, n: np.ndarray, mean: np.ndarray, scatter_diag: np.ndarray):
        """Normal-Gamma log marginal likelihood ``(m,)`` of sets from their count ``(m,)``, mean
        ``(m, d)`` and the diagonal of their scatter ``(m, d)``; also ``a_n``, ``b_n`` and ``kappa_n``."""
        k0, d = self.kappa0, self.d
        kap = k0 + n
        an = self.a0 + 0.5 * n
        bn = self.b0 + 0.5 * scatter_diag + (0.5 * k0 * n / kap)[:, None] * (mean - self.mu0) ** 2
        lml = (d * (gammaln(an) - math.lgamma(self.a0)) + self.a0 * self.log_b0_sum - an * np.log(bn).sum(1)
               + 0.5 * d * (math.log(k0) - np.log(kap)) - 0.5 * n * d * math.log(2.0 * math.pi))
        return lml, an, bn, kap

    def psi_n(self, n: np.ndarray, mean: np.ndarray, scatter: np.ndarray) -> np.ndarray:
        """Posterior scale ``Psi_n (m, d, d)`` of sets with counts ``(m,)``, means, scatters."""
        k0 = self.kappa0
        dm = mean - self.mu0
        return self.psi0 + scatter + (k0 * n / (k0 + n))[:, None, None] * dm[:, :, None] * dm[:, None, :]


class Posterior:
    """Cached posterior factors of the clusters of ``table`` under ``prior``, for one component model."""

    def __init__(self, table: ClusterTable, prior: Prior, covariance_type: str, refactor_every: int) -> None:
        self.table = table
        self.prior = prior
        self.log_w = LOG_PRIOR_WEIGHTS[covariance_type]
        self.has_diag = covariance_type != "full"
        self.refactor_every = refactor_every

    # ------------------------------------------------------------------ exact factors

    def refactor(self, idx: np.ndarray) -> None:
        """Exact posterior factors, predictive constants and marginal likelihoods of clusters ``idx``."""
        if len(idx) == 0:
            return
        cv, p = self.table.cv, self.prior
        d, k0 = p.d, p.kappa0
        n = cv["n"][idx]
        m = cv["mean"][idx]
        kap = k0 + n
        nu = p.nu0 + n
        dm = m - p.mu0
        psi = p.psi0 + cv["scatter"][idx] + (k0 * n / kap)[:, None, None] * dm[:, :, None] * dm[:, None, :]
        ld = logdet_spd(psi)
        # one matrix at a time: numpy's batched inverse ran ~3x slower per matrix than single calls here
        inv = np.stack([np.linalg.inv(q) for q in psi])
        cv["inv_psi"][idx] = 0.5 * (inv + np.swapaxes(inv, 1, 2))
        cv["logdet_psi"][idx] = ld
        cv["mu_n"][idx] = (k0 * p.mu0 + n[:, None] * m) / kap[:, None]
        cv["pred_const"][idx] = student_t_const(nu, kap, d, ld)
        cv["lml"][idx] = p.niw_lml(n, ld)
        cv["n_rank_one"][idx] = 0
        cv["log_n"][idx] = np.log(n)
        cv["kappa_ratio"][idx] = kap / (kap + 1)
        cv["half_nu1"][idx] = 0.5 * (nu + 1)
        self.diag_update(idx)

    def refit(self, clusters: np.ndarray, store: PointStore) -> None:
        """Exact statistics of ``clusters`` from their members, then exact factors; emptied
        clusters are dropped."""
        clusters = np.unique(np.asarray(clusters, dtype=np.int64))
        if len(clusters) == 0:
            return
        cv = self.table.cv
        lab = store.labels
        for k in clusters:
            rows = np.flatnonzero(lab == k)
            if len(rows) == 0:
                cv["n"][k] = 0
                continue
            Xk = store.points(rows)
            mean = Xk.mean(0)
            C = Xk - mean
            self.table.set_stats(int(k), float(len(rows)), mean.cpu().numpy(), (C.T @ C).cpu().numpy())
        live = clusters[cv["n"][clusters] > 0]
        self.refactor(live)
        cv["dirty"][live] = 1.0
        for k in sorted(clusters[cv["n"][clusters] == 0].tolist(), reverse=True):
            self.table.drop(k, store)

    def lml_of_stats(self, n: np.ndarray, mean: np.ndarray, scatter: np.ndarray) -> np.ndarray:
        """The component model's log marginal likelihood ``(m,)`` of sets given by their statistics."""
        p = self.prior
        lml = p.niw_lml(n, logdet_spd(p.psi_n(n, mean, scatter)))
        if not self.has_diag:
            return lml
        pf, pdg = self.log_w
        lml_diag = p.diag_lml(n, mean, np.diagonal(scatter, axis1=1, axis2=2))[0]
        return np.logaddexp(lml + pf, lml_diag + pdg)

    def cluster_lml(self, idx: np.ndarray | int) -> np.ndarray:
        """The component model's log marginal likelihood of clusters ``idx``: the full NIW one, the
        diagonal one, or (``"auto"``) their average with prior weights 1/2."""
        cv = self.table.cv
        if not self.has_diag:
            return cv["lml"][idx]
        pf, pdg = self.log_w
        return np.logaddexp(cv["lml"][idx] + pf, cv["lml_diag"][idx] + pdg)

    # ------------------------------------------------------------------ diagonal model

    def diag_update(self, idx: np.ndarray | int) -> None:
        """Diagonal model terms and the posterior weights of both component models for clusters
        ``idx``, in O(d) each from (count, mean, scatter diagonal); no-op for ``"full"``."""
        if not self.has_diag:
            return
        if isinstance(idx, int):
            self._diag_update_one(idx)
            return
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if len(idx) == 0:
            return
        cv, d = self.table.cv, self.prior.d
        lml, an, bn, kap = self.prior.diag_lml(cv["n"][idx], cv["mean"][idx],
                                               np.diagonal(cv["scatter"][idx], axis1=1, axis2=2))
        v = 2.0 * bn * ((kap + 1) / kap)[:, None]
        cv["diag_bn"][idx] = bn
        cv["diag_inv_v"][idx] = 1.0 / v
        cv["diag_a1"][idx] = an + 0.5
        cv["diag_const"][idx] = d * (gammaln(an + 0.5) - gammaln(an)) - 0.5 * np.log(math.pi * v).sum(1)
        cv["lml_diag"][idx] = lml
        pf, pdg = self.log_w
        lf, ld = cv["lml"][idx] + pf, lml + pdg
        tot = np.logaddexp(lf, ld)
        cv["logw_full"][idx] = lf - tot
        cv["logw_diag"][idx] = ld - tot

    def _diag_update_one(self, k: int) -> None:
        """:meth:`diag_update` of one cluster with scalar maths (the per-point path: numpy's
        per-call overhead on 1-element arrays dominates there)."""
        cv, p = self.table.cv, self.prior
        k0 = p.kappa0
        n = float(cv["n"][k])
        kap = k0 + n
        dm = cv["mean"][k] - p.mu0
        bn = cv["diag_bn"][k]
        np.add(p.b0, 0.5 * np.diagonal(cv["scatter"][k]), out=bn)
        bn += (0.5 * k0 * n / kap) * (dm * dm)
        self._diag_finish_one(k)

    def _diag_finish_one(self, k: int) -> None:
        """The diagonal model's terms of cluster ``k`` from its ``diag_bn`` and count."""
        cv, p = self.table.cv, self.prior
        k0, d = p.kappa0, p.d
        n = float(cv["n"][k])
        kap = k0 + n
        an = p.a0 + 0.5 * n
        bn = cv["diag_bn"][k]
        sum_log_bn = float(np.log(bn).sum())
        lg_an = math.lgamma(an)
        lml = (d * (lg_an - math.lgamma(p.a0)) + p.a0 * p.log_b0_sum - an * sum_log_bn
               + 0.5 * d * (math.log(k0) - math.log(kap)) - 0.5 * n * d * math.log(2.0 * math.pi))
        r = 2.0 * (kap + 1) / kap
        np.divide(1.0 / r, bn, out=cv["diag_inv_v"][k])
        cv["diag_a1"][k] = an + 0.5
        # log(pi v_j) = log(pi r) + log b_n,j
        cv["diag_const"][k] = d * (math.lgamma(an + 0.5) - lg_an) - 0.5 * (d * math.log(math.pi * r) + sum_log_bn)
        cv["lml_diag"][k] = lml
        pf, pdg = self.log_w
        lf, ld = float(cv["lml"][k]) + pf, lml + pdg
        tot = max(lf, ld) + math.log1p(math.exp(-abs(lf - ld))) if lf > -math.inf and ld > -math.inf else max(lf, ld)
        cv["logw_full"][k] = lf - tot
        cv["logw_diag"][k] = ld - tot

    # ------------------------------------------------------------------ predictives

    def mix_logpred(self, logpred_full: np.ndarray, diff: np.ndarray, K: int) -> np.ndarray:
        """Component-model predictive from the full model's ``(K, ...)`` and ``diff = x - mu_n``
        ``(K, ..., d)``: ``log sum_m w_m p_m(x | X_k)``; the full predictive for ``"full"``."""
        if not self.has_diag:
            return logpred_full
        cv = self.table.cv
        if cv["logw_diag"][:K].max() < DORMANT_LOGW:  # every cluster is dormant for the diagonal model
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

    def prior_logpred(self, x: np.ndarray, logpred0_full: float) -> float:
        """The component model's prior predictive ``log p(x | prior)``."""
        if not self.has_diag:
            return logpred0_full
        p = self.prior
        d0 = x - p.mu0
        diag = p.diag_const0 - (p.a0 + 0.5) * float(np.log1p(d0 * d0 / p.diag_v0).sum())
        pf, pdg = self.log_w
        return float(np.logaddexp(pf + logpred0_full, pdg + diag))

    def scores(self, X: torch.Tensor) -> torch.Tensor:
        """``log N_k + log p(x | X_k)``, ``(n, K)`` for ``X (n, d)``, one cluster at a time:
        ``(n, d) @ (d, d)`` products (BLAS) instead of one (n, K, d) einsum, and the diagonal model
        only for the clusters where it is not dormant."""
        K, dev, cv = self.table.K, X.device, self.table.cv

        def col(name: str) -> torch.Tensor:
            return torch.from_numpy(cv[name][:K].copy()).to(dev)

        mu, inv, log_n, const = col("mu_n"), col("inv_psi"), col("log_n"), col("pred_const")
        half_nu1, kap_ratio = col("half_nu1"), col("kappa_ratio")
        if self.has_diag:
            inv_v, a1, dconst = col("diag_inv_v"), col("diag_a1"), col("diag_const")
            wf, wd = col("logw_full"), col("logw_diag")
            live = cv["logw_diag"][:K] > DORMANT_LOGW
        out = torch.empty(X.shape[0], K, dtype=X.dtype, device=dev)
        for k in range(K):
            D = X - mu[k]
            q = ((D @ inv[k]) * D).sum(1)
            lp = const[k] - half_nu1[k] * torch.log1p(kap_ratio[k] * q)
            if self.has_diag:
                if live[k]:
                    lpd = dconst[k] - a1[k] * torch.log1p(D * D * inv_v[k]).sum(1)
                    lp = torch.logaddexp(wf[k] + lp, wd[k] + lpd)
                else:
                    lp = lp + wf[k]
            out[:, k] = log_n[k] + lp
        return out

    # ------------------------------------------------------------------ rank-one changes

    def set_pred_const(self, k: int) -> None:
        cv, p = self.table.cv, self.prior
        n = float(cv["n"][k])
        kap, nu = p.kappa0 + n, p.nu0 + n
        cv["log_n"][k] = math.log(n)
        cv["kappa_ratio"][k] = kap / (kap + 1)
        cv["half_nu1"][k] = 0.5 * (nu + 1)
        cv["pred_const"][k] = student_t_const(nu, kap, p.d, float(cv["logdet_psi"][k]))

    def open_singleton(self, k: int, x: np.ndarray, p0d0: np.ndarray, q0: float, logpred0: float) -> None:
        """Factors of the new cluster ``k = {x}`` from the prior's ``p0d0 = Psi0^-1 (x - mu0)``,
        ``q0 = (x - mu0)^T p0d0`` and full-model prior predictive ``logpred0``."""
        cv, p = self.table.cv, self.prior
        k0 = p.kappa0
        c = k0 / (k0 + 1)
        cv["inv_psi"][k] = p.inv0 - (c / (1 + c * q0)) * np.outer(p0d0, p0d0)
        cv["logdet_psi"][k] = p.ld0 + math.log1p(c * q0)
        cv["mu_n"][k] = (k0 * p.mu0 + x) / (k0 + 1)
        cv["n"][k] = 1.0
        cv["mean"][k] = x
        cv["lml"][k] = logpred0
        self.set_pred_const(k)
        self.diag_update(int(k))

    def join(self, k: int, x: np.ndarray, pd: np.ndarray, q: float, logpred: float) -> None:
        """Add ``x`` to cluster ``k`` in O(d^2); ``pd = Psi^-1 (x - mu_n)``, ``q = (x - mu_n)^T pd``."""
        cv = self.table.cv
        n = float(cv["n"][k])
        kap = self.prior.kappa0 + n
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
            self.refactor(np.array([k]))
            return
        self.set_pred_const(k)
        if self.has_diag:
            if cv["logw_diag"][k] > DORMANT_LOGW:
                # Normal-Gamma sequential update b_n += kappa_n / (kappa_n + 1) (x - mu_n)^2 / 2,
                # with mu_n before the join (w)
                cv["diag_bn"][k] += (0.5 * c) * (w * w)
                self._diag_finish_one(k)
            elif cv["lml_diag"][k] > -math.inf:  # dormant until the next refactorisation
                cv["lml_diag"][k] = -math.inf
                cv["logw_diag"][k] = -math.inf
                cv["logw_full"][k] = 0.0

    def logpred_one(self, k: int, x: np.ndarray) -> tuple[np.ndarray, float, float]:
        """``(pd, q, log p_full(x | X_k))`` of one point against cluster ``k`` (the inputs of :meth:`join`)."""
        cv = self.table.cv
        diff = x - cv["mu_n"][k]
        pd = cv["inv_psi"][k] @ diff
        q = float(diff @ pd)
        logpred = float(cv["pred_const"][k]) - float(cv["half_nu1"][k]) * math.log1p(float(cv["kappa_ratio"][k]) * q)
        return pd, q, logpred

    def downdate(self, k: int, x: np.ndarray) -> None:
        """Remove ``x`` from cluster ``k`` in O(d^2) (downdate of the cached factors)."""
        cv, p = self.table.cv, self.prior
        n = float(cv["n"][k])
        kap = p.kappa0 + n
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
            self.refactor(np.array([k]))
            return
        inv -= (c / denom) * np.outer(pu, pu)
        cv["logdet_psi"][k] += math.log(denom)
        cv["mu_n"][k] = (kap * mu - x) / (kap - 1)
        self.set_pred_const(k)
        # chain rule: log p(X) = log p(X \ x) + log p(x | X \ x)
        nu = p.nu0 + n - 1
        kap1 = kap - 1
        u1 = x - cv["mu_n"][k]
        q1 = float(u1 @ (inv @ u1))
        cv["lml"][k] -= float(cv["pred_const"][k]) - 0.5 * (nu + 1) * math.log1p(kap1 / (kap1 + 1) * q1)
        cv["n_rank_one"][k] += 1
        if cv["n_rank_one"][k] >= self.refactor_every:
            self.refactor(np.array([k]))
        else:
            self.diag_update(int(k))
