"""The README's tables of measured figures, generated from the committed results in
``bench/results/`` (so that the README says what the last run measured, and a test fails when
they part).

    python -m bench.readme_tables            # print the tables
    python -m bench.readme_tables --check    # exit 1 when README.md does not hold them
    python -m bench.readme_tables --write    # rewrite them in README.md
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bench._common import RESULTS, ROOT
from bench.ycor_learning import DEFAULT_NAME, KNN_NAME, PU_NAME

__all__ = ["YCOR_ROWS", "readme_tables", "ycor_table"]

#: README row label -> (where in ``ycor_selfsupervised.json``'s train comparison, its name, whole frame shown)
YCOR_ROWS: tuple[tuple[str, str, str, bool], ...] = (
    ("kNN on INBC's clusters and the positive-unlabelled learner in log-odds, the kNN's weight from the ground "
     "(the default learner, onboard and in the benchmarks)", "rows", DEFAULT_NAME, True),
    ("the positive-unlabelled learner alone, with spreading over look-alike superpixels", "rows", PU_NAME, True),
    ("the same without the spreading", "rows", "PU learner, no spreading over look-alikes", True),
    ("the same with a fleet prior (a PU model of the `ycor/tune/` drives' robot labels)",
     "rows", "PU learner + fleet prior (PU on the other split's robot labels, a = 0.5)", True),
    ("the Bhattacharyya kNN on INBC's clusters alone, with the spreading", "rows", KNN_NAME, True),
    ("the kNN with its earlier settings (5 frames, no horizon prior), with the spreading", "rows",
     "kNN, the earlier defaults, with spreading over look-alikes", True),
    ("the same without the spreading", "rows", "kNN, the earlier defaults", True),
    ("the paper's method (eq. 22 labels, plain vote)", "rows",
     "the paper's method (eq. 22 labels, cluster means, k = 3, plain vote; no horizon, row block, smoothing)", True),
    ("image row alone, no learning", "references", "image row (no learning; lower = more traversable)", True),
    ("oracle kNN (every true label of the previous frame)", "rows", "kNN, oracle labels of the previous frame", True),
    ("supervised bound (gradient boosting, every true label of the other blocks, near field)",
     "references", "GBDT, near-field labels, hist + row", False),
)


def _scopes(entry: dict) -> dict:
    """A row's pooled metrics by scope (rows keep them under ``all``, references at the top)."""
    return entry["all"] if "near_field" not in entry else entry


def ycor_table(results: dict) -> str:
    """The README's YCOR table: near field AUC / TPR at 8 % FPR (the default in bold) and the
    whole frame's AUC, on the benchmark blocks."""
    train = results["comparison"]["train"]
    lines = ["| scored on the same superpixels | near field | whole frame AUC |", "| --- | --- | --- |"]
    for i, (label, where, name, whole) in enumerate(YCOR_ROWS):
        scopes = _scopes(train[where][name])
        near_field, frame = scopes["near_field"], scopes["all"]
        near = f"{near_field['auc']:.3f} / {near_field['tpr_at_8fpr']:.3f}"
        whole_auc = f"{frame['auc']:.3f}" if whole else "-"
        lines.append(f"| {label} | {f'**{near}**' if i == 0 else near} | {whole_auc} |")
    return "\n".join(lines)


def readme_tables(results_dir: Path = RESULTS) -> list[str]:
    return [ycor_table(json.loads((results_dir / "ycor_selfsupervised.json").read_text()))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 when README.md does not hold the tables")
    mode.add_argument("--write", action="store_true", help="rewrite the tables in README.md")
    args = ap.parse_args(argv)
    readme = ROOT / "README.md"
    text, tables = readme.read_text(), readme_tables()
    if args.check:
        missing = [t.splitlines()[0] for t in tables if t not in text]
        for head in missing:
            print(f"README.md does not hold the table generated from bench/results (header {head!r}); "
                  "run python -m bench.readme_tables --write", file=sys.stderr)
        return 1 if missing else 0
    if args.write:
        for table in tables:
            header = table.splitlines()[0]
            start = text.index(header)
            end = text.find("\n\n", start)
            text = text[:start] + table + (text[end:] if end >= 0 else "\n")
        readme.write_text(text)
        return 0
    print("\n\n".join(tables))
    return 0


if __name__ == "__main__":
    sys.exit(main())
