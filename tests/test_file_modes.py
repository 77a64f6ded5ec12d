"""Written files follow the process umask : models, the feature projector,
calibration files and the onboard model are created 0644 under umask 022 and 0600 under 077,
never forced to one mode."""
from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from calibration.files import atomic_write_text
from inbc import INBC
from perception.projection import FeatureProjector


def _write_all(tmp_path) -> list:
    rng = np.random.default_rng(0)
    out = [INBC(random_state=0).partial_fit(rng.normal(size=(20, 3))).save(tmp_path / "inbc.safetensors")]
    projector = FeatureProjector(2).fit(rng.random((30, 6)))
    projector.save(tmp_path / "projector.safetensors")
    out.append(tmp_path / "projector.safetensors")
    atomic_write_text(tmp_path / "imu_bias.yaml", "bias: 0\n")
    out.append(tmp_path / "imu_bias.yaml")
    return out


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        paths = _write_all(tmp_path)
    finally:
        os.umask(old)
    assert {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in paths} == {p.name: oct(mode) for p in paths}
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def test_no_product_code_forces_a_file_mode():
    import re

    from datasets.paths import PROJECT_ROOT

    forced = re.compile(r"os\.chmod\([^)]*0o[0-7]{3,4}\s*\)")  # a literal mode, whatever the umask
    hits = [f"{p.relative_to(PROJECT_ROOT)}" for room in ("inbc", "perception", "calibration", "onboard", "drivers",
                                                           "estimation", "datasets")
            for p in (PROJECT_ROOT / room).rglob("*.py") if forced.search(p.read_text())]
    assert hits == []
