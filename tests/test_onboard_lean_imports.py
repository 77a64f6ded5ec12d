"""The onboard process keeps pandas out (``onboard.service.lean_imports``): scikit-learn would
load it only to recognise data frames. Kept out, an optional import of it fails as if it were not
installed, a module already imported is left alone, and scikit-learn's learners still fit."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

from onboard.service.lean_imports import keep_out

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ABSENT = "inbc_test_module_that_was_never_imported"


def test_a_module_kept_out_cannot_be_imported_and_one_already_imported_is_left_alone():
    before = list(sys.meta_path)
    try:
        assert keep_out((ABSENT, "json")) == [ABSENT]  # json is imported already
        assert keep_out((ABSENT,)) == []  # once is enough
        with pytest.raises(ModuleNotFoundError, match="kept out"):
            importlib.import_module(ABSENT)
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(ABSENT + ".sub")
        assert ABSENT not in sys.modules and importlib.import_module("json") is sys.modules["json"]
    finally:
        sys.meta_path[:] = before


def test_python_m_onboard_imports_scikit_learn_without_pandas():
    assert importlib.util.find_spec("pandas") is not None, "pandas (the bench extra) is installed here"
    # what python -m onboard --help runs; at the exit, which modules it holds
    code = """
import atexit, runpy, sys
atexit.register(lambda: print(sorted(m for m in ("pandas", "sklearn.base") if m in sys.modules)))
sys.argv = ["onboard", "--help"]
runpy.run_module("onboard", run_name="__main__", alter_sys=True)
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "['sklearn.base']", done.stdout[-500:]


def test_the_pu_learner_fits_and_predicts_with_pandas_kept_out():
    code = """
import sys
import numpy as np
from onboard.service.lean_imports import keep_out
assert keep_out() == ["pandas"]
from inbc import PULogistic
rng = np.random.default_rng(0)
X = np.abs(np.r_[rng.normal(0, 1, (40, 4)), rng.normal(3, 1, (40, 4))])
y = np.r_[np.ones(20), -np.ones(20), np.zeros(10), -np.ones(30)].astype(int)
p = PULogistic(blocks=[slice(0, 4)]).fit(X, y).predict_proba(X)[:, 1]
assert p[:20].mean() > p[40:].mean(), p
assert "pandas" not in sys.modules and "sklearn.linear_model" in sys.modules
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_the_console_script_runs_what_python_m_onboard_runs():
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "inbc-onboard"]
    assert script.value == "onboard.__main__:run"
    from onboard.__main__ import run

    assert script.load() is run
