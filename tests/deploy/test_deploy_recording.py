"""Recording a run in MCAP and replaying it: mcap's own reader accepts every
file, a killed writer's file reads back, a replay with the recorded config
gives the same states and commands, and the demo's video is H.264."""
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from mcap_check import validate_mcap

from arena.config import load_config
from arena.messages import ArenaState, LightCommand
from deploy.demo import DemoOptions, run_demo
from deploy.replay import replay
from deploy.runfile import RunFile

ARENA = """name = "rec"
[table]
width = 0.5
height = 0.4
[robots]
count = 8
spawn_x = -0.1
spawn_y = 0.0
spawn_spread = 0.05
[[parts]]
id = 0
shape = "square"
size = 0.1
x = 0.05
y = 0.0
marker = 2
[light]
radius = 0.08
motion = "target"
max_speed = 0.05
x = -0.1
y = 0.0
[camera]
width = 560
height = 440
px_per_mm = 1.0
height_m = 1.2
[sim]
action_period = 0.2
seed = 2
[goal]
part = 0
x = {goal_x}
y = 0.0
time_limit = 3
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    conf = out / "arena.toml"
    conf.write_text(ARENA.format(goal_x=0.15))
    report = run_demo(load_config(conf), DemoOptions(out_dir=out, video=True, video_width=280, frame_every=0.0,
                                                     quiet=True, state="tracker"))
    return out, report


def test_the_demo_records_a_run_that_mcaps_reader_accepts(recorded):
    out, report = recorded
    counts = validate_mcap(out / "run.mcap")
    frames = report["frame_source"]["frames"]
    assert frames == 16 and report["recording_dropped_frames"] == 0
    for topic in ("/camera/image", "/arena/state", "/light/command", "/light/status", "/arena/scene",
                  "/camera/annotations"):
        assert counts[topic] == frames, topic
    assert counts["/camera/reference"] == 1 and counts["/camera/calibration"] == 1 and counts["/events"] >= 2
    run = RunFile(out / "run.mcap")
    assert run.complete and not run.truncated
    assert run.metadata["run"]["controller"] == "baseline" and run.metadata["run"]["frames"] == "jpeg"
    assert run.attachments["config.toml"] == (out / "arena.toml").read_bytes()
    states = [m for _, _, m in run.messages(["/arena/state"])]
    assert all(isinstance(s, ArenaState) for s in states) and [s.seq for s in states] == list(range(frames))
    # Robots over the image and in the scene, where the tracker put them.
    _, _, ann = next(run.messages(["/camera/annotations"]))
    assert len(ann.circles) >= states[0].n_robots > 0
    _, _, scene = next(run.messages(["/arena/scene"]))
    robots = next(e for e in scene.entities if e.id == "robots")
    xy = np.array([[c.pose.position.x, c.pose.position.y] for c in robots.cylinders])
    np.testing.assert_allclose(xy, states[0].robot_xy)


def test_the_demo_video_is_h264_a_browser_plays(recorded):
    import av

    out, report = recorded
    with av.open(str(out / "demo.mp4")) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264" and s.codec_context.pix_fmt == "yuv420p"
        assert sum(1 for _ in c.decode(s)) == report["video_frames"] > 0


def test_a_replay_with_the_recorded_config_gives_identical_states_and_commands(recorded):
    out, _ = recorded
    result = replay(out / "run.mcap")
    s = result.summary()
    assert s["frames"] == 16 and s["states"] == s["recorded_states"] == 16
    assert s["commands"] == s["recorded_commands"] == 16
    assert s["identical"], s["first_difference"]
    assert all(isinstance(c, LightCommand) for c in result.commands)


def test_a_replay_with_another_goal_commands_differently(recorded, tmp_path):
    out, _ = recorded
    other = tmp_path / "other.toml"
    other.write_text(ARENA.format(goal_x=-0.15))
    result = replay(out / "run.mcap", config=other)
    s = result.summary()
    # The same frames, so the same robots; the controller aims elsewhere.
    assert s["states"] == 16
    assert not s["identical"] and s["commands_identical"] < 16


def test_replay_runs_the_loop_on_a_plain_video_in_place_of_the_camera(recorded, tmp_path):
    import cv2

    out, _ = recorded
    run = RunFile(out / "run.mcap")
    from deploy.runfile import McapFrameSource

    video = tmp_path / "table.avi"
    wr = None
    for frame in McapFrameSource(run):
        if wr is None:
            h, w = frame.image.shape[:2]
            wr = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (w, h))
        wr.write(frame.image)
    wr.release()
    result = replay(out / "run.mcap", camera=str(video))
    assert result.frames == 16 and len(result.commands) == 16 and not result.recorded_states
    # Recompressed footage: the tracker still finds the swarm and the part.
    recorded = [m for _, _, m in run.messages(["/arena/state"])]
    assert sum(s.n_robots for s in result.states) >= 0.8 * sum(s.n_robots for s in recorded)
    assert all(s.parts for s in result.states)


KILLED_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from arena.config import ArenaConfig
    from arena.messages import ArenaState
    from deploy.recorder import RunRecorder
    rec = RunRecorder(sys.argv[1], ArenaConfig(), frames="raw", flush_every=0.05)
    rng = np.random.default_rng(0)
    seen, k = -1, 0
    while True:
        rec.frame(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), k * 50_000_000)
        rec.message("/arena/state", k * 0.05, ArenaState(k * 0.05, k, np.arange(3), rng.random((3, 2)), np.zeros(3)))
        k += 1
        if rec.flushed_messages != seen:
            seen = rec.flushed_messages
            print(seen, flush=True)
        import time; time.sleep(0.005)
""")


def test_a_recording_whose_writer_was_killed_reads_back(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    flushed = []
    try:
        for line in proc.stdout:
            n = int(line)
            if n > 0:
                flushed.append(n)
            if len(flushed) >= 4:
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL and len(flushed) >= 4
    validate_mcap(path, complete=False)
    run = RunFile(path)
    assert not run.complete
    msgs = list(run.messages())
    # Everything flushed before the kill is there, frames and states alike.
    assert len(msgs) >= flushed[-1]
    topics = [t for t, _, _ in msgs]
    assert topics.count("/camera/image") >= flushed[-1] // 2 - 1
    states = [m for t, _, m in msgs if t == "/arena/state"]
    assert [s.seq for s in states] == list(range(len(states)))


@pytest.mark.parametrize("mode", ["raw", "jpeg", "jpeg_async"])
def test_each_frame_mode_records_what_the_tracker_saw(tmp_path, mode):
    from arena.config import ArenaConfig
    from deploy.recorder import RunRecorder

    rng = np.random.default_rng(1)
    ramp = np.add.outer(np.arange(60), np.arange(80))[..., None] * np.array([1.0, 1.5, 2.0]) + 20
    base = np.clip(ramp + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8)
    rec = RunRecorder(tmp_path / "f.mcap", ArenaConfig(), frames=mode)
    handed = [rec.frame(base, k * 100_000_000) for k in range(3)]
    rec.close()
    assert validate_mcap(tmp_path / "f.mcap")["/camera/image"] == 3
    from deploy.runfile import McapFrameSource

    back = [f.image for f in McapFrameSource(tmp_path / "f.mcap", check_frozen=False)]
    assert len(back) == 3
    for h, b in zip(handed, back):
        if mode == "jpeg_async":
            # The tracker saw the raw frame; the file holds its JPEG.
            assert h is base and np.abs(b.astype(int) - base).mean() < 4
        else:
            np.testing.assert_array_equal(h, b)


class _Sink:
    def set_light_target(self, x, y, intensity=None, radius=None):
        pass


def test_raw_frames_encoded_by_the_writer_replay_close_and_the_replay_says_so(recorded, tmp_path):
    """The table's default for frames born raw: JPEG in the writer thread, the
    tracker on the raw pixels. The replay comes close and reports why it is not exact."""
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from deploy.controllers import make_controller
    from deploy.loop import FrameClock, Loop, TrackerPerception
    from deploy.recorder import RunRecorder
    from deploy.runfile import McapFrameSource, RunFile
    from light_driver import open_light
    from vision import Pipeline
    from vision.sources import CallableSource

    out, _ = recorded
    run = RunFile(out / "run.mcap")
    cfg = load_config(run.extract(tmp_path / "cfg"))
    # Frames born raw: a run's frames with sharp synthetic noise the JPEG cannot keep.
    rng = np.random.default_rng(0)
    frames = [(np.clip(f.image + rng.integers(-12, 13, f.image.shape), 0, 255).astype(np.uint8), f.stamp)
              for f in McapFrameSource(out / "run.mcap")]
    rec = RunRecorder(tmp_path / "async.mcap", cfg, camera=run.camera_model(), meta={"controller": "baseline"})
    pipeline = Pipeline(cfg, run.camera_model())
    pipeline.learn_background([rec.reference(r, frames[0][1]) for r in run.references()])
    it = iter(frames)
    clock = FrameClock()
    light = open_light(light_driver_config(cfg), "twin", sink=_Sink(), clock=clock, stamp_clock=clock)
    loop = Loop(TrackerPerception(rec.wrap(CallableSource(lambda: next(it, None), name="raw")), pipeline, clock=clock),
                make_controller("baseline", cfg), light, clock=clock, observers=[rec], strict=True)
    assert loop.run().steps == len(frames)
    assert RunFile(tmp_path / "async.mcap").metadata["frame_record"] == {"as_seen": "1",
                                                                         "encoded_after": str(len(frames))}
    got = replay(tmp_path / "async.mcap")
    s = got.summary()
    assert s["exact_frames"] is False and s["frames_encoded_after"] == len(frames) == s["states"]
    # Close: the same robots, by id, within a few millimetres.
    err = []
    for a, b in zip(got.states, got.recorded_states):
        assert a.n_robots == b.n_robots
        ia, ib = dict(zip(a.robot_ids.tolist(), a.robot_xy)), dict(zip(b.robot_ids.tolist(), b.robot_xy))
        err += [np.hypot(*(ia[k] - ib[k])) for k in ia.keys() & ib.keys()]
    assert len(err) >= 0.9 * sum(st.n_robots for st in got.states)
    assert np.median(err) < 1e-3 and max(err) < 5e-3
    # A frame that carries its JPEG is written as those bytes, encoded by nobody.
    f = McapFrameSource(out / "run.mcap").read()
    rec = RunRecorder(tmp_path / "pass.mcap", cfg)
    assert rec.frame(f.image, 1, jpeg=f.jpeg) is f.image
    rec.close()
    (m,) = [m for _, _, m in RunFile(tmp_path / "pass.mcap").messages(["/camera/image"])]
    assert m.data == f.jpeg and RunFile(tmp_path / "pass.mcap").metadata["frame_record"]["encoded_after"] == "0"


def test_a_writer_that_falls_behind_drops_raw_frames_instead_of_eating_memory(tmp_path):
    from arena.config import ArenaConfig
    from deploy.recorder import RunRecorder

    img = np.zeros((480, 640, 3), np.uint8)
    # Room for two frames of raw pixels: the writer cannot drain 20 frames handed in at once.
    rec = RunRecorder(tmp_path / "f.mcap", ArenaConfig(), frames="raw", max_held_bytes=2 * img.nbytes)
    for k in range(20):
        assert rec.frame(img, k * 1_000_000) is img
    rec.close()
    got = validate_mcap(tmp_path / "f.mcap")["/camera/image"]
    assert got + rec.dropped == 20 and rec.dropped >= 1 and got >= 2 and rec._held_bytes == 0


def test_frames_encoded_side_by_side_are_written_in_order(tmp_path):
    from arena.config import ArenaConfig
    from deploy.recorder import RunRecorder
    from deploy.runfile import McapFrameSource

    frames = [np.full((120, 160, 3), 10 + 20 * k, np.uint8) for k in range(12)]
    rec = RunRecorder(tmp_path / "f.mcap", ArenaConfig(), frames="jpeg_async", encoders=3)
    for k, f in enumerate(frames):
        rec.frame(f, k * 33_000_000)
    rec.close()
    back = list(McapFrameSource(tmp_path / "f.mcap", check_frozen=False))
    assert [round(float(b.image.mean())) for b in back] == [10 + 20 * k for k in range(12)]
    assert [b.stamp for b in back] == sorted(b.stamp for b in back) and rec.dropped == 0


def test_robot_annotations_built_as_bytes_equal_those_built_one_by_one():
    """The scene's robot cylinders and the image's robot circles come from
    tiled wire bytes (no Python step per robot); they parse to the very
    messages made one by one, a robot at x = 0 included."""
    from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
    from foxglove_schemas_protobuf.Point2_pb2 import Point2

    from arena.config import config_from_dict
    from deploy import foxglove_msgs as fm
    from vision.config import camera_model

    cfg = config_from_dict({"robots": {"count": 40}, "camera": {"width": 640, "height": 480}})
    cam = camera_model(cfg)
    xy = np.random.default_rng(3).uniform(-0.4, 0.4, (40, 2))
    xy[5] = 0.0
    st = ArenaState(12.5, 7, np.arange(40), xy, np.zeros(40))
    ann = fm.Annotator(cfg, cam)
    assert list(ann.scene(12.5, st).entities[0].cylinders) == [fm._robot_cylinder(x, y) for x, y in xy]
    px = cam.project(np.c_[xy, np.full(40, fm.ROBOT_HEIGHT)])
    d = 2 * ann._radius_px(fm.ROBOT_DIAMETER / 2)
    want = [CircleAnnotation(timestamp=fm.stamp(12.5), position=Point2(x=float(u), y=float(v)), diameter=d,
                             thickness=2.0, fill_color=fm.CLEAR, outline_color=fm.ROBOT) for u, v in px]
    assert list(ann.image(12.5, st).circles) == want


def test_an_mjpeg_camera_hands_out_its_buffers_as_they_came(tmp_path):
    """``MjpegCameraSource`` through OpenCV's FFmpeg backend on a Motion-JPEG
    file (no camera here): its grab thread keeps the newest buffer as bytes,
    each frame carries the very JPEG the file holds and is its decoding, and
    the recorder writes those bytes. (With a V4L2 camera the same class turns
    off ``CAP_PROP_CONVERT_RGB`` instead; that line needs a device.)"""
    import cv2

    from arena.config import ArenaConfig
    from deploy.frames import MjpegCameraSource, MjpegFileSource, decode_jpeg
    from deploy.recorder import RunRecorder
    from deploy.runfile import McapFrameSource
    from vision.sources import SourceError

    path = tmp_path / "cam.avi"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    rng = np.random.default_rng(0)
    for k in range(60):
        wr.write(np.clip(rng.normal(60 + 2 * k, 20, (120, 160, 3)), 0, 255).astype(np.uint8))
    wr.release()
    packets = [f.jpeg for f in MjpegFileSource(path)]
    src = MjpegCameraSource(str(path), backend=cv2.CAP_FFMPEG, check_frozen=False)
    rec = RunRecorder(tmp_path / "cam.mcap", ArenaConfig(), frames="jpeg_async")
    got = []
    while not src.ended:
        f = src.read(2.0)
        if f is not None:
            got.append(f)
            assert rec.frame(f.image, len(got) * 33_000_000, jpeg=f.jpeg) is f.image
    src.close()
    rec.close()
    assert got and all(f.jpeg in packets for f in got)
    assert all(np.array_equal(decode_jpeg(f.jpeg), f.image) for f in got)
    back = list(McapFrameSource(tmp_path / "cam.mcap", check_frozen=False))
    assert [b.jpeg for b in back] == [f.jpeg for f in got] and rec.frames_encoded_after == 0
    with pytest.raises(SourceError, match="cannot open"):
        MjpegCameraSource(str(tmp_path / "no-such-camera"), backend=cv2.CAP_FFMPEG)


def test_the_jpeg_decoder_gives_opencvs_pixels_and_falls_back_on_what_it_cannot_take():
    """``decode_jpeg`` (libjpeg-turbo through simplejpeg) decodes colour and
    grey JPEGs to exactly the pixels ``cv2.imdecode`` gives, so recordings made
    either way replay the same; bytes it cannot take go to OpenCV."""
    import cv2

    from deploy import foxglove_msgs as fm
    from deploy.frames import decode_jpeg

    rng = np.random.default_rng(3)
    img = np.clip(rng.normal(100, 30, (90, 130, 3)), 0, 255).astype(np.uint8)
    for image in (img, img[:, :, 1].copy()):
        for sampling in (cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444):
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85, cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                                                   sampling])
            want = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
            got = decode_jpeg(buf.tobytes())
            assert got.shape == want.shape and np.array_equal(got, want)
            assert np.array_equal(fm.decode_image(fm.compressed_image(buf.tobytes(), 0.0)), want)
    assert decode_jpeg(b"\xff\xd8 not a jpeg") is None
    # A truncated file: whatever OpenCV makes of it (the fallback), nothing else.
    cut = buf.tobytes()[: len(buf) // 3]
    a, b = decode_jpeg(cut), cv2.imdecode(np.frombuffer(cut, np.uint8), cv2.IMREAD_UNCHANGED)
    assert (a is None and b is None) or np.array_equal(a, b)
