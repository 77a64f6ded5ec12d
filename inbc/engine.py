"""INBC's fitted state and the steps of Algorithm 1 that schedule its parts.

``Engine`` holds the cluster table, the point store, the posterior and the counters of one fitted
:class:`inbc.INBC`, and runs, per point: the prior refresh, the decision (eq. 15), a join or a new
cluster, the split test after a join and the merge test after a new cluster
(:mod:`inbc.split_merge`), and the reallocation that the :mod:`inbc.schedule` strategy asks for;
plus forgetting (``remove``) and consolidation. The estimator module's docstring describes the
algorithm and each interpretation made.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import torch

from inbc.normal_wishart import data_scale_matrix
from inbc.posterior import Posterior, Prior
from inbc.schedule import STRATEGIES
from inbc.split_merge import Draws, merge_test, split_cluster
from inbc.table import ClusterTable, PointStore

SPLIT_SAMPLE = 1000  # members a bisection is fitted on (the rest are assigned to the nearer half)
CONSOLIDATE_SPLIT_SAMPLE = 300  # members a consolidation's bisections are fitted on
SWEEP_BATCH = 8  # steps whose sweeps run together
CONSOLIDATE_MIN = 20  # held points before the first consolidation
# counters saved with a model, by name
COUNTERS = ("next_id", "seen", "changes", "frozen", "rand_calls", "n_held", "cursor", "since_consolidation",
            "sweep_due", "n_splits", "n_merges")


class Engine:
    """The fitted state of an INBC model of dimension ``d`` with hyperparameters ``hp``."""

    def __init__(self, hp: SimpleNamespace, d: int) -> None:
        self.hp = hp
        self.schedule = STRATEGIES[hp.realloc]
        self.d = d
        self.nu0 = float(d + 2) if hp.nu0 is None else hp.nu0
        if self.nu0 <= d - 1:
            raise ValueError(f"nu0 must be > d - 1 = {d - 1}, got {self.nu0}")
        self.table = ClusterTable(d, 8)
        self.store = PointStore(d, hp.device)
        self.post = Posterior(self.table, Prior(np.zeros(d), np.eye(d), hp.kappa0, self.nu0), hp.covariance_type,
                              hp.refactor_every)
        self.draws = Draws(hp.random_state)
        self.next_id = self.seen = self.changes = self.n_held = self.cursor = 0
        self.since_consolidation = self.sweep_due = self.n_splits = self.n_merges = 0
        self.frozen = False

    @property
    def rand_calls(self) -> int:
        return self.draws.calls

    @rand_calls.setter
    def rand_calls(self, value: int) -> None:
        self.draws.calls = value

    def counters(self) -> dict[str, int]:
        return {name: int(getattr(self, name)) for name in COUNTERS}

    # ------------------------------------------------------------------ prior

    def set_prior(self, mu0: np.ndarray, psi0: np.ndarray) -> None:
        self.post.prior = Prior(mu0, psi0, self.hp.kappa0, self.nu0)

    def prior_from_data(self) -> None:
        n, mean, scatter, pooled = self.held_stats()
        if self.hp.prior_spread == "pooled" and n - self.table.K >= 2:
            # empirical Bayes: the spread *within* the current clusters, not the data's total spread
            n, scatter = n - self.table.K + 1, pooled
        psi0 = data_scale_matrix(n, torch.from_numpy(scatter), self.hp.prior_scale, self.hp.prior_cov)
        self.set_prior(mean if n >= 1 else np.zeros(self.d), psi0.numpy())

    def held_stats(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Count, mean, centred scatter and within-cluster scatter of the held points, from the
        cluster statistics (every held point is in exactly one cluster), so nothing per point."""
        K, cv, d = self.table.K, self.table.cv, self.d
        if K == 0:
            return 0.0, np.zeros(d), np.zeros((d, d)), np.zeros((d, d))
        n = cv["n"][:K]
        N = float(n.sum())
        mean = (n[:, None] * cv["mean"][:K]).sum(0) / N
        dm = cv["mean"][:K] - mean
        pooled = cv["scatter"][:K].sum(0)
        return N, mean, pooled + (dm * n[:, None]).T @ dm, pooled

    def tracking_data(self) -> bool:
        return self.hp.prior == "online" or not self.frozen

    def refresh_prior(self) -> None:
        """Re-derive the prior from the held data and re-factorise every cluster."""
        self.prior_from_data()
        self.changes = 0
        K = self.table.K
        if K:
            self.post.refactor(np.arange(K))
            self.table.cv["dirty"][:K] = 1.0
            if self.schedule.local_moves and K > 1:
                self.merge_and_reallocate()

    def maybe_refresh(self) -> None:
        if self.hp.prior == "frozen":
            if self.frozen:
                return
            if self.seen >= self.hp.warmup:
                self.frozen = True
                self.refresh_prior()
                return
        if self.changes >= self.schedule.refresh_threshold(self.hp.prior_refresh, self.n_held):
            self.refresh_prior()

    def maybe_refresh_after_remove(self) -> None:
        if self.hp.prior == "frozen" and self.frozen:
            return
        if self.n_held >= 1 and self.changes >= self.schedule.refresh_threshold(self.hp.prior_refresh, self.n_held):
            self.refresh_prior()

    # ------------------------------------------------------------------ per point

    def add_batch(self, arr: np.ndarray) -> np.ndarray:
        """Add the points ``arr (n, d)`` in order; returns their ids."""
        n = arr.shape[0]
        ids = np.arange(self.next_id, self.next_id + n, dtype=np.int64)
        start = self.store.append(arr, ids)
        self.next_id += n
        for i in range(n):
            self.add_point(start + i, arr[i])
            self.since_consolidation += 1
            self.maybe_consolidate()
        return ids

    def add_point(self, row: int, x: np.ndarray) -> None:
        """The decision of eq. 15 for ``x`` (stored at ``row``): join ``k*`` or open a cluster."""
        self.seen += 1
        if self.tracking_data():
            self.maybe_refresh()  # the prior from the points held before x
            self.changes += 1
        self.n_held += 1
        post, p, cv, K = self.post, self.post.prior, self.table.cv, self.table.K
        k0 = p.kappa0
        d0 = x - p.mu0
        p0d0 = p.inv0 @ d0
        q0 = float(d0 @ p0d0)
        logpred0 = p.const0 - 0.5 * (p.nu0 + 1) * math.log1p(k0 / (k0 + 1) * q0)
        if K:
            diff = x - cv["mu_n"][:K]
            pd = np.matmul(cv["inv_psi"][:K], diff[:, :, None])[:, :, 0]
            q = np.einsum("kd,kd->k", pd, diff)
            logpred = cv["pred_const"][:K] - cv["half_nu1"][:K] * np.log1p(cv["kappa_ratio"][:K] * q)
            score = cv["log_n"][:K] + post.mix_logpred(logpred, diff, K)
            k = int(np.argmax(score))
            if score[k] - math.log(self.hp.alpha) - post.prior_logpred(x, logpred0) > 0.0:
                self.join(k, x, pd[k], float(q[k]), float(logpred[k]))
                self.store.lab[row] = k
                self.after_join(k)
                self.sweep()
                return
        k = self.table.new_slot()
        post.open_singleton(k, x, p0d0, q0, logpred0)
        cv = self.table.cv  # the table may have been reallocated
        cv["n_split_test"][k] = 1.0
        cv["dirty"][k] = 1.0
        self.store.lab[row] = k
        self.merge_and_reallocate()
        if self.schedule.reallocate_all_every_step:
            self.reallocate(None)
        self.sweep()

    def join(self, k: int, x: np.ndarray, pd: np.ndarray, q: float, logpred: float) -> None:
        cv = self.table.cv
        n = float(cv["n"][k])
        self.post.join(k, x, pd, q, logpred)
        if n + 1 >= (1 + self.hp.split_growth) * cv["n_merge_test"][k]:
            cv["dirty"][k] = 1.0  # grew by split_growth since last compared: re-test its merges

    def after_join(self, k: int) -> None:
        cv = self.table.cv
        n, last = float(cv["n"][k]), cv["n_split_test"][k]
        if self.schedule.split_after_every_join or n >= max((1 + self.hp.split_growth) * last, last + 1):
            self.split(k)
        if self.schedule.reallocate_all_every_step:
            self.reallocate(None)

    def sweep(self) -> None:
        """Revisit the next ``sweep`` held points (round robin) and move each to its most probable
        cluster with O(d^2) downdate/update: a constant-cost stand-in for the paper's reallocation
        of every point at every step."""
        K, store = self.table.K, self.store
        if self.hp.sweep <= 0 or K < 2 or not self.schedule.local_moves or store.nrows == 0:
            return
        # run every SWEEP_BATCH steps over that many steps' share: the same points per step, a
        # fraction of the per-call overhead
        self.sweep_due += 1
        if self.sweep_due < SWEEP_BATCH:
            return
        self.sweep_due = 0
        start = self.cursor % store.nrows
        rows = np.arange(start, min(start + SWEEP_BATCH * self.hp.sweep, store.nrows))
        self.cursor = int(rows[-1]) + 1
        lab = store.lab
        rows = rows[lab[rows] >= 0]
        if len(rows) == 0:
            return
        X = store.host(rows)
        cv = self.table.cv
        diff = X[None, :, :] - cv["mu_n"][:K, None, :]  # (K, r, d)
        q = (np.matmul(diff, cv["inv_psi"][:K]) * diff).sum(2)  # inv_psi is symmetric
        logpred = cv["pred_const"][:K, None] - cv["half_nu1"][:K, None] * np.log1p(cv["kappa_ratio"][:K, None] * q)
        score = cv["log_n"][:K, None] + self.post.mix_logpred(logpred, diff, K)
        new = score.argmax(0)
        for i in np.flatnonzero(new != lab[rows]):
            self.move(int(rows[i]), X[i], int(lab[rows[i]]), int(new[i]))

    def move(self, row: int, x: np.ndarray, a: int, b: int) -> None:
        """Move the held point ``x`` (at ``row``) from cluster ``a`` to cluster ``b`` in O(d^2)."""
        cv = self.table.cv
        if a >= self.table.K or b >= self.table.K or a == b:
            return
        singleton = cv["n"][a] <= 1
        if not singleton:
            self.post.downdate(a, x)
        self.join(b, x, *self.post.logpred_one(b, x))
        self.store.lab[row] = b
        cv["dirty"][[a, b]] = 1.0
        if singleton:
            cv["n"][a] = 0
            self.table.drop(a, self.store)

    # ------------------------------------------------------------------ split, merge, reallocation

    def split(self, k: int, tries: int | None = None, sample: int = SPLIT_SAMPLE) -> bool:
        """Split test of cluster ``k``; after a split, the merge test, then ("local") the members of
        the split and merged clusters are reallocated."""
        done = split_cluster(self.post, self.store, k, alpha=self.hp.alpha, tries=tries or self.hp.split_tries,
                             draws=self.draws, sample=sample, refine=self.hp.split_refine)
        if done is None:
            return False
        self.n_splits += 1
        merged = self.merge()
        if self.schedule.local_moves:
            self.reallocate(np.union1d(done.rows, self.store.member_rows(merged)))
        return True

    def merge(self) -> np.ndarray:
        s = self.schedule
        merged = merge_test(self.post, self.store, self.hp.alpha, dirty_only=not s.merge_one_pair,
                            at_most_one=s.merge_one_pair)
        self.n_merges += len(merged)
        return merged

    def merge_and_reallocate(self) -> None:
        """Merge test; then ("local") reallocate the members of the clusters it merged."""
        merged = self.merge()
        if self.schedule.local_moves and len(merged):
            self.reallocate(self.store.member_rows(merged))

    def reallocate(self, rows: np.ndarray | None) -> None:
        """Move points (``None``: every held point) to their most probable cluster (``reassign="map"``)
        or to the cluster with the nearest mean (``"mean"``)."""
        K = self.table.K
        if K < 2:
            return
        lab = self.store.labels
        if rows is None:
            rows = np.flatnonzero(lab >= 0)
        if len(rows) == 0:
            return
        X = self.store.points(rows)
        if self.hp.reassign == "map":
            new = self.post.scores(X).argmax(1).cpu().numpy()
        else:
            means = torch.from_numpy(self.table.cv["mean"][:K]).to(X.device)
            dist = (means * means).sum(1) - 2.0 * (X @ means.T)
            new = dist.argmin(1).cpu().numpy()
        old = lab[rows]
        moved = new != old
        if not moved.any():
            return
        lab[rows[moved]] = new[moved]
        self.post.refit(np.union1d(old[moved], new[moved]), self.store)

    def maybe_consolidate(self) -> None:
        hp = self.hp
        if (self.schedule.local_moves and hp.consolidate > 0 and self.table.K >= 1 and self.n_held >= CONSOLIDATE_MIN
                and self.since_consolidation >= max(1.0, hp.consolidate * (self.n_held - self.since_consolidation))):
            self.consolidate()

    def consolidate(self) -> None:
        """``"local"``'s stand-in for the paper's reallocation of every point at every step, on a
        geometric schedule (when adds + removes since the last one reach ``consolidate`` times
        the held set, so O(1) amortised per point): every held point to its most probable
        cluster, a split test of every cluster with ``consolidate_tries`` bisections (at least
        ``split_tries``), then the merge test."""
        self.since_consolidation = 0
        self.reallocate(None)
        tries = max(self.hp.split_tries, self.hp.consolidate_tries)
        for k in range(self.table.K - 1, -1, -1):  # a split appends, a merge may drop: go from the end
            if k < self.table.K:
                self.split(k, tries=tries, sample=CONSOLIDATE_SPLIT_SAMPLE)
        self.merge_and_reallocate()

    # ------------------------------------------------------------------ forgetting

    def remove(self, ids: np.ndarray) -> None:
        """Forget the held points with these (unique) ids: downdate, drop empty clusters, re-test merges."""
        rows = self.store.rows_of_ids(ids)
        cv, post, lab = self.table.cv, self.post, self.store.lab
        ks = lab[rows]
        Xr = self.store.host(rows)
        recompute = []  # clusters rebuilt from their remaining members (emptied ones are dropped)
        for k in np.unique(ks):
            sel = ks == k
            m = int(sel.sum())
            n = float(cv["n"][k])
            if (n - m) * (1 + self.hp.split_growth) <= cv["n_merge_test"][k]:
                cv["dirty"][k] = 1.0  # shrank by split_growth since last compared: re-test its merges
            if 2 * m > n:  # most of the cluster goes: a recompute is cheaper and exact
                recompute.append(int(k))
            elif m <= 2:
                for x in Xr[sel]:
                    post.downdate(int(k), x)
            elif not self._subtract(int(k), Xr[sel]):
                recompute.append(int(k))
            if not np.isfinite(cv["logdet_psi"][k]):
                recompute.append(int(k))
        lab[rows] = -1
        self.n_held -= len(rows)
        post.refit(np.array(recompute, dtype=np.int64), self.store)
        self.store.compact()
        if self.tracking_data():
            self.changes += len(rows)
            self.maybe_refresh_after_remove()
        self.merge_and_reallocate()
        self.since_consolidation += len(rows)
        self.maybe_consolidate()

    def _subtract(self, k: int, Xs: np.ndarray) -> bool:
        """Subtract the points ``Xs`` from cluster ``k``'s statistics and refactorise; False if the
        remaining scatter is not positive definite (the caller recomputes from the members)."""
        cv = self.table.cv
        n, m = float(cv["n"][k]), Xs.shape[0]
        mean_s = Xs.mean(0)
        C = Xs - mean_s
        n1 = n - m
        m1 = (n * cv["mean"][k] - m * mean_s) / n1
        delta = mean_s - m1
        scat = cv["scatter"][k] - C.T @ C - (n1 * m / n) * np.outer(delta, delta)
        self.table.set_stats(k, n1, m1, scat)
        try:
            self.post.refactor(np.array([k]))
        except np.linalg.LinAlgError:
            return False
        return True
