"""INBC state_dict / save / load: no pickle, atomic, and continuing equals never stopping."""
from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from inbc import INBC


def _stream(n: int = 700, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 1.0], [0.0, 6.0, -1.0], [4.0, 4.0, 4.0]])
    return centers[rng.integers(0, 4, n)] + rng.normal(size=(n, 3))


def _run(model: INBC, X: np.ndarray, start: int, stop: int) -> None:
    """Feed X[start:stop] in batches of 50 with a sliding window of 300 points."""
    for s in range(start, stop, 50):
        model.partial_fit(X[s : s + 50])
        held = model.point_ids_
        if len(held) > 300:
            model.remove(held[: len(held) - 300])


def _assert_same_model(a: INBC, b: INBC) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


@pytest.mark.parametrize("kwargs", [{}, {"prior": "frozen", "warmup": 120}, {"realloc": "full"}])
def test_save_load_continue_equals_never_stopping(tmp_path, kwargs) -> None:
    X = _stream(500 if kwargs.get("realloc") == "full" else 700)
    n = len(X)
    reference = INBC(random_state=4, **kwargs)
    _run(reference, X, 0, n)

    first = INBC(random_state=4, **kwargs)
    _run(first, X, 0, 250)
    path = first.save(tmp_path / "model.safetensors")
    resumed = INBC.load(path)
    _assert_same_model(first, resumed)
    _run(resumed, X, 250, n)
    _assert_same_model(reference, resumed)
    np.testing.assert_array_equal(reference.labels_, resumed.labels_)
    np.testing.assert_array_equal(reference.point_ids_, resumed.point_ids_)


def test_load_state_dict_restores_configuration_and_state() -> None:
    X = _stream(200)
    a = INBC(alpha=2.0, kappa0=0.05, nu0=6.0, prior="frozen", realloc="local", random_state=9, warmup=50).fit(X)
    b = INBC().load_state_dict(a.state_dict())
    assert (b.alpha, b.kappa0, b.nu0, b.prior, b.random_state, b.warmup) == (2.0, 0.05, 6.0, "frozen", 9, 50)
    _assert_same_model(a, b)
    np.testing.assert_array_equal(a.predict(X[:20]), b.predict(X[:20]))
    empty = INBC().load_state_dict(INBC(alpha=3.0).state_dict())
    assert empty.alpha == 3.0 and empty.n_clusters_ == 0


def test_save_is_atomic_safetensors_without_pickle(tmp_path, monkeypatch) -> None:
    model = INBC().fit(_stream(100))
    path = tmp_path / "m.safetensors"
    model.save(path)
    old = path.read_bytes()
    tensors = load_file(str(path))  # plain safetensors: tensors only, nothing executable
    assert all(isinstance(v, torch.Tensor) for v in tensors.values())
    assert sorted(os.listdir(tmp_path)) == ["m.safetensors"]  # no temporary file left behind

    class Boom(RuntimeError):
        pass

    def crash(fd):
        raise Boom("disk full")

    model.partial_fit(_stream(10, seed=1))
    monkeypatch.setattr(os, "fsync", crash)  # a crash mid-write, before the new file is durable ...
    with pytest.raises(Boom):
        model.save(path)
    assert path.read_bytes() == old  # ... leaves the previous file whole
    assert sorted(os.listdir(tmp_path)) == ["m.safetensors"]


def test_load_rejects_files_that_are_not_models(tmp_path) -> None:
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="cannot read"):
        INBC.load(bad)
    with pytest.raises(ValueError, match="lacks"):
        INBC().load_state_dict({"config.alpha": torch.tensor(1.0)})


def test_a_bad_state_dict_is_rejected_and_the_model_kept() -> None:
    model = INBC().fit(_stream(120))
    before = model.state_dict()
    bad = dict(before)
    bad["cluster.mean"] = torch.zeros(1, 7, dtype=torch.float64)  # wrong shape
    with pytest.raises(ValueError, match="inconsistent"):
        model.load_state_dict(bad)
    _assert_same_model(model, INBC().load_state_dict(before))
    model.partial_fit(_stream(5, seed=2))  # still usable


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_saved_model_follows_the_umask(tmp_path, umask, mode):
    import stat

    model = INBC(random_state=0).partial_fit(np.random.default_rng(0).normal(size=(20, 3)))
    old = os.umask(umask)
    try:
        path = model.save(tmp_path / "m.safetensors")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == mode
