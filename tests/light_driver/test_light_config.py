"""The [light_driver] config section: defaults, paths and errors that name file and key."""
import pytest

from arena.errors import ConfigError
from light_testkit import RECT, make_config


def test_defaults_and_table_polygon_as_bound():
    cfg = make_config({})
    assert cfg.backend == "twin" and cfg.watchdog.timeout_ms == 300.0
    assert cfg.safety.bound == RECT
    assert cfg.dmx.fixture.channels == {"pan": 1, "pan_fine": 2, "tilt": 3, "tilt_fine": 4, "speed": 5,
                                        "dimmer": 6, "shutter": 7}
    assert cfg.zenoh.multicast_scouting is False and cfg.zenoh.mode == "peer"


def test_relative_paths_follow_the_config_file(tmp_path):
    cfg = make_config({"dmx": {"lamp": "calib/lamp.json"}, "can": {"dbc": "/abs/lamp.dbc"}},
                      file=str(tmp_path / "arena.toml"))
    assert cfg.dmx.lamp == str(tmp_path / "calib" / "lamp.json") and cfg.can.dbc == "/abs/lamp.dbc"


@pytest.mark.parametrize("light, key, words", [
    ({"backend": "laser"}, "light_driver.backend", "projector, dmx, can, twin"),
    ({"watchdog": {"timeout_ms": 0}}, "light_driver.watchdog.timeout_ms", ">= 10"),
    ({"watchdog": {"safe_mode": "park"}}, "light_driver.watchdog.safe_mode", "park_pan_deg"),
    ({"safety": {"bound": [[0, 0], [1, 0]]}}, "light_driver.safety.bound", "at least 3"),
    ({"safety": {"min_radius": 0.5, "max_radius": 0.2}}, "light_driver.safety.min_radius", "max_radius"),
    ({"safety": {"max_sped": 1.0}}, "light_driver.safety.max_sped", "unknown key"),
    ({"dmx": {"fixture": {"dimmer": 0}}}, "light_driver.dmx.fixture.dimmer", "needs a pan, tilt and dimmer"),
    ({"can": {"node_id": 99}}, "light_driver.can.node_id", "<= 15"),
    ({"can": {"options": {"x": [1]}}}, "light_driver.can.options.x", "strings, numbers or booleans"),
    ({"projector": {"profile": "square"}}, "light_driver.projector.profile", "flat, gaussian, cone"),
])
def test_errors_name_the_file_the_key_and_the_allowed_values(light, key, words):
    with pytest.raises(ConfigError) as e:
        make_config(light)
    assert e.value.key == key and e.value.file == "arena.toml" and words in str(e.value)


def test_zenoh_endpoints_are_checked():
    with pytest.raises(ConfigError, match=r"zenoh\.connect.*endpoint strings"):
        make_config({}, extra={"zenoh": {"connect": "tcp/127.0.0.1:7447"}})
    cfg = make_config({}, extra={"zenoh": {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]}})
    assert cfg.zenoh.connect == ("tcp/127.0.0.1:7447",)
