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
           "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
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
    rows = list(csv.DictReader(open(out_csv)))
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
    rows = [r for r in csv.DictReader(open(out_csv)) if r["frame"] == "0"]
    assert len(rows) == truths[0].n_robots


def test_track_rejects_a_bad_reference_image(clip, tmp_path, capsys):
    video, ref, conf, truths = clip
    bad = tmp_path / "small.png"
    cv2.imwrite(str(bad), np.zeros((10, 10, 3), np.uint8))
    rc = main(["track", str(video), "--config", str(conf), "--background", str(bad), "--no-overlay", "--quiet",
               "--csv", str(tmp_path / "x.csv")])
    assert rc == 2
    assert "small.png" in capsys.readouterr().err
