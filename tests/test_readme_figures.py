"""The README's tables of figures are the committed results' (bench.readme_tables)."""
from __future__ import annotations

import copy
import json

from bench._common import RESULTS, ROOT
from bench.readme_tables import readme_tables, ycor_table
from bench.ycor_learning import DEFAULT_NAME


def test_the_readme_holds_the_tables_generated_from_the_results():
    readme = (ROOT / "README.md").read_text()
    for table in readme_tables():
        assert table in readme, "run python -m bench.readme_tables --write"


def test_a_changed_result_changes_the_table():
    results = json.loads((RESULTS / "ycor_selfsupervised.json").read_text())
    moved = copy.deepcopy(results)
    moved["comparison"]["train"]["rows"][DEFAULT_NAME]["all"]["near_field"]["auc"] = 0.5
    assert "**0.500 / " in ycor_table(moved) and ycor_table(moved) != ycor_table(results)
