"""The onboard Learner with ``learner.classifier = "pu"``: it learns from its labelled samples and
the unlabelled near-field superpixels it observed within its memory, and forgets both."""
from __future__ import annotations

import numpy as np
import pytest

from onboard.config.vehicle import LearnerSection
from onboard.core.learner import KnnPUStrategy, Learner
from perception.memory import LabelledSample

BLOCKS = {"a": slice(0, 4), "b": slice(4, 8)}
TRAIL = [0.7, 0.1, 0.1, 0.1, 0.4, 0.3, 0.2, 0.1]
GRASS = [0.1, 0.7, 0.1, 0.1, 0.1, 0.2, 0.3, 0.4]


def _hist(rng, centre, n):
    c = np.asarray(centre)
    return np.concatenate([rng.dirichlet(50 * c[:4], n), rng.dirichlet(50 * c[4:], n)], 1)


def _settings(**kw) -> LearnerSection:
    return LearnerSection(alpha=1.0, k=5, prior_weight=10.0, **kw)


def _learner(kind: str) -> Learner:
    return Learner("5s", 5.0, _settings(classifier=kind, representation="mean", pu_refit_s=0.0, knn_refit_s=0.0),
                   blocks=BLOCKS)


def test_pu_learner_ranks_footprint_like_ground_above_the_rest_of_the_near_field():
    rng = np.random.default_rng(0)
    lr = _learner("pu")
    foot = _hist(rng, TRAIL, 40)
    lr.learn([LabelledSample(h, 1, 0.0, 0) for h in foot[:20]], foot[:20, :3])
    np.testing.assert_array_equal(lr.p_traversable(foot[:3]), 0.5)  # footprint only: nothing to rank against
    lr.observe(0.0, np.r_[_hist(rng, TRAIL, 20), _hist(rng, GRASS, 20)])
    np.testing.assert_array_equal(lr.p_traversable(foot[:3]), 0.5)  # observing alone does not refit
    lr.learn([LabelledSample(h, 1, 0.1, 1) for h in foot[20:]], foot[20:, :3])  # new labels: refit with all
    p_trail, p_grass = lr.p_traversable(_hist(rng, TRAIL, 20)), lr.p_traversable(_hist(rng, GRASS, 20))
    assert p_trail.min() > p_grass.max()
    # the knn learner ignores what it observes
    knn = _learner("knn")
    knn.observe(0.0, _hist(rng, GRASS, 5))
    assert knn._unlabelled == []


def test_pu_learner_forgets_unlabelled_frames_with_its_memory():
    rng = np.random.default_rng(1)
    lr = _learner("pu")
    lr.observe(0.0, _hist(rng, GRASS, 10))
    lr.observe(4.0, _hist(rng, GRASS, 10))
    lr.expire(7.0)  # the frame at t = 0 left the 5 s memory
    assert [t for t, _ in lr._unlabelled] == [4.0]


@pytest.mark.parametrize("line", ['classifier = "svm"', "pu_c = 0.0", "unlabelled_weight = -1.0"])
def test_config_rejects_a_bad_classifier_setting_naming_the_key(tmp_path, line):
    from onboard.config.vehicle import ConfigError, load_config

    path = tmp_path / "v.toml"
    path.write_text(f"[learner]\n{line}\n")
    with pytest.raises(ConfigError, match="learner." + line.split()[0]):
        load_config(path)
    path.write_text('[learner]\nclassifier = "pu"\n')
    assert load_config(path).learner.classifier == "pu"


def test_pu_learner_refits_at_most_every_pu_refit_s_of_message_time():
    rng = np.random.default_rng(2)
    lr = Learner("5s", 5.0, _settings(classifier="pu", pu_refit_s=0.5), blocks=BLOCKS)
    foot = _hist(rng, TRAIL, 60)
    lr.expire(0.0)
    lr.observe(0.0, np.r_[_hist(rng, TRAIL, 20), _hist(rng, GRASS, 20)])
    lr.learn([LabelledSample(h, 1, 0.0, 0) for h in foot[:20]], foot[:20, :3])
    first = lr.classifier()
    assert first is not None and lr.classifier() is first
    lr.expire(0.3)  # new labels 0.3 s later: the fit of t = 0 is kept
    lr.learn([LabelledSample(h, 1, 0.3, 1) for h in foot[20:40]], foot[20:40, :3])
    assert lr.classifier() is first
    lr.expire(0.6)  # 0.6 s after the last fit: refitted, on every sample held
    second = lr.classifier()
    assert second is not first
    lr.expire(0.7)  # nothing new since: kept
    assert lr.classifier() is second


def test_pu_unlabelled_rows_are_evenly_spaced_over_the_frames_observed():
    rng = np.random.default_rng(3)
    frames = [_hist(rng, GRASS, n) for n in (7, 0, 13, 5)]
    joined = np.concatenate([h for h in frames if len(h)])

    def learner(cap: int) -> Learner:
        lr = Learner("5s", 5.0, _settings(classifier="pu", max_references=cap, pu_refit_s=0.0), blocks=BLOCKS)
        foot = _hist(rng, TRAIL, 2)
        lr.learn([LabelledSample(h, 1, 3.0, 3) for h in foot], foot[:, :3])  # labels from the last frame
        for t, h in enumerate(frames):
            lr.observe(float(t), h)
        return lr

    np.testing.assert_array_equal(learner(10).unlabelled_rows(8),
                                  joined[np.linspace(0, len(joined) - 1, 10).astype(np.int64)])
    np.testing.assert_array_equal(learner(100).unlabelled_rows(8), joined)


def test_the_unlabelled_rows_stop_at_the_newest_frame_that_gave_labels():
    """While labelling is paused (no labelled sample from a frame after t = 1), the frames seen
    since do not enter as unlabelled: the PU learner contrasts the footprint with the ground of
    the frames its labels came from, not with a terrain the robot has not driven on yet."""
    rng = np.random.default_rng(6)
    lr = Learner("5s", 5.0, _settings(classifier="pu", pu_refit_s=0.0), blocks=BLOCKS)
    assert len(lr.unlabelled_rows(8)) == 0
    seen = [_hist(rng, GRASS, 4) for _ in range(4)]
    for t, h in enumerate(seen):
        lr.observe(float(t), h)
    assert len(lr.unlabelled_rows(8)) == 0  # no labels yet: nothing to contrast with
    foot = _hist(rng, TRAIL, 3)
    lr.learn([LabelledSample(h, 1, 1.0, 1) for h in foot], foot[:, :3])
    np.testing.assert_array_equal(lr.unlabelled_rows(8), np.concatenate(seen[:2]))


def test_the_knn_pu_learner_weighs_the_knn_and_pu_log_odds():
    """``learner.classifier = "knn_pu"``: each p's log-odds are ``knn_weight`` the kNN's and the
    rest the PU learner's, fitted on the same samples and unlabelled superpixels; the kNN's expiry
    rule holds (a sample leaving makes it stale)."""
    from scipy.special import logit

    rng = np.random.default_rng(3)
    foot, veg = _hist(rng, TRAIL, 30), _hist(rng, GRASS, 10)
    near = np.r_[_hist(rng, TRAIL, 10), _hist(rng, GRASS, 20)]
    query = np.r_[_hist(rng, TRAIL, 10), _hist(rng, GRASS, 10)]
    p = {}
    for kind, w in (("knn", 0.5), ("pu", 0.5), ("knn_pu", 0.25), ("knn_pu", 1.0)):
        lr = Learner("5s", 5.0, _settings(classifier=kind, knn_weight=w, knn_weight_gain=0.0, representation="mean",
                                          pu_refit_s=0.0, knn_refit_s=0.0), blocks=BLOCKS)
        lr.observe(0.0, near)
        lr.learn([LabelledSample(h, 1, 0.0, 0) for h in foot] + [LabelledSample(h, 0, 0.0, 0) for h in veg],
                 np.r_[foot, veg][:, :3])
        p[kind, w] = lr.p_traversable(query)
    clip = lambda q: np.clip(q, 1e-4, 1 - 1e-4)
    np.testing.assert_allclose(logit(p["knn_pu", 0.25]),
                               0.25 * logit(clip(p["knn", 0.5])) + 0.75 * logit(clip(p["pu", 0.5])), atol=1e-9)
    np.testing.assert_allclose(p["knn_pu", 1.0], clip(p["knn", 0.5]), atol=1e-12)
    assert p["knn_pu", 0.25][:10].min() > p["knn_pu", 0.25][10:].max()


def test_the_adaptive_knn_pu_learner_weighs_by_the_near_field_that_looks_like_the_footprint():
    """``learner.knn_weight_gain`` > 0: at each refit the kNN's weight is the gain times the share
    of the unlabelled near field that looks like the footprint, clipped; on a wide road (the near
    field like the footprint) it leans on the kNN, beside brush on the PU learner."""
    from scipy.special import logit

    from inbc.blend import adaptive_knn_weight, footprint_look_alike_share

    rng = np.random.default_rng(4)
    foot, veg = _hist(rng, TRAIL, 30), _hist(rng, GRASS, 10)
    query = np.r_[_hist(rng, TRAIL, 10), _hist(rng, GRASS, 10)]
    weights = {}
    for ground, near in (("road", np.r_[_hist(rng, TRAIL, 25), _hist(rng, GRASS, 5)]),
                         ("brush", np.r_[_hist(rng, TRAIL, 3), _hist(rng, GRASS, 27)])):
        p = {}
        for kind, gain in (("knn", 0.0), ("pu", 0.0), ("knn_pu", 2.0)):
            lr = Learner("5s", 5.0, _settings(classifier=kind, knn_weight_gain=gain, representation="mean",
                                              pu_refit_s=0.0, knn_refit_s=0.0), blocks=BLOCKS)
            lr.observe(0.0, near)
            lr.learn([LabelledSample(h, 1, 0.0, 0) for h in foot] + [LabelledSample(h, 0, 0.0, 0) for h in veg],
                     np.r_[foot, veg][:, :3])
            p[kind] = lr.p_traversable(query)
        w = lr.strategy.weight
        share = footprint_look_alike_share(foot, near, list(BLOCKS.values()))
        assert w == adaptive_knn_weight(share, 2.0, 0.5)
        clip = lambda q: np.clip(q, 1e-4, 1 - 1e-4)
        np.testing.assert_allclose(logit(p["knn_pu"]), w * logit(clip(p["knn"])) + (1 - w) * logit(clip(p["pu"])),
                                   atol=1e-9)
        weights[ground] = w
    assert weights["road"] > 0.8 and weights["brush"] < 0.4


def test_the_default_learner_is_the_adaptive_knn_pu_blend():
    """One default learner: the kNN and the PU learner in log-odds, the kNN's weight from the ground."""
    s = LearnerSection()
    assert (s.classifier, s.knn_weight_gain) == ("knn_pu", 3.0)
    assert isinstance(Learner("5s", 5.0, s, blocks=BLOCKS).strategy, KnnPUStrategy)


def test_the_knn_pu_blend_keeps_its_pu_learner_and_weight_between_pu_refits():
    """The blend is rebuilt at the kNN's period (0.25 s here) with the kNN refitted each time; its
    PU learner and the adaptive weight, which both look at the unlabelled rows, are refitted at
    most every ``pu_refit_s`` (0.5 s), as the PU learner alone is; a load starts afresh."""
    rng = np.random.default_rng(5)
    lr = Learner("5s", 5.0, _settings(classifier="knn_pu", knn_weight_gain=3.0, representation="mean",
                                      knn_refit_s=0.25, pu_refit_s=0.5), blocks=BLOCKS)
    fits = []
    for i in range(5):  # 4 Hz: a labelled frame every 0.25 s
        t = 0.25 * i
        lr.expire(t)
        lr.observe(t, np.r_[_hist(rng, TRAIL, 5 + 5 * i), _hist(rng, GRASS, 20)])
        foot, veg = _hist(rng, TRAIL, 10), _hist(rng, GRASS, 3)
        lr.learn([LabelledSample(h, 1, t, i) for h in foot] + [LabelledSample(h, 0, t, i) for h in veg],
                 np.r_[foot, veg][:, :3])
        clf = lr.classifier()
        fits.append((clf.estimators[0], clf.estimators[1], clf.weights[0]))
    knns, pus, weights = zip(*fits)
    assert len({id(k) for k in knns}) == 5  # the kNN at every frame
    assert [pus[i] is pus[i - 1] for i in range(1, 5)] == [True, False, True, False]  # the PU at 0, 0.5, 1.0 s
    assert weights[1] == weights[0] and weights[3] == weights[2] and weights[2] != weights[0]
    # the unlabelled rows are gathered only for a fit that refits the PU learner
    assert not lr.strategy.wants_unlabelled(1.25) and lr.strategy.wants_unlabelled(1.5)
    assert lr.strategy.wants_unlabelled(None) and lr.strategy.wants_unlabelled(0.5)  # none given; time ran back
    lr.restore(lr.model, [], np.zeros(0, np.int64))  # a load: nothing is kept
    assert lr.classifier().estimators[1] is not pus[-1]


def test_the_learners_inbc_takes_its_split_growth_from_the_config():
    """``learner.split_growth`` is INBC's: how much a cluster grows before its next split test."""
    lr = Learner("5s", 5.0, _settings(split_growth=1.0), blocks=BLOCKS)
    assert lr.model.split_growth == 1.0
    assert Learner("5s", 5.0, _settings(), blocks=BLOCKS).model.split_growth == 0.25
