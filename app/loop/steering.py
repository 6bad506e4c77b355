"""Your steering kept as a scenario: every set-point, push and setting the live models were given
since the last reset, at the simulated instant they got it, written as a scenario TOML (the
existing format, with its [[change]] table: sim/scenario.py) that `blindgrasp run --scenario`
plays again to the same arrays on the same backend.

The log is the simulation thread's (LoopState.steering): the loop's handlers and the lockstep's
timeline tell it what they gave the primary model and when (its step count times its step, the
instant a scenario event lands on again: sim.scenario.step_of). Pushes are kept as the wrench in
force, piecewise constant, one [[disturbance]] a piece (overlapping taps are their sum); the
push gizmo's spring is not a scenario's and makes the file inexact (it says so).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from blindgrasp.control.gains import GAIN_SIZES, TERM_NAMES, Gains, Targets, Terms
from blindgrasp.control.rotations import rotation_vector

KINDS = ("targets", "gains", "terms", "gravity", "steer", "speed", "wrench")
SETTING_KINDS = ("gains", "terms", "gravity", "steer", "speed")


@dataclasses.dataclass(frozen=True)
class Event:
    t: float  # s: the primary model's steps x its dt
    kind: str  # one of KINDS
    value: object


class SteeringLog:
    """What the live models were given since the start (a reset), in order."""

    def __init__(self) -> None:
        self.keyframe = "paper"
        self.events: list[Event] = []
        self.inexact: set[str] = set()  # what a scenario cannot hold that was used (the push gizmo)

    def restart(self, keyframe: str, settings, speed: float) -> None:
        """A reset: the start posture, the settings in force then (at t = 0)."""
        self.keyframe = keyframe
        self.events = []
        self.inexact = set()
        self.settings(0.0, settings, speed)

    def settings(self, t: float, settings, speed: float | None = None, wrench=None) -> None:
        """Every setting in force at t (a start, a branch), and the push wrench then."""
        for kind in ("gains", "terms", "gravity", "steer", "targets"):
            self.add(t, kind, getattr(settings, kind))
        self.add(t, "wrench", np.zeros(6) if wrench is None else wrench)
        if speed is not None:
            self.add(t, "speed", speed)

    def add(self, t: float, kind: str, value) -> None:
        if kind == "wrench":
            value = np.array(value, dtype=float)
            last = self._last("wrench")
            if last is not None and np.array_equal(last.value, value):
                return
        elif kind == "gravity":
            value = tuple(float(g) for g in value)
        self.events.append(Event(float(t), kind, value))

    def _last(self, kind: str) -> Event | None:
        return next((e for e in reversed(self.events) if e.kind == kind), None)

    def truncate(self, t: float) -> None:
        """Forget what came after t (a branch from a recorded instant)."""
        self.events = [e for e in self.events if e.t <= t + 1e-12]

    # -- the scenario -------------------------------------------------------------------------------
    def table(self, name: str, end_t: float, grasp_frame) -> dict:
        """The scenario's TOML table: start settings at the top, then its set-points, its pushes
        as [[disturbance]] pieces and its [[change]]s, to `end_t` [s]."""
        start = {kind: _first(self.events, kind) for kind in SETTING_KINDS}
        table: dict = {
            "name": name,
            "keyframe": self.keyframe,
            "duration": max(float(end_t), 1e-3),
            "gravity": list(start["gravity"]),
            "gains": gains_table(start["gains"]),
            "terms": {**terms_table(start["terms"]), "steer": start["steer"]},
        }
        setpoints: dict[float, dict] = {}
        changes: dict[float, dict] = {}
        for e in self.events:
            if e.t > end_t + 1e-12:
                continue
            if e.kind == "targets":
                setpoints[e.t] = setpoint_table(e.t, e.value, grasp_frame)
            elif e.kind in SETTING_KINDS and e.t > 0.0:
                change = changes.setdefault(e.t, {"t": e.t})
                if e.kind == "gains":
                    change["gains"] = gains_table(e.value)
                elif e.kind == "terms":
                    change.setdefault("terms", {}).update(terms_table(e.value))
                elif e.kind == "steer":
                    change.setdefault("terms", {})["steer"] = e.value
                elif e.kind == "gravity":
                    change["gravity"] = list(e.value)
                else:
                    change["speed"] = float(e.value)
        table["setpoint"] = [setpoints[t] for t in sorted(setpoints)]
        pieces = [e for e in self.events if e.kind == "wrench" and e.t <= end_t + 1e-12]
        disturbances = []
        for k, e in enumerate(pieces):
            until = pieces[k + 1].t if k + 1 < len(pieces) else end_t
            if np.any(e.value) and until > e.t:
                force, torque = e.value[:3], e.value[3:]
                disturbances.append(
                    {"t": e.t, "duration": until - e.t, "force": _floats(force), "torque": _floats(torque)}
                )
        if disturbances:
            table["disturbance"] = disturbances
        if changes:
            table["change"] = [changes[t] for t in sorted(changes)]
        return table


def _first(events: list[Event], kind: str):
    return next(e.value for e in events if e.kind == kind)


def _floats(values) -> list[float]:
    return [float(v) for v in values]


def gains_table(gains: Gains) -> dict:
    """Every gain as a scenario's [gains] states it (numbers, or lists for the diagonals)."""
    out = {}
    for key, n in GAIN_SIZES.items():
        value = np.asarray(getattr(gains, key), dtype=float)
        out[key] = float(value.reshape(-1)[0]) if n == 1 else _floats(value.reshape(-1))
    return out


def terms_table(terms: Terms) -> dict:
    return {name: bool(getattr(terms, name)) for name in TERM_NAMES}


def setpoint_table(t: float, targets: Targets, grasp_frame) -> dict:
    """A [[setpoint]] that gives these targets again: x_offset from x_M(0), and R~_d R~(0)^T as
    an axis and an angle."""
    x_m0, r0 = grasp_frame
    entry = {"t": float(t), "x_offset": _floats(np.asarray(targets.x_d) - np.asarray(x_m0))}
    vector = rotation_vector(np.asarray(targets.r_d) @ np.asarray(r0).T)
    angle = float(np.linalg.norm(vector))
    if angle > 0.0:
        entry["rotation_axis"] = _floats(vector / angle)
        entry["rotation_deg"] = float(np.degrees(angle))
    return entry
