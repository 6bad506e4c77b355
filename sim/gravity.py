"""Gravity, which the paper leaves out: its magnitude, the axes the app offers, and the vector of
a scenario's `gravity` (true, false or [gx, gy, gz]). numpy only: a scenario is parsed without
loading a backend."""

from __future__ import annotations

import numpy as np

from blindgrasp.control.errors import ConfigError

GRAVITY = 9.81  # m/s^2, along -z when the gravity switch is on (the paper's model has none)


def gravity_of(gravity) -> np.ndarray:
    """Gravity as a vector [m/s^2] from True (along -z), False, or a vector."""
    if isinstance(gravity, bool | np.bool_):
        return np.array([0.0, 0.0, -GRAVITY]) if gravity else np.zeros(3)
    vector = np.asarray(gravity, dtype=float)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ConfigError(f"gravity: expected true, false or 3 finite numbers, got {gravity!r}")
    return vector


# Where gravity points, in the hand's frame: "-z" is the paper's pose (palm up, fingers up);
# another axis is the hand's mount turned (the controller is told nothing either way).
GRAVITY_AXES = {
    "-z": (0.0, 0.0, -1.0),
    "+z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0),
    "+x": (1.0, 0.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
}
GRAVITY_CHOICES = ("off", *GRAVITY_AXES)  # `blindgrasp run --gravity`


def gravity_along(axis: str | None) -> tuple[float, float, float]:
    """The gravity vector along a GRAVITY_AXES axis, or zero for None / "off"."""
    if axis in (None, "off"):
        return (0.0, 0.0, 0.0)
    if axis not in GRAVITY_AXES:
        raise ConfigError(f"unknown gravity direction {axis!r}; known: {', '.join(GRAVITY_CHOICES)}")
    return tuple(GRAVITY * c for c in GRAVITY_AXES[axis])


def gravity_axis(vector) -> str:
    """The GRAVITY_AXES name of a gravity vector ("-z" when it is off or along no single axis)."""
    for name, axis in GRAVITY_AXES.items():
        if vector[0] * axis[0] + vector[1] * axis[1] + vector[2] * axis[2] > 0.99 * GRAVITY:
            return name
    return "-z"
