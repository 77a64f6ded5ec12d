"""The project shipped to Ray workers with the job's ``runtime_env``: the workers import the
uploaded copy of the project's packages, not the installed checkout."""
from __future__ import annotations

from pathlib import Path

import pytest

from onboard.fleet.runtime_env import PROJECT_PACKAGES, project_runtime_env

ray = pytest.importorskip("ray")  # the fleet extra

ROOT = Path(__file__).resolve().parents[1]


def test_the_runtime_env_lists_every_package_the_replay_imports():
    env = project_runtime_env()
    assert [Path(p) for p in env["py_modules"]] == [ROOT / name for name in PROJECT_PACKAGES]
    assert "__pycache__" in env["excludes"]
    import onboard.fleet.ray_replay  # noqa: F401 - what a replay task needs, and all it imports of the project

    imported = {m.split(".")[0] for m in __import__("sys").modules if m.split(".")[0] in
                {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}}
    assert imported - {"tests", "bench"} <= set(PROJECT_PACKAGES)


def test_workers_run_the_shipped_copy(tmp_path, monkeypatch):
    def where() -> dict:  # defined here: pickled by value, this test module is not on the workers
        import onboard.fleet.ray_replay
        from onboard.fleet.ray_replay import FleetTask, replay_task

        failed = replay_task(FleetTask(0, "/nonexistent/drive.mcap", "drive", "default", out_dir=out_dir))
        return {"onboard": onboard.fleet.ray_replay.__file__, "status": failed["status"], "error": failed["error"]}

    out_dir = str(tmp_path / "probe")
    monkeypatch.chdir(tmp_path)  # Ray puts the driver's directory on the workers' path: not the checkout
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, runtime_env=project_runtime_env())
    try:
        where = ray.get(ray.remote(num_cpus=1, max_retries=0)(where).remote(), timeout=180)
    finally:
        ray.shutdown()
    shipped = Path(where["onboard"]).resolve()
    assert ROOT not in shipped.parents  # imported from Ray's upload, not from this checkout
    assert shipped.name == "ray_replay.py" and shipped.parent.name == "fleet" and shipped.parents[1].name == "onboard"
    assert where["status"] == "failed" and "recording not found" in where["error"]
