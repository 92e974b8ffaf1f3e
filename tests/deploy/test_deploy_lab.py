"""``kbarena check`` and ``kbarena run`` on a recorded video in place of the
camera, with the projector backend rendering headless."""
import json

import numpy as np
import pytest
from mcap_check import validate_mcap

from arena import calibfile
from arena.models import ProjectorMap
from deploy.cli import main
from deploy.replay import replay
from deploy.runfile import RunFile


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    from deploy.vision_scenarios import Scenario, write_clip

    scen = {"name": "lab", "table": {"width": 0.5, "height": 0.4},
            "robots": {"count": 8, "spawn_x": -0.1, "spawn_y": 0.0, "spawn_spread": 0.05},
            "light": {"radius": 0.08, "x": -0.1, "y": 0.0, "profile": "gaussian"},
            "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": 0.05, "y": 0.0, "marker": 2}],
            "goal": {"part": 0, "x": 0.15, "y": 0.0},
            "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2, "fps": 10}}
    video, ref, conf, truths = write_clip(Scenario("lab", scen, frames=10), tmp_path_factory.mktemp("lab"), seed=5)
    calibfile.save(conf.parent / "projector.json",
                   ProjectorMap(np.array([[800.0, 0, 400], [0, -800.0, 300], [0, 0, 1]]), 800, 600))
    base = conf.read_text()
    conf.write_text(base + """
[light_driver]
backend = "projector"
[light_driver.projector]
map = "projector.json"
headless = true
""")
    return conf, video, ref, truths, base


def _lines(capsys):
    return capsys.readouterr().out.strip().splitlines()


def test_check_passes_on_a_good_config(lab, capsys):
    conf, video, *_ = lab
    assert main(["check", "--config", str(conf), "--camera", str(video)]) == 0
    lines = _lines(capsys)
    assert all(line.startswith("ok") for line in lines), lines
    names = {line.split(":")[0][5:] for line in lines}
    assert {"calibration projector", "camera", "light bound", "watchdog", "light", "dead-man", "e-stop"} <= names


def test_check_fails_on_a_missing_calibration(lab, capsys, tmp_path):
    conf, video, _, _, base = lab
    bad = conf.parent / "bad.toml"
    bad.write_text(base.replace("[camera]", '[camera]\ncalibration = "missing_camera.json"') + """
[light_driver]
backend = "projector"
[light_driver.projector]
map = "projector.json"
headless = true
""")
    assert main(["check", "--config", str(bad), "--camera", str(video)]) == 1
    fails = [line for line in _lines(capsys) if line.startswith("FAIL")]
    assert len(fails) == 1 and "calibration camera" in fails[0] and "missing_camera.json" in fails[0], fails


def test_check_fails_on_an_old_calibration_and_a_bound_off_the_table(lab, capsys):
    conf, video, _, _, base = lab
    import json as _json

    doc = _json.loads((conf.parent / "projector.json").read_text())
    doc["created"] = "2020-01-01T00:00:00+00:00"
    (conf.parent / "old_projector.json").write_text(_json.dumps(doc))
    bad = conf.parent / "old.toml"
    bad.write_text(base.replace("[table]", "[table]\nbound = [[-0.3, -0.2], [0.3, -0.2], [0.25, 0.2], [-0.25, 0.2]]")
                   + '\n[lab]\nmax_calibration_age_days = 30\n[light_driver]\nbackend = "projector"\n'
                     '[light_driver.projector]\nmap = "old_projector.json"\nheadless = true\n')
    assert main(["check", "--config", str(bad), "--camera", str(video)]) == 1
    fails = [line for line in _lines(capsys) if line.startswith("FAIL")]
    assert any("calibration projector" in f and "days old" in f for f in fails), fails
    assert any("light bound" in f for f in fails), fails


def test_run_in_one_process_on_a_video_records_a_run_that_replays_identically(lab, capsys, tmp_path):
    conf, video, ref, truths, _ = lab
    out = tmp_path / "run"
    assert main(["run", "--config", str(conf), "--camera", str(video), "--background", str(ref),
                 "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["reason"] == "end_of_stream" and summary["steps"] == len(truths) and summary["errors"] == 0
    assert summary["light"] == "safe" and summary["recording_dropped_frames"] == 0
    counts = validate_mcap(out / "run.mcap")
    assert counts["/camera/image"] == counts["/arena/state"] == counts["/light/command"] == len(truths)
    result = replay(out / "run.mcap")
    s = result.summary()
    assert s["identical"] and s["states"] == len(truths), s
    # The table's default recording encodes nothing: the MJPEG file's own
    # JPEGs are what the run holds, so the replay is exact.
    run = RunFile(out / "run.mcap")
    assert run.metadata["run"]["frames"] == "jpeg_async" and s["exact_frames"] is True
    assert run.metadata["frame_record"] == {"as_seen": str(len(truths) + 1), "encoded_after": "0"}
    import cv2

    cap = cv2.VideoCapture(str(video))
    cap.set(cv2.CAP_PROP_FORMAT, -1)
    packets = [cap.read()[1].tobytes() for _ in truths]
    assert [m.data for _, _, m in run.messages(["/camera/image"])] == packets
    # The light node's part was the projector: every command went through SafeLight to it.
    statuses = [m for _, _, m in RunFile(out / "run.mcap").messages(["/light/status"])]
    assert all(st.backend == "projector" for st in statuses) and any(st.state == "armed" for st in statuses)
