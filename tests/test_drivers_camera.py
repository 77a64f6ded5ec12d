"""Camera sources: image folders, video files written with cv2.VideoWriter, clear errors."""
from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from drivers.camera import CameraDriver, CameraError, ImageFolderSource, VideoCaptureSource
from drivers.messages import CameraFrame, DeviceStatus, LinkState

H, W = 48, 64
COLOURS_RGB = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0), (0, 128, 255)]


def solid_rgb(rgb) -> np.ndarray:
    return np.broadcast_to(np.array(rgb, np.uint8), (H, W, 3)).copy()


@pytest.fixture
def image_folder(tmp_path):
    # names whose lexical order differs from their natural order: frame_2 must come before frame_10
    names = ["frame_1.png", "frame_2.png", "frame_10.png", "frame_11.png", "frame_20.png"]
    for name, rgb in zip(names, COLOURS_RGB):
        assert cv2.imwrite(str(tmp_path / name), cv2.cvtColor(solid_rgb(rgb), cv2.COLOR_RGB2BGR))
    (tmp_path / "notes.txt").write_text("not an image")
    return tmp_path


@pytest.fixture
def video_file(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    assert writer.isOpened()
    for k in range(12):
        writer.write(cv2.cvtColor(solid_rgb(COLOURS_RGB[k % len(COLOURS_RGB)]), cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def test_image_folder_yields_rgb_frames_in_natural_order(image_folder):
    frames = list(ImageFolderSource(image_folder))
    assert [f.frame_id for f in frames] == [0, 1, 2, 3, 4]
    for f, rgb in zip(frames, COLOURS_RGB):
        assert isinstance(f, CameraFrame) and f.image.shape == (H, W, 3) and f.image.dtype == np.uint8
        assert tuple(f.image[0, 0]) == rgb  # PNG is lossless: exact RGB, not BGR
    stamps = [f.t_host for f in frames]
    assert stamps == sorted(stamps) and stamps[0] <= time.monotonic()


def test_image_folder_loops_skips_unreadable_files_and_paces(image_folder):
    (image_folder / "frame_3.png").write_bytes(b"\x89PNG garbage")
    src = ImageFolderSource(image_folder, loop=True, fps=200.0)
    src.open()
    frames = [src.read() for _ in range(12)]
    firsts = [tuple(f.image[0, 0]) for f in frames]
    assert firsts == [COLOURS_RGB[k % 5] for k in range(12)]
    assert [f.frame_id for f in frames] == list(range(12))
    assert src.stats.parse_errors == 2  # frame_3.png sits after frame_2: reached in passes 1 and 2
    spacing = np.diff([f.t_host for f in frames])
    assert spacing.min() > 0  # paced: strictly later each time


def test_image_folder_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="image folder not found"):
        ImageFolderSource(tmp_path / "missing")
    with pytest.raises(ValueError, match="no images"):
        ImageFolderSource(tmp_path)
    (tmp_path / "a.png").write_bytes(b"x")
    with pytest.raises(ValueError, match="fps"):
        ImageFolderSource(tmp_path, fps=0)


def test_video_file_written_with_videowriter_reads_back(video_file):
    frames = list(VideoCaptureSource(video_file))
    assert len(frames) == 12
    for k, f in enumerate(frames):
        assert f.image.shape == (H, W, 3) and f.frame_id == k
        # MJPEG is lossy: the colour is close, and in RGB order
        np.testing.assert_allclose(f.image.reshape(-1, 3).mean(0), COLOURS_RGB[k % 5], atol=12)
    # the file's own clock: 25 fps
    np.testing.assert_allclose(np.diff([f.t_device for f in frames]), 1 / 25, atol=1e-3)


def test_video_file_loops_when_asked(video_file):
    with VideoCaptureSource(video_file, loop=True) as src:
        frames = [src.read() for _ in range(30)]
    assert all(f is not None for f in frames) and frames[-1].frame_id == 29


def test_live_source_that_stops_is_reopened(video_file):
    """A file opened as a live source: at its end the read fails, and the source reopens it."""
    from drivers.base import Backoff

    src = VideoCaptureSource(video_file, live=True, backoff=Backoff(0.001, 2.0, 0.01))
    src.open()
    frames = [src.read() for _ in range(20)]
    assert src.stats.reconnects == 1 and [f.frame_id for f in frames] == list(range(20))
    src.close()


def test_missing_sources_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="video file not found"):
        VideoCaptureSource(tmp_path / "nope.mp4")
    with pytest.raises(ValueError, match="index"):
        VideoCaptureSource(-1)
    src = VideoCaptureSource(63)  # no /dev/video63 here
    with pytest.raises(CameraError, match="camera device 63"):
        src.open()


def test_gstreamer_pipeline_works_or_says_why_not():
    pipeline = "videotestsrc num-buffers=3 ! video/x-raw,width=64,height=48 ! videoconvert ! appsink"
    if cv2.videoio_registry.hasBackend(cv2.CAP_GSTREAMER):
        frames = list(VideoCaptureSource(pipeline))
        assert len(frames) == 3 and frames[0].image.shape == (48, 64, 3)
    else:
        with pytest.raises(CameraError, match="GStreamer"):
            VideoCaptureSource(pipeline)


def test_camera_driver_delivers_and_reports_a_missing_device():
    from drivers.base import Backoff

    drv = CameraDriver(VideoCaptureSource(63), backoff=Backoff(0.01, 2.0, 0.02), stale_timeout_s=0.05).start()
    deadline = time.monotonic() + 5
    while drv.stats.stale_events == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    drv.stop()
    states = [m.state for m in drv.sink.drain()]
    assert states[:2] == [LinkState.DISCONNECTED, LinkState.STALE]
    assert drv.last_error is None and not drv.running


def test_camera_driver_queue_is_bounded_with_newest_frames(image_folder):
    drv = CameraDriver(ImageFolderSource(image_folder, loop=True), maxsize=3, stale_timeout_s=5.0).start()
    deadline = time.monotonic() + 5
    while drv.stats.messages < 40 and time.monotonic() < deadline:
        time.sleep(0.01)
    drv.stop()
    items = drv.sink.drain()
    frames = [m for m in items if isinstance(m, CameraFrame)]
    # 3 frames and the OK status, which frames never evict
    assert len(frames) == 3 and len(items) == 4 and drv.stats.drops == drv.stats.messages - 3
    assert [f.frame_id for f in frames] == list(range(frames[0].frame_id, frames[0].frame_id + len(frames)))
    assert frames[-1].frame_id == drv.stats.messages - 1
    assert not any(isinstance(m, DeviceStatus) and m.state is LinkState.STALE for m in items)
