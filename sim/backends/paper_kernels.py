"""Compiled pieces of the paper backend's step (numba; its linear algebra uses SciPy's LAPACK).

Shapes: x0 (3, 3) tip centres; jl, ja (9, 13) the tips' linear and angular Jacobians stacked by
finger (rows 3j..3j+2, finger j's columns); v (19,) = (q_dot, x_dot, omega in the object frame).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from blindgrasp.control.force_observer import STATE_SIZE as FELT_SIZE
from blindgrasp.control.kinematics import FINGER_OF_JOINT, NQ, joint_frames, tips_into, tips_of_frames
from blindgrasp.control.law import P_C, control_into
from blindgrasp.control.observer import STATE_SIZE as OBSERVER_SIZE
from blindgrasp.control.rotations import cross, exp3
from blindgrasp.control.steer import COMMAND_SIZE
from blindgrasp.sim.backends.checks import STATUS_NOT_FINITE, STATUS_OK, STATUS_TIP_THROUGH
from blindgrasp.sim.backends.fingertip import TANGENTS, elastic_energy, face_geometry, normal_force, torsion_damping
from blindgrasp.sim.backends.hand_dynamics import bias as bias_q
from blindgrasp.sim.backends.hand_dynamics import energies_of_frames
from blindgrasp.sim.backends.hand_dynamics import mass_matrix as mass_matrix_q
from blindgrasp.sim.backends.kernel_args import in_roles
from blindgrasp.sim.backends.observing import observe
from blindgrasp.sim.backends.push import push_wrench_into
from blindgrasp.sim.backends.snapshot import object_energy, write_row

NV = NQ + 6


@njit(cache=True)
def contact_terms(x0, jl, ja, x, R, v, radii, half):
    """dr, normals, contact points, the rows G (d dr/dt = G v), S (relative spin about n = S v),
    the rolling constraints A (6, 19) of (1)-(7), the normal forces f (9), the torsion b_j (10).
    (Written out element by element: numba's @ on 3-vectors goes through BLAS.)"""
    dr, normals, points = face_geometry(x0, x, R, radii, half)
    G = np.zeros((3, NV))
    S = np.zeros((3, NV))
    A = np.zeros((6, NV))
    t = np.empty(3)
    for k in range(NQ):
        j = FINGER_OF_JOINT[k]
        n = normals[j]
        lever = radii[j] - dr[j]
        l0, l1, l2 = jl[3 * j, k], jl[3 * j + 1, k], jl[3 * j + 2, k]
        a0, a1, a2 = ja[3 * j, k], ja[3 * j + 1, k], ja[3 * j + 2, k]
        G[j, k] = -(n[0] * l0 + n[1] * l1 + n[2] * l2)
        S[j, k] = n[0] * a0 + n[1] * a1 + n[2] * a2
        for c in range(2):
            col = TANGENTS[j, c]
            t[0], t[1], t[2] = R[0, col], R[1, col], R[2, col]
            nt = cross(n, t)
            A[2 * j + c, k] = t[0] * l0 + t[1] * l1 + t[2] * l2 - lever * (nt[0] * a0 + nt[1] * a1 + nt[2] * a2)
    for j in range(3):
        n = normals[j]
        arm = cross(n, x - x0[j])
        for i in range(3):
            G[j, NQ + i] = n[i]
            G[j, NQ + 3 + i] = arm[0] * R[0, i] + arm[1] * R[1, i] + arm[2] * R[2, i]  # (arm^T R)_i
            S[j, NQ + 3 + i] = -(n[0] * R[0, i] + n[1] * R[1, i] + n[2] * R[2, i])
        for c in range(2):
            col = TANGENTS[j, c]
            t[0], t[1], t[2] = R[0, col], R[1, col], R[2, col]
            moment = cross(points[j] - x, t)
            for i in range(3):
                A[2 * j + c, NQ + i] = -t[i]
                A[2 * j + c, NQ + 3 + i] = -(moment[0] * R[0, i] + moment[1] * R[1, i] + moment[2] * R[2, i])
    f = normal_force(dr, _rows_times(G, v), radii)
    return dr, normals, points, G, S, A, f, torsion_damping(dr, radii)


@njit(cache=True)
def _rows_times(M, v):
    """M @ v for a small dense M."""
    out = np.zeros(M.shape[0])
    for i in range(M.shape[0]):
        total = 0.0
        for k in range(M.shape[1]):
            total += M[i, k] * v[k]
        out[i] = total
    return out


@njit(cache=True)
def _columns_times(M, v):
    """M^T @ v for a small dense M."""
    out = np.zeros(M.shape[1])
    for i in range(M.shape[0]):
        for k in range(M.shape[1]):
            out[k] += M[i, k] * v[i]
    return out


@njit(cache=True)
def cholesky(A):
    """The lower-triangular L with A = L L^T of a small symmetric positive definite A."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            total = A[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / L[j, j]
    return L


@njit(cache=True)
def cholesky_solve(L, b):
    """x with L L^T x = b (b a vector)."""
    n = L.shape[0]
    y = np.empty(n)
    for i in range(n):
        total = b[i]
        for k in range(i):
            total -= L[i, k] * y[k]
        y[i] = total / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        total = y[i]
        for k in range(i + 1, n):
            total -= L[k, i] * x[k]
        x[i] = total / L[i, i]
    return x


@njit(cache=True)
def _inverse_inertia_times(L, mass, inertia, r):
    """M^-1 r for the block-diagonal M = diag(H (13, 13) = L L^T, m I_3, I_object)."""
    out = np.empty(NV)
    out[:NQ] = cholesky_solve(L, r[:NQ])
    for i in range(3):
        out[NQ + i] = r[NQ + i] / mass
        out[NQ + 3 + i] = r[NQ + 3 + i] / inertia[i]
    return out


@njit(cache=True)
def _impulse(v, A, L, mass, inertia):
    """The M-metric projection of v onto A v = 0: v + X mu, X = M^-1 A^T, (A X) mu = -A v.
    Returns the new v and mu."""
    X = np.empty((NV, 6))
    for c in range(6):
        X[:, c] = _inverse_inertia_times(L, mass, inertia, A[c])
    K = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            total = 0.0
            for k in range(NV):
                total += A[i, k] * X[k, j]
            K[i, j] = total
    mu = cholesky_solve(cholesky(K), -_rows_times(A, v))
    return v + _rows_times(X, mu), mu


@njit(cache=True)
def paper_step(
    q,
    x,
    R,
    v,
    x0,
    jl,
    ja,
    m_q,
    h_q,
    u_explicit,
    damping,
    radii,
    half,
    mass,
    inertia,
    gravity,
    dt,
    a_prev,
    has_prev,
    push,
):
    """One semi-implicit Euler step of (11)-(15) with the rolling constraints held by an impulse.

    The joint damping -C q_dot is implicit (M + dt C); the constraint impulse puts the new
    velocity on A_pred v = 0 with A_pred = 2 A(s) - A(previous s), A extrapolated to the end of
    the step, so that the drift |A(s+) v+| stays O(dt^3). Returns q, x, R, v, lambda (the
    constraint forces) and A(s). M is block diagonal: its finger block is solved by Cholesky.
    push (6,): an external force [N] and torque [N m] on the object, world frame, at its centre."""
    dr, normals, points, G, S, A, f, b_t = contact_terms(x0, jl, ja, x, R, v, radii, half)
    w = v[NQ + 3 :].copy()
    Q = np.zeros(NV)
    gyro = cross(w, inertia * w)
    spin = _rows_times(S, v) * b_t
    normal = _columns_times(G, f)  # normal forces (9), along n_j through the tip centres
    torsion = _columns_times(S, spin)  # torsional damping (10)
    for k in range(NQ):
        Q[k] = u_explicit[k] - h_q[k]
    for i in range(3):
        Q[NQ + i] = mass * gravity[i] + push[i]
        # the torque in the object's frame, where omega is: R^T tau
        Q[NQ + 3 + i] = -gyro[i] + R[0, i] * push[3] + R[1, i] * push[4] + R[2, i] * push[5]
    for k in range(NV):
        Q[k] -= normal[k] + torsion[k]
    rhs = np.empty(NV)  # M v + dt Q
    hv = _rows_times(m_q, v[:NQ])
    for k in range(NQ):
        rhs[k] = hv[k] + dt * Q[k]
    for i in range(3):
        rhs[NQ + i] = mass * v[NQ + i] + dt * Q[NQ + i]
        rhs[NQ + 3 + i] = inertia[i] * v[NQ + 3 + i] + dt * Q[NQ + 3 + i]
    h_eff = m_q.copy()
    for k in range(NQ):
        h_eff[k, k] += dt * damping[k]
    L = cholesky(h_eff)
    v_free = _inverse_inertia_times(L, mass, inertia, rhs)
    A_pred = 2.0 * A - a_prev if has_prev else A
    v_new, mu = _impulse(v_free, A_pred, L, mass, inertia)
    q_new = q + dt * v_new[:NQ]
    x_new = x + dt * v_new[NQ : NQ + 3]
    turn = exp3(dt * v_new[NQ + 3 :])
    R_new = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            R_new[r, c] = R[r, 0] * turn[0, c] + R[r, 1] * turn[1, c] + R[r, 2] * turn[2, c]
    return q_new, x_new, R_new, v_new, mu / dt, A


@njit(cache=True)
def project_velocity(v, A, m_q, mass, inertia):
    """The M-metric projection of v onto A v = 0 (the drift correction); returns (v', |A v| before)."""
    residual = np.abs(_rows_times(A, v)).max()
    return _impulse(v, A, cholesky(m_q), mass, inertia)[0], residual


# The paper backend's state, one float64 vector (its get_state): (name, length) in order.
STATE_LAYOUT = (
    ("q", NQ),
    ("x", 3),
    ("R", 9),
    ("v", NV),
    ("lam", 6),
    ("a_prev", 6 * NV),
    ("has_prev", 1),
    ("t", 1),
    ("steps", 1),
    ("drift", 1),
    ("drift_max", 1),
    ("u_explicit", NQ),
    ("damping", NQ),
    ("observer", OBSERVER_SIZE),
    ("command", COMMAND_SIZE),
    ("felt", FELT_SIZE),
)
STATE = {}
_start = 0
for _name, _n in STATE_LAYOUT:
    STATE[_name] = (_start, _start + _n)
    _start += _n
STATE_SIZE = _start
Q0, Q1 = STATE["q"]
X0, X1 = STATE["x"]
R0, R1 = STATE["R"]
V0, V1 = STATE["v"]
L0, L1 = STATE["lam"]
A0, A1 = STATE["a_prev"]
HAS_PREV, T, STEPS, DRIFT, DRIFT_MAX = (STATE[k][0] for k in ("has_prev", "t", "steps", "drift", "drift_max"))
U0, U1 = STATE["u_explicit"]
C0, C1 = STATE["damping"]
O0, O1 = STATE["observer"]  # the blind observer's state (control/observer.py)
K0, K1 = STATE["command"]  # the targets the law is given when it steers the object (control/steer.py)
F0, F1 = STATE["felt"]  # the forces observer's state (control/force_observer.py)


@njit(cache=True)
def control(state, hand, law, target, out, squeeze):
    """The blind controller (and u_g when on) at the state's q, q_dot, given `target` (law.target or
    the steered targets) and the reflex's squeeze factor: its outputs into `out`, the torque held
    until the next evaluation into the state (u_explicit; -C q_dot is taken implicitly)."""
    hand, law, out = in_roles("hand law out", hand, law, out)
    tips_into(out.tips, state[Q0:Q1], hand)
    control_at(state, out.tips, hand, law, target, out, squeeze)


@njit(cache=True, inline="always")
def control_at(state, tips, hand, law, target, out, squeeze):
    """control() with the joint frames and tips at the state's q already computed (tips: the step
    computes them once for the drift correction, the controller and the observers)."""
    gains, terms = law.gains, law.terms
    qd = state[V0 : V0 + NQ]
    torques = control_into(
        tips,
        qd,
        law.radii,
        gains,
        target,
        terms,
        hand,
        out.work,
        out.torques,
        out.forces,
        out.frame,
        out.scalars,
        squeeze,
    )
    on = 1.0 if terms[0] else 0.0
    for k in range(NQ):
        state[C0 + k] = gains[P_C + k] * on
        state[U0 + k] = torques[0, k] + state[C0 + k] * qd[k]


@njit(cache=True)
def paper_advance(n, every, dt, state, hand, law, out, physics, push, observer):
    """n steps of the paper's model (the push of sim/backends/push.py at the present state, paper_step, the
    drift projection, the controller and the observers (sim/backends/observing.py: the forces observer
    and the blind observer, a step of observer.dt = every * dt) every `every` steps, all from the same
    q, q_dot; with the goal's mode "object" the law gets the targets in observer.command, corrected
    from the estimate: control/steer.py)
    on the state vector in place (observer.state and .command are views into it), all in one compiled
    call. Returns a status of sim/backends/checks.py: STATUS_OK, STATUS_NOT_FINITE, or
    STATUS_TIP_THROUGH + j when fingertip j went through the object."""
    hand, law, out, physics, push, observer = in_roles(
        "hand law out physics push observer", hand, law, out, physics, push, observer
    )
    parent, placement_rot, placement_pos, axis = hand.parent, hand.placement_rot, hand.placement_pos, hand.axis
    mass_q, lever, inertia_q = hand.mass, hand.lever, hand.inertia
    radii, half, mass, inertia, gravity = physics.radii, physics.half, physics.mass, physics.inertia, physics.gravity
    push_params, push_out = push.params, push.wrench
    q = state[Q0:Q1].copy()
    tips = out.tips  # the joint frames and tips at q (each step's end computes them for the next)
    x0, jl, ja = tips.x0, tips.jl, tips.ja
    tips_into(tips, q, hand)
    m_q = mass_matrix_q(q, parent, placement_rot, placement_pos, axis, mass_q, lever, inertia_q)
    for _ in range(n):
        x = state[X0:X1].copy()
        R = state[R0:R1].copy().reshape(3, 3)
        v = state[V0:V1].copy()
        h_q = bias_q(q, v[:NQ], gravity, parent, placement_rot, placement_pos, axis, mass_q, lever, inertia_q)
        a_prev = state[A0:A1].copy().reshape(6, NV)
        push_wrench_into(push_params, x, R, v[NQ : NQ + 3], v[NQ + 3 : NV], push_out, push.turn, push.angle)
        q, x, R, v, lam, a_now = paper_step(
            q,
            x,
            R,
            v,
            x0,
            jl,
            ja,
            m_q,
            h_q,
            state[U0:U1].copy(),
            state[C0:C1].copy(),
            radii,
            half,
            mass,
            inertia,
            gravity,
            dt,
            a_prev,
            state[HAS_PREV] > 0.5,
            push_out,
        )
        # Drift correction at the new configuration (its tips and mass matrix serve the next step).
        tips_into(tips, q, hand)
        m_q = mass_matrix_q(q, parent, placement_rot, placement_pos, axis, mass_q, lever, inertia_q)
        A = contact_terms(x0, jl, ja, x, R, v, radii, half)[5]
        v, drift = project_velocity(v, A, m_q, mass, inertia)
        state[Q0:Q1] = q
        state[X0:X1] = x
        state[R0:R1] = R.ravel()
        state[V0:V1] = v
        state[L0:L1] = lam
        state[A0:A1] = a_now.ravel()
        state[HAS_PREV] = 1.0
        state[T] += dt
        state[STEPS] += 1.0
        state[DRIFT] = drift
        state[DRIFT_MAX] = max(state[DRIFT_MAX], drift)
        if int(state[STEPS]) % every == 0:  # u_explicit: the torque held (the law replaces it after)
            given, squeeze = observe(tips, state[V0 : V0 + NQ], state[U0:U1], hand, law, observer)
            control_at(state, tips, hand, law, given, out, squeeze)
    for i in range(NV):
        if not np.isfinite(state[V0 + i]):
            return STATUS_NOT_FINITE
    for i in range(NQ):
        if not np.isfinite(state[Q0 + i]):
            return STATUS_NOT_FINITE
    dr = face_geometry(x0, state[X0:X1].copy(), state[R0:R1].copy().reshape(3, 3), radii, half)[0]
    for j in range(3):
        if dr[j] >= radii[j]:
            return STATUS_TIP_THROUGH + j
    return STATUS_OK


@njit(cache=True)
def paper_sample(row, state, hand, law, out, physics, push):
    """One flat sample row (sim.backend.ROW) of the present state: the truth, the controller's last
    outputs (with law.target, the set-point's), the energy (kinetic + k_f|dr|^3/3 + the controller's
    potentials + gravity's)."""
    hand, law, out, physics, push = in_roles("hand law out physics push", hand, law, out, physics, push)
    parent, axis, mass_q, lever, inertia_q = hand.parent, hand.axis, hand.mass, hand.lever, hand.inertia
    radii, half, gravity = physics.radii, physics.half, physics.gravity
    q = state[Q0:Q1].copy()
    x = state[X0:X1].copy()
    R = state[R0:R1].copy().reshape(3, 3)
    v = state[V0:V1].copy()
    rot, pos = joint_frames(q, parent, hand.placement_rot, hand.placement_pos, axis)  # one pass for tips and energies
    x0, jl, ja = tips_of_frames(rot, pos, parent, axis, hand.tip_joint, hand.tip_pos)
    dr, normals, points, G, S, A, f, b_t = contact_terms(x0, jl, ja, x, R, v, radii, half)
    qd = v[:NQ].copy()
    kinetic, potential_g = energies_of_frames(rot, pos, qd, gravity, parent, axis, mass_q, lever, inertia_q)
    w_body = v[NQ + 3 : NQ + 6].copy()
    kinetic, potential_g = object_energy(
        kinetic, potential_g, x, v[NQ : NQ + 3].copy(), w_body, physics.mass, physics.inertia, gravity
    )
    residual = np.abs(_rows_times(A, v)).max()
    in_contact = np.zeros(3)
    f_true = np.empty((3, 3))  # on the tip, in the face's axes: f_j along n_j, the multipliers along the tangents
    for i in range(3):
        in_contact[i] = 1.0 if f[i] > 0.0 else 0.0
        f_true[i, 0] = f[i]
        f_true[i, 1], f_true[i, 2] = state[L0 + 2 * i], state[L0 + 2 * i + 1]
    energy = kinetic + elastic_energy(dr, True) + out.scalars[0] + potential_g
    write_row(
        row,
        state[T],
        q,
        qd,
        out.torques,
        out.forces,
        x0,
        out.frame,
        law.target,
        x,
        R,
        v[NQ : NQ + 3].copy(),
        w_body,
        f,
        dr,
        in_contact,
        np.zeros(3),
        points,
        normals,
        energy,
        residual,
        state[L0:L1].copy(),
        push.wrench,
        state[O0:O1],
        f_true,
        state[F0:F1],
    )


@njit(cache=True)
def paper_record(per_sample, every, dt, rows, state, hand, law, out, physics, push, observer):
    """A sample row into each of rows after per_sample steps (paper_advance). Returns (the rows
    written, the status of paper_advance that stopped it: 0 if none did)."""
    hand, law, out, physics, push, observer = in_roles(
        "hand law out physics push observer", hand, law, out, physics, push, observer
    )
    n_samples = rows.shape[0]
    for i in range(n_samples):
        status = paper_advance(per_sample, every, dt, state, hand, law, out, physics, push, observer)
        if status != 0:
            return i, status
        paper_sample(rows[i], state, hand, law, out, physics, push)
    return n_samples, 0
