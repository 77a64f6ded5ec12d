"""The paper's Fig. 8 claim on a whole (short) out-and-back drive fed directly: with the 100 s
memory, returning to an environment it knew does not cost AUC."""
from __future__ import annotations

import numpy as np
import pytest

from onboard.config.vehicle import Config
from onboard.core.frames import FrameMetrics
from onboard.core.wiring import build_pipeline
from onboard.report.outputs import RunOutputs
from onboard.simulation.drive import build_scene, direct_drive

ENV_M = 10.0  # T1 -> T2 -> T3 and back in about 55 s of drive


@pytest.fixture(scope="module")
def segments(shared_data, tmp_path_factory):
    config = Config().replace(sim={"env_length_m": ENV_M, "camera_fps": 4.0}, camera={"fps": 4.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    pipe = build_pipeline(config, scene.camera, scored=True)
    outs = RunOutputs(tmp_path_factory.mktemp("return"), [lr.name for lr in pipe.learners], video=False)
    for msg in direct_drive(scene, config):
        for out in pipe.feed(msg):
            if isinstance(out, FrameMetrics):
                outs.add(out)
    return dict(outs.segments())


def _mean_auc(frames: list[FrameMetrics], learner: str) -> float:
    values = [m.auc[learner] for m in frames if m.auc.get(learner) is not None]
    assert len(values) >= 10, f"too few scored frames ({len(values)})"
    return float(np.mean(values))


def test_the_drive_goes_out_and_comes_back(segments):
    assert list(segments) == ["T1 out", "T2 out", "T3 out", "T2 back", "T1 back"]


@pytest.mark.parametrize("env", ["T1", "T2"])
def test_no_auc_drop_on_returning_with_the_100s_memory(segments, env):
    out = _mean_auc(segments[f"{env} out"], "100s")
    back = _mean_auc(segments[f"{env} back"], "100s")
    assert back >= out - 0.05, (env, round(out, 3), round(back, 3))


def test_a_fast_camera_is_classified_every_frame_but_labelled_at_label_fps(shared_data):
    """12 Hz camera, ``label_fps = 4``: every frame gets a map, the labeller keeps about one frame
    in three (never two within 0.9 / 4 s), so the learners see a third of the samples."""
    from onboard.core.frames import FrameResult

    runs = {}
    for label_fps in (4.0, 0.0):
        config = Config().replace(sim={"env_length_m": 8.0, "camera_fps": 12.0}, camera={"fps": 12.0},
                                  perception={"label_fps": label_fps})
        scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
        pipe = build_pipeline(config, scene.camera, scored=True)
        kept_t, frames = [], 0
        orig = pipe.labeller.add_frame

        def add_frame(frame_id, t, segments, features, orig=orig, kept_t=kept_t):
            kept = orig(frame_id, t, segments, features)
            if kept:
                kept_t.append(t)
            return kept

        pipe.labeller.add_frame = add_frame
        for msg in direct_drive(scene, config, t_end=8.0):
            frames += sum(isinstance(o, FrameResult) for o in pipe.feed(msg))
        runs[label_fps] = (frames, np.asarray(kept_t), pipe.stats.samples_traversable)
    (frames4, kept4, samples4), (frames_all, kept_all, samples_all) = runs[4.0], runs[0.0]
    assert frames4 == frames_all == len(kept_all) >= 90
    assert np.diff(kept4).min() >= 0.9 / 4.0 - 1e-9
    assert 0.25 * frames4 <= len(kept4) <= 0.4 * frames4
    assert 0 < samples4 < 0.5 * samples_all
