"""The one queue every driver of a live session delivers into.

Proprioception is never dropped while the queue has room (the estimator needs all of it, and it
is cheap: 200,000 messages are about 20 minutes of the simulated vehicle's 175 a second). Camera
frames are kept newest-only at the source (``MessageSink(latest=...)``): a frame that is still
queued when the next one arrives is superseded, so however slow the pipeline is, at most one frame
waits, the map is at most a frame period plus the processing behind the camera, and the queue's
memory is a frame, not a backlog of them.
"""
from __future__ import annotations

from drivers.base import MessageSink
from drivers.messages import CameraFrame

__all__ = ["LIVE_QUEUE_SIZE", "live_sink"]

#: data messages the live queue holds before it drops the oldest
LIVE_QUEUE_SIZE = 200_000


def live_sink(maxsize: int = LIVE_QUEUE_SIZE) -> MessageSink:
    """The live session's queue: bounded, camera frames newest-only (the module docstring)."""
    return MessageSink(maxsize=maxsize, latest=(CameraFrame,))
