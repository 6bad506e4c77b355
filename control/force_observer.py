"""Feeling without sensors: each fingertip's contact force from q, q_dot, the commanded torque u and
the hand's own model, the friction cone's use, a slip flag, and the squeeze reflex.

The generalized-momentum observer (De Luca, Albu-Schaeffer, Haddadin, Hirzinger, IROS 2006) on
the hand's equation of motion M(q) q_ddot + C(q, q_dot) q_dot + g(q) = u + tau_c:

    p = M(q) q_dot,   r = K_O (p - p(0) - int_0^t (u + C^T q_dot - g + r) ds)          (F1)

gives r_dot = K_O (tau_c - r): the contacts' joint torque tau_c, low-passed at the bandwidth K_O,
without q_ddot and without inverting M (Mdot = C + C^T). C^T q_dot is dT/dq, T = 1/2 q_dot^T M q_dot:
with the subtree momenta of `momentum_terms`, no M and no C are formed. Each finger's contact force
F_j (on the tip, world frame) is the least-squares solution of

    J_c,j^T F_j = r_j,    J_c,j = J_0j + rho_j [n_j]x J_Omega_j                               (F2)

J_c,j the Jacobian of the contact point p_j = x_0j - rho_j n_j (not the tip centre: a tangential
force there has a moment about it), rho_j and n_j from the blind observer's estimated pose as its
rolling rows take them (control/observer.py: contact_radius). 4 or 5 joints for 3 components.
In the face's axes (n_j, t_j1, t_j2 of the estimated pose):

    f_j = (n_j . F_j, t_j1 . F_j, t_j2 . F_j),   cone use c_j = |f_t| / (mu f_n)                (F3)

mu is declared model knowledge (MuJoCo's pair friction, read from the MJCF). Where the contact
can slip, a finger whose cone use reaches SLIP_ON is flagged SLIPS (until it falls below SLIP_OFF:
the estimate's own ripple does not toggle it), and one whose normal force falls below F_TOUCH is
LOST; the blind observer then stops trusting that finger's rows (control/observer.py: slip_twist).
The paper's model cannot slip (its rolling constraints hold any tangential load): there the cone
use is the share of a mu-cone its constraints take, and no flag is raised.

The reflex (not the paper's; off unless [terms] reflex): when a finger's cone use reaches REFLEX_CONE
the squeeze f_d of (16) is raised toward REFLEX_GAIN f_d (time constant REFLEX_RISE_S), and lets go
back to f_d with REFLEX_DECAY_S once every cone use is below it. Blind: it reads only (F3).

force_step is one control step on a state vector (STATE_SIZE), called by both backends' kernels
after the physics step, before the blind observer; `ForceObserver` runs the same step over
recorded samples.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.kinematics import N_JOINTS, NQ, HandChain, joint_frames, tips_of_frames
from blindgrasp.control.observer import S_R, S_STARTED, S_X, contact_radius

# K_O [1/s]: the residual's bandwidth (time constant 0.25 ms: one control step at 4 kHz). A slip
# at a set-point step starts within a millisecond, and until its flag is up the rolling rows take
# the sliding for rolling: the lag is what the observer's error grows with. The price is noise: r's
# noise from q_dot noise grows with K_O (docs/derivations.md, The forces observer, has both
# measurements). (F1) is discretized exactly (the gain per step is 1 - exp(-K_O dt)): stable at
# any K_O dt.
K_O = 4000.0
SLIP_ON = 0.9  # cone use that raises a finger's slip flag (the true one is 1 while it slides)
SLIP_OFF = 0.8  # ... and below which the flag comes down again
F_TOUCH = 0.02  # N: below this estimated normal force a finger has lost its contact (LOST)
HOLDS, SLIPS, LOST = 0.0, 1.0, 2.0  # a finger's contact code (the recorded slip_flag is code > 0)
REFLEX_CONE = 0.7  # cone use that fires the reflex
REFLEX_GAIN = 2.0  # the squeeze it asks for, in units of f_d
REFLEX_RISE_S = 0.005  # s: how fast it raises the squeeze
REFLEX_DECAY_S = 0.3  # s: how slowly it lets go

FINGER_START = (0, N_JOINTS[0], N_JOINTS[0] + N_JOINTS[1])  # finger j's first joint in q

# The state vector: the momentum integral p(0) + int (13), the residual r (13), the contact forces
# on the tips F (world frame, 3 x 3, row j finger j), in the face's axes (3 x 3: normal, tangents),
# the cone use (3), the contact codes (3), the reflex's squeeze factor, and 1.0 once started (2.0 once
# it has estimated: the forces are zero before). No NaN: states are compared bit for bit.
S_INT, S_RES, S_F, S_FACE, S_CONE, S_CODE, S_SQUEEZE, S_ON = 0, 13, 26, 35, 44, 47, 50, 51
STATE_SIZE = 52
# The switches (one float array the kernels read: set without compiling anything again): the
# forces observer on, and the blind observer told of its codes (slip-aware).
W_ON, W_SLIP_AWARE, SWITCHES_SIZE = 0, 1, 2


class Feel(NamedTuple):
    """The declared knowledge of the forces observer, one argument of the compiled kernels."""

    mu: np.ndarray  # (3,) the friction coefficient of each fingertip's pair (model knowledge)
    slips: float  # 1.0 where the contacts can slip (MuJoCo), 0.0 where they cannot (the paper's model)
    gain: float  # K_O [1/s]


def check_feel(feel: Feel) -> Feel:
    """A Feel with its numbers checked (ConfigError naming the bad one)."""
    mu = np.asarray(feel.mu, dtype=float)
    if mu.shape != (3,) or not np.all(np.isfinite(mu)) or np.any(mu <= 0.0):
        raise ConfigError(f"the friction coefficients mu must be 3 positive numbers, got {np.ravel(mu).tolist()}")
    if feel.slips not in (0.0, 1.0):
        raise ConfigError(f"slips is 1.0 (the contacts can slip) or 0.0, got {feel.slips!r}")
    if not (np.isfinite(feel.gain) and feel.gain > 0.0):
        raise ConfigError(f"the observer's bandwidth K_O must be a positive number [1/s], got {feel.gain!r}")
    return Feel(mu, float(feel.slips), float(feel.gain))


def new_switches(on: bool = True, slip_aware: bool = True) -> np.ndarray:
    switches = np.zeros(SWITCHES_SIZE)
    switches[W_ON], switches[W_SLIP_AWARE] = float(on), float(slip_aware)
    return switches


@njit(cache=True)
def momentum_terms(rot, pos, qd, gravity, parent, axis, mass, lever, inertia):
    """p = M q_dot, C^T q_dot = dT/dq and g = dV/dq (each (n,)), from the joint frames (joint_frames).

    Body b (moved by joint b: axis z_b through o_b, centre of mass c_b, inertia I_b about it) has
    angular velocity w_b = w_parent + z_b q_dot_b and centre-of-mass velocity v_b; the subtree of
    joint k has the linear momentum P_k = sum m_b v_b and, about o_k, the angular momentum
    L_k = sum (c_b - o_k) x m_b v_b + I_b w_b. Then, with the parent's w_p and o_k's velocity v_ok,

        p_k = z_k . L_k,   dT/dq_k = (w_p x z_k) . L_k + (v_ok x z_k) . P_k,   g_k = -z_k . (S_k x g)

    S_k = sum m_b (c_b - o_k) (F1). (A turn dq_k of the subtree about joint k turns its axes and
    inertias and leaves q_dot: the momenta pair with the rate at which that moves its twist.)"""
    n = qd.shape[0]
    z = np.empty((n, 3))
    c = np.empty((n, 3))
    w = np.zeros((n, 3))
    vo = np.zeros((n, 3))  # each joint origin's velocity (a point of its parent)
    P = np.empty((n, 3))  # subtree sums, first of each body alone: linear momentum,
    L = np.empty((n, 3))  # angular momentum about the world origin,
    S = np.empty((n, 3))  # first moment of mass,
    M = np.empty(n)  # mass
    for b in range(n):
        R = rot[b]
        for r in range(3):
            z[b, r] = R[r, 0] * axis[b, 0] + R[r, 1] * axis[b, 1] + R[r, 2] * axis[b, 2]
            c[b, r] = pos[b, r] + R[r, 0] * lever[b, 0] + R[r, 1] * lever[b, 1] + R[r, 2] * lever[b, 2]
        p_ = parent[b]
        if p_ >= 0:
            d0, d1, d2 = pos[b, 0] - pos[p_, 0], pos[b, 1] - pos[p_, 1], pos[b, 2] - pos[p_, 2]
            vo[b, 0] = vo[p_, 0] + w[p_, 1] * d2 - w[p_, 2] * d1
            vo[b, 1] = vo[p_, 1] + w[p_, 2] * d0 - w[p_, 0] * d2
            vo[b, 2] = vo[p_, 2] + w[p_, 0] * d1 - w[p_, 1] * d0
            for r in range(3):
                w[b, r] = w[p_, r] + z[b, r] * qd[b]
        else:
            for r in range(3):
                w[b, r] = z[b, r] * qd[b]
        e0, e1, e2 = c[b, 0] - pos[b, 0], c[b, 1] - pos[b, 1], c[b, 2] - pos[b, 2]
        v0 = vo[b, 0] + w[b, 1] * e2 - w[b, 2] * e1
        v1 = vo[b, 1] + w[b, 2] * e0 - w[b, 0] * e2
        v2 = vo[b, 2] + w[b, 0] * e1 - w[b, 1] * e0
        m = mass[b]
        P[b, 0], P[b, 1], P[b, 2] = m * v0, m * v1, m * v2
        # I_b w_b with the inertia in the body's frame: R (I (R^T w))
        l0 = R[0, 0] * w[b, 0] + R[1, 0] * w[b, 1] + R[2, 0] * w[b, 2]
        l1 = R[0, 1] * w[b, 0] + R[1, 1] * w[b, 1] + R[2, 1] * w[b, 2]
        l2 = R[0, 2] * w[b, 0] + R[1, 2] * w[b, 1] + R[2, 2] * w[b, 2]
        i0 = inertia[b, 0, 0] * l0 + inertia[b, 0, 1] * l1 + inertia[b, 0, 2] * l2
        i1 = inertia[b, 1, 0] * l0 + inertia[b, 1, 1] * l1 + inertia[b, 1, 2] * l2
        i2 = inertia[b, 2, 0] * l0 + inertia[b, 2, 1] * l1 + inertia[b, 2, 2] * l2
        for r in range(3):
            L[b, r] = R[r, 0] * i0 + R[r, 1] * i1 + R[r, 2] * i2
        L[b, 0] += c[b, 1] * P[b, 2] - c[b, 2] * P[b, 1]
        L[b, 1] += c[b, 2] * P[b, 0] - c[b, 0] * P[b, 2]
        L[b, 2] += c[b, 0] * P[b, 1] - c[b, 1] * P[b, 0]
        M[b] = m
        for r in range(3):
            S[b, r] = m * c[b, r]
    for b in range(n - 1, -1, -1):  # subtree sums: every parent comes before its children in q
        p_ = parent[b]
        if p_ >= 0:
            M[p_] += M[b]
            for r in range(3):
                P[p_, r] += P[b, r]
                L[p_, r] += L[b, r]
                S[p_, r] += S[b, r]
    p = np.empty(n)
    dT = np.empty(n)
    g = np.empty(n)
    for k in range(n):
        o0, o1, o2 = pos[k, 0], pos[k, 1], pos[k, 2]
        # L about o_k: L - o_k x P; the first moment about o_k: S - M o_k
        a0 = L[k, 0] - (o1 * P[k, 2] - o2 * P[k, 1])
        a1 = L[k, 1] - (o2 * P[k, 0] - o0 * P[k, 2])
        a2 = L[k, 2] - (o0 * P[k, 1] - o1 * P[k, 0])
        z0, z1, z2 = z[k, 0], z[k, 1], z[k, 2]
        p[k] = z0 * a0 + z1 * a1 + z2 * a2
        p_ = parent[k]
        total = 0.0
        if p_ >= 0:
            wz0 = w[p_, 1] * z2 - w[p_, 2] * z1
            wz1 = w[p_, 2] * z0 - w[p_, 0] * z2
            wz2 = w[p_, 0] * z1 - w[p_, 1] * z0
            vz0 = vo[k, 1] * z2 - vo[k, 2] * z1
            vz1 = vo[k, 2] * z0 - vo[k, 0] * z2
            vz2 = vo[k, 0] * z1 - vo[k, 1] * z0
            total = wz0 * a0 + wz1 * a1 + wz2 * a2 + vz0 * P[k, 0] + vz1 * P[k, 1] + vz2 * P[k, 2]
        dT[k] = total
        s0, s1, s2 = S[k, 0] - M[k] * o0, S[k, 1] - M[k] * o1, S[k, 2] - M[k] * o2
        sg0 = s1 * gravity[2] - s2 * gravity[1]
        sg1 = s2 * gravity[0] - s0 * gravity[2]
        sg2 = s0 * gravity[1] - s1 * gravity[0]
        g[k] = -(z0 * sg0 + z1 * sg1 + z2 * sg2)
    return p, dT, g


@njit(cache=True)
def contact_jacobian(jl, ja, j, n, rho):
    """J_c,j (3, n_j) of (F2): the velocity of finger j's material point at p_j = x_0j - rho n
    (jl, ja the stacked tip Jacobians (9, 13); columns: finger j's joints in order)."""
    start, count = FINGER_START[j], N_JOINTS[j]
    J = np.empty((3, count))
    for i in range(count):
        k = start + i
        a0, a1, a2 = ja[3 * j, k], ja[3 * j + 1, k], ja[3 * j + 2, k]
        J[0, i] = jl[3 * j, k] + rho * (n[1] * a2 - n[2] * a1)
        J[1, i] = jl[3 * j + 1, k] + rho * (n[2] * a0 - n[0] * a2)
        J[2, i] = jl[3 * j + 2, k] + rho * (n[0] * a1 - n[1] * a0)
    return J


@njit(cache=True)
def force_of_torque(J, tau):
    """The least-squares F (3,) of J^T F = tau (J (3, m), m >= 3): (J J^T) F = J tau, by the
    adjugate (NaN when J J^T is singular: a singular posture has no unique force)."""
    A = np.zeros((3, 3))
    y = np.zeros(3)
    for i in range(J.shape[1]):
        for r in range(3):
            y[r] += J[r, i] * tau[i]
            for s in range(3):
                A[r, s] += J[r, i] * J[s, i]
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c02 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    det = A[0, 0] * c00 + A[1, 0] * c01 + A[2, 0] * c02
    F = np.empty(3)
    scale = A[0, 0] + A[1, 1] + A[2, 2]
    if not det > 1e-12 * scale**3:
        F[:] = np.nan
        return F
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    F[0] = (c00 * y[0] + c01 * y[1] + c02 * y[2]) / det
    F[1] = (c01 * y[0] + c11 * y[1] + c12 * y[2]) / det
    F[2] = (c02 * y[0] + c12 * y[1] + c22 * y[2]) / det
    return F


@njit(cache=True)
def feel_contacts(state, x0, jl, ja, estimate, known, feel):
    """(F2)-(F3) from the residual in the state and the estimated pose (the blind observer's state):
    the forces, their face components, the cone use and the contact codes into the state."""
    x = estimate[S_X : S_X + 3].copy()
    R = estimate[S_R : S_R + 9].copy().reshape(3, 3)
    tau = np.empty(NQ)
    for j in range(3):
        n0, n1, n2, rho = contact_radius(
            x0, j, x, R, known.radii, known.half, known.face_axis, known.face_sign, known.depth
        )
        n = np.array((n0, n1, n2))
        J = contact_jacobian(jl, ja, j, n, rho)
        start = FINGER_START[j]
        for i in range(N_JOINTS[j]):
            tau[i] = state[S_RES + start + i]
        F = force_of_torque(J, tau[: N_JOINTS[j]])
        if not np.isfinite(F[0]):  # a singular posture: no force known (and none held)
            F[:] = 0.0
        t1, t2 = known.tangents[j, 0], known.tangents[j, 1]
        fn = n0 * F[0] + n1 * F[1] + n2 * F[2]
        f1 = R[0, t1] * F[0] + R[1, t1] * F[1] + R[2, t1] * F[2]
        f2 = R[0, t2] * F[0] + R[1, t2] * F[1] + R[2, t2] * F[2]
        for i in range(3):
            state[S_F + 3 * j + i] = F[i]
        state[S_FACE + 3 * j], state[S_FACE + 3 * j + 1], state[S_FACE + 3 * j + 2] = fn, f1, f2
        cone = np.sqrt(f1 * f1 + f2 * f2) / (feel.mu[j] * fn) if fn > 0.0 else np.inf  # nothing holds it
        state[S_CONE + j] = cone
        code = HOLDS
        if feel.slips > 0.5:
            if not fn >= F_TOUCH:
                code = LOST
            elif cone >= (SLIP_OFF if state[S_CODE + j] == SLIPS else SLIP_ON):
                code = SLIPS
        state[S_CODE + j] = code


@njit(cache=True, inline="always")
def squeeze_toward(state, fire, dt):
    """The reflex's squeeze factor one control step on: toward REFLEX_GAIN while `fire`, else back to 1."""
    s = state[S_SQUEEZE]
    if fire:
        s += (REFLEX_GAIN - s) * min(1.0, dt / REFLEX_RISE_S)
    else:
        s += (1.0 - s) * min(1.0, dt / REFLEX_DECAY_S)
    state[S_SQUEEZE] = s


@njit(cache=True)
def force_start(state, rot, pos, qd, gravity, hand):
    """The start (the grasp): the integral is p(0), the residual zero, no force known yet."""
    p = momentum_terms(rot, pos, qd, gravity, hand.parent, hand.axis, hand.mass, hand.lever, hand.inertia)[0]
    state[:] = 0.0
    for k in range(NQ):
        state[S_INT + k] = p[k]
    state[S_SQUEEZE] = 1.0
    state[S_ON] = 1.0


@njit(cache=True)
def force_step(
    state, rot, pos, x0, jl, ja, qd, motor, damping, damped, gravity, dt, hand, estimate, known, feel, reflex
):
    """One control step of dt to the sample q, q_dot (rot, pos its joint frames; x0, jl, ja its tips):
    (F1) with the torque that acted over the step, motor - damped C q_dot (C = damping; damped 1.0
    when (16)'s joint damping is on: it acts on the new velocity, as both backends take it,
    implicitly), then (F2)-(F3) and, when `reflex`, the reflex. Nothing before the start."""
    if state[S_ON] < 0.5:
        return
    p, dT, g = momentum_terms(rot, pos, qd, gravity, hand.parent, hand.axis, hand.mass, hand.lever, hand.inertia)
    gain = (1.0 - np.exp(-feel.gain * dt)) / dt  # (F1) discretized exactly: stable at any K_O dt
    for k in range(NQ):
        state[S_INT + k] += dt * (motor[k] - damped * damping[k] * qd[k] + dT[k] - g[k] + state[S_RES + k])
        state[S_RES + k] = gain * (p[k] - state[S_INT + k])
    if estimate[S_STARTED] > 0.5:
        feel_contacts(state, x0, jl, ja, estimate, known, feel)
        state[S_ON] = 2.0
    fire = False
    if reflex:
        for j in range(3):
            if state[S_CONE + j] >= REFLEX_CONE:
                fire = True
    squeeze_toward(state, fire, dt)


@njit(cache=True, inline="always")
def felt_into(row, at_face, at_cone, at_flag, at_squeeze, state):
    """The forces in the face's axes (9), the cone use (3), the slip flags (3) and the squeeze factor
    into a sample row; NaN (flags 0, squeeze 1) before the first estimate."""
    on = state[S_ON] > 1.5
    for i in range(9):
        row[at_face + i] = state[S_FACE + i] if on else np.nan
    for j in range(3):
        row[at_cone + j] = state[S_CONE + j] if on else np.nan
        row[at_flag + j] = 1.0 if on and state[S_CODE + j] > 0.0 else 0.0
    row[at_squeeze] = state[S_SQUEEZE] if on else 1.0


@njit(cache=True)
def feel_block(qs, qds, us, dt, state, estimates, face_out, cone_out, code_out, gravity, hand, known, feel):
    """Advance the state over samples qs, qds, us (n, 13), dt apart (the first dt after the state's
    sample), the torque u of sample k held over the step after it (motor u_k, no damping of its
    own: it is in u); estimates (n, STATE_SIZE of the blind observer) the poses to feel at."""
    zero = np.zeros(NQ)
    for k in range(qs.shape[0]):
        rot, pos = joint_frames(qs[k].copy(), hand.parent, hand.placement_rot, hand.placement_pos, hand.axis)
        x0, jl, ja = tips_of_frames(rot, pos, hand.parent, hand.axis, hand.tip_joint, hand.tip_pos)
        force_step(
            state,
            rot,
            pos,
            x0,
            jl,
            ja,
            qds[k].copy(),
            us[k].copy(),
            zero,
            0.0,
            gravity,
            dt,
            hand,
            estimates[k],
            known,
            feel,
            False,
        )
        for i in range(9):
            face_out[k, i // 3, i % 3] = state[S_FACE + i]
        for j in range(3):
            cone_out[k, j] = state[S_CONE + j]
            code_out[k, j] = state[S_CODE + j]


class ForceObserver:
    """The contact forces from recorded samples alone: q, q_dot, the torque u the controller
    commanded (the sample row's u, with its -C q_dot), the hand model and the estimated pose.

    run() starts at the first sample and advances over the rest at the fixed step dt [s]; the
    torque of each sample is taken as held until the next (the samples of a headless run are
    1 ms apart; the kernels have the exact torque at every control step)."""

    def __init__(self, hand: HandChain, known, feel: Feel, dt: float, gravity=(0.0, 0.0, 0.0)) -> None:
        if not 0.0 < dt <= 0.1:
            raise ConfigError(f"the forces observer's step must lie in (0, 0.1] s, got {dt!r}")
        self.hand, self.known, self.dt = hand, known, float(dt)
        self.feel = check_feel(feel)
        self.gravity = np.asarray(gravity, dtype=float)
        if self.gravity.shape != (3,) or not np.all(np.isfinite(self.gravity)):
            raise ConfigError(f"gravity must be 3 finite numbers [m/s^2], got {np.ravel(gravity).tolist()}")
        self.state = np.zeros(STATE_SIZE)

    def run(self, qs, qds, us, estimates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(face forces (n, 3, 3), cone use (n, 3), contact codes (n, 3)) over a recorded run:
        qs, qds, us (n, 13); estimates (n, observer STATE_SIZE) the blind observer's states (or
        (n, 12): x_est, R_est as a sample row has them)."""
        qs, qds, us = (np.ascontiguousarray(a, dtype=float) for a in (qs, qds, us))
        if qs.ndim != 2 or qs.shape[1] != NQ or qds.shape != qs.shape or us.shape != qs.shape:
            raise ConfigError(f"expected q, q_dot and u of shape (n, {NQ}), got {qs.shape}, {qds.shape}, {us.shape}")
        estimates = _as_estimates(estimates, len(qs))
        h = self.hand
        rot, pos = joint_frames(qs[0].copy(), h.parent, h.placement_rot, h.placement_pos, h.axis)
        force_start(self.state, rot, pos, qds[0].copy(), self.gravity, h)
        n = len(qs)
        face, cone, code = np.full((n, 3, 3), np.nan), np.full((n, 3), np.nan), np.zeros((n, 3))
        if n > 1:  # the torque acting over step k -> k + 1 is u_k
            us_held = np.ascontiguousarray(us[:-1])
            feel_block(
                qs[1:],
                qds[1:],
                us_held,
                self.dt,
                self.state,
                estimates[1:],
                face[1:],
                cone[1:],
                code[1:],
                self.gravity,
                h,
                self.known,
                self.feel,
            )
        return face, cone, code


def _as_estimates(estimates, n: int) -> np.ndarray:
    """The blind observer's states (n, observer STATE_SIZE) from states or (n, 12) x, R rows."""
    from blindgrasp.control.observer import STATE_SIZE as OBSERVER_SIZE

    estimates = np.asarray(estimates, dtype=float)
    if estimates.shape == (n, 12):
        full = np.zeros((n, OBSERVER_SIZE))
        full[:, S_X : S_X + 12] = estimates
        full[:, S_STARTED] = np.isfinite(estimates).all(axis=1)
        return full
    if estimates.shape != (n, OBSERVER_SIZE):
        raise ConfigError(
            f"expected the estimates as (n, 12) x_est, R_est or (n, {OBSERVER_SIZE}), got {estimates.shape}"
        )
    return np.ascontiguousarray(estimates)
