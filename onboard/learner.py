"""One memory horizon of the onboard loop: INBC on projected features, a memory window keyed by
INBC point ids, and a Bhattacharyya kNN classifier rebuilt on the held samples when they change."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from inbc import INBC, BhattacharyyaKNN
from perception.memory import LabelledSample, MemoryWindow

if TYPE_CHECKING:
    from onboard.fleet_prior import FleetPrior

__all__ = ["Learner", "select_references"]


def select_references(feats: np.ndarray, labels: np.ndarray, keys: np.ndarray, representation: str,
                      max_references: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The held samples a kNN compares against: all, or (``members`` over ``max_references``)
    evenly spaced ones of each label (deterministic), the non-traversable ones, rarer and worth
    more, all of them up to half the budget."""
    if representation == "members" and len(keys) > max_references:
        pick = np.zeros(len(keys), bool)
        neg, pos = np.flatnonzero(labels == 0), np.flatnonzero(labels != 0)
        n_neg = min(len(neg), max_references // 2)
        for rows, n in ((neg, n_neg), (pos, max_references - n_neg)):
            if len(rows) and n > 0:
                pick[rows[np.linspace(0, len(rows) - 1, min(n, len(rows))).astype(np.int64)]] = True
        return feats[pick], labels[pick], keys[pick]
    return np.array(feats), labels, keys  # a writable copy for torch.from_numpy


class Learner:
    """One memory horizon: INBC on projected features + MemoryWindow + Bhattacharyya kNN."""

    def __init__(self, name: str, horizon_s: float, alpha: float, k: int, prior_weight: float,
                 blocks: dict[str, slice], seed: int = 0, representation: str = "mean",
                 max_references: int = 1500, covariance_type: str = "auto", consolidate: float = 1.0) -> None:
        self.representation = representation
        self.max_references = max_references
        self.name = name
        self.memory = MemoryWindow(horizon_s)
        self.model = INBC(alpha=alpha, seed=seed, covariance_type=covariance_type, consolidate=consolidate)
        self.k, self.prior_weight, self.blocks = k, prior_weight, list(blocks.values())
        self._clf: BhattacharyyaKNN | None = None
        self._stale = True  # the classifier no longer matches the memory
        self.prior: FleetPrior | None = None  # the long-term memory (onboard.fleet_prior), frozen

    def learn(self, samples: list[LabelledSample], projected: np.ndarray) -> None:
        if not samples:
            return
        self.model.partial_fit(np.asarray(projected, dtype=np.float64))
        self.memory.add(samples, keys=self.model.last_ids_)
        self._stale = True

    def restore(self, model: INBC, samples: list[LabelledSample], keys: np.ndarray) -> None:
        """Take a loaded model and the samples it holds (their INBC point ids in ``keys``)."""
        self.model = model
        self.memory.add(samples, keys=keys)
        self._stale = True

    def expire(self, now: float) -> None:
        gone = self.memory.expire(now)
        if len(gone):
            self.model.remove(gone)
            self._stale = True

    def classifier(self) -> BhattacharyyaKNN | None:
        if self._stale:
            self._stale = False
            self._clf = None
            if len(self.memory):
                feats, labels, keys = self._references()
                self._clf = BhattacharyyaKNN.from_inbc(
                    self.model, feats, labels, ids=keys, k=self.k,
                    representation=self.representation, weights="distance", prior_weight=self.prior_weight,
                    blocks=self.blocks)
        return self._clf

    def _references(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return select_references(self.memory.features, self.memory.labels, self.memory.keys,
                                 self.representation, self.max_references)

    def predict_proba(self, hist: np.ndarray) -> np.ndarray:
        clf = self.classifier()
        if self.prior is not None:
            return self.prior.predict_proba(hist, clf)
        if clf is None:
            return np.full(len(hist), np.nan)
        return clf.predict_proba(hist)

    @property
    def n_clusters(self) -> int:
        return int(self.model.n_clusters_) if len(self.memory) else 0
