"""Small helpers that let the same plugin code run in JIT variants and in ``scalar_rgb``.

In JIT variants (``llvm_ad_rgb``, ``cuda_ad_rgb``) a table is a flat Dr.Jit ``Float`` / ``UInt32``
array and lookups are ``dr.gather``. In scalar variants each plugin call handles one ray and
Dr.Jit cannot gather a ``Color3f`` from a dynamic array, so a table is a numpy array indexed in
Python.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np


def is_jit() -> bool:
    """Whether the active variant is a JIT (vectorised) one."""
    return bool(dr.is_jit_v(mi.Float))


#: Alignment in bytes of the memory a JIT table is made from. Dr.Jit maps a numpy array's memory
#: as it is and reads a table with packet gathers (several adjacent values in one load, as
#: ``dr.gather(mi.Vector4f, ...)`` of :func:`~mi_tspenv.render.integrator.light_rows`) only
#: where that memory is aligned (32 bytes here), else with one gather per value: another
#: kernel. numpy aligns small arrays to 16 bytes, so without this the kernel a frame runs would
#: depend on where numpy happened to put its light set.
TABLE_ALIGNMENT = 64


def aligned(flat: np.ndarray) -> np.ndarray:
    """``flat`` (one-dimensional) copied into memory aligned to :data:`TABLE_ALIGNMENT` bytes."""
    size = flat.itemsize
    buf = np.empty(flat.size + TABLE_ALIGNMENT // size, flat.dtype)
    start = (-buf.ctypes.data % TABLE_ALIGNMENT) // size
    out = buf[start:start + flat.size]
    out[:] = flat
    return out


def float_table(values: np.ndarray):
    """A flat float32 table: an opaque ``mi.Float`` (JIT) or a numpy array (scalar)."""
    flat = np.ascontiguousarray(np.asarray(values, dtype=np.float32).reshape(-1))
    if not is_jit():
        return flat
    arr = mi.Float(aligned(flat))
    dr.make_opaque(arr)
    return arr


def uint_table(values: np.ndarray):
    """A flat uint32 table: an opaque ``mi.UInt32`` (JIT) or a numpy array (scalar)."""
    flat = np.ascontiguousarray(np.asarray(values, dtype=np.uint32).reshape(-1))
    if not is_jit():
        return flat
    arr = mi.UInt32(aligned(flat))
    dr.make_opaque(arr)
    return arr


def opaque_uint(value: int):
    """A ``mi.UInt32`` that JIT kernels read from memory (changing it never recompiles)."""
    if not is_jit():
        return int(value)
    arr = mi.UInt32(int(value))
    dr.make_opaque(arr)
    return arr


def opaque(value):
    """``value`` (a Dr.Jit array or Mitsuba struct) made opaque in JIT variants: kernels read it
    from memory, so a new value never recompiles them. Unchanged in scalar variants."""
    if is_jit():
        dr.make_opaque(value)
    return value


def opaque_array(cls, values: np.ndarray):
    """A Dr.Jit ``cls`` (``mi.Point3f``, ``mi.Matrix4f``, ...) of ``values`` (row-major) that JIT
    kernels read from memory.

    The values are uploaded as one buffer and gathered, so no kernel holds them as constants:
    ``dr.make_opaque`` of an array built from Python numbers evaluates it with a kernel whose
    code contains the numbers, one new kernel compiled for every new value. Scalar variants get
    ``cls(*values)``.
    """
    flat = np.ascontiguousarray(np.asarray(values, dtype=np.float32).reshape(-1))
    if not is_jit():
        return cls(*flat.tolist())
    arr = dr.gather(cls, mi.Float(flat), mi.UInt32(0))
    dr.make_opaque(arr)
    return arr


def opaque_transform(matrix: np.ndarray):
    """A ``mi.Transform4f`` of a 4x4 ``matrix`` that JIT kernels read from memory (a new matrix
    never compiles a kernel, see :func:`opaque_array`)."""
    if not is_jit():
        return mi.Transform4f(np.asarray(matrix, dtype=np.float32))
    t = mi.Transform4f(opaque_array(mi.Matrix4f, matrix))
    dr.make_opaque(t)
    return t


def no_wavelengths():
    """The empty wavelength sample of RGB variants (``Ray3f.wavelengths``' type, ``Color0f``)."""
    cls = type(mi.Ray3f().wavelengths)
    return dr.zeros(cls) if is_jit() else cls()


def gather1(table, index, active=True):
    """``table[index]`` of a flat float or uint table."""
    if not is_jit():
        return table[int(index)].item() if active else 0
    kind = mi.Float if isinstance(table, mi.Float) else mi.UInt32
    return dr.gather(kind, table, index, active)


def gather3(cls, table, index, active=True):
    """Entries ``3 index .. 3 index + 2`` of a flat float table as ``cls`` (``mi.Color3f``, ...)."""
    if not is_jit():
        if not active:
            return cls(0.0)
        i = 3 * int(index)
        return cls(*(float(x) for x in table[i : i + 3]))
    return dr.gather(cls, table, index, active)


def param_uint(value: int):
    """A traversable unsigned parameter: ``mi.UInt32`` (JIT) or a one-entry ``ArrayXu`` (scalar).

    A plain Python number is listed by ``mi.traverse`` but cannot be set through it.
    """
    if is_jit():
        return mi.UInt32(int(value))
    return dr.scalar.ArrayXu([int(value)])


def param_float(value: float):
    """A traversable float parameter: ``mi.Float`` (JIT) or a one-entry ``ArrayXf`` (scalar)."""
    if is_jit():
        return mi.Float(float(value))
    return dr.scalar.ArrayXf([float(value)])


def read_scalar(param) -> float:
    """The value of a one-entry parameter made by :func:`param_uint` or :func:`param_float`."""
    try:
        return param[0]
    except (TypeError, IndexError):
        return param


def zeros_like_struct(cls):
    """``dr.zeros(cls)`` that also works for Mitsuba structs in scalar variants."""
    return dr.zeros(cls) if is_jit() else cls()


def matrix4(transform) -> np.ndarray:
    """The 4x4 matrix of a (scalar or JIT) ``AffineTransform4f`` as float64 numpy.

    JIT entries are read one by one: converting the whole matrix evaluates entries that are
    still constants (a transform just set through :func:`mitsuba.traverse`) with a kernel whose
    code holds them, one new kernel for every new transform; a single entry is read directly.
    """
    if not is_jit():
        return np.array(transform.matrix, dtype=np.float64).reshape(4, 4)
    m = transform.matrix
    return np.array([[m[i][j][0] for j in range(4)] for i in range(4)], dtype=np.float64)


def lnot(mask):
    """Logical not of a mask (``~`` of a Python bool is an int, so scalar variants need ``not``)."""
    return ~mask if is_jit() else not mask
