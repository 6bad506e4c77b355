"""Compiled pieces of the paper backend's step (numba; its linear algebra uses SciPy's LAPACK).

Shapes: x0 (3, 3) tip centres; jl, ja (9, 13) the tips' linear and angular Jacobians stacked by
finger (rows 3j..3j+2, finger j's columns); v (19,) = (q_dot, x_dot, omega in the object frame).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from control.kinematics import FINGER_OF_JOINT, NQ
from control.rotations import cross, exp3
from sim.fingertip import TANGENTS, face_geometry, normal_force, torsion_damping

NV = NQ + 6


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
            nt = cross(n, t)
            A[2 * j + c, k] = (t[0] * jlk[0] + t[1] * jlk[1] + t[2] * jlk[2]
                               - lever * (nt[0] * jak[0] + nt[1] * jak[1] + nt[2] * jak[2]))  # fmt: skip
    for j in range(3):
        n = normals[j]
        arm = cross(n, x - x0[j]) @ R
        n_body = n @ R
        for i in range(3):
            G[j, NQ + i] = n[i]
            G[j, NQ + 3 + i] = arm[i]
            S[j, NQ + 3 + i] = -n_body[i]
        for c in range(2):
            t = R[:, TANGENTS[j, c]].copy()
            moment = cross(points[j] - x, t) @ R
            for i in range(3):
                A[2 * j + c, NQ + i] = -t[i]
                A[2 * j + c, NQ + 3 + i] = -moment[i]
    f = normal_force(dr, G @ v, radii)
    return dr, normals, points, G, S, A, f, torsion_damping(dr, radii)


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
def paper_step(q, x, R, v, x0, jl, ja, m_q, h_q, u_explicit, damping, radii, half, mass, inertia, gravity,
               dt, a_prev, has_prev):  # fmt: skip
    """One semi-implicit Euler step of (11)-(15) with the rolling constraints held by an impulse.

    The joint damping -C q_dot is implicit (M + dt C); the constraint impulse puts the new
    velocity on A_pred v = 0 with A_pred = 2 A(s) - A(previous s), A extrapolated to the end of
    the step, so that the drift |A(s+) v+| stays O(dt^3). Returns q, x, R, v, lambda (the
    constraint forces) and A(s)."""
    dr, normals, points, G, S, A, f, b_t = contact_terms(x0, jl, ja, x, R, v, radii, half)
    M = mass_matrix(m_q, mass, inertia)
    w = v[NQ + 3 :].copy()
    bias = np.zeros(NV)
    bias[:NQ] = h_q
    bias[NQ + 3 :] = cross(w, inertia * w)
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
    R_new = R @ exp3(dt * v_new[NQ + 3 :])
    return q_new, x_new, R_new, v_new, mu / dt, A


@njit(cache=True)
def project_velocity(v, A, m_q, mass, inertia):
    """The M-metric projection of v onto A v = 0 (the drift correction); returns (v', |A v| before)."""
    residual = np.abs(A @ v).max()
    M = mass_matrix(m_q, mass, inertia)
    m_inv_at = np.linalg.solve(M, np.ascontiguousarray(A.T))
    mu = -np.linalg.solve(A @ m_inv_at, A @ v)
    return v + m_inv_at @ mu, residual
