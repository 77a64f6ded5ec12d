"""Model files: corrupt, forged or hostile files are refused with one clear error, before allocating."""
from __future__ import annotations

import json
import os
import pickle
import stat
import subprocess
import sys

import numpy as np
import pytest
import torch
from bad_inputs import forge
from safetensors.torch import save_file

from inbc import INBC
from inbc.model_file import TMP_SUFFIX, ModelFileError, clean_orphans, load, save


def _model() -> INBC:
    rng = np.random.default_rng(0)
    return INBC(random_state=1).fit(np.vstack([rng.normal(size=(60, 3)), rng.normal(size=(60, 3)) + 8.0]))


def _resave(path, sd, metadata=None):
    """A file written by inbc.model_file with a tampered state dict (valid checksum)."""
    save(path, sd, metadata)
    return path


def _forge(path, sd):
    """A file forged by hand (save() itself refuses NaN): valid safetensors with a valid checksum."""
    return forge(path, sd, {})


def test_round_trip_keeps_tensors_and_metadata(tmp_path) -> None:
    sd = {"a": torch.arange(6, dtype=torch.float64).reshape(2, 3), "b": torch.tensor([1, 2], dtype=torch.int64),
          "m": torch.tensor([True, False])}
    path = save(tmp_path / "x.safetensors", sd, {"who": "test"})
    out, meta = load(path)
    assert meta == {"who": "test"} and out.keys() == sd.keys()
    assert all(torch.equal(out[k], sd[k]) for k in sd)
    model = _model()
    again = INBC.load(model.save(tmp_path / "m.safetensors"))
    np.testing.assert_array_equal(again.labels_, model.labels_)


@pytest.mark.parametrize("content, problem", [
    (b"", "the file is empty"),
    (b"\x01\x02\x03", "too short"),
    (b"not a safetensors file", "header length"),
    (bytes(np.random.default_rng(5).integers(0, 256, 4096, dtype=np.uint8)), "header length"),
    (pickle.dumps({"points.x": np.zeros(3)}), "header length"),
    ((12).to_bytes(8, "little") + b"{not json!!}", "not JSON"),
    ((2).to_bytes(8, "little") + b"[]", "not a JSON object"),
])
def test_files_that_are_not_models_are_refused(tmp_path, content: bytes, problem: str) -> None:
    path = tmp_path / "bad.safetensors"
    path.write_bytes(content)
    with pytest.raises(ModelFileError, match=problem) as err:
        INBC.load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_missing_file_and_a_plain_safetensors_file_are_refused(tmp_path) -> None:
    with pytest.raises(ModelFileError, match="file not found"):
        load(tmp_path / "none.safetensors")
    save_file({"a": torch.zeros(2)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(ModelFileError, match="no payload checksum"):
        load(tmp_path / "plain.safetensors")


def test_truncated_files_are_refused(tmp_path) -> None:
    path = _model().save(tmp_path / "m.safetensors")
    blob = path.read_bytes()
    for keep in (len(blob) - 1, len(blob) // 2, 9, 8):
        path.write_bytes(blob[:keep])
        with pytest.raises(ModelFileError, match="header length|payload bytes|outside the"):
            load(path)


def test_a_bit_flip_in_the_payload_fails_the_checksum(tmp_path) -> None:
    path = _model().save(tmp_path / "m.safetensors")
    blob = bytearray(path.read_bytes())
    n = int.from_bytes(blob[:8], "little")
    for pos in (8 + n, len(blob) - 3, 8 + n + (len(blob) - 8 - n) // 2):
        flipped = bytearray(blob)
        flipped[pos] ^= 0x10
        path.write_bytes(bytes(flipped))
        with pytest.raises(ModelFileError, match="checksum mismatch"):
            load(path)


def test_header_offsets_and_shapes_are_checked_against_the_file(tmp_path) -> None:
    path = save(tmp_path / "m.safetensors", {"a": torch.zeros(4, dtype=torch.float64)})
    blob = path.read_bytes()
    n = int.from_bytes(blob[:8], "little")
    header = json.loads(blob[8 : 8 + n])
    for change, problem in [({"shape": [1000000000]}, "does not fill"), ({"data_offsets": [0, 1 << 40]}, "outside"),
                            ({"dtype": "PICKLE"}, "unsupported dtype")]:
        forged = dict(header, a={**header["a"], **change})
        text = json.dumps(forged).encode()
        path.write_bytes(len(text).to_bytes(8, "little") + text + blob[8 + n :])
        with pytest.raises(ModelFileError, match=problem):
            load(path)


def test_nothing_non_finite_is_saved(tmp_path) -> None:
    path = tmp_path / "m.safetensors"
    with pytest.raises(ModelFileError, match="cannot save .*x holds 1 non-finite"):
        save(path, {"x": torch.tensor([0.0, float("nan")])})
    assert not path.exists() and os.listdir(tmp_path) == []


def test_nan_points_in_a_file_are_refused(tmp_path) -> None:
    sd = _model().state_dict()
    sd["points.x"][3, 1] = float("nan")
    with pytest.raises(ModelFileError, match="points.x' holds 1 non-finite"):
        INBC.load(_forge(tmp_path / "m.safetensors", sd))


def test_nan_in_the_projector_of_an_onboard_state_is_refused(tmp_path) -> None:
    from perception.projection import FeatureProjector

    proj = FeatureProjector(2).fit(np.random.default_rng(0).random((50, 6)))
    sd = {f"projector.{k}": v.clone() for k, v in proj.state_dict().items()}
    name = next(k for k, v in sd.items() if v.dtype.is_floating_point and v.numel() > 1)
    sd[name].view(-1)[0] = float("nan")
    with pytest.raises(ModelFileError, match="cannot save .*non-finite"):
        save(tmp_path / "p.safetensors", sd)
    with pytest.raises(ModelFileError, match=f"{name}' holds 1 non-finite"):
        load(_forge(tmp_path / "p.safetensors", sd))


def test_a_forged_cluster_count_is_refused_without_allocating(tmp_path) -> None:
    sd = _model().state_dict()
    sd["state.n_clusters"] = torch.tensor(10**9)
    path = _resave(tmp_path / "m.safetensors", sd)
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (1 << 31, 1 << 31));"
            "from inbc import INBC\n"
            "try:\n    INBC.load(sys.argv[1])\nexcept ValueError as e:\n    print(e)")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-500:]
    assert "1000000000 clusters" in out.stdout or "cluster.n has shape" in out.stdout, out.stdout


@pytest.mark.parametrize("key", ["points.x", "cluster.mean", "prior.psi0", "config.alpha", "state.n_held"])
def test_a_missing_key_is_one_clear_message(tmp_path, key: str) -> None:
    sd = _model().state_dict()
    del sd[key]
    path = _resave(tmp_path / "m.safetensors", sd)
    with pytest.raises(ModelFileError, match=f"lacks '{key}'"):
        INBC.load(path)


@pytest.mark.parametrize("change, problem", [
    (lambda sd: sd.__setitem__("cluster.mean", torch.zeros(2, 7, dtype=torch.float64)), "cluster.mean has shape"),
    (lambda sd: sd.__setitem__("state.n_held", torch.tensor(5)), "state.n_held says 5"),
    (lambda sd: sd["points.label"].__setitem__(0, 99), "points.label outside"),
    (lambda sd: sd.__setitem__("config.prior", torch.tensor(7)), "config.prior = 7"),
    (lambda sd: sd.__setitem__("config.alpha", torch.tensor(-1.0)), "alpha must be > 0"),
    (lambda sd: sd.__setitem__("prior.psi0", -torch.eye(3, dtype=torch.float64)), "not positive definite"),
    (lambda sd: sd.__setitem__("cluster.n", sd["cluster.n"] + 1), "cluster.n does not count"),
])
def test_inconsistent_state_is_refused(tmp_path, change, problem: str) -> None:
    sd = _model().state_dict()
    change(sd)
    with pytest.raises(ModelFileError, match=problem):
        INBC.load(_resave(tmp_path / "m.safetensors", sd))


def test_files_follow_the_umask(tmp_path) -> None:
    old = os.umask(0o077)
    try:
        path = save(tmp_path / "m.safetensors", {"a": torch.zeros(2)})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_clean_orphans_removes_temp_files_of_dead_saves_only(tmp_path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, timeout=60
    )
    dead_pid = int(dead.stdout)
    orphan = tmp_path / f".m.safetensors.{dead_pid}.abcd1234{TMP_SUFFIX}"
    live = tmp_path / f".m.safetensors.{os.getppid()}.abcd1234{TMP_SUFFIX}"
    other = tmp_path / "notes.txt"
    for p in (orphan, live, other):
        p.write_bytes(b"x")
    path = save(tmp_path / "m.safetensors", {"a": torch.zeros(2)})
    assert clean_orphans(tmp_path) == [orphan]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, path.name])
