import os
from pathlib import Path

# one OpenBLAS thread, as the onboard executable asks before numpy loads (onboard/__init__.py):
# the tests then compute what the executable does, bit for bit, also in the processes they start
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest
import torch

torch.set_num_threads(1)

from datasets import paths  # noqa: E402 - after set_num_threads, so that nothing imported runs torch on more threads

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


@pytest.fixture
def reap():
    """``reap(proc) -> proc``: every process registered is killed (if still running) and waited
    for when the test ends, whatever its outcome, so a failing test leaves no orphan behind."""
    import subprocess

    procs: list[subprocess.Popen] = []

    def register(proc: subprocess.Popen) -> subprocess.Popen:
        procs.append(proc)
        return proc

    yield register
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:  # unkillable (in the kernel): nothing more a test can do
            pass
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
