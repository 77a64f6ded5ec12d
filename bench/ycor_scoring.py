"""Which superpixels a YCOR benchmark scores, and how: the scopes "all", "no sky" and "near field".

The robot decides where to drive in the near field, so that is the headline scope of every YCOR
table (DESIGN.md, "How we measure perception"):

- ``all``: every scored superpixel (void and puddle are never scored: ``datasets.ycor``);
- ``no_sky``: sky left out (an easy negative that lifts a whole-frame AUC);
- ``near_field``: centroid at or below ``NEAR_FIELD_ROW`` (0.5) of the image height, sky left out.

Scores: ROC AUC (``sklearn.metrics.roc_auc_score``, traversable = positive, one point per
superpixel) and the TPR at 8 % FPR (the highest TPR of a threshold whose FPR is at most 0.08,
``sklearn.metrics.roc_curve``).
"""
from __future__ import annotations

import numpy as np
from sklearn.metrics import roc_auc_score, roc_curve

SKY = 8  # datasets.ycor.SKY
NEAR_FIELD_ROW = 0.5  # fraction of the height (from the top) at or below which a centroid is near
FPR_OPERATING_POINT = 0.08
SCOPES = ("near_field", "no_sky", "all")  # headline first
SCOPE_TITLES = {"near_field": "near field", "no_sky": "no sky", "all": "all"}


def scope_masks(classes: np.ndarray, row: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks of the scored superpixels in each scope.

    Args:
        classes: ``(N,)`` YCOR class of each scored superpixel.
        row: ``(N,)`` the centroid's row as a fraction of the image height (0 top, 1 bottom).

    Returns:
        ``{scope: (N,) bool}`` for every name in ``SCOPES``.
    """
    classes, row = np.asarray(classes), np.asarray(row, dtype=np.float64)
    if classes.shape != row.shape or classes.ndim != 1:
        raise ValueError(f"classes {classes.shape} and row {row.shape} must be two (N,) arrays")
    if row.size and (not np.isfinite(row).all() or row.min() < 0 or row.max() > 1):
        raise ValueError("row must be fractions of the image height in [0, 1]")
    sky = classes == SKY
    return {"all": np.ones(row.shape, bool), "no_sky": ~sky, "near_field": ~sky & (row >= NEAR_FIELD_ROW)}


def tpr_at_fpr(y: np.ndarray, p: np.ndarray, fpr_max: float = FPR_OPERATING_POINT) -> float:
    """Highest true positive rate among thresholds whose false positive rate is <= ``fpr_max``."""
    fpr, tpr, _ = roc_curve(y, p)
    ok = fpr <= fpr_max + 1e-12
    return float(tpr[ok].max()) if ok.any() else 0.0


def metrics(p: np.ndarray, y: np.ndarray) -> dict:
    """``{"auc", "tpr_at_8fpr", "n", "positives"}``; AUC and TPR are None without both classes."""
    if y.size == 0 or np.unique(y).size < 2:
        return {"auc": None, "tpr_at_8fpr": None, "n": int(y.size)}
    return {"auc": float(roc_auc_score(y, p)), "tpr_at_8fpr": tpr_at_fpr(y, p), "n": int(y.size),
            "positives": int(y.sum())}


def scoped_metrics(p: np.ndarray, y: np.ndarray, classes: np.ndarray, row: np.ndarray) -> dict[str, dict]:
    """:func:`metrics` of ``p`` against ``y`` in every scope (``{scope: metrics}``)."""
    return {name: metrics(p[m], y[m]) for name, m in scope_masks(classes, row).items()}


def block_summary(blocks: dict[str, dict[str, dict]]) -> dict[str, dict]:
    """``{scope: {"mean_block_auc", "min_block_auc"}}`` over the blocks' :func:`scoped_metrics`
    (a block without both classes in a scope is left out of it; None when none has them)."""
    out = {}
    for scope in SCOPES:
        aucs = [v[scope]["auc"] for v in blocks.values() if v.get(scope) and v[scope]["auc"] is not None]
        out[scope] = {"mean_block_auc": float(np.mean(aucs)) if aucs else None,
                      "min_block_auc": float(np.min(aucs)) if aucs else None}
    return out


def per_block_metrics(p: np.ndarray, y: np.ndarray, classes: np.ndarray, row: np.ndarray,
                      blocks: np.ndarray, names: list[str]) -> dict:
    """Pooled :func:`scoped_metrics` with each scope's block mean and minimum, and ``"blocks"``:
    ``{name: scoped_metrics}`` of the superpixels whose ``blocks`` index is that name's position."""
    p, y, classes, row, blocks = (np.asarray(a) for a in (p, y, classes, row, blocks))
    per = {name: scoped_metrics(p[blocks == b], y[blocks == b], classes[blocks == b], row[blocks == b])
           for b, name in enumerate(names)}
    out = scoped_metrics(p, y, classes, row)
    for scope, summary in block_summary(per).items():
        out[scope].update(summary)
    out["blocks"] = per
    return out


def image_row_baseline(row: np.ndarray) -> np.ndarray:
    """The no-learning reference: lower in the image = more traversable (``p = row``)."""
    return np.asarray(row, dtype=np.float64)
