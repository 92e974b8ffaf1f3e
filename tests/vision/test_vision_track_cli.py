"""``kbarena track VIDEO --config CFG`` on a clean video rendered by the twin
and written by OpenCV: the CSV holds every robot where the twin put it, the
overlay video has one frame per input frame."""
import csv

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from deploy.cli import main  # noqa: E402
from deploy.vision_scenarios import Scenario, write_clip  # noqa: E402


def _scenario():
    cfg = {"name": "clip", "table": {"width": 0.5, "height": 0.4},
           "robots": {"count": 8, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.15},
           "light": {"radius": 0.08, "x": 0.1, "y": -0.05, "profile": "gaussian"},
           "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": -0.15, "y": 0.1, "marker": 2}],
           "goal": {"part": 0},
           "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2},
           "render": {"led_off": 0.0}}
    return Scenario("clip", cfg, frames=8)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return write_clip(_scenario(), tmp_path_factory.mktemp("clip"), seed=3)


def test_track_writes_csv_and_overlay_matching_the_twin(clip):
    video, ref, conf, truths = clip
    out_csv = video.parent / "tracks.csv"
    out_ov = video.parent / "overlay.mp4"
    rc = main(["track", str(video), "--config", str(conf), "--background", str(ref), "--csv", str(out_csv),
               "--overlay", str(out_ov), "--overlay-width", "280", "--quiet"])
    assert rc == 0
    rows = [r for r in csv.DictReader(open(out_csv)) if r["kind"] == "robot"]
    assert {r["frame"] for r in rows} == {str(k) for k in range(len(truths))}
    err = []
    for k, t in enumerate(truths):
        xy = np.array([[float(r["x"]), float(r["y"])] for r in rows if int(r["frame"]) == k])
        assert len(xy) == t.n_robots
        d, _ = cKDTree(xy).query(t.robot_xy)
        err.append(d)
    assert np.sqrt(np.mean(np.concatenate(err) ** 2)) < 0.001
    # Headings come from the LEDs on every robot.
    assert all(r["heading"] != "" for r in rows)
    cap = cv2.VideoCapture(str(out_ov))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == len(truths)


def test_track_without_a_reference_learns_the_board_from_the_first_frame(clip):
    video, ref, conf, truths = clip
    out_csv = video.parent / "tracks_boot.csv"
    assert main(["track", str(video), "--config", str(conf), "--csv", str(out_csv), "--no-overlay", "--quiet"]) == 0
    rows = [r for r in csv.DictReader(open(out_csv)) if r["frame"] == "0" and r["kind"] == "robot"]
    assert len(rows) == truths[0].n_robots


def test_track_rejects_a_bad_reference_image(clip, tmp_path, capsys):
    video, ref, conf, truths = clip
    bad = tmp_path / "small.png"
    cv2.imwrite(str(bad), np.zeros((10, 10, 3), np.uint8))
    rc = main(["track", str(video), "--config", str(conf), "--background", str(bad), "--no-overlay", "--quiet",
               "--csv", str(tmp_path / "x.csv")])
    assert rc == 2
    assert "small.png" in capsys.readouterr().err


def test_plain_video_without_config_gives_pixels_the_radius_and_no_light(clip, tmp_path, capsys):
    # The clip's lamp is on, but nothing says there is one: no light is reported.
    video, ref, conf, truths = clip
    out_csv = tmp_path / "plain.csv"
    assert main(["track", str(video), "--csv", str(out_csv), "--no-overlay"]) == 0
    err = capsys.readouterr().err
    assert "robot radius" in err
    from arena.config import load_config
    from vision.config import camera_model
    cam = camera_model(load_config(conf))
    # 1 px/mm at the table, the robot tops 34 mm nearer the lens at 1.2 m.
    r_true = 16.5 * 1.2 / (1.2 - 0.034)
    r_got = float(err.split("robot radius ")[1].split(" px")[0])
    assert abs(r_got / r_true - 1) < 0.1
    rows = list(csv.DictReader(open(out_csv)))
    assert {r["kind"] for r in rows} == {"robot"}
    assert all(r["x"] == "" and r["y"] == "" for r in rows)
    last = len(truths) - 1
    uv = np.array([[float(r["u_px"]), float(r["v_px"])] for r in rows if int(r["frame"]) == last])
    top = cam.project(np.c_[truths[last].robot_xy, np.full(truths[last].n_robots, 0.034)])
    d, _ = cKDTree(uv).query(top)
    assert len(uv) == truths[last].n_robots and np.max(d) < 1.5


def test_with_a_lamp_off_reference_the_light_is_reported(clip, tmp_path):
    video, ref, conf, truths = clip
    out_csv = tmp_path / "lit.csv"
    assert main(["track", str(video), "--background", str(ref), "--csv", str(out_csv), "--no-overlay",
                 "--quiet"]) == 0
    kinds = [r["kind"] for r in csv.DictReader(open(out_csv))]
    assert "light" in kinds


def _board_video(path, frames=40, fps=15.0):
    """A board with a cable, tape and noise, no robot."""
    rng = np.random.default_rng(0)
    base = np.full((360, 480, 3), 175, np.uint8)
    cv2.ellipse(base, (300, 200), (90, 60), 20, 0, 300, (35, 35, 35), 3, cv2.LINE_AA)
    cv2.rectangle(base, (40, 40), (160, 70), (120, 140, 160), -1)
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (480, 360))
    for _ in range(frames):
        wr.write(np.clip(base + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8))
    wr.release()
    return path


@pytest.mark.parametrize("radius", [None, 12.0])
def test_a_video_without_robots_says_so_and_exits_non_zero(tmp_path, capsys, radius):
    video = _board_video(tmp_path / "board.avi")
    extra = [] if radius is None else ["--robot-radius-px", str(radius)]
    rc = main(["track", str(video), "--csv", str(tmp_path / "t.csv"), "--no-overlay", "--quiet"] + extra)
    err = capsys.readouterr().err
    assert rc == 3
    assert "no Kilobot" in err and "radius" in err
    if radius is not None:
        assert "12.0 px" in err
