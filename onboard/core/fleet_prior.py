"""The long-term memory: a frozen fleet prior that the kNN consults when the window has no evidence.

A model file (typically ``fleet.safetensors`` from ``python -m onboard model merge``) becomes a
:class:`FleetPrior`: a Bhattacharyya kNN fitted once on the file's memory samples, each carrying
its merged cluster's label (eq. 22 on the pooled label counts), and never refitted, updated or
forgotten. Per superpixel, the learner's answer is its memory window's kNN unless

- the window holds nothing (no classifier): the prior answers every superpixel;
- the window's nearest reference is farther than the prior's nearest by more than ``margin``
  (Bhattacharyya distance): the prior answers that superpixel. With the kNN and the PU learner
  in log-odds (``learner.classifier = "knn_pu"``) the nearest reference is the blend's kNN's.

``margin = inf`` is "only when the window is empty". The default comes from
``python -m bench.fleet_model`` (``docs/fleet-model.md`` gives the table).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.special import expit

from inbc import INBC, BhattacharyyaKNN, p_traversable
from inbc.blend import LogOddsBlend, blend_log_odds
from inbc.model_file import ModelFileError, load
from onboard.core.model_io import check_position, learner_names, read_learner, read_projector
from perception.memory import select_references

__all__ = ["DEFAULT_MARGIN", "FleetPrior", "knn_vote"]

DEFAULT_MARGIN = 0.1  # Bhattacharyya distance; measured in docs/fleet-model.md


def knn_vote(clf: BhattacharyyaKNN, hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(p, nearest)``: ``p_traversable(clf, hist)`` ``(S,)`` and the distance ``(S,)`` to each
    query's nearest reference, from one ``kneighbors`` pass (the same vote as ``predict_proba``'s,
    which would search the neighbours a second time)."""
    dist, idx = clf.kneighbors(hist)
    votes = torch.from_numpy(clf.reference_labels_ == 1).to(torch.float64)[idx]
    w = torch.ones_like(votes) if clf.weights == "uniform" else 1.0 / (dist.to(torch.float64) + clf.eps)
    a = float(clf.prior_weight)
    p = ((w * votes).sum(1) + 0.5 * a) / (w.sum(1) + a)
    return p.numpy(), dist[:, 0].to(torch.float64).numpy()


class FleetPrior:
    """A frozen kNN on a fleet model's samples, consulted where the memory window has no evidence.

    Args:
        knn: the fitted classifier (never refitted here).
        margin: Bhattacharyya-distance margin of the rule (module docstring); ``inf``: only when
            the window is empty.
        source: where it came from (the model file), for messages.

    Attributes:
        last_share_: share of the last query's superpixels the prior answered.
        last_: the last query's ``(p_window, d_window, p_prior, d_prior)`` (``p_window`` and
            ``d_window`` None when the window was empty), for measuring other margins.
    """

    def __init__(self, knn: BhattacharyyaKNN, margin: float = DEFAULT_MARGIN, source: str = "") -> None:
        if not (isinstance(margin, (int, float)) and (math.isfinite(margin) or margin == math.inf)):
            raise ValueError(f"fleet prior margin must be a number or inf, got {margin!r}")
        self.knn, self.margin, self.source = knn, float(margin), source
        self.last_share_ = 0.0
        self.last_: tuple = (None, None, None, None)

    @classmethod
    def from_model(cls, model: INBC, feats: np.ndarray, labels: np.ndarray, keys: np.ndarray, *,
                   k: int, prior_weight: float, blocks: list[slice], representation: str = "members",
                   max_references: int = 1500, margin: float = DEFAULT_MARGIN, source: str = "") -> FleetPrior:
        """Fit the kNN on an INBC model's samples (histograms ``feats`` ``(N, B)``, ``labels``,
        INBC point ids ``keys``), as a learner's kNN is fitted on its window."""
        if not len(keys):
            raise ValueError("a fleet prior needs labelled samples")
        f, y, ids = select_references(np.asarray(feats), np.asarray(labels), np.asarray(keys),
                                      representation == "members", max_references)
        knn = BhattacharyyaKNN.from_inbc(model, f, y, ids=ids, k=k, representation=representation,
                                         weights="distance", prior_weight=prior_weight, blocks=blocks)
        return cls(knn, margin, source)

    @classmethod
    def from_file(cls, path: str | Path, n_bins: int, position: str | None = None, **params) -> FleetPrior:
        """The prior of a model file: its learner holding the most samples (in a merged file the
        longest memory: every drive's last 100 s), checked as ``onboard.core.persistence.load_model`` checks it.

        Raises:
            inbc.model_file.ModelFileError: the file is not a valid model, has no samples, its
                histograms do not have ``n_bins`` bins, or (``position`` given: the pipeline's
                ``position_layout``) its position block means something else.
        """
        path = Path(path)
        sd, meta = load(path)
        projector = read_projector(path, sd)
        if projector.n_features_in_ != n_bins:
            raise ModelFileError(path, f"model features have {projector.n_features_in_} bins, "
                                       f"this configuration makes {n_bins}")
        if position is not None:
            check_position(path, meta, position)
        parts = [p for p in (read_learner(path, sd, name, n_bins, projector.n_components)
                             for name in learner_names(sd, meta)) if p is not None]
        parts = [p for p in parts if len(p[1]["keys"])]
        if not parts:
            raise ModelFileError(path, "no learner holds samples: nothing to make a fleet prior of")
        model, mem = max(parts, key=lambda p: len(p[1]["keys"]))
        return cls.from_model(model, mem["features"], mem["labels"], mem["keys"], source=str(path), **params)

    @property
    def n_references(self) -> int:
        return int(self.knn.references_.shape[0])

    def p_traversable(self, hist: np.ndarray, window: Any) -> np.ndarray:
        """``(S,)`` p(traversable) of ``hist`` ``(S, B)``: the window's classifier ``window`` (None
        when the window is empty) or the prior's, per the rule (only the first rule unless the
        window's classifier is a kNN or holds one first, as the kNN + PU blend does)."""
        p_prior, d_prior = knn_vote(self.knn, hist)
        if window is None:
            self.last_, self.last_share_ = (None, None, p_prior, d_prior), 1.0
            return p_prior
        if isinstance(window, BhattacharyyaKNN):
            p_window, d_window = knn_vote(window, hist)
        elif isinstance(window, LogOddsBlend) and isinstance(window.estimators[0], BhattacharyyaKNN):
            p_knn, d_window = knn_vote(window.estimators[0], hist)  # one neighbour search for both
            ps = [p_knn] + [p_traversable(est, hist) for est in window.estimators[1:]]
            p_window = expit(blend_log_odds(ps, window.weights, window.eps))
        else:  # a PU window gives no distance: rule 1 only
            self.last_, self.last_share_ = (None, None, p_prior, d_prior), 0.0
            return p_traversable(window, hist)
        self.last_ = (p_window, d_window, p_prior, d_prior)
        use = d_window > d_prior + self.margin
        self.last_share_ = float(use.mean()) if len(use) else 0.0
        return np.where(use, p_prior, p_window)
