import math

import pytest

from arena.config import load_config
from arena.errors import ConfigError

GOOD = """
name = "lab-a"
[table]
width = 1.5
height = 1.0
[robots]
count = 20
model = "phototaxis"
[[parts]]
shape = "square"
size = 0.12
x = 0.1
theta_deg = 90
[[parts]]
id = 7
shape = "T"
marker = 3
[goal]
part = 7
x = 0.3
"""


def write(tmp_path, text):
    p = tmp_path / "arena.toml"
    p.write_text(text)
    return p


def test_good_config(tmp_path):
    cfg = load_config(write(tmp_path, GOOD))
    assert cfg.name == "lab-a"
    assert cfg.table.width == 1.5 and cfg.robots.count == 20 and cfg.robots.model == "phototaxis"
    sq, t = cfg.parts
    assert sq.width == sq.height == 0.12 and math.isclose(sq.theta, math.pi / 2)
    assert (t.id, t.marker, t.width, t.height) == (7, 3, 0.14, 0.21)
    assert cfg.goal.part == 7
    assert cfg.table.polygon[0] == (-0.75, -0.5)


@pytest.mark.parametrize("text, key, words", [
    ("[robots]\nmodel = 'fast'", "robots.model", "direct, phototaxis"),
    ("[robots]\ncount = -3", "robots.count", ">= 0"),
    ("[robots]\ncount = 'many'", "robots.count", "whole number"),
    ("[robots]\ncuont = 3", "robots.cuont", "unknown key"),
    ("[[parts]]\nshape = 'hexagon'", "parts[0].shape", "square, rect, L, T, C"),
    ("[[parts]]\nshape = 'L'\nthickness = 0.5", "parts[0].thickness", "smaller"),
    ("[light]\nprofile = 'laser'", "light.profile", "flat, gaussian, cone"),
    ("[camera]\ndistortion = [0.1]", "camera.distortion", "4, 5 or 8"),
    ("[lamp]\nx = 1", "lamp", "unknown key"),
    ("[[parts]]\nshape='square'\n[goal]\npart = 4", "goal.part", "no part with id 4"),
    ("[table]\nbound = [[0, 0], [1, 1]]", "table.bound", "at least 3"),
])
def test_errors_name_file_key_and_allowed(tmp_path, text, key, words):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert str(p) in msg and f"'{key}'" in msg and words in msg
    assert "\n" not in msg


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[robots\ncount=1"))


def test_part_section_reader(tmp_path):
    cfg = load_config(write(tmp_path, "[light_driver]\nbackend = 'dmx'\nrate_hz = 'fast'"))
    sec = cfg.section("light_driver")
    assert sec.choice("backend", ["dmx", "can"]) == "dmx"
    with pytest.raises(ConfigError, match="'light_driver.rate_hz': must be a number"):
        sec.float("rate_hz", 40.0)
