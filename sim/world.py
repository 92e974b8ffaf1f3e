"""The physics twin: Kilobots, parts, walls and the light in one pymunk space.

Inside pymunk lengths are millimetres (``SCALE`` units per metre) so that the
default collision slop of 0.1 unit is 0.1 mm; masses are kg and time is s.
Everything that leaves this module is SI and in the table frame.

Robots follow ARGoS: each robot body (a disc that cannot spin: its heading is
the locomotion model's business) hangs on a kinematic control body by a pivot
joint with no position correction and a force cap of ``robots.push_force``. The
model's velocities are written to all control bodies in one ``pymunk.batch``
call per step, and the joint hands them to the robot unless something pushes
back harder than the robot's legs can. Robot bodies and control bodies each
fill one contiguous block of batch rows, so a step moves data by slices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pb

from arena.config import ArenaConfig, PartConfig
from arena.geometry import nearest_on_edges, points_in_polygon, se2_apply, wrap_angle
from arena.messages import ArenaState, LightObs, PartState

from .bodyio import BodyIO
from .direct_steps import BODY_LAYOUT, DirectSteps
from .kilobots import DirectModel, make_model
from .light import LightState, TwinLight
from .parts import build_part, part_geometry
from .scene import Scene

SCALE = 1000.0
WALL_RADIUS = 5.0           # pymunk units; walls sit just outside the table edge
_F = pb.BodyFields
_READ = _F.ANGLE | _F.POSITION | _F.VELOCITY | _F.ANGULAR_VELOCITY
_LAYOUT = pb.get_body_layout(_READ)
_STRIDE = _LAYOUT.float_stride
_ANG = _LAYOUT[_F.ANGLE][0]
_POS = _LAYOUT[_F.POSITION][0]
_VEL = _LAYOUT[_F.VELOCITY][0]
_AVEL = _LAYOUT[_F.ANGULAR_VELOCITY][0]
# What a step reads back: positions for the model, velocities to write back
# (angles too, for a batch of arenas to read parts' poses with the same call).
_STEP_READ = _F.ANGLE | _F.POSITION | _F.VELOCITY
_STEP_LAYOUT = pb.get_body_layout(_STEP_READ)
_STEP_STRIDE = _STEP_LAYOUT.float_stride
_SANG = _STEP_LAYOUT[_F.ANGLE][0]
_SPOS = _STEP_LAYOUT[_F.POSITION][0]
_SVEL = _STEP_LAYOUT[_F.VELOCITY][0]


@dataclass(frozen=True)
class TwinSnapshot:
    """Everything needed to continue exactly from one instant. Bodies are
    rows [angle, x, y, vx, vy, w] in pymunk units."""
    robots: np.ndarray
    ctrls: np.ndarray
    parts: np.ndarray
    steps: int
    light: LightState
    model: dict
    rng: dict


class Twin:
    #: the direct model's steps as one compiled call (False: the numpy loop,
    #: the same numbers; kept to check them against each other)
    compiled = True

    def __init__(self, cfg: ArenaConfig, seed: int | None = None):
        self.cfg = cfg
        self.seed = cfg.sim.seed if seed is None else int(seed)
        self.dt = cfg.sim.dt
        self.parts: tuple[PartConfig, ...] = tuple(cfg.parts)
        self._part_index = {p.id: j for j, p in enumerate(self.parts)}
        self._geoms = [part_geometry(p) for p in self.parts]
        self.n_robots = cfg.robots.count
        self.robot_ids = np.arange(self.n_robots, dtype=np.int64)
        self.reset(self.seed)

    # ------------------------------------------------------------ building
    def reset(self, seed: int | None = None) -> None:
        """Rebuild the world from the config: robots spawned in a disc around
        (robots.spawn_x, spawn_y), parts at their configured poses, the light
        at (light.x, light.y). ``seed=None`` reuses the construction seed."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._steps = 0
        self.light = TwinLight(self.cfg.light, self.cfg.table.polygon)
        rc = self.cfg.robots
        self.model = make_model(rc, self.n_robots, self.rng)
        poses = np.array([(p.x, p.y, p.theta) for p in self.parts]).reshape(-1, 3)
        xy = self.free_spots(self.n_robots, (rc.spawn_x, rc.spawn_y), rc.spawn_spread, part_poses=poses)
        self._build_space(xy)

    def _build_space(self, robot_xy: np.ndarray) -> None:
        space = new_space(self.cfg)
        add_walls(space, self.cfg)
        for j, p in enumerate(self.parts):
            build_part(space, p, SCALE, j)
        add_robots(space, self.cfg.robots, robot_xy)
        self._adopt(space)

    def _adopt(self, space: pymunk.Space) -> None:
        """Make ``space`` the live one and map its batch rows to robots/parts."""
        self._space = space
        m = body_rows(space, self.n_robots, len(self.parts))
        robots, ctrls, parts = m["rows"]["robot"], m["rows"]["ctrl"], m["rows"]["part"]
        self._robot_bodies, self._ctrl_bodies, self._part_bodies = (
            m["bodies"]["robot"], m["bodies"]["ctrl"], m["bodies"]["part"])
        self._rows_robot, self._rows_ctrl, self._rows_part = robots, ctrls, parts
        self._sel_robot, self._sel_ctrl = _as_slice(robots), _as_slice(ctrls)
        self._n_rows = m["n_rows"]
        self._rbuf = pb.Buffer()
        # reads land in an array of the twin's own (one spare row: see
        # BodyIO), so the views a step takes on it stay valid for good
        reads = np.zeros((self._n_rows + 1, _STEP_STRIDE))
        self._io = BodyIO(space, _STEP_READ, _F.VELOCITY, read_into=reads)
        a = reads[:self._n_rows]
        out = self._io.out
        ctrl = out[self._sel_ctrl] if isinstance(self._sel_ctrl, slice) else None
        self._views = (a[self._sel_robot, _SPOS:_SPOS + 2], a[:, _SVEL:_SVEL + 2], out, ctrl)
        self._xy = np.zeros((self.n_robots, 2))
        # the direct model's steps in one compiled call (sim/direct_steps.py)
        self._direct = None
        if BODY_LAYOUT is not None:
            self._direct = DirectSteps(1, self.n_robots, self.cfg.robots, self.cfg.light, self.dt, SCALE)
            self._direct.bind(0, self._io, self._robot_bodies, self._ctrl_bodies)

    # ------------------------------------------------------------ placement
    def free_spots(self, n: int, center, spread: float, ring: float | None = None,
                   noise: float = 0.0, part_poses=None) -> np.ndarray:
        """``n`` non-overlapping robot positions on the table, clear of parts:
        a random pick within ``spread`` of ``center`` (or within ``spread`` of
        a circle of radius ``ring`` around it), filled outwards if too few fit.
        ``noise`` (m) blurs the ordering so the cluster edge is ragged. Parts
        are taken where they are now unless ``part_poses`` (P, 3) is given."""
        if n and self.parts and part_poses is None:
            part_poses = self.part_poses()
        return free_spots(self.cfg, self._geoms, self.rng, n, center, spread, ring, noise, part_poses)

    def place_robots(self, xy, heading=None) -> None:
        """Put every robot at ``xy`` (N, 2) at rest; heading (N,) or random."""
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (self.n_robots, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(f"robot positions must be a finite ({self.n_robots}, 2) array, got shape {xy.shape}")
        if heading is None:
            heading = self.rng.uniform(-math.pi, math.pi, self.n_robots)
        heading = np.broadcast_to(np.asarray(heading, dtype=float), (self.n_robots,))
        for i in range(self.n_robots):
            p = (xy[i, 0] * SCALE, xy[i, 1] * SCALE)
            for b in (self._robot_bodies[i], self._ctrl_bodies[i]):
                b.position = p
                b.velocity = (0.0, 0.0)
        self.model.set_heading(heading)

    def place_part(self, part_id: int, x: float, y: float, theta: float) -> None:
        if part_id not in self._part_index:
            raise KeyError(f"no part with id {part_id} (have {sorted(self._part_index)})")
        b = self._part_bodies[self._part_index[part_id]]
        b.angle = float(theta)          # before the position: pymunk turns about the centre of mass
        b.position = (x * SCALE, y * SCALE)
        b.velocity = (0.0, 0.0)
        b.angular_velocity = 0.0
        self._space.reindex_shapes_for_body(b)

    def place_light(self, x: float, y: float) -> None:
        """Put the light (and its target) at (x, y) at once."""
        self.light.place(x, y)

    # ------------------------------------------------------------ the light
    def set_light_target(self, x: float, y: float, intensity=None, radius=None) -> None:
        self.light.set_target(x, y, intensity=intensity, radius=radius)

    def move_light(self, dx: float, dy: float) -> np.ndarray:
        """Displace the light (target) by at most ``light.max_step``; returns
        the displacement actually commanded."""
        return self.light.move(dx, dy)

    # ------------------------------------------------------------ stepping
    @property
    def time(self) -> float:
        return self._steps * self.dt

    def step(self, n: int = 1) -> None:
        """``n`` physics steps. Each reads every body in one batch call, asks
        the locomotion model for the robots' velocities and writes every
        body's velocity back in one call: the robots' and parts' as the solver
        left them, the control bodies' as commanded. The direct model's
        steps run as one compiled call (sim/direct_steps.py), the same
        operations in the same order."""
        n = int(n)
        if self.compiled and type(self.model) is DirectModel and self._direct is not None:
            if self._direct.ready():
                self._direct_steps(n)
                return
        self._python_steps(n)

    def _python_steps(self, n: int) -> None:
        dt = self.dt
        model, light, xy = self.model, self.light, self._xy
        command, update = model.command, light.update
        (rfa, each, space, get, rdata), (wfa, _, _, put, wdata, wnum) = self._io.calls()
        solve = self._io.stepper()
        pos, vel, out, ctrl_v = self._views
        multiply, copyto = np.multiply, np.copyto
        inv = 1.0 / SCALE
        steps = self._steps
        for _ in range(n):
            update(dt)
            rfa.num = 0
            each(space, get, rdata)
            multiply(pos, inv, out=xy)
            v = command(steps * dt, xy, light, dt)
            copyto(out, vel)
            if ctrl_v is None:
                out[self._sel_ctrl] = v * SCALE
            else:
                multiply(v, SCALE, out=ctrl_v)
            wfa.num = 0
            each(space, put, wdata)
            wfa.num = wnum
            solve(dt)
            steps += 1
            self._steps = steps

    def _direct_steps(self, n: int) -> None:
        if n <= 0:
            return
        s = self.light.state
        light = np.array([[s.x, s.y]])
        target = np.array([[s.target_x, s.target_y]])
        self._direct.run(n, light, target, np.array([s.radius]), self.model.dir)
        s.x, s.y = float(light[0, 0]), float(light[0, 1])
        self._steps += n

    def advance(self, seconds: float) -> None:
        if not seconds >= 0.0:
            raise ValueError(f"cannot advance by {seconds} s")
        self.step(int(round(seconds / self.dt)))

    def _read(self) -> np.ndarray:
        """All bodies as rows [angle, x, y, vx, vy, w] (pymunk units); a view
        valid until the next read."""
        self._rbuf.clear()
        pb.get_space_bodies(self._space, _READ, self._rbuf)
        return np.frombuffer(self._rbuf.float_buf(), dtype=float).reshape(-1, _STRIDE)

    # ------------------------------------------------------------ reading
    def robot_xy(self) -> np.ndarray:
        return self._read()[self._rows_robot, _POS:_POS + 2] / SCALE

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Robot positions (N, 2) and part poses (P, 3) from one batch read:
        what robot_xy() and part_poses() give, for the price of one."""
        a = self._io.read()
        pr = a[self._rows_part]
        parts = np.column_stack([pr[:, _SPOS:_SPOS + 2] / SCALE, np.asarray(wrap_angle(pr[:, _SANG])).reshape(-1)]) \
            if self.parts else np.zeros((0, 3))
        return a[self._rows_robot, _SPOS:_SPOS + 2] / SCALE, parts

    def robot_heading(self) -> np.ndarray:
        return np.asarray(wrap_angle(self.model.heading), dtype=float).reshape(-1)

    def part_poses(self) -> np.ndarray:
        """(P, 3) x, y, theta of every part, in config order."""
        if not self.parts:
            return np.zeros((0, 3))
        a = self._read()[self._rows_part]
        return np.column_stack([a[:, _POS:_POS + 2] / SCALE, np.asarray(wrap_angle(a[:, _ANG])).reshape(-1)])

    def part_pose(self, part_id: int) -> np.ndarray:
        return self.part_poses()[self._part_index[part_id]]

    def scene(self) -> Scene:
        a = self._read().copy()
        rr, pr = a[self._rows_robot], a[self._rows_part]
        n = self.n_robots
        return Scene(
            time=self.time,
            robot_ids=self.robot_ids.copy(),
            robot_xy=rr[:, _POS:_POS + 2] / SCALE,
            robot_heading=self.robot_heading(),
            robot_led=np.tile(np.asarray(self.cfg.robots.led_rgb, dtype=float), (n, 1)),
            robot_velocity=rr[:, _VEL:_VEL + 2] / SCALE,
            parts=self.parts,
            part_poses=np.column_stack([pr[:, _POS:_POS + 2] / SCALE,
                                        np.asarray(wrap_angle(pr[:, _ANG])).reshape(-1)]) if self.parts else np.zeros((0, 3)),
            part_velocity=np.column_stack([pr[:, _VEL:_VEL + 2] / SCALE, pr[:, _AVEL]]) if self.parts else np.zeros((0, 3)),
            light_xy=self.light.xy,
            light_radius=self.light.state.radius,
            light_intensity=self.light.state.intensity,
            light_profile=self.cfg.light.profile,
            robot_radius=self.cfg.robots.radius,
        )

    def truth(self, seq: int = 0) -> ArenaState:
        poses = self.part_poses()
        s = self.light.state
        return ArenaState(
            stamp=self.time,
            seq=seq,
            robot_ids=self.robot_ids.copy(),
            robot_xy=self.robot_xy(),
            robot_heading=self.robot_heading(),
            parts=tuple(PartState(p.id, p.shape, float(q[0]), float(q[1]), float(q[2]))
                        for p, q in zip(self.parts, poses)),
            light=LightObs(s.x, s.y, s.radius, s.intensity),
        )

    # ------------------------------------------------------------ snapshots
    def snapshot(self) -> TwinSnapshot:
        """A copy of the whole state: every body's pose and velocity, the
        light, the locomotion model and the random generator. A world rebuilt
        from it has no cached contacts or warm-start impulses, so the live
        world continues from a rebuilt one too: running on after
        ``snapshot()`` and after ``restore()`` gives the same trajectory bit
        for bit. Rebuilding costs about what ``reset()`` does, far less than
        copying the pymunk space."""
        a = self._read()
        snap = TwinSnapshot(
            robots=a[self._rows_robot].copy(),
            ctrls=a[self._rows_ctrl].copy(),
            parts=a[self._rows_part].copy(),
            steps=self._steps,
            light=self.light.get_state(),
            model=self.model.get_state(),
            rng=self.rng.bit_generator.state,
        )
        self._rebuild(snap)
        return snap

    def restore(self, snap: TwinSnapshot) -> None:
        if snap.robots.shape != (self.n_robots, _STRIDE) or snap.parts.shape != (len(self.parts), _STRIDE):
            raise ValueError(f"snapshot of {len(snap.robots)} robots and {len(snap.parts)} parts does not fit "
                             f"a twin of {self.n_robots} robots and {len(self.parts)} parts")
        self._rebuild(snap)
        self._steps = snap.steps
        self.light.set_state(snap.light)
        self.model.set_state(snap.model)
        self.rng.bit_generator.state = snap.rng

    def _rebuild(self, snap: TwinSnapshot) -> None:
        """A fresh space with every body as in ``snap``."""
        self._build_space(snap.robots[:, _POS:_POS + 2] / SCALE)
        rows = self._read().copy()          # the static body keeps its own row
        rows[self._rows_robot] = snap.robots
        rows[self._rows_ctrl] = snap.ctrls
        rows[self._rows_part] = snap.parts
        buf = pb.Buffer()
        buf.set_float_buf(rows.reshape(-1))
        # the batch writes each body's angle before its position, so parts
        # keep their frame origin (pymunk turns a body about its centre of mass)
        pb.set_space_bodies(self._space, _READ, buf)
        for b in self._part_bodies:
            self._space.reindex_shapes_for_body(b)


def new_space(cfg: ArenaConfig) -> pymunk.Space:
    """An empty space with the solver settings of ``cfg.sim``."""
    space = pymunk.Space()
    space.iterations = cfg.sim.iterations
    space.collision_slop = 0.1
    return space


def add_walls(space: pymunk.Space, cfg: ArenaConfig, offset=(0.0, 0.0)) -> list:
    """The table's four walls, just outside its edge; the table centred at
    ``offset`` (m). Returns the wall shapes."""
    w, h = cfg.table.width * SCALE / 2, cfg.table.height * SCALE / 2
    ox, oy = offset[0] * SCALE, offset[1] * SCALE
    r = WALL_RADIUS
    corners = [(-w - r + ox, -h - r + oy), (w + r + ox, -h - r + oy), (w + r + ox, h + r + oy),
               (-w - r + ox, h + r + oy)]
    segs = []
    for a, b in zip(corners, corners[1:] + corners[:1]):
        seg = pymunk.Segment(space.static_body, a, b, r)
        seg.friction = cfg.robots.contact_friction
        space.add(seg)
        segs.append(seg)
    return segs


def add_robots(space: pymunk.Space, rc, robot_xy: np.ndarray) -> tuple[list, list]:
    """One disc body per row of ``robot_xy`` (M, 2) (m, space frame), each on
    its own kinematic control body by a force-capped pivot joint. All robot
    bodies first, then all control bodies: each kind fills one contiguous
    block of batch rows, so a step reads and writes them through slices
    rather than gathers. Returns (robot bodies, control bodies)."""
    robots, ctrls = [], []
    for i in range(len(robot_xy)):
        body = pymunk.Body(rc.mass, math.inf)
        body.position = (robot_xy[i, 0] * SCALE, robot_xy[i, 1] * SCALE)
        body.kb_role = ("robot", i)
        disc = pymunk.Circle(body, rc.radius * SCALE)
        disc.friction = rc.contact_friction
        space.add(body, disc)
        robots.append(body)
    for i, body in enumerate(robots):
        ctrl = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        ctrl.position = body.position
        ctrl.kb_role = ("ctrl", i)
        space.add(ctrl)
        ctrls.append(ctrl)
    for body, ctrl in zip(robots, ctrls):
        drive = pymunk.PivotJoint(ctrl, body, (0, 0), (0, 0))
        drive.max_bias = 0.0
        drive.max_force = rc.push_force * SCALE
        space.add(drive)
    return robots, ctrls


def body_rows(space: pymunk.Space, n_robots: int, n_parts: int) -> dict:
    """Batch rows of the space's robots, control bodies and parts (tagged
    ``kb_role``), and the bodies themselves, each in index order."""
    ids = pb.Buffer()
    pb.get_space_bodies(space, _F.BODY_ID, ids)
    row_of = {int(v): k for k, v in enumerate(np.frombuffer(ids.int_buf(), dtype=np.uintp))}
    sizes = {"robot": n_robots, "ctrl": n_robots, "part": n_parts}
    rows = {k: np.zeros(m, dtype=np.intp) for k, m in sizes.items()}
    bodies = {k: [None] * m for k, m in sizes.items()}
    for b in space.bodies:
        role = getattr(b, "kb_role", None)
        if role is None:
            continue
        kind, i = role
        rows[kind][i] = row_of[b.id]
        bodies[kind][i] = b
    return {"rows": rows, "bodies": bodies, "n_rows": len(row_of)}


def free_spots(cfg: ArenaConfig, geoms, rng: np.random.Generator, n: int, center, spread: float,
               ring: float | None = None, noise: float = 0.0, part_poses=None) -> np.ndarray:
    """``n`` non-overlapping robot positions (m) on the table of ``cfg``, clear
    of the parts (``geoms`` from :func:`sim.parts.part_geometry`, at
    ``part_poses`` (P, 3)); see :meth:`Twin.free_spots`. Draws from ``rng``
    in a fixed order, so a seed gives the same spots in any world."""
    if n == 0:
        return np.zeros((0, 2))
    rr = cfg.robots.radius
    pitch = 2.0 * rr * 1.12
    hw = cfg.table.width / 2 - rr * 1.05
    hh = cfg.table.height / 2 - rr * 1.05
    rows = np.arange(-hh, hh + 1e-12, pitch * math.sqrt(3) / 2)
    cols = np.arange(-hw, hw + 1e-12, pitch)
    gx, gy = np.meshgrid(cols, rows)
    gx = gx + (np.arange(len(rows)) % 2)[:, None] * pitch / 2
    pts = np.stack([gx.ravel(), gy.ravel()], -1)
    pts = pts[(np.abs(pts[:, 0]) <= hw) & (np.abs(pts[:, 1]) <= hh)]
    jitter = (pitch - 2.0 * rr) * 0.45
    pts = pts + rng.uniform(-jitter, jitter, pts.shape)
    if len(geoms):
        pts = pts[_clear_of_parts(geoms, pts, rr * 1.1, np.asarray(part_poses, dtype=float))]
    if len(pts) < n:
        raise ValueError(f"{n} robots of radius {rr} m do not fit on a "
                         f"{cfg.table.width} x {cfg.table.height} m table (room for {len(pts)})")
    c = np.asarray(center, dtype=float)
    d = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])
    if ring is not None:
        d = np.abs(d - ring)
    score = np.where(d <= spread, rng.random(len(pts)) * spread, d)
    if noise > 0:
        score = score + rng.normal(0.0, noise, len(pts))
    return pts[np.argsort(score, kind="stable")[:n]]


def _clear_of_parts(geoms, pts: np.ndarray, margin: float, poses: np.ndarray) -> np.ndarray:
    ok = np.ones(len(pts), dtype=bool)
    for geo, pose in zip(geoms, poses):
        for piece in geo.pieces:
            poly = se2_apply(pose, piece)
            inside = points_in_polygon(pts, poly)
            ok &= ~inside & (nearest_on_edges(pts, poly)[1] > margin)
    return ok


def _as_slice(rows: np.ndarray):
    """``rows`` as a slice when they are evenly spaced (a view, no gather),
    else the index array itself."""
    if len(rows) == 0:
        return slice(0, 0)
    if len(rows) == 1:
        return slice(int(rows[0]), int(rows[0]) + 1)
    step = int(rows[1] - rows[0])
    if step > 0 and np.array_equal(np.diff(rows), np.full(len(rows) - 1, step)):
        return slice(int(rows[0]), int(rows[-1]) + 1, step)
    return rows
