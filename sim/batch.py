"""Many independent arenas of one config stepped as one.

Each arena is a :class:`sim.world.Twin` with its own pymunk space, exactly
as a single twin builds it. What is batched is everything around the
solver: one locomotion model and one :class:`sim.light.BatchLight` work on
every robot of every arena at once, so the numpy calls, the light and the
episode bookkeeping of a step are paid once for all arenas, while each
arena costs only its two batch calls (read, write) and its solver call.
Separate spaces keep the arenas independent bit for bit: an arena's
trajectory is the single twin's for the same start, whatever else is in
the batch (a shared space would let the solver meet one arena's contacts in
an order that depends on the others, and its deeper broad-phase tree made
the solver slower per robot, not faster).

Each arena keeps its own clock and light; while all clocks agree the model
gets one ``t``, else one per robot. :meth:`TwinBatch.swap` exchanges an arena's twin for another (one just
reset by a single env), so a reset costs what a single twin's reset costs.

A locomotion model works here when its class says ``batchable = True``: its
state (``get_state()``) is a dict of arrays with one row per robot, and its
``command`` broadcasts over a light position and a clock given per robot
(see sim/kilobots.py). The direct and phototaxis models are; the firmware
model is not (its programs' state lives in C).
"""
from __future__ import annotations

import numpy as np
import pymunk.batch as pb
from pymunk._chipmunk import lib

from arena.config import ArenaConfig, PartConfig
from arena.geometry import wrap_angle

from .bodyio import BodyIO
from .direct_steps import BODY_LAYOUT, DirectSteps
from .kilobots import DirectModel, make_model
from .light import BatchLight
from .world import _SANG, _SPOS, _STEP_READ, _STEP_STRIDE, _SVEL, SCALE, Twin

_F = pb.BodyFields
_STRIDE = _STEP_STRIDE
# Where the phototaxis sensor noise comes from (``TwinBatch(noise=...)``, the
# vector env's ``noise_streams``).
NOISE_STREAMS = ("batch", "episode")


class TwinBatch:
    """``k`` arenas of ``cfg``, stepped together.

    Parameters
    ----------
    cfg : ArenaConfig
        Every arena's config (table, robots, parts, light, physics).
    k : int
        Number of arenas, >= 1.
    seed : int
        Arena ``j`` starts as ``Twin(cfg, seed=seed + j)``; the batch model's
        own noise (the phototaxis sensor) is seeded from it too.
    noise : {"batch", "episode"}
        Where the phototaxis sensor noise comes from: one generator for the
        whole batch (seeded from ``seed``), or each arena's own twin's, so
        that an arena draws what a single twin of its seed would and goes
        on bit for bit as it.
    """

    #: as Twin.compiled
    compiled = True

    def __init__(self, cfg: ArenaConfig, k: int, seed: int = 0, noise: str = "batch"):
        if k < 1:
            raise ValueError(f"need at least one arena, got {k}")
        if noise not in NOISE_STREAMS:
            raise ValueError(f"noise must be one of {', '.join(NOISE_STREAMS)}; got {noise!r}")
        self.cfg = cfg
        self.k = int(k)
        self.dt = cfg.sim.dt
        self.parts: tuple[PartConfig, ...] = tuple(cfg.parts)
        self.n = cfg.robots.count                      # robots per arena
        self.model = make_model(cfg.robots, self.k * self.n, np.random.default_rng([seed, 1]))
        # declared by the model's own class: a subclass (the firmware model)
        # may keep state that is not one row per robot
        if not vars(type(self.model)).get("batchable", False):
            raise ValueError(f"the {cfg.robots.model!r} robot model cannot be batched "
                             "(it needs per-robot state rows and a per-robot light and clock); "
                             "use the single env")
        if noise == "episode" and hasattr(self.model, "streams"):
            self.model.streams = [None] * self.k          # filled by swap()
        self.light = BatchLight(cfg.light, cfg.table.polygon, self.k, self.n)
        self._xy = np.zeros((self.k * self.n, 2))
        self._clock = np.zeros(self.k * self.n)
        self.twins: list[Twin] = [None] * self.k
        self._calls: list = [None] * self.k
        first = Twin(cfg, seed=seed)
        # Every arena's twin has the same batch rows (one build order), so
        # one (k, rows, ...) array holds all reads and one all writes, and a
        # step converts them with one numpy call each.
        self._layout = (first._n_rows, first._sel_robot, first._sel_ctrl, tuple(first._rows_part))
        if not (isinstance(first._sel_robot, slice) and isinstance(first._sel_ctrl, slice)):
            raise ValueError("robots and control bodies must fill contiguous batch rows")
        rows = first._n_rows
        self._read = np.zeros((self.k, rows + 1, _STRIDE))      # one spare row: see BodyIO
        self._write = np.zeros((self.k, rows, 2))
        # the direct model's steps of all arenas in one compiled call
        self._direct = DirectSteps(self.k, self.n, cfg.robots, cfg.light, self.dt, SCALE) \
            if BODY_LAYOUT is not None else None
        for j in range(self.k):
            self.swap(j, first if j == 0 else Twin(cfg, seed=seed + j))

    def rows(self, j: int) -> slice:
        """Arena ``j``'s rows in per-robot arrays (model state, positions)."""
        return slice(j * self.n, (j + 1) * self.n)

    def swap(self, j: int, twin: Twin) -> Twin:
        """Arena ``j`` becomes ``twin`` (same config), which goes on from its
        own state: bodies, light, locomotion model and clock. Returns the
        arena's previous twin, its model and light brought up to date."""
        if twin.n_robots != self.n or len(twin.parts) != len(self.parts):
            raise ValueError(f"a twin of {twin.n_robots} robots and {len(twin.parts)} parts does not fit "
                             f"an arena of {self.n} robots and {len(self.parts)} parts")
        if (twin._n_rows, twin._sel_robot, twin._sel_ctrl, tuple(twin._rows_part)) != self._layout:
            raise ValueError("a twin whose bodies are laid out unlike the batch's (same config, same build)")
        old = self.twins[j]
        if old is not None:
            self._give_back(j, old)
        rows = self.rows(j)
        state = self.model.get_state()
        for key, v in twin.model.get_state().items():
            state[key][rows] = v
        self.model.set_state(state)
        if getattr(self.model, "streams", None) is not None:
            self.model.streams[j] = twin.model.rng
        self.light.load(j, twin.light.get_state())
        self.twins[j] = twin
        io = BodyIO(twin._space, _STEP_READ, _F.VELOCITY, read_into=self._read[j], write_from=self._write[j])
        self._calls[j] = (io,) + io.calls()
        if self._direct is not None:
            self._direct.bind(j, io, twin._robot_bodies, twin._ctrl_bodies)
        return old

    def _give_back(self, j: int, twin: Twin) -> None:
        """The arena's live model rows and light back into ``twin``."""
        rows = self.rows(j)
        twin.model.set_state({key: v[rows] for key, v in self.model.get_state().items()})
        twin.light.set_state(self.light.state(j))

    def twin(self, j: int) -> Twin:
        """Arena ``j``'s twin with its model and light brought up to date
        (to read it as a single twin; step the batch, not it)."""
        self._give_back(j, self.twins[j])
        return self.twins[j]

    # ------------------------------------------------------------ stepping
    def time(self) -> np.ndarray:
        """(k,) each arena's own clock (s)."""
        return np.array([tw._steps for tw in self.twins]) * self.dt

    def _read_all(self) -> None:
        for _, (fa, each, space, it, data), _w in self._calls:
            fa.num = 0
            each(space, it, data)

    def step(self, n: int = 1) -> None:
        """``n`` physics steps of every arena. The direct model's run as
        one compiled call for all arenas (sim/direct_steps.py), the same
        operations in the same order as the numpy loop."""
        n = int(n)
        if self.compiled and type(self.model) is DirectModel and self._direct is not None and self._direct.ready():
            if n > 0:
                lt = self.light
                self._direct.run(n, lt.xy, lt.target_xy, lt.radius_k, self.model.dir)
                for tw in self.twins:
                    tw._steps += n
            return
        self._python_steps(n)

    def _python_steps(self, n: int) -> None:
        dt = self.dt
        model, light = self.model, self.light
        k, rows = self.k, self._layout[0]
        sel_r, sel_c = self._layout[1], self._layout[2]
        xy, clock = self._xy, self._clock
        pos = self._read[:, sel_r, _SPOS:_SPOS + 2]
        vel = self._read[:, :rows, _SVEL:_SVEL + 2]
        out = self._write
        ctrl = out[:, sel_c]
        xy3 = xy.reshape(k, self.n, 2)
        # one pass over the arenas per step: write, solve, read back. The
        # solver is called straight when nothing is queued for pymunk's
        # wrapper (BodyIO.stepper), and each arena's calls sit in one tuple
        each = lib.cpSpaceEachBody
        arenas = []
        for io, (rfa, _e, space, get, rdata), (wfa, _f, _s, put, wdata, wnum) in self._calls:
            straight = io.plain()
            arenas.append((rfa, get, rdata, wfa, put, wdata, wnum, space,
                           lib.cpSpaceStep if straight else None, None if straight else io.space.step))
        # each robot's clock, as a single twin computes it: steps * dt; one
        # number while every arena's episode started together
        steps = [tw._steps for tw in self.twins]
        same = min(steps) == max(steps)
        steps_r = np.repeat(steps, self.n).astype(float)
        step0 = steps[0]
        inv = 1.0 / SCALE
        multiply, copyto = np.multiply, np.copyto
        command = model.command
        vk = (k, -1, 2)
        self._read_all()
        for _ in range(int(n)):
            light.update(dt)
            multiply(pos, inv, out=xy3)
            if same:
                v = command(step0 * dt, xy, light, dt)
                step0 += 1
            else:
                multiply(steps_r, dt, out=clock)
                v = command(clock, xy, light, dt)
                steps_r += 1.0
            copyto(out, vel)
            multiply(v.reshape(vk), SCALE, out=ctrl)
            for rfa, get, rdata, wfa, put, wdata, wnum, space, c_step, py_step in arenas:
                wfa.num = 0
                each(space, put, wdata)
                wfa.num = wnum
                if c_step is None:
                    py_step(dt)
                else:
                    c_step(space, dt)
                rfa.num = 0
                each(space, get, rdata)
        for tw in self.twins:
            tw._steps += int(n)

    def advance(self, seconds: float) -> None:
        if not seconds >= 0.0:
            raise ValueError(f"cannot advance by {seconds} s")
        self.step(int(round(seconds / self.dt)))

    # ------------------------------------------------------------ reading
    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot positions (k, n, 2) and part poses (k, P, 3) (x, y, theta)
        of every arena from one batch read each, as Twin.robot_xy and
        Twin.part_poses give them."""
        self._read_all()
        a = self._read
        robots = a[:, self._layout[1], _SPOS:_SPOS + 2] / SCALE
        parts = a[:, list(self._layout[3]), _SANG:_SPOS + 2]
        xy = parts[:, :, 1:3] / SCALE
        th = np.asarray(wrap_angle(parts[:, :, 0])).reshape(xy.shape[:2])
        return robots, np.concatenate([xy, th[:, :, None]], axis=2)

    def robot_xy(self) -> np.ndarray:
        """(k, n, 2) robot positions (m)."""
        return self.poses()[0]

    def robot_heading(self) -> np.ndarray:
        """(k, n) headings (rad)."""
        return np.asarray(wrap_angle(self.model.heading), dtype=float).reshape(self.k, self.n)

    def part_poses(self) -> np.ndarray:
        """(k, P, 3) x, y, theta of every arena's parts."""
        return self.poses()[1]
