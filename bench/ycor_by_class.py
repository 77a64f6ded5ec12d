"""Where the near-field shortfall lies: the YCOR near field scored with classes left out, and the
classes of the robot's footprint samples.

The robot's positives are the ground it drives on. Where its footprint never crosses grass, it has
no evidence that grass is traversable; and low vegetation (non-traversable) borders the trail it
drives. :func:`by_class` scores the same p with grass left out (trail against every
non-traversable class) and with grass and low vegetation left out (trail against obstacles and high
vegetation); :func:`footprint_classes` counts the classes under the footprint samples.
"""
from __future__ import annotations

import numpy as np

from bench.ycor_scoring import NEAR_FIELD_ROW, SKY, metrics

GRASS, LOW_VEGETATION = 2, 6  # datasets.ycor classes
LEFT_OUT = {"near field": (), "near field, no grass": (GRASS,),
            "near field, no grass or low vegetation": (GRASS, LOW_VEGETATION)}


def by_class(scored: dict[str, np.ndarray]) -> dict[str, dict]:
    """``{scope: metrics}`` of ``scored`` (``p``, ``y``, ``cls``, ``row`` of
    ``bench.ycor_learning.evaluate``) in the near field with the classes of ``LEFT_OUT`` out."""
    near = (scored["row"] >= NEAR_FIELD_ROW) & (scored["cls"] != SKY)
    return {name: metrics(scored["p"][m], scored["y"][m])
            for name, out in LEFT_OUT.items() for m in [near & ~np.isin(scored["cls"], out)]}


def footprint_classes(fs, st, seed: int = 0) -> dict[str, float]:
    """Share of each ground-truth class among the footprint samples of every frame of ``fs``
    (``{class name: share}``; the ground truth only counts, it chooses nothing)."""
    from bench.ycor_learning import labelled_samples
    from datasets.ycor import YCOR_CLASSES

    rng = np.random.default_rng(seed)
    counts = np.zeros(len(YCOR_CLASSES), np.int64)
    for f in np.unique(fs.frame):
        rows = np.flatnonzero(fs.frame == f)
        got, labels, source = labelled_samples(fs, rows, rng, st)
        np.add.at(counts, fs.gt[got[source == 0]], 1)
    total = max(int(counts.sum()), 1)
    return {c.name: float(counts[c.index] / total) for c in YCOR_CLASSES if counts[c.index]}
