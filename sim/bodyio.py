"""Every body of a pymunk space read and written in one C call each, and the
space stepped without pymunk's Python wrapper: the fixed cost of a twin step.

``pymunk.batch`` does the same work, but each call allocates a C struct,
resolves its field flags and wraps the result in a new buffer, and
``Space.step`` runs its bookkeeping for bodies added, removed or called back
during the step. With 15 robots those cost more than the solver does. Here
the structs are built once, reads land in one buffer whose numpy view stays
valid from step to step, and writes go from one numpy array the caller fills
in place. The numbers that reach the solver are the very ones pymunk.batch
would pass (the same C iterator functions fill and apply the same layout).
"""
from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pb
from pymunk._chipmunk import ffi, lib

_GET = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
_SET = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")


class BodyIO:
    """Batch reads of ``read`` fields and writes of ``write`` fields of all
    bodies of ``space`` (rows in the space's body order, pymunk.batch's
    layout).

    Parameters
    ----------
    space : pymunk.Space
        The space; its body set must not change while this object is used.
    read, write : pymunk.batch.BodyFields
        The fields :meth:`read` returns and :meth:`write` applies (None:
        this object only reads).
    read_into, write_from : numpy.ndarray, optional
        Contiguous float64 arrays to read into and write from instead of
        buffers of this object's own, so that several spaces can share one
        array. ``read_into`` must hold at least one row more than the space
        has bodies: pymunk grows a buffer that comes within two floats of
        full (it would reallocate memory it does not own).
    """

    def __init__(self, space: pymunk.Space, read: pb.BodyFields, write: pb.BodyFields | None = None,
                 read_into: np.ndarray | None = None, write_from: np.ndarray | None = None):
        self.space = space
        self._ptr = space._space
        self._rbuf = pb.Buffer()
        self._rdata = ffi.new("pmBatchedData *")
        self._rdata.fields = read.value
        self._rdata.floatArray = self._rbuf._float_arr
        self._rdata.intArray = self._rbuf._int_arr
        self._rstride = pb.get_body_layout(read).float_stride
        self._rarr = None
        self._rptr = None
        ids = pb.Buffer()
        pb.get_space_bodies(space, pb.BodyFields.BODY_ID, ids)
        self.n_rows = len(np.frombuffer(ids.int_buf(), dtype=np.uintp))
        if read_into is not None:
            if read_into.dtype != np.float64 or not read_into.flags.c_contiguous or \
                    read_into.size < (self.n_rows + 1) * self._rstride:
                raise ValueError(f"read_into must be a contiguous float64 array of at least "
                                 f"{(self.n_rows + 1) * self._rstride} values")
            self._rbuf.set_float_buf(read_into.reshape(-1))
            self._rptr = self._rbuf._float_arr.arr
            self._rarr = read_into.reshape(-1)[:self.n_rows * self._rstride].reshape(-1, self._rstride)
        if write is None:
            self.out = None
            return
        self._wstride = pb.get_body_layout(write).float_stride
        #: (rows, write stride) array applied by :meth:`write`; fill it in place
        if write_from is not None:
            if write_from.dtype != np.float64 or not write_from.flags.c_contiguous or \
                    write_from.size != self.n_rows * self._wstride:
                raise ValueError(f"write_from must be a contiguous float64 array of {self.n_rows * self._wstride} values")
            self.out = write_from.reshape(self.n_rows, self._wstride)
        else:
            self.out = np.zeros((self.n_rows, self._wstride))
        self._wbuf = pb.Buffer()
        self._wbuf.set_float_buf(self.out.reshape(-1))
        self._wdata = ffi.new("pmBatchedData *")
        self._wdata.fields = write.value
        self._wdata.floatArray = self._wbuf._float_arr
        self._wdata.intArray = self._wbuf._int_arr
        self._wn = self._wbuf._float_arr.num

    def read(self) -> np.ndarray:
        """All bodies, (rows, read stride) in pymunk units. The same array
        object comes back every call while the buffer stays put, so views
        taken on it stay valid; it is overwritten by the next read."""
        fa = self._rbuf._float_arr
        fa.num = 0
        lib.cpSpaceEachBody(self._ptr, _GET, self._rdata)
        if fa.arr != self._rptr:
            # first read, or pymunk grew its own buffer: a new view
            self._rptr = fa.arr
            self._rarr = np.frombuffer(ffi.buffer(fa.arr, fa.num * ffi.sizeof("cpFloat")),
                                       dtype=float).reshape(-1, self._rstride)
        return self._rarr

    def write(self) -> None:
        """Apply :attr:`out` to every body."""
        fa = self._wbuf._float_arr
        fa.num = 0
        lib.cpSpaceEachBody(self._ptr, _SET, self._wdata)
        fa.num = self._wn

    def calls(self) -> tuple:
        """(read, write) as raw C calls for a loop over many spaces, valid
        only with ``read_into``: each is (float array, C function, space,
        iterator, data) to run as ``fa.num = 0; f(space, it, data)`` (a write
        then sets ``fa.num`` back to its size)."""
        return ((self._rbuf._float_arr, lib.cpSpaceEachBody, self._ptr, _GET, self._rdata),
                (self._wbuf._float_arr, lib.cpSpaceEachBody, self._ptr, _SET, self._wdata, self._wn))

    def plain(self) -> bool:
        """True when a step may go straight to the solver: nothing queued
        for the wrapper (bodies to check, adds or removes deferred), no
        Python collision handlers or post-step callbacks that could queue
        some during the step."""
        s = self.space
        return not (s._bodies_to_check or s._add_later or s._remove_later or s._post_step_callbacks
                    or s._handlers or s.threaded)

    def settle(self) -> None:
        """What ``Space.step`` does before the solver when bodies were added
        since the last step: check their mass and moment, and forget them.
        A space just built is then :meth:`plain` and may go straight to the
        solver on its first step too."""
        s = self.space
        if not s._bodies_to_check:
            return
        for b in s._bodies_to_check:
            if b.body_type == pymunk.Body.DYNAMIC and not (0 < b.mass < float("inf") and b.moment > 0):
                raise ValueError(f"dynamic bodies need a mass > 0 and < inf and a moment > 0: {b} has "
                                 f"mass {b.mass}, moment {b.moment}")
        s._bodies_to_check.clear()

    def stepper(self):
        """A function ``f(dt)`` stepping the space: the C solver itself when
        :meth:`plain`, else ``Space.step``. Take a new one after changing the
        space."""
        if self.plain():
            ptr, step = self._ptr, lib.cpSpaceStep
            return lambda dt: step(ptr, dt)
        return self.space.step
