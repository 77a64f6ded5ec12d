"""Recordings survive a kill, a power cut and a full disk: a cut file gives every whole record
before the cut (truncation told from corruption, whatever byte it ends on), chunks are closed
and fsynced every ``record_flush_s``, ``recover`` writes a complete indexed file, and an
earlier run's recording is never overwritten."""
from __future__ import annotations

import random
import shutil
import sys
import time

import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from drivers.messages import CameraFrame, ImuSample
from onboard.cli import main
from onboard.recording.mcap_salvage import MAX_CHUNK_BYTES
from onboard.recording.recorder import Recorder
from onboard.recording.source import RecordingError, check_recording, read_inputs


def _imu(t: float) -> ImuSample:
    return ImuSample(t_host=t, accel=(0.0, 0.0, 9.81), gyro=(0.0, 0.0, t))


def _records_at(data: bytes) -> list[tuple[int, int]]:
    """``(byte, opcode)`` of the top-level records of a whole MCAP file."""
    pos, out = 8, []
    while pos < len(data) - 8:
        out.append((pos, data[pos]))
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return out


def _first(data: bytes, opcode: int) -> int:
    return next(pos for pos, op in _records_at(data) if op == opcode)


def _write(path, n=1500, frames=6, **kw):
    """A recording of ``n`` IMU samples and ``frames`` camera frames (several chunks)."""
    rng = np.random.default_rng(0)
    with Recorder(path, metadata={"mode": "sim"}, **kw) as rec:
        for i in range(n):
            rec.write_input(_imu(100.0 + i * 0.01))
            if i % (n // frames) == 0:
                rec.write_input(CameraFrame(t_host=100.0 + i * 0.01, image=rng.integers(0, 255, (96, 128, 3), np.uint8),
                                            frame_id=i))
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("crash") / "drive.mcap")


def test_a_cut_at_any_byte_gives_every_whole_record_before_it(good, tmp_path):
    data = good.read_bytes()
    full = check_recording(good)
    first_message = _first(data, 0x06)  # the first chunk follows the header and the metadata
    offsets = sorted({*range(len(data) - 400, len(data)), *range(first_message, first_message + 100),
                      *random.Random(1).sample(range(first_message, len(data)), 150)})
    counts = []
    for cut in offsets:
        path = tmp_path / "cut.mcap"
        path.write_bytes(data[:cut])
        info = check_recording(path, messages=False)  # never a RecordingError: truncation, not corruption
        assert not info.complete and info.end_byte <= cut and "truncated (no footer)" in info.truncation()
        if cut % 10 == 0:  # the inputs read back (each checked against its schema): a sample of the cuts
            assert sum(1 for _ in read_inputs(path, "2")) == info.inputs
        counts.append(info.messages)
    assert counts == sorted(counts) and counts[-1] == full.messages  # a cut in the summary loses nothing
    assert counts[0] < full.messages


def test_a_cut_before_the_metadata_is_refused_as_nothing_to_recover(good, tmp_path):
    path = tmp_path / "head.mcap"
    path.write_bytes(good.read_bytes()[:70])
    with pytest.raises(RecordingError, match="before its inbc metadata"):
        check_recording(path)


def test_a_garbled_length_in_a_complete_file_is_corruption_not_truncation(good, tmp_path):
    data = bytearray(good.read_bytes())
    chunk = _first(bytes(data), 0x06)
    data[chunk + 1:chunk + 9] = (3 * 2**30).to_bytes(8, "little")  # 3 GiB
    path = tmp_path / "length.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(
        RecordingError, match=r"corrupt recording near byte \d+: the chunk record .* declares 3221225472"
    ):
        check_recording(path)
    path.write_bytes(bytes(data[: len(data) // 2]))  # the same in a cut file: still corruption (longer than any chunk)
    with pytest.raises(RecordingError, match="corrupt"):
        check_recording(path)


def _zstd_file(path, declared: int, payload_bytes: int) -> None:
    """An MCAP file of ours whose one zstd chunk declares ``declared`` bytes uncompressed and
    decompresses to ``payload_bytes`` of zeros past its records."""
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(library="inbc-onboard")
        w.add_metadata("inbc", {"program": "inbc-onboard", "format": "2"})
        w.finish()
    data = bytearray(path.read_bytes())
    body = b"\x80" + (10).to_bytes(8, "little") + b"\x00" * 10  # a record of an unknown kind
    comp = zstandard.ZstdCompressor().compressobj()
    blob = comp.compress(body) + b"".join(comp.compress(b"\x00" * 2**20) for _ in range(payload_bytes // 2**20))
    blob += comp.flush()
    chunk = (b"\x00" * 16 + declared.to_bytes(8, "little") + b"\x00" * 4 + (4).to_bytes(4, "little") + b"zstd"
             + len(blob).to_bytes(8, "little") + blob)
    cut = _first(bytes(data), 0x0F)  # before Data End: no footer, a cut file
    path.write_bytes(bytes(data[:cut]) + b"\x06" + len(chunk).to_bytes(8, "little") + chunk)


def test_a_chunk_may_not_make_the_reader_allocate_more_than_the_limit(tmp_path):
    path = tmp_path / "bomb.mcap"
    _zstd_file(path, declared=2**30, payload_bytes=0)  # 1 GiB declared
    with pytest.raises(RecordingError, match=f"declares 1073741824 bytes uncompressed .*{MAX_CHUNK_BYTES}"):
        check_recording(path)
    _zstd_file(path, declared=4096, payload_bytes=128 * 2**20)  # 4 KiB declared, 128 MiB inside
    start = time.monotonic()
    with pytest.raises(RecordingError, match="decompresses to 4097\\+ bytes, not the 4096"):
        check_recording(path)
    assert time.monotonic() - start < 30  # stopped at the declared size, not decompressed through


def test_recover_writes_a_complete_indexed_file_and_never_overwrites(good, tmp_path, capsys):
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "recovered.mcap"
    assert main(["recover", str(cut), str(out)]) == 3
    err = capsys.readouterr().err
    assert "wrote" in err and "the source ends at byte" in err
    held = check_recording(cut)
    again = check_recording(out)
    assert again.complete and again.messages == held.messages and again.metadata == held.metadata
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == held.messages and summary.chunk_indexes
    assert main(["recover", str(cut), str(out)]) == 2
    assert "never overwrites" in capsys.readouterr().err
    assert main(["recover", str(good), str(tmp_path / "whole.mcap")]) == 0


def test_recover_leaves_out_a_corrupt_chunk_and_keeps_the_rest(good, tmp_path, capsys):
    data = bytearray(good.read_bytes())
    data[len(data) // 3] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="corrupt"):
        check_recording(bad)  # replay refuses it
    assert main(["recover", str(bad), str(tmp_path / "ok.mcap")]) == 3
    assert "corrupt chunk(s) left out" in capsys.readouterr().err
    kept = check_recording(tmp_path / "ok.mcap")
    assert 0 < kept.messages < check_recording(good).messages


def test_chunks_are_flushed_every_period_so_a_copy_taken_mid_run_holds_them(tmp_path):
    """What is on disk while the writer runs is what a SIGKILL or a power cut leaves."""
    path = tmp_path / "live.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.2) as rec:
        for i in range(50):  # far less than a chunk: without the flush nothing would be on disk
            rec.write_input(_imu(10.0 + i * 0.01))
        time.sleep(1.0)
        snapshot = tmp_path / "snapshot.mcap"
        shutil.copyfile(path, snapshot)
        assert rec.sinks.flusher.flushes >= 1
    info = check_recording(snapshot)
    assert not info.complete and info.messages == 50


def test_an_input_that_waited_is_on_the_disk_within_the_bound_of_its_arrival(tmp_path):
    """An input that arrived 0.8 s before it was written (a queue behind a busy pipeline), with a
    bound of 1 s: flushed at once, not a period after the last flush."""
    path = tmp_path / "live.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=1.0) as rec:
        written = time.monotonic()
        rec.write_input(_imu(written - 0.8))  # host time: arrived 0.8 s ago
        snapshot = tmp_path / "snapshot.mcap"
        while True:
            shutil.copyfile(path, snapshot)
            if check_recording(snapshot).messages or time.monotonic() - written > 0.6:
                break
            time.sleep(0.02)
        assert check_recording(snapshot).messages == 1, "not on the disk 1.4 s after its arrival"


class _Writer:
    """A stand-in MCAP writer that notes when it is flushed."""

    def __init__(self) -> None:
        self.flushed: list[float] = []

    def flush(self) -> None:
        self.flushed.append(time.monotonic())


def _flusher(period_s: float):
    import threading

    from onboard.recording.chunk_flush import ChunkFlusher

    lock = threading.Lock()
    flusher, writer = ChunkFlusher(period_s, lock), _Writer()
    with lock:
        flusher.watch(writer, None)
    return flusher, writer


def test_the_flush_is_on_time_for_what_was_written_and_only_then():
    flusher, writer = _flusher(0.4)
    try:
        time.sleep(0.6)
        assert writer.flushed == []  # nothing written, nothing to flush
        t = time.monotonic()
        flusher.written()  # arrived now: due before the period is over, after its reserve
        deadline = t + 5.0
        while not writer.flushed and time.monotonic() < deadline:
            time.sleep(0.005)
        assert writer.flushed and 0.4 - flusher.reserve_s - 0.02 <= writer.flushed[0] - t <= 0.4 + 0.5, (
            writer.flushed[0] - t)  # + a loaded machine's scheduling
        time.sleep(0.5)
        assert len(writer.flushed) == 1  # nothing written since: no second flush
    finally:
        flusher.stop()


def test_inputs_that_arrive_late_make_the_flush_more_frequent_not_continuous():
    flusher, writer = _flusher(0.4)
    try:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            flusher.written(age_s=10.0)  # each overdue already: flushed as soon as allowed
            time.sleep(0.005)
    finally:
        flusher.stop()
    gaps = np.diff(writer.flushed)
    assert len(writer.flushed) >= 2 and (gaps >= 0.4 / 4 - 0.01).all(), gaps  # a quarter period apart at least


def test_without_the_flush_a_small_drive_is_still_in_memory(tmp_path):
    path = tmp_path / "live.mcap"
    with Recorder(path, metadata={"mode": "sim"}, flush_s=0.0) as rec:
        for i in range(50):
            rec.write_input(_imu(10.0 + i * 0.01))
        time.sleep(0.5)
        snapshot = tmp_path / "snapshot.mcap"
        shutil.copyfile(path, snapshot)
    assert check_recording(snapshot).messages < 50


def test_an_earlier_recording_is_never_overwritten(tmp_path):
    first = _write(tmp_path / "drive.mcap", n=100, frames=1)
    before = first.read_bytes()
    lines: list[str] = []
    with Recorder(first, metadata={"mode": "sim"}, warn=lines.append) as rec:
        rec.write_input(_imu(1.0))
    assert first.read_bytes() == before
    assert rec.paths == [tmp_path / "drive.1.mcap"] and check_recording(rec.paths[0]).messages == 1
    assert any("earlier run's recording: kept" in ln and "drive.1.mcap" in ln for ln in lines)


def test_a_drive_killed_at_a_random_moment_replays(tmp_path):
    """``python -m onboard sim`` SIGKILLed mid-drive: the replay recovers it (exit 3, the amount
    said), and the seconds before the kill that it lacks are about the bound (``record_flush_s``:
    each input on the disk within it of its arrival) at most."""
    from bench.kill_recovery import kill_one

    after = random.Random().uniform(1.0, 3.0)
    result = kill_one(tmp_path, after, duration_s=5.0, flush_s=1.0)
    assert result["exit"] == 3, result
    assert "truncated (no footer)" in result["said"] and "recovered" in result["said"], result
    assert result["unwritten_s"] is not None and result["lost_s"] is not None, result
    # the file's modification time is stamped from the kernel's coarse clock (one tick, 4 ms here,
    # behind time.time() at most), so the last write can read a few ms before the input it wrote
    tick = time.clock_getres(getattr(time, "CLOCK_REALTIME_COARSE", 5)) if sys.platform == "linux" else 0.0
    assert result["unwritten_s"] <= result["lost_s"] + 2 * tick + 0.001, result
    assert result["lost_s"] < 1.0 + 1.0, result  # + a loaded machine's jitter
