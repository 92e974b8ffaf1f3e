import cv2
import numpy as np
import pytest

from vision.sources import (CallableSource, CameraSource, ImageFolderSource, SourceError, VideoFileSource,
                            open_source)


def _frames(n, w=96, h=64):
    out = []
    for i in range(n):
        img = np.full((h, w, 3), 40, np.uint8)
        cv2.circle(img, (10 + 7 * i, 32), 6, (255, 255, 255), -1)
        out.append(img)
    return out


def _write_video(path, frames, fps=12.0):
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (frames[0].shape[1], frames[0].shape[0]))
    assert wr.isOpened()
    for f in frames:
        wr.write(f)
    wr.release()


def test_video_file_written_by_opencv_reads_back(tmp_path):
    path = tmp_path / "clip.avi"
    frames = _frames(8)
    _write_video(path, frames)
    with open_source("video", path) as src:
        got = list(src)
    assert [f.seq for f in got] == list(range(8))
    assert np.allclose([f.stamp for f in got], np.arange(8) / 12.0)
    assert all(not f.frozen and f.dropped == 0 for f in got)
    # The moving dot is where it was drawn (MJPG is lossy, the blob survives).
    for i, f in enumerate(got):
        g = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
        ys, xs = np.nonzero(g > 150)
        assert abs(xs.mean() - (10 + 7 * i)) < 1.0


def test_missing_or_unreadable_files_give_clear_errors(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        VideoFileSource(tmp_path / "nope.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all" * 10)
    with pytest.raises(SourceError, match="cannot open"):
        VideoFileSource(junk)
    with pytest.raises(SourceError, match="no image files"):
        ImageFolderSource(tmp_path / "empty*")
    with pytest.raises(SourceError, match="unknown frame source"):
        open_source("webcam")


def test_missing_camera_is_a_clear_error():
    with pytest.raises(SourceError, match="camera"):
        CameraSource("/dev/video-does-not-exist", open_timeout=0.5)


def test_frozen_frames_are_flagged():
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    seq = [imgs[0], imgs[1], imgs[1], imgs[1], imgs[2]]
    it = iter(seq)
    src = CallableSource(lambda: next(it, None), fps=10)
    got = list(src)
    assert [f.frozen for f in got] == [False, False, True, True, False]
    assert src.stats.frozen == 2


def test_corrupt_frames_are_counted_and_skipped():
    good = np.full((48, 64, 3), 100, np.uint8)
    seq = [good, np.zeros((0, 0, 3), np.uint8), "garbage", np.zeros((10, 10, 3), np.uint8),
           np.full((48, 64), np.nan, np.float32), good.copy() + 1]
    it = iter(seq)
    src = CallableSource(lambda: next(it, None), fps=10)
    got = list(src)
    assert len(got) == 2
    assert src.stats.corrupt == 4
    assert len(src.stats.warnings) == 4


def test_a_raising_backend_does_not_crash_the_reader():
    calls = {"n": 0}

    def flaky():
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("usb reset")
        return np.full((8, 8, 3), calls["n"], np.uint8) if calls["n"] < 4 else None

    src = CallableSource(flaky)
    assert src.read() is not None
    assert src.read() is None          # the failed read: no frame, no exception
    assert src.stats.corrupt == 1
    assert src.read() is not None


def test_image_folder_reports_gaps_in_numbering(tmp_path):
    frames = _frames(6)
    for i in (0, 1, 2, 5):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), frames[i])
    (tmp_path / "frame_0006.png").write_bytes(b"broken png")
    src = ImageFolderSource(tmp_path, fps=10)
    got = list(src)
    assert [f.seq for f in got] == [0, 1, 2, 3]
    assert [f.dropped for f in got] == [0, 0, 0, 2]
    assert np.isclose(got[-1].stamp, 0.5)
    assert src.stats.corrupt == 1 and src.stats.gaps == 1
    pat = ImageFolderSource(str(tmp_path / "frame_%04d.png"))
    assert len(list(pat)) == 4


def test_camera_source_hands_out_the_newest_frame(tmp_path):
    # OpenCV opens a file path like a device: the grab thread races through
    # it, and reads must skip what was superseded, never replay old frames.
    path = tmp_path / "cam.avi"
    _write_video(path, _frames(40), fps=30)
    src = CameraSource(str(path), fourcc=None, open_timeout=3.0)
    try:
        first = src.read(timeout=2.0)
        assert first is not None
        import time
        time.sleep(0.3)
        nxt = src.read(timeout=2.0)
        if nxt is not None:  # the file may have ended already: then no stale replay either
            assert nxt.seq == first.seq + 1
            assert nxt.stamp >= first.stamp
        assert src.stats.frames >= 1
    finally:
        src.close()
    assert src.read() is None
