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


@pytest.fixture
def notify_socket(tmp_path, monkeypatch):
    """A systemd notify socket (``NOTIFY_SOCKET``, datagrams) the test reads what was sent on;
    ``WATCHDOG_USEC`` is set by the test."""
    import socket

    path = str(tmp_path / "notify")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    yield server
    server.close()
