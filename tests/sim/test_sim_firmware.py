"""The twin's firmware robots: the C program in firmware/, built for the host,
against the Python phototaxis model it must behave like; the overhead
controller's messages as kilolib handles them; the builds themselves."""
import types

import numpy as np
import pytest

from arena.config import RobotsConfig, config_from_dict
from arena.errors import ConfigError
from sim.firmware_build import (FirmwareBuildError, HOST_FLAGS, _compiler, _run, avr_compiler, avr_object,
                                host_library)
from sim.firmware_model import BATTERY, IDLE, RESET, RUN, RUNNING, SLEEP, SLEEPING, VOLTAGE, WAKEUP, \
    FirmwareModel, battery_band
from sim.firmware_params import FirmwareParamError, firmware_params, read_defines
from sim.kilobots import PhototaxisModel
from sim.world import Twin

PARAMS = firmware_params()


def _config(model, n=15, **robots):
    return config_from_dict({"robots": {"count": n, "model": model, "sensor_noise": 0.0,
                                        "sensing_hz": PARAMS.sensing_hz, "threshold": PARAMS.threshold, **robots},
                             "parts": [{"shape": "square"}], "light": {"x": -0.22, "y": 0.05}})


def _twin(model, seed=7, n=15, **robots):
    return Twin(_config(model, n, **robots), seed=seed)


# ---------------------------------------------------------------- builds

def test_host_build_is_warning_free_under_werror(tmp_path):
    lib = host_library(build_dir=tmp_path)
    assert lib.is_file() and lib.parent == tmp_path
    assert "-Werror" in HOST_FLAGS and "-Wall" in HOST_FLAGS and "-Wextra" in HOST_FLAGS
    # the same flags turn a warning into a failed build
    bad = tmp_path / "warns.c"
    bad.write_text("int f(int x) { int unused; return x; }\n")
    with pytest.raises(FirmwareBuildError, match="unused"):
        _run([_compiler(), *HOST_FLAGS, str(bad), "-o", str(tmp_path / "warns.so")], "warning check")


@pytest.mark.skipif(avr_compiler() is None, reason="avr-gcc not installed (make setup installs gcc-avr as root)")
def test_avr_object_compiles_against_the_kilolib_api(tmp_path):
    obj = avr_object(build_dir=tmp_path)
    data = obj.read_bytes()
    assert data[:4] == b"\x7fELF" and data[18] == 83  # e_machine EM_AVR


def test_parameters_come_from_the_header(tmp_path):
    assert PARAMS.sense_ticks == read_defines(PARAMS_FILE)["PHOTOTAXIS_SENSE_TICKS"]
    assert PARAMS.threshold == read_defines(PARAMS_FILE)["PHOTOTAXIS_DROP_PERMILLE"] / 1000
    assert PARAMS.sensing_hz == pytest.approx(31 / PARAMS.sense_ticks)
    cfg = PARAMS.robot_config(RobotsConfig())
    assert (cfg.sensing_hz, cfg.threshold) == (PARAMS.sensing_hz, PARAMS.threshold)
    with pytest.raises(FirmwareParamError, match="nope.h"):
        read_defines(tmp_path / "nope.h")


from sim.firmware_build import FIRMWARE  # noqa: E402

PARAMS_FILE = FIRMWARE / "phototaxis.h"


def test_config_accepts_the_firmware_model_and_names_it_in_errors():
    assert config_from_dict({"robots": {"model": "firmware"}}).robots.model == "firmware"
    with pytest.raises(ConfigError, match="firmware"):
        config_from_dict({"robots": {"model": "fast"}})


# ---------------------------------------------------------------- parity

class _Readings:
    """A light that is never looked at: ``sense`` is replaced by a script."""
    state = types.SimpleNamespace(x=0.0, y=0.0, radius=0.1, intensity=1.0)


def test_same_light_readings_give_the_same_motor_commands():
    n, steps, dt = 40, 400, 0.1
    cfg = PARAMS.robot_config(RobotsConfig(count=n, sensor_noise=0.0))
    py = PhototaxisModel(cfg, n, np.random.default_rng(5))
    fw = FirmwareModel(cfg, n, np.random.default_rng(5))
    script = np.random.default_rng(11)
    # a slow random walk of readings per robot, on the 10-bit scale
    walk = np.clip(500 + np.cumsum(script.normal(0, 25, (steps, n)), 0), 0, 1023).round()
    # No reading a multiple of 20, so no reading is ever exactly 95 % of a
    # best one: at that tie the firmware's integer test says "no drop" and the
    # Python model's float test may say either.
    walk[walk % 20 == 0] += 1
    walk /= 1023
    xy = np.zeros((n, 2))
    flips = 0
    for k in range(steps):
        reading = walk[k]
        py.sense = fw.sense = lambda xy, light, r=reading: r.copy()
        before = py.turn.copy()
        py.command(k * dt, xy, _Readings, dt)
        fw.command(k * dt, xy, _Readings, dt)
        flips += int((py.turn != before).sum())
        # the motors the firmware set are the pivot the Python rule chose
        left = np.where(py.turn > 0, 70, 0)
        right = np.where(py.turn < 0, 70, 0)
        np.testing.assert_array_equal(fw.motors[:, 0], left)
        np.testing.assert_array_equal(fw.motors[:, 1], right)
    assert flips > 100                          # the script made them reverse, often


@pytest.mark.slow
def test_positions_match_the_python_model_after_60_s_noise_off():
    for seed in (0, 7):
        py, fw = _twin("phototaxis", seed), _twin("firmware", seed)
        np.testing.assert_allclose(fw.robot_xy(), py.robot_xy(), atol=0)  # same spawn
        py.advance(60.0)
        fw.advance(60.0)
        err = np.hypot(*(fw.robot_xy() - py.robot_xy()).T)
        assert err.max() < 1e-3, f"seed {seed}: {err.max() * 1e3:.4f} mm"
        assert fw.model.counters()["spinups"] > 10 * fw.n_robots   # they zigzagged, not circled
        d0 = np.hypot(-0.3 + 0.22, 0.05)
        d = np.hypot(*(fw.robot_xy() - (-0.22, 0.05)).T)
        assert np.median(d) < d0                  # and came to the light


def test_snapshot_restore_continues_the_firmware_exactly():
    tw = _twin("firmware", 3)
    tw.advance(5.0)
    snap = tw.snapshot()
    tw.advance(5.0)
    a = tw.robot_xy()
    tw.restore(snap)
    tw.advance(5.0)
    np.testing.assert_array_equal(tw.robot_xy(), a)


# ---------------------------------------------------------------- the OHC's messages

def test_pause_run_reset_sleep_as_kilolib_handles_them():
    tw = _twin("firmware", 2)
    m = tw.model
    tw.advance(2.0)
    assert (m.mode == RUNNING).all() and (m.motors.max(1) > 0).all()
    m.ohc(WAKEUP)                                # KiloGUI's pause
    tw.advance(1.0)                              # robots pressed together settle
    xy = tw.robot_xy()
    tw.advance(3.0)
    assert (m.mode == IDLE).all() and (m.motors == 0).all()
    np.testing.assert_allclose(tw.robot_xy(), xy, atol=1e-5)
    spins = m.counters()["spinups"]
    m.ohc(RUN)
    tw.advance(2.0)
    assert (m.mode == RUNNING).all()
    assert m.counters()["spinups"] >= spins + tw.n_robots       # each motor kicked again on resume
    assert np.hypot(*(tw.robot_xy() - xy).T).min() > 1e-3
    m.ohc(RESET)
    tw.advance(1.0)
    assert (m.mode == IDLE).all() and (m.motors == 0).all()
    m.ohc(SLEEP)
    tw.advance(0.5)
    assert (m.mode == SLEEPING).all() and (m.led == 0).all()
    m.ohc(RUN)
    tw.advance(0.5)
    assert (m.mode == RUNNING).all() and (m.led == 0b001100).all()   # the program's green


def test_voltage_shows_each_battery_in_kilolibs_colours():
    tw = _twin("firmware", 1, n=40)
    m = tw.model
    m.ohc(VOLTAGE)
    tw.advance(0.2)
    assert (m.mode == BATTERY).all()
    for v, c in zip(m.battery, m.led):
        band = battery_band(c)
        lo, hi = {"> 682": (683, 1023), "649-682": (649, 682), "615-648": (615, 648), "<= 614": (0, 614)}[band]
        assert lo <= v <= hi
    assert len({battery_band(c) for c in m.led}) >= 3


def test_firmware_robots_start_running_by_default():
    tw = Twin(config_from_dict({"robots": {"count": 5, "model": "firmware"}}), seed=0)
    tw.advance(1.0)
    assert (tw.model.mode == RUNNING).all()
    assert tw.model.params.sensing_hz == PARAMS.sensing_hz


def test_firmware_reverses_strictly_below_95_percent_of_the_best():
    cfg = PARAMS.robot_config(RobotsConfig(count=1, sensor_noise=0.0))
    fw = FirmwareModel(cfg, 1, np.random.default_rng(0))
    period = PARAMS.sense_ticks / PARAMS.ticks_per_sec
    t = float(fw.next_sense[0])
    turns = []
    for reading in (600, 590, 570, 570, 569, 700):
        fw.sense = lambda xy, light, r=reading: np.array([r / 1023])
        fw.command(t, np.zeros((1, 2)), _Readings, period)
        turns.append(fw.turn[0])
        t += period
    # 570 is exactly 95 % of 600: no reversal; 569 is below: reversal (best then 569)
    assert turns[:4] == [turns[0]] * 4 and turns[4] == -turns[0] and turns[5] == turns[4]
