"""A corpus of bad inputs, generated at test time from one good model file and one good
recording: each entry is ``(name, write(folder) -> path, words the one-line refusal must hold)``.

Used by ``tests/test_bad_input_corpus.py``, which runs every entry through the command line.
"""
from __future__ import annotations

import json
import os
import pickle
from collections.abc import Callable
from pathlib import Path

import torch
from safetensors.torch import save as st_save
from safetensors.torch import save_file

from inbc.model_file import CHECKSUM_KEY, _digest, load, save

Entry = tuple[str, Callable[[Path], Path], tuple[str, ...]]


def forge(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> Path:
    """Valid safetensors with a valid checksum around tensors ``save`` itself would refuse."""
    blob = st_save(tensors)
    n = int.from_bytes(blob[:8], "little")
    table = json.loads(blob[8: 8 + n])
    table.pop("__metadata__", None)
    save_file(tensors, str(path), metadata={**metadata, CHECKSUM_KEY: _digest(table, blob[8 + n:])})
    return path


def write(name: str, content: bytes) -> Callable[[Path], Path]:
    """An entry's writer: ``content`` as ``folder / name``."""
    def go(folder: Path) -> Path:
        (folder / name).write_bytes(content)
        return folder / name
    return go


def model_corpus(good: Path) -> list[Entry]:
    """Corrupt onboard models made from the good one ``good``."""
    blob = good.read_bytes()
    tensors, metadata = load(good)
    metadata = {k: v for k, v in metadata.items() if k != CHECKSUM_KEY}
    inbc_key = next(k for k in tensors if ".inbc." in k and tensors[k].is_floating_point() and tensors[k].numel() > 1)
    count_key = next((k for k in tensors if k.endswith("n_clusters") or k.endswith("state.n_clusters")), None)

    def nan_points(folder: Path) -> Path:
        bad = dict(tensors)
        bad[inbc_key] = bad[inbc_key].clone()
        bad[inbc_key].view(-1)[0] = float("nan")
        return forge(folder / "nan.safetensors", bad, metadata)

    def nan_projector(folder: Path) -> Path:
        key = next(k for k in tensors if k.startswith("projector.") and tensors[k].is_floating_point())
        bad = dict(tensors)
        bad[key] = bad[key].clone()
        bad[key].view(-1)[0] = float("inf")
        return forge(folder / "nan_projector.safetensors", bad, metadata)

    def missing_key(folder: Path) -> Path:
        key = next(k for k in tensors if k.endswith("memory.frames"))
        return save(folder / "missing.safetensors", {k: v for k, v in tensors.items() if k != key}, metadata)

    def forged_count(folder: Path) -> Path:
        bad = dict(tensors)
        bad[count_key] = torch.full_like(bad[count_key], 10 ** 9)
        return save(folder / "forged.safetensors", bad, metadata)

    corpus: list[Entry] = [
        ("empty model", write("empty.safetensors", b""), ("empty.safetensors",)),
        ("truncated model", write("truncated.safetensors", blob[: len(blob) // 2]), ("truncated.safetensors",)),
        ("random bytes", write("random.safetensors", os.urandom(4096)), ("random.safetensors",)),
        ("pickle", write("pickle.safetensors", pickle.dumps({"weights": [1.0, 2.0]})), ("pickle.safetensors",)),
        ("bit flip", write("flip.safetensors", blob[:-3] + bytes([blob[-3] ^ 0x10]) + blob[-2:]),
         ("flip.safetensors", "checksum")),
        ("NaN points", nan_points, ("nan.safetensors",)),
        ("inf in the projector", nan_projector, ("nan_projector.safetensors",)),
        ("missing key", missing_key, ("missing.safetensors",)),
    ]
    if count_key is not None:
        corpus.append(("forged cluster count", forged_count, ("forged.safetensors",)))
    return corpus


def recording_corpus(good: Path) -> list[Entry]:
    data = good.read_bytes()

    return [
        ("text named .mcap", write("text.mcap", b"hello, not a recording\n" * 10), ("text.mcap",)),
        ("empty recording", write("empty.mcap", b""), ("empty.mcap",)),
        ("random recording", write("random.mcap", os.urandom(8192)), ("random.mcap",)),
        ("garbled chunk", write("garbled.mcap", data[:4096] + bytes(b ^ 0x5A for b in data[4096:8192]) + data[8192:]),
         ("garbled.mcap",)),
    ]


def config_corpus() -> list[Entry]:
    return [
        ("tiny grid cells", write("grid.toml", b"[grid]\nresolution_m = 1e-9\n"), ("grid.toml", "grid.resolution_m")),
        ("huge world", write("world.toml", b"[sim]\nenv_length_m = 1e9\n"), ("world.toml", "sim.env_length_m")),
        ("negative seed", write("seed.toml", b"[sim]\nseed = -1\n"), ("seed.toml", "sim.seed")),
        ("unknown device", write("fresh.toml", b'[perception]\nrequire_fresh = ["imu", "lidar"]\n'),
         ("fresh.toml", "lidar")),
        ("not UTF-8", write("latin.toml", b"[sim]\n# caf\xe9\nseed = 1\n"), ("latin.toml",)),
        ("deep nesting", write("deep.toml", b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n"), ("deep.toml",)),
        ("not TOML", write("broken.toml", b"[sim\nseed = = 1\n"), ("broken.toml",)),
    ]
