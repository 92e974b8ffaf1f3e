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
        The fields :meth:`read` returns and :meth:`write` applies.
    """

    def __init__(self, space: pymunk.Space, read: pb.BodyFields, write: pb.BodyFields):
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
        self._wstride = pb.get_body_layout(write).float_stride
        #: (rows, write stride) array applied by :meth:`write`; fill it in place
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
            # first read, or pymunk grew the buffer: a new view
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

    def plain(self) -> bool:
        """True when a step may go straight to the solver: nothing queued
        for the wrapper (bodies to check, adds or removes deferred), no
        Python collision handlers or post-step callbacks that could queue
        some during the step."""
        s = self.space
        return not (s._bodies_to_check or s._add_later or s._remove_later or s._post_step_callbacks
                    or s._handlers or s.threaded)

    def stepper(self):
        """A function ``f(dt)`` stepping the space: the C solver itself when
        :meth:`plain`, else ``Space.step``. Take a new one after changing the
        space."""
        if self.plain():
            ptr, step = self._ptr, lib.cpSpaceStep
            return lambda dt: step(ptr, dt)
        return self.space.step
