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
until its next exact refactorisation (``inbc.posterior.DORMANT_LOGW``).

Cost variants (``realloc``):

- ``"full"`` (faithful): prior refreshed every point, split test after every join, merge test over
  all pairs after every new cluster (one merge per step), every point reallocated every step. The
  cost of a step grows with the number of points N.
- ``"local"`` (default): cost per point independent of N. Split tests follow a geometric
  schedule (a cluster is re-tested when it has grown by ``split_growth`` = 25 % since its last
  test) and bisect at most ``inbc.engine.SPLIT_SAMPLE`` sampled members, so their amortised cost per point is
  constant; merge tests only score pairs in which a cluster changed (was created, split, merged,
  reallocated, shrunk, or grew by ``split_growth``) since it was last compared, and merges cascade
  (rescoring only the merged cluster's row) until no pair has ``R_m < 1``; a merge test also follows
  each prior refresh; only the members of the clusters that a split or merge produced are
  reallocated. The paper's reallocation of *every* point is kept on a geometric schedule
  (``consolidate``): when the points added and removed since the last consolidation reach 25 % of
  the held set, every held point goes to its most probable cluster, every cluster gets a split test
  with ``consolidate_tries`` bisections (principal axis and a seeded k-means++ start), then the
  merge test runs; the schedule makes it O(1) amortised per point.

Parts: the cluster table and point store (:mod:`inbc.table`), the conjugate posterior and its
cached factors (:mod:`inbc.posterior`), the split and merge tests (:mod:`inbc.split_merge`), the
``realloc`` strategies (:mod:`inbc.schedule`), the per-point steps that schedule them
(:mod:`inbc.engine`), and state dicts (:mod:`inbc.persistence`).

Numerics: each cluster caches ``Psi_n^-1``, ``log|Psi_n|``, its posterior mean, the constant of its
Student-t predictive and its log marginal likelihood. Adding or removing a point updates them in
O(d^2) (Sherman-Morrison, determinant lemma, and the chain rule ``log p(X ∪ x) = log p(X) + log p(x|X)``);
every ``refactor_every`` rank-one changes a cluster is re-factorised exactly from its statistics
(count, mean, centred scatter), which bounds floating-point drift.

Why numpy on the hot path: the per-point work is ~20 tiny array operations on (K, d) and (d, d)
arrays. torch's per-op dispatch on small CPU tensors would alone exceed the per-point budget
(docs/inbc.md), so the per-point code operates on numpy *views* of the CPU torch tensors that
hold the cluster table (same memory, no copies). The held points live in a torch tensor on
``device``; the bulk work (bisection, statistics recomputed from members, reallocation,
``predict``) runs in torch on that device.
"""
from __future__ import annotations

import inspect
import operator
import os
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import scipy.sparse
import torch
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.exceptions import NotFittedError

from inbc import persistence
from inbc.engine import Engine
from inbc.params import Constraint, Device, Interval, Options, validate_params
from inbc.posterior import Posterior
from inbc.table import PointStore

FIT_CONSOLIDATIONS = 3  # passes at the end of fit()
# hyperparameters built into a fitted state (its factors, schedule, random stream, memory): a
# fitted model continues only with these unchanged; the others take effect at its next step
FIXED_WITH_STATE = ("kappa0", "nu0", "realloc", "random_state", "device", "covariance_type", "refactor_every")


class INBC(ClusterMixin, BaseEstimator):
    """Incremental nonparametric Bayesian clustering (a scikit-learn clusterer, river-style
    incremental: ``partial_fit`` one point or a batch at a time).

    Args:
        alpha: Dirichlet-process concentration.
        kappa0: prior mean scaling (the paper's tau).
        nu0: prior degrees of freedom; ``None`` -> ``d + 2`` (the paper).
        prior: ``"online"`` (the paper: re-derived from the data as it arrives) or ``"frozen"``
            (re-derived during the first ``warmup`` points, then fixed).
        realloc: ``"local"`` (default; cost per point independent of N) or ``"full"`` (the paper);
            see :mod:`inbc.schedule`.
        random_state: seed (an integer ``>= 0``) of the random choices (bisection samples and
            fallbacks); results are deterministic.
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
            Bayesian average of both (prior weight 1/2 each).
        consolidate: adds + removes since the last consolidation, relative to the held set, that
            trigger the next (``"local"``); 0 never consolidates.
        consolidate_tries: bisections per split test during a consolidation (at least ``split_tries``).

    Attributes: ``point_ids_``, ``labels_``, ``n_clusters_``, ``cluster_sizes_``,
    ``cluster_means_``, ``cluster_scatters_`` (empty while the model holds no data: an
    incremental model with zero clusters is a valid state); once it holds data (after
    ``partial_fit``, ``fit``, ``from_partition`` or loading a model that held some; before, they raise
    :class:`NotFittedError`) ``n_features_in_``, ``prior_params_``, ``n_splits_``, ``n_merges_``
    and, read-only, its parts ``posterior_`` (:class:`inbc.posterior.Posterior`: prior, cluster
    table, cached factors) and ``store_`` (:class:`inbc.table.PointStore`); ``last_ids_`` after
    ``partial_fit``. The instance's ``__dict__`` holds only the hyperparameters until then.

    Hyperparameters are stored as given and checked when fitting starts (``fit``,
    ``partial_fit``, ``from_partition``), so ``sklearn.base.clone`` works; ``set_params`` works on
    a fitted model too: ``fit`` starts again from the new values, and a ``partial_fit`` continues
    the fitted state with them, except for those built into it (:data:`FIXED_WITH_STATE`), whose
    change it refuses (``ValueError``) until ``fit`` starts again.
    """

    # one declaration of the hyperparameters' constraints: their validation at fit and the saved
    # configuration (inbc.persistence) follow it; the types are inbc.params', not scikit-learn's
    _parameter_constraints: dict[str, Constraint] = {
        "alpha": Interval(float, 0.0, open_low=True),
        "kappa0": Interval(float, 0.0, open_low=True),
        "nu0": Interval(float, 0.0, open_low=True, none_ok=True),
        "prior": Options(("online", "frozen")),
        "realloc": Options(("local", "full")),
        "random_state": Interval(int, 0),
        "device": Device(),
        "prior_scale": Interval(float, 0.0, open_low=True),
        "prior_cov": Options(("diag", "full")),
        "warmup": Interval(int, 2),
        "split_growth": Interval(float, 0.0),
        "prior_refresh": Interval(float, 0.0),
        "refactor_every": Interval(int, 1),
        "reassign": Options(("mean", "map")),
        "split_refine": Options((False, True)),
        "prior_spread": Options(("pooled", "total")),
        "split_tries": Interval(int, 1),
        "sweep": Interval(int, 0),
        "covariance_type": Options(("full", "diag", "auto")),
        "consolidate": Interval(float, 0.0),
        "consolidate_tries": Interval(int, 1),
    }

    def __init__(
        self,
        alpha: float = 1.0,
        kappa0: float = 0.01,
        nu0: float | None = None,
        prior: str = "online",
        realloc: str = "local",
        random_state: int = 0,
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
        params = {k: v for k, v in locals().items() if k in self._parameter_constraints}
        self.__dict__.update(params)  # stored as given: checked by _validate_params when fitting starts

    def _validate_params(self) -> dict[str, Any]:
        """The hyperparameters checked and normalised (ints, floats, a ``torch.device``), or one
        ``ValueError`` naming the first bad one."""
        return validate_params({name: self.__dict__[name] for name in self._parameter_constraints},
                               self._parameter_constraints)

    def _given(self) -> tuple:
        """The hyperparameters' values as set, in declaration order: what tells ``partial_fit``
        that ``set_params`` changed one (``get_params`` inspects the signature, which costs more
        than a one-point ``partial_fit``)."""
        return _PARAMETER_VALUES(self.__dict__)

    # ------------------------------------------------------------------ fitting

    def _new_engine(self, d: int, params: dict[str, Any] | None = None) -> Engine:
        return Engine(SimpleNamespace(**(params if params is not None else self._validate_params())), d)

    def _install(self, eng: Engine) -> None:
        """Make ``eng`` the fitted state, its hyperparameters checked from the current ones."""
        self._engine = eng
        self._given_params = self._given()

    def _fitted(self) -> Engine | None:
        """The fitted state; None while the model holds no data (a model with zero clusters)."""
        return self.__dict__.get("_engine")

    def _continued(self) -> Engine | None:
        """The fitted state, with the hyperparameters changed by ``set_params`` since it was
        made or last continued taken over (or None: no fitted state)."""
        eng = self._fitted()
        given = self._given()
        if eng is None or given == self.__dict__.get("_given_params"):
            return eng
        params = self._validate_params()
        fixed = [name for name in FIXED_WITH_STATE if params[name] != getattr(eng.hp, name)]
        if fixed:
            raise ValueError(f"{', '.join(fixed)} changed since the fitted state was made with "
                             f"{', '.join(f'{n}={getattr(eng.hp, n)!r}' for n in fixed)}: call fit to start again")
        eng.hp = SimpleNamespace(**params)
        self._given_params = given
        return eng

    def __sklearn_is_fitted__(self) -> bool:
        return self._fitted() is not None

    def partial_fit(self, X: Any, y: Any = None) -> INBC:
        """Add points ``X (n, d)`` or ``(d,)`` in order; ids of the new points go to ``last_ids_``
        (``y`` is ignored: scikit-learn's signature).

        All or nothing: a batch that would make a statistic non-finite or a scatter matrix not
        positive definite is refused (``ValueError``) and the model is left as it was."""
        eng = self._continued()
        arr = _validate(X, d=eng.d if eng is not None else 0)
        if eng is None:
            self._install(self._new_engine(arr.shape[1]))
            eng = self._engine
        try:
            with persistence.Transaction(eng, "X"):
                ids = eng.add_batch(arr)
        except ValueError:
            if eng.n_held == 0 and eng.next_id == 0:  # the model's first batch: back to holding nothing
                del self._engine
            raise
        self.last_ids_ = ids
        return self

    @classmethod
    def from_partition(cls, X: Any, labels: Any, **params: Any) -> INBC:
        """A model holding ``X (n, d)`` partitioned by ``labels (n,)`` (values 0..K-1, all used).

        The prior is derived from ``X`` as a refresh would; the points get ids ``0..n-1``. Useful to
        test a split or merge decision on a hand-built partition, or to continue from a batch
        clustering.
        """
        model = cls(**params)
        arr = _validate(X)
        lab = np.asarray(labels, dtype=np.int64).ravel()
        if lab.shape[0] != arr.shape[0]:
            raise ValueError(f"labels has {lab.shape[0]} entries for {arr.shape[0]} points")
        K = int(lab.max()) + 1
        if lab.min() < 0 or len(np.unique(lab)) != K:
            raise ValueError("labels must use every value 0..K-1")
        eng = model._new_engine(arr.shape[1])
        n = arr.shape[0]
        eng.store.append(arr, np.arange(n), lab)
        eng.next_id = eng.seen = eng.n_held = n
        eng.frozen = model.prior == "frozen" and n >= model.warmup
        eng.table.reserve(max(8, K))
        eng.table.K = K
        for k in range(K):
            Xk = arr[lab == k]
            m = Xk.mean(0)
            eng.table.set_stats(k, float(len(Xk)), m, (Xk - m).T @ (Xk - m))
        eng.prior_from_data()
        eng.post.refit(np.arange(K), eng.store)
        eng.table.cv["n_split_test"][:K] = eng.table.cv["n"][:K]
        model._install(eng)
        return model

    def fit(self, X: Any, y: Any = None) -> INBC:
        """Forget everything, :meth:`partial_fit` ``X`` (``y`` is ignored), then consolidate until
        nothing moves.

        The last consolidation of the stream may lie up to ``consolidate`` x N points back; a
        batch fit ends as each of the paper's steps does, with every point reallocated and every
        cluster tested (``"local"`` with ``consolidate > 0``; at most ``FIT_CONSOLIDATIONS``
        passes, O(N) each, stopping when a pass changes no label)."""
        arr = _validate(X)
        self.__dict__.pop("_engine", None)
        self.partial_fit(arr)
        eng = self._engine
        if eng.schedule.local_moves and self.consolidate > 0 and eng.since_consolidation > 0 and eng.table.K:
            for _ in range(FIT_CONSOLIDATIONS):
                before = eng.store.labels.copy()
                eng.consolidate()
                if np.array_equal(before, eng.store.labels):
                    break
        return self

    def fit_predict(self, X: Any, y: Any = None) -> np.ndarray:
        """:meth:`fit` then the cluster index ``(n,)`` of each point of ``X`` after fitting."""
        self.fit(X)
        store = self._engine.store
        return store.lab[store.rows_of_ids(np.asarray(self.last_ids_, dtype=np.int64))].copy()

    def consolidate_now(self) -> INBC:
        """Run one consolidation now (what the ``consolidate`` schedule runs): every held point to
        its most probable cluster, a split test of every cluster, then the merge test."""
        eng = self._continued()
        if eng is None:
            raise NotFittedError("this INBC holds no data yet; call partial_fit or fit first")
        if eng.table.K:
            eng.consolidate()
        return self

    def remove(self, ids: Any) -> INBC:
        """Forget the points with these ids: downdate, drop empty clusters, re-test merges."""
        ids = np.asarray(ids.detach().cpu().numpy() if isinstance(ids, torch.Tensor) else ids)
        if ids.size == 0:
            return self
        if ids.ndim > 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"ids must be a 1-D array of integers, got dtype {ids.dtype} and shape {ids.shape}")
        ids = ids.astype(np.int64).ravel()
        if len(np.unique(ids)) != len(ids):
            raise ValueError("ids contain duplicates")
        eng = self._continued()
        if eng is None:
            raise NotFittedError(f"{len(ids)} id(s) are not held by the model: it holds no data yet")
        eng.remove(ids)
        return self

    # ------------------------------------------------------------------ queries

    def _query(self, X: Any) -> torch.Tensor:
        """``log N_k + log p(x | X_k)`` ``(n, K)`` of a validated query; rows whose scores are not
        finite (values far outside the model's range) are refused."""
        eng = self.__dict__.get("_engine")
        if eng is None or eng.table.K == 0:
            _validate(X)
            raise NotFittedError("this INBC holds no clusters yet; call partial_fit or fit first")
        arr = _validate(X, d=eng.d)
        scores = eng.post.scores(torch.from_numpy(arr).to(eng.store.device))
        bad = ~torch.isfinite(scores).all(1)
        if bool(bad.any()):
            r = int(torch.nonzero(bad)[0, 0])
            raise ValueError(f"X row {r} is outside the model's range (max |x| = {np.abs(arr[r]).max():.3g}): "
                             "its cluster scores are not finite")
        return scores

    def predict(self, X: Any) -> np.ndarray:
        """Most probable cluster (``N_k p(x | X_k)``) of each point of ``X``; the model is not changed."""
        return self._query(X).argmax(1).cpu().numpy()

    def predict_proba(self, X: Any) -> np.ndarray:
        """Posterior probability ``(n, K)`` of each cluster for each point of ``X`` (no new cluster)."""
        return torch.softmax(self._query(X), dim=1).cpu().numpy()

    def score_samples(self, X: Any) -> np.ndarray:
        """``log p(x)`` ``(n,)`` under the clusters' predictives weighted by their sizes."""
        scores = self._query(X)
        n = float(self._engine.table["n"].sum())
        return (torch.logsumexp(scores, dim=1) - np.log(n)).cpu().numpy()

    def score(self, X: Any, y: Any = None) -> float:
        """Mean of :meth:`score_samples` (``y`` is ignored)."""
        return float(self.score_samples(X).mean())

    # ------------------------------------------------------------------ attributes

    def _column(self, name: str) -> np.ndarray:
        eng = self._fitted()
        if eng is None:
            return np.zeros(0)
        return eng.table[name].copy()

    @property
    def n_features_in_(self) -> int:
        return self._holding().d

    @property
    def point_ids_(self) -> np.ndarray:
        """Ids of the held points, ``(N,)`` int64, in arrival order."""
        eng = self._fitted()
        if eng is None:
            return np.zeros(0, dtype=np.int64)
        return eng.store.pid[: eng.store.nrows][eng.store.labels >= 0].copy()

    @property
    def labels_(self) -> np.ndarray:
        """Cluster index ``0..K-1`` of each held point, aligned with ``point_ids_``."""
        eng = self._fitted()
        if eng is None:
            return np.zeros(0, dtype=np.int64)
        lab = eng.store.labels
        return lab[lab >= 0].copy()

    @property
    def n_clusters_(self) -> int:
        eng = self._fitted()
        return eng.table.K if eng is not None else 0

    @property
    def cluster_sizes_(self) -> np.ndarray:
        return self._column("n").astype(np.int64)

    @property
    def cluster_means_(self) -> np.ndarray:
        """Sample means ``(K, d)`` of the clusters."""
        return self._column("mean")

    @property
    def cluster_scatters_(self) -> np.ndarray:
        """Centred scatter matrices ``(K, d, d)`` of the clusters."""
        return self._column("scatter")

    def _holding(self) -> Engine:
        eng = self._fitted()
        if eng is None:
            raise NotFittedError("this INBC holds no data yet; call partial_fit or fit first")
        return eng

    @property
    def prior_params_(self) -> dict[str, Any]:
        """Current NIW prior: ``mu0 (d,)``, ``kappa0``, ``nu0``, ``psi0 (d, d)``."""
        p = self._holding().post.prior
        return {"mu0": p.mu0.copy(), "kappa0": self.kappa0, "nu0": p.nu0, "psi0": p.psi0.copy()}

    @property
    def n_splits_(self) -> int:
        """Splits made since the model was created (saved with it)."""
        return self._holding().n_splits

    @property
    def n_merges_(self) -> int:
        """Merges made since the model was created (saved with it)."""
        return self._holding().n_merges

    @property
    def posterior_(self) -> Posterior:
        """The conjugate posterior part: ``.prior``, ``.table`` (the cluster table) and its factors."""
        return self._holding().post

    @property
    def store_(self) -> PointStore:
        """The held points part."""
        return self._holding().store

    def members(self, k: int) -> np.ndarray:
        """Ids of the points in cluster ``k``."""
        K = self._holding().table.K
        if not 0 <= int(k) < K:
            raise ValueError(f"cluster index {k} out of range 0..{K - 1}")
        store = self._engine.store
        return store.pid[: store.nrows][store.labels == int(k)].copy()

    # ------------------------------------------------------------------ persistence

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to continue exactly where the model stands, as CPU tensors (the
        hyperparameters it continues with)."""
        eng = self._continued()
        params = vars(eng.hp) if eng is not None else self._validate_params()
        return persistence.state_dict(params, self._parameter_constraints, eng)

    def load_state_dict(self, sd: dict[str, torch.Tensor]) -> INBC:
        """Restore a :meth:`state_dict` (configuration included); on a bad one, raise ``ValueError``
        and keep the current state."""
        defaults = {k: p.default for k, p in inspect.signature(INBC.__init__).parameters.items()
                    if p.default is not inspect.Parameter.empty}
        device = Device().check("device", self.device)
        params, eng = persistence.load_state_dict(sd, self._parameter_constraints, defaults, device,
                                                  lambda p, d: self._new_engine(d, p))
        for name in ("last_ids_", "_engine", "_given_params"):
            self.__dict__.pop(name, None)
        self.__dict__.update(params)
        if eng is not None:
            self._install(eng)
        return self

    def __getstate__(self) -> dict[str, Any]:
        """Pickled through :meth:`state_dict` (the fitted state's numpy views share memory with its
        tensors, which pickling the objects would not keep)."""
        state = {k: v for k, v in self.__dict__.items() if k not in ("_engine", "_given_params")}
        eng = self._fitted()
        if eng is not None:  # the state's own hyperparameters; the public ones travel as they are
            state["_state_dict"] = persistence.state_dict(vars(eng.hp), self._parameter_constraints, eng)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        public = {k: v for k, v in state.items() if k != "_state_dict"}
        self.__dict__.update(public)
        if "_state_dict" in state:
            self.load_state_dict(state["_state_dict"])
            self.__dict__.update(public)  # as set_params left them: the next partial_fit takes them over

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model to ``path`` with :func:`inbc.model_file.save` (safetensors, no pickle,
        atomic, checksummed, finite values only)."""
        from inbc import model_file

        return model_file.save(path, self.state_dict(), metadata={"format": "inbc"})

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> INBC:
        """Read a model written by :meth:`save`; a bad file raises
        :class:`inbc.model_file.ModelFileError` (a ``ValueError``) naming the file and the problem."""
        from inbc import model_file

        sd, _ = model_file.load(path)
        try:
            return cls(device=device).load_state_dict(sd)
        except ValueError as exc:
            raise model_file.ModelFileError(path, str(exc)) from None

    def __repr__(self) -> str:
        eng = self.__dict__.get("_engine")
        k, n = (eng.table.K, eng.n_held) if eng is not None else (0, 0)
        return (f"INBC(alpha={self.alpha}, kappa0={self.kappa0}, nu0={self.nu0}, prior={self.prior!r}, "
                f"realloc={self.realloc!r}, covariance_type={self.covariance_type!r}, "
                f"random_state={self.random_state}, n_clusters={k}, n_points={n})")


_PARAMETER_VALUES = operator.itemgetter(*INBC._parameter_constraints)


def _validate(X: Any, name: str = "X", d: int = 0) -> np.ndarray:
    """``X`` as a C-contiguous float64 ``(n, d)`` array of finite values, or one ``ValueError``."""
    if isinstance(X, torch.Tensor):
        X = X.detach().cpu().numpy()
    if scipy.sparse.issparse(X):
        raise ValueError(f"{name}: sparse input is not supported; pass a dense (n, d) array")
    arr = np.asarray(X)
    if np.iscomplexobj(arr):
        raise ValueError(f"Complex data not supported: {name} must hold real numbers")
    try:
        arr = arr.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(X).__name__}: {exc}") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (n, d) or (d,), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is an empty batch (0 points)")
    if arr.shape[1] == 0:
        raise ValueError(f"{name} has 0 dimensions: found array with 0 feature(s) (shape={arr.shape}) while a "
                         "minimum of 1 is required.")
    if d and arr.shape[1] != d:
        raise ValueError(f"{name} has {arr.shape[1]} features, but INBC is expecting {d} features as input "
                         "(the dimensions it was fitted with)")
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        kind = "NaN" if np.isnan(arr[r, c]) else "inf"
        raise ValueError(f"{name} contains {int(bad.sum())} non-finite value(s) ({kind} at row {r}, column {c})")
    arr = np.ascontiguousarray(arr)
    return arr if arr.flags.writeable else arr.copy()  # torch.from_numpy warns on read-only memory
