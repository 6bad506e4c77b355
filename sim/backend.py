"""The interface every simulation backend offers, and the state snapshot it returns.

A backend owns the physical state and steps it with the blind controller's torques; the
controller sees only q and q_dot. The *truth* (object pose, contacts) is exposed here for
display and logging only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numba import njit

from control import BlindController, Gains, Targets, Terms, virtual_frame
from control.errors import BlindgraspError


class SimulationDiverged(BlindgraspError, RuntimeError):
    """The state became non-finite or unphysical; the message says which and when."""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One instant of a run. Fingers in the order index, middle, thumb; world frame throughout."""

    t: float
    q: np.ndarray  # (13,)
    qd: np.ndarray  # (13,)
    u: np.ndarray  # (13,) controller torque (27), including its -C q_dot
    u_terms: np.ndarray  # (3, 13) u_s, u_x, u_r
    tip_forces: np.ndarray  # (3, 3, 3) [term s/x/r, finger, xyz]: what each term asks of each tip
    x0: np.ndarray  # (3, 3) fingertip centres
    x_m: np.ndarray  # (3,) virtual position (17)
    r_virtual: np.ndarray  # (3, 3) virtual frame R~ (19)-(21)
    x_d: np.ndarray  # (3,) target position
    r_d: np.ndarray  # (3, 3) target attitude
    # The truth, never fed to the controller:
    x: np.ndarray  # (3,) object centre
    R: np.ndarray  # (3, 3) object attitude
    v: np.ndarray  # (3,) object linear velocity
    omega: np.ndarray  # (3,) object angular velocity (world frame)
    f: np.ndarray  # (3,) normal force of each fingertip [N] (<= 0: detached)
    dr: np.ndarray  # (3,) deformation Delta r_j (8) [m] (< 0: a gap)
    contact_point: np.ndarray  # (3, 3) p_j = x_0j - (r_j - Delta r_j) n_j
    contact_normal: np.ndarray  # (3, 3) the face's outward normal n_j
    in_contact: np.ndarray  # (3,) bool
    slip: np.ndarray  # (3,) tangential slip distance accumulated at each contact [m]
    energy: float  # kinetic + elastic + the controller's potentials [J]
    constraint_residual: float | None  # rolling-constraint residual (paper backend), else None
    multipliers: np.ndarray | None = None  # (6,) rolling-constraint forces lambda [N] (paper backend)


FACE_AXIS = np.array([0, 1, 1])  # index presses the object's X face, middle and thumb its Y faces (8)
FACE_SIGN = np.array([1.0, 1.0, -1.0])  # +X, +Y, -Y


@njit(cache=True)
def face_geometry(x0: np.ndarray, x: np.ndarray, R: np.ndarray, radii: np.ndarray, half_size: np.ndarray):
    """Delta r_j (8), the outward normals n_j and the contact points p_j, from the true pose.

    Delta r_i = (r_i + D_i) + r_X^T (x - x_0i), Delta r_m = (r_m + W_m) + r_Y^T (x - x_0m),
    Delta r_t = (r_t + W_t) - r_Y^T (x - x_0t).
    """
    normals = np.empty((3, 3))  # row j is n_j
    dr = np.empty(3)
    points = np.empty((3, 3))
    for j in range(3):
        axis = FACE_AXIS[j]
        gap = 0.0
        for i in range(3):
            normals[j, i] = R[i, axis] * FACE_SIGN[j]
            gap += normals[j, i] * (x0[j, i] - x[i])
        dr[j] = radii[j] + half_size[axis] - gap
        for i in range(3):
            points[j, i] = x0[j, i] - (radii[j] - dr[j]) * normals[j, i]
    return dr, normals, points


class Watchdog:
    """Checks each recorded snapshot: finite, no tip through the object, bounded energy and
    constraint residual. With constant targets the total energy never rises (the paper's
    passivity argument); after a change of target or gain it is re-based on the next sample, so
    only growth far beyond that (x GROWTH + MARGIN J: gravity and transients) counts."""

    GROWTH = 10.0
    MARGIN = 0.05  # J
    MAX_RESIDUAL = 1e-5  # rolling-constraint residual (paper backend)

    def __init__(self) -> None:
        self.reference: float | None = None

    def rebase(self) -> None:
        self.reference = None

    def check(self, snap: Snapshot) -> None:
        values = np.concatenate((snap.q, snap.qd, snap.x, snap.R.ravel(), snap.u, snap.f, (snap.energy,)))
        if not np.isfinite(values).all():
            raise SimulationDiverged(f"t = {snap.t:.4f} s: a non-finite value in the state (NaN/Inf)")
        if self.reference is None:
            self.reference = snap.energy
        limit = self.GROWTH * max(self.reference, 0.0) + self.MARGIN
        if snap.energy > limit:
            raise SimulationDiverged(f"t = {snap.t:.4f} s: the energy grows without bound "
                                     f"({snap.energy:.3g} J > {limit:.3g} J)")  # fmt: skip
        if snap.constraint_residual is not None and snap.constraint_residual > self.MAX_RESIDUAL:
            raise SimulationDiverged(f"t = {snap.t:.4f} s: constraint residual {snap.constraint_residual:.2e} "
                                     f"> {self.MAX_RESIDUAL:.0e}")  # fmt: skip


class Backend(ABC):
    """What the CLI and the web app need of a simulation."""

    name: str
    dt: float

    def __init__(self, gains: Gains | None = None, terms: Terms | None = None) -> None:
        self.controller = BlindController()
        self.gains = gains or Gains()
        self.terms = terms or Terms()
        self.targets: Targets | None = None
        self.grasp_frame: tuple[np.ndarray, np.ndarray] | None = None  # (x_M(0), R~(0))
        self.watchdog = Watchdog()

    @property
    @abstractmethod
    def time(self) -> float: ...

    @abstractmethod
    def reset(self, keyframe: str = "paper") -> None:
        """Back to the keyframe; targets become the grasp-time virtual frame (x_M(0), R~(0))."""

    @abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance n physics steps; raises SimulationDiverged when the state goes bad."""

    @abstractmethod
    def snapshot(self) -> Snapshot: ...

    @abstractmethod
    def set_gravity(self, on: bool) -> None: ...

    def checked_snapshot(self) -> Snapshot:
        """snapshot(), passed through the watchdog (raises SimulationDiverged)."""
        snap = self.snapshot()
        self.watchdog.check(snap)
        return snap

    def set_targets(self, targets: Targets) -> None:
        self.targets = targets
        self.watchdog.rebase()

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self.watchdog.rebase()

    def set_terms(self, terms: Terms) -> None:
        self.terms = terms
        self.watchdog.rebase()

    def _init_grasp_frame(self, q: np.ndarray) -> None:
        x0 = self.controller.kinematics.tips(q).x0
        vf = virtual_frame(x0)
        self.grasp_frame = (x0.mean(axis=0), vf.r)
        self.targets = Targets(*self.grasp_frame)
        self.watchdog.rebase()
