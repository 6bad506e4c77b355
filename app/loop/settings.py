"""The settings in force: what the controller and the physics are given, and how a history row
records them (so that a branch from any recorded instant runs with what was in force then)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blindgrasp.control import Gains, Targets, Terms
from blindgrasp.control.gains import STEER_MODES, TERM_NAMES
from blindgrasp.control.law import N_PACKED_GAINS, pack_gains, pack_targets, unpack_gains, unpack_targets


@dataclass(frozen=True)
class Settings:
    """What the controller and the physics are given: targets, gains, term switches, gravity, and
    what the set-points steer."""

    targets: Targets
    gains: Gains
    terms: Terms
    gravity: tuple  # the gravity vector [m/s^2], zero when off
    steer: str = "virtual"  # what the set-points steer (control/steer.py): "virtual" (the paper's) or "object"

    @property
    def gravity_on(self) -> bool:
        return any(g != 0.0 for g in self.gravity)


SETTINGS_COLUMNS = {
    "targets": ((12,), np.float64),
    "gains": ((N_PACKED_GAINS,), np.float64),
    "terms": ((len(TERM_NAMES),), np.float64),
    "gravity": ((3,), np.float64),
    "steer": ((), np.float64),  # the index in STEER_MODES
}


def settings_row(settings: Settings) -> dict[str, np.ndarray]:
    """The settings as the values of SETTINGS_COLUMNS."""
    return {
        "targets": pack_targets(settings.targets),
        "gains": pack_gains(settings.gains),
        "terms": np.array([getattr(settings.terms, name) for name in TERM_NAMES], dtype=float),
        "gravity": np.asarray(settings.gravity),
        "steer": float(STEER_MODES.index(settings.steer)),
    }


def settings_of(row) -> Settings:
    """The settings recorded in a row (the inverse of settings_row)."""
    terms = Terms(*(bool(v) for v in row["terms"]))
    gravity = tuple(float(g) for g in row["gravity"])
    steer = STEER_MODES[int(row["steer"])]
    return Settings(unpack_targets(row["targets"]), unpack_gains(row["gains"]), terms, gravity, steer)
