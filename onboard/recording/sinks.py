"""Where a run's messages go: an MCAP file and, with ``--live``, the Foxglove WebSocket server.

Both are sinks of one ``foxglove.Context`` (foxglove-sdk): a message logged on a channel reaches
the file and every connected Foxglove client at once. The file is written by the SDK's MCAP writer
(LZ4 chunks, which the ``mcap`` Python reader decodes without extra packages; chunk CRCs, summary
and footer), and

- is split into parts by size (``split_bytes``) or duration (``split_s``): ``drive-000.mcap``,
  ``drive-001.mcap``, ... each a complete recording with the same metadata and its ``part`` index;
- stops before the disk fills: when the free space of its folder drops below ``min_free_bytes``
  (and never later than :attr:`Sinks.FLOOR_BYTES` before full) or a write fails, the file is
  closed (a valid recording up to that point) and ``on_warning`` says so; the live view, if any,
  goes on;
- has its open chunk closed and the file fsynced on time for every message to be on the disk
  within ``flush_s`` seconds of its arrival (:class:`~onboard.recording.chunk_flush.ChunkFlusher`),
  what a kill or a power cut loses at most;
- never overwrites: when ``drive.mcap`` (or a part of it) is there from an earlier run, the
  run records to ``drive.1.mcap`` (``drive.2.mcap``, ...) beside it and ``on_warning`` says so;
- carries attachments (:meth:`Sinks.attach`: the layout, the calibration files, the fleet prior),
  written into every part.

The server advertises :data:`onboard.recording.live_view.CAPABILITIES` and, having ``time``, broadcasts
the log time of what it sends (at most every 0.1 s of log time).
"""
from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from onboard.recording.chunk_flush import ChunkFlusher, fsync_folder
from onboard.recording.live_view import CAPABILITIES, live_url

__all__ = ["Sinks", "parse_live", "DEFAULT_LIVE_PORT"]

DEFAULT_LIVE_PORT = 8765


def parse_live(spec: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` (empty parts: 127.0.0.1 and 8765) -> ``(host, port)``."""
    spec = (spec or "").strip()
    host, sep, port = spec.rpartition(":") if ":" in spec else (spec, "", "")
    host = host or "127.0.0.1"
    try:
        p = int(port) if port else DEFAULT_LIVE_PORT
    except ValueError:
        raise ValueError(f"--live: expected HOST:PORT, got {spec!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--live: port must be 0..65535, got {p}")
    return host, p


def _disk_free(path: Path) -> int:
    return shutil.disk_usage(path).free


class Sinks:
    """A foxglove context with an MCAP file (optional) and a live server (optional).

    Args:
        path: the MCAP file (``None``: no file); with splitting, parts are named after it.
        live: ``(host, port)`` of the WebSocket server (port 0: any free port), or ``None``.
        metadata: written as the ``inbc`` metadata record at the start of every part.
        split_bytes, split_s: start a new part when the current one reaches this size or span
            (``None``: never).
        min_free_bytes: stop recording when the disk has less free space than this.
        on_warning: called with one line when the file stops (disk nearly full) or is renamed.
        disk_free: bytes free on the file system of a folder (a test can fake a full disk).
        flush_s: every message on the disk (its chunk closed, the file fsynced) within this long of
            its arrival (0: only at chunk size).
    """

    #: chunk size (a chunk is also closed by the flush, whichever comes first)
    CHUNK_BYTES = 256 * 1024
    #: how often (host seconds) the file's size and the free space are looked at
    CHECK_EVERY_S = 0.25
    #: the file stops this far from a full disk whatever ``min_free_bytes`` says (a chunk being
    #: written must fit, and the model and the summary after it)
    FLOOR_BYTES = 4 * CHUNK_BYTES

    def __init__(self, path: str | Path | None, *, live: tuple[str, int] | None = None,
                 metadata: dict[str, str] | None = None, split_bytes: int | None = None,
                 split_s: float | None = None, min_free_bytes: int = 0,
                 on_warning: Callable[[str], None] | None = None,
                 disk_free: Callable[[Path], int] = _disk_free, clock: Callable[[], float] = time.monotonic,
                 flush_s: float = 1.0) -> None:
        self.context = foxglove.Context()
        self.base_path = Path(path) if path is not None else None
        self.metadata = dict(metadata or {})
        self.split_bytes, self.split_s = split_bytes, split_s
        self.min_free_bytes = max(int(min_free_bytes), self.FLOOR_BYTES)
        self.on_warning = on_warning or (lambda line: None)
        self._disk_free, self._clock = disk_free, clock
        self.paths: list[Path] = []
        self.stopped: str | None = None  # why the file stopped early, if it did
        self._writer: Any = None
        self._part_started = 0.0
        self._next_check = 0.0
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()  # the writer: opened, closed, flushed
        self._log_lock = threading.RLock()  # a log, its checks (a split, a stop) and their warnings, one at a time
        self.flusher = ChunkFlusher(flush_s if path is not None else 0.0, self._lock)
        self._attachments: list[tuple[str, str, bytes, int]] = []  # name, media type, data, create time
        self._last_time_ns = 0
        if self.base_path is not None:
            self.base_path.parent.mkdir(parents=True, exist_ok=True)
            self.base_path = self._unused_base(self.base_path)
            if not self._room_left():
                self._stop()
            else:
                with self._lock:
                    try:
                        self._open_part()
                    except ValueError:
                        self.flusher.stop()
                        raise
        self.server = None
        if live is not None:
            host, port = live
            try:
                self.server = foxglove.start_server(name="inbc-onboard", host=host, port=port, context=self.context,
                                                    capabilities=CAPABILITIES)
            except (OSError, RuntimeError) as exc:  # the SDK raises RuntimeError for an address it cannot bind
                self.close()
                raise ValueError(f"--live {host}:{port}: cannot serve there ({str(exc).splitlines()[0]})") from None
            self.live_host = host

    @property
    def recording(self) -> bool:
        return self._writer is not None

    @property
    def live_port(self) -> int | None:
        return self.server.port if self.server is not None else None

    def _unused_base(self, base: Path) -> Path:
        """``base``, or ``NAME.N.mcap`` (the first free N) when ``base`` or a part of it exists."""
        def taken(p: Path) -> bool:
            return p.exists() or any(p.parent.glob(f"{p.stem}-[0-9][0-9][0-9]{p.suffix}"))

        candidate, n = base, 0
        while taken(candidate):
            n += 1
            candidate = base.with_name(f"{base.stem}.{n}{base.suffix}")
        if n:
            self.on_warning(f"{base} is an earlier run's recording: kept, this run records to {candidate.name}")
        return candidate

    @property
    def live_url(self) -> str | None:
        """``ws://HOST:PORT`` of the live server, with the port it bound (``None``: no server)."""
        return live_url(self.live_host, self.server.port) if self.server is not None else None

    def attach(self, name: str, media_type: str, data: bytes, create_time_ns: int = 0) -> None:
        """Attach a file to the recording: to the part open now and to every later part."""
        self._attachments.append((name, media_type, bytes(data), int(create_time_ns)))
        with self._lock:  # the flusher closes chunks of the same writer
            if self._writer is not None:
                self._write_attachment(*self._attachments[-1])

    def _write_attachment(self, name: str, media_type: str, data: bytes, create_time_ns: int) -> None:
        self._writer.attach(log_time=time.time_ns(), create_time=create_time_ns, name=name,
                            media_type=media_type, data=data)

    def _part_path(self, index: int) -> Path:
        assert self.base_path is not None
        if self.split_bytes is None and self.split_s is None:
            return self.base_path
        return self.base_path.with_name(f"{self.base_path.stem}-{index:03d}{self.base_path.suffix}")

    def _open_part(self) -> None:
        path = self._part_path(len(self.paths))
        options = MCAPWriteOptions(compression=MCAPCompression.Lz4, profile="", chunk_size=self.CHUNK_BYTES)
        try:
            self._writer = foxglove.open_mcap(path, allow_overwrite=False, context=self.context,
                                              writer_options=options)
            self._writer.write_metadata("inbc", {**self.metadata, "part": str(len(self.paths))})
            for attachment in self._attachments:
                self._write_attachment(*attachment)
            fsync_folder(path.parent)
        except (OSError, RuntimeError) as exc:  # the SDK raises RuntimeError for a failed open or write
            raise ValueError(f"cannot record to {path}: {str(exc).splitlines()[0]}") from None
        self.paths.append(path)
        self.flusher.watch(self._writer, path)
        self._part_started = self._clock()

    def _room_left(self) -> bool:
        assert self.base_path is not None
        return self._disk_free(self.base_path.parent) >= self.min_free_bytes

    def _stop(self, why: str | None = None) -> None:
        if why is None:
            assert self.base_path is not None  # only a file recording checks its disk
            free = self._disk_free(self.base_path.parent)
            why = f"{free / 1e6:.0f} MB free on {self.base_path.parent} (below {self.min_free_bytes / 1e6:.0f} MB)"
        self.stopped = f"recording stopped: {why}; the run goes on without it"
        self._close_writer()
        self.on_warning(self.stopped)

    def _close_writer(self) -> None:
        """Close the file (its summary and footer); a write that fails leaves it cut, which replay reads."""
        failed = None
        with self._lock:
            writer, self._writer = self._writer, None
            self.flusher.watch(None, None)
            if writer is not None:
                try:
                    writer.close()
                except RuntimeError as exc:
                    failed = str(exc).splitlines()[0]
        if failed is not None:  # said without the lock (the warning is logged, which may take the log lock)
            self.on_warning(f"{self.paths[-1]}: closing failed ({failed}); "
                            "the file ends without its summary (replay reads it)")

    def _check(self) -> None:
        now = self._clock()
        if self._writer is None or now < self._next_check:
            return
        self._next_check = now + self.CHECK_EVERY_S
        if self.flusher.error is not None:
            self._stop(f"a write to {self.paths[-1]} failed ({self.flusher.error})")
            return
        if not self._room_left():
            self._stop()
            return
        size = self.paths[-1].stat().st_size if self.paths[-1].exists() else 0
        if (self.split_bytes is not None and size >= self.split_bytes) or \
                (self.split_s is not None and now - self._part_started >= self.split_s):
            self._close_writer()
            with self._lock:
                self._open_part()

    def channel(self, topic: str, make: Callable[..., Any]) -> Any:
        """The channel of ``topic``, made on first use by ``make(topic, context=...)``."""
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = make(topic, context=self.context)
        return ch

    def log(self, topic: str, make: Callable[..., Any], message: Any, log_time_ns: int) -> None:
        """Log ``message`` on ``topic`` to every sink (the channel made by ``make`` on first use);
        safe from several threads (the runtime records inputs from two)."""
        if self._writer is None and self.server is None:
            return
        with self._log_lock:
            self._check()
            self.channel(topic, make).log(message, log_time=log_time_ns)
            if self._writer is not None:
                self.flusher.written()  # on the disk within flush_s (an input: of its arrival, Recorder.write_input)
            if self.server is not None and log_time_ns >= self._last_time_ns + 100_000_000:
                self._last_time_ns = log_time_ns
                self.server.broadcast_time(log_time_ns)

    def close(self) -> None:
        self.flusher.stop()
        self._close_writer()
        if self.server is not None:
            self.server.stop()
            self.server = None
