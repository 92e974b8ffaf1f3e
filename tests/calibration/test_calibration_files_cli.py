import json

import numpy as np
import pytest

from arena import calibfile
from arena.config import config_from_dict
from arena.errors import CalibrationFileError, ConfigError
from arena.models import CameraModel, LampModel, ProjectorMap, TableHomography
from calibration import files
from calibration.config import calibration_config
from deploy.cli import main


def _camera():
    return CameraModel.overhead(1.2, 0.9, 640, 480, dist=(-0.2, 0.05, 0.001, 0.0, -0.01))


def test_round_trip_every_kind(tmp_path):
    cam = _camera()
    models = [cam, TableHomography(np.eye(3) * 2, 0.034), ProjectorMap.fit_rectangle(1.2, 0.9, 1280, 800),
              LampModel(position=[0.1, 0.2, 1.9], yaw=0.3, tilt_scale=0.99)]
    for m in models:
        p = calibfile.save(tmp_path / f"{type(m).__name__}.json", m, residuals={"rms_mm": 0.4})
        doc = calibfile.load_document(p)
        assert doc["residuals"] == {"rms_mm": 0.4} and doc["created"][:2] == "20"
        back = calibfile.load(p)
        # JSON keeps every float exactly.
        assert json.dumps(back.to_dict(), sort_keys=True) == json.dumps(m.to_dict(), sort_keys=True)
    back = calibfile.load(tmp_path / "CameraModel.json", "camera")
    pts = np.array([[0.3, -0.2], [-0.5, 0.4]])
    assert np.allclose(back.pixel_to_table(cam.project(pts)), pts, atol=1e-9)


def test_posed_camera_and_heights(tmp_path):
    cam = _camera()
    heights = {"table": cam.homography(0.0), "robot": cam.homography(0.034)}
    p = files.save_posed_camera(tmp_path / "camera.json", cam, heights, {"rms_mm": 0.3}, {"0": [0.1, 0.2]})
    assert np.allclose(files.load_posed_camera(p).tvec, cam.tvec)
    h = files.load_heights(p)
    assert h["robot"].z == pytest.approx(0.034)
    # An intrinsics-only file is not a table calibration.
    q = calibfile.save(tmp_path / "intr.json", cam, extra={"pose": False})
    with pytest.raises(CalibrationFileError, match=r"intr.json, key 'extra.pose': holds intrinsics only"):
        files.load_posed_camera(q)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(version=7), r"key 'version': version 7 not supported"),
    (lambda d: d.update(kind="lens"), r"key 'kind': must be one of"),
    (lambda d: d["model"].pop("dist"), r"key 'model.dist': missing"),
    (lambda d: d["model"].update(K=[[1, 0], [0, 1]]), r"key 'model.K': must have shape 3x3"),
    (lambda d: d["model"].update(width=-3), r"key 'model.width': must be a positive whole number"),
    (lambda d: d["extra"]["heights"]["robot"].update(H=[1, 2]), r"key 'extra.heights.robot.H': must have shape 3x3"),
])
def test_rejects_bad_files_naming_the_field(tmp_path, edit, match):
    cam = _camera()
    p = files.save_posed_camera(tmp_path / "camera.json", cam, {"table": cam.homography(0.0),
                                                                 "robot": cam.homography(0.034)}, {}, {})
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationFileError, match=match):
        calibfile.load(p, "camera")
        files.load_heights(p)


def test_wrong_kind_and_not_json(tmp_path):
    p = calibfile.save(tmp_path / "lamp.json", LampModel(position=[0, 0, 2]))
    with pytest.raises(CalibrationFileError, match="is a lamp calibration, expected camera"):
        calibfile.load(p, "camera")
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        calibfile.load(tmp_path / "bad.json")


def test_config_section_errors_name_keys():
    with pytest.raises(ConfigError, match=r"key 'calibration.table.markers\[1\].y': is required"):
        calibration_config(config_from_dict({"calibration": {"table": {"markers": [{"id": 0, "x": 0, "y": 0},
                                                                                    {"id": 1, "x": 0.2}]}}}))
    with pytest.raises(ConfigError, match=r"key 'calibration.board.type': must be one of chessboard, charuco"):
        calibration_config(config_from_dict({"calibration": {"board": {"type": "circles"}}}))
    with pytest.raises(ConfigError, match=r"key 'calibration.lamp.speed': unknown key"):
        calibration_config(config_from_dict({"calibration": {"lamp": {"speed": 3}}}))


@pytest.mark.slow
def test_cli_chain_on_the_twin(tmp_path, capsys):
    cfg = tmp_path / "arena.toml"
    cfg.write_text('[calibration]\noutput_dir = "cal"\n[calibration.board]\ncols = 8\nrows = 5\nsquare = 0.03\n'
                   '[calibration.lamp]\npan = [150.0, 220.0, 290.0, 360.0]\ntilt = [139.0, 145.0, 151.0]\n'
                   'min_spots = 6\n')
    common = ["--config", str(cfg), "--twin", "--twin-size", "400x300", "--quiet"]
    assert main(["calibrate", "camera", *common, "--views", "10"]) == 0
    assert main(["calibrate", "table", *common]) == 0
    assert main(["calibrate", "projector", *common]) == 0
    assert main(["calibrate", "lamp", *common]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert [line.split(":")[0] for line in out] == ["camera", "table", "projector", "lamp"]
    assert "vs twin truth" in out[1]
    cal = tmp_path / "cal"
    for name in ("camera_intrinsics.json", "camera.json", "table.json", "projector.json", "lamp.json",
                 "camera_report.png", "table_report.png", "projector_report.png", "lamp_report.png"):
        assert (cal / name).stat().st_size > 0
    assert calibfile.load_document(cal / "lamp.json", "lamp")["residuals"]["rms_mm"] < 5.0


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["calibrate", "table", "--out", str(tmp_path), "--twin"]) == 2
    err = capsys.readouterr().err
    assert "camera_intrinsics.json: no such file" in err and err.count("\n") == 1
    assert main(["calibrate", "camera", "--out", str(tmp_path)]) == 2
    assert "give --images DIR or --device N" in capsys.readouterr().err
