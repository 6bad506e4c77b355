"""Steering the running app from a script or a device: `app.steer(...)` and `app.jog(...)`.

Both go through the loop's one queue, as the page's keys and gizmo do, with the same clamp (15 mm
and 30 deg around the grasp) and the same lecture-hall rule: a script steers as the presenter
(it runs on the machine that serves the page), or, given `viewer=`, with that viewer's rights
(a spectator's steering is refused: NotSteering).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.control import Targets
from blindgrasp.control.errors import BlindgraspError, ConfigError
from blindgrasp.control.gains import clamp_targets

JOG_MAX_DT = 0.5  # s: one jog integrates the rates over at most this long (a stalled script is not a leap)
JOG_MAX_SPEED = 0.1  # m/s
JOG_MAX_RATE = 180.0  # deg/s


class NotSteering(BlindgraspError):
    """The viewer a script steers for may not steer (a spectator in the lecture hall)."""


def _vector(name: str, value, bound: float) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ConfigError(f"{name}: expected 3 finite numbers, got {value!r}")
    if np.any(np.abs(v) > bound):
        raise ConfigError(f"{name}: each component within [-{bound:g}, {bound:g}], got {v.tolist()}")
    return v


def _may_steer(app, viewer: int | None) -> None:
    if viewer is not None and not app.access.can_steer(viewer):
        raise NotSteering(f"viewer {viewer} may not steer (a spectator): the presenter gives the controls")


def steer(
    app,
    x_offset: Sequence[float] | None = None,
    turn: Sequence[float] | None = None,
    *,
    viewer: int | None = None,
) -> tuple[Targets, str | None]:
    """Set the target as the Target folder's boxes do: x_d = x_M(0) + x_offset [m], R~_d =
    Rot(turn [deg, a rotation vector]) R~(0); None keeps that part of the target in force. The
    targets submitted (clamped) and the clamp's note (None when not clamped)."""
    _may_steer(app, viewer)
    view = app.loop.view
    grasp = view.grasp_frame
    now_offset, now_turn = view.settings.targets.as_turn(grasp)
    offset = now_offset if x_offset is None else _vector("x_offset", x_offset, 0.05)
    turned = now_turn if turn is None else _vector("turn", turn, 90.0)
    targets, note = clamp_targets(Targets.from_turn(grasp, offset, turned), grasp)
    app.loop.submit(cmd.SetTarget(targets, "api" if note is None else "clamped"))
    return targets, note


def jog(
    app,
    v: Sequence[float] = (0.0, 0.0, 0.0),
    w: Sequence[float] = (0.0, 0.0, 0.0),
    dt: float = 0.02,
    *,
    viewer: int | None = None,
) -> None:
    """Move the target at velocity v [m/s] and turn it at rate w [deg/s] (world axes) for dt [s]:
    one Nudge of v dt and w dt, applied to the target in force and clamped by the loop. A device
    loop calls it once per reading, with the time since the last one."""
    _may_steer(app, viewer)
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not math.isfinite(dt) or not 0.0 < dt <= JOG_MAX_DT:
        raise ConfigError(f"dt: expected a number in (0, {JOG_MAX_DT:g}] s, got {dt!r}")
    velocity = _vector("v", v, JOG_MAX_SPEED)
    rate = _vector("w", w, JOG_MAX_RATE)
    if not (np.any(velocity) or np.any(rate)):
        return
    app.loop.submit(cmd.Nudge(tuple(velocity * dt), tuple(rate * dt), source="api"))
