"""The YCOR benchmark spreads the learner's scores over each frame's look-alike superpixels
(``Settings.spreading``) before the horizon prior and the smoothing."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.ycor_clustering import FrameSet
from bench.ycor_learning import Settings, run_environment
from datasets.ycor import traversability_table
from inbc.pu_classifier import hellinger_embedding
from perception.feature_spreading import look_alike_graph, spread_scores, spreading_solver

N = 10  # a 10 x 10 grid of superpixels per frame on a 400 x 400 image


def _frames(n_frames: int = 3) -> FrameSet:
    """Trail (1) on the left half, low vegetation (6) on the right, with noisy histograms that
    differ between the two."""
    rng = np.random.default_rng(0)
    yy, xx = np.divmod(np.arange(N * N), N)
    gt_one = np.where(xx < N // 2, 1, 6)
    cen_one = np.c_[xx * 40 + 20.0, yy * 40 + 20.0].astype(np.float32)
    y, x = cen_one[:, 1] / 400, cen_one[:, 0] / 400
    foot_one = ((y >= 0.72) & (y < 0.90) & (np.abs(x - 0.3) < 0.12)).astype(np.float32)  # on the trail
    gt = np.tile(gt_one, n_frames)
    S = gt.size
    base = np.where((gt == 1)[:, None], [4.0, 1, 1, 1, 1, 3, 1, 1], [1.0, 1, 4, 1, 1, 1, 3, 1])
    hist = (base + rng.gamma(2.0, 0.6, (S, 8))).astype(np.float32)
    counts = np.zeros((S, 9), np.int32)
    counts[np.arange(S), gt] = 100
    return FrameSet(size=40, resolution=(400, 400), frame=np.repeat(np.arange(n_frames), N * N), hist=hist,
                    block_slices=[(0, 4), (4, 8)], gt=gt, class_counts=counts, pixels=np.full(S, 100),
                    centroid=np.tile(cen_one, (n_frames, 1)), footprint=np.tile(foot_one, n_frames),
                    band=np.zeros(S, np.float32))


def test_the_learner_scores_spread_over_each_frames_look_alikes():
    fs = _frames()
    trav = traversability_table().astype(np.int64)
    plain = Settings(n_components=0, position_bins=0, horizon=0.0, horizon_prior=1.0, smoothing=0.0, spreading=0.0)
    spread = replace(plain, spreading=0.9, spreading_k=5)
    a = run_environment(fs, [0, 1, 2], trav, plain, seed=0)
    b = run_environment(fs, [0, 1, 2], trav, spread, seed=0)
    expected = []
    for f in (1, 2):  # frame 0 is learned from, not scored
        rows = np.flatnonzero(fs.frame == f)
        graph = look_alike_graph(hellinger_embedding(fs.hist[rows], fs.block_slices), 5)
        expected.append(spread_scores(a["p"][(f - 1) * N * N : f * N * N], spreading_solver(graph, 0.9), 0.5))
    np.testing.assert_allclose(b["p"], np.concatenate(expected), rtol=1e-12)
    assert np.abs(b["p"] - a["p"]).max() > 1e-2
    assert Settings().spreading > 0 and "+spread a=0.9 k=5" in spread.tag() and "+spread" not in plain.tag()
