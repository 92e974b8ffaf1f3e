"""A dead camera darkens the light: frame health on every source, stale states
from unhealthy frames, parts not seen reported as not seen with their age, and
the baseline never sending a lit command on a stale state."""
import cv2
import numpy as np
import pytest

from vision.sources import CallableSource, VideoFileSource, frame_health


def _twin_case(count=4, parts=True):
    from arena.config import config_from_dict
    from deploy.vision_scenarios import TwinFeed
    d = {"table": {"width": 0.5, "height": 0.4},
         "robots": {"count": count, "spawn_x": -0.05, "spawn_y": 0.0, "spawn_spread": 0.2},
         "light": {"radius": 0.08, "x": 0.15, "y": -0.12},
         "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
    if parts:
        d["parts"] = [{"id": 0, "shape": "square", "size": 0.12, "x": 0.15, "y": 0.08, "theta_deg": 25, "marker": 4}]
    cfg = config_from_dict(d, "test.toml")
    return cfg, TwinFeed(cfg, {}, fps=15.0, seed=2, frames=6)


def _dead(kind, shape, rng):
    if kind == "black":
        return np.zeros(shape, np.uint8)
    if kind == "saturated":
        return np.full(shape, 255, np.uint8)
    return np.clip(rng.normal(12, 8, shape), 0, 255).astype(np.uint8)  # black with sensor noise


def test_every_source_judges_its_frames(tmp_path):
    rng = np.random.default_rng(0)
    cfg, feed = _twin_case(parts=False)
    good = feed()[0]
    frames = [good, _dead("black", good.shape, rng), _dead("saturated", good.shape, rng),
              _dead("noise", good.shape, rng), good, good]
    # a real video file through OpenCV, and a callable source
    path = tmp_path / "dead.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (good.shape[1], good.shape[0]))
    for f in frames:
        w.write(f)
    w.release()
    it = iter(frames)
    for src in (VideoFileSource(path), CallableSource(lambda: next(it, None), fps=15.0)):
        got = [f.health for f in src]
        assert got == ["ok", "black", "saturated", "noise", "ok", "frozen"], (src.kind, got)
        assert src.stats.unhealthy == 4 and src.ended


@pytest.mark.parametrize("kind", ["black", "saturated", "noise"])
def test_unhealthy_frames_give_stale_states_with_parts_not_seen(kind):
    from vision.pipeline import Pipeline
    from vision.sources import Frame
    cfg, feed = _twin_case()
    pipe = Pipeline(cfg, camera=feed.camera.model)
    img, t, _ = feed()
    st = pipe.process(Frame(img, t, 0))
    assert not st.stale and st.part(0).seen and st.part(0).age == 0.0
    dead = _dead(kind, img.shape, np.random.default_rng(1))
    for k in range(1, 4):  # frames built by hand are judged too
        st = pipe.process(Frame(dead, t + 0.5 * k, k))
        assert st.stale
    assert not st.part(0).seen and st.part(0).age == pytest.approx(1.5)


def test_baseline_sends_no_lit_command_on_a_stale_state_and_the_light_stays_dark():
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from deploy.demo import baseline_for
    from light_driver import open_light
    from sim.world import Twin

    cfg = load_config("deploy/configs/demo.toml")
    ctrl = baseline_for(cfg)
    twin = Twin(cfg, seed=0)
    t = [100.0]
    light = open_light(light_driver_config(cfg), "twin", sink=twin, clock=lambda: t[0], stamp_clock=lambda: t[0])
    shown = []
    for k in range(6):
        st = twin.truth(seq=k)
        st = type(st)(t[0], k, st.robot_ids, st.robot_xy, st.robot_heading, st.parts, st.light, stale=k >= 3)
        cmd = ctrl.decide(st)
        if st.stale:
            assert cmd.stale and cmd.intensity == 0.0
        else:
            assert not cmd.stale and cmd.intensity > 0.0
        light.command(cmd)
        t[0] += 0.1
        light.tick()
        shown.append(light.output.intensity)
    assert shown[2] > 0 and shown[3:] == [0.0, 0.0, 0.0]
