"""MuJoCo from compiled code: its mj_step as a C function, and where mjData keeps what we read.

The pipeline's loop runs in numba (sim/backends/mujoco_kernels.py): it calls MuJoCo's own mj_step
through ctypes (the library the Python bindings loaded) and reads the contacts and constraint
forces through pointers. Where those live in mjData comes from MuJoCo's own machine-readable
description of its structs (mujoco.introspect), laid out with ctypes, and is checked against
the bindings at every construction: every pointer field the bindings expose must point where
the offset says, and ncon / nefc / time must read the same. A mismatch (a MuJoCo that is not
the pinned one) is an error, not a silent misread.
"""

from __future__ import annotations

import ctypes
import functools
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco.introspect import structs as introspect
from mujoco.introspect.ast_nodes import ArrayType, PointerType

from blindgrasp.control.errors import BlindgraspError

_VALUE = {
    "int": ctypes.c_int,
    "mjtNum": ctypes.c_double,
    "mjtSize": ctypes.c_int64,
    "size_t": ctypes.c_size_t,
    "uint64_t": ctypes.c_uint64,
    "uintptr_t": ctypes.c_size_t,
    "mjtBool": ctypes.c_bool,
    "mjtByte": ctypes.c_ubyte,
}


class NativeLayoutError(BlindgraspError, RuntimeError):
    """The mjData layout described by mujoco.introspect does not match the loaded MuJoCo."""


def _ctype(t, cache):
    if isinstance(t, PointerType):
        return ctypes.c_void_p
    if isinstance(t, ArrayType):
        return _ctype(t.inner_type, cache) * int(np.prod(t.extents))
    if t.name in _VALUE:
        return _VALUE[t.name]
    return _struct(t.name, cache)


def _struct(name: str, cache: dict):
    if name not in cache:
        fields = [(f.name, _ctype(f.type, cache)) for f in introspect.STRUCTS[name].fields]
        cache[name] = type(name, (ctypes.Structure,), {"_fields_": fields})
    return cache[name]


@functools.cache
def layouts():
    cache: dict = {}
    return _struct("mjData", cache), _struct("mjContact", cache)


@functools.cache
def mj_step_address() -> int:
    """The address of mj_step in the libmujoco the bindings loaded (same file, same instance)."""
    folder = os.path.dirname(mujoco.__file__)
    names = [n for n in os.listdir(folder) if n.startswith("libmujoco.so")]
    if not names:
        raise NativeLayoutError(f"no libmujoco.so next to {mujoco.__file__}")
    lib = ctypes.CDLL(os.path.join(folder, names[0]))
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


@dataclass(frozen=True)
class Native:
    """Offsets (bytes) into mjData and mjContact for the compiled loop, as one int64 array."""

    offsets: np.ndarray  # see OFFSET_* below


# Indexes into Native.offsets.
(
    OFF_NCON,
    OFF_CONTACT,
    OFF_EFC_FORCE,
    OFF_EFC_VEL,
    OFF_EFC_DIAGA,
    OFF_WARNING,
    CON_SIZE,
    CON_DIST,
    CON_GEOM,
    CON_EFC_ADDRESS,
    WARN_SIZE,
    WARN_NUMBER,
    OFF_TIME,
    CON_POS,
    CON_FRAME,
    OFF_COUNT,
) = range(16)


def native_view(model: mujoco.MjModel, data: mujoco.MjData) -> Native:
    """The offsets, checked against the bindings on this very mjData (which must have contacts:
    call it after mj_forward at a posture with the fingertips on the object)."""
    data_t, contact_t = layouts()
    raw = data_t.from_address(data._address)
    checked = 0
    for name, _ in data_t._fields_:
        value = getattr(data, name, None)
        if isinstance(value, np.ndarray) and value.size and getattr(data_t, name).size == 8:
            pointer = getattr(raw, name)
            if pointer is not None:  # null pointers (arrays not allocated) are not compared
                if pointer != value.ctypes.data:
                    raise NativeLayoutError(f"mjData.{name}: the introspected layout and the bindings disagree")
                checked += 1
    if checked < 50 or raw.ncon != data.ncon or raw.nefc != data.nefc or raw.time != data.time:
        raise NativeLayoutError(f"mjData layout check failed ({checked} pointers agreed)")
    if data.ncon < 1:
        raise NativeLayoutError("the layout check needs a state with contacts")
    con = data.contact
    if raw.contact != con.dist.ctypes.data - contact_t.dist.offset or con.dist.strides[0] != ctypes.sizeof(contact_t):
        raise NativeLayoutError("mjContact: the introspected layout and the bindings disagree")
    if con.efc_address.ctypes.data - raw.contact != contact_t.efc_address.offset:
        raise NativeLayoutError("mjContact.efc_address: the introspected layout and the bindings disagree")
    offsets = np.zeros(OFF_COUNT, dtype=np.int64)
    offsets[OFF_NCON] = data_t.ncon.offset
    offsets[OFF_CONTACT] = data_t.contact.offset
    offsets[OFF_EFC_FORCE] = data_t.efc_force.offset
    offsets[OFF_EFC_VEL] = data_t.efc_vel.offset
    offsets[OFF_EFC_DIAGA] = data_t.efc_diagA.offset
    offsets[OFF_WARNING] = data_t.warning.offset
    offsets[CON_SIZE] = ctypes.sizeof(contact_t)
    offsets[CON_DIST] = contact_t.dist.offset
    offsets[CON_GEOM] = contact_t.geom.offset
    offsets[CON_EFC_ADDRESS] = contact_t.efc_address.offset
    warning = _struct("mjWarningStat", {})
    offsets[WARN_SIZE] = ctypes.sizeof(warning)
    offsets[WARN_NUMBER] = warning.number.offset
    offsets[OFF_TIME] = data_t.time.offset
    offsets[CON_POS] = contact_t.pos.offset
    if con.pos.ctypes.data - raw.contact != contact_t.pos.offset:
        raise NativeLayoutError("mjContact.pos: the introspected layout and the bindings disagree")
    offsets[CON_FRAME] = contact_t.frame.offset
    if con.frame.ctypes.data - raw.contact != contact_t.frame.offset:
        raise NativeLayoutError("mjContact.frame: the introspected layout and the bindings disagree")
    return Native(offsets)
