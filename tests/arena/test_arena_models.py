import json

import numpy as np
import pytest

from arena import calibfile
from arena.errors import CalibrationFileError
from arena.models import CameraModel, LampModel, ProjectorMap, TableHomography

rng = np.random.default_rng(3)
PTS = rng.uniform([-0.55, -0.4], [0.55, 0.4], size=(50, 2))


def test_camera_round_trip_with_distortion_and_height():
    cam = CameraModel.overhead(1.2, 0.9, 1920, 1080, height_m=1.4, dist=(-0.2, 0.05, 0.001, -0.001, 0.0))
    for z in (0.0, 0.034):
        px = cam.project(np.c_[PTS, np.full(len(PTS), z)])
        assert np.allclose(cam.pixel_to_table(px, z=z), PTS, atol=1e-7)


def test_parallax_is_real():
    cam = CameraModel.overhead(1.2, 0.9, 1920, 1080, height_m=1.5)
    corner = np.array([[0.5, 0.4]])
    top = cam.project(np.c_[corner, [0.034]])
    # Read at table height, a robot top near the corner lands ~ 34/1500 of its
    # distance from the centre further out: more than a centimetre here.
    err = np.linalg.norm(cam.pixel_to_table(top, z=0.0) - corner)
    assert 0.010 < err < 0.02
    assert np.allclose(cam.pixel_to_table(top, z=0.034), corner, atol=1e-9)


def test_homography_matches_camera_without_distortion():
    cam = CameraModel.overhead(1.2, 0.9, 1280, 960, height_m=1.5)
    H = cam.homography(z=0.034)
    px = cam.project(np.c_[PTS, np.full(len(PTS), 0.034)])
    assert np.allclose(H.to_table(px), PTS, atol=1e-9)
    assert np.allclose(H.to_pixels(PTS), px, atol=1e-6)


def test_projector_map_round_trip():
    P = ProjectorMap.fit_rectangle(1.2, 0.9, 1920, 1080)
    assert np.allclose(P.to_table(P.to_projector(PTS)), PTS)
    assert np.allclose(P.to_projector([[-0.6, 0.45]]), [[0, 0]], atol=1e-6)


@pytest.mark.parametrize("pose", [dict(), dict(yaw=0.7, pitch=0.1, roll=-0.05)])
def test_lamp_aim_inverts_spot(pose):
    lamp = LampModel([0.2, -0.3, 1.8], pan_scale=1.02, tilt_scale=0.98, **pose)
    pan, tilt = lamp.aim(PTS)
    assert np.allclose(lamp.spot(pan, tilt), PTS, atol=1e-9)
    assert np.all(lamp.in_range(pan, tilt))


def test_calibration_files(tmp_path):
    cam = CameraModel.overhead(1.2, 0.9, 640, 480)
    p = calibfile.save(tmp_path / "cam.json", cam, residuals={"rms_px": 0.12})
    back = calibfile.load(p, "camera")
    assert np.allclose(back.K, cam.K) and back.width == 640
    doc = calibfile.load_document(p)
    assert doc["residuals"]["rms_px"] == 0.12 and doc["created"]
    with pytest.raises(CalibrationFileError, match="is a camera calibration, expected lamp"):
        calibfile.load(p, "lamp")
    for mutate, key in [(lambda d: d.__setitem__("version", 9), "version"),
                        (lambda d: d["model"].__setitem__("K", [[1, 2], [3, 4]]), "model.K"),
                        (lambda d: d["model"].pop("tvec"), "model.tvec"),
                        (lambda d: d.__setitem__("kind", "radar"), "kind")]:
        d = json.loads(p.read_text())
        mutate(d)
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(d))
        with pytest.raises(CalibrationFileError, match=f"key '{key}'"):
            calibfile.load(bad)
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        calibfile.load(tmp_path / "junk.json")
    for model in (TableHomography(np.eye(3), 0.034), ProjectorMap.fit_rectangle(1, 1, 100, 100),
                  LampModel([0, 0, 2.0], yaw=0.2)):
        q = calibfile.save(tmp_path / "m.json", model)
        assert type(calibfile.load(q)) is type(model)
