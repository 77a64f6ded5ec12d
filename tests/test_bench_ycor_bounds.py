"""The supervised-bound benchmark's pieces: its extra feature blocks and its leave-one-group-out fit."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from bench.ycor_bounds import leave_one_group_out, richer_blocks


def test_richer_blocks_are_histograms_and_see_contrast():
    rng = np.random.default_rng(0)
    rgb = np.full((64, 64, 3), 120, np.uint8)
    rgb[:, 32:] = rng.integers(0, 256, (64, 32, 3), dtype=np.uint8)  # flat left, noisy right
    labels = np.zeros((64, 64), np.int64)
    labels[:, 32:] = 1
    hist = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    blocks = richer_blocks(rgb, labels, hist)
    for name in ("grad", "orient", "lbp2", "lbp4", "lab"):
        assert blocks[name].shape[0] == 2
        np.testing.assert_allclose(blocks[name].sum(1), 1.0, rtol=1e-6, err_msg=name)
    # the flat half has (almost) no gradient, the noisy half mostly strong gradients
    assert blocks["grad"][0, 0] > 0.9 and blocks["grad"][1, 4:].sum() > 0.8
    # moments: the flat half's mean is 120/255 with no spread
    np.testing.assert_allclose(blocks["moments"][0, :3], 120 / 255, atol=1e-6)
    assert blocks["moments"][0, 4:].max() < 1e-6 < blocks["moments"][1, 4:].min()
    # the context of each half is the other half's histogram
    np.testing.assert_allclose(blocks["context"], hist[::-1])


def test_leave_one_group_out_never_sees_the_scored_group():
    rng = np.random.default_rng(1)
    n = 600
    groups = np.repeat(np.arange(3), n // 3)
    y = rng.integers(0, 2, n)
    informative = np.c_[y + 0.3 * rng.standard_normal(n)]
    p = leave_one_group_out(informative, y, groups, train_cap=10_000)
    assert roc_auc_score(y, p) > 0.95
    # a per-row id memorised by the model is useless out of group: chance level
    noise = np.c_[rng.standard_normal(n)]
    assert roc_auc_score(y, leave_one_group_out(noise, y, groups, train_cap=10_000)) < 0.6


def test_leave_one_group_out_skips_ignored_rows_and_predicts_classes():
    rng = np.random.default_rng(2)
    y = np.repeat([0, 1, 2], 100)
    y[::10] = -1  # ignored
    X = np.c_[np.repeat([0.0, 10.0, 20.0], 100) + rng.standard_normal(300)]
    groups = np.tile(np.arange(2), 150)
    pred = leave_one_group_out(X, y, groups, train_cap=100)  # < the 135 rows a fold has
    assert np.all(pred[y < 0] == -1)
    assert (pred[y >= 0] == y[y >= 0]).mean() > 0.95
    with pytest.raises(ValueError):
        leave_one_group_out(X[:, :0], y, groups, train_cap=50)


def test_bound_metrics_score_each_block_and_leave_unpredicted_scopes_none(monkeypatch):
    from types import SimpleNamespace

    import bench.ycor_bounds as B

    # two blocks of two frames; every superpixel trail (1, traversable) or low vegetation (6, not)
    frame = np.repeat([0, 1, 2, 3], 4)
    gt = np.tile([1, 1, 6, 6], 4)
    row = np.tile([0.6, 0.7, 0.8, 0.9], 4)
    row[:2] = 0.1  # two far-field superpixels in the first frame
    fs = SimpleNamespace(split="x", frame=frame, gt=gt, centroid=np.c_[np.zeros(16), row * 100],
                         resolution=(100, 100))
    right = np.where(gt == 1, 0.9, 0.1)
    wrong_in_b = right.copy()
    wrong_in_b[8:] = 1 - right[8:]  # the second block ranked backwards
    near_only = np.where(row >= 0.5, wrong_in_b, np.nan)
    monkeypatch.setattr(B, "block_frames", lambda split: {"a": [0, 1], "b": [2, 3]})
    monkeypatch.setattr(
        B, "bound_predictions", lambda fs, cap: {"everywhere": wrong_in_b, "near field only": near_only}
    )
    got = B.bound_metrics(fs)
    for name in ("everywhere", "near field only"):
        r = got[name]
        assert r["blocks"]["a"]["near_field"]["auc"] == 1.0 and r["blocks"]["b"]["near_field"]["auc"] == 0.0
        assert r["near_field"]["min_block_auc"] == 0.0 and r["near_field"]["mean_block_auc"] == 0.5
    assert got["everywhere"]["all"]["n"] == 16
    # the near-field variant predicts nothing above the near field: its whole-frame scopes are None
    assert got["near field only"]["all"] is None and got["near field only"]["blocks"]["a"]["all"] is None


def test_block_comparison_table_sets_each_block_beside_the_references():
    from bench.ycor_selfsupervised import block_comparison_table

    def scoped(auc):
        return {"near_field": {"auc": auc, "tpr_at_8fpr": 0.5, "n": 10}}

    learner = {"blocks": {"a": scoped(0.9), "b": scoped(0.6)},
               "all": {"near_field": {"auc": 0.8, "min_block_auc": 0.6}}}
    bound = {**scoped(0.87), "blocks": {"a": scoped(0.95), "b": scoped(0.63)}}
    bound["near_field"]["min_block_auc"] = 0.63
    from bench.ycor_learning import DEFAULT_NAME

    cmp = {"rows": {DEFAULT_NAME: learner},
           "references": {"GBDT, near-field labels, hist + row": bound}}
    lines = block_comparison_table(cmp).splitlines()
    assert DEFAULT_NAME in lines[0] and "GBDT, near-field labels, hist + row" in lines[0]
    assert "kNN, the earlier defaults" not in lines[0]  # a column that did not run is left out
    cells = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in lines[2:]}
    assert cells["a"] == ["0.900", "0.950"] and cells["b"] == ["0.600", "0.630"]
    assert cells["lowest"] == ["0.600", "0.630"]
