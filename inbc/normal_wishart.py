"""Normal-inverse-Wishart conjugate math for Gaussian clusters, in float64 and log space.

Model: a cluster's points are ``x ~ N(mu, Sigma)`` with the conjugate prior
``Sigma ~ IW(Psi0, nu0)``, ``mu | Sigma ~ N(mu0, Sigma / kappa0)`` (the Normal-Wishart prior of the
paper, written on the covariance: a Wishart on the precision with scale ``Psi0^-1``).

A set of ``n`` points enters only through its sufficient statistics: the count ``n``, the mean
``m`` and the centred scatter ``S = sum_i (x_i - m)(x_i - m)^T``. The posterior is NIW with

    kappa_n = kappa0 + n,  nu_n = nu0 + n,  mu_n = (kappa0 mu0 + n m) / kappa_n,
    Psi_n = Psi0 + S + kappa0 n / kappa_n (m - mu0)(m - mu0)^T,

the log marginal likelihood of the set is

    log p(X) = -n d/2 log(pi) + log Gamma_d(nu_n/2) - log Gamma_d(nu0/2)
               + nu0/2 log|Psi0| - nu_n/2 log|Psi_n| + d/2 log(kappa0 / kappa_n),

and the posterior predictive of one more point is a multivariate Student t with
``nu_n - d + 1`` degrees of freedom, location ``mu_n`` and shape
``Psi_n (kappa_n + 1) / (kappa_n (nu_n - d + 1))``. Adding one point ``x`` to a set changes the
posterior scale by one rank-one term, ``Psi_{n+1} = Psi_n + kappa_n/(kappa_n+1) (x - mu_n)(x - mu_n)^T``
(and removing it subtracts ``kappa_n/(kappa_n-1) (x - mu_n)(x - mu_n)^T``), so the cached inverse
and log-determinant of ``Psi_n`` follow in O(d^2) by Sherman-Morrison and the matrix determinant
lemma (:func:`rank_one_update`); the clusterer refactorises exactly every few updates to bound drift.

All functions take torch tensors (batched over any leading dimensions, shapes in the docstrings)
and return float64 tensors; they are the reference the clusterer's fast path is tested against.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

_LOG_PI = math.log(math.pi)


@dataclass(frozen=True)
class NIWPrior:
    """Normal-inverse-Wishart prior: ``mu0 (d,)``, ``kappa0 > 0``, ``nu0 > d - 1``, ``psi0 (d, d)`` SPD."""

    mu0: torch.Tensor
    kappa0: float
    nu0: float
    psi0: torch.Tensor

    @property
    def dim(self) -> int:
        return int(self.mu0.shape[-1])

    def __post_init__(self) -> None:
        d = int(self.mu0.shape[-1])
        if self.kappa0 <= 0:
            raise ValueError(f"kappa0 must be > 0, got {self.kappa0}")
        if self.nu0 <= d - 1:
            raise ValueError(f"nu0 must be > d - 1 = {d - 1}, got {self.nu0}")
        if tuple(self.psi0.shape) != (d, d):
            raise ValueError(f"psi0 must have shape ({d}, {d}), got {tuple(self.psi0.shape)}")

    @staticmethod
    def from_data(
        X: torch.Tensor, kappa0: float = 0.01, nu0: float | None = None, scale: float = 1.0, cov: str = "diag"
    ) -> NIWPrior:
        """The data-driven prior used by INBC: ``mu0`` the data mean, ``psi0 = scale * Cov(X)``.

        ``cov="diag"`` keeps only the per-dimension variances (robust when few points are seen);
        ``"full"`` the full covariance. Variances are floored at ``1e-6`` of the largest (and at
        ``1e-12``) so that ``psi0`` is always positive definite. ``X: (n, d)``.
        """
        X = torch.as_tensor(X, dtype=torch.float64)
        n, d = X.shape
        mean = X.mean(0)
        C = X - mean
        scatter = C.T @ C
        return NIWPrior(mean, kappa0, float(d + 2) if nu0 is None else float(nu0),
                        data_scale_matrix(n, scatter, scale, cov))


def data_scale_matrix(n: int | float, scatter: torch.Tensor, scale: float, cov: str) -> torch.Tensor:
    """``psi0 = scale * Cov`` from ``n`` points' centred ``scatter (d, d)``; see :meth:`NIWPrior.from_data`."""
    d = scatter.shape[-1]
    if n < 2:
        var = torch.ones(d, dtype=torch.float64, device=scatter.device)
        cov_m = torch.diag(var)
    else:
        cov_m = scatter / (n - 1)
        var = torch.diagonal(cov_m).clamp_min(0.0)
        floor = max(float(var.max()) * 1e-6, 1e-12)
        var = var.clamp_min(floor)
        if cov == "diag":
            cov_m = torch.diag(var)
        elif cov == "full":
            cov_m = cov_m.clone()
            cov_m.diagonal().copy_(torch.diagonal(cov_m).clamp_min(0.0) + floor)
        else:
            raise ValueError(f"cov must be 'diag' or 'full', got {cov!r}")
    return scale * cov_m


def log_multigamma(a: torch.Tensor, d: int) -> torch.Tensor:
    """``log Gamma_d(a)``, elementwise over ``a`` (any shape)."""
    a = torch.as_tensor(a, dtype=torch.float64)
    j = torch.arange(d, dtype=torch.float64, device=a.device)
    return d * (d - 1) / 4.0 * _LOG_PI + torch.lgamma(a.unsqueeze(-1) - j / 2.0).sum(-1)


def stats_from_points(X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sufficient statistics of ``X (n, d)``: count ``()``, mean ``(d,)``, centred scatter ``(d, d)``."""
    X = torch.as_tensor(X, dtype=torch.float64)
    n = X.shape[0]
    if n == 0:
        d = X.shape[1]
        z = torch.zeros(d, dtype=torch.float64, device=X.device)
        return (
            torch.tensor(0.0, dtype=torch.float64, device=X.device),
            z,
            torch.zeros(d, d, dtype=torch.float64, device=X.device),
        )
    mean = X.mean(0)
    C = X - mean
    return torch.tensor(float(n), dtype=torch.float64, device=X.device), mean, C.T @ C


def combine_stats(n1, m1, S1, n2, m2, S2):
    """Statistics of the union of two disjoint sets (Chan et al.'s pairwise formula), batched.

    ``n (...)``, ``m (..., d)``, ``S (..., d, d)``; an empty set (n = 0) is allowed on either side.
    """
    n = n1 + n2
    safe = torch.where(n > 0, n, torch.ones_like(n))
    delta = m2 - m1
    w = (n2 / safe).unsqueeze(-1)
    mean = m1 + delta * w
    cross = (n1 * n2 / safe)[..., None, None] * delta.unsqueeze(-1) * delta.unsqueeze(-2)
    return n, mean, S1 + S2 + cross


def subtract_stats(n, m, S, n2, m2, S2):
    """Statistics of ``A`` given those of ``A ∪ B`` and of ``B`` (B a subset), batched. ``n > n2``."""
    n1 = n - n2
    m1 = (n.unsqueeze(-1) * m - n2.unsqueeze(-1) * m2) / n1.unsqueeze(-1)
    delta = m2 - m1
    cross = (n1 * n2 / n)[..., None, None] * delta.unsqueeze(-1) * delta.unsqueeze(-2)
    return n1, m1, S - S2 - cross


def posterior(prior: NIWPrior, n: torch.Tensor, mean: torch.Tensor, scatter: torch.Tensor):
    """Posterior NIW parameters ``(kappa_n (...), nu_n (...), mu_n (..., d), psi_n (..., d, d))``."""
    n = torch.as_tensor(n, dtype=torch.float64)
    kappa_n = prior.kappa0 + n
    nu_n = prior.nu0 + n
    mu_n = (prior.kappa0 * prior.mu0 + n.unsqueeze(-1) * mean) / kappa_n.unsqueeze(-1)
    dm = mean - prior.mu0
    w = (prior.kappa0 * n / kappa_n)[..., None, None]
    psi_n = prior.psi0 + scatter + w * dm.unsqueeze(-1) * dm.unsqueeze(-2)
    return kappa_n, nu_n, mu_n, psi_n


def logdet_spd(A: torch.Tensor) -> torch.Tensor:
    """``log|A|`` of symmetric positive definite ``A (..., d, d)`` through its Cholesky factor."""
    L = torch.linalg.cholesky(A)
    return 2.0 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)


def log_marginal_from_logdet(
    prior: NIWPrior, n: torch.Tensor, logdet_psi_n: torch.Tensor, logdet_psi0: float | None = None
):
    """``log p(X)`` from the count ``n (...)`` and ``log|Psi_n| (...)`` (the rest is fixed by the prior)."""
    d = prior.dim
    n = torch.as_tensor(n, dtype=torch.float64)
    ld0 = float(logdet_spd(prior.psi0)) if logdet_psi0 is None else logdet_psi0
    nu_n = prior.nu0 + n
    return (
        -0.5 * n * d * _LOG_PI
        + log_multigamma(nu_n / 2.0, d)
        - float(log_multigamma(torch.tensor(prior.nu0 / 2.0, dtype=torch.float64), d))
        + 0.5 * prior.nu0 * ld0
        - 0.5 * nu_n * logdet_psi_n
        + 0.5 * d * (math.log(prior.kappa0) - torch.log(prior.kappa0 + n))
    )


def log_marginal_likelihood(
    prior: NIWPrior, n: torch.Tensor, mean: torch.Tensor, scatter: torch.Tensor
) -> torch.Tensor:
    """Log marginal likelihood ``log p(X)`` of sets given by their statistics, batched ``(...)``."""
    _, _, _, psi_n = posterior(prior, n, mean, scatter)
    return log_marginal_from_logdet(prior, n, logdet_spd(psi_n))


def student_t_params(prior: NIWPrior, n, mean, scatter):
    """Posterior predictive Student t: ``(df (...), loc (..., d), shape (..., d, d))``."""
    kappa_n, nu_n, mu_n, psi_n = posterior(prior, n, mean, scatter)
    df = nu_n - prior.dim + 1
    shape = psi_n * ((kappa_n + 1) / (kappa_n * df))[..., None, None]
    return df, mu_n, shape


def log_predictive(prior: NIWPrior, n, mean, scatter, x: torch.Tensor) -> torch.Tensor:
    """``log p(x | X)`` of points ``x (..., d)`` under the predictive of sets with the given statistics.

    The statistics broadcast against ``x``'s leading dimensions.
    """
    d = prior.dim
    df, loc, shape = student_t_params(prior, n, mean, scatter)
    L = torch.linalg.cholesky(shape)
    diff = (torch.as_tensor(x, dtype=torch.float64) - loc).unsqueeze(-1)
    L = L.expand(*diff.shape[:-2], d, d)
    z = torch.linalg.solve_triangular(L, diff, upper=False).squeeze(-1)
    maha = (z * z).sum(-1)
    logdet = 2.0 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)
    return (
        torch.lgamma((df + d) / 2.0)
        - torch.lgamma(df / 2.0)
        - 0.5 * d * torch.log(df * math.pi)
        - 0.5 * logdet
        - 0.5 * (df + d) * torch.log1p(maha / df)
    )


def rank_one_update(inv: torch.Tensor, logdet: torch.Tensor, u: torch.Tensor, c: float):
    """Inverse and log-determinant of ``A + c u u^T`` from those of ``A`` in O(d^2).

    Sherman-Morrison and the matrix determinant lemma; ``c < 0`` is a downdate (the result must stay
    positive definite, i.e. ``1 + c u^T A^-1 u > 0``). ``inv (d, d)``, ``logdet ()``, ``u (d,)``.
    """
    Au = inv @ u
    denom = 1.0 + c * (u @ Au)
    if float(denom) <= 0.0:
        raise ValueError("rank-one downdate would make the matrix indefinite")
    return inv - (c / denom) * torch.outer(Au, Au), logdet + torch.log(denom)


def log_split_ratio(alpha: float, n1, n2, lml1, lml2, lml_union) -> torch.Tensor:
    """``log R_m = log[alpha Γ(n1)Γ(n2)/Γ(n1+n2) · p(X1)p(X2)/p(X1 ∪ X2)]`` (paper eq. 20).

    The DP posterior odds of "two clusters" against "one cluster": merge when it is < 0; the split
    ratio of eq. 19 is its reciprocal, ``log R_s = -log R_m`` (split when R_s < 1).
    """
    n1 = torch.as_tensor(n1, dtype=torch.float64)
    n2 = torch.as_tensor(n2, dtype=torch.float64)
    return math.log(alpha) + torch.lgamma(n1) + torch.lgamma(n2) - torch.lgamma(n1 + n2) + lml1 + lml2 - lml_union
