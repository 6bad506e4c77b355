"""Gains (Table I), targets (x_d, R~_d) and the switches of the three control terms."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from control.errors import ConfigError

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


@dataclass(frozen=True, kw_only=True)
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

    def replace(self, **changes) -> Gains:
        """A copy with some gains changed (validated like the constructor)."""
        unknown = set(changes) - set(GAIN_SIZES)
        if unknown:
            raise ConfigError(f"unknown gain(s) {sorted(unknown)}; known: {list(GAIN_SIZES)}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float | list[float]]:
        return {k: (self.f_d if k == "f_d" else getattr(self, k).tolist()) for k in GAIN_SIZES}


def rotation_about(axis, deg: float) -> np.ndarray:
    """Rot(axis, deg): the rotation matrix of ``deg`` degrees about ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ConfigError(f"rotation axis must be a finite non-zero vector, got {axis.tolist()}")
    k = axis / norm
    th = np.deg2rad(deg)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(th) * kx + (1.0 - np.cos(th)) * (kx @ kx)


def _check_rotation(r: np.ndarray, name: str) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ConfigError(f"{name}: expected a finite 3x3 rotation matrix")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise ConfigError(f"{name}: not a proper rotation (R^T R != I or det < 0)")
    return r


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
        r_d = _check_rotation(self.r_d, "R~_d").copy()
        r_d.flags.writeable = False
        object.__setattr__(self, "x_d", x_d)
        object.__setattr__(self, "r_d", r_d)

    @classmethod
    def relative(
        cls, x_m0: np.ndarray, r_virtual0: np.ndarray, offset=(0.0, 0.0, 0.0), axis=(0, 0, 1), deg=0.0
    ) -> Targets:
        """x_d = x_M(0) + offset, R~_d = Rot(axis, deg) . R~(0): targets relative to the grasp."""
        return cls(np.asarray(x_m0, float) + np.asarray(offset, float), rotation_about(axis, deg) @ r_virtual0)


@dataclass(frozen=True)
class Terms:
    """Which terms of (27) are on: u_s (16), u_x (18), u_r (26)."""

    u_s: bool = True
    u_x: bool = True
    u_r: bool = True
