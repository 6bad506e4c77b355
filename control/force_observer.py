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

The reflex (not the paper's; off unless [terms] reflex): when a finger's cone use crosses REFLEX_CONE
from below, the squeeze f_d of (16) is raised toward REFLEX_GAIN f_d (time constant REFLEX_RISE_S)
for as long as it stays above, and lets go back to f_d with REFLEX_DECAY_S after. (From below: as
the grasp closes a tip barely pressing has a cone use far above it, with nothing to slip yet.) Blind:
it reads only (F3). The squeeze alone cannot lower a steady cone use (its force at each tip has a
tangential part in proportion); what it buys is normal force against a load from outside.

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
# The observer's rate while the grasp is quiet: at least this (steps_for: every other control step
# at 4 kHz; the torque is integrated at each, only the momentum pass and the solves wait). It is
# busy, at every control step, for BUSY_S after the commanded or the felt joint torque jumps by
# JUMP_NM within a step, or a finger nears its cone (REFLEX_CONE) or is flagged: a slip starts
# within a millisecond of such a jump, and the pass is what it costs in MuJoCo's pipeline
# (docs/derivations.md measures both rates).
RATE_HZ = 2000.0
BUSY_S = 0.02
JUMP_NM = 1e-4  # N m: a held grasp's torque moves < 1e-5 N m a step; a set-point step's, > 5e-3
SLIP_ON = 0.9  # cone use that raises a finger's slip flag (the true one is 1 while it slides)
SLIP_OFF = 0.8  # ... and below which the flag comes down again
F_TOUCH = 0.02  # N: below this estimated normal force a finger has lost its contact (LOST)
HOLDS, SLIPS, LOST = 0.0, 1.0, 2.0  # a finger's contact code (the recorded slip_flag is code > 0)
REFLEX_CONE = 0.7  # cone use that fires the reflex
REFLEX_GAIN = 2.0  # the squeeze it asks for, in units of f_d
REFLEX_RISE_S = 0.005  # s: how fast it raises the squeeze
REFLEX_DECAY_S = 0.3  # s: how slowly it lets go

FINGER_START = (0, N_JOINTS[0], N_JOINTS[0] + N_JOINTS[1])  # finger j's first joint in q
WORK_COLUMNS = 19  # momentum_terms_into's scratch per joint

# The state vector: the momentum p at the observer's last step (13), the residual r (13), the contact forces
# on the tips F (world frame, 3 x 3, row j finger j), in the face's axes (3 x 3: normal, tangents),
# the cone use (3), the contact codes (3), the reflex's squeeze factor, 1.0 once started (2.0 once it
# has estimated: the forces are zero before), and per finger 1.0 once the reflex is armed (its cone
# use has been below REFLEX_CONE); the torque's integral since the last step of the observer (13) and
# the control steps since then; the last motor torque (13); the time the observer stays busy [s].
# No NaN: states are compared bit for bit.
S_P, S_RES, S_F, S_FACE, S_CONE, S_CODE, S_SQUEEZE, S_ON, S_ARMED, S_HELD, S_COUNT, S_MOTOR, S_BUSY = (
    0,
    13,
    26,
    35,
    44,
    47,
    50,
    51,
    52,
    55,
    68,
    69,
    82,
)
STATE_SIZE = 83
# The switches (one float array the kernels read: set without compiling anything again): the
# forces observer on, and the blind observer told of its codes (slip-aware).
W_ON, W_SLIP_AWARE, SWITCHES_SIZE = 0, 1, 2


class Feel(NamedTuple):
    """The declared knowledge of the forces observer, and its settings: one argument of the kernels."""

    mu: np.ndarray  # (3,) the friction coefficient of each fingertip's pair (model knowledge)
    slips: float  # 1.0 where the contacts can slip (MuJoCo), 0.0 where they cannot (the paper's model)
    gain: float  # K_O [1/s]
    every: int  # it steps every this many control steps (steps_for); the torque is integrated at each


def steps_for(control_dt: float) -> int:
    """Feel.every for a control step: the observer at RATE_HZ or faster (every control step at 2 kHz
    and below, every other one at 4 and 5 kHz)."""
    return max(1, int(1.0 / (control_dt * RATE_HZ) + 1e-9))


def check_feel(feel: Feel) -> Feel:
    """A Feel with its numbers checked (ConfigError naming the bad one)."""
    mu = np.asarray(feel.mu, dtype=float)
    if mu.shape != (3,) or not np.all(np.isfinite(mu)) or np.any(mu <= 0.0):
        raise ConfigError(f"the friction coefficients mu must be 3 positive numbers, got {np.ravel(mu).tolist()}")
    if feel.slips not in (0.0, 1.0):
        raise ConfigError(f"slips is 1.0 (the contacts can slip) or 0.0, got {feel.slips!r}")
    if not (np.isfinite(feel.gain) and feel.gain > 0.0):
        raise ConfigError(f"the observer's bandwidth K_O must be a positive number [1/s], got {feel.gain!r}")
    if isinstance(feel.every, bool) or int(feel.every) != feel.every or not 1 <= feel.every <= 100:
        raise ConfigError(f"the observer steps every 1 to 100 control steps, got {feel.every!r}")
    return Feel(mu, float(feel.slips), float(feel.gain), int(feel.every))


def new_switches(on: bool = True, slip_aware: bool = True) -> np.ndarray:
    switches = np.zeros(SWITCHES_SIZE)
    switches[W_ON], switches[W_SLIP_AWARE] = float(on), float(slip_aware)
    return switches


@njit(cache=True)
def momentum_terms(rot, pos, qd, gravity, parent, axis, mass, lever, inertia):
    """(3, n): rows p = M q_dot, C^T q_dot = dT/dq and g = dV/dq, from the joint frames (joint_frames)
    (momentum_terms_into, with its arrays made here)."""
    n = qd.shape[0]
    out = np.empty((3, n))
    momentum_terms_into(out, np.empty((n, WORK_COLUMNS)), rot, pos, qd, gravity, parent, axis, mass, lever, inertia)
    return out


@njit(cache=True, inline="always")
def momentum_terms_into(out, work, rot, pos, qd, gravity, parent, axis, mass, lever, inertia):
    """out (3, n): rows p = M q_dot, C^T q_dot = dT/dq and g = dV/dq, from the joint frames
    (joint_frames); work (n, WORK_COLUMNS) its scratch.

    Body b (moved by joint b: axis z_b through o_b, centre of mass c_b, inertia I_b about it) has
    angular velocity w_b = w_parent + z_b q_dot_b and centre-of-mass velocity v_b; the subtree of
    joint k has the linear momentum P_k = sum m_b v_b and, about o_k, the angular momentum
    L_k = sum (c_b - o_k) x m_b v_b + I_b w_b. Then, with the parent's w_p and o_k's velocity v_ok,

        p_k = z_k . L_k,   dT/dq_k = (w_p x z_k) . L_k + (v_ok x z_k) . P_k,   g_k = -z_k . (S_k x g)

    S_k = sum m_b (c_b - o_k) (F1). (A turn dq_k of the subtree about joint k turns its axes and
    inertias and leaves q_dot: the momenta pair with the rate at which that moves its twist.)
    Element by element into arrays given: this runs every control step in the kernels."""
    n = qd.shape[0]
    # work, per joint: z (0:3), w (3:6), the origin's velocity (6:9, a point of the parent); then
    # subtree sums, each body's own first: linear momentum P (9:12), angular momentum about the
    # world origin L (12:15), first moment of mass S (15:18), mass (18)
    weightless = gravity[0] == 0.0 and gravity[1] == 0.0 and gravity[2] == 0.0
    for b in range(n):
        R = rot[b]
        for r in range(3):
            work[b, r] = R[r, 0] * axis[b, 0] + R[r, 1] * axis[b, 1] + R[r, 2] * axis[b, 2]
        c0 = pos[b, 0] + R[0, 0] * lever[b, 0] + R[0, 1] * lever[b, 1] + R[0, 2] * lever[b, 2]
        c1 = pos[b, 1] + R[1, 0] * lever[b, 0] + R[1, 1] * lever[b, 1] + R[1, 2] * lever[b, 2]
        c2 = pos[b, 2] + R[2, 0] * lever[b, 0] + R[2, 1] * lever[b, 1] + R[2, 2] * lever[b, 2]
        p_ = parent[b]
        if p_ >= 0:
            d0, d1, d2 = pos[b, 0] - pos[p_, 0], pos[b, 1] - pos[p_, 1], pos[b, 2] - pos[p_, 2]
            wp0, wp1, wp2 = work[p_, 3], work[p_, 4], work[p_, 5]
            work[b, 6] = work[p_, 6] + wp1 * d2 - wp2 * d1
            work[b, 7] = work[p_, 7] + wp2 * d0 - wp0 * d2
            work[b, 8] = work[p_, 8] + wp0 * d1 - wp1 * d0
        else:
            wp0 = wp1 = wp2 = 0.0
            work[b, 6] = work[b, 7] = work[b, 8] = 0.0
        w0, w1, w2 = wp0 + work[b, 0] * qd[b], wp1 + work[b, 1] * qd[b], wp2 + work[b, 2] * qd[b]
        work[b, 3], work[b, 4], work[b, 5] = w0, w1, w2
        e0, e1, e2 = c0 - pos[b, 0], c1 - pos[b, 1], c2 - pos[b, 2]
        m = mass[b]
        P0 = m * (work[b, 6] + w1 * e2 - w2 * e1)
        P1 = m * (work[b, 7] + w2 * e0 - w0 * e2)
        P2 = m * (work[b, 8] + w0 * e1 - w1 * e0)
        # I_b w_b with the inertia in the body's frame: R (I (R^T w))
        l0 = R[0, 0] * w0 + R[1, 0] * w1 + R[2, 0] * w2
        l1 = R[0, 1] * w0 + R[1, 1] * w1 + R[2, 1] * w2
        l2 = R[0, 2] * w0 + R[1, 2] * w1 + R[2, 2] * w2
        i0 = inertia[b, 0, 0] * l0 + inertia[b, 0, 1] * l1 + inertia[b, 0, 2] * l2
        i1 = inertia[b, 1, 0] * l0 + inertia[b, 1, 1] * l1 + inertia[b, 1, 2] * l2
        i2 = inertia[b, 2, 0] * l0 + inertia[b, 2, 1] * l1 + inertia[b, 2, 2] * l2
        work[b, 9], work[b, 10], work[b, 11] = P0, P1, P2
        work[b, 12] = R[0, 0] * i0 + R[0, 1] * i1 + R[0, 2] * i2 + c1 * P2 - c2 * P1
        work[b, 13] = R[1, 0] * i0 + R[1, 1] * i1 + R[1, 2] * i2 + c2 * P0 - c0 * P2
        work[b, 14] = R[2, 0] * i0 + R[2, 1] * i1 + R[2, 2] * i2 + c0 * P1 - c1 * P0
        work[b, 15], work[b, 16], work[b, 17], work[b, 18] = m * c0, m * c1, m * c2, m
    for b in range(n - 1, -1, -1):  # subtree sums: every parent comes before its children in q
        p_ = parent[b]
        if p_ >= 0:
            for i in range(9, 19):
                work[p_, i] += work[b, i]
    for k in range(n):
        o0, o1, o2 = pos[k, 0], pos[k, 1], pos[k, 2]
        P0, P1, P2, M = work[k, 9], work[k, 10], work[k, 11], work[k, 18]
        # L about o_k: L - o_k x P; the first moment about o_k: S - M o_k
        a0 = work[k, 12] - (o1 * P2 - o2 * P1)
        a1 = work[k, 13] - (o2 * P0 - o0 * P2)
        a2 = work[k, 14] - (o0 * P1 - o1 * P0)
        z0, z1, z2 = work[k, 0], work[k, 1], work[k, 2]
        out[0, k] = z0 * a0 + z1 * a1 + z2 * a2
        p_ = parent[k]
        total = 0.0
        if p_ >= 0:
            wp0, wp1, wp2 = work[p_, 3], work[p_, 4], work[p_, 5]
            v0, v1, v2 = work[k, 6], work[k, 7], work[k, 8]
            total = (
                (wp1 * z2 - wp2 * z1) * a0
                + (wp2 * z0 - wp0 * z2) * a1
                + (wp0 * z1 - wp1 * z0) * a2
                + (v1 * z2 - v2 * z1) * P0
                + (v2 * z0 - v0 * z2) * P1
                + (v0 * z1 - v1 * z0) * P2
            )
        out[1, k] = total
        if weightless:
            out[2, k] = 0.0
            continue
        s0, s1, s2 = work[k, 15] - M * o0, work[k, 16] - M * o1, work[k, 17] - M * o2
        sg0 = s1 * gravity[2] - s2 * gravity[1]
        sg1 = s2 * gravity[0] - s0 * gravity[2]
        sg2 = s0 * gravity[1] - s1 * gravity[0]
        out[2, k] = -(z0 * sg0 + z1 * sg1 + z2 * sg2)


@njit(cache=True, inline="always")
def contact_column(jl, ja, j, k, n0, n1, n2, rho):
    """Column k (a joint of finger j) of J_c,j (F2): jl's + rho n x ja's (three floats)."""
    a0, a1, a2 = ja[3 * j, k], ja[3 * j + 1, k], ja[3 * j + 2, k]
    return (
        jl[3 * j, k] + rho * (n1 * a2 - n2 * a1),
        jl[3 * j + 1, k] + rho * (n2 * a0 - n0 * a2),
        jl[3 * j + 2, k] + rho * (n0 * a1 - n1 * a0),
    )


@njit(cache=True)
def contact_jacobian(jl, ja, j, n, rho):
    """J_c,j (3, n_j) of (F2): the velocity of finger j's material point at p_j = x_0j - rho n
    (jl, ja the stacked tip Jacobians (9, 13); columns: finger j's joints in order)."""
    start, count = FINGER_START[j], N_JOINTS[j]
    J = np.empty((3, count))
    for i in range(count):
        J[0, i], J[1, i], J[2, i] = contact_column(jl, ja, j, start + i, n[0], n[1], n[2], rho)
    return J


@njit(cache=True, inline="always")
def solve_normal(a00, a01, a02, a11, a12, a22, y0, y1, y2):
    """F (three floats) with A F = y for the symmetric A = J J^T, by the adjugate; NaN when A is
    singular to the scale of its trace (a singular posture has no unique force)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = a00 + a11 + a22
    if not det > 1e-12 * scale**3:
        return np.nan, np.nan, np.nan
    c11 = a00 * a22 - a02 * a02
    c12 = a02 * a01 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return (
        (c00 * y0 + c01 * y1 + c02 * y2) / det,
        (c01 * y0 + c11 * y1 + c12 * y2) / det,
        (c02 * y0 + c12 * y1 + c22 * y2) / det,
    )


@njit(cache=True)
def force_of_torque(J, tau):
    """The least-squares F (3,) of J^T F = tau (J (3, m), m >= 3): (J J^T) F = J tau (F2)."""
    a = np.zeros(6)  # a00 a01 a02 a11 a12 a22
    y = np.zeros(3)
    for i in range(J.shape[1]):
        c0, c1, c2 = J[0, i], J[1, i], J[2, i]
        a[0] += c0 * c0
        a[1] += c0 * c1
        a[2] += c0 * c2
        a[3] += c1 * c1
        a[4] += c1 * c2
        a[5] += c2 * c2
        y[0] += c0 * tau[i]
        y[1] += c1 * tau[i]
        y[2] += c2 * tau[i]
    F = np.empty(3)
    F[0], F[1], F[2] = solve_normal(a[0], a[1], a[2], a[3], a[4], a[5], y[0], y[1], y[2])
    return F


@njit(cache=True, inline="always")
def feel_contacts(state, x0, jl, ja, estimate, known, feel):
    """(F2)-(F3) from the residual in the state and the estimated pose (the blind observer's state):
    the forces, their face components, the cone use and the contact codes into the state. (J_c J_c^T
    and J_c r are summed column by column, without forming J_c: no array is made here.)"""
    x = estimate[S_X : S_X + 3]
    R = estimate[S_R : S_R + 9].reshape(3, 3)
    for j in range(3):
        n0, n1, n2, rho = contact_radius(
            x0, j, x, R, known.radii, known.half, known.face_axis, known.face_sign, known.depth
        )
        a00 = a01 = a02 = a11 = a12 = a22 = y0 = y1 = y2 = 0.0
        for k in range(FINGER_START[j], FINGER_START[j] + N_JOINTS[j]):
            c0, c1, c2 = contact_column(jl, ja, j, k, n0, n1, n2, rho)
            tau = state[S_RES + k]
            a00 += c0 * c0
            a01 += c0 * c1
            a02 += c0 * c2
            a11 += c1 * c1
            a12 += c1 * c2
            a22 += c2 * c2
            y0 += c0 * tau
            y1 += c1 * tau
            y2 += c2 * tau
        F0, F1, F2 = solve_normal(a00, a01, a02, a11, a12, a22, y0, y1, y2)
        if not np.isfinite(F0):  # a singular posture: no force known (and none held)
            F0 = F1 = F2 = 0.0
        t1, t2 = known.tangents[j, 0], known.tangents[j, 1]
        fn = n0 * F0 + n1 * F1 + n2 * F2
        f1 = R[0, t1] * F0 + R[1, t1] * F1 + R[2, t1] * F2
        f2 = R[0, t2] * F0 + R[1, t2] * F1 + R[2, t2] * F2
        state[S_F + 3 * j], state[S_F + 3 * j + 1], state[S_F + 3 * j + 2] = F0, F1, F2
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
    """The start (the grasp): p(0), the residual zero, no force known yet."""
    p = momentum_terms(rot, pos, qd, gravity, hand.parent, hand.axis, hand.mass, hand.lever, hand.inertia)[0]
    state[:] = 0.0
    for k in range(NQ):
        state[S_P + k] = p[k]
    state[S_SQUEEZE] = 1.0
    state[S_BUSY] = BUSY_S  # the grasp settles
    state[S_ON] = 1.0


@njit(cache=True, inline="always")  # (inlined into the kernels: a call costs there)
def force_step(
    state,
    terms,
    work,
    rot,
    pos,
    x0,
    jl,
    ja,
    qd,
    motor,
    damping,
    damped,
    gravity,
    dt,
    hand,
    estimate,
    known,
    feel,
    reflex,
):
    """One control step of dt to the sample q, q_dot (rot, pos its joint frames; x0, jl, ja its tips;
    terms (3, 13) and work (13, WORK_COLUMNS) scratch for momentum_terms_into): the torque that
    acted over it, motor - damped C q_dot (C = damping; damped 1.0 when (16)'s joint damping is on:
    it acts on the new velocity, as both backends take it, implicitly), into its integral; and
    every feel.every control steps, (F1) over them, (F2)-(F3) and, when `reflex`, the reflex.
    Nothing before the start."""
    if state[S_ON] < 0.5:
        return
    jump = 0.0
    for k in range(NQ):
        state[S_HELD + k] += dt * (motor[k] - damped * damping[k] * qd[k])
        jump = max(jump, abs(motor[k] - state[S_MOTOR + k]))
        state[S_MOTOR + k] = motor[k]
    if jump > JUMP_NM:
        state[S_BUSY] = BUSY_S
    state[S_BUSY] = max(state[S_BUSY] - dt, 0.0)
    state[S_COUNT] += 1.0
    if state[S_COUNT] < feel.every and state[S_BUSY] <= 0.0:
        return
    span = dt * state[S_COUNT]
    state[S_COUNT] = 0.0
    momentum_terms_into(terms, work, rot, pos, qd, gravity, hand.parent, hand.axis, hand.mass, hand.lever, hand.inertia)
    p, dT, g = terms[0], terms[1], terms[2]
    # (F1) over the span h: the mean contact torque the momentum balance leaves, p(t) - p(t - h) -
    # int (u + C^T q_dot - g), by h; r follows it as r_dot = K_O (tau_c - r) does, exactly for a
    # torque held over h (gain 1 - exp(-K_O h): stable at any K_O h, and h may change)
    gain = 1.0 - np.exp(-feel.gain * span)
    jump = 0.0
    for k in range(NQ):
        felt = (p[k] - state[S_P + k] - state[S_HELD + k]) / span - (dT[k] - g[k])
        r = state[S_RES + k] + gain * (felt - state[S_RES + k])
        jump = max(jump, abs(r - state[S_RES + k]))
        state[S_RES + k], state[S_P + k], state[S_HELD + k] = r, p[k], 0.0
    if estimate[S_STARTED] > 0.5:
        feel_contacts(state, x0, jl, ja, estimate, known, feel)
        state[S_ON] = 2.0
    for j in range(3):
        if state[S_CODE + j] != HOLDS or state[S_CONE + j] >= REFLEX_CONE:
            jump = np.inf
    if jump > JUMP_NM:
        state[S_BUSY] = BUSY_S
    dt = span
    fire = False
    if reflex:
        for j in range(3):
            if state[S_CONE + j] < REFLEX_CONE:
                state[S_ARMED + j] = 1.0
            elif state[S_ARMED + j] > 0.5:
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
    terms, work = np.empty((3, NQ)), np.empty((NQ, WORK_COLUMNS))
    for k in range(qs.shape[0]):
        rot, pos = joint_frames(qs[k].copy(), hand.parent, hand.placement_rot, hand.placement_pos, hand.axis)
        x0, jl, ja = tips_of_frames(rot, pos, hand.parent, hand.axis, hand.tip_joint, hand.tip_pos)
        force_step(
            state,
            terms,
            work,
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
        self.feel = check_feel(feel._replace(every=1))  # every sample: samples are sparser than control steps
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
