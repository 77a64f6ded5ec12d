"""The project shipped to a Ray cluster's workers: the job's ``runtime_env``.

:func:`project_runtime_env` lists the project's top-level packages as Ray ``py_modules``: Ray
zips each folder once per job, uploads it to the cluster and puts it on every worker's
``sys.path``, so a node needs no copy of the project, only the third-party packages (the same
Python and Ray as the driver, and ``requirements.lock`` installed: Ray's ``pip`` field would
build a virtualenv with torch and its wheels on every node for every new environment, so it is
left to the node's image). ``py_modules`` rather than ``working_dir``: the workers keep the
driver's working directory semantics of the paths given (recordings, models), nothing is
``chdir``-ed.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

__all__ = ["PROJECT_PACKAGES", "project_runtime_env"]

# what a replay imports of the project (the wheel's packages; bench and tests stay behind)
PROJECT_PACKAGES = ("onboard", "inbc", "perception", "estimation", "datasets", "drivers", "calibration", "hil_mocks")
_EXCLUDES = ["__pycache__", "*.pyc"]


def _folder(package: str) -> str:
    path = importlib.import_module(package).__file__
    assert path is not None, f"{package} is a namespace package"
    return str(Path(path).parent)


def project_runtime_env(packages: tuple[str, ...] = PROJECT_PACKAGES) -> dict[str, Any]:
    """``{"py_modules": [folder of each package], "excludes": [...]}`` for ``ray.init(runtime_env=...)``.

    The folders are those this process imports the packages from, so the workers run the code the
    driver runs (an edited checkout included).
    """
    folders = [_folder(name) for name in packages]
    return {"py_modules": folders, "excludes": list(_EXCLUDES)}
