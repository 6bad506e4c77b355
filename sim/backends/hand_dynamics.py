"""The fingers' rigid-body dynamics, compiled: mass matrix H(q), bias h(q, q_dot), gravity's energy.

The same serial chains as the controller's kinematics (control.kinematics.HandChain, read from
Pinocchio's model of the MJCF), with each joint's body: mass, centre of mass and inertia. For
body b, moved by joint b, with world axis z_k and origin o_k of each joint k that carries it:
    H = sum_b  J_v,b^T m_b J_v,b + J_w,b^T I_b J_w,b,   J_v,b[:, k] = z_k x (c_b - o_k), J_w,b[:, k] = z_k
    h = H q_ddot + ... at q_ddot = 0: the recursive Newton-Euler pass (Coriolis, centrifugal and
        gravity terms, Pinocchio's rnea(q, q_dot, 0)), the base accelerating at -g
Pinocchio is the reference (the tests compare to 1e-12); a Pinocchio call per physics step would
cost more than the rest of the paper backend's step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from blindgrasp.control.kinematics import joint_frames


class Bodies(NamedTuple):
    """The bodies' world quantities at one q (_world_bodies_into) and their velocities
    (energies_of_frames_into), as the sample rows keep them: scratch, written before it is read."""

    z: np.ndarray  # (n, 3) the joints' world axes
    c: np.ndarray  # (n, 3) the bodies' centres of mass
    inertia_w: np.ndarray  # (n, 3, 3) their inertias about them, world frame
    w: np.ndarray  # (n, 3) their angular velocities
    vo: np.ndarray  # (n, 3) the velocity of each joint's origin


@njit(cache=True)
def new_bodies(n: int) -> Bodies:
    return Bodies(np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3)))


@njit(cache=True)
def _world_bodies(rot, pos, axis, lever, inertia):
    """World axes z (n, 3), centres of mass c (n, 3) and inertias about them (n, 3, 3)."""
    n = rot.shape[0]
    z = np.empty((n, 3))
    c = np.empty((n, 3))
    inertia_w = np.empty((n, 3, 3))
    _world_bodies_into(z, c, inertia_w, rot, pos, axis, lever, inertia)
    return z, c, inertia_w


@njit(cache=True)
def _world_bodies_into(z, c, inertia_w, rot, pos, axis, lever, inertia):
    """_world_bodies into the arrays given."""
    for b in range(rot.shape[0]):
        for r in range(3):
            z[b, r] = rot[b, r, 0] * axis[b, 0] + rot[b, r, 1] * axis[b, 1] + rot[b, r, 2] * axis[b, 2]
            c[b, r] = pos[b, r] + rot[b, r, 0] * lever[b, 0] + rot[b, r, 1] * lever[b, 1] + rot[b, r, 2] * lever[b, 2]
        for r in range(3):
            for s in range(3):
                total = 0.0
                for i in range(3):
                    for j in range(3):
                        total += rot[b, r, i] * inertia[b, i, j] * rot[b, s, j]
                inertia_w[b, r, s] = total


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def mass_matrix(q, parent, placement_rot, placement_pos, axis, mass, lever, inertia):
    """H(q) (n, n), symmetric."""
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    z, c, inertia_w = _world_bodies(rot, pos, axis, lever, inertia)
    n = q.shape[0]
    H = np.zeros((n, n))
    jv = np.zeros((n, 3))  # J_v,b columns (only the ancestors of b are non-zero)
    chain = np.empty(n, dtype=np.int64)
    for b in range(n):
        depth = 0
        k = b
        while k >= 0:
            chain[depth] = k
            depth += 1
            k = parent[k]
        for i in range(depth):
            k = chain[i]
            jv[k, 0], jv[k, 1], jv[k, 2] = _cross(
                z[k, 0], z[k, 1], z[k, 2], c[b, 0] - pos[k, 0], c[b, 1] - pos[k, 1], c[b, 2] - pos[k, 2]
            )
        for i in range(depth):
            k = chain[i]
            for j in range(depth):
                m = chain[j]
                lin = jv[k, 0] * jv[m, 0] + jv[k, 1] * jv[m, 1] + jv[k, 2] * jv[m, 2]
                ang = 0.0
                for r in range(3):
                    for s in range(3):
                        ang += z[k, r] * inertia_w[b, r, s] * z[m, s]
                H[k, m] += mass[b] * lin + ang
    return H


@njit(cache=True)
def bias(q, qd, gravity, parent, placement_rot, placement_pos, axis, mass, lever, inertia):
    """h(q, q_dot) (n,): the joint torques that hold q_ddot = 0 (Coriolis, centrifugal, gravity)."""
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    z, c, inertia_w = _world_bodies(rot, pos, axis, lever, inertia)
    n = q.shape[0]
    w = np.zeros((n, 3))  # angular velocity of each body
    alpha = np.zeros((n, 3))  # its angular acceleration at q_ddot = 0
    acc = np.zeros((n, 3))  # linear acceleration of each joint's origin
    force = np.zeros((n, 3))  # m a_c of each body
    torque = np.zeros((n, 3))  # I alpha + w x I w about each centre of mass
    for b in range(n):
        p = parent[b]
        spin = z[b] * qd[b]
        if p < 0:
            w[b] = spin
            acc[b] = -gravity  # the base accelerates up at g: gravity's share of h
        else:
            w[b] = w[p] + spin
            cx, cy, cz = _cross(w[p, 0], w[p, 1], w[p, 2], spin[0], spin[1], spin[2])
            alpha[b, 0], alpha[b, 1], alpha[b, 2] = alpha[p, 0] + cx, alpha[p, 1] + cy, alpha[p, 2] + cz
            d = pos[b] - pos[p]
            t0, t1, t2 = _cross(alpha[p, 0], alpha[p, 1], alpha[p, 2], d[0], d[1], d[2])
            u0, u1, u2 = _cross(w[p, 0], w[p, 1], w[p, 2], d[0], d[1], d[2])
            v0, v1, v2 = _cross(w[p, 0], w[p, 1], w[p, 2], u0, u1, u2)
            acc[b, 0], acc[b, 1], acc[b, 2] = acc[p, 0] + t0 + v0, acc[p, 1] + t1 + v1, acc[p, 2] + t2 + v2
        r = c[b] - pos[b]  # (a 3-vector: numba makes these without BLAS)
        t0, t1, t2 = _cross(alpha[b, 0], alpha[b, 1], alpha[b, 2], r[0], r[1], r[2])
        u0, u1, u2 = _cross(w[b, 0], w[b, 1], w[b, 2], r[0], r[1], r[2])
        v0, v1, v2 = _cross(w[b, 0], w[b, 1], w[b, 2], u0, u1, u2)
        force[b, 0] = mass[b] * (acc[b, 0] + t0 + v0)
        force[b, 1] = mass[b] * (acc[b, 1] + t1 + v1)
        force[b, 2] = mass[b] * (acc[b, 2] + t2 + v2)
        iw = np.zeros(3)
        ia = np.zeros(3)
        for r in range(3):
            for s in range(3):
                iw[r] += inertia_w[b, r, s] * w[b, s]
                ia[r] += inertia_w[b, r, s] * alpha[b, s]
        g0, g1, g2 = _cross(w[b, 0], w[b, 1], w[b, 2], iw[0], iw[1], iw[2])
        torque[b, 0], torque[b, 1], torque[b, 2] = ia[0] + g0, ia[1] + g1, ia[2] + g2
    h = np.zeros(n)
    for b in range(n):  # each body's wrench, about each joint that carries it, along that joint's axis
        k = b
        while k >= 0:
            r0, r1, r2 = c[b, 0] - pos[k, 0], c[b, 1] - pos[k, 1], c[b, 2] - pos[k, 2]
            m0, m1, m2 = _cross(r0, r1, r2, force[b, 0], force[b, 1], force[b, 2])
            h[k] += z[k, 0] * (m0 + torque[b, 0]) + z[k, 1] * (m1 + torque[b, 1]) + z[k, 2] * (m2 + torque[b, 2])
            k = parent[k]
    return h


@njit(cache=True)
def gravity_energy(q, gravity, parent, placement_rot, placement_pos, axis, mass, lever):
    """The links' potential energy in gravity, -sum_b m_b g . c_b (zero with gravity off)."""
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    total = 0.0
    for b in range(q.shape[0]):
        for r in range(3):
            cb = pos[b, r] + rot[b, r, 0] * lever[b, 0] + rot[b, r, 1] * lever[b, 1] + rot[b, r, 2] * lever[b, 2]
            total -= mass[b] * gravity[r] * cb
    return total


def chain_args(chain) -> tuple:
    """The HandChain arrays these kernels take, in their order."""
    return (chain.parent, chain.placement_rot, chain.placement_pos, chain.axis, chain.mass, chain.lever, chain.inertia)


@njit(cache=True)
def kinetic_energy(q, qd, parent, placement_rot, placement_pos, axis, mass, lever, inertia):
    """1/2 q_dot^T H q_dot, by one pass of body velocities (no H): each sample's energy read-out."""
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    return energies_of_frames(rot, pos, qd, np.zeros(3), parent, axis, mass, lever, inertia)[0]


@njit(cache=True)
def energies_of_frames(rot, pos, qd, gravity, parent, axis, mass, lever, inertia):
    """(kinetic energy, gravity's potential energy) of the fingers from joint frames already computed
    (energies_of_frames_into, with its scratch made here)."""
    return energies_of_frames_into(new_bodies(rot.shape[0]), rot, pos, qd, gravity, parent, axis, mass, lever, inertia)


@njit(cache=True)
def energies_of_frames_into(bodies, rot, pos, qd, gravity, parent, axis, mass, lever, inertia):
    """energies_of_frames with its scratch in bodies (a Bodies): no new array (each sample row takes it)."""
    z, c, inertia_w, w, vo = bodies.z, bodies.c, bodies.inertia_w, bodies.w, bodies.vo
    _world_bodies_into(z, c, inertia_w, rot, pos, axis, lever, inertia)
    n = rot.shape[0]
    potential = 0.0
    for b in range(n):
        potential -= mass[b] * (gravity[0] * c[b, 0] + gravity[1] * c[b, 1] + gravity[2] * c[b, 2])
    total = 0.0
    for b in range(n):
        p = parent[b]
        for r in range(3):
            w[b, r] = (w[p, r] if p >= 0 else 0.0) + z[b, r] * qd[b]
        if p >= 0:
            d0, d1, d2 = pos[b, 0] - pos[p, 0], pos[b, 1] - pos[p, 1], pos[b, 2] - pos[p, 2]
            u0, u1, u2 = _cross(w[p, 0], w[p, 1], w[p, 2], d0, d1, d2)
            vo[b, 0], vo[b, 1], vo[b, 2] = vo[p, 0] + u0, vo[p, 1] + u1, vo[p, 2] + u2
        else:  # a root: its origin is fixed
            vo[b, 0], vo[b, 1], vo[b, 2] = 0.0, 0.0, 0.0
        r0, r1, r2 = c[b, 0] - pos[b, 0], c[b, 1] - pos[b, 1], c[b, 2] - pos[b, 2]
        u0, u1, u2 = _cross(w[b, 0], w[b, 1], w[b, 2], r0, r1, r2)
        vc0, vc1, vc2 = vo[b, 0] + u0, vo[b, 1] + u1, vo[b, 2] + u2
        spin = 0.0
        for r in range(3):
            for s in range(3):
                spin += w[b, r] * inertia_w[b, r, s] * w[b, s]
        total += 0.5 * (mass[b] * (vc0 * vc0 + vc1 * vc1 + vc2 * vc2) + spin)
    return total, potential
