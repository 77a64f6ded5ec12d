"""A fleet prior for the YCOR benchmark: what other drives taught, from their own honest labels.

A robot entering a block of ``ycor/train`` need not know nothing: the fleet has driven the
``ycor/tune`` blocks (other places on the same trails) and labelled them the way a robot labels
(:func:`bench.ycor_learning.labelled_samples`: footprint, honest events, horizon; no ground
truth). :func:`fleet_prior` fits one ``inbc.PULogistic`` on every such sample of another split and
on the near-field superpixels of its frames that carry no label, as the onboard PU learner fits
its memory; ``Settings(learner="pu", fleet_prior_weight=a)`` then mixes its log-odds with each environment's
(``bench.ycor_learning.pu_scores``). The prior never sees the split it is scored on.
"""
from __future__ import annotations

import numpy as np

from bench.ycor_clustering import FrameSet


def honest_samples(fs: FrameSet, st, seed: int = 0) -> tuple[np.ndarray, np.ndarray, list]:
    """``(X (n, D'), labels (n,) 1 / 0 / -1 unlabelled, blocks)``: every frame's robot labels and
    its unlabelled near-field superpixels, in the learner's features of ``st``."""
    from bench.ycor_learning import labelled_samples, learner_features, unlabelled_near_field

    hist, blocks = learner_features(fs, st)
    rng = np.random.default_rng(seed)
    X, y = [], []
    for f in np.unique(fs.frame):  # in id order, as the blocks run
        rows = np.flatnonzero(fs.frame == f)
        got, labels, _ = labelled_samples(fs, rows, rng, st)
        unl = unlabelled_near_field(fs, rows, got)
        X += [hist[got], hist[unl]]
        y += [labels, np.full(unl.size, -1, np.int64)]
    return np.concatenate(X), np.concatenate(y), blocks


def fleet_prior(fs: FrameSet, st):
    """``inbc.PULogistic`` fitted on :func:`honest_samples` of ``fs`` (the fleet's other split),
    with the learner settings of ``st``."""
    from inbc import PULogistic

    X, y, blocks = honest_samples(fs, st)
    return PULogistic(st.unlabelled_weight, st.pu_c, blocks=blocks).fit(X, y)
