"""Camera sources: OpenCV ``VideoCapture`` (device, file, stream, GStreamer) and image folders.

Every frame becomes a :class:`~drivers.messages.CameraFrame`: an RGB ``(H, W, 3)`` uint8 image,
a running ``frame_id`` and ``t_host = time.monotonic()`` taken right after ``grab()`` (before the
decode, so the stamp sits as close to the exposure as OpenCV lets us get). Video files also carry
their own clock (``CAP_PROP_POS_MSEC``) as ``t_device``.

- :class:`VideoCaptureSource` opens what ``cv2.VideoCapture`` opens: a device index (``0`` or
  ``"0"`` for ``/dev/video0``), a video file, a network URL (``rtsp://...``), or a GStreamer
  pipeline string (anything containing ``!``; needs an OpenCV built with GStreamer, else a clear
  error). A *live* source (device, URL, pipeline) that stops delivering is released and reopened
  with :class:`~drivers.base.Backoff` up to ``max_retries`` times; a file ends (or loops).
- :class:`ImageFolderSource` reads the images of a folder in natural order (``frame_2`` before
  ``frame_10``), optionally paced at ``fps``; unreadable files are skipped and counted.
- :class:`CameraDriver` runs either source on a reader thread into a bounded
  :class:`~drivers.base.MessageSink` (a small queue: a slow consumer gets the newest frames), with
  staleness and reconnect statuses like the other drivers.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from drivers.base import Backoff, Driver, DriverStats, MessageSink
from drivers.messages import CameraFrame, LinkState
from drivers.settings import check_number

__all__ = ["CameraDriver", "CameraError", "FrameSource", "ImageFolderSource", "VideoCaptureSource"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


class CameraError(OSError):
    """A camera source that cannot be opened or stopped delivering frames."""


class FrameSource(Protocol):
    name: str
    stats: DriverStats

    def open(self) -> None: ...
    def read(self) -> CameraFrame | None: ...  # None: the source has ended
    def close(self) -> None: ...


def _to_rgb(image: np.ndarray) -> np.ndarray:
    """OpenCV's BGR / BGRA / grey -> RGB ``(H, W, 3)`` uint8."""
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


class _SourceBase:
    def __init__(self, name: str, clock: Callable[[], float]) -> None:
        self.name = name
        self.clock = clock
        self.stats = DriverStats()
        self._next_id = 0

    def _frame(self, t_host: float, image: np.ndarray, t_device: float | None) -> CameraFrame:
        frame = CameraFrame(t_host=t_host, image=_to_rgb(image), frame_id=self._next_id, t_device=t_device,
                            source=self.name)
        self._next_id += 1
        return frame

    def open(self) -> None:
        raise NotImplementedError

    def read(self) -> CameraFrame | None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __iter__(self) -> Iterator[CameraFrame]:
        self.open()
        try:
            while (frame := self.read()) is not None:
                yield frame
        finally:
            self.close()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class VideoCaptureSource(_SourceBase):
    """Frames from ``cv2.VideoCapture``.

    ``source``: device index (int or digit string), video file path, URL, or GStreamer pipeline.
    ``width``/``height``/``fps``: requested from the device (a driver may ignore them).
    ``live``: reopen on failure (default: True for devices, URLs and pipelines, False for files).
    ``loop``: a file restarts at its end instead of ending. ``max_retries``: reopen attempts per
    failure before :meth:`read` raises :class:`CameraError` (``None``: forever).
    """

    def __init__(
        self,
        source: int | str | Path,
        *,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        live: bool | None = None,
        loop: bool = False,
        max_retries: int | None = 5,
        backoff: Backoff | None = None,
        name: str = "camera",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(name, clock)
        self.kind, self.target, self.api = self._classify(source)
        self.live = self.kind != "file" if live is None else bool(live)
        self.loop = loop
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: width, cv2.CAP_PROP_FRAME_HEIGHT: height, cv2.CAP_PROP_FPS: fps}
        if max_retries is not None and (not isinstance(max_retries, int) or max_retries < 0):
            raise ValueError(f"max_retries must be an int >= 0 or None, got {max_retries!r}")
        self.max_retries = max_retries
        self.backoff = backoff or Backoff()
        self._cap: cv2.VideoCapture | None = None

    @staticmethod
    def _classify(source: int | str | Path) -> tuple[str, int | str, int]:
        if isinstance(source, bool):
            raise ValueError(f"source must be a device index, path, URL or pipeline, got {source!r}")
        if isinstance(source, int) or (isinstance(source, str) and source.strip().isdigit()):
            index = int(source)
            if index < 0:
                raise ValueError(f"camera device index must be >= 0, got {index}")
            return "device", index, cv2.CAP_ANY
        text = str(source)
        if "!" in text:
            if not cv2.videoio_registry.hasBackend(cv2.CAP_GSTREAMER):
                raise CameraError(
                    f"GStreamer pipeline {text!r} needs OpenCV built with GStreamer; this build "
                    f"({cv2.__version__}) has backends "
                    f"{[cv2.videoio_registry.getBackendName(b) for b in cv2.videoio_registry.getBackends()]}"
                )
            return "pipeline", text, cv2.CAP_GSTREAMER
        if re.match(r"^[a-z][a-z0-9+.-]*://", text, re.I):
            return "url", text, cv2.CAP_ANY
        path = Path(text)
        if not path.is_file():
            raise FileNotFoundError(f"video file not found: {path}")
        return "file", str(path), cv2.CAP_ANY

    def describe(self) -> str:
        return (
            f"camera device {self.target} (/dev/video{self.target})"
            if self.kind == "device"
            else f"{self.kind} {self.target!r}"
        )

    def open(self) -> None:
        """Open the source; :class:`CameraError` (naming it) when OpenCV cannot."""
        self.close()
        cap = cv2.VideoCapture(self.target, self.api)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"cannot open {self.describe()}: not present, busy, or unsupported")
        for prop, value in self.props.items():
            if value is not None:
                cap.set(prop, float(value))
        self._cap = cap

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _grab(self) -> CameraFrame | None:
        cap = self._cap
        if cap is None or not cap.grab():
            return None
        t_host = self.clock()
        ok, image = cap.retrieve()
        if not ok or image is None:
            return None
        t_device = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if self.kind == "file" else None
        return self._frame(t_host, image, t_device)

    def read(self) -> CameraFrame | None:
        """The next frame; ``None`` when a non-live file ends. Reopens a live source on failure."""
        if self._cap is None:
            self.open()
        frame = self._grab()
        if frame is not None:
            self.stats.incr("messages")
            return frame
        if not self.live:
            if self.loop and self._cap is not None:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                frame = self._grab()
                if frame is not None:
                    self.stats.incr("messages")
                return frame
            return None
        return self._reopen_and_read()

    def _reopen_and_read(self) -> CameraFrame:
        attempt = 0
        last: Exception | None = None
        while self.max_retries is None or attempt < self.max_retries:
            attempt += 1
            time.sleep(self.backoff.next())
            try:
                self.open()
            except CameraError as exc:
                last = exc
                continue
            self.stats.incr("reconnects")
            frame = self._grab()
            if frame is not None:
                self.backoff.reset()
                self.stats.incr("messages")
                return frame
        self.close()
        raise CameraError(f"{self.describe()} stopped delivering frames; {attempt} reopen attempts failed: {last}")


def _natural_key(path: Path) -> list[Any]:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", path.name)]


class ImageFolderSource(_SourceBase):
    """The images of ``folder`` (suffixes in ``suffixes``) in natural name order.

    ``fps``: pace the frames (``None``: as fast as they load). ``loop``: start over at the end.
    A file OpenCV cannot decode is skipped and counted in ``stats.parse_errors``.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        fps: float | None = None,
        loop: bool = False,
        suffixes: Sequence[str] = IMAGE_SUFFIXES,
        name: str = "camera",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(name, clock)
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"image folder not found: {self.folder}")
        if fps is not None:
            check_number("fps", fps, positive=True)
        sfx = {s.lower() for s in suffixes}
        self.files = sorted((p for p in self.folder.iterdir() if p.is_file() and p.suffix.lower() in sfx),
                            key=_natural_key)
        if not self.files:
            raise ValueError(f"image folder {self.folder} holds no images with suffixes {sorted(sfx)}")
        self.fps = fps
        self.loop = loop
        self._pos = 0
        self._next_t: float | None = None

    def open(self) -> None:
        self._pos = 0
        self._next_t = None

    def close(self) -> None:
        pass

    def read(self) -> CameraFrame | None:
        skipped = 0
        while True:
            if self._pos >= len(self.files):
                if not self.loop or skipped >= len(self.files):
                    return None
                self._pos = 0
            path = self.files[self._pos]
            self._pos += 1
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                log.warning("skipping unreadable image %s", path)
                self.stats.incr("parse_errors")
                skipped += 1
                continue
            if self.fps is not None:
                now = self.clock()
                self._next_t = now if self._next_t is None else self._next_t + 1.0 / self.fps
                if self._next_t > now:
                    time.sleep(self._next_t - now)
            self.stats.incr("messages")
            return self._frame(self.clock(), image, None)


class CameraDriver(Driver):
    """A frame source on a reader thread, into a bounded sink (default 4 frames: newest win).

    A :class:`CameraError` (device gone, reopen attempts exhausted) emits ``DISCONNECTED``; the
    driver keeps reopening with backoff and emits ``RECONNECTED`` when frames flow again. The
    source's end (a file without ``loop``) ends the thread. Silence over ``stale_timeout_s``
    emits ``STALE``.
    """

    def __init__(
        self,
        source: VideoCaptureSource | ImageFolderSource,
        *,
        callback: Callable[[Any], None] | None = None,
        maxsize: int = 4,
        sink: MessageSink | None = None,
        stale_timeout_s: float = 1.0,
        backoff: Backoff | None = None,
    ) -> None:
        # one set of counters: the source's
        super().__init__(source, name=source.name, callback=callback, maxsize=maxsize, sink=sink,
                         clock=source.clock, stats=source.stats)
        self.source = source
        self.backoff = backoff or Backoff()
        self._watchdog = self._make_watchdog(stale_timeout_s)

    def _run(self, stop_event: threading.Event) -> None:
        need_open, failed = True, False
        try:
            while not stop_event.is_set():
                try:
                    if need_open:
                        self.source.open()
                        need_open = False
                    frame = self.source.read()
                except CameraError as exc:
                    if not failed:
                        self._emit_status(LinkState.DISCONNECTED, str(exc))
                    need_open = failed = True
                    self._watchdog.check()
                    stop_event.wait(self.backoff.next())
                    continue
                if frame is None:
                    break
                if failed:
                    failed = False
                    self.stats.incr("reconnects")
                    self._emit_status(LinkState.RECONNECTED, self.name)
                    self.backoff.reset()
                self._watchdog.feed(frame.t_host)
                self.sink.put(frame)  # the source already counted it in stats.messages
                self._watchdog.check()
        finally:
            self.source.close()
