"""Compiled pieces of the paper backend's step (numba; its linear algebra uses SciPy's LAPACK).

Shapes: x0 (3, 3) tip centres; jl, ja (9, 13) the tips' linear and angular Jacobians stacked by
finger (rows 3j..3j+2, finger j's columns); v (19,) = (q_dot, x_dot, omega in the object frame).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from control.kinematics import FINGER_OF_JOINT
from sim.backend import face_geometry

NQ = 13
NV = NQ + 6
K_F = 3.0e4  # N/m^2 (9)
B_F_SCALE = 1000.0 * np.pi  # b_f = 1000 pi (2 r dr - dr^2) / (2 r)   (9)
B_T_SCALE = 10.0 * np.pi  # b_j = 10 pi (2 r dr - dr^2)               (10)
TANGENTS = np.array([[1, 2], [0, 2], [0, 2]])  # object-frame tangent axes of each finger's face


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def contact_terms(x0, jl, ja, x, R, v, radii, half):
    """dr, normals, contact points, the rows G (d dr/dt = G v), S (relative spin about n = S v),
    the rolling constraints A (6, 19) of (1)-(7), the normal forces f (9), the torsion b_j (10)."""
    dr, normals, points = face_geometry(x0, x, R, radii, half)
    G = np.zeros((3, NV))
    S = np.zeros((3, NV))
    A = np.zeros((6, NV))
    for k in range(NQ):
        j = FINGER_OF_JOINT[k]
        n = normals[j]
        lever = radii[j] - dr[j]
        jlk = jl[3 * j : 3 * j + 3, k].copy()
        jak = ja[3 * j : 3 * j + 3, k].copy()
        G[j, k] = -(n[0] * jlk[0] + n[1] * jlk[1] + n[2] * jlk[2])
        S[j, k] = n[0] * jak[0] + n[1] * jak[1] + n[2] * jak[2]
        for c in range(2):
            t = R[:, TANGENTS[j, c]].copy()
            nt = _cross(n, t)
            A[2 * j + c, k] = (t[0] * jlk[0] + t[1] * jlk[1] + t[2] * jlk[2]
                               - lever * (nt[0] * jak[0] + nt[1] * jak[1] + nt[2] * jak[2]))  # fmt: skip
    for j in range(3):
        n = normals[j]
        arm = _cross(n, x - x0[j]) @ R
        n_body = n @ R
        for i in range(3):
            G[j, NQ + i] = n[i]
            G[j, NQ + 3 + i] = arm[i]
            S[j, NQ + 3 + i] = -n_body[i]
        for c in range(2):
            t = R[:, TANGENTS[j, c]].copy()
            moment = _cross(points[j] - x, t) @ R
            for i in range(3):
                A[2 * j + c, NQ + i] = -t[i]
                A[2 * j + c, NQ + 3 + i] = -moment[i]
    dr_dot = G @ v
    area = np.maximum(2.0 * radii * dr - dr * dr, 0.0)  # / pi: the contact area
    f = K_F * dr * np.abs(dr) + B_F_SCALE * area / (2.0 * radii) * dr_dot
    b_t = B_T_SCALE * area
    return dr, normals, points, G, S, A, f, b_t


@njit(cache=True)
def mass_matrix(m_q, mass, inertia):
    """M = diag(H (13, 13), m I_3, I_object): the generalised inertia for v."""
    M = np.zeros((NV, NV))
    M[:NQ, :NQ] = m_q
    for i in range(3):
        M[NQ + i, NQ + i] = mass
        M[NQ + 3 + i, NQ + 3 + i] = inertia[i]
    return M


@njit(cache=True)
def _exp3(w):
    """Rotation matrix exp([w]x) (Rodrigues)."""
    th = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / (th * th) * (K @ K)


@njit(cache=True)
def paper_step(q, x, R, v, x0, jl, ja, m_q, h_q, u_explicit, damping, radii, half, mass, inertia, gravity,
               dt, a_prev, has_prev):  # fmt: skip
    """One semi-implicit Euler step of (11)-(15) with the rolling constraints held by an impulse.

    The joint damping -C q_dot is implicit (M + dt C); the constraint impulse puts the new
    velocity on A_pred v = 0 with A_pred = 2 A(s) - A(previous s), A extrapolated to the end of
    the step, so that the drift |A(s+) v+| stays O(dt^3). Returns q, x, R, v, lambda (the
    constraint forces), A(s) and the residual |A(s) v| of the state the step started from."""
    dr, normals, points, G, S, A, f, b_t = contact_terms(x0, jl, ja, x, R, v, radii, half)
    residual = np.abs(A @ v).max()
    M = mass_matrix(m_q, mass, inertia)
    w = v[NQ + 3 :].copy()
    bias = np.zeros(NV)
    bias[:NQ] = h_q
    bias[NQ + 3 :] = _cross(w, inertia * w)
    Q = -bias
    Q[:NQ] += u_explicit
    Q[NQ : NQ + 3] += mass * gravity
    Q -= G.T @ f  # normal forces (9), along n_j through the tip centres
    Q -= S.T @ (b_t * (S @ v))  # torsional damping (10)
    M_eff = M.copy()
    for k in range(NQ):
        M_eff[k, k] += dt * damping[k]
    v_free = np.linalg.solve(M_eff, M @ v + dt * Q)
    A_pred = 2.0 * A - a_prev if has_prev else A
    m_inv_at = np.linalg.solve(M_eff, np.ascontiguousarray(A_pred.T))  # (19, 6)
    mu = -np.linalg.solve(A_pred @ m_inv_at, A_pred @ v_free)
    v_new = v_free + m_inv_at @ mu
    q_new = q + dt * v_new[:NQ]
    x_new = x + dt * v_new[NQ : NQ + 3]
    R_new = R @ _exp3(dt * v_new[NQ + 3 :])
    return q_new, x_new, R_new, v_new, mu / dt, A, residual


@njit(cache=True)
def project_velocity(v, A, m_q, mass, inertia):
    """The M-metric projection of v onto A v = 0 (the drift correction); returns (v', |A v| before)."""
    residual = np.abs(A @ v).max()
    M = mass_matrix(m_q, mass, inertia)
    m_inv_at = np.linalg.solve(M, np.ascontiguousarray(A.T))
    mu = -np.linalg.solve(A @ m_inv_at, A @ v)
    return v + m_inv_at @ mu, residual
