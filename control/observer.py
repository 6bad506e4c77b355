"""The blind observer: the object's pose estimated from q and q_dot alone, by the rolling constraints (1)-(7).

Inputs are only what the controller is given (q, q_dot, its model of the hand) and declared
knowledge of the object (`Declared`): the fingertip radii, the faces the fingers touch (their
object axes, signs and tangents), the object's half-extents (from assets/hand.xml), where the
contact's no-slip point sits (`contact_depth`) and the pose x(0), R(0) at the grasp.

With v, w the object's linear and angular velocity (world frame), for each tangent t of face j:

    t . v + ((p_j - x) x t) . w = t . J_0j q_dot - rho_j (n_j x t) . J_Omega_j q_dot       (1)-(7)
    n_j = R nbar_j,  Delta r_j = r_j + h_j - n_j . (x_0j - x)                              (8)
    rho_j = r_j - contact_depth Delta r_j,  p_j = x_0j - rho_j n_j

six rows in (v, w), solved by least squares (cut-off RCOND: the rows lose rank when the faces
turn edge-on), integrated with Heun's rule: x += v dt, R <- exp([w] dt) R. contact_depth is 1 on
the paper's model (no slip at the deformed surface) and 1/2 on MuJoCo's, whose contact point lies
halfway into the penetration (docs/derivations.md, The observer). The torsion about n_j (10)
does not move the contact point and does not enter.

It runs over a block of samples at a fixed dt (the run's sample rate), carrying its state
between blocks; running it inside the physics kernels at the control rate is a later step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.kinematics import NQ, HandKinematics, tip_kinematics
from blindgrasp.control.rotations import cross, dot, exp3

RCOND = 1e-6  # singular values below this fraction of the largest are dropped (least squares)
# The observer's state vector: x (3), R (9, row-major), the twist (v, w) at the last sample (6).
S_X, S_R, S_TWIST, STATE_SIZE = 0, 3, 12, 18


class Declared(NamedTuple):
    """What the observer is told about the object and the contacts (never its present pose)."""

    radii: np.ndarray  # (3,) r_j [m], (0, 0.1]
    half_size: np.ndarray  # (3,) the object's half-extents along its X, Y, Z [m], (0, 1]
    face_axis: np.ndarray  # (3,) int: the object axis normal to finger j's face
    face_sign: np.ndarray  # (3,) +-1: which side of that axis
    tangents: np.ndarray  # (3, 2) int: the object axes spanning the face
    contact_depth: float  # no-slip point at r_j - contact_depth Delta r_j from the centre, [0, 1]
    x0: np.ndarray  # (3,) the object's centre at the grasp [m]
    R0: np.ndarray  # (3, 3) its attitude at the grasp


@njit(cache=True)
def rolling_rows(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """A (6, 6) and b (6,) with A (v, w) = b: the rolling constraints (1)-(7) of the three contacts
    at the pose (x, R), rows 2j, 2j + 1 finger j's two tangents; v, w world frame."""
    A = np.empty((6, 6))
    b = np.empty(6)
    n = np.empty(3)
    t = np.empty(3)
    tip_v = np.empty(3)
    tip_w = np.empty(3)
    arm = np.empty(3)
    for j in range(3):
        axis = face_axis[j]
        gap = 0.0
        for i in range(3):
            n[i] = R[i, axis] * face_sign[j]
            gap += n[i] * (x0[j, i] - x[i])
        rho = radii[j] - depth * (radii[j] + half[axis] - gap)  # r_j - depth Delta r_j (8)
        for i in range(3):
            arm[i] = x0[j, i] - rho * n[i] - x[i]  # p_j - x
            tip_v[i] = 0.0
            tip_w[i] = 0.0
            for k in range(qd.shape[0]):
                tip_v[i] += jl[3 * j + i, k] * qd[k]
                tip_w[i] += ja[3 * j + i, k] * qd[k]
        for c in range(2):
            col = tangents[j, c]
            for i in range(3):
                t[i] = R[i, col]
            moment = cross(arm, t)
            row = 2 * j + c
            for i in range(3):
                A[row, i] = t[i]
                A[row, 3 + i] = moment[i]
            b[row] = dot(t, tip_v) - rho * dot(cross(n, t), tip_w)
    return A, b


@njit(cache=True)
def object_twist(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """(v, w) (6,) that satisfy the six rolling rows at the pose (x, R), least squares."""
    A, b = rolling_rows(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth)
    return np.linalg.lstsq(A, b, RCOND)[0]


@njit(cache=True)
def _advanced(x, R, twist, dt):
    """The pose (x, R) moved by the twist (v, w) for dt: x + v dt, exp([w] dt) R."""
    return x + twist[:3] * dt, exp3(twist[3:] * dt) @ R


@njit(cache=True)
def observe_block(qs, qds, dt, state, x_out, R_out, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos,
                  radii, half, face_axis, face_sign, tangents, depth):  # fmt: skip
    """Advance the observer's state over samples qs, qds (n, 13), dt apart, the first of them dt after
    the state's sample; the estimates into x_out (n, 3), R_out (n, 3, 3). Heun's rule: the twist at
    the last sample predicts the pose, the twist there corrects it (both rolling_rows solves)."""
    x = state[S_X : S_X + 3].copy()
    R = state[S_R : S_R + 9].copy().reshape(3, 3)
    twist = state[S_TWIST : S_TWIST + 6].copy()
    for k in range(qs.shape[0]):
        q = qs[k].copy()
        qd = qds[k].copy()
        x0, jl, ja = tip_kinematics(q, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos)
        x_p, R_p = _advanced(x, R, twist, dt)
        ahead = object_twist(x0, jl, ja, qd, x_p, R_p, radii, half, face_axis, face_sign, tangents, depth)
        x, R = _advanced(x, R, 0.5 * (twist + ahead), dt)
        twist = object_twist(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth)
        x_out[k] = x
        R_out[k] = R
    state[S_X : S_X + 3] = x
    state[S_R : S_R + 9] = R.ravel()
    state[S_TWIST : S_TWIST + 6] = twist


class BlindObserver:
    """The object's pose from the joint samples alone: start() at the grasp, then advance() block by block.

    Its only inputs are the samples (q, q_dot) at the fixed step dt [s] (in (0, 0.1]), the hand
    model of the controller and the declared knowledge: no argument can carry the object's
    present pose."""

    def __init__(self, kinematics: HandKinematics, declared: Declared, dt: float) -> None:
        if not 0.0 < dt <= 0.1:
            raise ConfigError(f"the observer's step must lie in (0, 0.1] s, got {dt!r}")
        if not 0.0 <= declared.contact_depth <= 1.0:
            raise ConfigError(f"contact_depth must lie in [0, 1], got {declared.contact_depth!r}")
        self.chain = kinematics.chain[:6]
        self.declared = declared
        self.dt = float(dt)
        self._known = (np.asarray(declared.radii, dtype=float), np.asarray(declared.half_size, dtype=float),
                       np.asarray(declared.face_axis, dtype=np.int64), np.asarray(declared.face_sign, dtype=float),
                       np.asarray(declared.tangents, dtype=np.int64), float(declared.contact_depth))  # fmt: skip
        self.state = np.zeros(STATE_SIZE)
        self.started = False

    def start(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The grasp's sample: the estimate is the declared x(0), R(0); returns it."""
        x0, R0 = np.asarray(self.declared.x0, dtype=float), np.asarray(self.declared.R0, dtype=float)
        self.state[S_X : S_X + 3] = x0
        self.state[S_R : S_R + 9] = R0.ravel()
        tips, jl, ja = tip_kinematics(_joints(q), *self.chain)
        self.state[S_TWIST : S_TWIST + 6] = object_twist(tips, jl, ja, _joints(qd), x0, R0, *self._known)
        self.started = True
        return x0.copy(), R0.copy()

    def advance(self, qs: np.ndarray, qds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimates (n, 3), (n, 3, 3) at the samples qs, qds (n, 13), dt apart, after the last one."""
        if not self.started:
            raise ConfigError("the observer must be started at the grasp first (start)")
        qs, qds = np.ascontiguousarray(qs, dtype=float), np.ascontiguousarray(qds, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != NQ or qds.shape != qs.shape:
            raise ConfigError(f"expected q and q_dot of shape (n, {NQ}), got {qs.shape} and {qds.shape}")
        x_out, R_out = np.empty((len(qs), 3)), np.empty((len(qs), 3, 3))
        if len(qs):
            observe_block(qs, qds, self.dt, self.state, x_out, R_out, *self.chain, *self._known)
        return x_out, R_out

    def run(self, qs: np.ndarray, qds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A whole recorded run: started at its first sample, advanced over the rest."""
        x_start, R_start = self.start(qs[0], qds[0])
        x_est, R_est = self.advance(qs[1:], qds[1:])
        return np.concatenate([x_start[None], x_est]), np.concatenate([R_start[None], R_est])


def _joints(q) -> np.ndarray:
    q = np.ascontiguousarray(q, dtype=float)
    if q.shape != (NQ,):
        raise ConfigError(f"expected {NQ} joint values, got shape {q.shape}")
    return q
