"""The virtual object position and frame built from the fingertip centres alone (17), (19)-(21).

With a = x_0m - x_0t, b = x_0i - x_0t, c = a x b:
    x_M = (x_0i + x_0m + x_0t) / 3                                   (17)
    r~_Y = a / |a|,  r~_Z = c / |c|,  r~_X = r~_Y x r~_Z             (19)-(21)
(the paper's denominator in (20) is a typo for |c|).

The small kernels are compiled with numba: the controller runs inside every physics step, and
numpy's per-call overhead on 3-vectors would cost several steps' worth of time.
The Jacobians are derived in docs/derivations.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from blindgrasp.control.errors import DegenerateGraspError
from blindgrasp.control.rotations import cross_into, dot, skew

# |a| or |b| below this, or sin(angle(a, b)) below MIN_SINE, leaves the frame undefined.
MIN_LENGTH = 1e-9  # m
MIN_SINE = 1e-6


@njit(cache=True)
def virtual_position(x0: np.ndarray) -> np.ndarray:
    """x_M (17): the centroid of the fingertip centres x0 (3, 3), rows index, middle, thumb."""
    x_m = np.empty(3)
    virtual_position_into(x_m, x0)
    return x_m


@njit(cache=True)
def virtual_position_into(x_m: np.ndarray, x0: np.ndarray) -> None:
    """virtual_position into x_m (3,), without a new array (the controller runs every physics step)."""
    for i in range(3):
        x_m[i] = (x0[0, i] + x0[1, i] + x0[2, i]) * (1.0 / 3.0)


@njit(cache=True)
def frame_axes(x0: np.ndarray):
    """R~ (3, 3) with columns r~_X, r~_Y, r~_Z by (19)-(21), and a, b, |a|, |c|, ok (frame_axes_into,
    with its arrays made here).

    ok is False when the tips are coincident, collinear or not finite; R~ is then meaningless.
    """
    r = np.empty((3, 3))
    abc = np.empty((3, 3))
    norm_a, norm_c, ok = frame_axes_into(r, abc, x0)
    return r, abc[0], abc[1], norm_a, norm_c, ok


@njit(cache=True)
def frame_axes_into(r: np.ndarray, abc: np.ndarray, x0: np.ndarray):
    """R~ by (19)-(21) into r (3, 3) (zero when ok is False) and a, b, c into the rows of abc (3, 3);
    returns |a|, |c|, ok. Into arrays given: this runs every physics step."""
    a, b, c = abc[0], abc[1], abc[2]
    for i in range(3):
        a[i] = x0[1, i] - x0[2, i]
        b[i] = x0[0, i] - x0[2, i]
    cross_into(c, a, b)
    norm_a = np.sqrt(dot(a, a))
    norm_b = np.sqrt(dot(b, b))
    norm_c = np.sqrt(dot(c, c))
    ok = np.isfinite(norm_c) and norm_a > MIN_LENGTH and norm_b > MIN_LENGTH
    ok = ok and norm_c > MIN_SINE * norm_a * norm_b
    r[:, :] = 0.0
    if ok:
        for i in range(3):
            r[i, 1] = a[i] / norm_a
            r[i, 2] = c[i] / norm_c
        cross_into(r[:, 0], r[:, 1], r[:, 2])
    return norm_a, norm_c, ok


@dataclass(frozen=True)
class VirtualFrame:
    """R~ = [r~_X r~_Y r~_Z] (columns) and the quantities its Jacobians need."""

    r: np.ndarray  # (3, 3), columns r~_X, r~_Y, r~_Z
    a: np.ndarray  # x_0m - x_0t
    b: np.ndarray  # x_0i - x_0t
    norm_a: float
    norm_c: float


def check_tips(x0: np.ndarray) -> None:
    """Raise DegenerateGraspError with a clear reason for tips that give no frame."""
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (3, 3) or not np.all(np.isfinite(x0)):
        raise DegenerateGraspError(f"fingertip centres must be a finite (3, 3) array, got {x0.tolist()}")
    a, b = x0[1] - x0[2], x0[0] - x0[2]
    if min(np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(x0[0] - x0[1])) <= MIN_LENGTH:
        raise DegenerateGraspError(f"two fingertip centres coincide: {x0.tolist()}")
    raise DegenerateGraspError(f"fingertip centres are collinear, R~ (19)-(21) is undefined: {x0.tolist()}")


def virtual_frame(x0: np.ndarray) -> VirtualFrame:
    """R~ from the fingertip centres x0 (3, 3) by (19)-(21); DegenerateGraspError if none exists."""
    x0 = np.ascontiguousarray(x0, dtype=float)
    r, a, b, norm_a, norm_c, ok = frame_axes(x0)
    if not ok:
        check_tips(x0)
    return VirtualFrame(r=r, a=a, b=b, norm_a=float(norm_a), norm_c=float(norm_c))


def frame_jacobians(vf: VirtualFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_rX,j, J_rY,j, J_rZ,j = d r~_X / d x_0j etc., each (3, 3, 3) indexed [j] (docs/derivations.md).

    With P_Y' = (I - r~_Y r~_Y^T)/|a| and P_Z' = (I - r~_Z r~_Z^T)/|c|:
      J_rY = (0, P_Y', -P_Y'),  J_rZ = (P_Z'[a]x, -P_Z'[b]x, P_Z'[b - a]x),
      J_rX,j = -[r~_Z]x J_rY,j + [r~_Y]x J_rZ,j.   Each family sums to zero over j.
    """
    r_y, r_z = vf.r[:, 1], vf.r[:, 2]
    eye = np.eye(3)
    p_y = (eye - np.outer(r_y, r_y)) / vf.norm_a
    p_z = (eye - np.outer(r_z, r_z)) / vf.norm_c
    j_ry = np.stack([np.zeros((3, 3)), p_y, -p_y])
    j_rz = np.stack([p_z @ skew(vf.a), -p_z @ skew(vf.b), p_z @ skew(vf.b - vf.a)])
    j_rx = -skew(r_z) @ j_ry + skew(r_y) @ j_rz
    return j_rx, j_ry, j_rz
