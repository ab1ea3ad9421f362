"""MuJoCo's C step functions called from compiled (numba) code, and raw arrays from addresses.

The env's compiled robot step (``envs/robot_step.py``) runs a control step's physics and its MDP
in one numba call per robot, or per worker's chunk of robots, without returning to Python in
between: it calls ``mj_step``, ``mj_step1`` and ``mj_step2`` of the ``libmujoco`` that the
``mujoco`` package loaded (the same library, so the same floats as ``mujoco.mj_step``) through
their C addresses, and reads each robot's arrays (``MjData`` views, the env's buffers) through
their addresses. numba calls a function pointer through an ``intrinsic`` (as ``terms/fused.py``
calls NumPy's bit generator).

What the Python bindings add around a call and this path does not: turning a MuJoCo *error*
(``mju_error``: an arena or stack overflow, never raised by these scenes) into a Python exception.
Warnings are kept in ``MjData.warning`` as usual. Unavailable (no library file found, or the
model's ``opt.disableflags`` not located): :func:`available` is False and the env steps through
the bindings.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _library() -> ctypes.CDLL | None:
    """The ``libmujoco`` shipped in the ``mujoco`` package (already loaded by its bindings)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(folder, pattern))):
            try:
                return ctypes.CDLL(path)
            except OSError:
                continue
    return None


_LIB = _library()


def _address(name: str) -> int:
    return ctypes.cast(getattr(_LIB, name), ctypes.c_void_p).value


STEP_FUNCTIONS: np.ndarray | None = (
    None
    if _LIB is None
    else np.array([_address("mj_step"), _address("mj_step1"), _address("mj_step2")], np.int64)
)
"""Addresses of ``mj_step``, ``mj_step1``, ``mj_step2`` (None without the library)."""


def available() -> bool:
    """Whether the compiled step can call MuJoCo (its library was found)."""
    return STEP_FUNCTIONS is not None


def disableflags_address(model: mujoco.MjModel) -> int | None:
    """The address of ``model->opt.disableflags`` (an ``int``), found by writing two marker values
    through ``model.opt`` and looking for them in the first 4 KB of the ``mjModel`` struct (its
    size fields and ``mjOption``); None when not exactly one place holds both. The flags are
    restored."""
    base, opt = model._address, model.opt
    old = int(opt.disableflags)
    found = None
    try:
        hits = []
        for marker in (0x2A5C3B17, 0x15A3C4E2):
            opt.disableflags = marker
            raw = np.frombuffer(ctypes.string_at(base, 4096), np.int32)
            hits.append(set(np.flatnonzero(raw == marker).tolist()))
        both = hits[0] & hits[1]
        if len(both) == 1:
            found = base + 4 * both.pop()
    finally:
        opt.disableflags = old
    if found is not None and ctypes.c_int.from_address(found).value != old:
        return None
    return found


@intrinsic
def call_model_data(typingctx, fn, model, data):
    """``fn(model, data)`` for a ``void f(const mjModel*, mjData*)`` at address ``fn``."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        m = builder.inttoptr(args[1], cgutils.voidptr_t)
        d = builder.inttoptr(args[2], cgutils.voidptr_t)
        builder.call(f, [m, d])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def store_int32(typingctx, address, value):
    """``*(int32_t *) address = value``."""
    sig = types.void(types.intp, types.int64)

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], ir.IntType(32).as_pointer())
        builder.store(builder.trunc(args[1], ir.IntType(32)), ptr)
        return context.get_dummy_value()

    return sig, codegen


def _pointer_intrinsic(dtype):
    @intrinsic
    def pointer(typingctx, address):
        sig = types.CPointer(dtype)(types.intp)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return pointer


f64_pointer = _pointer_intrinsic(types.float64)
"""``(double *) address``."""
f32_pointer = _pointer_intrinsic(types.float32)
"""``(float *) address``."""


@numba.njit(cache=True, nogil=True)
def f64_array(address, n):
    """The ``n`` float64 at ``address`` as an array (no copy)."""
    return numba.carray(f64_pointer(address), n)


@numba.njit(cache=True, nogil=True)
def f32_array(address, n):
    """The ``n`` float32 at ``address`` as an array (no copy)."""
    return numba.carray(f32_pointer(address), n)


def address(array: np.ndarray) -> int:
    """The address of a C-contiguous array's first element (raises ``ValueError`` otherwise)."""
    if not array.flags.c_contiguous:
        raise ValueError("not a C-contiguous array")
    return array.ctypes.data
