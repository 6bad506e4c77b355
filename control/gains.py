"""Gains (Table I), targets (x_d, R~_d) and the switches of the three control terms."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.rotations import check_rotation, rotation_about, rotation_from_vector_deg, rotation_vector

# Bounds a user (GUI, scenario file) may set; wide enough for any experiment, narrow enough that
# a typo (f_d = 1e6) is caught before it reaches the physics.
GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "f_d": (1e-3, 20.0),  # N; strictly positive: (16) is a squeeze
    "K_px": (0.0, 1e4),  # N/m
    "K_vx": (0.0, 1e3),  # N s/m
    "K_X": (0.0, 1e3),  # N m (per unit of r~ error)
    "K_Y": (0.0, 1e3),
    "C_i": (1e-5, 10.0),  # N m s/rad; strictly positive: it is all the damping there is
    "C_m": (1e-5, 10.0),
    "C_t": (1e-5, 10.0),
}
GAIN_SIZES = {"f_d": 1, "K_px": 3, "K_vx": 3, "K_X": 3, "K_Y": 3, "C_i": 4, "C_m": 4, "C_t": 5}
GAIN_UNITS = {
    "f_d": "N",
    "K_px": "N/m",
    "K_vx": "N s/m",
    "K_X": "N m",
    "K_Y": "N m",
    "C_i": "N m s/rad",
    "C_m": "N m s/rad",
    "C_t": "N m s/rad",
}


def _vec(values, n: int, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.shape == (1,) and n > 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,):
        raise ConfigError(f"gain {name}: expected {n} numbers (the diagonal), got shape {arr.shape}")
    lo, hi = GAIN_BOUNDS[name]
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"gain {name}: must be finite, got {arr.tolist()}")
    if np.any(arr < lo) or np.any(arr > hi):
        raise ConfigError(f"gain {name}: each entry must lie in [{lo:g}, {hi:g}], got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, kw_only=True, eq=False)
class Gains:
    """Controller gains, Table I defaults. Matrices are diagonal and stored as their diagonals.

    f_d: desired grasp force [N]; K_px, K_vx: virtual-position stiffness and damping (18);
    K_X, K_Y: virtual-attitude stiffness (22); C_i, C_m, C_t: joint damping of each finger (16).
    """

    f_d: float = 1.0
    K_px: np.ndarray = field(default_factory=lambda: np.array([250.0, 250.0, 300.0]))
    K_vx: np.ndarray = field(default_factory=lambda: np.zeros(3))
    K_X: np.ndarray = field(default_factory=lambda: np.full(3, 2.5))
    K_Y: np.ndarray = field(default_factory=lambda: np.full(3, 2.5))
    C_i: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.5, 1.0, 0.8]) * 1e-2)
    C_m: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.5, 1.0, 0.8]) * 1e-2)
    C_t: np.ndarray = field(default_factory=lambda: np.array([1.8, 1.5, 1.5, 1.0, 0.8]) * 1e-2)

    def __post_init__(self) -> None:
        f_d = _vec(self.f_d, 1, "f_d")[0]
        object.__setattr__(self, "f_d", float(f_d))
        for name, n in GAIN_SIZES.items():
            if n > 1:
                object.__setattr__(self, name, _vec(getattr(self, name), n, name))

    @property
    def joint_damping(self) -> np.ndarray:
        """diag(C_i, C_m, C_t) as one (13,) vector, fingers in the order index, middle, thumb."""
        return np.concatenate([self.C_i, self.C_m, self.C_t])

    def damping(self, terms: Terms) -> np.ndarray:
        """The -C q_dot of (16) in force: C when u_s is on, zero when it is off (13,)."""
        return self.joint_damping if terms.u_s else np.zeros(self.joint_damping.shape)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Gains):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k)) for k in GAIN_SIZES)

    __hash__ = None  # mutable-looking arrays inside: compare, do not hash

    def replace(self, **changes) -> Gains:
        """A copy with some gains changed (validated like the constructor)."""
        unknown = set(changes) - set(GAIN_SIZES)
        if unknown:
            raise ConfigError(f"unknown gain(s) {sorted(unknown)}; known: {list(GAIN_SIZES)}")
        return dataclasses.replace(self, **changes)


# How far a target may lie from the grasp-time virtual frame (x_M(0), R~(0)).
# A scenario file (or a sweep) may state targets up to TARGET_LIMIT: beyond the reachable
# workspace on purpose, since mapping where the grasp fails is a study of its own; beyond it no
# posture of this hand is meaningful (the object is 35 mm). Targets a person gives live (gizmo,
# panel) are clamped to REACHABLE: what this hand follows without losing the object.
TARGET_LIMIT_OFFSET_M = 0.05
TARGET_LIMIT_TURN_DEG = 90.0
REACHABLE_OFFSET_M = 0.015
REACHABLE_TURN_DEG = 30.0


@dataclass(frozen=True)
class Targets:
    """Desired virtual position x_d [m] and desired virtual attitude R~_d = [r~_Xd r~_Yd r~_Zd]."""

    x_d: np.ndarray
    r_d: np.ndarray

    def __post_init__(self) -> None:
        x_d = np.asarray(self.x_d, dtype=float).reshape(-1)
        if x_d.shape != (3,) or not np.all(np.isfinite(x_d)):
            raise ConfigError(f"x_d: expected 3 finite numbers, got {np.asarray(self.x_d).tolist()}")
        x_d.flags.writeable = False
        r_d = check_rotation(self.r_d, "R~_d").copy()
        r_d.flags.writeable = False
        object.__setattr__(self, "x_d", x_d)
        object.__setattr__(self, "r_d", r_d)

    @classmethod
    def relative(
        cls, x_m0: np.ndarray, r_virtual0: np.ndarray, offset=(0.0, 0.0, 0.0), axis=(0, 0, 1), deg=0.0
    ) -> Targets:
        """x_d = x_M(0) + offset, R~_d = Rot(axis, deg) . R~(0): targets relative to the grasp."""
        return cls(np.asarray(x_m0, float) + np.asarray(offset, float), rotation_about(axis, deg) @ r_virtual0)

    @classmethod
    def from_turn(cls, grasp_frame, offset, turn_deg) -> Targets:
        """x_d = x_M(0) + offset, R~_d = Rot(turn) . R~(0), turn a rotation vector in degrees."""
        x_m0, r0 = grasp_frame
        return cls(np.asarray(x_m0, float) + np.asarray(offset, float), rotation_from_vector_deg(turn_deg) @ r0)

    def as_turn(self, grasp_frame) -> tuple[np.ndarray, np.ndarray]:
        """(x_d - x_M(0) [m], the rotation vector of R~_d R~(0)^T [deg]): the inverse of from_turn."""
        x_m0, r0 = grasp_frame
        return self.x_d - x_m0, np.degrees(rotation_vector(self.r_d @ r0.T))


def clamp_targets(targets: Targets, grasp_frame) -> tuple[Targets, str | None]:
    """Keep a live target inside the reachable workspace around the grasp; say so when clamped."""
    offset, turn = targets.as_turn(grasp_frame)
    notes = []
    norm = float(np.linalg.norm(offset))
    if norm > REACHABLE_OFFSET_M:
        offset = offset * (REACHABLE_OFFSET_M / norm)
        notes.append(f"x_d clamped to {REACHABLE_OFFSET_M * 1e3:.0f} mm from x_M(0)")
    angle = float(np.linalg.norm(turn))
    if angle > REACHABLE_TURN_DEG:
        turn = turn * (REACHABLE_TURN_DEG / angle)
        notes.append(f"R~_d clamped to {REACHABLE_TURN_DEG:.0f} deg from R~(0)")
    if not notes:
        return targets, None
    return Targets.from_turn(grasp_frame, offset, turn), "; ".join(notes) + " (the reachable workspace)"


@dataclass(frozen=True)
class Terms:
    """Which terms of (27) are on: u_s (16), u_x (18), u_r (26); and u_g, the gravity
    compensation that is not the paper's (control/gravity.py), off unless asked for; and reflex,
    which raises the squeeze of (16) when a finger nears its friction cone (control/force_observer.py;
    not the paper's either, off unless asked for)."""

    u_s: bool = True
    u_x: bool = True
    u_r: bool = True
    u_g: bool = False
    reflex: bool = False


TERM_NAMES = tuple(f.name for f in dataclasses.fields(Terms))  # the switches, in this order everywhere
# What the set-points steer: "virtual", the virtual frame (the paper's), or "object", the object
# itself through targets corrected from the blind observer (control/steer.py).
STEER_MODES = ("virtual", "object")
