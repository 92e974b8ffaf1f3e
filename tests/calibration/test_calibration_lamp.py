import numpy as np
import pytest

from arena.models import LampModel
from calibration import metrics
from calibration.errors import CalibrationRefused
from calibration.lamp import fit_lamp, sweep
from calibration.twin import make_twin


def _sweep(twin, truth, ccfg):
    return sweep(twin.set_lamp, twin.grab, truth.camera, ccfg.lamp.pan, ccfg.lamp.tilt)


def test_lamp_geometry_recovered(twin, truth, ccfg, table_pts):
    obs = _sweep(twin, truth, ccfg)
    seen = [o for o in obs if o.xy is not None]
    assert len(seen) >= 12
    r = fit_lamp(obs, ccfg.lamp, LampModel(position=[0, 0, 2.0]))
    assert r.rms_mm < 3.0
    assert metrics.lamp_error_mm(truth.lamp, r.lamp, table_pts) < 3.0
    assert np.linalg.norm(r.lamp.position - truth.lamp.position) < 0.05
    assert r.lamp.tilt_offset_deg == pytest.approx(truth.lamp.tilt_offset_deg, abs=1.0)
    assert r.lamp.pan_scale == pytest.approx(truth.lamp.pan_scale, abs=0.01)
    assert r.lamp.tilt_scale > 0
    assert twin._lamp is None  # left dark


def test_lamp_that_never_lights_is_refused(arena_cfg, truth, ccfg):
    dead = make_twin(truth, arena_cfg, seed=1, lamp_works=False)
    obs = _sweep(dead, truth, ccfg)
    assert all(o.xy is None for o in obs)
    with pytest.raises(CalibrationRefused, match=r"no spot at any of the 18 pan/tilt settings"):
        fit_lamp(obs, ccfg.lamp)


def test_aim_inverts_spot_on_one_branch():
    lamp = LampModel(position=[0.1, -0.05, 1.9], yaw=0.4, pitch=0.05, roll=-0.03, pan_offset_deg=265.0,
                     tilt_offset_deg=133.0, pan_scale=1.02, tilt_scale=0.98)
    rng = np.random.default_rng(0)
    xy = rng.uniform([-0.6, -0.45], [0.6, 0.45], (400, 2))
    pan, tilt = lamp.aim(xy)
    assert np.all(lamp.in_range(pan, tilt))
    assert np.abs(lamp.spot(pan, tilt) - xy).max() < 1e-9
    # One branch: tilt never crosses to the other side of its zero, so a path
    # across the table never flips the head over.
    assert np.all(tilt >= lamp.tilt_offset_deg - 1e-9)
    # Near the point under the lamp small moves stay small in tilt.
    below = lamp.position[:2]
    p1, t1 = lamp.aim(below + [[0.003, 0.0]])
    p2, t2 = lamp.aim(below + [[0.006, 0.0]])
    assert abs(t1[0] - t2[0]) < 1.0


def test_aim_folds_into_fixture_range():
    # Offsets near the range ends: the primary solution would leave the range.
    lamp = LampModel(position=[0, 0, 2.0], pan_offset_deg=480.0, tilt_offset_deg=250.0)
    xy = np.array([[0.5, 0.0], [-0.5, 0.1], [0.0, -0.4]])
    pan, tilt = lamp.aim(xy)
    assert np.all(lamp.in_range(pan, tilt))
    assert np.abs(lamp.spot(pan, tilt) - xy).max() < 1e-9
