"""The compiled kernels' arguments, grouped by meaning (sim/backends/mujoco_kernels.py, paper_kernels.py).

Each group is a NamedTuple of arrays and scalars, which numba takes as one argument: a kernel
reads `law.gains`, not its 23rd positional array, and two groups passed in the wrong order
do not type. The hand model is control.kinematics.HandChain. A backend builds its groups once,
with the arrays they name (the kernels write into those in place); `Law` alone is rebuilt
when the settings change (their packed arrays are new then).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types
from numba.core.errors import TypingError
from numba.extending import overload

from blindgrasp.control.force_observer import Feel
from blindgrasp.control.kinematics import HandChain, Tips, new_tips
from blindgrasp.control.law import LawWork, new_law_work
from blindgrasp.control.observer import Known, ObserverWork
from blindgrasp.control.steer import SteerWork
from blindgrasp.sim.backends.hand_dynamics import Bodies, new_bodies


def entry_point(kernel, args: tuple):
    """The compiled entry of numba's `kernel` for the types of `args` (loaded from the cache or
    compiled if need be). numba types a NamedTuple argument in Python at every call (about 1 us
    each: 10 us a call of a backend's kernel, where the flat lists took 3); the entry skips that,
    and is only for arguments of exactly these types: the same groups (their arrays keep dtype,
    rank and layout), ints, and float64 rows."""
    return kernel.compile(tuple(kernel.typeof_pyval(a) for a in args))


class Law(NamedTuple):
    """The controller's inputs besides q, q_dot and the hand (control/law.py: control_into)."""

    radii: np.ndarray  # (3,) the fingertip radii r_j the controller assumes [m]
    gains: np.ndarray  # pack_gains
    target: np.ndarray  # pack_targets: the set-point's (a kernel steering the object gives the law others)
    terms: np.ndarray  # pack_terms: the switches, and the gravity and mass u_g assumes


class LawOut(NamedTuple):
    """The controller's outputs at its last evaluation, written by the kernels; and its scratch
    (written at each evaluation before it is read: not state, and no snapshot holds it)."""

    torques: np.ndarray  # (4, NQ)
    forces: np.ndarray  # (3, 3, 3)
    frame: np.ndarray  # (5, 3): x_M, x_M_dot, R~
    scalars: np.ndarray  # (2,): the potential, ok
    tips: Tips  # scratch: the joint frames and tips at a control step's q (the law's, the observers') or a sample's
    work: LawWork  # scratch: the law's own (control/law.py)


def new_law_out(nq: int) -> LawOut:
    return LawOut(np.zeros((4, nq)), np.zeros((3, 3, 3)), np.zeros((5, 3)), np.zeros(2), new_tips(nq), new_law_work(nq))


class SampleWork(NamedTuple):
    """A sample row's scratch (MuJoCo's mj_sample; the joint frames and tips are LawOut.tips), written
    before it is read in each sample: not state."""

    bodies: Bodies  # the fingers' bodies for their energies (hand_dynamics.energies_of_frames_into)
    R: np.ndarray  # (3, 3) the object's rotation
    dr: np.ndarray  # (3,) Delta r_j (8) (fingertip.face_geometry_into)
    normals: np.ndarray  # (3, 3) n_j
    points: np.ndarray  # (3, 3) p_j, then MuJoCo's contact points moved onto the faces
    f: np.ndarray  # (3,) the normal forces of the contact solve
    f_true: np.ndarray  # (3, 3) the forces on the tips in the faces' axes
    active: np.ndarray  # (3,) 1.0 where MuJoCo has the tip on the object
    on_tip: np.ndarray  # (3,) one contact's force on its tip, world frame
    stored: np.ndarray  # (3,) the Delta r_j whose spring holds energy


def new_sample_work(nq: int) -> SampleWork:
    dr, f, active, on_tip, stored = (np.zeros(3) for _ in range(5))
    R, normals, points, f_true = (np.zeros((3, 3)) for _ in range(4))
    return SampleWork(new_bodies(nq), R, dr, normals, points, f, f_true, active, on_tip, stored)


class Physics(NamedTuple):
    """The physical fingertips, object and gravity, as the physics and the sample rows see them."""

    radii: np.ndarray  # (3,) r_j [m]
    half: np.ndarray  # (3,) the object's half-extents [m]
    mass: float  # the object's mass [kg]
    inertia: np.ndarray  # (3,) its body-frame inertia diagonal [kg m^2]
    gravity: np.ndarray  # (3,) [m/s^2], changed in place
    sample: SampleWork | None  # scratch of MuJoCo's sample rows (None on the paper's model, whose rows make theirs)


class Push(NamedTuple):
    """The push on the object (sim/backends/push.py)."""

    params: np.ndarray  # new_push(): a constant wrench or a spring to an anchor
    wrench: np.ndarray  # (6,) the wrench of the last step, written by the kernels
    R: np.ndarray  # (3, 3) scratch: the object's rotation (MuJoCo's, from its quaternion)
    turn: np.ndarray  # (3, 3) scratch: push_wrench_into's R_anchor R^T
    angle: np.ndarray  # (3,) scratch: and its rotation vector


class Felt(NamedTuple):
    """The forces observer (control/force_observer.py)."""

    state: np.ndarray  # (force_observer.STATE_SIZE,)
    feel: Feel
    switches: np.ndarray  # force_observer.new_switches(): on, slip-aware (changed in place)
    terms: np.ndarray  # (3, NQ) scratch: p, C^T q_dot, g (force_observer.momentum_terms_into)
    work: np.ndarray  # (NQ, force_observer.WORK_COLUMNS) its scratch


class Observer(NamedTuple):
    """The blind observer (control/observer.py), the object steering on its estimate (control/steer.py)
    and the forces observer."""

    state: np.ndarray  # (observer.STATE_SIZE,)
    known: Known
    dt: float  # the observer's step: control_every * dt
    command: np.ndarray  # (steer.COMMAND_SIZE,) the targets the law is given steering the object
    goal: np.ndarray  # (steer.GOAL_SIZE,) pack_goal
    felt: Felt
    work: ObserverWork  # the blind observer's scratch (observer_step: written before it is read, not state)
    steering: SteerWork  # the steering's scratch (steer_into; likewise)


class Mujoco(NamedTuple):
    """MuJoCo's model and data as the kernels reach them: addresses, offsets and array views."""

    step_fn: int  # mj_step's C address
    m_ptr: int  # the mjModel's address
    d_ptr: int  # the mjData's
    offs: np.ndarray  # mjData's and mjContact's field offsets (sim/backends/mujoco_native.py)
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xfrc: np.ndarray  # xfrc_applied
    obj_body: int  # the object's body, and its free joint's qpos and dof addresses
    obj_qpos: int
    obj_dof: int
    steps: np.ndarray  # (1,) int64: the step count


class Contacts(NamedTuple):
    """The fingertip contacts in MuJoCo: which geom is whose tip, the law's per-pair solref, the slip."""

    finger_of_geom: np.ndarray  # (ngeom,) int64: finger j of a tip geom, -1 for another
    pair_of_finger: np.ndarray  # (3,) int: finger j's contact pair
    pair_solref: np.ndarray  # (npair, 2) the model's, written each step by the contact law
    slip: np.ndarray  # (3,) the slip integrated from the contact solve [m]
    slip_t: np.ndarray  # (1,) the time of its last update [s]


class MujocoGroups(NamedTuple):
    """A MujocoBackend's kernel arguments, by name (its kernel_groups(): the bench times the kernels with them)."""

    mj: Mujoco
    contacts: Contacts
    hand: object  # control.kinematics.HandChain
    law: Law
    out: LawOut
    physics: Physics
    push: Push
    observer: Observer


GROUP_OF_ROLE = {
    "mj": Mujoco,
    "contacts": Contacts,
    "hand": HandChain,
    "law": Law,
    "out": LawOut,
    "physics": Physics,
    "push": Push,
    "observer": Observer,
}


def in_roles(roles: str, *groups):
    """The groups, each checked to be the group its role names (roles: the roles, space-separated,
    as GROUP_OF_ROLE names them). A kernel's first line: in a kernel the check is made at typing, so
    groups passed in each other's places are refused at once, naming the role, before numba compiles
    anything for the wrong types (Law and Physics, say, both begin with radii: numba would compile
    the kernel's callees for 10-20 s before it found a field the other lacks)."""
    for role, group in zip(roles.split(), groups, strict=True):
        if not isinstance(group, GROUP_OF_ROLE[role]):
            raise TypeError(f"`{role}` must be a {GROUP_OF_ROLE[role].__name__}, not a {type(group).__name__}")
    return groups


@overload(in_roles, prefer_literal=True)
def _in_roles_typed(roles, *groups):
    if not isinstance(roles, types.StringLiteral):
        return None  # numba then types the call with the roles as a literal
    if len(groups) == 1 and isinstance(groups[0], types.StarArgTuple):
        groups = groups[0].types
    names = roles.literal_value.split()
    if len(names) != len(groups):
        raise TypingError(f"in_roles: {len(names)} roles for {len(groups)} groups")
    for role, group in zip(names, groups, strict=True):
        expected = GROUP_OF_ROLE[role]
        if getattr(group, "instance_class", None) is not expected:
            raise TypingError(f"`{role}` must be a {expected.__name__}, not {group}")
    return lambda roles, *groups: groups
