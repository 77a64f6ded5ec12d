"""The cluster table and the point store: where INBC keeps its clusters and its held points.

``ClusterTable``: one row (slot) per cluster, columns of sufficient statistics and of cached
posterior factors (``FIELDS``), grown by doubling; a dropped cluster's slot is filled by the last
cluster, so clusters stay numbered ``0..K-1``. The columns are CPU torch tensors, and the per-point
code works on numpy views of the same memory (``table.cv``): torch's per-op dispatch on tiny
tensors would alone exceed the per-point budget.

``PointStore``: the held points ``(rows, d)`` in a torch tensor on ``device``, each row's point id
and cluster (-1 once forgotten), rows in arrival order; forgotten rows are compacted away in bulk.
"""
from __future__ import annotations

import numpy as np
import torch

FIELDS = {  # name -> (trailing shape kind, dtype)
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
DIAG_FIELDS = ("lml_diag", "diag_bn", "diag_inv_v", "diag_a1", "diag_const", "logw_full", "logw_diag")


def field_shape(name: str, d: int) -> tuple[int, ...]:
    """Trailing shape of column ``name`` at dimension ``d``."""
    return {"": (), "d": (d,), "dd": (d, d)}[FIELDS[name][0]]


class ClusterTable:
    """``K`` clusters in slots ``0..K-1`` of columns with ``capacity`` rows (``FIELDS``)."""

    def __init__(self, d: int, capacity: int = 8) -> None:
        self.d = d
        self.K = 0
        self.ct: dict[str, torch.Tensor] = {}
        self.cv: dict[str, np.ndarray] = {}
        self.reserve(capacity)

    @property
    def capacity(self) -> int:
        return self.ct["n"].shape[0]

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name`` of the ``K`` live clusters (a view: ``(K,)``, ``(K, d)`` or ``(K, d, d)``)."""
        return self.cv[name][: self.K]

    def reserve(self, capacity: int) -> None:
        """New columns with ``capacity`` rows holding the live clusters."""
        new: dict[str, torch.Tensor] = {}
        for name, (_, dtype) in FIELDS.items():
            t = torch.zeros((capacity,) + field_shape(name, self.d), dtype=dtype)
            if name in self.ct:
                t[: self.K] = self.ct[name][: self.K]
            new[name] = t
        self.ct = new
        self.cv = {k: v.numpy() for k, v in new.items()}

    def new_slot(self) -> int:
        """Index of a new, zeroed cluster (the table doubles when full)."""
        if self.K == self.capacity:
            self.reserve(2 * self.K)
        k = self.K
        self.K += 1
        for v in self.cv.values():
            v[k] = 0
        return k

    def drop(self, j: int, store: PointStore) -> None:
        """Remove cluster ``j`` (it must hold no points) by moving the last cluster into its slot."""
        last = self.K - 1
        if j != last:
            for v in self.cv.values():
                v[j] = v[last]
            lab = store.labels
            lab[lab == last] = j
        self.K -= 1

    def set_stats(self, k: int, n: float, mean: np.ndarray, scatter: np.ndarray) -> None:
        cv = self.cv
        cv["n"][k] = n
        cv["mean"][k] = mean
        cv["scatter"][k] = 0.5 * (scatter + scatter.T)


class PointStore:
    """Held points ``X (rows, d)`` on ``device`` with their ids ``pid (rows,)`` and clusters ``lab (rows,)``."""

    def __init__(self, d: int, device: torch.device) -> None:
        self.d = d
        self.device = device
        self.nrows = 0
        self.X = torch.zeros(0, d, dtype=torch.float64, device=device)
        self.pid_t = torch.zeros(0, dtype=torch.int64)
        self.lab_t = torch.zeros(0, dtype=torch.int64)
        self._bind()

    def _bind(self) -> None:
        self.Xnp = self.X.numpy() if self.X.device.type == "cpu" else None
        self.pid = self.pid_t.numpy()
        self.lab = self.lab_t.numpy()

    @property
    def labels(self) -> np.ndarray:
        """Cluster of every row in use ``(nrows,)`` (-1: forgotten), a view."""
        return self.lab[: self.nrows]

    def ensure_rows(self, extra: int) -> None:
        need = self.nrows + extra
        cap = self.X.shape[0]
        if need <= cap:
            return
        cap = max(need, 2 * cap, 64)
        X = torch.zeros(cap, self.d, dtype=torch.float64, device=self.device)
        X[: self.nrows] = self.X[: self.nrows]
        pid = torch.zeros(cap, dtype=torch.int64)
        pid[: self.nrows] = self.pid_t[: self.nrows]
        lab = torch.full((cap,), -1, dtype=torch.int64)
        lab[: self.nrows] = self.lab_t[: self.nrows]
        self.X, self.pid_t, self.lab_t = X, pid, lab
        self._bind()

    def append(self, arr: np.ndarray, ids: np.ndarray, labels: np.ndarray | int = -1) -> int:
        """Store ``arr (n, d)`` with ``ids (n,)``; returns the first row."""
        n = arr.shape[0]
        self.ensure_rows(n)
        start = self.nrows
        self.X[start : start + n] = torch.from_numpy(arr).to(self.device)
        self.pid[start : start + n] = ids
        self.lab[start : start + n] = labels
        self.nrows += n
        return start

    def points(self, rows: np.ndarray) -> torch.Tensor:
        """Rows of the held points as a float64 tensor on ``device``."""
        if self.Xnp is not None:
            return torch.from_numpy(self.Xnp[rows])
        return self.X[torch.from_numpy(rows).to(self.device)]

    def host(self, rows: np.ndarray) -> np.ndarray:
        """Rows of the held points as a numpy array (a copy)."""
        return self.Xnp[rows] if self.Xnp is not None else self.points(rows).cpu().numpy()

    def alive(self) -> np.ndarray:
        """Rows of the held (not forgotten) points."""
        return np.flatnonzero(self.labels >= 0)

    def member_rows(self, clusters: np.ndarray) -> np.ndarray:
        if len(clusters) == 0:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(np.isin(self.labels, clusters))

    def rows_of_ids(self, ids: np.ndarray) -> np.ndarray:
        """Rows of the held points with these ids; ``ValueError`` names ids that are not held."""
        if self.nrows == 0:
            raise ValueError(f"{len(ids)} id(s) are not held by the model (it holds no points)")
        pid = self.pid[: self.nrows]
        rows = np.minimum(np.searchsorted(pid, ids), self.nrows - 1)
        ok = (pid[rows] == ids) & (self.lab[rows] >= 0)
        if not np.all(ok):
            missing = ids[~ok]
            raise ValueError(f"{len(missing)} id(s) are not held by the model, e.g. {missing[:5].tolist()}")
        return rows

    def compact(self) -> None:
        """Drop forgotten rows once they are at least 1024 and half of the rows in use."""
        alive = self.labels >= 0
        dead = self.nrows - int(alive.sum())
        if dead < 1024 or dead < self.nrows // 2:
            return
        keep = np.flatnonzero(alive)
        m = len(keep)
        if self.Xnp is not None:
            self.Xnp[:m] = self.Xnp[keep]
        else:
            self.X[:m] = self.X[torch.from_numpy(keep).to(self.device)]
        self.pid[:m] = self.pid[keep]
        self.lab[:m] = self.lab[keep]
        self.lab[m : self.nrows] = -1
        self.nrows = m
