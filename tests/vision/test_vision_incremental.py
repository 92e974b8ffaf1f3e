"""The incremental robot search: tracked robots are refitted in place, the
full search runs on a band that sweeps the image and around robots not
confirmed in place."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from arena.config import config_from_dict


def _case(sweep_frames=4, incremental=True, count=10, seed=3):
    from sim.camera import SyntheticCamera
    from sim.world import Twin
    d = {"table": {"width": 0.5, "height": 0.4},
         "robots": {"count": count, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.16},
         "light": {"radius": 0.08, "x": 0.1, "y": -0.05},
         "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2},
         "vision": {"robots": {"incremental": incremental, "sweep_frames": sweep_frames}}}
    cfg = config_from_dict(d, "incremental.toml")
    return cfg, Twin(cfg, seed=seed), SyntheticCamera.from_config(cfg, seed=seed)


def _without(scene, hide):
    keep = ~np.isin(scene.robot_ids, hide)
    return replace(scene, robot_ids=scene.robot_ids[keep], robot_xy=scene.robot_xy[keep],
                   robot_heading=scene.robot_heading[keep], robot_led=scene.robot_led[keep],
                   robot_velocity=scene.robot_velocity[keep])


def _run(cfg, twin, cam, frames, hide_at=lambda k: ()):
    """Track ``frames`` frames; robots ``hide_at(k)`` are left out of frame k.
    Yields (k, state, truth xy by robot id, pipeline)."""
    from vision.pipeline import Pipeline
    from vision.sources import Frame
    pipe = Pipeline(cfg, camera=cam.model)
    pipe.learn_background([cam.render(_without(twin.scene(), twin.robot_ids))[0]])
    for k in range(frames):
        if k:
            twin.advance(1.0 / 15.0)
        scene = _without(twin.scene(), list(hide_at(k)))
        img, truth = cam.render(scene)
        st = pipe.process(Frame(img, twin.time, k))
        assert pipe.stats.errors == 0, pipe.stats.last_error
        yield k, st, dict(zip(truth.robot_ids.tolist(), truth.robot_xy)), pipe


def _nearest(st, xy):
    if st.n_robots == 0:
        return None, np.inf
    d = np.hypot(*(st.robot_xy - xy).T)
    i = int(np.argmin(d))
    return int(st.robot_ids[i]), float(d[i])


def test_tracked_robots_are_refitted_in_place_and_stay_exact():
    cfg, twin, cam = _case(sweep_frames=30)
    refined, errs = [], []
    for k, st, truth, pipe in _run(cfg, twin, cam, 8):
        for xy in truth.values():
            errs.append(_nearest(st, xy)[1])
        assert st.n_robots == len(truth)
        if k:
            refined.append(pipe.incremental.last_refined)
    # Every robot confirmed where the tracker expected it, none searched for.
    assert refined == [len(truth)] * 7
    assert max(errs) < 0.001, max(errs)


@pytest.mark.parametrize("sweep", [3, 6])
def test_a_robot_put_down_is_found_within_one_sweep(sweep):
    cfg, twin, cam = _case(sweep_frames=sweep)
    new = int(twin.robot_ids[0])
    appear = 3
    seen_at = None
    for k, st, truth, pipe in _run(cfg, twin, cam, appear + sweep + 3,
                                   hide_at=lambda k: [new] if k < appear else []):
        if k == appear - 1:
            assert _nearest(st, twin.scene().robot_xy[0])[1] > 0.02
            # The frames before ran incrementally: no whole-image search.
            assert pipe.incremental.last_refined == len(truth)
        if k >= appear and seen_at is None and _nearest(st, truth[new])[1] < 0.002:
            seen_at = k
    # Found by the band within one sweep, reported once confirmed (2 hits).
    assert seen_at is not None and seen_at - appear <= sweep + 1, seen_at


def test_a_robot_lost_for_a_while_is_searched_for_where_it_was():
    # A sweep too slow to find it in time: the window around the lost track does.
    cfg, twin, cam = _case(sweep_frames=200)
    gone = int(twin.robot_ids[1])
    back = 14          # after max_coast (8 frames): the track is lost by then
    ids = {}
    for k, st, truth, pipe in _run(cfg, twin, cam, back + 3,
                                   hide_at=lambda k: [gone] if 3 <= k < back else []):
        if gone in truth:
            i, d = _nearest(st, truth[gone])
            ids[k] = i if d < 0.002 else None
    assert ids[2] is not None
    # Back where it was: the same track, at once.
    assert ids[back] == ids[2] and ids[back + 1] == ids[2], ids


def test_robots_are_watched_for_at_the_image_border_only_where_the_table_runs_out_of_view():
    from sim.camera import SyntheticCamera
    from vision.pipeline import Pipeline

    def entry(table_w):
        d = {"table": {"width": table_w, "height": 0.4},
             "robots": {"count": 4, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.1},
             "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2},
             "vision": {"robots": {"incremental": True}}}
        cfg = config_from_dict(d, "entry.toml")
        return Pipeline(cfg, camera=SyntheticCamera.from_config(cfg, seed=0).model).incremental.plan.entry

    # The whole table in view (its walls 30 px inside the frame): nothing enters.
    assert entry(0.5) is None
    # A table wider than the view: robots drive in at the left and right edges only.
    m = entry(0.8)
    assert m is not None
    cols = np.flatnonzero(m.any(axis=0))
    w = m.shape[1]
    assert cols.min() == 0 and cols.max() == w - 1
    assert not m[:, w // 4: 3 * w // 4].any()


def test_two_fits_closer_than_rigid_discs_allow_are_one_robot():
    from vision.incremental import IncrementalDetector
    r = np.full(3, 10.0)
    ok = np.ones(3, bool)
    # 1.3 radii apart: one robot (the weaker fit goes); 2 radii: two touching robots.
    uv = np.array([[50.0, 50.0], [63.0, 50.0], [50.0, 70.0]])
    keep = IncrementalDetector._distinct(uv, np.array([0.9, 0.5, 0.8]), ok, r)
    assert keep.tolist() == [True, False, True]


def test_the_soft_shadow_beside_a_followed_robot_is_no_new_robot():
    import cv2

    from vision.pipeline import Pipeline
    from vision.sources import Frame
    h, w = 240, 320
    yy, xx = np.mgrid[0:h, 0:w]

    def disc(cx, cy, r):
        return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r

    def frame(shadow):
        img = np.full((h, w, 3), 200, np.uint8)
        if shadow:
            # A quarter darker than the board, soft-edged, half under the robot.
            sh = cv2.GaussianBlur(disc(123, 132, 17.0).astype(np.float32), (0, 0), 1.5)
            img = (img * (1 - 0.28 * sh[..., None])).astype(np.uint8)
        img[disc(100, 120, 16.5)] = 25      # the PCB
        img[disc(100, 120, 10)] = 110       # the coin cell
        return img

    cfg = config_from_dict({"table": {"width": 0.32, "height": 0.24}, "robots": {"count": 1},
                            "camera": {"width": w, "height": h, "px_per_mm": 1.0, "height_m": 1.0},
                            "vision": {"robots": {"sweep_frames": 1, "z": 0.0}, "light": {"enabled": False}}},
                           "shadow.toml")
    pipe = Pipeline(cfg)
    pipe.learn_background([np.full((h, w, 3), 200, np.uint8)])
    counts = [pipe.process(Frame(frame(k > 0), k / 15.0, k)).n_robots for k in range(4)]
    assert counts == [1, 1, 1, 1]
