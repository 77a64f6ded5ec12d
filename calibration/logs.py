"""Reading the small CSV logs the calibration tools take (stdlib ``csv``: no pandas needed)."""
from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def read_csv_columns(
    path: str | Path, columns: Sequence[str], aliases: dict[str, str] | None = None
) -> dict[str, np.ndarray]:
    """Columns of a CSV with a header, as float arrays; ``aliases`` renames header names.

    Raises ``ValueError`` naming the file and column for a missing column, a non-number, fewer
    than 2 rows, or a ``t`` column that goes backwards.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"log not found: {path}")
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        header = [(aliases or {}).get(h.strip(), h.strip()) for h in (reader.fieldnames or [])]
        missing = [c for c in columns if c not in header]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (header: {', '.join(header) or 'none'})")
        rows = list(csv.reader(handle))
    index = {name: header.index(name) for name in columns}
    out = {}
    for name in columns:
        try:
            out[name] = np.array([float(row[index[name]]) for row in rows if row])
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{path}: column {name}: not a number in some row ({exc})") from None
    if len(out[columns[0]]) < 2:
        raise ValueError(f"{path}: needs at least 2 rows, got {len(out[columns[0]])}")
    if np.any(np.diff(out["t"]) < 0):
        raise ValueError(f"{path}: column t: time goes backwards")
    return out
