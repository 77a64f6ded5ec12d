"""An MCAP file's records, however it ends: what a kill, a power cut or a full disk left of it.

The ``mcap`` stream reader reads a record's length and then the record; a file cut inside a
record, a record whose length is garbage and the writer's placeholder of an unfinished chunk
(length 2^64-1) all end in the same exception, so a reader cannot tell truncation from
corruption, and a forged length or a chunk declaring gigabytes is allocated before it is checked.
:func:`walk` reads the same records with the library's record classes (``mcap.records``), the
opcode and length of each first, checked against what the file holds:

- a file ending in a Footer record and the magic was not cut: a record running past its end, a
  chunk failing its CRC or decompressing to another size than it declares, a record that does not
  parse, a Data End CRC that does not match is **corruption** (:class:`CorruptMcap`);
- a file without them was **cut** (killed writer, power cut, full disk): reading stops after the
  last whole record and :class:`WalkState` says where and why. The chunk being filled when the
  writer died is the record it stops at; a record longer than any chunk may be (other than
  that chunk's placeholder length) is corruption here too;
- the summary section (after Data End) holds no messages: a file cut there has every message.

What a file can make the reader allocate is bounded: no record longer than the bytes left, no
chunk declaring more than ``max_chunk_bytes`` uncompressed (checked before decompressing).
"""
from __future__ import annotations

import io
import zlib
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

__all__ = ["MAGIC", "MAX_CHUNK_BYTES", "CorruptMcap", "WalkState", "walk"]

MAGIC = b"\x89MCAP0\r\n"
#: the largest uncompressed chunk accepted (the recorder's chunks are 256 KiB; one camera frame
#: or grid message larger than that makes a chunk of its own, a few MB at most)
MAX_CHUNK_BYTES = 64 * 2**20
_FOOTER_BYTES = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_UNFINISHED = 2**64 - 1  # the length a streaming writer leaves on a chunk it never finished
#: a record longer than the largest chunk and this is a garbled length, even where the file was cut
_RECORD_SLACK = 2**20
_RECORDS: dict[int, Any] = {
            Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex, Opcode.CHANNEL: Channel,
            Opcode.CHUNK: Chunk, Opcode.CHUNK_INDEX: ChunkIndex, Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer,
            Opcode.HEADER: Header, Opcode.MESSAGE_INDEX: MessageIndex, Opcode.METADATA: Metadata,
            Opcode.METADATA_INDEX: MetadataIndex, Opcode.SCHEMA: Schema, Opcode.STATISTICS: Statistics,
            Opcode.SUMMARY_OFFSET: SummaryOffset}


class CorruptMcap(ValueError):
    """Bytes that are wrong, not missing; ``byte``: where the bad record starts."""

    def __init__(self, message: str, byte: int) -> None:
        super().__init__(message)
        self.byte = byte


@dataclass
class WalkState:
    """Where :func:`walk` stopped. ``cut``: the file does not end in a footer and the magic;
    ``end_byte``: the end of the last whole record; ``messages_done``: the Data End record was
    read (every message is in); ``complete``: the footer was read; ``stop``: why it stopped early;
    ``skipped``: chunks left out by ``on_corrupt_chunk`` (their byte and why)."""

    size: int
    cut: bool = False
    end_byte: int = 0
    messages_done: bool = False
    complete: bool = False
    stop: str = ""
    skipped: list[tuple[int, str]] | None = None


def _ends_with_footer(f: BinaryIO, size: int) -> bool:
    if size < len(MAGIC) * 2 + _FOOTER_BYTES:
        return False
    f.seek(size - len(MAGIC) - _FOOTER_BYTES)
    tail = f.read(_FOOTER_BYTES + len(MAGIC))
    return tail[-len(MAGIC):] == MAGIC and tail[0] == Opcode.FOOTER and int.from_bytes(tail[1:9], "little") == 20


def _name(opcode: int) -> str:
    return Opcode(opcode).name.lower().replace("_", " ") if opcode in Opcode._value2member_map_ else f"0x{opcode:02x}"


def _parse(opcode: int, body: bytes) -> McapRecord | None:
    """One record from its body (``None``: an opcode this reader does not know, skipped as the spec says)."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    cls = _RECORDS.get(opcode)
    return cls.read(stream) if cls is not None else None


def _decompress(chunk: Chunk, max_bytes: int) -> bytes:
    """The chunk's records, decompressed to at most its declared size (which must be ``<= max_bytes``)."""
    size = chunk.uncompressed_size
    if size > max_bytes:
        raise ValueError(f"a chunk declares {size} bytes uncompressed (more than the {max_bytes} accepted)")
    if chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    elif chunk.compression == "zstd":
        import zstandard

        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
            data = reader.read(size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"a chunk compressed with {chunk.compression!r} (lz4, zstd or none are read)")
    if len(data) != size:
        raise ValueError(f"a chunk decompresses to {len(data)}{'+' if len(data) > size else ''} bytes, "
                         f"not the {size} it declares")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("a chunk fails its CRC")
    return data


def _chunk_records(data: bytes) -> Iterator[McapRecord]:
    pos = 0
    while pos < len(data):
        if len(data) - pos < 9:
            raise ValueError("a chunk ends inside a record header")
        opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if length > len(data) - pos - 9:
            raise ValueError(f"a record in a chunk declares {length} bytes, past the chunk's end")
        record = _parse(opcode, data[pos + 9:pos + 9 + length])
        if isinstance(record, (Schema, Channel, Message)):
            yield record
        pos += 9 + length


def _unfinished_chunk(body: bytes, max_bytes: int) -> list[McapRecord]:
    """The whole records at the start of a chunk cut short: its LZ4 frame decompressed as far as
    the bytes on disk go (no CRC to check: the writer had not written it yet)."""
    head = 8 + 8 + 8 + 4
    if len(body) < head + 4:
        return []
    n = int.from_bytes(body[head:head + 4], "little")
    compression, data = body[head + 4:head + 4 + n], body[head + 4 + n + 8:]
    if compression == b"lz4":
        import lz4.frame

        try:
            data = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=max_bytes)
        except RuntimeError:  # a torn block: keep none of it
            return []
    elif compression != b"":
        return []
    out: list[McapRecord] = []
    try:
        for record in _chunk_records(data):
            out.append(record)
    except ValueError:  # the record the cut fell in
        pass
    return out


def walk(f: BinaryIO, state: WalkState, *, max_chunk_bytes: int = MAX_CHUNK_BYTES,
         on_corrupt_chunk: Callable[[int, str], bool] | None = None) -> Generator[McapRecord, None, None]:
    """The records of the MCAP file open as ``f`` (``state.size`` bytes) in file order, a
    chunk's records in place of the chunk; ``state`` is updated as it goes (see the module
    docstring). ``on_corrupt_chunk(byte, why)`` returning true skips a chunk that fails (its
    length intact), or a data section failing its CRC, instead of raising."""
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        raise CorruptMcap("the file does not start with the MCAP magic", 0)
    state.cut = not _ends_with_footer(f, state.size)
    f.seek(len(MAGIC))
    pos = state.end_byte = len(MAGIC)
    crc = zlib.crc32(MAGIC)
    while True:
        head = f.read(9)
        if len(head) < 9:
            state.stop = f"the file ends {'at' if not head else 'inside'} the record at byte {pos}"
            if not state.cut:  # pragma: no cover - a footer at the end means there is one more record
                raise CorruptMcap(f"{state.stop}, before its footer", pos)
            return
        opcode, length = head[0], int.from_bytes(head[1:], "little")
        left = state.size - pos - 9
        if length > left:
            unfinished = opcode == Opcode.CHUNK and length == _UNFINISHED
            if not state.cut or not (unfinished or length <= max_chunk_bytes + _RECORD_SLACK):
                raise CorruptMcap(f"the {_name(opcode)} record at byte {pos} declares {length} bytes, "
                                  f"past the end of the file ({left} left)", pos)
            state.stop = f"the file ends inside the {_name(opcode)} record at byte {pos}"
            if opcode == Opcode.CHUNK:
                salvaged = _unfinished_chunk(f.read(max_chunk_bytes + _RECORD_SLACK), max_chunk_bytes)
                state.stop += f" ({len(salvaged)} whole records read from the part of it on disk)"
                yield from salvaged
            return
        body = f.read(length)
        try:
            record = _parse(opcode, body)
        except Exception as exc:
            raise CorruptMcap(f"the record at byte {pos} does not parse ({type(exc).__name__}: {exc})", pos) from None
        if isinstance(record, DataEnd):
            why = f"the data section fails its CRC (Data End at byte {pos})"
            if record.data_section_crc and record.data_section_crc != crc and \
                    (on_corrupt_chunk is None or not on_corrupt_chunk(pos, why)):
                raise CorruptMcap(why, pos)
            state.messages_done = True
        crc = zlib.crc32(head + body, crc)
        if isinstance(record, Chunk):
            try:
                inner = list(_chunk_records(_decompress(record, max_chunk_bytes)))
            except Exception as exc:
                why = f"the chunk at byte {pos}: {exc}"
                if on_corrupt_chunk is None or not on_corrupt_chunk(pos, why):
                    raise CorruptMcap(why, pos) from None
                inner = []
            yield from inner
        elif record is not None:
            yield record
        pos = state.end_byte = pos + 9 + length
        if isinstance(record, Footer):
            state.complete = f.read(len(MAGIC)) == MAGIC
            if not state.complete:
                state.stop = "the file ends inside its closing magic"
            return
