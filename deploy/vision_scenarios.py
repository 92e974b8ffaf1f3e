"""Scripted twin scenarios for the tracker: the twin moves, the synthetic
camera renders, the pipeline tracks, and every frame is scored against the
twin's ground truth. Used by ``kbarena bench tracker`` and the vision tests.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from arena.config import ArenaConfig, config_from_dict
from arena.geometry import wrap_angle


@dataclass
class Scenario:
    name: str
    config: dict                      # arena config as TOML would give it
    frames: int = 60
    fps: float = 15.0
    render: dict = field(default_factory=dict)   # RenderOptions overrides
    # Called before each frame with (twin, frame index): scripts the motion.
    script: Callable | None = None
    warmup: float = 0.0               # seconds of twin time before the first frame
    learn: bool = True                # learn the board from lamp-off reference frames first


def _base(width=1280, height=960, px_per_mm=1.0, table=(1.2, 0.9), robots=None, light=None, parts=None,
          camera=None, seed=1):
    cam = {"width": width, "height": height, "px_per_mm": px_per_mm, "height_m": 1.5}
    cam.update(camera or {})
    r = {"count": 15, "model": "direct", "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.3}
    r.update(robots or {})
    li = {"radius": 0.15, "profile": "gaussian", "motion": "target", "max_speed": 0.05, "x": 0.0, "y": 0.0}
    li.update(light or {})
    d = {"name": "bench", "table": {"width": table[0], "height": table[1]}, "robots": r, "light": li,
         "camera": cam, "sim": {"seed": seed}}
    if parts is not None:
        d["parts"] = parts
        d["goal"] = {"part": parts[0]["id"] if parts else 0}
    return d


_SQUARE = [{"id": 0, "shape": "square", "size": 0.15, "x": 0.32, "y": 0.2, "theta_deg": 20, "marker": 3}]


def _sweep(twin, k, fps=15.0, amp=0.35, period=20.0):
    t = k / fps
    twin.set_light_target(amp * math.sin(2 * math.pi * t / period), 0.05 * math.cos(2 * math.pi * t / period))


def scenarios(quick: bool = False) -> list[Scenario]:
    """The bench scenarios; ``quick`` shrinks them for tests."""
    n = 20 if quick else 90
    big = {} if not quick else {}
    out = [
        Scenario("sparse", _base(robots={"count": 20, "spawn_spread": 0.35}, parts=_SQUARE), frames=n),
        Scenario("dense", _base(robots={"count": 60, "spawn_x": -0.1, "spawn_spread": 0.06},
                                light={"x": -0.1, "y": 0.0, "radius": 0.12}, parts=_SQUARE),
                 frames=n, warmup=20.0),
        Scenario("light_sweep", _base(robots={"count": 30, "spawn_spread": 0.25, "light_radius_only": True},
                                      light={"radius": 0.12, "max_speed": 0.12}, parts=_SQUARE),
                 frames=n, script=_sweep),
        Scenario("vignetting", _base(robots={"count": 25, "spawn_spread": 0.4}, parts=_SQUARE), frames=n,
                 render={"vignetting": 0.75, "illumination_gradient": 0.35, "glare": 0.45}),
        Scenario("blur_noise_jpeg", _base(robots={"count": 25, "spawn_spread": 0.3}, parts=_SQUARE), frames=n,
                 render={"blur": 1.6, "noise_sigma": 6.0, "jpeg_quality": 55, "exposure": 0.05}),
        Scenario("lens_distortion", _base(robots={"count": 25, "spawn_spread": 0.4}, parts=_SQUARE,
                                          camera={"distortion": [-0.28, 0.09, 0.0, 0.0, 0.0]}), frames=n),
        # The honest look at the ends of real footage: robots of 8 px in a compressed low-resolution
        # frame, of 40 px through a soft webcam lens, and over a projected pattern.
        Scenario("small_jpeg", _base(640, 480, 0.5, robots={"count": 40, "spawn_spread": 0.4}, parts=_SQUARE),
                 frames=n, render={"blur": 1.0, "noise_sigma": 3.0, "jpeg_quality": 45}),
        Scenario("large", _base(1280, 960, 2.35, table=(0.5, 0.38), robots={"count": 12, "spawn_spread": 0.15}),
                 frames=n, render={"blur": 1.5, "jpeg_quality": 80}),
        Scenario("pattern", _base(robots={"count": 25, "spawn_spread": 0.35}, parts=_SQUARE), frames=n,
                 render={"pattern": "specks", "pattern_contrast": 0.3}),
    ]
    del big
    return out


def make_config(sc: Scenario, file: str = "bench.toml") -> ArenaConfig:
    return config_from_dict(sc.config, file)


class TwinFeed:
    """Twin + synthetic camera as a frame callable for vision.CallableSource."""

    def __init__(self, cfg: ArenaConfig, render: dict | None = None, fps: float = 15.0, seed: int = 0,
                 script: Callable | None = None, frames: int | None = None):
        from sim.camera import SyntheticCamera
        from sim.render_options import RenderOptions
        from sim.world import Twin
        self.twin = Twin(cfg, seed=seed)
        opts = RenderOptions.from_config(cfg).replace(**(render or {}))
        cam = SyntheticCamera.from_config(cfg, seed=seed)
        self.camera = SyntheticCamera(cam.model, opts, seed)
        self.fps = fps
        self.script = script
        self.frames = frames
        self.k = 0
        self.truths = []

    def reference(self, n: int = 3) -> list:
        """Frames of the table as it stands with the lamp off (robots and
        parts in place): what a lab takes at start-up to learn the board."""
        from dataclasses import replace
        scene = replace(self.twin.scene(), light_intensity=0.0)
        return [self.camera.render(scene)[0] for _ in range(n)]

    def __call__(self):
        if self.frames is not None and self.k >= self.frames:
            return None
        if self.k > 0:
            if self.script is not None:
                self.script(self.twin, self.k)
            self.twin.advance(1.0 / self.fps)
        self.k += 1
        img, truth = self.camera.render(self.twin.scene())
        self.truths.append(self.twin.truth(seq=self.k - 1))
        return img, self.twin.time, truth


@dataclass
class Score:
    robot_frames: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    sq_err: float = 0.0
    id_switches: int = 0
    part_err_mm: list = field(default_factory=list)
    part_err_deg: list = field(default_factory=list)
    light_err_mm: list = field(default_factory=list)
    heading_err_deg: list = field(default_factory=list)
    _last_id: dict = field(default_factory=dict)

    def add(self, state, truth, gate: float = 0.0165):
        n = truth.n_robots
        self.robot_frames += n
        if state.n_robots and n:
            d = np.linalg.norm(truth.robot_xy[:, None] - state.robot_xy[None], axis=2)
            r, c = linear_sum_assignment(np.where(d < gate, d, 1e3))
            ok = d[r, c] < gate
            r, c = r[ok], c[ok]
        else:
            r = c = np.zeros(0, int)
        self.tp += len(r)
        self.fp += state.n_robots - len(r)
        self.fn += n - len(r)
        self.sq_err += float(np.sum(np.linalg.norm(truth.robot_xy[r] - state.robot_xy[c], axis=1) ** 2))
        for tid, sid in zip(truth.robot_ids[r], state.robot_ids[c]):
            prev = self._last_id.get(int(tid))
            if prev is not None and prev != int(sid):
                self.id_switches += 1
            self._last_id[int(tid)] = int(sid)
        hd = state.robot_heading[c]
        known = np.isfinite(hd)
        if known.any():
            e = np.abs(wrap_angle(hd[known] - truth.robot_heading[r][known]))
            self.heading_err_deg += np.degrees(np.atleast_1d(e)).tolist()
        for tp in truth.parts:
            try:
                sp = state.part(tp.id)
            except KeyError:
                continue
            self.part_err_mm.append(1000 * math.hypot(sp.x - tp.x, sp.y - tp.y))
            self.part_err_deg.append(abs(math.degrees(float(wrap_angle(sp.theta - tp.theta)))))
        if truth.light is not None and state.light is not None:
            self.light_err_mm.append(1000 * math.hypot(state.light.x - truth.light.x, state.light.y - truth.light.y))

    def summary(self) -> dict:
        def rnd(v, k=3):
            return None if v is None or not np.isfinite(v) else round(float(v), k)
        tp = max(self.tp, 1)
        return {
            "rms_mm": rnd(1000 * math.sqrt(self.sq_err / tp)) if self.tp else None,
            "recall": rnd(self.tp / max(self.tp + self.fn, 1), 4),
            "precision": rnd(self.tp / max(self.tp + self.fp, 1), 4),
            "id_switches_per_10k": rnd(1e4 * self.id_switches / max(self.robot_frames, 1), 2),
            "part_mm": rnd(np.mean(self.part_err_mm)) if self.part_err_mm else None,
            "part_deg": rnd(np.mean(self.part_err_deg)) if self.part_err_deg else None,
            "light_mm": rnd(np.mean(self.light_err_mm)) if self.light_err_mm else None,
            "heading_deg_median": rnd(np.median(self.heading_err_deg), 2) if self.heading_err_deg else None,
            "robot_frames": self.robot_frames,
        }


class _TimedTracker:
    """The tracker, with the time spent in it (the renderer's is not counted)."""

    def __init__(self, pipe):
        self.pipe = pipe
        self.seconds = 0.0

    def process(self, frame):
        t0 = time.perf_counter()
        try:
            return self.pipe.process(frame)
        finally:
            self.seconds += time.perf_counter() - t0


def run_scenario(sc: Scenario, seed: int = 0, progress: bool = False, keep=None) -> dict:
    """Track one scenario through the real pipeline, on the one loop (tracking
    only: no controller, no light), and score it against the twin's truth."""
    from vision.pipeline import Pipeline
    from vision.sources import CallableSource

    from .loop import Loop, Observer, TrackerPerception
    cfg = make_config(sc)
    feed = TwinFeed(cfg, sc.render, sc.fps, seed, sc.script, sc.frames)
    if sc.warmup:
        feed.twin.advance(sc.warmup)
    pipe = Pipeline(cfg, camera=feed.camera.model)
    if sc.learn:
        pipe.learn_background(feed.reference(3))
    src = CallableSource(feed, fps=sc.fps, name=f"twin:{sc.name}")
    score = Score()
    tty = sys.stderr.isatty()
    tracker = _TimedTracker(pipe)

    class _Score(Observer):
        def on_tick(self, tick):
            k = tick.index
            score.add(tick.state, feed.truths[k])
            if keep is not None:
                keep.append((tick.frame, tick.state, feed.truths[k]))
            if progress and (tty or (k + 1) % 100 == 0):
                line = f"bench tracker: {sc.name} frame {k + 1}/{sc.frames}"
                sys.stderr.write("\r" + line + "   " if tty else line + "\n")
                sys.stderr.flush()

    Loop(TrackerPerception(src, tracker), None, None, clock=lambda: feed.twin.time, observers=[_Score()],
         strict=True).run()
    out = score.summary()
    out["frames"] = feed.k
    out["ms_per_frame"] = round(1000 * tracker.seconds / max(feed.k, 1), 2)
    if pipe.stats.errors:
        out["errors"] = pipe.stats.errors
        out["last_error"] = pipe.stats.last_error
    return out


def toml_text(d: dict) -> str:
    """A config dict as TOML (tables, arrays of tables, scalars, flat lists)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {val(v)}")
    for k, v in tables:
        if isinstance(v, dict):
            sub = toml_text({kk: vv for kk, vv in v.items() if not isinstance(vv, dict)})
            lines += ["", f"[{k}]"] + ([sub] if sub else [])
            for kk, vv in v.items():
                if isinstance(vv, dict):
                    lines += ["", toml_text({f"{k}.{kk}": vv}).lstrip()]
        else:
            for item in v:
                lines += ["", f"[[{k}]]", toml_text(item)]
    return "\n".join(lines).strip("\n")


def write_clip(sc: Scenario, out_dir, frames: int | None = None, seed: int = 0, fourcc: str = "MJPG"):
    """Render a scenario to a clean video file (no overlays), a lamp-off
    reference image and the arena config as TOML, for ``kbarena track``.

    Returns (video path, reference path, config path, truths: list of ArenaState)."""
    import cv2
    from pathlib import Path
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = make_config(sc, str(out / "arena.toml"))
    n = frames or sc.frames
    feed = TwinFeed(cfg, sc.render, sc.fps, seed, sc.script, n)
    if sc.warmup:
        feed.twin.advance(sc.warmup)
    ref = out / "reference.png"
    cv2.imwrite(str(ref), feed.reference(1)[0])
    video = out / ("clip.avi" if fourcc == "MJPG" else "clip.mp4")
    w, h = feed.camera.width, feed.camera.height
    wr = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*fourcc), sc.fps, (w, h))
    if not wr.isOpened():
        raise RuntimeError(f"cannot open a {fourcc} video writer for {video}")
    while True:
        got = feed()
        if got is None:
            break
        wr.write(got[0])
    wr.release()
    conf = out / "arena.toml"
    conf.write_text(toml_text(sc.config) + "\n")
    return video, ref, conf, feed.truths
