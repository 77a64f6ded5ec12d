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
from typing import Any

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
    def bfloat16(folder: Path) -> Path:
        bad = dict(tensors)
        bad[inbc_key] = bad[inbc_key].to(torch.bfloat16)
        return forge(folder / "bf16.safetensors", bad, metadata)

    def memory_values(name: str, key: str, value: float) -> Callable[[Path], Path]:
        def go(folder: Path) -> Path:
            k = next(k for k in tensors if k.endswith(f"memory.{key}") and tensors[k].numel())
            bad = dict(tensors)
            bad[k] = bad[k].clone()
            bad[k].view(-1)[0] = value
            return save(folder / name, bad, metadata)
        return go

    corpus += [
        ("bfloat16 tensor", bfloat16, ("bf16.safetensors", "bfloat16")),
        (
            "negative bins",
            memory_values("negbins.safetensors", "features", -1.0),
            ("negbins.safetensors", "negative bin"),
        ),
        ("label 42", memory_values("label42.safetensors", "labels", 42), ("label42.safetensors", "labels hold [42]")),
    ]
    if count_key is not None:
        corpus.append(("forged cluster count", forged_count, ("forged.safetensors",)))
    return corpus


def _top_records(data: bytes) -> list[tuple[int, int]]:
    """``(byte, opcode)`` of a whole MCAP file's top-level records."""
    pos, out = 8, []
    while pos < len(data) - 8:
        out.append((pos, data[pos]))
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return out


def _ours_with(name: str, topic: str, title: str, payload: dict) -> Callable[[Path], Path]:
    """A recording of ours (format 2) holding one malformed JSON message."""
    def go(folder: Path) -> Path:
        from onboard.recording.recorder import Recorder

        with Recorder(folder / name, metadata={"mode": "sim"}, flush_s=0.0) as rec:
            rec._json(topic, title, payload, 1.0)
        return folder / name
    return go


def _ours_with_output(name: str, topic: str, log: Callable[[Any], None]) -> Callable[[Path], Path]:
    """A recording of ours (format 2): one good IMU sample, then what ``log(recorder)`` writes on
    an output topic (``topic``, for the reader)."""
    def go(folder: Path) -> Path:
        from drivers.messages import ImuSample
        from onboard.recording.recorder import Recorder

        with Recorder(folder / name, metadata={"mode": "sim"}, flush_s=0.0) as rec:
            rec.write_input(ImuSample(t_host=1.0, accel=(0.0, 0.0, 9.8), gyro=(0.0, 0.0, 0.0)))
            log(rec)
        return folder / name
    return go


def _protobuf_bytes(topic: str, message: str, data: bytes) -> Callable[[Any], None]:
    """Log raw ``data`` on ``topic`` in the Foxglove protobuf schema ``message`` (``Grid``, ...)."""
    def log(rec: Any) -> None:
        import foxglove
        from foxglove import messages as fm

        schema = getattr(fm, message).get_schema()
        rec.sinks.log(topic, lambda t, context: foxglove.Channel(t, message_encoding="protobuf", schema=schema,
                                                                 context=context), data, rec._ns(1.0))
    return log


def export_corpus() -> list[Entry]:
    """Recordings of ours whose inputs are good and an output topic is not (``export-ros2``
    converts the outputs too): a JSON message against its schema, protobuf that does not parse,
    and protobuf that parses to what cannot be a grid."""
    from foxglove import messages as fm

    return [
        (
            "/state with a string for x",
            _ours_with_output("state.mcap", "/state", lambda rec: rec._json(
                "/state", "inbc.VehicleState", {"t_host": 1.0, "x": "far", "y": 0, "yaw": 0, "speed": 0}, 1.0)),
            ("state.mcap", "message 1 on /state", "x must be number"),
        ),
        (
            "garbled /traversability/grid",
            _ours_with_output("grid.mcap", "/traversability/grid",
                              _protobuf_bytes("/traversability/grid", "Grid", b"\xff\xff\xff\x01garbage")),
            ("grid.mcap", "message 1 on /traversability/grid", "foxglove.Grid"),
        ),
        (
            "a grid of no columns",
            _ours_with_output("columns.mcap", "/traversability/grid", _protobuf_bytes(
                "/traversability/grid", "Grid", fm.Grid(column_count=0, data=b"12345678").encode())),
            ("columns.mcap", "message 1 on /traversability/grid", "malformed"),
        ),
        (
            "garbled /tf",
            _ours_with_output("tf.mcap", "/tf", _protobuf_bytes("/tf", "FrameTransforms", b"\x0a\xff\xff\xff\xff")),
            ("tf.mcap", "message 1 on /tf", "foxglove.FrameTransforms"),
        ),
    ]


def _zstd_bomb(folder: Path) -> Path:
    """A recording of ours whose one zstd chunk (33 bytes) declares 1 GiB uncompressed."""
    import zstandard
    from mcap.writer import Writer

    path = folder / "bomb.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(library="inbc-onboard")
        w.add_metadata("inbc", {"program": "inbc-onboard", "format": "2", "mode": "sim"})
        w.finish()
    data = path.read_bytes()
    end = next(pos for pos, op in _top_records(data) if op == 0x0F)
    blob = zstandard.ZstdCompressor().compress(b"\x00" * 4096)
    chunk = (b"\x00" * 16 + (2**30).to_bytes(8, "little") + b"\x00" * 4 + (4).to_bytes(4, "little") + b"zstd"
             + len(blob).to_bytes(8, "little") + blob)
    path.write_bytes(data[:end] + b"\x06" + len(chunk).to_bytes(8, "little") + chunk + data[end:])
    return path


def recording_corpus(good: Path) -> list[Entry]:
    data = good.read_bytes()
    chunk = next(pos for pos, op in _top_records(data) if op == 0x06)
    forged = data[:chunk + 1] + (3 * 2**30).to_bytes(8, "little") + data[chunk + 9:]

    return [
        ("record length 3 GiB", write("length.mcap", forged), ("length.mcap", "corrupt", "declares 3221225472 bytes")),
        ("zstd chunk declaring 1 GiB", _zstd_bomb, ("bomb.mcap", "declares 1073741824 bytes uncompressed")),
        (
            "malformed /imu",
            _ours_with("imu.mcap", "/imu", "inbc.ImuSample", {"t_host": 1.0, "accel": "up", "gyro": [0, 0, 0]}),
            ("imu.mcap", "message 0 on /imu", "accel"),
        ),
        (
            "/imu without gyro",
            _ours_with("gyro.mcap", "/imu", "inbc.ImuSample", {"t_host": 1.0, "accel": [0, 0, 9.8]}),
            ("gyro.mcap", "on /imu", "gyro"),
        ),
        (
            "/truth not a PNG",
            _ours_with("truth.mcap", "/truth", "inbc.FrameTruth", {"t_host": 1.0, "frame_id": 0, "png": "aGVsbG8="}),
            ("truth.mcap", "on /truth", "PNG"),
        ),
        (
            "/status of an unknown state",
            _ours_with(
                "status.mcap", "/status", "inbc.DeviceStatus", {"t_host": 1.0, "device": "imu", "state": "exploded"}
            ),
            ("status.mcap", "on /status", "state"),
        ),
        ("text named .mcap", write("text.mcap", b"hello, not a recording\n" * 10), ("text.mcap",)),
        ("empty recording", write("empty.mcap", b""), ("empty.mcap",)),
        ("random recording", write("random.mcap", os.urandom(8192)), ("random.mcap",)),
        (
            "garbled chunk",
            write("garbled.mcap", data[:4096] + bytes(b ^ 0x5A for b in data[4096:8192]) + data[8192:]),
            ("garbled.mcap",),
        ),
    ]


def config_corpus() -> list[Entry]:
    return [
        ("tiny grid cells", write("grid.toml", b"[grid]\nresolution_m = 1e-9\n"), ("grid.toml", "grid.resolution_m")),
        ("huge world", write("world.toml", b"[sim]\nenv_length_m = 1e9\n"), ("world.toml", "sim.env_length_m")),
        ("negative seed", write("seed.toml", b"[sim]\nseed = -1\n"), ("seed.toml", "sim.seed")),
        (
            "unknown device",
            write("fresh.toml", b'[perception]\nrequire_fresh = ["imu", "lidar"]\n'),
            ("fresh.toml", "lidar"),
        ),
        ("not UTF-8", write("latin.toml", b"[sim]\n# caf\xe9\nseed = 1\n"), ("latin.toml",)),
        ("deep nesting", write("deep.toml", b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n"), ("deep.toml",)),
        ("not TOML", write("broken.toml", b"[sim\nseed = = 1\n"), ("broken.toml",)),
        (
            "400-digit integer",
            write("digits.toml", b"[sim]\nseed = " + b"9" * 400 + b"\n"),
            ("digits.toml", "sim.seed"),
        ),
        (
            "400-digit float key",
            write("digitsf.toml", b"[sim]\nspeed_mps = " + b"9" * 400 + b"\n"),
            ("digitsf.toml", "sim.speed_mps"),
        ),
        ("YAML alias bomb", write("bomb.yaml", _alias_bomb()), ("bomb.yaml", "aliases expanded")),
        (
            "YAML duplicate keys",
            write("dup.yaml", b"sim:\n  seed: 1\nsim:\n  seed: 2\n"),
            ("dup.yaml", "duplicate key 'sim'"),
        ),
        (
            "2,000 memories",
            write(
                "memories.toml",
                b"[learner]\nmemories_s = [" + ", ".join(f"{1 + i * 0.5}" for i in range(2000)).encode() + b"]\n",
            ),
            ("memories.toml", "learner.memories_s", "2000"),
        ),
        (
            "deep calibration YAML",
            _calibration("extrinsics", "deep.yaml", b"a: " + b"[" * 100_000 + b"]" * 100_000 + b"\n"),
            ("deep.yaml", "nested deeper"),
        ),
        (
            "list-shaped extrinsics",
            _calibration("extrinsics", "list.yaml", b"- 1\n- 2\n"),
            ("list.yaml", "top level must be a mapping"),
        ),
        (
            "calibration alias bomb",
            _calibration("camera_info", "cambomb.yaml", _alias_bomb()),
            ("cambomb.yaml", "aliases expanded"),
        ),
    ]


def _alias_bomb() -> bytes:
    """About 1 KB of YAML describing 9^9 values."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    return ("\n".join(lines) + "\n").encode()


def _calibration(key: str, name: str, content: bytes) -> Callable[[Path], Path]:
    """A configuration whose ``calibration.KEY`` names the file ``name`` holding ``content``."""
    def go(folder: Path) -> Path:
        (folder / name).write_bytes(content)
        (folder / f"cal_{key}.toml").write_text(f'[calibration]\n{key} = "{name}"\n')
        return folder / f"cal_{key}.toml"
    return go
