"""Normal-inverse-Wishart conjugate math against chain rules, scipy and direct computation."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_t

from inbc import normal_wishart as nw


def _prior(d: int, rng: np.random.Generator) -> nw.NIWPrior:
    A = rng.normal(size=(d, d))
    return nw.NIWPrior(torch.from_numpy(rng.normal(size=d)), 0.01, d + 2.0, torch.from_numpy(A @ A.T + d * np.eye(d)))


@pytest.mark.parametrize("d", [1, 3, 7])
def test_log_marginal_likelihood_is_chain_rule_sum_of_log_predictives(d: int) -> None:
    rng = np.random.default_rng(d)
    prior = _prior(d, rng)
    X = torch.from_numpy(rng.normal(size=(25, d)) * 2.0 + 1.0)
    chain = 0.0
    for i in range(len(X)):
        n, m, S = nw.stats_from_points(X[:i])
        chain += float(nw.log_predictive(prior, n, m, S, X[i]))
    n, m, S = nw.stats_from_points(X)
    assert float(nw.log_marginal_likelihood(prior, n, m, S)) == pytest.approx(chain, abs=1e-9, rel=1e-12)


@pytest.mark.parametrize("n_points", [0, 1, 12])
def test_log_predictive_matches_scipy_multivariate_t(n_points: int) -> None:
    d = 4
    rng = np.random.default_rng(n_points)
    prior = _prior(d, rng)
    X = torch.from_numpy(rng.normal(size=(n_points, d)))
    n, m, S = (
        nw.stats_from_points(X)
        if n_points
        else (
            torch.tensor(0.0, dtype=torch.float64),
            torch.zeros(d, dtype=torch.float64),
            torch.zeros(d, d, dtype=torch.float64),
        )
    )
    df, loc, shape = nw.student_t_params(prior, n, m, S)
    queries = rng.normal(size=(5, d)) * 3
    ours = nw.log_predictive(prior, n, m, S, torch.from_numpy(queries)).numpy()
    ref = multivariate_t(loc=loc.numpy(), shape=shape.numpy(), df=float(df)).logpdf(queries)
    np.testing.assert_allclose(ours, ref, atol=1e-9, rtol=1e-12)


def test_combine_and_subtract_stats_equal_a_recompute() -> None:
    rng = np.random.default_rng(1)
    A, B = torch.from_numpy(rng.normal(size=(9, 3))), torch.from_numpy(rng.normal(size=(5, 3)) + 4)
    union = nw.combine_stats(*nw.stats_from_points(A), *nw.stats_from_points(B))
    for got, want in zip(union, nw.stats_from_points(torch.cat([A, B]))):
        torch.testing.assert_close(got, want, atol=1e-12, rtol=1e-12)
    back = nw.subtract_stats(*union, *nw.stats_from_points(B))
    for got, want in zip(back, nw.stats_from_points(A)):
        torch.testing.assert_close(got, want, atol=1e-10, rtol=1e-10)


def test_rank_one_update_and_downdate_match_direct_inverse_and_logdet() -> None:
    rng = np.random.default_rng(2)
    A = torch.from_numpy(np.cov(rng.normal(size=(4, 50))) + np.eye(4))
    u = torch.from_numpy(rng.normal(size=4))
    inv, ld = torch.linalg.inv(A), torch.logdet(A)
    inv2, ld2 = nw.rank_one_update(inv, ld, u, 0.7)
    B = A + 0.7 * torch.outer(u, u)
    torch.testing.assert_close(inv2, torch.linalg.inv(B), atol=1e-12, rtol=1e-10)
    torch.testing.assert_close(ld2, torch.logdet(B), atol=1e-12, rtol=1e-12)
    inv3, ld3 = nw.rank_one_update(inv2, ld2, u, -0.7)  # downdate back to A
    torch.testing.assert_close(inv3, inv, atol=1e-12, rtol=1e-10)
    torch.testing.assert_close(ld3, ld, atol=1e-12, rtol=1e-12)
    with pytest.raises(ValueError, match="indefinite"):
        nw.rank_one_update(inv, ld, u * 100, -1.0)


def test_posterior_predictive_rank_one_identity() -> None:
    """Psi_{n+1} = Psi_n + kappa_n/(kappa_n+1) (x - mu_n)(x - mu_n)^T, the identity the clusterer relies on."""
    rng = np.random.default_rng(3)
    prior = _prior(3, rng)
    X = torch.from_numpy(rng.normal(size=(8, 3)))
    k, _, mu, psi = nw.posterior(prior, *nw.stats_from_points(X[:-1]))
    _, _, _, psi_next = nw.posterior(prior, *nw.stats_from_points(X))
    u = X[-1] - mu
    torch.testing.assert_close(psi_next, psi + k / (k + 1) * torch.outer(u, u), atol=1e-10, rtol=1e-12)


def test_split_ratio_favours_two_clusters_only_for_separated_sets() -> None:
    rng = np.random.default_rng(4)
    X = torch.from_numpy(rng.normal(size=(200, 2)))
    prior = nw.NIWPrior.from_data(X, scale=1.0)

    def log_rm(A: torch.Tensor, B: torch.Tensor) -> float:
        lml = [nw.log_marginal_likelihood(prior, *nw.stats_from_points(Z)) for Z in (A, B, torch.cat([A, B]))]
        return float(nw.log_split_ratio(1.0, len(A), len(B), *lml))

    assert log_rm(X[:100], X[100:]) < 0  # two halves of one Gaussian: merge (R_m < 1)
    assert log_rm(X[:100], X[100:] + torch.tensor([12.0, 0.0], dtype=torch.float64)) > 0  # keep apart


def test_prior_from_data_is_mean_and_scaled_spread() -> None:
    rng = np.random.default_rng(5)
    X = torch.from_numpy(rng.normal(size=(500, 3)) * np.array([1.0, 2.0, 3.0]) + 5)
    p = nw.NIWPrior.from_data(X, scale=2.0, cov="diag")
    torch.testing.assert_close(p.mu0, X.mean(0))
    torch.testing.assert_close(p.psi0, torch.diag(2.0 * X.var(0)), atol=1e-12, rtol=1e-12)
    assert p.nu0 == 5.0 and p.kappa0 == 0.01
    full = nw.NIWPrior.from_data(X, scale=1.0, cov="full")
    cov = torch.cov(X.T)
    jitter = 1e-6 * float(torch.diagonal(cov).max())  # the documented floor that keeps psi0 definite
    torch.testing.assert_close(full.psi0, cov + jitter * torch.eye(3, dtype=torch.float64), atol=1e-9, rtol=1e-9)
