"""What the simulation thread says about itself: a code and the data its words need.

The words are the panel's (app/web/panel/status.py); nothing here or in the loop keys on them. A
field a code does not use keeps its default.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from blindgrasp.sim.backends.checks import SETTLE_S, Watchdog


class Code(enum.Enum):
    WAITING = "waiting"  # for the first viewer to draw the page
    RUNNING = "running"
    PAUSED = "paused"
    PAUSED_AT = "paused at"  # t: where a lesson's PauseAt stopped it
    HISTORY_FULL = "history full"  # running (or paused) with the history at its cap
    SLOW = "slow"  # value: the real-time factor achieved, speed: the one asked
    RESET = "reset"  # name: the scenario rerun from its start (or ""), names: the gains restored
    MODELS = "models"  # names: the models now running
    SCENARIO_RUNNING = "scenario running"  # name
    SCENARIO_PROGRESS = "scenario progress"  # name, value: s since its start, seconds: its duration
    SCENARIO_FINISHED = "scenario finished"  # name
    TIMELINE_STOPPED = "timeline stopped"  # a person set the target
    SHOWING = "showing"  # t: the recorded instant drawn
    REPLAYING = "replaying"  # t: from, speed
    REPLAY_FINISHED = "replay finished"  # t: where it holds, running: what Live returns to
    STEP_AGAIN = "step again"  # t: the set-point change, speed
    BRANCH = "branch"  # t: where the branch began
    TAP = "tap"  # t, value: its size, names: its unit ("N" or "N m"), seconds: how long
    DETACHED = "detached"  # t, names: the fingers that lost contact
    RESIDUAL = "residual"  # value: the constraint residual
    DROPPED = "dropped"  # detail: the drop monitor's account
    TIP_THROUGH = "tip through"  # detail: the exception's
    DIVERGED = "diverged"  # detail: the exception's
    REFUSED = "refused"  # detail: why a command was refused
    DRAWING_FAILED = "drawing failed"  # detail: the exception's type and message


LEVELS = {
    Code.HISTORY_FULL: "note",  # the normal course of a long session: a note, not a warning
    **dict.fromkeys((Code.DETACHED, Code.RESIDUAL, Code.DROPPED, Code.TIP_THROUGH, Code.REFUSED), "warning"),
    **dict.fromkeys((Code.DIVERGED, Code.DRAWING_FAILED), "error"),
}  # every other code: "ok"


@dataclass(frozen=True)
class Status:
    code: Code
    t: float = math.nan  # the instant it is about [s]
    speed: float = math.nan  # x real time
    value: float = math.nan  # the number it is about
    seconds: float = math.nan  # a duration [s]
    name: str = ""  # a scenario's name
    names: tuple[str, ...] = ()  # models, fingers, gains, a unit
    detail: str = ""  # text from elsewhere: an exception's message, a refusal's reason
    running: bool = False

    @property
    def level(self) -> str:
        """ "ok" | "note" | "warning" | "error"."""
        return LEVELS.get(self.code, "ok")


def running_or_paused(running: bool) -> Status:
    return Status(Code.RUNNING if running else Code.PAUSED)


# The statuses the loop's own running/paused line may replace; the others stay until a command or
# an event says something new.
PASSING = (
    Code.RUNNING,
    Code.PAUSED,
    Code.PAUSED_AT,
    Code.HISTORY_FULL,
    Code.SLOW,
    Code.RESET,
    Code.MODELS,
    Code.SCENARIO_RUNNING,
)
SLOW_BELOW = 0.8  # the real-time factor achieved, as a fraction of the speed asked, below which it is "slow"
SLOW_AFTER_S = 1.0  # ... once this much has been simulated (the first second warms up)


@dataclass(frozen=True)
class Situation:
    """What the status policy reads of the live models after a step (app/loop/state.py makes it)."""

    t: float
    live: bool  # not rewound
    running: bool
    dropped: bool  # the drop monitor saw the object go
    detached: tuple[str, ...]  # fingers with f_j <= 0 now
    residual: float | None  # the constraint residual (None: a backend without one)
    timeline: tuple[str, float, float] | None  # (scenario, s since it started, its duration) while it runs
    rtf: float  # achieved
    speed: float  # asked
    history_full: bool


def next_status(current: Status, s: Situation) -> Status:
    """The status after a step: a warning for what the models do now, else the scenario's progress,
    else a note that the loop cannot keep up, else running or paused. An error, a rewound view and
    a drop keep what they said; so does an event's status (a tap, a refusal) until it is passed."""
    if current.level == "error" or not s.live or s.dropped:
        return current
    if s.detached and s.t > SETTLE_S:
        return Status(Code.DETACHED, t=s.t, names=s.detached)
    if s.residual is not None and s.residual > Watchdog.WARN_RESIDUAL:
        return Status(Code.RESIDUAL, value=s.residual)
    if s.timeline is not None:
        name, elapsed, duration = s.timeline
        return Status(Code.SCENARIO_PROGRESS, name=name, value=elapsed, seconds=duration)
    if s.running and s.rtf < SLOW_BELOW * s.speed and s.t > SLOW_AFTER_S:
        return Status(Code.SLOW, value=s.rtf, speed=s.speed)
    if current.level not in ("ok", "note") or current.code in PASSING:
        return Status(Code.HISTORY_FULL, running=s.running) if s.history_full else running_or_paused(s.running)
    return current
