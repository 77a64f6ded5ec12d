"""The classification-cost benchmark runs and its float32 distances stay close to float64."""
from __future__ import annotations

from bench.classify_cost import run


def test_rows_cover_the_pieces_and_float32_stays_close(shared_data):
    rows = run(repeats=1)
    pieces = [r["piece"] for r in rows]
    assert len(rows) == 6 and any("adjacency" in p for p in pieces) and any("smoothing" in p for p in pieces)
    assert all(r["ms"] > 0 for r in rows)
    diffs = [r["max_abs_diff"] for r in rows if "max_abs_diff" in r]
    assert len(diffs) == 2 and max(diffs) < 1e-4
