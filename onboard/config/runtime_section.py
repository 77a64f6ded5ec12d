"""``[runtime]``: where the live loop's parts run (its own module: the section is not perception's,
the learner's or the output's)."""
from __future__ import annotations

from dataclasses import dataclass, field

from drivers.settings import check_settings

__all__ = ["DRIVER_WORKERS", "RuntimeSection"]

#: ``runtime.drivers``: the drivers' threads in the pipeline's process, or a process of their own
DRIVER_WORKERS = ("threads", "process")


@dataclass(frozen=True)
class RuntimeSection:
    """The live loop's processes (``python -m onboard run``)."""

    # a process of their own: their reads, checksums and staleness do not wait on the pipeline's
    # interpreter lock (onboard.run.driver_process; measured in docs/onboard.md)
    drivers: str = field(default="threads", metadata={
        "choices": DRIVER_WORKERS,
        "doc": "IMU, wheels, bumper and GNSS drivers: threads of this process or a process of their own"})

    def __post_init__(self) -> None:
        check_settings(self)
