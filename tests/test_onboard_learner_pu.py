"""The onboard Learner with ``learner.classifier = "pu"``: it learns from its labelled samples and
the unlabelled near-field superpixels it observed within its memory, and forgets both."""
from __future__ import annotations

import numpy as np
import pytest

from onboard.learner import Learner
from perception.memory import LabelledSample

BLOCKS = {"a": slice(0, 4), "b": slice(4, 8)}
TRAIL = [0.7, 0.1, 0.1, 0.1, 0.4, 0.3, 0.2, 0.1]
GRASS = [0.1, 0.7, 0.1, 0.1, 0.1, 0.2, 0.3, 0.4]


def _hist(rng, centre, n):
    c = np.asarray(centre)
    return np.concatenate([rng.dirichlet(50 * c[:4], n), rng.dirichlet(50 * c[4:], n)], 1)


def _learner(kind: str) -> Learner:
    return Learner("5s", 5.0, alpha=1.0, k=5, prior_weight=10.0, blocks=BLOCKS, classifier=kind)


def test_pu_learner_ranks_footprint_like_ground_above_the_rest_of_the_near_field():
    rng = np.random.default_rng(0)
    lr = _learner("pu")
    foot = _hist(rng, TRAIL, 40)
    lr.learn([LabelledSample(h, 1, 0.0, 0) for h in foot[:20]], foot[:20, :3])
    np.testing.assert_array_equal(lr.predict_proba(foot[:3]), 0.5)  # footprint only: nothing to rank against
    lr.observe(0.0, np.r_[_hist(rng, TRAIL, 20), _hist(rng, GRASS, 20)])
    np.testing.assert_array_equal(lr.predict_proba(foot[:3]), 0.5)  # observing alone does not refit
    lr.learn([LabelledSample(h, 1, 0.1, 1) for h in foot[20:]], foot[20:, :3])  # new labels: refit with all
    p_trail, p_grass = lr.predict_proba(_hist(rng, TRAIL, 20)), lr.predict_proba(_hist(rng, GRASS, 20))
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
    from onboard.config import ConfigError, load_config

    path = tmp_path / "v.toml"
    path.write_text(f"[learner]\n{line}\n")
    with pytest.raises(ConfigError, match="learner." + line.split()[0]):
        load_config(path)
    path.write_text('[learner]\nclassifier = "pu"\n')
    assert load_config(path).learner.classifier == "pu"
