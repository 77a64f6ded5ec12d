"""``python -m onboard recover REC OUT``: a complete, indexed MCAP file from what a damaged one holds.

What ``mcap recover`` does, with the ``mcap`` library's pieces: the records are read by
:func:`onboard.recording.mcap_salvage.walk` (every whole record up to where the file was cut; a chunk
failing its CRC or its decompression skipped, the rest kept) and written again by
``mcap.writer.Writer`` (LZ4 chunks, chunk and message indexes, statistics, summary, footer):
schemas, channels, messages in file order, metadata and attachments. The file is written beside
``OUT`` and renamed once complete (``fsync``'d first), so ``OUT`` is never half-written, and an
existing ``OUT`` is refused, never overwritten. Any MCAP file is recovered, not only this
program's recordings.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from onboard.recording.chunk_flush import fsync_folder
from onboard.recording.mcap_salvage import CorruptMcap, WalkState, walk

__all__ = ["Recovered", "recover"]


@dataclass
class Recovered:
    """What :func:`recover` wrote: counts, whether the source was whole, and what it left out."""

    out: Path
    messages: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    source_complete: bool = True
    end_byte: int = 0
    stop: str = ""
    skipped: list[str] = field(default_factory=list)

    def line(self) -> str:
        held = (f"{self.messages} messages on {self.channels} channels, {self.metadata} metadata, "
                f"{self.attachments} attachments")
        where = (
            "the source was complete"
            if self.source_complete
            else f"the source ends at byte {self.end_byte} ({self.stop})"
        )
        bad = f"; {len(self.skipped)} corrupt chunk(s) left out: {'; '.join(self.skipped)}" if self.skipped else ""
        return f"wrote {self.out}: {held}; {where}{bad}"


def _definitions(source: Path) -> tuple[dict[int, Schema], dict[int, Channel]]:
    """Every schema and channel the file defines, wherever (a chunk, the summary's copies): a
    channel whose first chunk is lost is still known."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with source.open("rb") as f:
        try:
            for rec in walk(f, WalkState(source.stat().st_size), on_corrupt_chunk=lambda byte, why: True):
                if isinstance(rec, Schema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel):
                    channels.setdefault(rec.id, rec)
        except CorruptMcap:
            pass
    return schemas, channels


def _copy(records, writer: Writer, done: Recovered, definitions: tuple[dict, dict]) -> bool:
    """Every record into ``writer``; true once the header was (the writer started)."""
    started = False
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    for rec in records:
        if isinstance(rec, Header) and not started:
            writer.start(profile=rec.profile, library=rec.library)
            started = True
            for sid, s in definitions[0].items():
                schemas[sid] = writer.register_schema(s.name, s.encoding, s.data)
            for cid, c in definitions[1].items():
                if c.schema_id == 0 or c.schema_id in schemas:
                    channels[cid] = writer.register_channel(c.topic, c.message_encoding,
                                                            schemas.get(c.schema_id, 0), dict(c.metadata))
        elif not started:  # pragma: no cover - walk yields the header first or raises
            continue
        elif isinstance(rec, Message) and rec.channel_id in channels:
            writer.add_message(channels[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
            done.messages += 1
        elif isinstance(rec, Metadata):
            writer.add_metadata(rec.name, dict(rec.metadata))
            done.metadata += 1
        elif isinstance(rec, Attachment):
            writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
            done.attachments += 1
    done.channels = len(channels)
    return started


def recover(source: str | Path, out: str | Path) -> Recovered:
    """Write what ``source`` holds to ``out`` as a complete MCAP file; returns what was written.
    Raises ``ValueError`` (one line) when ``source`` is not MCAP, nothing of it can be read, or
    ``out`` exists."""
    source, out = Path(source), Path(out)
    if not source.is_file():
        raise ValueError(f"recover: {source} is not a file")
    if out.exists():
        raise ValueError(f"recover: {out} exists (recover writes a new file, it never overwrites)")
    done = Recovered(out)
    state = WalkState(source.stat().st_size)

    def skip(byte: int, why: str) -> bool:
        done.skipped.append(why)
        return True

    partial = out.with_name(f".{out.name}.partial")
    src = source.open("rb")
    records = walk(src, state, on_corrupt_chunk=skip)
    try:
        with partial.open("wb") as dst:
            writer, started = Writer(dst, compression=CompressionType.LZ4), False
            try:
                started = _copy(records, writer, done, _definitions(source))
            except CorruptMcap as exc:  # a bad record length or record: keep what came before it
                state.stop, state.complete = str(exc), False
                started = done.messages + done.metadata > 0
            if not started or done.messages + done.metadata == 0:
                raise ValueError(f"recover: {source}: nothing recoverable ({state.stop or 'no messages'})")
            writer.finish()
            dst.flush()
            os.fsync(dst.fileno())
        os.replace(partial, out)
        fsync_folder(out.parent)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise ValueError(f"recover: cannot write {out}: {exc.strerror or exc}") from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    finally:
        records.close()
        src.close()
    done.source_complete, done.end_byte, done.stop = state.complete, state.end_byte, state.stop
    return done
