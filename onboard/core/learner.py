"""One memory horizon of the onboard loop: INBC on projected features, a memory window keyed by
INBC point ids, and a classifier rebuilt on the held samples when they change, at most once per
refit period of message time.

The classifier is a strategy (``learner.classifier``): :class:`KnnStrategy`, the Bhattacharyya
kNN on INBC's clusters of the held samples (``knn_refit_s``), :class:`PUStrategy`,
``inbc.PULogistic``, which also learns from the unlabelled near-field superpixels of the frames
within the memory (:meth:`Learner.observe`; ``pu_refit_s``), or :class:`KnnPUStrategy`, the two
combined in log-odds, the kNN's weight set from the ground (``knn_weight_gain``; the default)."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from inbc import INBC, BhattacharyyaKNN, PULogistic, p_traversable
from inbc.blend import LogOddsBlend, adaptive_knn_weight, footprint_look_alike_share
from onboard.config.vehicle import LearnerSection
from perception.memory import LabelledSample, MemoryWindow, select_references

if TYPE_CHECKING:
    from onboard.core.fleet_prior import FleetPrior

__all__ = ["CLASSIFIERS", "REFIT_SLACK_S", "KnnPUStrategy", "KnnStrategy", "Learner", "PUStrategy"]

#: frames on a 10 ms capture clock are a period apart only to rounding (0.25 s at 4 Hz may be
#: 0.2499999...): a refit period is taken as met this close to it
REFIT_SLACK_S = 1e-3


def period_passed(now: float, since: float, period: float) -> bool:
    """Whether ``period`` (0: none) has passed from ``since`` to ``now``, to within
    :data:`REFIT_SLACK_S`; also when the interval is undefined (``since`` -inf with ``now`` -inf)
    or ``now`` lies before ``since``."""
    return period <= 0 or not 0 <= now - since < period - REFIT_SLACK_S


class _FitsAfresh:
    """A strategy that keeps nothing between fits."""

    uses_unlabelled: ClassVar[bool]

    def forget(self) -> None:
        """Nothing is kept between fits."""

    def wants_unlabelled(self, now: float | None = None) -> bool:
        """Whether a fit at ``now`` reads the unlabelled rows (gathering them costs milliseconds)."""
        return self.uses_unlabelled


class KnnStrategy(_FitsAfresh):
    """The Bhattacharyya kNN on INBC's clusters of the held samples (``members`` references
    capped at ``max_references``), rebuilt whenever a sample comes or goes."""

    uses_unlabelled: ClassVar[bool] = False
    stale_on_expiry: ClassVar[bool] = True

    def __init__(self, settings: LearnerSection, blocks: list[slice]) -> None:
        self.settings, self.blocks = settings, blocks
        self.refit_s = settings.knn_refit_s
        self.capped = settings.representation == "members"

    def fit(self, model: INBC, feats: np.ndarray, labels: np.ndarray, keys: np.ndarray,
            unlabelled: np.ndarray, now: float | None = None) -> BhattacharyyaKNN:
        s = self.settings
        return BhattacharyyaKNN.from_inbc(model, feats, labels, ids=keys, k=s.k, representation=s.representation,
                                          weights="distance", prior_weight=s.prior_weight, blocks=self.blocks)


class PUStrategy(_FitsAfresh):
    """``inbc.PULogistic`` on the held samples (at most ``max_references``) and as many unlabelled
    near-field superpixels; refitted when samples arrive, not as each one expires (a refit costs
    milliseconds, and the window slides at every frame)."""

    uses_unlabelled: ClassVar[bool] = True
    stale_on_expiry: ClassVar[bool] = False

    def __init__(self, settings: LearnerSection, blocks: list[slice]) -> None:
        self.settings, self.blocks = settings, blocks
        self.refit_s = settings.pu_refit_s
        self.capped = True

    def fit(self, model: INBC, feats: np.ndarray, labels: np.ndarray, keys: np.ndarray,
            unlabelled: np.ndarray, now: float | None = None) -> PULogistic:
        X = np.concatenate([feats, unlabelled]) if len(unlabelled) else feats
        y = np.r_[labels, np.full(len(unlabelled), -1)].astype(np.int64)
        return PULogistic(self.settings.unlabelled_weight, self.settings.pu_c, blocks=self.blocks).fit(X, y)


class KnnPUStrategy:
    """Both, combined in log-odds (:class:`inbc.blend.LogOddsBlend`): the kNN weighted
    ``knn_weight``, the PU learner ``1 - knn_weight``. The blend is rebuilt as the kNN is, when a
    sample comes or goes, at most every ``knn_refit_s``; its PU learner (and the adaptive weight
    below, which looks at the same unlabelled rows) is refitted at most every ``pu_refit_s`` and
    kept in between, as :class:`PUStrategy` keeps it. With ``knn_weight_gain`` > 0 the kNN's
    weight is set at each PU refit from the share of the unlabelled near field that looks like
    the footprint (:func:`inbc.blend.adaptive_knn_weight`; ``knn_weight`` while there is none);
    ``weight`` is the one in use."""

    uses_unlabelled: ClassVar[bool] = True
    stale_on_expiry: ClassVar[bool] = True

    def __init__(self, settings: LearnerSection, blocks: list[slice]) -> None:
        self.settings = settings
        self.knn, self.pu = KnnStrategy(settings, blocks), PUStrategy(settings, blocks)
        self.refit_s = settings.knn_refit_s
        self.capped = True
        self.weight = settings.knn_weight
        self._pu: PULogistic | None = None
        self._pu_at = -np.inf

    def fit(self, model: INBC, feats: np.ndarray, labels: np.ndarray, keys: np.ndarray,
            unlabelled: np.ndarray, now: float | None = None) -> LogOddsBlend:
        """``now``: the message time of the fit (None: the PU learner is refitted whatever the period)."""
        s = self.settings
        if self.wants_unlabelled(now):
            self._pu, self._pu_at = self.pu.fit(model, feats, labels, keys, unlabelled), -np.inf if now is None else now
            self.weight = s.knn_weight
            if s.knn_weight_gain > 0:
                share = footprint_look_alike_share(feats[labels == 1], unlabelled, self.knn.blocks)
                self.weight = adaptive_knn_weight(share, s.knn_weight_gain, s.knn_weight)
        w = self.weight
        return LogOddsBlend([self.knn.fit(model, feats, labels, keys, unlabelled), self._pu], [w, 1.0 - w])

    def forget(self) -> None:
        """Keep nothing from earlier fits (the held samples were replaced or emptied)."""
        self._pu, self._pu_at, self.weight = None, -np.inf, self.settings.knn_weight

    def wants_unlabelled(self, now: float | None = None) -> bool:
        """Whether a fit at ``now`` refits the PU learner, the one part that reads the unlabelled rows."""
        return now is None or self._pu is None or period_passed(now, self._pu_at, self.settings.pu_refit_s)


#: ``learner.classifier`` -> its strategy
CLASSIFIERS: dict[str, type[KnnStrategy] | type[PUStrategy] | type[KnnPUStrategy]] = {
    "knn": KnnStrategy, "pu": PUStrategy, "knn_pu": KnnPUStrategy}


class Learner:
    """One memory horizon ``horizon_s``: INBC on projected features + MemoryWindow + the
    classifier strategy ``settings.classifier`` (:data:`CLASSIFIERS`).

    ``settings``: the ``[learner]`` section (:class:`onboard.config.vehicle.LearnerSection`), the
    one place its values and defaults live; ``blocks``: the histogram blocks; ``seed``: INBC's.
    """

    def __init__(self, name: str, horizon_s: float, settings: LearnerSection, blocks: dict[str, slice],
                 seed: int = 0) -> None:
        if settings.classifier not in CLASSIFIERS:
            raise ValueError(f"learner.classifier must be one of {sorted(CLASSIFIERS)}, got {settings.classifier!r}")
        self.name, self.settings = name, settings
        self.blocks = list(blocks.values())
        self.strategy = CLASSIFIERS[settings.classifier](settings, self.blocks)
        self.memory = MemoryWindow(horizon_s)
        self.model = INBC(alpha=settings.alpha, random_state=seed, covariance_type=settings.covariance_type,
                          consolidate=settings.consolidate, split_growth=settings.split_growth)
        # refit at most every refit period of message time (deterministic: the clock is the stream's)
        self._now, self._fitted_at = -np.inf, -np.inf
        self._unlabelled: list[tuple[float, np.ndarray]] = []  # (t, near-field histograms) per frame
        self._clf: Any = None
        self._stale = True  # the classifier no longer matches the memory
        self.prior: FleetPrior | None = None  # the long-term memory (onboard.core.fleet_prior), frozen

    def learn(self, samples: list[LabelledSample], projected: np.ndarray) -> None:
        if not samples:
            return
        self.model.partial_fit(np.asarray(projected, dtype=np.float64))
        self.memory.add(samples, keys=self.model.last_ids_)
        self._stale = True

    def restore(self, model: INBC, samples: list[LabelledSample], keys: np.ndarray,
                unlabelled: np.ndarray | None = None, t: float = 0.0) -> None:
        """Take a loaded model and the samples it holds (their INBC point ids in ``keys``), and
        the unlabelled near-field rows it was saved with, observed at ``t`` (kept by a strategy that
        uses them, as a frame's near field is)."""
        self.model = model
        self.memory.add(samples, keys=keys)
        if unlabelled is not None:
            self.observe(t, unlabelled)
        self._stale, self._clf = True, None

    def observe(self, t: float, near_field: np.ndarray) -> None:
        """A frame's near-field superpixel histograms ``(n, D)``, labelled or not (the unlabelled
        samples of a strategy that uses them; kept as long as the memory keeps samples). They do
        not make the classifier stale: it is refitted, with every frame observed so far, when the
        labelled samples change (at the labelling rate, not at every frame)."""
        if self.strategy.uses_unlabelled and len(near_field):
            self._unlabelled.append((float(t), np.asarray(near_field)))

    def expire(self, now: float) -> None:
        self._now = max(self._now, float(now))
        self._unlabelled = [(t, h) for t, h in self._unlabelled if t >= now - self.memory.horizon_s]
        gone = self.memory.expire(now)
        if len(gone):
            self.model.remove(gone)
            self._stale = self._stale or self.strategy.stale_on_expiry or not len(self.memory)

    def classifier(self) -> BhattacharyyaKNN | PULogistic | LogOddsBlend | None:
        if self._stale and self._refit_due():
            if self._clf is None:  # the first fit, after a load or an empty memory: nothing to reuse
                self.strategy.forget()
            self._stale, self._clf, self._fitted_at = False, None, self._now
            if len(self.memory):
                feats, labels, keys = select_references(self.memory.features, self.memory.labels, self.memory.keys,
                                                        self.strategy.capped, self.settings.max_references)
                wanted = self.strategy.wants_unlabelled(self._now)
                unlabelled = self.unlabelled_rows(feats.shape[1]) if wanted else feats[:0]
                self._clf = self.strategy.fit(self.model, feats, labels, keys, unlabelled, now=self._now)
        return self._clf

    def refit(self) -> None:
        """Make the classifier again at its next use, whatever the refit period (as a model loaded
        from these samples makes it)."""
        self._stale, self._clf = True, None

    def _refit_due(self) -> bool:
        """When a stale classifier is made again: when there is none to keep, the memory emptied,
        or the strategy's refit period (0: at once) has passed since the last fit, to within
        :data:`REFIT_SLACK_S`."""
        return self._clf is None or not len(self.memory) or period_passed(self._now, self._fitted_at,
                                                                          self.strategy.refit_s)

    def unlabelled_rows(self, n_features: int) -> np.ndarray:
        """At most ``max_references`` of the observed near-field superpixels, evenly spaced over
        the memory's frames up to the newest one that gave a labelled sample (the unlabelled ground
        is taken from where the labels come from: while labelling is paused, a new terrain the
        robot has not yet driven on does not enter as the PU learner's negatives); gathered
        without joining every frame's rows first."""
        newest = float(self.memory.times.max()) if len(self.memory) else -np.inf
        frames = [h for t, h in self._unlabelled if t <= newest + REFIT_SLACK_S]
        sizes = np.array([len(h) for h in frames], np.int64)
        total = int(sizes.sum())
        if total == 0:
            return np.zeros((0, n_features))
        cap = self.settings.max_references
        pick = np.arange(total) if total <= cap else np.linspace(0, total - 1, cap).astype(np.int64)
        starts = np.cumsum(sizes) - sizes
        frame = np.searchsorted(starts, pick, side="right") - 1
        return np.stack([frames[f][i] for f, i in zip(frame, pick - starts[frame])])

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
