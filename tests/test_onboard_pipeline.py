"""The onboard pipeline on a simulated drive fed directly (no drivers): it learns, pauses, saves,
records and replays."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from drivers.messages import CameraFrame, DeviceStatus, ImuSample, LinkState
from onboard.config.vehicle import Config, LearnerSection
from onboard.core.frames import FrameMetrics, FrameResult, FrameTruth
from onboard.core.learner import Learner
from onboard.core.persistence import load_model, save_model
from onboard.core.pipeline import Pipeline
from onboard.core.scoring import Evaluator, superpixel_truth
from onboard.core.wiring import build_pipeline
from onboard.report.outputs import RunOutputs
from onboard.simulation.drive import build_scene, direct_drive
from perception.feature_spreading import spread_scores
from perception.position import ground_distance_histograms, position_histograms
from perception.smoothing import smooth_probabilities, superpixel_adjacency

ENV_M = 12.0


@pytest.fixture(scope="module")
def config() -> Config:
    return Config().replace(sim={"env_length_m": ENV_M, "camera_fps": 2.0}, camera={"fps": 2.0})


@pytest.fixture(scope="module")
def scene(config, shared_data):
    return build_scene(config, ycor_root=shared_data / "ycor" / "train")


def _until_back_in(env: str):
    seen: set[str] = set()

    def stop(truth) -> bool:
        seen.add(truth.environment)
        return "T3" in seen and truth.environment == env
    return stop


@pytest.fixture(scope="module")
def t3_drive(scene, config):
    """Frames from just before T3 until the vehicle is back in T2 (proprioception from the start)."""
    pipe = build_pipeline(config, scene.camera, scored=True)
    results, metrics, messages = [], [], []
    for msg in direct_drive(scene, config, t_start=18.0, stop=_until_back_in("T2")):
        messages.append(msg)
        for out in pipe.feed(msg):
            (results if isinstance(out, FrameResult) else metrics if isinstance(out, FrameMetrics) else []).append(out)
    return pipe, results, metrics, messages


def test_learns_the_new_environment(t3_drive):
    pipe, results, metrics, _ = t3_drive
    assert pipe.stats.samples_traversable > 500
    assert pipe.stats.events >= 1 and pipe.stats.samples_non_traversable > 0  # the bush on the lane
    t3 = [m for m in metrics if m.environment == "T3"]
    start = t3[0].t
    adapted = [m.auc["5s"] for m in t3 if m.t > start + 6 and m.auc["5s"] is not None]
    assert len(adapted) > 30
    assert np.median(adapted) >= 0.9, np.round(adapted, 2)
    # adaptation within 10 s of entering T3 (the paper): a 3-frame running mean reaches 0.8
    scored = [m for m in t3 if m.auc["5s"] is not None]
    run = np.convolve([m.auc["5s"] for m in scored], np.ones(3) / 3, mode="valid")
    first = np.flatnonzero(run >= 0.8)
    assert first.size and scored[first[0] + 2].t - start <= 10.0
    slow = [m.auc["100s"] for m in t3 if m.t > start + 6 and m.auc["100s"] is not None]
    assert np.median(slow) >= 0.8
    # the scored region of a frame holds both classes, and sky is never scored
    assert all(0 < m.y.sum() < m.y.size for m in t3 if m.auc["5s"] is not None)
    # the 100 s learner holds more samples than the 5 s one once the drive is longer than 5 s
    assert results[-1].n_held["100s"] > results[-1].n_held["5s"] > 0


def test_learners_hold_the_ground_distance_block_and_samples_from_above_the_horizon(t3_drive, config, scene):
    pipe, _, _, messages = t3_drive
    p = config.perception
    assert config.footprint.horizon_samples > 0 and p.position_bins > 0  # the defaults this test is about
    assert p.position_block == "ground"
    D = pipe.features_config.dim + p.position_bins
    for lr in pipe.learners:
        assert lr.memory.features.shape[1] == D == pipe.feature_dim
        np.testing.assert_allclose(lr.memory.features[:, -p.position_bins:].sum(1), 1.0, atol=1e-5)
    # the block is the ground distance ahead through the pipeline's camera, not the image row
    frame = next(m for m in reversed(messages) if isinstance(m, CameraFrame))
    seg = pipe.segment(frame.image)
    feats = pipe.features(frame.image, seg)
    block = feats.hist[:, feats.block_slices["position"]]
    expected = ground_distance_histograms(scene.camera, feats.centroids, p.position_bins, p.position_near_m,
                                          p.position_far_m)
    np.testing.assert_allclose(block, expected, atol=1e-6)
    row = position_histograms(feats.centroids[:, 1], frame.image.shape[0], p.position_bins)
    assert np.abs(block - row).max() > 0.1
    row_pipe = Pipeline(config.replace(perception={"position_block": "row"}), scene.camera)
    np.testing.assert_allclose(row_pipe.features(frame.image, seg).hist[:, -p.position_bins:], row, atol=1e-6)
    # every kept frame gives horizon_samples non-traversable samples, all from superpixels lying
    # mostly above the 5-degree line (where no footprint or event can reach)
    above = scene.camera.above_horizon_mask(config.footprint.horizon_margin_deg)
    lab = pipe.labeller
    fid = lab.frame_ids[-1]
    seg = lab.frame_segments(fid)
    share = np.bincount(seg.ravel(), weights=above.ravel()) / np.bincount(seg.ravel())
    samples = lab.label_above_horizon(fid)
    assert len(samples) == config.footprint.horizon_samples
    assert all(s.label == 0 and share[s.segment] >= 0.5 and s.feature.shape == (D,) for s in samples)
    # and they reach the learners (nothing is paused on this drive): 2 per labelled frame at 2 Hz
    st = pipe.stats
    assert (
        st.samples_discarded_stale == 0
        and st.samples_above_horizon >= config.footprint.horizon_samples * 0.8 * st.frames
    )
    assert st.samples_non_traversable > st.samples_above_horizon  # the events' samples come on top
    off = build_pipeline(config.replace(footprint={"horizon_samples": 0}, perception={"position_bins": 0}),
                         scene.camera)
    assert off.labeller.config.horizon_samples == 0 and off.feature_dim == pipe.features_config.dim


def test_grid_is_the_map_seen_from_above(t3_drive, config, scene):
    pipe, results, _, _ = t3_drive
    r = results[-1]
    g = config.grid
    assert r.grid.shape == (round((g.x_max_m - g.x_min_m) / g.resolution_m), round(2 * g.y_half_m / g.resolution_m))
    prob = r.prob_map()
    # the cell 5 m straight ahead holds the map's value at the pixel that sees that ground
    i = int((5.0 - g.x_min_m) / g.resolution_m)
    j = int(g.y_half_m / g.resolution_m)
    centre = np.array([[g.x_min_m + (i + 0.5) * g.resolution_m, -g.y_half_m + (j + 0.5) * g.resolution_m]])
    (u, v), = np.round(scene.camera.ground_to_pixels(centre)[0]).astype(int)
    assert r.grid[i, j] == pytest.approx(prob[v, u])
    assert np.isnan(r.grid[0, 0])  # beside the vehicle, under the camera: not seen
    assert np.isfinite(r.grid[i, j])


def test_metrics_auc_is_sklearns_and_the_grid_is_the_gathered_map(t3_drive):
    from sklearn.metrics import roc_auc_score

    pipe, results, metrics, _ = t3_drive
    scored = [(m, name) for m in metrics for name in m.auc if m.auc[name] is not None]
    assert len(scored) > 30
    for m, name in scored:  # the rank-based AUC of the pipeline against sklearn's, on what it scored
        keep = np.isfinite(m.p[name])
        assert abs(m.auc[name] - roc_auc_score(m.y[keep], m.p[name][keep])) <= 1e-12
    for r in results[::10]:  # the grid gathered from the segments = the grid of the painted map
        np.testing.assert_array_equal(r.grid, pipe.grid(r.prob_map()))


def test_a_learner_rebuilds_its_classifier_only_when_its_samples_changed():
    from perception.memory import LabelledSample

    rng = np.random.default_rng(0)
    learner = Learner("10s", 10.0, LearnerSection(alpha=1.0, k=3, prior_weight=1.0, representation="members",
                                                  max_references=15, knn_refit_s=0.0, classifier="knn"),
                      blocks={"a": slice(0, 6), "b": slice(6, 10)})

    def batch(t: float, n: int = 10) -> tuple[list, np.ndarray]:
        h = rng.random((n, 10))
        h[:, :6] /= h[:, :6].sum(1, keepdims=True)
        h[:, 6:] /= h[:, 6:].sum(1, keepdims=True)
        return [LabelledSample(f, int(i % 4 != 0), t, 0) for i, f in enumerate(h)], rng.normal(size=(n, 2))

    assert learner.classifier() is None  # nothing learned yet
    learner.learn(*batch(0.0))
    first = learner.classifier()
    assert first is not None and learner.classifier() is first  # unchanged: not rebuilt
    learner.expire(5.0)  # nothing older than 10 s
    assert learner.classifier() is first
    learner.learn(*batch(6.0))
    second = learner.classifier()
    # capped at 15 of the 20 held: every non-traversable one (6, under half the budget), then 9
    # evenly spaced traversable ones
    labels = learner.memory.labels
    assert (labels == 0).sum() == 6
    assert second is not first and len(second.references_) == 15
    refs = np.asarray(second.references_, dtype=np.float32)
    negatives = np.asarray(learner.memory.features[labels == 0], dtype=np.float32)
    assert all((np.abs(refs - f).max(1) < 1e-6).any() for f in negatives)
    learner.expire(12.0)  # the first batch leaves the memory
    third = learner.classifier()
    assert third is not second and len(third.references_) == 10
    learner.expire(100.0)
    assert len(learner.memory) == 0 and learner.classifier() is None


def test_a_knn_learner_is_rebuilt_at_most_once_per_refit_period_of_message_time():
    from perception.memory import LabelledSample

    rng = np.random.default_rng(1)
    learner = Learner("10s", 10.0, LearnerSection(alpha=1.0, k=3, prior_weight=1.0, representation="members",
                                                  knn_refit_s=0.25, classifier="knn"),
                      blocks={"a": slice(0, 6), "b": slice(6, 10)})

    def learn(t: float, n: int = 8) -> None:
        h = rng.random((n, 10))
        h[:, :6] /= h[:, :6].sum(1, keepdims=True)
        h[:, 6:] /= h[:, 6:].sum(1, keepdims=True)
        learner.expire(t)
        learner.learn([LabelledSample(f, int(i % 3 != 0), t, 0) for i, f in enumerate(h)], rng.normal(size=(n, 2)))

    learn(0.0)
    first = learner.classifier()  # none to keep: built at once
    learn(0.1)
    assert learner.classifier() is first and len(first.references_) == 8  # stale, kept within 0.25 s
    learn(0.2499999)  # a 4 Hz frame a period later, to rounding: rebuilt, on every sample held
    second = learner.classifier()
    assert second is not first and len(second.references_) == 24
    learner.expire(0.3)
    assert learner.classifier() is second  # nothing new
    learn(0.35)
    assert learner.classifier() is second  # stale, within the period
    learner.refit()  # at once, whatever the period
    third = learner.classifier()
    assert third is not second and len(third.references_) == 32
    learner.expire(100.0)  # the memory emptied: no classifier at once, whatever the period
    assert len(learner.memory) == 0 and learner.classifier() is None


def test_superpixel_truth_majority_and_sky():
    seg = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [2, 2, 2, 2]])
    trav = np.array([[1, 1, -1, -1], [1, 0, -1, 0], [0, 0, 1, 0]], dtype=np.int8)
    assert superpixel_truth(seg, trav, 3).tolist() == [1, -1, 0]


def test_labelling_pauses_while_the_imu_is_stale(scene, config):
    pipe = build_pipeline(config, scene.camera, scored=True)
    paused_frames, resumed, reasons, poses = [], [], set(), []
    for msg in direct_drive(scene, config, t_end=9.0):
        if isinstance(msg, ImuSample) and 4.0 <= msg.t_host < 6.0:
            continue  # the IMU stalls
        for out in pipe.feed(msg):
            if isinstance(out, FrameResult):
                (paused_frames if out.labelling_paused else resumed).append(out.t)
                reasons.add(out.pause_reason)
                poses.append(out.pose)
    assert pipe.stats.samples_discarded_stale > 0
    assert paused_frames and all(4.0 < t <= 6.5 for t in paused_frames)
    assert any(t > 6.5 for t in resumed) and pipe.stats.samples_traversable > 0
    assert reasons == {"", "imu silent"}  # each frame says why it paused, from the one rule
    state = pipe.last_state  # the frame carries the pose it was made at: the recorder needs no pipeline
    assert poses[-1] is not None and np.allclose(poses[-1], (state.x, state.y, state.yaw), atol=1.0)
    # a driver's STALE status pauses labelling too, until it reports OK again
    pipe.feed(DeviceStatus(t_host=9.0, device="bumper", state=LinkState.STALE))
    assert pipe.labelling_paused and pipe.pause_reason == "bumper stale"
    pipe.feed(DeviceStatus(t_host=9.0, device="bumper", state=LinkState.OK))
    assert not pipe.labelling_paused and pipe.pause_reason == ""


def test_bad_frames_raise_and_unknown_messages_are_ignored(scene, config):
    pipe = build_pipeline(config, scene.camera, scored=True)
    with pytest.raises(ValueError, match="image must be"):
        pipe.feed(CameraFrame(t_host=0.0, image=np.zeros((10, 10, 3), np.uint8), frame_id=0))
    assert pipe.feed("not a message") == [] and pipe.stats.ignored == 1
    assert pipe.feed(FrameTruth(t_host=0.0, frame_id=99, traversable=np.zeros((480, 640), np.int8))) == []


def test_scoring_is_an_observer_the_pipeline_knows_nothing_of(t3_drive, scene, config):
    messages = t3_drive[3]
    frame_i = next(i for i, m in enumerate(messages) if isinstance(m, CameraFrame))
    frame, truth = messages[frame_i], messages[frame_i + 1]
    assert isinstance(truth, FrameTruth) and truth.frame_id == frame.frame_id
    plain = Pipeline(config, scene.camera)  # no observer: a truth is ignored, nothing is scored
    assert not any(isinstance(o, FrameMetrics) for m in (frame, truth) for o in plain.feed(m))
    assert plain.stats.ignored == 1

    seen: list[tuple[type, list[type]]] = []

    class Spy:
        def observe(self, message, outputs):
            seen.append((type(message), [type(o) for o in outputs]))
            return []

    scored = Pipeline(config, scene.camera, observers=[Spy(), Evaluator.for_config(config, scene.camera)])
    scored.feed(frame)
    (m,) = scored.feed(truth)
    assert seen == [(CameraFrame, [FrameResult]), (FrameTruth, [])]  # every message, with its outputs
    assert isinstance(m, FrameMetrics) and m.frame_id == frame.frame_id and scored.stats.ignored == 0


def test_model_saved_and_loaded_classifies_the_same(t3_drive, scene, config, tmp_path):
    pipe, results, _, messages = t3_drive
    path = save_model(pipe, tmp_path / "model.safetensors")
    fresh = build_pipeline(config, scene.camera, scored=True)
    load_model(fresh, path)
    frame = next(m for m in reversed(messages) if isinstance(m, CameraFrame))
    (out,) = fresh.feed(CameraFrame(t_host=frame.t_host + 100.0, image=frame.image, frame_id=0))
    hist, seg = _features(pipe, frame)
    weight = config.perception.smoothing
    assert weight > 0 and config.perception.spreading > 0  # the defaults this test is about
    solver = fresh.look_alikes(fresh.features(frame.image, seg))
    for lr, loaded in zip(pipe.learners, fresh.learners):
        # the file holds the unlabelled near-field rows the learner's classifier takes (at most
        # max_references); the loaded learner has them and then the new frame's near field
        saved = lr.unlabelled_rows(hist.shape[1])
        assert len(saved) > 0 and lr.settings.classifier == "knn_pu"  # the default: it learns from them
        np.testing.assert_array_equal(loaded._unlabelled[0][1], saved)
        # the loaded learner's samples and rows take the time of its first frame, so that frame's
        # near field counts as unlabelled; the same rows for the saved learner, at its newest sample's time
        newest = float(lr.memory.times.max())
        lr._unlabelled = [(newest, saved), (newest, loaded._unlabelled[-1][1])]
        lr.refit()  # on the samples it holds now, as the loaded model is (not one fitted up to knn_refit_s ago)
        raw = lr.p_traversable(hist)
        # the learner's p spread over the look-alikes, then smoothed over the adjacency graph
        spread = spread_scores(raw, solver, config.perception.spreading_weight)
        expected = smooth_probabilities(spread, superpixel_adjacency(seg, len(hist)), weight)
        np.testing.assert_allclose(out.p[lr.name], expected)
        assert np.abs(out.p[lr.name] - spread).max() > 1e-3  # the smoothing did something
    with pytest.raises(ValueError, match="not found"):
        load_model(fresh, tmp_path / "missing.safetensors")


def test_spreading_follows_its_settings_and_zero_turns_it_off(t3_drive, scene, config, tmp_path):
    pipe, _, _, messages = t3_drive
    path = save_model(pipe, tmp_path / "model.safetensors")
    frame = next(m for m in reversed(messages) if isinstance(m, CameraFrame))
    hist, seg = _features(pipe, frame)
    feats = pipe.features(frame.image, seg)
    solver = build_pipeline(config.replace(perception={"spreading": 0.9}), scene.camera, scored=True).look_alikes(feats)
    assert solver.n == len(hist) and solver.alpha == 0.9
    off = build_pipeline(config.replace(perception={"spreading": 0.0}), scene.camera, scored=True)
    assert off.look_alikes(feats) is None
    load_model(off, path)
    (out,) = off.feed(CameraFrame(t_host=frame.t_host + 100.0, image=frame.image, frame_id=0))
    for lr, loaded in zip(pipe.learners, off.learners):
        newest = float(lr.memory.times.max())  # as loaded (above)
        lr._unlabelled = [(newest, lr.unlabelled_rows(hist.shape[1])), (newest, loaded._unlabelled[-1][1])]
        lr.refit()
        raw = lr.p_traversable(hist)  # spreading off: the learner's p, only smoothed
        expected = smooth_probabilities(raw, superpixel_adjacency(seg, len(hist)), config.perception.smoothing)
        np.testing.assert_allclose(out.p[lr.name], expected)


def test_a_corrupt_or_inconsistent_model_is_refused_and_the_pipeline_kept(t3_drive, scene, config, tmp_path):
    from inbc.model_file import ModelFileError, save

    pipe = t3_drive[0]
    sd = pipe.state_dict()
    fresh = build_pipeline(config, scene.camera, scored=True)
    projector = fresh.projector
    name = pipe.learners[0].name
    cases = [
        ({k: v for k, v in sd.items() if k != f"{name}.memory.frames"}, f"lacks '{name}.memory.frames'"),
        ({**sd, f"{name}.memory.keys": sd[f"{name}.memory.keys"] + 1}, "keys are not the INBC point ids"),
        ({**sd, f"{name}.inbc.state.n_clusters": torch.tensor(10**9)}, "1000000000 clusters"),
        ({**sd, f"{name}.unlabelled.features": -sd[f"{name}.unlabelled.features"]}, "unlabelled: .* not non-negative"),
        ({**sd, f"{name}.unlabelled.features": sd[f"{name}.unlabelled.features"][:, :3]}, "histograms of"),
    ]
    for i, (bad, problem) in enumerate(cases):
        path = save(tmp_path / f"bad{i}.safetensors", bad, {"position": pipe.position_layout})
        with pytest.raises(ModelFileError, match=problem):
            load_model(fresh, path)
        assert fresh.projector is projector  # unchanged
    path = save_model(pipe, tmp_path / "model.safetensors")
    blob = bytearray(path.read_bytes())
    blob[-5] ^= 1
    path.write_bytes(bytes(blob))
    with pytest.raises(ModelFileError, match="checksum"):
        load_model(fresh, path)


def test_a_model_of_another_position_block_is_refused_in_one_line_and_an_old_one_loads_as_the_row(
        t3_drive, scene, config, tmp_path):
    from inbc.model_file import ModelFileError, load, save
    from onboard.fleet.merge import merge_model_files

    pipe = t3_drive[0]
    path = save_model(pipe, tmp_path / "model.safetensors")
    assert load(path)[1]["position"] == pipe.position_layout == "ground distance ahead 1-8 m (log), 2 bins"
    row_config = config.replace(perception={"position_block": "row"})
    row = Pipeline(row_config, scene.camera)
    assert row.feature_dim == pipe.feature_dim  # the same size: only the metadata tells them apart
    with pytest.raises(ModelFileError, match=r"position block is the ground distance ahead 1-8 m \(log\), 2 bins, "
                                             r"this configuration makes the image row, 2 bins$"):
        load_model(row, path)
    with pytest.raises(ModelFileError, match="position block"):
        Pipeline(row_config.replace(learner={"fleet_prior": str(path)}), scene.camera)
    # a file written before the block was recorded (its block is the image row)
    sd, meta = load(path)
    old = save(tmp_path / "old.safetensors", sd, {"learners": meta["learners"]})
    fresh = Pipeline(config, scene.camera)
    with pytest.raises(ModelFileError) as err:
        load_model(fresh, old)
    assert "\n" not in str(err.value) and str(err.value).endswith(
        'its position block is the image row (written before the ground-distance block), this configuration makes '
        'the ground distance ahead 1-8 m (log), 2 bins: set perception.position_block = "row" to use it, '
        'or learn afresh')
    assert fresh._restore == [] and fresh._warmup_left > 0  # unchanged
    load_model(row, old)  # with the row block it loads, as it was written
    assert len(row._restore) == len(pipe.learners)
    # nor do files of two meanings merge
    with pytest.raises(ModelFileError, match=r"old.safetensors: its position block \(not recorded"):
        merge_model_files([path, old], tmp_path / "fleet.safetensors")
    merge_model_files([path, path], tmp_path / "fleet.safetensors")
    assert load(tmp_path / "fleet.safetensors")[1]["position"] == pipe.position_layout


def test_a_model_merged_with_itself_loads_with_doubled_clusters(t3_drive, scene, config, tmp_path):
    from onboard.cli import main

    pipe = t3_drive[0]
    path = save_model(pipe, tmp_path / "model.safetensors")
    fleet = tmp_path / "fleet.safetensors"
    assert main(["model", "merge", str(path), str(path), "-o", str(fleet)]) == 0
    fresh = build_pipeline(config, scene.camera, scored=True)
    load_model(fresh, fleet)  # loads and validates like any model
    for lr, (_, model, _feats, _labels, keys, _frames, _unlabelled) in zip(pipe.learners, fresh._restore):
        assert model.n_clusters_ == lr.model.n_clusters_
        np.testing.assert_array_equal(np.sort(model.cluster_sizes_), np.sort(2 * lr.model.cluster_sizes_))
        assert len(keys) == 2 * len(lr.memory) and np.array_equal(np.sort(keys), model.point_ids_)
    assert main(["model", "merge", str(tmp_path / "none.safetensors"), "-o", str(fleet)]) == 2


def _features(pipe, frame):
    seg = pipe.segment(frame.image)
    return pipe.features(frame.image, seg).hist, seg


def test_recording_replays_to_the_same_outputs(scene, config, tmp_path):
    import json

    from onboard.config.vehicle import to_dict
    from onboard.recording.recorder import Recorder
    from onboard.recording.source import read_inputs
    from onboard.run.replay import replay
    from onboard.run.runtime import process

    cfg = config.replace(output={"directory": str(tmp_path / "live")})
    pipe = build_pipeline(cfg, scene.camera, scored=True)
    outputs = RunOutputs(tmp_path / "live", [lr.name for lr in pipe.learners], fps=2.0)
    live = []
    path = tmp_path / "drive.mcap"
    with Recorder(path, metadata={"config": json.dumps(to_dict(cfg)), "mode": "sim"}) as rec:
        for msg in direct_drive(scene, cfg, t_start=18.0, t_end=26.0):
            live += process(pipe, msg, rec, outputs)
    n_in = pipe.stats.messages
    assert sum(1 for _ in read_inputs(path)) == n_in
    again: list = []
    summary = replay(path, tmp_path / "replay", collect=again)
    live_frames = [o for o in live if isinstance(o, FrameResult)]
    replay_frames = [o for o in again if isinstance(o, FrameResult)]
    assert len(live_frames) == len(replay_frames) > 10
    for a, b in zip(live_frames, replay_frames):
        np.testing.assert_array_equal(a.segments, b.segments)
        for name in a.p:
            np.testing.assert_array_equal(a.p[name], b.p[name])
    live_m = [o.auc for o in live if isinstance(o, FrameMetrics)]
    assert live_m == [o.auc for o in again if isinstance(o, FrameMetrics)]
    assert (tmp_path / "replay" / "fig7_auc_memory_5s.png").is_file()
    # what Foxglove needs: its schemas on the output channels (tests/test_onboard_recording.py: all of them)
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary_rec = make_reader(f).get_summary()
    grids = {c.topic for c in summary_rec.channels.values() if summary_rec.schemas[c.schema_id].name == "foxglove.Grid"}
    assert grids == {"/traversability/grid", "/traversability/map"}
    assert {"/camera", "/overlay", "/truth/image"} == {c.topic for c in summary_rec.channels.values()
                                       if summary_rec.schemas[c.schema_id].name == "foxglove.CompressedImage"}
    assert summary["frames"] == len(live_frames)


def test_a_frame_processed_long_after_its_poses_is_scored_not_a_crash(scene, config):
    """A pipeline running behind (a deep queue): the frame arrives more than the labeller's
    history after the latest pose; it is scored and kept out of the labeller's history."""
    pipe = build_pipeline(config, scene.camera, scored=True)
    messages = list(direct_drive(scene, config, t_end=config.footprint.horizon_s + 3.0))
    frames = [m for m in messages if isinstance(m, CameraFrame)]
    for msg in messages:
        if not isinstance(msg, CameraFrame):
            pipe.feed(msg)
    out = pipe.feed(frames[0])
    assert any(isinstance(o, FrameResult) for o in out)
    assert frames[0].frame_id not in pipe.labeller.frame_ids


def test_a_late_reader_does_not_pause_labelling_once_the_drivers_speak(scene, config):
    """With every required device's driver having said OK, a gap in one device's messages (its
    reader starved, the consumer late) is not staleness: only the driver's STALE pauses."""
    pipe = build_pipeline(config, scene.camera, scored=True)
    for dev in pipe.required_inputs:
        pipe.feed(DeviceStatus(t_host=0.0, device=dev, state=LinkState.OK))
    paused = []
    for msg in direct_drive(scene, config, t_end=9.0):
        if isinstance(msg, ImuSample) and 4.0 <= msg.t_host < 6.0:
            continue  # the IMU's messages held up on the way (the device itself is fine)
        for out in pipe.feed(msg):
            if isinstance(out, FrameResult) and out.labelling_paused:
                paused.append(out.t)
    assert not paused and pipe.stats.samples_discarded_stale == 0 and pipe.stats.samples_traversable > 0
    pipe.feed(DeviceStatus(t_host=9.0, device="imu", state=LinkState.STALE))  # the reader saw nothing
    assert pipe.labelling_paused


def test_a_missing_superpixel_backend_is_named_with_its_fix(monkeypatch, scene):
    """The default backend (fast-slic) is installed by `make venv`, not by pip alone: without it the
    pipeline refuses to start with the key and both ways out, instead of failing on the first frame."""
    import onboard.core.pipeline as pipeline_module

    monkeypatch.setattr(pipeline_module, "fast_slic_available", lambda: False)
    with pytest.raises(ValueError, match=r"perception.superpixel_backend = 'fast-slic' is not installed.*'seeds'"):
        Pipeline(Config(), scene.camera)
    seeds = Pipeline(Config().replace(perception={"superpixel_backend": "seeds"}), scene.camera)
    assert seeds._usual_iterations == 4  # iterations 0: the backend's usual
