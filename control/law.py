"""The blind control law (16), (18), (26), (27): joint angles and velocities in, joint torques out.

Each term is written as the fingertip forces F_j (3,) it asks for; the torque of finger j is
J_0j^T F_j. The potentials whose negative gradients give the terms are here too, compiled and
evaluated with the terms (their sum is the controller's share of the energy that the backends
report); the tests check u = -dP/dq for each of them by central finite differences.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.gains import Gains, Targets, Terms
from blindgrasp.control.gravity import T_UG, compensation_into, pack_terms
from blindgrasp.control.kinematics import FINGER_OF_JOINT, HandKinematics, joint_frames_into, tip_kinematics
from blindgrasp.control.rotations import cross_into, dot
from blindgrasp.control.virtual_frame import (
    check_tips,
    frame_axes_into,
    virtual_frame,
    virtual_position,
    virtual_position_into,
)


@njit(cache=True)
def kappa(radii: np.ndarray, f_d: float) -> np.ndarray:
    """kappa_j = r_j f_d / (3 sum_k r_k) (18); f_d / 9 for equal radii."""
    return radii * (f_d / (3.0 * radii.sum()))


@njit(cache=True)
def grasp_force(x0: np.ndarray, x_m: np.ndarray, f_d: float, radii: np.ndarray) -> np.ndarray:
    """F_s,j = -(f_d / sum r) (x_0j - x_M): the squeeze of (16), without its damping -C q_dot."""
    out = np.empty((3, 3))
    grasp_force_into(out, x0, x_m, f_d, radii)
    return out


@njit(cache=True)
def grasp_force_into(out, x0, x_m, f_d, radii) -> None:
    """grasp_force into out (3, 3)."""
    scale = -f_d / radii.sum()
    for j in range(3):
        for i in range(3):
            out[j, i] = (x0[j, i] - x_m[i]) * scale


@njit(cache=True)
def position_force(x_m, x_m_dot, x_d, K_px, K_vx, f_d, radii) -> np.ndarray:
    """F_x,j = -kappa_j [K_px (x_M - x_d) + K_vx x_M_dot] (18), with the damping sign corrected."""
    out = np.empty((3, 3))
    position_force_into(out, x_m, x_m_dot, x_d, K_px, K_vx, f_d, radii)
    return out


@njit(cache=True)
def position_force_into(out, x_m, x_m_dot, x_d, K_px, K_vx, f_d, radii) -> None:
    """position_force into out (3, 3)."""
    share = f_d / (3.0 * radii.sum())  # kappa_j = r_j share
    for j in range(3):
        minus_kappa = -(radii[j] * share)
        for i in range(3):
            out[j, i] = minus_kappa * (K_px[i] * (x_m[i] - x_d[i]) + K_vx[i] * x_m_dot[i])


@njit(cache=True)
def attitude_force(r, a, b, norm_a, norm_c, r_d, K_X, K_Y) -> np.ndarray:
    """F_r,j = -(J_rX,j^T K_X dr~_X + J_rY,j^T K_Y dr~_Y) (26), dr~ = r~ - r~_d (attitude_force_into,
    with its arrays made here)."""
    f = np.empty((3, 3))
    attitude_force_into(f, np.empty((6, 3)), r, a, b, norm_a, norm_c, r_d, K_X, K_Y)
    return f


@njit(cache=True)
def attitude_force_into(f, s, r, a, b, norm_a, norm_c, r_d, K_X, K_Y) -> None:
    """F_r (26) into f (3, 3), s (6, 3) its scratch.

    The Jacobians of control.virtual_frame.frame_jacobians, multiplied out: with
    g_X = K_X dr~_X, h_Y = K_Y dr~_Y + r~_Z x g_X, w = P_Z' (r~_Y x g_X), p = P_Y' h_Y:
      F_r,i = w x a,  F_r,m = b x w - p,  F_r,t = p - (b - a) x w.
    Written element by element into arrays given (a 3-vector expression allocates each of its
    temporaries, and this runs every physics step).
    """
    r_y, r_z = r[:, 1], r[:, 2]
    g_x, h_y, h_z, w, p, bw = s[0], s[1], s[2], s[3], s[4], s[5]
    for i in range(3):
        g_x[i] = K_X[i] * (r[i, 0] - r_d[i, 0])
    cross_into(h_y, r_z, g_x)
    for i in range(3):
        h_y[i] = K_Y[i] * (r_y[i] - r_d[i, 1]) + h_y[i]
    cross_into(h_z, r_y, g_x)
    along_z, along_y = dot(r_z, h_z), dot(r_y, h_y)
    for i in range(3):
        w[i] = (h_z[i] - r_z[i] * along_z) / norm_c
        p[i] = (h_y[i] - r_y[i] * along_y) / norm_a
    cross_into(bw, b, w)
    cross_into(f[0], w, a)
    cross_into(f[2], a, w)
    for i in range(3):
        f[1, i] = bw[i] - p[i]
        f[2, i] = p[i] - bw[i] + f[2, i]


# Layout of the packed gain vector handed to the compiled kernel (one array, not eight: each
# argument costs numba's dispatcher a type check on every call).
P_FD, P_KPX, P_KVX, P_KX, P_KY, P_C = 0, 1, 4, 7, 10, 13
N_PACKED_GAINS = 26


def pack_gains(gains: Gains) -> np.ndarray:
    """(26,) f_d, K_px, K_vx, K_X, K_Y, C (diagonals) at the offsets P_*, for evaluate()."""
    return np.concatenate([[gains.f_d], gains.K_px, gains.K_vx, gains.K_X, gains.K_Y, gains.joint_damping])


def unpack_gains(packed: np.ndarray) -> Gains:
    """The Gains of a pack_gains() vector (the one place that knows its layout besides P_*)."""
    g = np.asarray(packed, dtype=float)
    damping = g[P_C:N_PACKED_GAINS]
    return Gains(
        f_d=float(g[P_FD]),
        K_px=g[P_KPX : P_KPX + 3],
        K_vx=g[P_KVX : P_KVX + 3],
        K_X=g[P_KX : P_KX + 3],
        K_Y=g[P_KY : P_KY + 3],
        C_i=damping[:4],
        C_m=damping[4:8],
        C_t=damping[8:13],
    )


def pack_targets(targets: Targets) -> np.ndarray:
    """(12,) x_d, then R~_d row by row, for evaluate()."""
    return np.concatenate([targets.x_d, targets.r_d.ravel()])


def unpack_targets(packed: np.ndarray) -> Targets:
    """The Targets of a pack_targets() vector."""
    packed = np.asarray(packed, dtype=float)
    return Targets(packed[:3], packed[3:12].reshape(3, 3))


@njit(cache=True)
def grasp_potential(x0: np.ndarray, x_m: np.ndarray, f_d: float, radii: np.ndarray) -> float:
    """P_s = f_d / (2 sum r) sum_j |x_0j - x_M|^2; u_s + C q_dot = -dP_s/dq (16)."""
    total = 0.0
    for j in range(3):
        for i in range(3):
            total += (x0[j, i] - x_m[i]) ** 2
    return 0.5 * f_d / radii.sum() * total


@njit(cache=True)
def position_potential(x_m: np.ndarray, x_d: np.ndarray, K_px: np.ndarray, f_d: float) -> float:
    """P_x = (sum_j kappa_j) 1/2 (x_M - x_d)^T K_px (x_M - x_d), sum_j kappa_j = f_d / 3 (18).

    u_x = -dP_x/dq for K_vx = 0 when the fingertip radii are equal, as in Table I."""
    total = 0.0
    for i in range(3):
        total += K_px[i] * (x_m[i] - x_d[i]) ** 2
    return 0.5 * (f_d / 3.0) * total


@njit(cache=True)
def attitude_potential(r: np.ndarray, r_d: np.ndarray, K_X: np.ndarray, K_Y: np.ndarray) -> float:
    """P_X + P_Y = 1/2 dr~_X^T K_X dr~_X + 1/2 dr~_Y^T K_Y dr~_Y (22)-(23)."""
    total = 0.0
    for i in range(3):
        total += K_X[i] * (r[i, 0] - r_d[i, 0]) ** 2 + K_Y[i] * (r[i, 1] - r_d[i, 1]) ** 2
    return 0.5 * total


class LawWork(NamedTuple):
    """The scratch of evaluate_into and evaluate_with_gravity_into (new_law_work), as the compiled
    kernels keep it: written before it is read at each evaluation, never state."""

    axes: np.ndarray  # (3, 3) frame_axes_into's rows a, b, c
    attitude: np.ndarray  # (6, 3) attitude_force_into's
    bodies: np.ndarray  # (2, n, 3) u_g's: control.gravity.hand_gravity_into's
    u_g: np.ndarray  # (n,) u_g (control.gravity.compensation_into)


def new_law_work(n: int) -> LawWork:
    return LawWork(np.zeros((3, 3)), np.zeros((6, 3)), np.zeros((2, n, 3)), np.zeros(n))


@njit(cache=True)
def evaluate(x0, jac, qd, radii, gains, target, terms, squeeze):
    """The whole of (27) in one compiled call (evaluate_into, with its arrays made here).

    x0 (3, 3) tips, jac (9, 13) the stacked J_0j, qd (13,), radii (3,), gains (26,) from
    pack_gains, target (12,) from pack_targets, terms from control.gravity.pack_terms (u_g, which
    needs q, is added by the callers: control.gravity.compensation); squeeze: the factor on f_d in
    the squeeze (16) alone (1.0 but while the reflex of control/force_observer.py raises it).
    Returns torques (4, 13) (rows u, u_s, u_x, u_r), forces (3, 3, 3) [term, finger, xyz],
    x_M, x_M_dot, R~, the potential P_s + P_x + P_X + P_Y of the terms that are on, and ok
    (False for a degenerate R~).
    """
    n = qd.shape[0]
    torques, forces = np.empty((4, n)), np.empty((3, 3, 3))
    x_m, x_m_dot, r = np.empty(3), np.empty(3), np.empty((3, 3))
    potential, ok = evaluate_into(
        torques,
        forces,
        x_m,
        x_m_dot,
        r,
        np.empty((3, 3)),
        np.empty((6, 3)),
        x0,
        jac,
        qd,
        radii,
        gains,
        target,
        terms,
        squeeze,
    )
    return torques, forces, x_m, x_m_dot, r, potential, ok


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def evaluate_into(torques, forces, x_m, x_m_dot, r, axes, attitude, x0, jac, qd, radii, gains, target, terms, squeeze):
    """evaluate's outputs into the arrays given: torques (4, n), forces (3, 3, 3), x_m (3,), x_m_dot (3,),
    r (3, 3) (axes (3, 3) and attitude (6, 3) its scratch: LawWork's); returns (the potential, ok).
    Into arrays given: this runs every control step in the kernels."""
    f_d = gains[P_FD]
    K_px, K_vx = gains[P_KPX : P_KPX + 3], gains[P_KVX : P_KVX + 3]
    K_X, K_Y = gains[P_KX : P_KX + 3], gains[P_KY : P_KY + 3]
    virtual_position_into(x_m, x0)
    n = qd.shape[0]
    x_m_dot[:] = 0.0  # (1/3) sum_j J_0j q_dot_j
    for k in range(n):
        j = FINGER_OF_JOINT[k]
        for i in range(3):
            x_m_dot[i] += jac[3 * j + i, k] * qd[k] * (1.0 / 3.0)
    norm_a, norm_c, ok = frame_axes_into(r, axes, x0)
    a, b = axes[0], axes[1]
    x_d = target[0:3]
    r_d = target[3:12].reshape(3, 3)
    forces[:, :, :] = 0.0
    potential = 0.0  # the controller's share of the energy
    if terms[0]:
        grasp_force_into(forces[0], x0, x_m, f_d * squeeze, radii)
        potential += grasp_potential(x0, x_m, f_d * squeeze, radii)
    if terms[1]:
        position_force_into(forces[1], x_m, x_m_dot, x_d, K_px, K_vx, f_d, radii)
        potential += position_potential(x_m, x_d, K_px, f_d)
    if terms[2] and ok:
        attitude_force_into(forces[2], attitude, r, a, b, norm_a, norm_c, r_d, K_X, K_Y)
        potential += attitude_potential(r, r_d, K_X, K_Y)
    torques[:, :] = 0.0
    for k in range(n):  # u_j = J_0j^T F_j, term by term; J_0j is zero outside finger j's columns
        j = FINGER_OF_JOINT[k]
        for term in range(3):
            f = forces[term, j]
            torques[1 + term, k] = jac[3 * j, k] * f[0] + jac[3 * j + 1, k] * f[1] + jac[3 * j + 2, k] * f[2]
        if terms[0]:
            torques[1, k] -= gains[P_C + k] * qd[k]
        torques[0, k] = torques[1, k] + torques[2, k] + torques[3, k]
    return potential, ok


@njit(cache=True, inline="always")  # inlined: a call layer costs 0.2 us a step
def evaluate_with_gravity(
    q, qd, x0, jac, radii, gains, target, terms, parent, placement_rot, placement_pos, axis, mass, lever, squeeze
):
    """evaluate's outputs with u_g (control.gravity) added to u and P_g to the potential when it
    is on: the controller of BlindController (evaluate_with_gravity_into, with its arrays made here)."""
    n = q.shape[0]
    torques, forces = np.empty((4, n)), np.empty((3, 3, 3))
    x_m, x_m_dot, r = np.empty(3), np.empty(3), np.empty((3, 3))
    work = LawWork(np.empty((3, 3)), np.empty((6, 3)), np.empty((2, n, 3)), np.empty(n))
    rot, pos = np.empty((n, 3, 3)), np.empty((n, 3))
    if terms[T_UG] > 0.5:  # u_g's joint frames (only it reads them)
        joint_frames_into(rot, pos, np.empty((2, 3, 3)), q, parent, placement_rot, placement_pos, axis)
    potential, ok = evaluate_with_gravity_into(
        torques,
        forces,
        x_m,
        x_m_dot,
        r,
        work,
        rot,
        pos,
        x0,
        jac,
        qd,
        radii,
        gains,
        target,
        terms,
        parent,
        axis,
        mass,
        lever,
        squeeze,
    )
    return torques, forces, x_m, x_m_dot, r, potential, ok


@njit(cache=True, inline="always")  # inlined: a call layer costs 0.2 us a step
def evaluate_with_gravity_into(
    torques,
    forces,
    x_m,
    x_m_dot,
    r,
    work,
    rot,
    pos,
    x0,
    jac,
    qd,
    radii,
    gains,
    target,
    terms,
    parent,
    axis,
    mass,
    lever,
    squeeze,
):
    """evaluate_into, with u_g (control.gravity) added to u and P_g to the potential when it is on
    (rot, pos: the joint frames at q, which only u_g reads; work a LawWork): the controller of both
    backends. Returns (the potential, ok)."""
    potential, ok = evaluate_into(
        torques, forces, x_m, x_m_dot, r, work.axes, work.attitude, x0, jac, qd, radii, gains, target, terms, squeeze
    )
    if terms[T_UG] > 0.5:
        p_g = compensation_into(work.u_g, work.bodies, rot, pos, x0, jac, terms, parent, axis, mass, lever)
        for k in range(qd.shape[0]):
            torques[0, k] += work.u_g[k]
        potential += p_g
    return potential, ok


@njit(cache=True)
def evaluate_at(
    q, qd, radii, gains, target, terms, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos, mass, lever
):
    """tip_kinematics at q, then evaluate_with_gravity, in one compiled call (BlindController's:
    one dispatch from Python instead of two). Its outputs, then x0."""
    x0, jac, _ = tip_kinematics(q, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos)
    torques, forces, x_m, x_m_dot, r, potential, ok = evaluate_with_gravity(
        q, qd, x0, jac, radii, gains, target, terms, parent, placement_rot, placement_pos, axis, mass, lever, 1.0
    )
    return torques, forces, x_m, x_m_dot, r, potential, ok, x0


@njit(cache=True, inline="always")
def control_into(
    tips, qd, radii, gains, target, terms, hand, work, out_torques, out_forces, out_frame, out_scalars, squeeze
):
    """evaluate_with_gravity_into at the joint frames and tips `tips` (control.kinematics.Tips) into
    the compiled backends' output buffers (torques (4, n), forces (3, 3, 3), frame rows x_M / x_M_dot /
    R~, scalars potential / ok; work a LawWork); returns the torques. squeeze: the reflex's factor on
    the squeeze's f_d (1.0 without it). Nothing is allocated: it runs every control step."""
    potential, ok = evaluate_with_gravity_into(
        out_torques,
        out_forces,
        out_frame[0],
        out_frame[1],
        out_frame[2:5],
        work,
        tips.rot,
        tips.pos,
        tips.x0,
        tips.jl,
        qd,
        radii,
        gains,
        target,
        terms,
        hand.parent,
        hand.axis,
        hand.mass,
        hand.lever,
        squeeze,
    )
    out_scalars[0] = potential
    out_scalars[1] = 1.0 if ok else 0.0
    return out_torques


def controller_potential(x0: np.ndarray, gains: Gains, targets: Targets, radii: np.ndarray, terms=None) -> float:
    """P_s + P_x + P_X + P_Y of the terms that are on, from the fingertip centres x0 (3, 3) alone."""
    terms = terms or Terms()
    x0 = np.ascontiguousarray(x0, dtype=float)
    x_m = virtual_position(x0)
    total = grasp_potential(x0, x_m, gains.f_d, radii) if terms.u_s else 0.0
    total += position_potential(x_m, targets.x_d, gains.K_px, gains.f_d) if terms.u_x else 0.0
    if terms.u_r:
        total += attitude_potential(virtual_frame(x0).r, targets.r_d, gains.K_X, gains.K_Y)
    return float(total)


class ControlOutput(NamedTuple):
    """Everything one evaluation of the controller produced (torques in the order of q).

    A NamedTuple, not a dataclass: it is built on every physics step, and a frozen dataclass
    costs microseconds to construct."""

    u: np.ndarray  # (13,) total torque (27), with u_g when it is on
    u_s: np.ndarray  # (13,) (16), including -C q_dot
    u_x: np.ndarray  # (13,) (18)
    u_r: np.ndarray  # (13,) (26)
    x_m: np.ndarray  # (3,) virtual position (17)
    x_m_dot: np.ndarray  # (3,)
    r_virtual: np.ndarray  # (3, 3) R~ (19)-(21), columns r~_X, r~_Y, r~_Z
    x0: np.ndarray  # (3, 3) fingertip centres
    forces: np.ndarray  # (3, 3, 3) [term s/x/r, finger, xyz]: F_s, F_x, F_r at each fingertip
    potential: float  # P_s + P_x + P_X + P_Y (+ P_g) of the terms that are on [J]


class BlindController:
    """u = u_s + u_x + u_r from q and q_dot only (27) (+ u_g when switched on).

    The call takes joint angles, joint velocities, gains, targets and the term switches (and,
    for u_g, the gravity and object mass it assumes), and nothing else: there is no argument
    through which the object's pose could reach it.
    """

    def __init__(self, kinematics: HandKinematics | None = None) -> None:
        self.kinematics = kinematics or HandKinematics()
        self.radii = self.kinematics.radii
        self._chain = self.kinematics.chain[:6]
        chain = self.kinematics.chain
        self._inertial = (chain.parent, chain.placement_rot, chain.placement_pos, chain.axis, chain.mass, chain.lever)
        # Gains, Targets and Terms are frozen: pack each once, re-pack when a new one arrives.
        self._packed: dict[str, tuple[object, np.ndarray]] = {}
        self._terms: tuple[tuple, np.ndarray] | None = None  # ((terms, gravity, mass), packed)

    def _pack(self, key: str, value, packer) -> np.ndarray:
        cached = self._packed.get(key)
        if cached is None or cached[0] is not value:
            cached = self._packed[key] = (value, packer(value))
        return cached[1]

    def __call__(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        gains: Gains,
        targets: Targets,
        terms: Terms = Terms(),
        gravity=(0.0, 0.0, 0.0),
        object_mass: float = 0.0,
    ) -> ControlOutput:
        key = (terms, tuple(gravity), object_mass)
        if self._terms is None or self._terms[0] != key:  # equal, not the same: gravity is often a new array
            self._terms = (key, pack_terms(terms, gravity, object_mass))
        torques, forces, x_m, x_m_dot, r, potential, ok, x0 = evaluate_at(
            np.asarray(q, dtype=float),
            np.asarray(qd, dtype=float),
            self.radii,
            self._pack("gains", gains, pack_gains),
            self._pack("targets", targets, pack_targets),
            self._terms[1],
            *self._chain,
            *self._inertial[4:],
        )
        if not ok:
            check_tips(x0)  # raises DegenerateGraspError with the reason
        return ControlOutput(torques[0], torques[1], torques[2], torques[3], x_m, x_m_dot, r, x0, forces, potential)
