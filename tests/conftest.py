from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)

from datasets import paths

ROOT = paths.PROJECT_ROOT
DATA = paths.SHARED_DATA


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The read-only real data beside the project (../shared/data)."""
    return paths.shared_data()
