"""onboard.fleet.merge: model files of drives with different projectors merge in a re-fitted space."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from inbc import INBC
from inbc.model_file import ModelFileError, load, save
from onboard.fleet.merge import merge_model_files
from perception.projection import FeatureProjector


def _drive_file(path, seed: int, terrain: int, unlabelled: int = 0):
    """An onboard-format model file: histograms of two textures of one terrain (12 bins, terrain
    0 uses bins 0-5, terrain 1 bins 6-11), the drive's own projector, one '5s' learner."""
    rng = np.random.default_rng(seed)
    n = 300
    kind = rng.integers(0, 2, n)
    H = np.zeros((n, 12))
    base = 6 * terrain
    H[np.arange(n), base + 3 * kind] = 5.0
    H[:, base : base + 6] += rng.random((n, 6))
    H /= H.sum(1, keepdims=True)
    proj = FeatureProjector(3).fit(H)
    model = INBC(random_state=seed).partial_fit(proj.transform(H))
    sd = {f"projector.{k}": v for k, v in proj.state_dict().items()}
    sd.update({f"5s.inbc.{k}": v for k, v in model.state_dict().items()})
    sd["5s.memory.features"] = torch.from_numpy(H.astype(np.float32))
    sd["5s.memory.labels"] = torch.from_numpy((kind == 0).astype(np.int64))
    sd["5s.memory.keys"] = torch.from_numpy(model.last_ids_)
    sd["5s.memory.frames"] = torch.zeros(n, dtype=torch.int64)
    if unlabelled:  # the unlabelled near-field rows a PU or knn_pu learner saves
        sd["5s.unlabelled.features"] = torch.from_numpy(H[:unlabelled].astype(np.float32))
    save(path, sd, {"learners": "5s"})
    return model


def test_drives_with_their_own_projectors_merge_in_the_refitted_space(tmp_path) -> None:
    a = _drive_file(tmp_path / "a.safetensors", 1, terrain=0)
    b = _drive_file(tmp_path / "b.safetensors", 2, terrain=1)
    summary = merge_model_files(
        [tmp_path / "a.safetensors", tmp_path / "b.safetensors"], tmp_path / "fleet.safetensors"
    )
    assert summary["projection"] == "re-fitted"
    lr = summary["learners"]["5s"]
    assert lr["clusters_in"] == a.n_clusters_ + b.n_clusters_ and lr["samples"] == 600
    assert lr["clusters_out"] == lr["clusters_in"]  # disjoint terrains: nothing merges
    sd, meta = load(tmp_path / "fleet.safetensors")
    assert meta["learners"] == "5s"
    proj = FeatureProjector.from_state_dict({k[10:]: v for k, v in sd.items() if k.startswith("projector.")})
    assert proj.n_samples_seen_ == 600  # the pooled statistics of both drives
    fleet = INBC().load_state_dict({k[8:]: v for k, v in sd.items() if k.startswith("5s.inbc.")})
    np.testing.assert_array_equal(np.sort(sd["5s.memory.keys"].numpy()), fleet.point_ids_)
    # the held points are the memory histograms in the pooled projection
    np.testing.assert_allclose(fleet.store_.host(fleet.store_.alive()),
                               proj.transform(sd["5s.memory.features"].numpy()), atol=1e-6)


def test_the_merged_file_holds_every_files_unlabelled_rows(tmp_path) -> None:
    """A learner's unlabelled near-field rows (saved by the default knn_pu learner) are pooled,
    file by file; a file without them adds none."""
    _drive_file(tmp_path / "a.safetensors", 1, terrain=0, unlabelled=40)
    _drive_file(tmp_path / "b.safetensors", 2, terrain=1, unlabelled=25)
    _drive_file(tmp_path / "c.safetensors", 3, terrain=1)
    merge_model_files([tmp_path / f"{n}.safetensors" for n in "abc"], tmp_path / "fleet.safetensors")
    sd, _ = load(tmp_path / "fleet.safetensors")
    a, _ = load(tmp_path / "a.safetensors")
    b, _ = load(tmp_path / "b.safetensors")
    np.testing.assert_array_equal(sd["5s.unlabelled.features"].numpy(), np.concatenate(
        [a["5s.unlabelled.features"].numpy(), b["5s.unlabelled.features"].numpy()]))


def test_projectors_that_cannot_be_pooled_are_refused(tmp_path) -> None:
    _drive_file(tmp_path / "a.safetensors", 1, terrain=0)
    sd, meta = load(tmp_path / "a.safetensors")
    sd["projector.settings"] = torch.tensor([2.0, 1.0, 0.0, 1.0], dtype=torch.float64)
    save(tmp_path / "b.safetensors", sd, meta)
    with pytest.raises(ModelFileError, match="other settings"):
        merge_model_files([tmp_path / "a.safetensors", tmp_path / "b.safetensors"], tmp_path / "f.safetensors")
