"""The commands on files: ``export-ros2`` and ``recover``, each returning its exit code.

Both read a recording however it ends (:mod:`onboard.recording.mcap_salvage`): a file that was cut
(killed run, power cut, full disk) gives everything it holds, says how much on stderr and exits
3 (``onboard.service.systemd.EXIT_TRUNCATED``), as ``replay`` does; a refusal is a ``ValueError`` (one line,
exit 2).
"""
from __future__ import annotations

from pathlib import Path

from onboard.run.session import log
from onboard.service.systemd import EXIT_TRUNCATED

__all__ = ["export_ros2_command", "recover_command"]


def export_ros2_command(recording: str, bag: str, ros_version: str = "jazzy") -> int:
    """``python -m onboard export-ros2 RECORDING BAG [--ros-version jazzy|humble]``."""
    from onboard.recording.ros2 import ROS_VERSIONS, export_ros2
    from onboard.recording.source import check_recording

    info = check_recording(recording)
    export_ros2(recording, bag, version=ROS_VERSIONS[ros_version])
    if info.complete:
        return 0
    log(info.truncation() + f"; all of it exported to {bag}")
    return EXIT_TRUNCATED


def recover_command(source: str, out: str) -> int:
    """``python -m onboard recover REC OUT``: 0 when the source was whole, 3 when it was cut or
    had corrupt chunks (what was left out is said)."""
    from onboard.recording.recover import recover

    done = recover(Path(source), Path(out))
    log(done.line())
    return 0 if done.source_complete and not done.skipped else EXIT_TRUNCATED
