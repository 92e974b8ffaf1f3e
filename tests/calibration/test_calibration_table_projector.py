import numpy as np
import pytest

from calibration import metrics
from calibration.config import MarkerPosition, TableCalConfig, default_table_markers
from calibration.errors import CalibrationRefused
from calibration.projector import calibrate_projector, marker_pattern
from calibration.table import average_detections, calibrate_table, detect_markers
from calibration.twin import lay_markers


def _frames(twin, n=2):
    return average_detections([detect_markers(twin.grab(), "DICT_4X4_50") for _ in range(n)])


def test_table_recovers_camera_pose(twin, truth, ccfg, table_pts):
    markers = default_table_markers(1.2, 0.9)
    lay_markers(twin, markers, ccfg)
    r = calibrate_table(truth.camera, _frames(twin), markers, ccfg.table, robot_height=0.034)
    assert sorted(r.residual_mm) == [m.id for m in markers]
    assert r.rms_mm < 1.5
    assert metrics.camera_table_error_mm(truth.camera, r.camera, table_pts) < 0.8
    assert metrics.camera_table_error_mm(truth.camera, r.camera, table_pts, z=0.034) < 0.8
    assert np.linalg.norm(r.camera.center - truth.camera.center) < 0.01
    # The robot-height map is the plane 34 mm up, not the table.
    px = truth.camera.project(np.array([[0.3, 0.2, 0.034]]))
    und = r.camera.undistort(px) @ r.camera.K[:2, :2].T + r.camera.K[:2, 2]
    assert np.allclose(r.heights["robot"].to_table(und), [[0.3, 0.2]], atol=1.5e-3)
    assert r.heights["robot"].z == pytest.approx(0.034)


def test_table_refuses_too_few_markers(twin, truth, ccfg):
    markers = default_table_markers(1.2, 0.9)
    lay_markers(twin, markers[:3], ccfg)  # only three on the table
    with pytest.raises(CalibrationRefused, match=r"saw 3 of the 8 configured markers.*Not seen: 3, 4, 5, 6, 7"):
        calibrate_table(truth.camera, _frames(twin, 1), markers, ccfg.table)


def test_table_refuses_a_mismeasured_marker(twin, truth, ccfg):
    markers = default_table_markers(1.2, 0.9)
    lay_markers(twin, markers, ccfg)
    wrong = list(markers)
    wrong[4] = MarkerPosition(4, markers[4].x + 0.02, markers[4].y)  # tape read 2 cm off
    with pytest.raises(CalibrationRefused, match=r"worst markers: id 4") as e:
        calibrate_table(truth.camera, _frames(twin, 1), wrong, TableCalConfig(max_residual_mm=2.0))
    assert e.value.result is not None and e.value.result.residual_mm[4] > 5


def test_projector_recovers_map(twin, truth, ccfg, table_pts):
    r = calibrate_projector(truth.camera, twin.show, twin.grab, ccfg.projector)
    assert r.markers_seen >= 20
    assert r.rms_mm < 2.0
    assert metrics.projector_error_mm(truth.projector, r.projector, table_pts) < 1.0
    assert twin._projector_image is None  # left dark


def test_projector_refuses_when_dark(twin, truth, ccfg):
    with pytest.raises(CalibrationRefused, match="saw 0 of the 40 projected markers"):
        calibrate_projector(truth.camera, lambda img: None, twin.grab, ccfg.projector)


def test_marker_pattern_corners_match_image(ccfg):
    p = marker_pattern(ccfg.projector)
    found = detect_markers(p.image, ccfg.projector.dictionary)
    assert len(found) == ccfg.projector.markers_x * ccfg.projector.markers_y
    for k, c in found.items():
        assert np.abs(c - p.corners[k]).max() < 0.6
