"""``python -m onboard fleet``: recordings replayed on local Ray give the sequential numbers bit for
bit; a recording that fails is reported and the others go on; variants and the fleet prior reach
the pipeline; a truncated recording is not ``ok``; the exit code says what replayed."""
from __future__ import annotations

import json

import pytest

from onboard.cli import main
from onboard.config.vehicle import Config
from onboard.fleet.drives import simulate_fleet
from onboard.fleet.report import deterministic_numbers

pytest.importorskip("ray")  # the fleet extra (the Makefile installs it with the tests)

# two tiny drives: 6 m environments, 8 s each (about 32 camera frames), routes drawn from the seeds
TINY = Config().replace(sim={"env_length_m": 6.0, "max_duration_s": 8.0})


@pytest.fixture(scope="module")
def recordings(tmp_path_factory, shared_data):
    return [str(p) for p in simulate_fleet(tmp_path_factory.mktemp("fleet"), 2, TINY, first_seed=1)]


def _fleet(argv, capsys) -> dict:
    assert main(["fleet", *argv]) == 3  # one of the three failed, the others replayed
    out = capsys.readouterr()
    assert "[fleet] 3/3 done, 0 running, 1 failed" in out.err  # progress: done, running, failed
    return out.out


def test_fleet_on_local_ray_gives_the_sequential_numbers(recordings, tmp_path, capsys):
    missing = str(tmp_path / "gone.mcap")
    seq_text = _fleet([*recordings, missing, "--sequential", "--out", str(tmp_path / "seq")], capsys)
    ray_text = _fleet([*recordings, missing, "--workers", "2", "--out", str(tmp_path / "ray")], capsys)
    seq = json.loads((tmp_path / "seq" / "fleet.json").read_text())
    on_ray = json.loads((tmp_path / "ray" / "fleet.json").read_text())
    assert (seq["mode"], on_ray["mode"]) == ("sequential", "ray")
    assert deterministic_numbers(seq) == deterministic_numbers(on_ray)  # bit for bit (floats through JSON)

    ok = [r for r in on_ray["recordings"] if r["status"] == "ok"]
    assert [r["name"] for r in ok] == ["drive-1", "drive-2"]
    assert len({r["pid"] for r in ok}) == 2  # two workers, one task each
    assert all(r["frames"] > 20 and r["cpu_ms_per_frame"] > 0 for r in ok)
    assert all(set(r["pooled_auc"]) == {"5s", "100s"} for r in ok)
    # the two seeds drew different drives
    assert ok[0]["environment_changes"] != ok[1]["environment_changes"]
    assert ok[0]["pooled_auc"] != ok[1]["pooled_auc"]
    for r in ok:  # each task wrote its own outputs
        assert (tmp_path / "ray" / r["name"] / "summary.json").is_file()

    pooled = on_ray["pooled"][0]
    assert pooled["recordings"] == 2 and pooled["failed"] == 1
    assert pooled["frames"] == sum(r["frames"] for r in ok)
    assert 0.0 <= pooled["pooled_auc"]["5s"] <= 1.0
    assert pooled["adapt_s"]["5s"]["of"] >= 2  # each drive changes environment at least once
    [failure] = on_ray["failures"]
    assert failure["recording"] == missing and "recording not found" in failure["error"]
    for text in (seq_text, ray_text):
        assert "| drive-1 | default | ok |" in text and "| gone | default | failed |" in text
        assert "### Failures" in text


def test_a_variant_runs_beside_the_recorded_configuration(recordings, tmp_path, capsys):
    assert main(["fleet", recordings[0], "--sequential", "--out", str(tmp_path),
                 "--variant", "perception.smoothing=0.0"]) == 0
    capsys.readouterr()
    fleet = json.loads((tmp_path / "fleet.json").read_text())
    default, variant = fleet["recordings"]
    assert (default["variant"], variant["variant"]) == ("default", "perception.smoothing=0.0")
    assert variant["overrides"]["perception"] == {"smoothing": 0.0}
    assert default["frames"] == variant["frames"]
    assert default["rows"] != variant["rows"]  # the map is no longer smoothed
    assert [p["variant"] for p in fleet["pooled"]] == ["default", "perception.smoothing=0.0"]
    model = tmp_path / "drive-1" / "default" / "model.safetensors"
    assert model.is_file()

    # the same recording again, starting from what it learned the first time
    assert main(["fleet", recordings[0], "--sequential", "--out", str(tmp_path / "warm"), "--model", str(model)]) == 0
    capsys.readouterr()
    [warm] = json.loads((tmp_path / "warm" / "fleet.json").read_text())["recordings"]
    assert warm["status"] == "ok" and warm["model"] == str(model)
    assert warm["frames"] == default["frames"] and warm["rows"] != default["rows"]


@pytest.mark.parametrize("variant, field", [("perception.smoothing=2.0", "perception.smoothing"),
                                            ("smoothing=0", "section.key=value"),
                                            ("perception.nonsense=1", "perception.nonsense")])
def test_a_bad_variant_is_one_error_line_before_anything_runs(recordings, tmp_path, capsys, variant, field):
    assert main(["fleet", recordings[0], "--out", str(tmp_path), "--variant", variant]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("inbc-onboard: error:") and field in err[0]
    assert not (tmp_path / "fleet.json").exists()


def test_a_folder_names_the_recordings_under_it(tmp_path):
    from onboard.fleet.ray_replay import expand_recordings, make_tasks

    for name in ("b/2.mcap", "a/1.mcap", "a/notes.txt"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    found = expand_recordings([tmp_path, tmp_path / "x.mcap"])
    assert found == [str(tmp_path / "a/1.mcap"), str(tmp_path / "b/2.mcap"), str(tmp_path / "x.mcap")]
    tasks = make_tasks([tmp_path / "a/1.mcap", tmp_path / "b/1.mcap"], tmp_path / "out", {"v": {"learner": {"k": 3}}})
    assert [(t.name, t.variant) for t in tasks] == [("a-1", "default"), ("a-1", "v"), ("b-1", "default"), ("b-1", "v")]
    again = make_tasks([tmp_path / "a/1.mcap", tmp_path / "a/1.mcap", tmp_path / "x.mcap"], tmp_path / "out")
    assert [t.name for t in again] == ["a-1", "a-1-1", "x"]
    assert len({t.out_dir for t in tasks}) == 4  # each task its own outputs
    assert tasks[1].overrides == {"learner": {"k": 3}, "output": {"video": False}}


def test_a_missing_model_is_one_error_line(recordings, tmp_path, capsys):
    assert main(["fleet", recordings[0], "--out", str(tmp_path), "--model", str(tmp_path / "none.safetensors")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"inbc-onboard: error: --model: file not found: {tmp_path / 'none.safetensors'}"]


def test_a_truncated_recording_is_reported_truncated_not_ok(recordings, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = open(recordings[1], "rb").read()
    cut.write_bytes(data[: len(data) * 2 // 3])  # a killed run: no footer
    assert main(["fleet", recordings[0], str(cut), "--sequential", "--out", str(tmp_path / "out")]) == 3
    text = capsys.readouterr().out
    fleet = json.loads((tmp_path / "out" / "fleet.json").read_text())
    whole, short = fleet["recordings"]
    assert (whole["status"], short["status"]) == ("ok", "truncated")
    assert "truncated (no footer)" in short["error"] and 0 < short["frames"] < whole["frames"]
    assert fleet["failures"] == [] and [t["name"] for t in fleet["truncated"]] == ["cut"]
    pooled = fleet["pooled"][0]
    assert (pooled["recordings"], pooled["failed"], pooled["truncated"]) == (2, 0, 1)
    assert pooled["frames"] == whole["frames"] + short["frames"]  # what was recovered is counted
    assert "| cut | default | truncated |" in text and "### Truncated" in text


def test_exit_codes_say_whether_anything_replayed(recordings, tmp_path, capsys):
    from onboard.fleet.ray_replay import exit_code

    gone = [str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]
    assert main(["fleet", *gone, "--sequential", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"inbc-onboard: error: no recording found: {gone[0]}, {gone[1]}"]
    assert not (tmp_path / "none" / "fleet.json").exists()

    junk = tmp_path / "junk.mcap"
    junk.write_text("not a recording\n")
    assert main(["fleet", str(junk), gone[0], "--sequential", "--out", str(tmp_path / "bad")]) == 2
    capsys.readouterr()
    fleet = json.loads((tmp_path / "bad" / "fleet.json").read_text())
    assert [r["status"] for r in fleet["recordings"]] == ["failed", "failed"]
    assert [exit_code({"recordings": [{"status": s} for s in statuses]}) for statuses in
            (["ok", "ok"], ["ok", "failed"], ["truncated"], ["failed", "failed"])] == [0, 3, 3, 2]


def test_fleet_prior_reaches_every_task(recordings, tmp_path, capsys):
    assert main(["fleet", recordings[0], "--sequential", "--out", str(tmp_path / "first")]) == 0
    model = tmp_path / "first" / "drive-1" / "model.safetensors"
    assert main(["fleet", recordings[1], "--sequential", "--out", str(tmp_path / "plain")]) == 0
    assert main(["fleet", recordings[1], "--sequential", "--out", str(tmp_path / "prior"),
                 "--fleet-prior", str(model), "--variant", "perception.smoothing=0.0"]) == 0
    capsys.readouterr()
    [plain] = json.loads((tmp_path / "plain" / "fleet.json").read_text())["recordings"]
    default, variant = json.loads((tmp_path / "prior" / "fleet.json").read_text())["recordings"]
    for task in (default, variant):
        assert task["status"] == "ok" and task["overrides"]["learner"] == {"fleet_prior": str(model)}
    assert variant["overrides"]["perception"] == {"smoothing": 0.0}
    assert default["frames"] == plain["frames"] and default["rows"] != plain["rows"]  # the prior answered

    assert main(["fleet", recordings[1], "--out", str(tmp_path / "x"), "--fleet-prior", str(tmp_path / "no")]) == 2
    assert capsys.readouterr().err.strip() == f"inbc-onboard: error: --fleet-prior: file not found: {tmp_path / 'no'}"
