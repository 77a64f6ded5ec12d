"""One memory horizon of the onboard loop: INBC on projected features, a memory window keyed by
INBC point ids, and a classifier rebuilt on the held samples when they change, at most once per
refit period of message time: the Bhattacharyya kNN (``classifier="knn"``, ``knn_refit_s``) or
``inbc.PULogistic`` (``"pu"``, ``pu_refit_s``), which also learns from the unlabelled near-field
superpixels of the frames within the memory (:meth:`Learner.observe`)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from inbc import INBC, BhattacharyyaKNN, PULogistic, p_traversable
from onboard.config.vehicle import LearnerSection
from perception.memory import LabelledSample, MemoryWindow, select_references

if TYPE_CHECKING:
    from onboard.core.fleet_prior import FleetPrior

__all__ = ["REFIT_SLACK_S", "Learner"]

#: frames on a 10 ms capture clock are a period apart only to rounding (0.25 s at 4 Hz may be
#: 0.2499999...): a refit period is taken as met this close to it
REFIT_SLACK_S = 1e-3
_DEFAULTS = LearnerSection()


class Learner:
    """One memory horizon: INBC on projected features + MemoryWindow + Bhattacharyya kNN.

    The settings are ``[learner]``'s (:class:`onboard.config.vehicle.LearnerSection`), and so are
    the defaults of those given here by keyword.
    """

    def __init__(self, name: str, horizon_s: float, alpha: float, k: int, prior_weight: float,
                 blocks: dict[str, slice], seed: int = 0, representation: str = _DEFAULTS.representation,
                 max_references: int = _DEFAULTS.max_references, covariance_type: str = _DEFAULTS.covariance_type,
                 consolidate: float = _DEFAULTS.consolidate, classifier: str = _DEFAULTS.classifier,
                 pu_c: float = _DEFAULTS.pu_c, unlabelled_weight: float = _DEFAULTS.unlabelled_weight,
                 pu_refit_s: float = _DEFAULTS.pu_refit_s, knn_refit_s: float = _DEFAULTS.knn_refit_s) -> None:
        self.classifier_kind, self.pu_c, self.unlabelled_weight = classifier, pu_c, unlabelled_weight
        # refit at most every pu_refit_s / knn_refit_s of message time (deterministic: the clock is
        # the stream's)
        self.pu_refit_s, self.knn_refit_s, self._now, self._fitted_at = pu_refit_s, knn_refit_s, -np.inf, -np.inf
        self._unlabelled: list[tuple[float, np.ndarray]] = []  # (t, near-field histograms) per frame (pu)
        self.representation = representation
        self.max_references = max_references
        self.name = name
        self.memory = MemoryWindow(horizon_s)
        self.model = INBC(alpha=alpha, random_state=seed, covariance_type=covariance_type, consolidate=consolidate)
        self.k, self.prior_weight, self.blocks = k, prior_weight, list(blocks.values())
        self._clf: BhattacharyyaKNN | PULogistic | None = None
        self._stale = True  # the classifier no longer matches the memory
        self.prior: FleetPrior | None = None  # the long-term memory (onboard.core.fleet_prior), frozen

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

    def observe(self, t: float, near_field: np.ndarray) -> None:
        """A frame's near-field superpixel histograms ``(n, D)``, labelled or not (``pu`` only:
        its unlabelled samples; kept as long as the memory keeps samples). They do not make the
        classifier stale: it is refitted, with every frame observed so far, when the labelled
        samples change (at the labelling rate, not at every frame)."""
        if self.classifier_kind == "pu" and len(near_field):
            self._unlabelled.append((float(t), np.asarray(near_field)))

    def expire(self, now: float) -> None:
        self._now = max(self._now, float(now))
        self._unlabelled = [(t, h) for t, h in self._unlabelled if t >= now - self.memory.horizon_s]
        gone = self.memory.expire(now)
        if len(gone):
            self.model.remove(gone)
            # pu is refitted when samples arrive (at the labelling rate), not as each one expires:
            # a refit costs milliseconds, and the window slides at every frame
            self._stale = self._stale or self.classifier_kind != "pu" or not len(self.memory)

    def classifier(self) -> BhattacharyyaKNN | PULogistic | None:
        if self._stale and self._refit_due():
            self._stale, self._clf, self._fitted_at = False, None, self._now
            if len(self.memory) and self.classifier_kind == "pu":
                self._clf = self._fit_pu()
            elif len(self.memory):
                feats, labels, keys = self._references()
                self._clf = BhattacharyyaKNN.from_inbc(
                    self.model, feats, labels, ids=keys, k=self.k,
                    representation=self.representation, weights="distance", prior_weight=self.prior_weight,
                    blocks=self.blocks)
        return self._clf

    def refit(self) -> None:
        """Make the classifier again at its next use, whatever the refit period (as a model loaded
        from these samples makes it)."""
        self._stale, self._clf = True, None

    def _refit_due(self) -> bool:
        """When a stale classifier is made again: when there is none to keep, the memory emptied,
        or the refit period (``knn_refit_s`` / ``pu_refit_s``; 0: at once) has passed since the
        last fit, to within :data:`REFIT_SLACK_S`."""
        period = self.pu_refit_s if self.classifier_kind == "pu" else self.knn_refit_s
        if period <= 0 or self._clf is None or not len(self.memory):
            return True
        return self._now - self._fitted_at >= period - REFIT_SLACK_S

    def _unlabelled_rows(self, n_features: int) -> np.ndarray:
        """At most ``max_references`` of the observed near-field superpixels, evenly spaced over
        the memory's frames; gathered without joining every frame's rows first."""
        sizes = np.array([len(h) for _, h in self._unlabelled], np.int64)
        total = int(sizes.sum())
        if total == 0:
            return np.zeros((0, n_features))
        pick = np.arange(total) if total <= self.max_references else \
            np.linspace(0, total - 1, self.max_references).astype(np.int64)
        starts = np.cumsum(sizes) - sizes
        frame = np.searchsorted(starts, pick, side="right") - 1
        return np.stack([self._unlabelled[f][1][i] for f, i in zip(frame, pick - starts[frame])])

    def _fit_pu(self) -> PULogistic:
        """PULogistic on the held samples (at most ``max_references``, as the kNN's) and as many
        unlabelled near-field superpixels, evenly spaced over the memory's frames."""
        feats, labels, _ = self._references()
        unl = self._unlabelled_rows(feats.shape[1])
        X = np.concatenate([feats, unl]) if len(unl) else feats
        y = np.r_[labels, np.full(len(unl), -1)].astype(np.int64)
        return PULogistic(self.unlabelled_weight, self.pu_c, blocks=self.blocks).fit(X, y)

    def _references(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The held samples the classifier learns from (:func:`select_references`; capped for
        ``members`` and ``pu``)."""
        capped = self.representation == "members" or self.classifier_kind == "pu"
        return select_references(self.memory.features, self.memory.labels, self.memory.keys,
                                 capped, self.max_references)

    def p_traversable(self, hist: np.ndarray) -> np.ndarray:
        """``(S,)`` p(traversable) of the histograms ``hist (S, B)`` (NaN while nothing is learnt)."""
        clf = self.classifier()
        if self.prior is not None:
            return self.prior.p_traversable(hist, clf)
        if clf is None:
            return np.full(len(hist), np.nan)
        return p_traversable(clf, hist)

    @property
    def n_clusters(self) -> int:
        return int(self.model.n_clusters_) if len(self.memory) else 0
