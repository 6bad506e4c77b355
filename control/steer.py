"""Steering the object (not the paper's; off by default): the set-points as the object's pose,
reached through the paper's law by correcting the targets it is given from the blind observer.

The paper steers the virtual frame: x_d, R~_d are relative to the grasp-time x_M(0), R~(0). With
`steer = "object"` the same set-points ask the object for the same moves (sim/explain.py measures
both against them):

    x_obj_d = x(0) + (x_d - x_M(0)),    R_obj_d = Q R(0),  Q = R~_d R~(0)^T

The controller does not see the object; it has the observer's estimate x_est, R_est
(control/observer.py). The virtual frame's pose relative to the estimated object, carried to the
goal, is where the virtual frame must be for the estimated object to be there:

    R~_c* = R_obj_d R_est^T R~,    x_c* = x_obj_d + R_obj_d R_est^T (x_M - x_est)

and the law (27) is given the targets x_c, R~_c, low-passed toward them each control step with
the time constant TAU_S (first order; the rotation along the shortest turn). The inner loop holds
x_M, R~ at x_c, R~_c; the correction moves them with the object's estimated error e, so that
de/dt = -e / TAU_S while the inner loop is faster than TAU_S (docs/derivations.md, Steering the
object). Without the filter the targets would move with R~ itself in the same step, and the
attitude term would no longer be the gradient of a potential.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import STEER_MODES
from blindgrasp.control.observer import S_R, S_STARTED, S_X
from blindgrasp.control.rotations import turned_into
from blindgrasp.control.virtual_frame import frame_axes_into, virtual_position_into

TAU_S = 0.1  # s: the correction's time constant (the inner loop settles in ~0.1-0.3 s along y, x)
# The packed goal the kernels read: mode (1.0 for "object"), x_obj_d (3), R_obj_d (9, row-major),
# and the filter's gain per control step (dt_control / TAU_S).
G_MODE, G_X, G_R, G_ALPHA, GOAL_SIZE = 0, 1, 4, 13, 14
COMMAND_SIZE = 12  # the targets the law is given in "object" mode: x_c, R~_c (as pack_targets)


def check_steer(mode: str, where: str = "steer") -> str:
    if mode not in STEER_MODES:
        raise ConfigError(f"{where}: expected one of {', '.join(STEER_MODES)}, got {mode!r}")
    return mode


def object_goal(x_d, r_d, grasp_frame, x_grasp, R_grasp) -> tuple[np.ndarray, np.ndarray]:
    """x_obj_d, R_obj_d of the set-point x_d, R~_d: the moves asked of the virtual frame (relative to
    grasp_frame = (x_M(0), R~(0))) asked of the object (relative to its grasp pose x(0), R(0))."""
    x_m0, r_0 = (np.asarray(v, dtype=float) for v in grasp_frame)
    Q = np.asarray(r_d, dtype=float) @ r_0.T
    return np.asarray(x_grasp, dtype=float) + np.asarray(x_d, dtype=float) - x_m0, Q @ np.asarray(R_grasp, dtype=float)


def pack_goal(mode: str, x_obj_d: np.ndarray, R_obj_d: np.ndarray, control_dt: float) -> np.ndarray:
    goal = np.zeros(GOAL_SIZE)
    goal[G_MODE] = 1.0 if check_steer(mode) == "object" else 0.0
    goal[G_X : G_X + 3] = x_obj_d
    goal[G_R : G_R + 9] = np.ravel(R_obj_d)
    goal[G_ALPHA] = min(1.0, control_dt / TAU_S)
    return goal


class SteerWork(NamedTuple):
    """steer_into's scratch (new_steer_work), as the compiled kernels keep it: written before it is
    read in each control step, never state."""

    r: np.ndarray  # (3, 3) R~ of the tips
    axes: np.ndarray  # (3, 3) its a, b, c (frame_axes_into)
    x_m: np.ndarray  # (3,)
    C: np.ndarray  # (3, 3) R_obj_d R_est^T
    M: np.ndarray  # (3, 3) the turn toward R~_c*
    r_c: np.ndarray  # (3, 3) R~_c before the turn
    turn: np.ndarray  # (3, 3) turned_into's scratch


def new_steer_work() -> SteerWork:
    r, axes, C, M, r_c, turn = (np.zeros((3, 3)) for _ in range(6))
    return SteerWork(r, axes, np.zeros(3), C, M, r_c, turn)


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def steer_into(command, work, goal, observer, x0):
    """One control step: the targets in `command` (12,) moved toward x_c*, R~_c* of the estimate
    (the observer's state) and the tips x0 (work a SteerWork: no new array); held when the frame is
    degenerate or the observer has not started."""
    if observer[S_STARTED] < 0.5:
        return
    r, C, M, r_c = work.r, work.C, work.M, work.r_c
    _, _, ok = frame_axes_into(r, work.axes, x0)
    if not ok:
        return
    x_m = work.x_m
    virtual_position_into(x_m, x0)
    for i in range(3):  # C = R_obj_d R_est^T
        for k in range(3):
            total = 0.0
            for m in range(3):
                total += goal[G_R + 3 * i + m] * observer[S_R + 3 * k + m]
            C[i, k] = total
    alpha = goal[G_ALPHA]
    for i in range(3):
        x_star = goal[G_X + i]
        for k in range(3):
            x_star += C[i, k] * (x_m[k] - observer[S_X + k])
        command[i] += alpha * (x_star - command[i])
    # R~_c* = C R~; the turn M = R~_c* R~_c^T toward it, by alpha of its rotation vector (sin theta
    # axis from its skew part: the turns are small, and it points the right way up to 180 deg)
    for i in range(3):
        for k in range(3):
            total = 0.0
            for m in range(3):
                total += (C[i, 0] * r[0, m] + C[i, 1] * r[1, m] + C[i, 2] * r[2, m]) * command[3 + 3 * k + m]
            M[i, k] = total
    w0 = 0.5 * alpha * (M[2, 1] - M[1, 2])
    w1 = 0.5 * alpha * (M[0, 2] - M[2, 0])
    w2 = 0.5 * alpha * (M[1, 0] - M[0, 1])
    for i in range(3):
        for k in range(3):
            r_c[i, k] = command[3 + 3 * i + k]
    turned_into(command[3:12].reshape(3, 3), work.turn, w0, w1, w2, r_c)
