"""Pushes the controller cannot see: a wrench on the object, constant (a scenario's disturbance,
a tap) and, while a person drags the push gizmo, a spring-damper toward the gizmo's pose.

    F = F_0 + k (p_gizmo - x) - b v,    tau = tau_0 + k_r log(R_gizmo R^T) - b_r omega   (world frame)

evaluated inside the backends' compiled step from the object's state at every step, applied at
the object's centre of mass (MuJoCo: xfrc_applied; the paper's model: in (14)-(15)). The blind
controller never gets it: its inputs are q and q_dot.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from blindgrasp.control.rotations import log3_into

# The push parameters (one float64 array the compiled step reads): the constant wrench, the
# spring's anchor and gains, whether the spring is on.
P_WRENCH, P_ANCHOR_X, P_ANCHOR_R, P_K, P_B, P_K_ROT, P_B_ROT, P_SPRING, N_PUSH = 0, 6, 9, 18, 19, 20, 21, 22, 23
SPRING = {"k": 40.0, "b": 0.5, "k_rot": 0.02, "b_rot": 2e-4}  # N/m, N s/m, N m/rad, N m s/rad: 1 cm -> 0.4 N
TAP_N, TAP_S = 0.3, 0.05  # the "tap" presets: 0.3 N for 50 ms
TAP_NM = 0.003  # N m: the "twist" presets (0.3 N at 1 cm), also for 50 ms
MAX_FORCE_N = 50.0  # the largest push anywhere (a 0.05 kg object held with about 1 N)
MAX_TORQUE_NM = 1.0


def new_push() -> np.ndarray:
    """Push parameters with no push."""
    params = np.zeros(N_PUSH)
    params[P_ANCHOR_R : P_ANCHOR_R + 9] = np.eye(3).ravel()
    for slot, name in ((P_K, "k"), (P_B, "b"), (P_K_ROT, "k_rot"), (P_B_ROT, "b_rot")):
        params[slot] = SPRING[name]
    return params


@njit(cache=True)
def push_wrench(params, x, R, v, omega, out):
    """The wrench on the object now into out (6,) (push_wrench_into, with its scratch made here)."""
    push_wrench_into(params, x, R, v, omega, out, np.empty((3, 3)), np.empty(3))


@njit(cache=True)
def push_wrench_into(params, x, R, v, omega, out, turn, angle):
    """The wrench (force, torque; world frame, at the centre of mass) on the object now, into out
    (6,): x, R its pose, v its velocity (world frame), omega its angular velocity in its own frame
    (both backends' free-body convention); turn (3, 3) and angle (3,) its scratch (no new array:
    the spring runs every step while the gizmo is dragged)."""
    for i in range(6):
        out[i] = params[P_WRENCH + i]
    if params[P_SPRING] < 0.5:
        return
    for r in range(3):
        for c in range(3):
            turn[r, c] = (
                params[P_ANCHOR_R + 3 * r] * R[c, 0]
                + params[P_ANCHOR_R + 3 * r + 1] * R[c, 1]
                + params[P_ANCHOR_R + 3 * r + 2] * R[c, 2]
            )  # R_anchor R^T
    log3_into(angle, turn)
    for i in range(3):
        w_world = R[i, 0] * omega[0] + R[i, 1] * omega[1] + R[i, 2] * omega[2]
        out[i] += params[P_K] * (params[P_ANCHOR_X + i] - x[i]) - params[P_B] * v[i]
        out[3 + i] += params[P_K_ROT] * angle[i] - params[P_B_ROT] * w_world
