"""Physics steps of the direct model as one compiled call per ``advance``.

A 15-robot step spent a quarter of its time in the pymunk solver; the rest
went to the Python around it: a dozen numpy calls of 1 to 6 us each on
arrays of 15 rows (the light's motion, the model's velocity towards the
light, the copies into the write buffer), and the interpreter between them.
Here the whole loop of ``n`` steps runs in one numba function, arena after
arena: the light's target motion, each robot's position read from its
body, the direct model, each control body's velocity written, and the C
solver called through its address. It does what the numpy loop does, in
the same order, with the same floating-point operations one by one (IEEE
products, quotients and square roots, libm's ``hypot``, no fused
multiply-adds), so trajectories are the same to the bit
(tests/sim/test_sim_reference.py pins them, tests/sim/test_sim_direct_steps.py
checks the two loops against each other).

Bodies are read and written in place: a robot's position and a control
body's velocity are two doubles each in chipmunk's ``cpBody``, at offsets
found at import by probing a body (:func:`body_layout`; no layout, no
compiled loop). The numpy loop writes every body's velocity back, the
robots' and parts' unchanged: ``cpBodySetVelocity`` would only also wake
the body, which matters to sleeping, and the twin's spaces never sleep.

Only plain spaces go this way: nothing queued for pymunk's wrapper and no
Python callbacks (see :meth:`sim.bodyio.BodyIO.plain`).
"""
from __future__ import annotations

import ctypes
import math
import time

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
import pymunk
from pymunk._chipmunk import ffi, lib

from .bodyio import BodyIO


def address(cdata) -> int:
    """The address of a cffi pointer or function, as an int."""
    return int(ffi.cast("uintptr_t", cdata))


_STEP = address(ffi.addressof(lib, "cpSpaceStep"))
# libc's clock_gettime, for timing the solver inside the loop (DirectSteps.solver_clock)
_CLOCK_GETTIME = ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value


# C calls, loads and stores through addresses held as 64-bit integers (pointers
# on the platforms pymunk ships for): the compiled function keeps no
# process-specific pointer, so numba can cache it on disk.
@intrinsic
def _call_pd(typingctx, fn, a, x):
    """``void fn(void *a, double x)``."""
    sig = types.void(fn, a, x)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.DoubleType()])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), list(args[1:]))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_ip(typingctx, fn, a, b):
    """``fn(int a, void *b)``, its int result dropped."""
    sig = types.void(fn, a, b)

    def codegen(context, builder, signature, args):
        i32, i64 = ir.IntType(32), ir.IntType(64)
        fnty = ir.FunctionType(i32, [i32, i64])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [builder.trunc(args[1], i32), args[2]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _load_f64(typingctx, addr):
    """``*(double *)addr``."""
    sig = types.float64(addr)

    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))

    return sig, codegen


@intrinsic
def _store_f64(typingctx, addr, value):
    """``*(double *)addr = value``."""
    sig = types.void(addr, value)

    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
        return context.get_dummy_value()

    return sig, codegen


# ip: integer parameters, fp: float parameters (see DirectSteps.__init__)
_K, _N, _P_OFF, _V_OFF, _TARGET, _RADIUS_ONLY, _TIMED = range(7)
# handles: the solver, the clock and its buffer, then one space per arena
_STEP_AT, _CLOCK_AT, _TIMESPEC_AT, _ARENA0 = range(4)
_DT, _INV, _SCALE, _MS, _REACH = range(5)
_THREAD_CPUTIME = time.CLOCK_THREAD_CPUTIME_ID


@njit(cache=True)
def _run(steps, ip, fp, handles, robots, ctrls, light, target, radius, heading, timer):
    """``steps`` physics steps of ``k`` arenas (see DirectSteps.run)."""
    k, n, p_off, v_off = ip[_K], ip[_N], ip[_P_OFF], ip[_V_OFF]
    target_motion, radius_only = ip[_TARGET] != 0, ip[_RADIUS_ONLY] != 0
    timed, solve, clock, ts = ip[_TIMED] != 0, handles[_STEP_AT], handles[_CLOCK_AT], handles[_TIMESPEC_AT]
    dt, inv, scale_up, ms, reach = fp[_DT], fp[_INV], fp[_SCALE], fp[_MS], fp[_REACH]
    # arena by arena, each through all its steps: the arenas are independent,
    # and one space's bodies, arbiters and tree stay in cache for its steps
    for j in range(k):
        for _ in range(steps):
            # the light (sim.light.TwinLight.update / BatchLight.update)
            if target_motion:
                dx = target[j, 0] - light[j, 0]
                dy = target[j, 1] - light[j, 1]
                d = math.hypot(dx, dy)
                if d <= reach:
                    light[j, 0] = target[j, 0]
                    light[j, 1] = target[j, 1]
                else:
                    light[j, 0] += dx * reach / d
                    light[j, 1] += dy * reach / d
            lx, ly, rad = light[j, 0], light[j, 1], radius[j]
            for i in range(n):
                # sim.kilobots.DirectModel.command, robot by robot
                h = j * n + i
                px = _load_f64(robots[h] + p_off) * inv
                py = _load_f64(robots[h] + p_off + 8) * inv
                ddx = lx - px
                ddy = ly - py
                sx = ddx * ddx
                sy = ddy * ddy
                dist = math.sqrt(sx + sy)
                if ms >= 1e-12:
                    s = ms / (dist if dist > ms else ms)
                else:
                    s = ms / (dist if dist > 1e-12 else 1e-12)
                    s = s if s < 1.0 else 1.0
                if radius_only and dist > rad:
                    s = 0.0
                vx = ddx * s
                vy = ddy * s
                if dist * s > 1e-6:
                    heading[h, 0] = vx
                    heading[h, 1] = vy
                _store_f64(ctrls[h] + v_off, vx * scale_up)
                _store_f64(ctrls[h] + v_off + 8, vy * scale_up)
            space = handles[_ARENA0 + j]
            if timed:
                # timer[0:2]: a timespec; timer[2]: ns spent in the solver
                _call_ip(clock, _THREAD_CPUTIME, ts)
                t0 = timer[0] * 1_000_000_000 + timer[1]
                _call_pd(solve, space, dt)
                _call_ip(clock, _THREAD_CPUTIME, ts)
                timer[2] += timer[0] * 1_000_000_000 + timer[1] - t0
            else:
                _call_pd(solve, space, dt)


def body_layout() -> tuple[int, int] | None:
    """Byte offsets of a body's position and velocity (two doubles each) in
    chipmunk's ``cpBody``, found by setting a probe body's and reading its
    memory back; None when no single place holds them."""
    found = []
    for body_type in (pymunk.Body.DYNAMIC, pymunk.Body.KINEMATIC):
        offsets = None
        for p, v in (((1.25, -2.75), (3.125, -4.625)), ((-7.5, 9.0625), (11.25, -0.375))):
            b = pymunk.Body(1.0, 2.0, body_type=body_type)
            b.position, b.velocity = p, v
            raw = np.frombuffer(ffi.buffer(ffi.cast("char *", b._body), 8 * _PROBE), dtype=np.float64)
            where = tuple(tuple(8 * i for i in range(_PROBE - 1) if raw[i] == x[0] and raw[i + 1] == x[1])
                          for x in (p, v))
            if any(len(w) != 1 for w in where):
                return None
            pair = (where[0][0], where[1][0])
            if offsets not in (None, pair):
                return None
            offsets = pair
        found.append(offsets)
    return found[0] if found[0] == found[1] else None


_PROBE = 16                 # doubles of a cpBody searched (its pointers, mass, moment, cog, p, v, ...)
BODY_LAYOUT = body_layout()


class DirectSteps:
    """The compiled step loop over ``k`` arenas of ``n`` robots each.

    Parameters
    ----------
    k, n : int
        Arenas, and robots in each.
    robots_cfg, light_cfg
        The arenas' ``robots`` and ``light`` config sections.
    dt : float
        Physics step (s).
    scale : float
        pymunk units per metre.
    """

    def __init__(self, k: int, n: int, robots_cfg, light_cfg, dt: float, scale: float):
        if BODY_LAYOUT is None:
            raise RuntimeError("this pymunk's cpBody layout is not known: use the numpy step loop")
        self.k, self.n = int(k), int(n)
        self.ios: list = [None] * self.k          # kept alive: the addresses point into them
        self.handles = np.zeros(_ARENA0 + self.k, dtype=np.int64)
        #: [timespec seconds, nanoseconds, solver CPU ns] while solver_clock
        self.timer = np.zeros(3, dtype=np.int64)
        self.handles[:_ARENA0] = _STEP, _CLOCK_GETTIME, self.timer.ctypes.data
        self.robots = np.zeros(self.k * self.n, dtype=np.int64)
        self.ctrls = np.zeros(self.k * self.n, dtype=np.int64)
        ip = np.zeros(7, dtype=np.int64)
        ip[[_K, _N, _P_OFF, _V_OFF]] = self.k, self.n, BODY_LAYOUT[0], BODY_LAYOUT[1]
        ip[_TARGET] = light_cfg.motion == "target"
        ip[_RADIUS_ONLY] = bool(robots_cfg.light_radius_only)
        self.ip = ip
        self.fp = np.array([dt, 1.0 / scale, scale, float(robots_cfg.max_speed), light_cfg.max_speed * dt])

    def bind(self, j: int, io: BodyIO, robots: list, ctrls: list) -> None:
        """Arena ``j`` is the space of ``io``, with these robot and control
        bodies (``n`` each, in robot order)."""
        if len(robots) != self.n or len(ctrls) != self.n:
            raise ValueError(f"arena {j} needs {self.n} robots and control bodies, got {len(robots)}, {len(ctrls)}")
        rows = slice(j * self.n, (j + 1) * self.n)
        self.robots[rows] = [address(b._body) for b in robots]
        self.ctrls[rows] = [address(b._body) for b in ctrls]
        self.handles[_ARENA0 + j] = address(io.space._space)
        self.ios[j] = (io, robots, ctrls)

    def ready(self) -> bool:
        """True when every arena may go straight to the solver (see
        :meth:`sim.bodyio.BodyIO.plain`)."""
        for io, _, _ in self.ios:
            io.settle()
            if not io.plain():
                return False
        return True

    @property
    def solver_clock(self) -> bool:
        """Whether :attr:`solver_ns` counts the thread CPU time spent inside
        the pymunk solver calls (two clock reads around each); turning it on
        starts the count from zero."""
        return bool(self.ip[_TIMED])

    @solver_clock.setter
    def solver_clock(self, on: bool) -> None:
        if on and not self.ip[_TIMED]:
            self.timer[2] = 0
        self.ip[_TIMED] = bool(on)

    @property
    def solver_ns(self) -> int:
        """Thread CPU nanoseconds inside the solver since the clock was set on."""
        return int(self.timer[2])

    def run(self, steps: int, light: np.ndarray, target: np.ndarray, radius: np.ndarray,
            heading: np.ndarray) -> None:
        """``steps`` physics steps of every arena.

        Parameters
        ----------
        steps : int
            Physics steps.
        light, target : numpy.ndarray
            (k, 2) each arena's light position and target (m); the position
            moves on in place.
        radius : numpy.ndarray
            (k,) each arena's light radius (m).
        heading : numpy.ndarray
            (k * n, 2) the direct model's heading directions, updated in place.
        """
        _run(int(steps), self.ip, self.fp, self.handles, self.robots, self.ctrls, light, target, radius, heading,
             self.timer)
