"""The overlay video: H.264 in MP4 (PyAV, libx264), each frame shown at its own time.

Browsers and Foxglove play H.264 (``yuv420p``, the ``avc1`` brand); a frame's presentation time is
its pipeline time from the first frame, in milliseconds, so a drive whose camera delivered 1.5
frames/s plays at 1.5 frames/s, gaps included. Frames of odd width or height are padded by one
black pixel (``yuv420p`` halves both). The file is written under a temporary name and renamed
into place when closed: an interrupted run leaves no half-written ``overlay.mp4``.
"""
from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["H264Writer", "h264_available"]

CODEC = "libx264"
TIME_BASE = Fraction(1, 1000)


def h264_available() -> bool:
    """Whether PyAV and its libx264 encoder are installed."""
    try:
        import av
    except ImportError:
        return False
    return CODEC in av.codecs_available


class H264Writer:
    """Writes RGB frames ``(H, W, 3)`` uint8 at times ``t`` (seconds, increasing) to ``path``.

    Args:
        path: the MP4 file.
        fps: the nominal rate (the stream's average rate; each frame keeps its own time).
        crf: libx264's constant quality (lower: better and larger; 23 is its default).
    """

    def __init__(self, path: str | Path, fps: float = 5.0, crf: int = 23) -> None:
        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.name}.part")
        self.fps, self.crf = fps, crf
        self._container: Any = None
        self._stream: Any = None
        self._t0: float | None = None
        self._last_pts = -1
        self.frames = 0

    def _open(self, width: int, height: int) -> None:
        import av

        self._container = av.open(str(self._tmp), mode="w", format="mp4", options={"movflags": "+faststart"})
        stream = self._container.add_stream(CODEC, rate=Fraction(self.fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.time_base = TIME_BASE
        stream.codec_context.time_base = TIME_BASE
        stream.options = {"crf": str(self.crf), "preset": "veryfast"}
        self._stream = stream

    def write(self, rgb: np.ndarray, t: float) -> None:
        """Append a frame shown from ``t`` (seconds) on."""
        import av

        h, w = rgb.shape[:2]
        if h % 2 or w % 2:
            rgb = np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)))
        if self._container is None:
            self._open(rgb.shape[1], rgb.shape[0])
            self._t0 = t
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        assert self._t0 is not None  # set with the container
        pts = max(round((t - self._t0) * 1000), self._last_pts + 1)  # strictly increasing, in ms
        frame.pts, frame.time_base = pts, TIME_BASE
        self._last_pts = pts
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path | None:
        """Flush and close; returns the file (``None`` when no frame was written)."""
        if self._container is None:
            return None
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None
        os.replace(self._tmp, self.path)
        return self.path
