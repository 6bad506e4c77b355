"""The blind observer: the object's pose estimated from q and q_dot alone, by the rolling constraints (1)-(7).

Inputs are only what the controller is given (q, q_dot, its model of the hand) and declared
knowledge of the object (`Declared`): the fingertip radii, the faces the fingers touch (their
object axes, signs and tangents), the object's half-extents (from assets/hand.xml), where the
contact's no-slip point sits (`contact_depth`) and the pose x(0), R(0) at the grasp.

With v, w the object's linear and angular velocity (world frame), for each tangent t of face j:

    t . v + ((p_j - x) x t) . w = t . J_0j q_dot - rho_j (n_j x t) . J_Omega_j q_dot       (1)-(7)
    n_j = R nbar_j,  Delta r_j = r_j + h_j - n_j . (x_0j - x)                              (8)
    rho_j = r_j - contact_depth Delta r_j,  p_j = x_0j - rho_j n_j

six rows in (v, w), solved by least squares (solve_rows: the normal equations when they are well
conditioned, as at every grasp; LAPACK's with the cut-off RCOND when the rows lose rank, the
faces edge-on), integrated with Heun's rule: x += v dt, R <- exp([w] dt) R. contact_depth is 1 on
the paper's model (no slip at the deformed surface) and 1/2 on MuJoCo's, whose contact point lies
halfway into the penetration (docs/derivations.md, The observer). The torsion about n_j (10)
does not move the contact point and does not enter.

Slip breaks the rows. While the forces observer (control/force_observer.py) says a finger slips
or has lost its contact, slip_twist keeps only the rows that still hold and fills the rest from
the object's Euler equation with the estimated contact forces (the object's inertia is declared
too): docs/derivations.md, The forces observer.

observer_step is one step of it on a state vector (STATE_SIZE): both backends' compiled kernels
call it every control step, from the q, q_dot the controller sees (its state is part of the
backend's, so a restored state goes on bit for bit), and `BlindObserver` runs the same step over
recorded samples at a fixed dt.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.kinematics import NQ, HandKinematics, tip_kinematics
from blindgrasp.control.rotations import turned_into

RCOND = 1e-6  # singular values below this fraction of the largest are dropped (least squares)
NE_WEIGHT = 1e-3  # slip_twist: the weight of Euler's rows against the rolling rows' (unit columns)
# solve_rows takes the normal equations (columns scaled to unit length: eigenvalues <= 6) when
# their determinant is at least this: then the smallest eigenvalue is >= WELL_CONDITIONED / 6^5
# = 1e-6 and the rows' condition number <= 2.4e3 (their error <= 6e6 machine epsilons).
WELL_CONDITIONED = 6.0**5 * 1e-6
# The observer's state vector: x (3), R (9, row-major), the twist (v, w) at the last sample (6),
# and 1.0 once started at the grasp (0.0 before: the estimate is NaN).
S_X, S_R, S_TWIST, S_STARTED, STATE_SIZE = 0, 3, 12, 18, 19
NONE_SLIP = np.zeros(3)  # observer_step's codes when no contact is known to slip (every one holds)
NO_FORCES = np.zeros((3, 3))  # ... and its forces then (not read)


class Known(NamedTuple):
    """The declared knowledge each step needs (Declared without the grasp pose): one argument of
    the compiled kernels."""

    radii: np.ndarray  # (3,) r_j [m]
    half: np.ndarray  # (3,) the object's half-extents [m]
    face_axis: np.ndarray  # (3,) int64
    face_sign: np.ndarray  # (3,) float +-1
    tangents: np.ndarray  # (3, 2) int64
    depth: float  # contact_depth
    inertia: np.ndarray  # (3,) the object's inertia diagonal in its own frame [kg m^2] (slip_twist)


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
    inertia: np.ndarray  # (3,) its inertia diagonal in its own frame [kg m^2] (only while a finger slips)

    def known(self) -> Known:
        """The fields a step needs, as the compiled kernels take them."""
        return Known(
            np.asarray(self.radii, dtype=float),
            np.asarray(self.half_size, dtype=float),
            np.asarray(self.face_axis, dtype=np.int64),
            np.asarray(self.face_sign, dtype=float),
            np.asarray(self.tangents, dtype=np.int64),
            float(self.contact_depth),
            np.asarray(self.inertia, dtype=float),
        )


class ObserverWork(NamedTuple):
    """The scratch of observer_step (new_observer_work), as the compiled kernels keep it: written
    before it is read in each step, never state (the state is the STATE_SIZE vector)."""

    x: np.ndarray  # (3,) the predicted pose, then the corrected one (Heun's rule)
    R: np.ndarray  # (3, 3)
    twist: np.ndarray  # (6,) the twist at the predicted pose
    mean: np.ndarray  # (6,) Heun's mean of the two twists
    turn: np.ndarray  # (3, 3) turned_into's scratch
    A: np.ndarray  # (6, 6) the rolling rows (rolling_rows_into)
    b: np.ndarray  # (6,)
    scale: np.ndarray  # (6,) solve_rows_into's column scales (and slip_twist_into's)
    L: np.ndarray  # (6, 6) solve_rows_into's Cholesky factor
    g: np.ndarray  # (6,) and its right-hand side
    M: np.ndarray  # (9, 6) slip_twist_into's rows
    y: np.ndarray  # (9,)
    body: np.ndarray  # (2, 3) slip_twist_into's w and torque in the object's frame


def new_observer_work() -> ObserverWork:
    return _new_work()


@njit(cache=True)
def _new_work() -> ObserverWork:
    """A new ObserverWork (compiled: the allocating forms make theirs)."""
    return ObserverWork(
        np.zeros(3),
        np.zeros((3, 3)),
        np.zeros(6),
        np.zeros(6),
        np.zeros((3, 3)),
        np.zeros((6, 6)),
        np.zeros(6),
        np.zeros(6),
        np.zeros((6, 6)),
        np.zeros(6),
        np.zeros((9, 6)),
        np.zeros(9),
        np.zeros((2, 3)),
    )


@njit(cache=True, inline="always")
def contact_radius(x0, j, x, R, radii, half, face_axis, face_sign, depth):
    """Finger j's face normal n_j = R nbar_j (three floats) and rho_j = r_j - depth Delta r_j (8)
    at the pose (x, R): the contact point p_j = x_0j - rho_j n_j of the rows (and of the forces
    observer, control/force_observer.py)."""
    axis = face_axis[j]
    s = face_sign[j]
    n0, n1, n2 = R[0, axis] * s, R[1, axis] * s, R[2, axis] * s
    gap = n0 * (x0[j, 0] - x[0]) + n1 * (x0[j, 1] - x[1]) + n2 * (x0[j, 2] - x[2])
    return n0, n1, n2, radii[j] - depth * (radii[j] + half[axis] - gap)


@njit(cache=True)
def rolling_rows(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """A (6, 6) and b (6,) with A (v, w) = b: the rolling constraints (1)-(7) of the three contacts
    at the pose (x, R) (rolling_rows_into, with its arrays made here)."""
    A = np.empty((6, 6))
    b = np.empty(6)
    rolling_rows_into(A, b, x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth)
    return A, b


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def rolling_rows_into(A, b, x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """The rolling rows into A (6, 6) and b (6,): rows 2j, 2j + 1 finger j's two tangents; v, w world
    frame. (Written out element by element, into arrays given: this runs every control step inside
    the physics kernels.)"""
    for j in range(3):
        n0, n1, n2, rho = contact_radius(x0, j, x, R, radii, half, face_axis, face_sign, depth)
        a0 = x0[j, 0] - rho * n0 - x[0]  # p_j - x
        a1 = x0[j, 1] - rho * n1 - x[1]
        a2 = x0[j, 2] - rho * n2 - x[2]
        v0 = v1 = v2 = w0 = w1 = w2 = 0.0  # the tip's linear and angular velocity
        for k in range(qd.shape[0]):
            v0 += jl[3 * j, k] * qd[k]
            v1 += jl[3 * j + 1, k] * qd[k]
            v2 += jl[3 * j + 2, k] * qd[k]
            w0 += ja[3 * j, k] * qd[k]
            w1 += ja[3 * j + 1, k] * qd[k]
            w2 += ja[3 * j + 2, k] * qd[k]
        for c in range(2):
            col = tangents[j, c]
            t0, t1, t2 = R[0, col], R[1, col], R[2, col]
            row = 2 * j + c
            A[row, 0], A[row, 1], A[row, 2] = t0, t1, t2
            A[row, 3] = a1 * t2 - a2 * t1  # (p_j - x) x t
            A[row, 4] = a2 * t0 - a0 * t2
            A[row, 5] = a0 * t1 - a1 * t0
            nt0, nt1, nt2 = n1 * t2 - n2 * t1, n2 * t0 - n0 * t2, n0 * t1 - n1 * t0  # n_j x t
            b[row] = t0 * v0 + t1 * v1 + t2 * v2 - rho * (nt0 * w0 + nt1 * w1 + nt2 * w2)


@njit(cache=True)
def solve_rows(A, b):
    """The least-squares (v, w) of A (v, w) = b (6 x 6) (solve_rows_into, with its arrays made here)."""
    out = np.empty(6)
    solve_rows_into(out, np.empty(A.shape[1]), np.empty((A.shape[1], A.shape[1])), np.empty(A.shape[1]), A, b)
    return out


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def solve_rows_into(out, scale, L, g, A, b):
    """The least-squares (v, w) of A (v, w) = b (6 x 6) into out (6,) (scale (6,), L (6, 6), g (6,)
    its scratch). Well conditioned (always, at a grasp: the equilibrated normal matrix has det ~0.27,
    smallest eigenvalue ~0.18 on paper-steps) it is the normal equations with A's columns scaled to
    unit length, by Cholesky, without a new array; below WELL_CONDITIONED it is LAPACK's least
    squares with the cut-off RCOND (ten times the cost)."""
    n = A.shape[1]
    for c in range(n):
        total = 0.0
        for r in range(A.shape[0]):
            total += A[r, c] * A[r, c]
        if total <= 0.0:
            out[:] = np.linalg.lstsq(A, b, RCOND)[0]
            return
        scale[c] = 1.0 / np.sqrt(total)
    for i in range(n):
        total = 0.0
        for r in range(A.shape[0]):
            total += A[r, i] * b[r]
        g[i] = total * scale[i]
        for k in range(i + 1):
            total = 0.0
            for r in range(A.shape[0]):
                total += A[r, i] * A[r, k]
            L[i, k] = total * scale[i] * scale[k]
    det = 1.0
    for j in range(n):  # Cholesky in place (lower triangle); det = the product of the pivots
        d = L[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if d <= 0.0:
            out[:] = np.linalg.lstsq(A, b, RCOND)[0]
            return
        det *= d
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            total = L[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / L[j, j]
    if det < WELL_CONDITIONED:
        out[:] = np.linalg.lstsq(A, b, RCOND)[0]
        return
    for i in range(n):  # L y = g, then L^T z = y; (v, w) = scale z
        total = g[i]
        for k in range(i):
            total -= L[i, k] * g[k]
        g[i] = total / L[i, i]
    for i in range(n - 1, -1, -1):
        total = g[i]
        for k in range(i + 1, n):
            total -= L[k, i] * g[k]
        g[i] = total / L[i, i]
    for i in range(n):
        out[i] = g[i] * scale[i]


@njit(cache=True)
def object_twist(x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """(v, w) (6,) that satisfy the six rolling rows at the pose (x, R), least squares."""
    out = np.empty(6)
    object_twist_into(out, _new_work(), x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth)
    return out


@njit(cache=True, inline="always")  # inlined: a call layer costs 0.2 us a step
def object_twist_into(out, work, x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth):
    """object_twist into out (6,) (work an ObserverWork)."""
    rolling_rows_into(work.A, work.b, x0, jl, ja, qd, x, R, radii, half, face_axis, face_sign, tangents, depth)
    solve_rows_into(out, work.scale, work.L, work.g, work.A, work.b)


@njit(cache=True)
def slip_twist(x0, jl, ja, qd, x, R, known, codes, forces, twist, dt):
    """(v, w) (6,) while some finger's contact is not trusted (slip_twist_into, with its arrays made here)."""
    out = np.empty(6)
    slip_twist_into(out, _new_work(), x0, jl, ja, qd, x, R, known, codes, forces, twist, dt)
    return out


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def slip_twist_into(out, work, x0, jl, ja, qd, x, R, known, codes, forces, twist, dt):
    """(v, w) into out (6,) (work an ObserverWork) while some finger's contact is not trusted (codes:
    0 holds, 1 slips, 2 lost, from control/force_observer.py; forces (3, 3) its estimated contact
    forces on the tips, world frame).

    A sliding tip slides along its friction force, so of a slipping finger's two rows the one across
    its estimated tangential force still holds (the tip's velocity there is the object's) and the
    one along it is dropped; a lost finger's rows are dropped. What the rows left do not fix comes
    from Euler's equation of the object with the estimated forces at the contact points,

        w_pred = w + dt I_w^-1 (sum_j (p_j - x) x (-F_j) - w x I_w w),    I_w = R diag(inertia) R^T

    as three rows w = w_pred of weight NE_WEIGHT (the columns scaled to unit length): they fill the
    rows' null space and barely move the rest. Its one assumption: nothing else turns the object
    about its centre of mass (gravity does not; a push through the centre does not). The object's
    Newton equation is not used: a push the controller cannot see would be in it. (Its least squares
    is LAPACK's: that alone makes arrays, and only while a contact is not trusted.)"""
    A, b, M, y = work.A, work.b, work.M, work.y
    rolling_rows_into(
        A,
        b,
        x0,
        jl,
        ja,
        qd,
        x,
        R,
        known.radii,
        known.half,
        known.face_axis,
        known.face_sign,
        known.tangents,
        known.depth,
    )
    M[:, :] = 0.0
    y[:] = 0.0
    m = 0
    t0 = t1 = t2 = 0.0  # the estimated contact forces' torque on the object about x
    for j in range(3):
        n0, n1, n2, rho = contact_radius(
            x0, j, x, R, known.radii, known.half, known.face_axis, known.face_sign, known.depth
        )
        a0, a1, a2 = x0[j, 0] - rho * n0 - x[0], x0[j, 1] - rho * n1 - x[1], x0[j, 2] - rho * n2 - x[2]
        F0, F1, F2 = -forces[j, 0], -forces[j, 1], -forces[j, 2]
        if np.isfinite(F0) and np.isfinite(F1) and np.isfinite(F2):
            t0 += a1 * F2 - a2 * F1
            t1 += a2 * F0 - a0 * F2
            t2 += a0 * F1 - a1 * F0
        code = codes[j]
        if code == 0.0:
            for c in range(2):
                M[m] = A[2 * j + c]
                y[m] = b[2 * j + c]
                m += 1
        elif code == 1.0:
            u, w_ = known.tangents[j, 0], known.tangents[j, 1]
            f1 = R[0, u] * forces[j, 0] + R[1, u] * forces[j, 1] + R[2, u] * forces[j, 2]
            f2 = R[0, w_] * forces[j, 0] + R[1, w_] * forces[j, 1] + R[2, w_] * forces[j, 2]
            norm = np.sqrt(f1 * f1 + f2 * f2)
            if norm > 0.0:  # the row across (f1, f2) in the face's tangents
                for c in range(6):
                    M[m, c] = (-f2 * A[2 * j, c] + f1 * A[2 * j + 1, c]) / norm
                y[m] = (-f2 * b[2 * j] + f1 * b[2 * j + 1]) / norm
                m += 1
    scale = work.scale
    scale[:] = 1.0
    for c in range(6):
        total = 0.0
        for r in range(m):
            total += M[r, c] * M[r, c]
        if total > 0.0:
            scale[c] = 1.0 / np.sqrt(total)
    for r in range(m):
        for c in range(6):
            M[r, c] *= scale[c]
    w = twist[3:6]
    wb = work.body[0]  # in the object's frame: w_b, then its predicted rate
    tb = work.body[1]
    for i in range(3):
        wb[i] = R[0, i] * w[0] + R[1, i] * w[1] + R[2, i] * w[2]
        tb[i] = R[0, i] * t0 + R[1, i] * t1 + R[2, i] * t2
    inertia = known.inertia
    lb0, lb1, lb2 = inertia[0] * wb[0], inertia[1] * wb[1], inertia[2] * wb[2]
    d0 = (tb[0] - (wb[1] * lb2 - wb[2] * lb1)) / inertia[0]
    d1 = (tb[1] - (wb[2] * lb0 - wb[0] * lb2)) / inertia[1]
    d2 = (tb[2] - (wb[0] * lb1 - wb[1] * lb0)) / inertia[2]
    for i in range(3):
        w_pred = w[i] + dt * (R[i, 0] * d0 + R[i, 1] * d1 + R[i, 2] * d2)
        M[m, 3 + i] = NE_WEIGHT
        y[m] = NE_WEIGHT * w_pred / scale[3 + i]
        m += 1
    finite = True  # a state gone bad: the run's checks say so
    for r in range(m):
        finite = finite and np.isfinite(y[r])
        for c in range(6):
            finite = finite and np.isfinite(M[r, c])
    if not finite:
        out[:] = np.nan
        return
    solution = np.linalg.lstsq(M[:m], y[:m], RCOND)[0]
    for i in range(6):
        out[i] = solution[i] * scale[i]


@njit(cache=True, inline="always")  # inlined: a call layer costs 0.2 us a step
def _twist_into(out, work, x0, jl, ja, qd, x, R, known, codes, forces, twist, dt):
    """The twist at the pose (x, R) into out (6,): the six rows when every contact holds, else slip_twist."""
    if codes[0] == 0.0 and codes[1] == 0.0 and codes[2] == 0.0:
        object_twist_into(
            out,
            work,
            x0,
            jl,
            ja,
            qd,
            x,
            R,
            known.radii,
            known.half,
            known.face_axis,
            known.face_sign,
            known.tangents,
            known.depth,
        )
    else:
        slip_twist_into(out, work, x0, jl, ja, qd, x, R, known, codes, forces, twist, dt)


@njit(cache=True, inline="always")
def _moved_into(x_new, R_new, turn, x, R, twist, dt):
    """The pose (x, R) moved by the twist (v, w) for dt, into x_new, R_new: x + v dt, exp([w] dt) R."""
    for i in range(3):
        x_new[i] = x[i] + twist[i] * dt
    turned_into(R_new, turn, twist[3] * dt, twist[4] * dt, twist[5] * dt, R)


@njit(cache=True)
def observer_start(state, x0, jl, ja, qd, x_grasp, R_grasp, known):
    """The grasp: the estimate is the declared x(0), R(0) (state in place, STATE_SIZE)."""
    for i in range(3):
        state[S_X + i] = x_grasp[i]
        for k in range(3):
            state[S_R + 3 * i + k] = R_grasp[i, k]
    _twist_into(
        state[S_TWIST : S_TWIST + 6],
        _new_work(),
        x0,
        jl,
        ja,
        qd,
        x_grasp,
        R_grasp,
        known,
        NONE_SLIP,
        NO_FORCES,
        np.zeros(6),
        0.0,
    )
    state[S_STARTED] = 1.0


@njit(cache=True, inline="always")  # inlined: a call layer costs 0.2 us a step
def observer_step(state, work, x0, jl, ja, qd, dt, known, codes, forces):
    """One step of dt to the joint sample q, q_dot (x0, jl, ja the tips at q; work an ObserverWork,
    its scratch): Heun's rule, the twist at the last sample predicts the pose, the twist there
    corrects it, and is kept for the next step (predict-evaluate-correct: one solve of the rows a
    step; evaluating again at the corrected pose, a second solve, moves the estimate by O(dt^2) a
    step and doubled the cost). codes (3,) and forces (3, 3): each contact's code and estimated
    force (control/force_observer.py; NONE_SLIP and NO_FORCES without it): the twist is
    slip_twist's while a code is not 0. Nothing before the start; no new array while every contact
    holds (it runs every control step in the kernels)."""
    if state[S_STARTED] < 0.5:
        return
    x = state[S_X : S_X + 3]  # the last sample's pose and twist: read here, written at the end
    R = state[S_R : S_R + 9].reshape(3, 3)
    twist = state[S_TWIST : S_TWIST + 6]
    x_p, R_p, twist_p, mean = work.x, work.R, work.twist, work.mean
    _moved_into(x_p, R_p, work.turn, x, R, twist, dt)
    _twist_into(twist_p, work, x0, jl, ja, qd, x_p, R_p, known, codes, forces, twist, dt)
    for i in range(6):
        mean[i] = 0.5 * (twist[i] + twist_p[i])
    _moved_into(x_p, R_p, work.turn, x, R, mean, dt)  # the corrected pose (the predicted one is done with)
    for i in range(3):  # (PEC: the twist at the predicted pose is kept, one solve a step)
        state[S_X + i] = x_p[i]
        for k in range(3):
            state[S_R + 3 * i + k] = R_p[i, k]
    for i in range(6):
        state[S_TWIST + i] = twist_p[i]


@njit(cache=True, inline="always")
def estimate_into(row, at, state):
    """The estimate x (3), R (9, row-major) into row[at : at + 12]; NaN before the start."""
    started = state[S_STARTED] > 0.5
    for i in range(12):
        row[at + i] = state[S_X + i] if started else np.nan


@njit(cache=True)
def observe_block(
    qs, qds, dt, state, x_out, R_out, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos, known
):
    """Advance the observer's state over samples qs, qds (n, 13), dt apart, the first of them dt after
    the state's sample (observer_step each); the estimates into x_out (n, 3), R_out (n, 3, 3)."""
    work = _new_work()
    for k in range(qs.shape[0]):
        q = qs[k].copy()
        qd = qds[k].copy()
        x0, jl, ja = tip_kinematics(q, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos)
        observer_step(state, work, x0, jl, ja, qd, dt, known, NONE_SLIP, NO_FORCES)
        for i in range(3):
            x_out[k, i] = state[S_X + i]
            for c in range(3):
                R_out[k, i, c] = state[S_R + 3 * i + c]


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
        self.known = declared.known()
        self.state = np.zeros(STATE_SIZE)

    @property
    def started(self) -> bool:
        return bool(self.state[S_STARTED] > 0.5)

    def start(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The grasp's sample: the estimate is the declared x(0), R(0); returns it."""
        x0, R0 = np.asarray(self.declared.x0, dtype=float), np.asarray(self.declared.R0, dtype=float)
        tips, jl, ja = tip_kinematics(_joints(q), *self.chain)
        observer_start(self.state, tips, jl, ja, _joints(qd), x0, R0, self.known)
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
            observe_block(qs, qds, self.dt, self.state, x_out, R_out, *self.chain, self.known)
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
