"""u_g: a gravity compensation the blind controller can afford (not in the paper; off by default).

    u_g = g(q) + sum_j J_0j^T (-m g / 3),    P_g = -V(q) + m g . x_M      (u_g = -dP_g/dq)

g(q) = dV/dq is the fingers' own gravity torque from the controller's model of the hand (the
same link masses and centres the MJCF gives), V(q) = -sum_b m_b g . c_b; the second part asks
each fingertip to carry a third of the object's weight m g. What it assumes, beyond q and q_dot:
the direction and size of gravity in the hand's frame (the hand's mount is known) and the
object's mass m (known before the grasp). It senses nothing of the object: if m is wrong, or the
object's weight is not shared equally (it is not, away from the symmetric grasp), the rest is
left to u_x as before.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from blindgrasp.control.kinematics import FINGER_OF_JOINT, joint_frames

# The packed term vector the compiled controller reads: the switches, then u_g's assumptions (the
# gravity is also what the forces observer takes the hand's weight to be), then the reflex's switch.
T_US, T_UX, T_UR, T_UG, T_GRAVITY, T_MASS, T_REFLEX, N_TERMS = 0, 1, 2, 3, 4, 7, 8, 9


@njit(cache=True)
def hand_gravity(q, gravity, parent, placement_rot, placement_pos, axis, mass, lever):
    """(g(q) (n,), V(q)): dV/dq and V = -sum_b m_b g . c_b (hand_gravity_into, at q's joint frames,
    with its arrays made here)."""
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    n = q.shape[0]
    torque = np.empty(n)
    energy = hand_gravity_into(torque, np.empty((2, n, 3)), rot, pos, gravity, parent, axis, mass, lever)
    return torque, energy


@njit(cache=True)
def hand_gravity_into(torque, work, rot, pos, gravity, parent, axis, mass, lever):
    """g(q) into torque (n,), from the joint frames rot, pos at q (joint_frames_into); returns V(q).
    work (2, n, 3): its scratch (each body's centre of mass c_b, each joint's world axis z_k).

    dc_b/dq_k = z_k x (c_b - o_k) for each joint k that carries body b (the ancestors of b and b)."""
    n = rot.shape[0]
    c = work[0]
    z = work[1]
    energy = 0.0
    for b in range(n):
        for r in range(3):
            c[b, r] = pos[b, r] + rot[b, r, 0] * lever[b, 0] + rot[b, r, 1] * lever[b, 1] + rot[b, r, 2] * lever[b, 2]
            z[b, r] = rot[b, r, 0] * axis[b, 0] + rot[b, r, 1] * axis[b, 1] + rot[b, r, 2] * axis[b, 2]
        energy -= mass[b] * (gravity[0] * c[b, 0] + gravity[1] * c[b, 1] + gravity[2] * c[b, 2])
    torque[:] = 0.0
    for b in range(n):
        k = b
        while k >= 0:  # -m_b g . (z_k x (c_b - o_k)) = -m_b (c_b - o_k) . (g x z_k)
            d0, d1, d2 = c[b, 0] - pos[k, 0], c[b, 1] - pos[k, 1], c[b, 2] - pos[k, 2]
            gz0 = gravity[1] * z[k, 2] - gravity[2] * z[k, 1]
            gz1 = gravity[2] * z[k, 0] - gravity[0] * z[k, 2]
            gz2 = gravity[0] * z[k, 1] - gravity[1] * z[k, 0]
            torque[k] -= mass[b] * (d0 * gz0 + d1 * gz1 + d2 * gz2)
            k = parent[k]
    return energy


@njit(cache=True)
def compensation(q, x0, jac, terms, parent, placement_rot, placement_pos, axis, mass, lever):
    """(u_g (n,), P_g) for the packed terms (zero when u_g is off): compensation_into, at q's joint
    frames, with its arrays made here."""
    n = q.shape[0]
    u = np.zeros(n)
    if terms[T_UG] < 0.5:
        return u, 0.0
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    potential = compensation_into(u, np.empty((2, n, 3)), rot, pos, x0, jac, terms, parent, axis, mass, lever)
    return u, potential


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def compensation_into(u, work, rot, pos, x0, jac, terms, parent, axis, mass, lever):
    """u_g into u (n,) for the packed terms, from the joint frames rot, pos and the tips x0, jac at q
    (zero when u_g is off); returns P_g. work (2, n, 3): hand_gravity_into's scratch."""
    n = rot.shape[0]
    if terms[T_UG] < 0.5:
        u[:] = 0.0
        return 0.0
    gravity = terms[T_GRAVITY : T_GRAVITY + 3]
    share = -terms[T_MASS] / 3.0  # each tip pushes the object with -m g / 3
    energy = hand_gravity_into(u, work, rot, pos, gravity, parent, axis, mass, lever)
    for k in range(n):
        j = FINGER_OF_JOINT[k]
        for i in range(3):
            u[k] += jac[3 * j + i, k] * share * gravity[i]
    potential = -energy
    for j in range(3):
        for i in range(3):
            potential -= share * gravity[i] * x0[j, i]  # m g . x_M
    return potential


def pack_terms(terms, gravity=(0.0, 0.0, 0.0), object_mass: float = 0.0) -> np.ndarray:
    """(N_TERMS,) the switches u_s, u_x, u_r, u_g, then the gravity [m/s^2] and object mass [kg]
    that u_g assumes, then the reflex's switch (the compiled controller's layout, T_*)."""
    packed = np.zeros(N_TERMS)
    packed[[T_US, T_UX, T_UR, T_UG]] = terms.u_s, terms.u_x, terms.u_r, terms.u_g
    packed[T_GRAVITY : T_GRAVITY + 3] = gravity
    packed[T_MASS] = object_mass
    packed[T_REFLEX] = terms.reflex
    return packed
