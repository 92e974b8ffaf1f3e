import pytest

from arena.config import config_from_dict
from arena.errors import ConfigError
from vision.config import vision_config


def _cfg(vision):
    return config_from_dict({"vision": vision}, "arena.toml")


def test_defaults_follow_the_camera_section():
    v = vision_config(config_from_dict({"camera": {"fps": 30, "width": 640, "height": 480}}, "a.toml"))
    assert v.source.kind == "camera" and v.source.fps == 30 and v.source.width == 640
    assert v.robots.z == pytest.approx(0.034)


@pytest.mark.parametrize("vision, key, text", [
    ({"source": {"kind": "webcam"}}, "vision.source.kind", "must be one of camera, video, images, callable"),
    ({"source": {"kind": "video"}}, "vision.source.path", "is required"),
    ({"source": {"device": -1}}, "vision.source.device", "camera index"),
    ({"source": {"fourcc": "MJPEG"}}, "vision.source.fourcc", "4-character"),
    ({"track": {"gate": 0}}, "vision.track.gate", "must be >"),
    ({"track": {"confirm_hits": "two"}}, "vision.track.confirm_hits", "whole number"),
    ({"robots": {"min_support": 2}}, "vision.robots.min_support", "<= 1.0"),
    ({"robots": {"radius": 0.02}}, "vision.robots.radius", "unknown key"),
    ({"tracking": {}}, "vision.tracking", "unknown key"),
])
def test_bad_values_name_file_and_key(vision, key, text):
    with pytest.raises(ConfigError) as e:
        vision_config(_cfg(vision))
    msg = str(e.value)
    assert "arena.toml" in msg and f"'{key}'" in msg and text in msg


def test_relative_paths_are_taken_from_the_config_folder(tmp_path):
    cfg = config_from_dict({"vision": {"source": {"kind": "video", "path": "runs/a.mp4"}}},
                           str(tmp_path / "arena.toml"))
    assert vision_config(cfg).source.path == str(tmp_path / "runs" / "a.mp4")
