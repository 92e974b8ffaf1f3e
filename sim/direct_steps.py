"""Physics steps of the direct model as one compiled call per ``advance``.

A 15-robot step spends a quarter of its time in the pymunk solver; the rest
went to the Python around it: a dozen numpy calls of 1 to 6 us each on
arrays of 15 rows (the light's motion, the model's velocity towards the
light, the copies into the write buffer), and the interpreter between them.
Here the whole loop of ``n`` steps runs in one numba function: the light's
target motion, the batch read of every body (pymunk's own C iterator,
called through its address), the direct model, the batch write and the C
solver, arena after arena. It does exactly what the Python path does, in
the same order, with the same floating-point operations one by one (IEEE
products, quotients and square roots, libm's ``hypot``, no fused
multiply-adds), so trajectories are the same to the bit
(tests/sim/test_sim_reference.py pins them).

Only plain spaces go this way: nothing queued for pymunk's wrapper and no
Python callbacks (see :meth:`sim.bodyio.BodyIO.plain`); the C calls are the
ones :class:`sim.bodyio.BodyIO` makes.
"""
from __future__ import annotations

import ctypes
import math
import time

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from pymunk._chipmunk import ffi, lib

from .bodyio import _GET, _SET, BodyIO


def address(cdata) -> int:
    """The address of a cffi pointer or function, as an int."""
    return int(ffi.cast("uintptr_t", cdata))


_EACH = address(ffi.addressof(lib, "cpSpaceEachBody"))
_STEP = address(ffi.addressof(lib, "cpSpaceStep"))
_GET_FN, _SET_FN = address(_GET), address(_SET)
# libc's clock_gettime, for timing the solver inside the loop (DirectSteps.solver_clock)
_CLOCK_GETTIME = ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value


# C calls and a store through addresses held as 64-bit integers (pointers
# on the platforms pymunk ships for): the compiled function keeps no
# process-specific pointer, so numba can cache it on disk.
@intrinsic
def _call_ppp(typingctx, fn, a, b, c):
    """``void fn(void *a, void *b, void *c)``."""
    sig = types.void(fn, a, b, c)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64, i64])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), list(args[1:]))
        return context.get_dummy_value()

    return sig, codegen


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
def _store_i32(typingctx, addr, value):
    """``*(int *)addr = value``."""
    sig = types.void(addr, value)

    def codegen(context, builder, signature, args):
        i32 = ir.IntType(32)
        ptr = builder.inttoptr(args[0], i32.as_pointer())
        builder.store(builder.trunc(args[1], i32), ptr)
        return context.get_dummy_value()

    return sig, codegen


# ip: integer parameters, fp: float parameters (see DirectSteps.__init__)
_K, _N, _ROWS, _R0, _RSTEP, _C0, _CSTEP, _POS, _VEL, _TARGET, _RADIUS_ONLY, _WSIZE, _TIMED = range(13)
# handles: the C functions, the clock's buffer, then five addresses per arena
_EACH_AT, _STEP_AT, _GET_AT, _SET_AT, _CLOCK_AT, _TIMESPEC_AT, _ARENA0 = range(7)
_DT, _INV, _SCALE, _MS, _REACH = range(5)
_THREAD_CPUTIME = time.CLOCK_THREAD_CPUTIME_ID


@njit(cache=True)
def _run(steps, ip, fp, handles, reads, writes, light, target, radius, heading, timer):
    """``steps`` physics steps of ``k`` arenas (see DirectSteps.run)."""
    k, n, rows = ip[_K], ip[_N], ip[_ROWS]
    r0, rstep, c0, cstep = ip[_R0], ip[_RSTEP], ip[_C0], ip[_CSTEP]
    po, vo = ip[_POS], ip[_VEL]
    target_motion, radius_only, wsize = ip[_TARGET] != 0, ip[_RADIUS_ONLY] != 0, ip[_WSIZE]
    timed, clock, ts = ip[_TIMED] != 0, handles[_CLOCK_AT], handles[_TIMESPEC_AT]
    each, solve, get, put = handles[_EACH_AT], handles[_STEP_AT], handles[_GET_AT], handles[_SET_AT]
    dt, inv, scale_up, ms, reach = fp[_DT], fp[_INV], fp[_SCALE], fp[_MS], fp[_REACH]
    for _ in range(steps):
        for j in range(k):
            a = _ARENA0 + 5 * j
            space, rdata, rnum, wdata, wnum = handles[a], handles[a + 1], handles[a + 2], handles[a + 3], handles[a + 4]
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
            # every body read (BodyIO.read)
            _store_i32(rnum, 0)
            _call_ppp(each, space, get, rdata)
            rd = reads[j]
            wr = writes[j]
            # the bodies' velocities as the solver left them go back as they are
            for r in range(rows):
                wr[r, 0] = rd[r, vo]
                wr[r, 1] = rd[r, vo + 1]
            lx, ly, rad = light[j, 0], light[j, 1], radius[j]
            for i in range(n):
                # sim.kilobots.DirectModel.command, robot by robot
                ri = r0 + i * rstep
                px = rd[ri, po] * inv
                py = rd[ri, po + 1] * inv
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
                    h = j * n + i
                    heading[h, 0] = vx
                    heading[h, 1] = vy
                ci = c0 + i * cstep
                wr[ci, 0] = vx * scale_up
                wr[ci, 1] = vy * scale_up
            # every velocity written (BodyIO.write), then the solver
            _store_i32(wnum, 0)
            _call_ppp(each, space, put, wdata)
            _store_i32(wnum, wsize)
            if timed:
                # timer[0:2]: a timespec; timer[2]: ns spent in the solver
                _call_ip(clock, _THREAD_CPUTIME, ts)
                t0 = timer[0] * 1_000_000_000 + timer[1]
                _call_pd(solve, space, dt)
                _call_ip(clock, _THREAD_CPUTIME, ts)
                timer[2] += timer[0] * 1_000_000_000 + timer[1] - t0
            else:
                _call_pd(solve, space, dt)


class DirectSteps:
    """The compiled step loop over ``k`` arenas of one layout.

    Parameters
    ----------
    reads, writes : numpy.ndarray
        (k, rows + 1, 5) and (k, rows, 2) float64: the arenas' read buffers
        (angle, position, velocity per body, pymunk units) and write buffers
        (velocity per body), which :meth:`bind` ties to their spaces.
    robot_rows, ctrl_rows : slice
        Batch rows of the robots and of their control bodies (the same in
        every arena).
    robots_cfg, light_cfg
        The arenas' ``robots`` and ``light`` config sections.
    dt : float
        Physics step (s).
    scale : float
        pymunk units per metre.
    pos, vel : int
        Columns of the position and velocity in a read row.
    """

    def __init__(self, reads: np.ndarray, writes: np.ndarray, robot_rows: slice, ctrl_rows: slice,
                 robots_cfg, light_cfg, dt: float, scale: float, pos: int, vel: int):
        k, rows = writes.shape[0], writes.shape[1]
        if reads.shape[:2] != (k, rows + 1):
            raise ValueError(f"reads must hold ({k}, {rows + 1}, ...) rows, got {reads.shape}")
        r0, _, rstep = robot_rows.indices(rows)
        c0, _, cstep = ctrl_rows.indices(rows)
        self.k, self.n = k, len(range(*robot_rows.indices(rows)))
        self.ios: list = [None] * k        # kept alive: the handles point into them
        self.handles = np.zeros(_ARENA0 + 5 * k, dtype=np.int64)
        #: [timespec seconds, nanoseconds, solver CPU ns] while solver_clock
        self.timer = np.zeros(3, dtype=np.int64)
        self.handles[:_ARENA0] = _EACH, _STEP, _GET_FN, _SET_FN, _CLOCK_GETTIME, self.timer.ctypes.data
        ip = np.zeros(13, dtype=np.int64)
        ip[[_K, _N, _ROWS, _R0, _RSTEP, _C0, _CSTEP, _POS, _VEL]] = k, self.n, rows, r0, rstep, c0, cstep, pos, vel
        ip[_TARGET] = light_cfg.motion == "target"
        ip[_RADIUS_ONLY] = bool(robots_cfg.light_radius_only)
        self.ip = ip
        self.fp = np.array([dt, 1.0 / scale, scale, float(robots_cfg.max_speed), light_cfg.max_speed * dt])
        self.reads, self.writes = reads, writes

    def bind(self, j: int, io: BodyIO) -> None:
        """Arena ``j`` is the space of ``io``, which reads into ``reads[j]``
        and writes from ``writes[j]``."""
        (rfa, _, space, _, rdata), (wfa, _, _, _, wdata, wsize) = io.calls()
        a = _ARENA0 + 5 * j
        self.handles[a:a + 5] = address(space), address(rdata), address(rfa), address(wdata), address(wfa)
        self.ip[_WSIZE] = wsize
        self.ios[j] = io

    def ready(self) -> bool:
        """True when every arena may go straight to the solver (see
        :meth:`sim.bodyio.BodyIO.plain`)."""
        for io in self.ios:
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
        _run(int(steps), self.ip, self.fp, self.handles, self.reads, self.writes, light, target, radius, heading,
             self.timer)
