"""The long-term memory (onboard.core.fleet_prior): a frozen fleet prior answers where the memory window
has no evidence, gives way to the window's evidence, is never updated or forgotten, and loads
from a model file with the checks of any model."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drivers.messages import CameraFrame, DeviceStatus, LinkState
from inbc import BhattacharyyaKNN, p_traversable
from inbc.model_file import ModelFileError, save
from onboard.config.vehicle import Config, config_from_dict
from onboard.core.fleet_prior import FleetPrior, knn_vote
from onboard.core.frames import FrameResult
from onboard.core.persistence import load_fleet_prior, load_model, save_model
from onboard.core.pipeline import Pipeline
from onboard.simulation.drive import build_scene, direct_drive
from perception.feature_spreading import spread_scores
from perception.smoothing import smooth_probabilities, superpixel_adjacency

BLOCKS = [slice(0, 4), slice(4, 8)]


def _hist(rng, n: int, peak: int) -> np.ndarray:
    """``(n, 8)`` histograms normalised per 4-bin block, both blocks peaked at bin ``peak``."""
    h = rng.random((n, 8)) * 0.2
    h[:, peak] += 3.0
    h[:, 4 + peak] += 3.0
    return h / np.concatenate([h[:, :4].sum(1, keepdims=True)] * 4 + [h[:, 4:].sum(1, keepdims=True)] * 4, 1)


def _knn(X, y) -> BhattacharyyaKNN:
    return BhattacharyyaKNN(k=3, weights="distance", prior_weight=1.0, blocks=BLOCKS).fit(X, y)


def test_knn_vote_is_predict_proba_with_the_nearest_distance() -> None:
    rng = np.random.default_rng(0)
    X, q = np.concatenate([_hist(rng, 20, 0), _hist(rng, 20, 2)]), _hist(rng, 15, 1)
    clf = _knn(X, np.repeat([1, 0], 20))
    p, nearest = knn_vote(clf, q)
    np.testing.assert_allclose(p, p_traversable(clf, q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(nearest, clf.kneighbors(q)[0][:, 0].double().numpy())


def test_the_rule_prior_when_the_window_is_empty_or_far_window_when_it_has_evidence() -> None:
    rng = np.random.default_rng(1)
    terrain_a, terrain_b = _hist(rng, 30, 0), _hist(rng, 30, 2)
    # the fleet saw terrain A traversable and B not
    prior = FleetPrior(_knn(np.concatenate([terrain_a, terrain_b]), np.repeat([1, 0], 30)), margin=0.05)
    qa, qb = _hist(rng, 10, 0), _hist(rng, 10, 2)
    q = np.concatenate([qa, qb])
    p_empty = prior.p_traversable(q, None)
    assert prior.last_share_ == 1.0 and np.all(p_empty[:10] > 0.8) and np.all(p_empty[10:] < 0.2)
    # the window knows only terrain A, and has learned it is NOT traversable here
    window = _knn(_hist(rng, 30, 0), np.zeros(30, np.int64))
    p = prior.p_traversable(q, window)
    np.testing.assert_array_equal(p[:10], knn_vote(window, qa)[0])  # A: the window's evidence wins
    assert np.all(p[:10] < 0.2)
    np.testing.assert_array_equal(p[10:], knn_vote(prior.knn, qb)[0])  # B: far from the window, the prior
    assert prior.last_share_ == 0.5
    # margin inf: the prior only when the window is empty
    never = FleetPrior(prior.knn, margin=math.inf)
    np.testing.assert_array_equal(never.p_traversable(q, window), knn_vote(window, q)[0])
    with pytest.raises(ValueError, match="margin"):
        FleetPrior(prior.knn, margin=float("nan"))


def test_with_the_knn_pu_blend_the_rule_reads_the_blends_knn_and_answers_with_the_blend() -> None:
    """The default learner (the kNN and the PU learner in log-odds): where the blend's kNN has
    evidence the blend answers, exactly its ``predict_proba``; far from it, the prior."""
    from inbc import PULogistic
    from inbc.blend import LogOddsBlend

    rng = np.random.default_rng(2)
    prior = FleetPrior(_knn(np.concatenate([_hist(rng, 30, 0), _hist(rng, 30, 2)]), np.repeat([1, 0], 30)),
                       margin=0.05)
    X = np.concatenate([_hist(rng, 20, 0), _hist(rng, 20, 1), _hist(rng, 20, 3)])
    y = np.r_[np.zeros(20, np.int64), np.ones(20, np.int64), np.full(20, -1)]
    knn = _knn(X[:40], y[:40])
    blend = LogOddsBlend([knn, PULogistic(0.5, 0.1, blocks=BLOCKS).fit(X, y)], [0.7, 0.3])
    qa, qb = _hist(rng, 10, 0), _hist(rng, 10, 2)  # A: the window's; B: only the prior's
    p = prior.p_traversable(np.concatenate([qa, qb]), blend)
    np.testing.assert_allclose(p[:10], p_traversable(blend, qa), rtol=0, atol=1e-12)
    assert np.all(p[:10] < 0.5)  # the window learned A is not traversable, whatever the fleet saw
    np.testing.assert_array_equal(p[10:], knn_vote(prior.knn, qb)[0])
    assert prior.last_share_ == 0.5


ENV_M = 12.0


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": ENV_M, "camera_fps": 2.0}, camera={"fps": 2.0})


@pytest.fixture(scope="module")
def drive(config, shared_data, tmp_path_factory):
    """The first 20 s of a drive: the pipeline, its frames, its saved model file."""
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    pipe = Pipeline(config, scene.camera)
    messages = list(direct_drive(scene, config, t_end=20.0))
    for msg in messages:
        pipe.feed(msg)
    path = save_model(pipe, tmp_path_factory.mktemp("fleet") / "model.safetensors")
    return scene, pipe, messages, path


def _later(messages, dt: float):
    return [dataclasses.replace(m, t_host=m.t_host + dt) for m in messages if hasattr(m, "t_host")]


def _frames(results):
    return [r for r in results if isinstance(r, FrameResult)]


def test_an_empty_robot_with_the_prior_answers_from_the_first_frame(drive, config) -> None:
    scene, trained, messages, path = drive
    frame = next(m for m in messages if isinstance(m, CameraFrame))
    plain = Pipeline(config, scene.camera)
    (out,) = plain.feed(frame)
    assert np.isnan(out.p["100s"]).all()  # no memory, no answer
    fresh = Pipeline(config.replace(learner={"fleet_prior": str(path)}), scene.camera)  # the key loads it
    assert all(len(lr.memory) == 0 for lr in fresh.learners)  # the prior does not fill the memory
    (out,) = fresh.feed(frame)
    feats = fresh.features(frame.image, out.segments)
    hist = feats.hist
    adjacency = superpixel_adjacency(out.segments, len(hist))
    for lr in fresh.learners:
        assert lr.prior.last_share_ == 1.0
        spread = spread_scores(p_traversable(lr.prior.knn, hist), fresh.look_alikes(feats),
                               config.perception.spreading_weight)
        expected = smooth_probabilities(spread, adjacency, config.perception.smoothing)
        np.testing.assert_allclose(out.p[lr.name], expected)


def test_the_memory_forgets_the_loaded_model_the_prior_is_never_updated_or_forgotten(drive, config) -> None:
    scene, trained, messages, path = drive
    pipe = Pipeline(config.replace(learner={"fleet_prior": str(path)}), scene.camera)
    load_model(pipe, path)  # starts from the model, and keeps it as the prior
    priors = [lr.prior for lr in pipe.learners]
    refs = priors[0].knn.references_.clone()
    labels = priors[0].knn.reference_labels_.copy()
    assert all(p is not None and p.knn is priors[0].knn for p in priors)
    assert len(refs) == min(len(trained.learners[1].memory), config.learner.max_references)
    pipe.feed(DeviceStatus(t_host=1000.0, device="imu", state=LinkState.OK))  # restores at t = 1000
    assert len(pipe.learners[1].memory) == len(trained.learners[1].memory)
    # 101 s later the 100 s memory has forgotten every restored sample; the robot drives on
    results = [o for m in _later(messages, 1101.0) for o in pipe.feed(m)]
    assert pipe.learners[1].memory.times.min() > 1100.0
    assert pipe.stats.samples_traversable > 0  # it learned on: the window is its own now
    np.testing.assert_array_equal(priors[0].knn.references_, refs)  # the prior: untouched
    np.testing.assert_array_equal(priors[0].knn.reference_labels_, labels)
    assert all(lr.prior is p for lr, p in zip(pipe.learners, priors))
    assert all(np.isfinite(r.p["100s"]).all() for r in _frames(results))  # never unknown with the prior
    # where the window holds evidence, most superpixels follow it
    assert pipe.learners[1].prior.last_share_ < 0.5


def test_the_prior_loads_like_any_model_and_bad_files_or_keys_are_refused(drive, config, tmp_path) -> None:
    scene, trained, messages, path = drive
    fresh = Pipeline(config, scene.camera)
    with pytest.raises(ModelFileError, match="not found"):
        load_fleet_prior(fresh, tmp_path / "missing.safetensors")
    sd, meta = trained.state_dict(), {"position": trained.position_layout}
    bad = save(tmp_path / "bad.safetensors", {**sd, "100s.memory.keys": sd["100s.memory.keys"] + 1}, meta)
    with pytest.raises(ModelFileError, match="keys are not the INBC point ids"):
        load_fleet_prior(fresh, bad)
    only_projector = save(tmp_path / "empty.safetensors", {k: v for k, v in sd.items() if k.startswith("projector.")},
                          meta)
    with pytest.raises(ModelFileError, match="no learner holds samples"):
        load_fleet_prior(fresh, only_projector)
    with pytest.raises(ModelFileError, match="keys are not the INBC point ids"):
        Pipeline(config.replace(learner={"fleet_prior": str(bad)}), scene.camera)
    assert all(lr.prior is None for lr in fresh.learners)  # unchanged
    # a merged fleet file is a prior like any model: twice the samples of a model merged with itself
    from onboard.fleet.merge import merge_model_files

    merge_model_files([path, path], tmp_path / "fleet.safetensors")
    load_fleet_prior(fresh, tmp_path / "fleet.safetensors", margin=0.1)
    n = len(trained.learners[1].memory)
    assert fresh.learners[0].prior.n_references == min(2 * n, config.learner.max_references)
    assert fresh.learners[0].prior.margin == 0.1


def test_the_config_key() -> None:
    assert Config().learner.fleet_prior == ""
    assert (
        config_from_dict({"learner": {"fleet_prior": "fleet.safetensors"}}).learner.fleet_prior == "fleet.safetensors"
    )
    with pytest.raises(ValueError, match="learner.fleet_prior: must be a string"):
        config_from_dict({"learner": {"fleet_prior": True}})


def test_the_cli_option_sets_the_key_and_a_missing_file_is_one_error_line(capsys, tmp_path) -> None:
    from onboard.cli import _base_config, _parser, main

    for mode in (["sim"], ["run", "--config", "v.toml"], ["replay", "drive.mcap"]):
        assert _parser().parse_args([*mode, "--fleet-prior", "fleet.safetensors"]).fleet_prior == "fleet.safetensors"
    args = _parser().parse_args(["sim", "--fleet-prior", "fleet.safetensors"])
    assert _base_config(args).learner.fleet_prior == "fleet.safetensors"
    assert _base_config(_parser().parse_args(["sim"])).learner.fleet_prior == ""
    missing = tmp_path / "missing.safetensors"
    assert main(["sim", "--fleet-prior", str(missing), "--out", str(tmp_path / "out"), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("inbc-onboard: error:") and "missing.safetensors" in err[-1] and "not found" in err[-1]


def test_a_window_classifier_without_distances_answers_itself() -> None:
    """A ``pu`` window (``inbc.PULogistic``) has no nearest distance: the prior answers only an empty window."""
    rng = np.random.default_rng(2)
    prior = FleetPrior(_knn(_hist(rng, 30, 0), np.ones(30, np.int64)), margin=0.1)

    class Window:
        classes_ = np.array([0, 1])

        def predict_proba(self, h):
            return np.column_stack([np.full(len(h), 0.75), np.full(len(h), 0.25)])

    q = _hist(rng, 5, 3)
    np.testing.assert_array_equal(prior.p_traversable(q, Window()), 0.25)
    assert prior.last_share_ == 0.0
