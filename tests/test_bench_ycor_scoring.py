"""The YCOR scoring scopes: which superpixels "all", "no sky" and "near field" score."""
from __future__ import annotations

import numpy as np
import pytest

from bench.ycor_scoring import (
    NEAR_FIELD_ROW,
    SKY,
    block_summary,
    image_row_baseline,
    metrics,
    per_block_metrics,
    scope_masks,
    scoped_metrics,
    tpr_at_fpr,
)


def test_near_field_is_the_lower_half_without_sky():
    classes = np.array([1, 1, SKY, 6, SKY, 2])
    row = np.array([0.1, NEAR_FIELD_ROW, 0.9, 0.7, 0.2, 0.49])
    m = scope_masks(classes, row)
    assert m["all"].all()
    np.testing.assert_array_equal(m["no_sky"], [True, True, False, True, False, True])
    # the boundary row counts as near; sky low in the image (a reflection) never does
    np.testing.assert_array_equal(m["near_field"], [False, True, False, True, False, False])


def test_scope_masks_reject_bad_input():
    with pytest.raises(ValueError, match="row"):
        scope_masks(np.array([1]), np.array([1.5]))
    with pytest.raises(ValueError, match="classes"):
        scope_masks(np.array([1, 2]), np.array([0.5]))


def test_scoped_metrics_see_what_only_the_near_field_shows():
    # the top half is easy (sky vs trail ranked right), the near field is ranked backwards
    classes = np.array([SKY, SKY, 1, 1, 1, 1, 6, 6])
    row = np.array([0.1, 0.2, 0.3, 0.4, 0.6, 0.7, 0.8, 0.9])
    y = np.array([0, 0, 1, 1, 1, 1, 0, 0])
    p = np.array([0.0, 0.0, 0.9, 0.9, 0.2, 0.2, 0.8, 0.8])
    r = scoped_metrics(p, y, classes, row)
    assert r["near_field"]["auc"] == 0.0 and r["near_field"]["n"] == 4
    assert r["all"]["auc"] > r["near_field"]["auc"]
    assert metrics(p[:2], y[:2])["auc"] is None  # one class only: no AUC


def test_tpr_at_fpr_and_the_row_baseline():
    y = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    p = np.array([0.1, 0.2, 0.3, 0.9, 0.4, 0.5, 0.6, 0.95])
    assert tpr_at_fpr(y, p, 0.0) == 0.25  # only the 0.95 positive above every negative
    assert tpr_at_fpr(y, p, 0.25) == 1.0
    row = np.array([0.2, 0.9])
    np.testing.assert_array_equal(image_row_baseline(row), row)


def test_per_block_metrics_report_the_worst_block_that_pooling_hides():
    # block 0 is ranked right, block 1 backwards; pooled, block 0's many superpixels dominate
    row = np.full(12, 0.8)
    classes = np.ones(12, np.int64)
    y = np.array([1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 0, 0])
    p = np.array([0.9, 0.8, 0.9, 0.8, 0.1, 0.2, 0.1, 0.2, 0.3, 0.3, 0.7, 0.7])
    blocks = np.array([0] * 8 + [1] * 4)
    r = per_block_metrics(p, y, classes, row, blocks, ["a", "b"])
    assert r["blocks"]["a"]["near_field"]["auc"] == 1.0 and r["blocks"]["b"]["near_field"]["auc"] == 0.0
    assert r["near_field"]["min_block_auc"] == 0.0 and r["near_field"]["mean_block_auc"] == 0.5
    assert r["near_field"]["auc"] > 0.5 and r["near_field"]["n"] == 12


def test_block_summary_leaves_out_blocks_without_both_classes():
    one_class = scoped_metrics(np.array([0.5, 0.6]), np.array([1, 1]), np.array([1, 1]), np.array([0.8, 0.9]))
    ranked = scoped_metrics(np.array([0.1, 0.9]), np.array([0, 1]), np.array([1, 1]), np.array([0.8, 0.9]))
    s = block_summary({"one class": one_class, "ranked": ranked})
    assert s["near_field"] == {"mean_block_auc": 1.0, "min_block_auc": 1.0}
    assert block_summary({"one class": one_class})["near_field"]["min_block_auc"] is None
