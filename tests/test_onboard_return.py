"""The paper's Fig. 8 claim on a whole (short) out-and-back drive fed directly: with the 100 s
memory, returning to an environment it knew does not cost AUC."""
from __future__ import annotations

import numpy as np
import pytest

from onboard.config import Config
from onboard.outputs import RunOutputs
from onboard.pipeline import FrameMetrics, Pipeline
from onboard.sim import build_scene, direct_drive

ENV_M = 8.0  # T1 -> T2 -> T3 and back in about 45 s of drive


@pytest.fixture(scope="module")
def segments(shared_data, tmp_path_factory):
    config = Config().replace(sim={"env_length_m": ENV_M, "camera_fps": 4.0}, camera={"fps": 4.0})
    scene = build_scene(config, ycor_root=shared_data / "ycor" / "train")
    pipe = Pipeline(config, scene.camera)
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
    # the return is scored on the same footing: both visits hold traversable and non-traversable
    assert all(0 < m.y.sum() < m.y.size for m in segments[f"{env} back"] if m.auc["100s"] is not None)
