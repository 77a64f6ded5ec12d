"""Model files: a dict of tensors and string metadata as safetensors, written atomically and read
back only after the file has been checked.

Save (:func:`save`): refuses non-finite values; serialises with ``safetensors``; stores in the
metadata a SHA-256 over the tensor table (names, dtypes, shapes, offsets) and the payload;
writes a temporary file in the target's folder (created with mode 0666 minus the process umask),
fsyncs it, renames it over the target and fsyncs the folder, so a crash leaves the old file or
the new one, never a mix. A killed save can leave its temporary file; :func:`clean_orphans`
removes those whose process is gone.

Load (:func:`load`): parses the safetensors header itself before ``safetensors`` allocates
anything: the 8-byte little-endian header length bounded by the file size, the JSON table, each
tensor's dtype, shape and offsets against the payload size (contiguous, no gaps, no overlap);
then verifies the checksum, loads, and checks every floating tensor is finite. Every failure is
one :class:`ModelFileError` naming the file and the problem.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import secrets
from collections.abc import Mapping
from pathlib import Path

import torch

CHECKSUM_KEY = "inbc.sha256"
TMP_SUFFIX = ".inbc-partial"
MAX_HEADER = 100 << 20  # bytes; safetensors' own limit
# safetensors dtype name -> bytes per element
ITEMSIZE = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U8": 1, "BOOL": 1}
#: the dtypes :func:`load` returns (half precision is refused by name: numpy has no bfloat16)
READ_DTYPES = frozenset({torch.float64, torch.float32, torch.int64, torch.int32, torch.int16, torch.int8, torch.uint8,
                         torch.bool})


class ModelFileError(ValueError):
    """A model file that cannot be read or written; the message names the file and the problem."""

    def __init__(self, path: str | os.PathLike, problem: str, action: str = "read") -> None:
        super().__init__(f"cannot {action} {path}: {problem}")
        self.path, self.problem = Path(path), problem


def _digest(table: Mapping, payload: bytes | memoryview) -> str:
    h = hashlib.sha256(json.dumps(table, sort_keys=True, separators=(",", ":")).encode())
    h.update(payload)
    return h.hexdigest()


def _split(blob: bytes) -> tuple[dict, bytes]:
    n = int.from_bytes(blob[:8], "little")
    return json.loads(blob[8 : 8 + n]), blob[8 + n :]


def save(
    path: str | os.PathLike, tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, str] | None = None
) -> Path:
    """Write ``tensors`` (and string ``metadata``) to ``path`` atomically; returns the path."""
    from safetensors.torch import save as to_bytes

    path = Path(path)
    out = {}
    for key, t in tensors.items():
        if not isinstance(t, torch.Tensor):
            raise ModelFileError(path, f"{key} is a {type(t).__name__}, not a tensor", "save")
        t = t.detach().cpu().contiguous()
        if t.dtype.is_floating_point and not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            raise ModelFileError(path, f"{key} holds {bad} non-finite value(s); nothing was written", "save")
        out[key] = t
    meta = {str(k): str(v) for k, v in (metadata or {}).items()}
    table, payload = _split(to_bytes(out, metadata=meta or None))
    table.pop("__metadata__", None)
    meta[CHECKSUM_KEY] = _digest(table, payload)
    _write_atomic(path, to_bytes(out, metadata=meta))
    return path


def _write_atomic(path: Path, blob: bytes) -> None:
    folder = path.parent
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    except OSError as exc:
        raise ModelFileError(path, f"cannot create a file in {folder}: {exc.strerror}", "save") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    dfd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def clean_orphans(folder: str | os.PathLike) -> list[Path]:
    """Remove temporary files of saves into ``folder`` whose process no longer runs; returns them."""
    removed = []
    for p in Path(folder).glob(f".*{TMP_SUFFIX}"):
        try:
            pid = int(p.name[: -len(TMP_SUFFIX)].rsplit(".", 2)[-2])
        except (ValueError, IndexError):
            continue
        if pid != os.getpid() and _alive(pid):
            continue
        if pid == os.getpid():
            continue  # a save of this process may be in progress in another thread
        p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _check_table(path: Path, header: dict, payload_size: int) -> dict:
    """The tensor entries of a parsed header, each checked against the payload size."""
    spans = []
    for key, e in header.items():
        if not isinstance(e, dict) or set(e) != {"dtype", "shape", "data_offsets"}:
            raise ModelFileError(path, f"header entry {key!r} is not a tensor description")
        dtype, shape, offsets = e["dtype"], e["shape"], e["data_offsets"]
        if dtype not in ITEMSIZE:
            raise ModelFileError(path, f"tensor {key!r} has an unsupported dtype {dtype!r}")
        if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
            raise ModelFileError(path, f"tensor {key!r} has an invalid shape {shape!r}")
        if (not isinstance(offsets, list) or len(offsets) != 2 or not all(isinstance(o, int) for o in offsets)
                or not 0 <= offsets[0] <= offsets[1] <= payload_size):
            raise ModelFileError(
                path, f"tensor {key!r} has offsets {offsets!r} outside the {payload_size}-byte payload"
            )
        if math.prod(shape) * ITEMSIZE[dtype] != offsets[1] - offsets[0]:
            raise ModelFileError(path, f"tensor {key!r} of shape {shape} and dtype {dtype} does not fill its "
                                       f"{offsets[1] - offsets[0]} bytes")
        spans.append((offsets[0], offsets[1], key))
    end = 0
    for begin, stop, key in sorted(spans):
        if begin != end:
            raise ModelFileError(path, f"tensor {key!r} starts at byte {begin}, expected {end} (gap or overlap)")
        end = stop
    if end != payload_size:
        raise ModelFileError(path, f"the tensors cover {end} of the {payload_size} payload bytes")
    return header


def _read_header(path: Path, f, size: int) -> tuple[dict, dict[str, str], int]:
    if size == 0:
        raise ModelFileError(path, "the file is empty")
    if size < 8:
        raise ModelFileError(path, f"{size} bytes is too short for a safetensors file")
    n = int.from_bytes(f.read(8), "little")
    if n > size - 8 or n > MAX_HEADER:
        raise ModelFileError(path, f"header length {n} exceeds the file size ({size} bytes): "
                                   "not a safetensors file, or truncated")
    try:
        header = json.loads(f.read(n))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ModelFileError(path, "the header is not JSON: not a safetensors file") from None
    if not isinstance(header, dict):
        raise ModelFileError(path, "the header is not a JSON object")
    meta = header.pop("__metadata__", None) or {}
    if not isinstance(meta, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in meta.items()):
        raise ModelFileError(path, "the metadata is not a map of strings")
    return header, meta, 8 + n


def load(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """``(tensors, metadata)`` of a file written by :func:`save`, after every check."""
    from safetensors import SafetensorError
    from safetensors.torch import load as from_bytes

    path = Path(path)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            header, meta, start = _read_header(path, f, size)
            table = _check_table(path, header, size - start)
            f.seek(0)
            blob = f.read()
    except FileNotFoundError:
        raise ModelFileError(path, "file not found") from None
    except IsADirectoryError:
        raise ModelFileError(path, "a folder, not a file") from None
    except OSError as exc:
        raise ModelFileError(path, exc.strerror or str(exc)) from None
    if len(blob) != size:
        raise ModelFileError(path, "the file changed while it was read")
    if CHECKSUM_KEY not in meta:
        raise ModelFileError(
            path, f"no payload checksum ({CHECKSUM_KEY}) in the metadata: not written by inbc.model_file"
        )
    if _digest(table, memoryview(blob)[start:]) != meta[CHECKSUM_KEY]:
        raise ModelFileError(path, "checksum mismatch: the file is corrupt")
    try:
        tensors = from_bytes(blob)
    except SafetensorError as exc:
        raise ModelFileError(path, f"safetensors refused it: {exc}") from None
    for key, t in tensors.items():
        if t.dtype not in READ_DTYPES:
            raise ModelFileError(path, f"tensor {key!r} is {str(t.dtype).removeprefix('torch.')}: this program reads "
                                       "float32, float64, integer and bool tensors (convert it, or save it again)")
        if t.dtype.is_floating_point and not bool(torch.isfinite(t).all()):
            raise ModelFileError(path, f"tensor {key!r} holds {int((~torch.isfinite(t)).sum())} non-finite value(s)")
    del meta[CHECKSUM_KEY]
    return tensors, meta
