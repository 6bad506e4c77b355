"""The one home of rotations and the 3-vector products they are built from.

Conventions (docs/derivations.md): rotation matrices act on column vectors and map a body's
frame to the world; quaternions are (w, x, y, z) everywhere in the project (MuJoCo and viser use
wxyz; Pinocchio's ``coeffs()`` is xyzw, converted where it is read). The small kernels are
compiled: they run inside every physics step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from blindgrasp.control.errors import ConfigError


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True, inline="always")
def cross_into(out: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """out = a x b for 3-vectors, without a new array (the controller runs every physics step)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """a . b for 3-vectors (numba's @ would need SciPy's BLAS for three products)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, the matrix with [v]x w = v x w."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True)
def exp3(w: np.ndarray) -> np.ndarray:
    """exp([w]x): the rotation of |w| radians about w / |w| (Rodrigues)."""
    th = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    k = skew(w)
    if th < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(th) / th * k + (1.0 - math.cos(th)) / (th * th) * (k @ k)


@njit(cache=True)
def turned(w0: float, w1: float, w2: float, R: np.ndarray) -> np.ndarray:
    """exp([w]x) R (turned_into, with its arrays made here)."""
    out = np.empty((3, 3))
    turned_into(out, np.empty((3, 3)), w0, w1, w2, R)
    return out


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def turned_into(out: np.ndarray, turn: np.ndarray, w0: float, w1: float, w2: float, R: np.ndarray) -> None:
    """exp([w]x) R into out (3, 3) (not R itself; turn (3, 3) its scratch), Rodrigues written out
    element by element: exp3's matrix products go through BLAS (a microsecond), and the observer
    turns its estimate twice every control step. (exp3 stays as it is: the paper model's step uses
    it, and its results are kept bit for bit.)"""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = math.sqrt(th2)
    if th < 1e-12:
        a, b = 1.0, 0.0  # exp3's first-order form
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # exp([w]x) = I + a [w]x + b [w]x^2, with [w]x^2 = w w^T - th^2 I
    turn[0, 0], turn[0, 1], turn[0, 2] = 1.0 + b * (w0 * w0 - th2), b * w0 * w1 - a * w2, b * w0 * w2 + a * w1
    turn[1, 0], turn[1, 1], turn[1, 2] = b * w1 * w0 + a * w2, 1.0 + b * (w1 * w1 - th2), b * w1 * w2 - a * w0
    turn[2, 0], turn[2, 1], turn[2, 2] = b * w2 * w0 - a * w1, b * w2 * w1 + a * w0, 1.0 + b * (w2 * w2 - th2)
    for r in range(3):
        for c in range(3):
            out[r, c] = turn[r, 0] * R[0, c] + turn[r, 1] * R[1, c] + turn[r, 2] * R[2, c]


@njit(cache=True)
def quat_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    """The rotation matrix of a (w, x, y, z) quaternion (quat_to_matrix_into, with its array made here)."""
    r = np.empty((3, 3))
    quat_to_matrix_into(r, wxyz)
    return r


@njit(cache=True, inline="always")
def quat_to_matrix_into(r: np.ndarray, wxyz: np.ndarray) -> None:
    """The rotation matrix of a (w, x, y, z) quaternion (normalised first) into r (3, 3), without a
    new array (the kernels read MuJoCo's quaternion in place every step)."""
    n = math.sqrt(wxyz[0] ** 2 + wxyz[1] ** 2 + wxyz[2] ** 2 + wxyz[3] ** 2)
    w, x, y, z = wxyz[0] / n, wxyz[1] / n, wxyz[2] / n, wxyz[3] / n
    r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[1, 0], r[1, 1], r[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[2, 0], r[2, 1], r[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """The (w, x, y, z) quaternion of a rotation matrix, w >= 0 (Shepperd's method: stable
    whichever of w, x, y, z is largest)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    diag = (tr, r[0, 0], r[1, 1], r[2, 2])
    k = int(np.argmax(diag))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] + r[1, 1] - r[2, 2], 0.0))
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] - r[1, 1] + r[2, 2], 0.0))
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_about(axis, deg: float) -> np.ndarray:
    """Rot(axis, deg): the rotation of ``deg`` degrees about ``axis`` (any non-zero length)."""
    axis = np.asarray(axis, dtype=float)
    norm = float(np.linalg.norm(axis))
    if axis.shape != (3,) or not math.isfinite(norm) or norm < 1e-12:
        raise ConfigError(f"rotation axis must be a finite non-zero 3-vector, got {axis.tolist()}")
    return exp3(axis * (math.radians(deg) / norm))


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """log(R): axis * angle [rad] of a rotation matrix (Pinocchio's log3, exact near pi too)."""
    import pinocchio as pin

    return np.asarray(pin.log3(np.asarray(r, dtype=float)))


def rotation_from_vector_deg(turn_deg) -> np.ndarray:
    """The rotation whose rotation vector is ``turn_deg`` (degrees); the identity for zero."""
    return exp3(np.radians(np.asarray(turn_deg, dtype=float)))


def rotation_angle_deg(r: np.ndarray) -> np.ndarray | float:
    """The angle [deg] of a rotation matrix (..., 3, 3), from its trace."""
    r = np.asarray(r, dtype=float)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    return float(angle) if angle.ndim == 0 else angle


def check_rotation(r, name: str) -> np.ndarray:
    """r as a float (3, 3) proper rotation, or ConfigError naming it."""
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ConfigError(f"{name}: expected a finite 3x3 rotation matrix")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise ConfigError(f"{name}: not a proper rotation (R^T R != I or det < 0)")
    return r


@njit(cache=True)
def log3(r: np.ndarray) -> np.ndarray:
    """log(R): the rotation vector (axis * angle [rad]) of a rotation matrix (log3_into, with its
    array made here)."""
    out = np.empty(3)
    log3_into(out, r)
    return out


@njit(cache=True)
def log3_into(out: np.ndarray, r: np.ndarray) -> None:
    """log(R) into out (3,), compiled and without a new array (the push's spring takes it every
    step): accurate near 0; near pi the axis comes from the symmetric part."""
    cos = min(max((r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos)
    w0, w1, w2 = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    if angle < 1e-6:
        out[0], out[1], out[2] = 0.5 * w0, 0.5 * w1, 0.5 * w2
        return
    if math.pi - angle > 1e-4:
        scale = angle / (2.0 * math.sin(angle))
        out[0], out[1], out[2] = w0 * scale, w1 * scale, w2 * scale
        return
    k = 0  # near a half turn: the largest diagonal element (the first of equal ones)
    for i in (1, 2):
        if r[i, i] > r[k, k]:
            k = i
    out[k] = math.sqrt(max((r[k, k] + 1.0) / 2.0, 0.0))
    for i in range(3):
        if i != k:
            out[i] = (r[i, k] + r[k, i]) / (4.0 * out[k])
    wk = w0 if k == 0 else (w1 if k == 1 else w2)
    flip = out[k] * wk < 0 and abs(wk) > 1e-12  # the sign from the antisymmetric part
    for i in range(3):
        out[i] = (-out[i] if flip else out[i]) * angle
