"""The outline fit's compiled steps against their plain numpy forms."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from arena.config import config_from_dict
from arena.shapes import outline_on_table
from vision_testkit import part_scene


def _part(shape):
    return config_from_dict({"parts": [{"id": 0, "shape": shape, "width": 0.14, "height": 0.21, "thickness": 0.05,
                                        "x": 0.0, "y": 0.0}]}, "a.toml").parts[0]


def _numpy_fit(part, pose, pts, iters=10, trim=0.003):
    """Point-to-line ICP with trimming, in numpy (the fit's reference form)."""
    pose = np.asarray(pose, float).copy()
    inl = np.ones(len(pts), bool)
    rms = math.inf
    for it in range(iters):
        a = outline_on_table(part, pose)
        ab = np.roll(a, -1, axis=0) - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-12)
        t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(2) / L2[None], 0.0, 1.0)
        q = a[None] + t[..., None] * ab[None]
        j = ((pts[:, None, :] - q) ** 2).sum(2).argmin(1)
        qj = q[np.arange(len(pts)), j]
        nrm = np.stack([ab[j, 1], -ab[j, 0]], axis=1) / np.sqrt(L2[j])[:, None]
        r = ((pts - qj) * nrm).sum(1)
        if it >= 1:
            inl = np.abs(r) < max(trim, 2.5 * np.median(np.abs(r)))
        if inl.sum() < 8:
            return pose, 0.0, math.inf
        c = pose[:2]
        J = np.stack([nrm[:, 0], nrm[:, 1], -nrm[:, 0] * (qj[:, 1] - c[1]) + nrm[:, 1] * (qj[:, 0] - c[0])], axis=1)
        step, *_ = np.linalg.lstsq(J[inl], r[inl], rcond=None)
        pose += step
        rms = float(np.sqrt(np.mean(r[inl] ** 2)))
        if abs(step[0]) + abs(step[1]) < 1e-5 and abs(step[2]) < 1e-4:
            break
    return pose, float(inl.mean()), rms


@pytest.mark.parametrize("shape", ["C", "T", "L", "rect"])
def test_the_compiled_outline_fit_gives_the_numpy_fits_pose(shape):
    from vision.outline import fit_outline
    part = _part(shape)
    rng = np.random.default_rng(3)
    for trial in range(12):
        true = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)])
        o = outline_on_table(part, true)
        t = np.linspace(0, 1, 50, endpoint=False)[:, None]
        pts = np.concatenate([a + (b - a) * t for a, b in zip(o, np.roll(o, -1, axis=0))])
        pts += rng.normal(0, 0.0005, pts.shape)
        k = rng.choice(len(pts), len(pts) // 8, replace=False)
        pts[k] += rng.normal(0, 0.01, (len(k), 2))   # robots against the edges
        if trial % 4 == 0:
            pts = pts[: len(pts) // 5]                # most of the outline hidden
        start = true + rng.normal(0, [0.005, 0.005, 0.05])
        want = _numpy_fit(part, start, pts)
        got = fit_outline(part, start, pts)
        assert np.allclose(got[0], want[0], rtol=0, atol=1e-9)
        assert got[1] == pytest.approx(want[1], abs=1e-12)
        assert got[2] == want[2] or got[2] == pytest.approx(want[2], rel=1e-9)


def test_the_colour_and_brightness_tests_are_the_float32_ones():
    from vision.outline import _bright, _colour_test
    rng = np.random.default_rng(0)
    roi = rng.integers(0, 256, (90, 70, 3), dtype=np.uint8)
    roi[20:60, 10:50] = np.clip(np.array([60, 120, 200]) * rng.uniform(0.4, 1.2, (40, 40, 1)), 0, 255).astype(np.uint8)
    roi[:4, :4] = 0
    c0 = np.array([60, 120, 200], np.float32) / 380
    tol = np.float32(0.35 * np.linalg.norm(c0 - 1 / 3))
    f = roi.astype(np.float32)
    ch = cv2.split(f)
    s = ch[0] + ch[1] + ch[2] + np.float32(1e-3)
    d2 = (ch[0] - c0[0] * s) ** 2
    d2 += (ch[1] - c0[1] * s) ** 2
    d2 += (ch[2] - c0[2] * s) ** 2
    hue_want = d2 < (tol * s) ** 2
    v = np.where(hue_want, s / 3.0, 0.0).astype(np.float32)
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (13, 13))
    bright_want = hue_want & (v > 0.75 * cv2.dilate(v, se))
    hue, code = _colour_test(roi, c0, tol)
    assert hue_want.any() and (~hue_want).any()
    assert np.array_equal(hue.astype(bool), hue_want)
    assert np.array_equal(code, np.where(hue_want, roi.astype(np.uint16).sum(2), 0))
    bright = _bright(hue, code, cv2.dilate(code, se))
    assert np.array_equal(bright.astype(bool), bright_want)


@pytest.mark.parametrize("shape", ["C", "T"])
def test_the_fit_in_the_window_cut_to_the_outline_is_the_fit_in_the_whole_window(shape):
    from deploy.vision_scenarios import TwinFeed
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    d = part_scene({"id": 0, "shape": shape, "width": 0.08, "height": 0.18, "thickness": 0.035, "x": 0.1,
                    "y": 0.04, "theta_deg": 5, "marked": False})
    cfg = config_from_dict(d, "t.toml")
    feed = TwinFeed(cfg, {}, fps=15.0, seed=2, frames=4)
    # Narrow and upright: the cut window is about half the square one.
    feed.twin.place_part(0, 0.105, 0.036, math.radians(7))
    cut, whole = Pipeline(cfg, camera=feed.camera.model), Pipeline(cfg, camera=feed.camera.model)
    whole.outlines._crop = lambda win, px, pad: win
    ref = feed.reference(1)
    cut.learn_background(ref)
    whole.learn_background(ref)
    for f in CallableSource(feed, fps=15.0):
        a, b = cut.process(f).part(0), whole.process(f).part(0)
        assert (a.x, a.y, a.theta) == (b.x, b.y, b.theta)
    assert cut.stats.errors == 0 and not cut.outlines.hidden


def test_a_still_marked_part_is_fitted_every_other_frame_and_a_moved_one_at_once():
    from deploy.vision_scenarios import TwinFeed
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource
    # A T whose marker (on its bar, 2.8 cm) is too small for the angle: refined by its outline.
    d = {"table": {"width": 0.5, "height": 0.4},
         "robots": {"count": 4, "spawn_x": -0.15, "spawn_y": -0.1, "spawn_spread": 0.05},
         "light": {"radius": 0.08, "x": -0.15, "y": -0.1},
         "parts": [{"id": 0, "shape": "T", "width": 0.15, "height": 0.12, "thickness": 0.04, "x": 0.1,
                    "y": 0.05, "theta_deg": 20, "marker": 0}],
         "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
    cfg = config_from_dict(d, "t.toml")
    moves = {5: (0.006, 0.0), 9: (0.0, -0.004)}

    def script(twin, k):
        if k in moves:
            p = twin.truth().part(0)
            twin.place_part(0, p.x + moves[k][0], p.y + moves[k][1], p.theta)

    feed = TwinFeed(cfg, {}, fps=15.0, seed=1, script=script, frames=14)
    lazy, every = Pipeline(cfg, camera=feed.camera.model), Pipeline(cfg, camera=feed.camera.model)
    every.outlines.still_move = 0.0
    ref = feed.reference(1)
    lazy.learn_background(ref)
    every.learn_background(ref)
    skipped = []
    for k, f in enumerate(CallableSource(feed, fps=15.0)):
        a, b = lazy.process(f).part(0), every.process(f).part(0)
        skipped.append(0 in lazy.outlines.skipped)
        assert math.hypot(a.x - b.x, a.y - b.y) < 0.0005 and abs(math.degrees(a.theta - b.theta)) < 0.3
        t = feed.truths[-1].part(0)
        assert math.hypot(a.x - t.x, a.y - t.y) < 0.002 and a.seen
    assert lazy.stats.errors == 0 and every.stats.errors == 0
    # Never two frames running; never the frame a part moved in.
    assert sum(skipped) >= 4
    assert not any(x and y for x, y in zip(skipped, skipped[1:]))
    assert not skipped[5] and not skipped[9]
