"""The commands the simulation thread takes: one small frozen dataclass per action.

GUI and gizmo callbacks (viser's threads) build a command and submit it; the simulation thread
applies it between physics steps (app/loop/simloop.py). A command is validated where it is made, so a
bad value never reaches the queue; the loop's handlers may still refuse one that no longer fits
(the status line says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from blindgrasp.app.loop.view import DISPLAY_KEYS
from blindgrasp.control import Gains, Targets
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import GAIN_SIZES, STEER_MODES, TERM_NAMES
from blindgrasp.sim.backends import SERVE_BACKENDS
from blindgrasp.sim.backends.push import MAX_FORCE_N, MAX_TORQUE_NM, TAP_S
from blindgrasp.sim.gravity import GRAVITY_AXES, gravity_along

SAMPLE_DT = 0.01  # s of simulated time between recorded samples (plots, export, history)
MIN_SPEED, MAX_SPEED = 0.01, 64.0  # x real time; "as fast as it can" is MAX_SPEED, not a special case
REPLAY_SECONDS, REPLAY_SPEED = 5.0, 0.25  # "Replay last 5 s (0.25x)"
STEP_LEAD_S, STEP_REPLAY_S = 0.5, 2.0  # "Show the step again": from 0.5 s before the change, 2 s of it
STEP_SECONDS = SAMPLE_DT  # "Step 10 ms"


def _known(name: str, known, what: str) -> None:
    if name not in known:
        raise ConfigError(f"unknown {what} {name!r}; known: {', '.join(known)}")


def _finite(value: float, name: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: must lie in [{lo:g}, {hi:g}], got {value:g}")
    return float(value)


@dataclass(frozen=True)
class Play:
    """Run at the chosen speed (refused after a divergence until Reset)."""


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class Step:
    """Pause, then advance by `seconds` of simulated time."""

    seconds: float = STEP_SECONDS

    def __post_init__(self) -> None:
        _finite(self.seconds, "step", 1e-3, 600.0)  # whole milliseconds of the 1 ms grid


@dataclass(frozen=True)
class Reset:
    """Back to the scenario's initial posture, its gains and its timeline's start (paused until Play)."""

    play: bool = True


@dataclass(frozen=True)
class SetSpeed:
    speed: float

    def __post_init__(self) -> None:
        _finite(self.speed, "speed", MIN_SPEED, MAX_SPEED)


@dataclass(frozen=True)
class _OneField:
    """A change of one named field of the settings, applied on the simulation thread to the
    settings in force then (two quick edits of different fields never undo each other)."""

    KNOWN: ClassVar[tuple[str, ...]] = ()
    WHAT: ClassVar[str] = ""

    def __post_init__(self) -> None:
        _known(self.name, self.KNOWN, self.WHAT)


@dataclass(frozen=True)
class SetGain(_OneField):
    """One gain (its value validated alone: a number or a diagonal in its stated range)."""

    KNOWN: ClassVar[tuple[str, ...]] = tuple(GAIN_SIZES)
    WHAT: ClassVar[str] = "gain"
    name: str
    value: object

    def __post_init__(self) -> None:
        super().__post_init__()
        Gains().replace(**{self.name: self.value})


@dataclass(frozen=True)
class SetGains:
    """All gains at once (Table I, or a scenario's)."""

    gains: Gains


@dataclass(frozen=True)
class SetTerm(_OneField):
    """Switch one term of (27) on or off."""

    KNOWN: ClassVar[tuple[str, ...]] = TERM_NAMES
    WHAT: ClassVar[str] = "term"
    name: str
    on: bool


@dataclass(frozen=True)
class SetSteer:
    """What the set-points steer: "virtual", the virtual frame (the paper's), or "object", the
    object itself through targets corrected from the blind observer (control/steer.py)."""

    mode: str

    def __post_init__(self) -> None:
        _known(self.mode, STEER_MODES, "steering")


@dataclass(frozen=True)
class SetGravity:
    """Gravity (9.81 m/s^2, which the paper leaves out) on or off, along one world axis."""

    on: bool
    axis: str = "-z"

    def __post_init__(self) -> None:
        _known(self.axis, GRAVITY_AXES, "gravity direction")

    @property
    def vector(self) -> tuple[float, float, float]:
        return gravity_along(self.axis if self.on else None)


@dataclass(frozen=True)
class Tap:
    """A constant push on the object for `seconds`: force [N] and torque [N m], world frame, at its
    centre of mass (the controller is not told)."""

    force: tuple = (0.0, 0.0, 0.0)
    torque: tuple = (0.0, 0.0, 0.0)
    seconds: float = TAP_S

    def __post_init__(self) -> None:
        for name, value, bound in (("force", self.force, MAX_FORCE_N), ("torque", self.torque, MAX_TORQUE_NM)):
            if len(value) != 3:
                raise ConfigError(f"tap {name}: expected 3 numbers, got {value!r}")
            for v in value:
                _finite(v, f"tap {name}", -bound, bound)
        _finite(self.seconds, "tap duration", 1e-3, 10.0)


@dataclass(frozen=True)
class PushDrag:
    """The push gizmo's pose: the object is pulled toward it by the push spring (sim/backends/push.py)."""

    position: tuple
    wxyz: tuple

    def __post_init__(self) -> None:
        if len(self.position) != 3 or len(self.wxyz) != 4:
            raise ConfigError("push gizmo: expected a position (3) and a quaternion (4)")
        for v in (*self.position, *self.wxyz):
            _finite(v, "push gizmo pose", -10.0, 10.0)


@dataclass(frozen=True)
class PushRelease:
    """Let go of the push gizmo: the spring stops pulling."""


BY_HAND = ("gizmo", "gui", "snap", "home", "clamped", "keys", "api")  # the target sources that are a person's
NUDGE_MAX_M, NUDGE_MAX_DEG = 0.05, 90.0  # one nudge at most (a key's step is millimetres and degrees)


@dataclass(frozen=True)
class SetTarget:
    """A target given by a person (gizmo, panel) or a program; a person's takes over the timeline.
    drag: one pose of a drag (a flood of them): consecutive drag poses in the queue are merged
    into the newest when the loop drains it, in their place among the other commands."""

    targets: Targets
    source: str = "gui"  # "gizmo" | "gui" | "snap" | "home" | "clamped" | a program's name
    drag: bool = False

    @property
    def by_hand(self) -> bool:
        return self.source in BY_HAND


@dataclass(frozen=True)
class Nudge:
    """Move the target in force by `offset` [m] along the world axes and turn it by the rotation
    vector `turn` [deg] about them (R~_d := Rot(turn) R~_d), clamped to the reachable workspace as
    the gizmo is: a key, a button, a script's or a gamepad's jog (app/web/teleop.py). Applied to the
    target in force when the loop takes it, so quick presses add up and none is lost."""

    offset: tuple = (0.0, 0.0, 0.0)
    turn: tuple = (0.0, 0.0, 0.0)
    source: str = "keys"

    def __post_init__(self) -> None:
        for name, value, bound in (
            ("nudge offset", self.offset, NUDGE_MAX_M),
            ("nudge turn", self.turn, NUDGE_MAX_DEG),
        ):
            if len(value) != 3:
                raise ConfigError(f"{name}: expected 3 numbers, got {value!r}")
            for v in value:
                _finite(v, name, -bound, bound)
        object.__setattr__(self, "offset", tuple(float(v) for v in self.offset))
        object.__setattr__(self, "turn", tuple(float(v) for v in self.turn))


@dataclass(frozen=True)
class SnapTarget:
    """x_d, R~_d := the current virtual frame."""


@dataclass(frozen=True)
class HomeTarget:
    """x_d, R~_d := the grasp-time virtual frame."""


@dataclass(frozen=True)
class RunTimeline:
    """Reset, then play the scenario's set-points from its start."""


MODEL_CHOICES = SERVE_BACKENDS  # "mujoco", "paper", "both"


@dataclass(frozen=True)
class SetModels:
    """Run MuJoCo, the paper's model, or both side by side (from the scenario's start)."""

    choice: str

    def __post_init__(self) -> None:
        _known(self.choice, MODEL_CHOICES, "model")


@dataclass(frozen=True)
class LoadScenario:
    scenario: object  # sim.scenario.Scenario


@dataclass(frozen=True)
class OpenSession:
    """Put a saved session back (app/loop/session.py): its history, paused at its last instant."""

    session: object  # app.loop.session.Session


@dataclass(frozen=True)
class Scrub:
    """Pause and show the recorded instant nearest before t (the Time [s] slider)."""

    t: float

    def __post_init__(self) -> None:
        _finite(self.t, "time", -1e9, 1e9)


@dataclass(frozen=True)
class Back:
    """Show the instant `seconds` before the one shown."""

    seconds: float = 1.0


@dataclass(frozen=True)
class Replay:
    """Play the last `seconds` of the recording at `speed` x real time, then hold at the present."""

    seconds: float = REPLAY_SECONDS
    speed: float = REPLAY_SPEED


@dataclass(frozen=True)
class ShowStep:
    """Replay the scenario's last set-point change: from `before` s ahead of it, `seconds` long, at `speed`."""

    before: float = STEP_LEAD_S
    seconds: float = STEP_REPLAY_S
    speed: float = REPLAY_SPEED


@dataclass(frozen=True)
class ReplaySpan:
    """Replay the recorded [t0, t1] at `speed` x real time, then hold at t1 (a lesson's replay)."""

    t0: float
    t1: float
    speed: float = REPLAY_SPEED

    def __post_init__(self) -> None:
        _finite(self.t0, "replay from", 0.0, 1e9)
        _finite(self.t1, "replay until", self.t0, 1e9)
        _finite(self.speed, "replay speed", MIN_SPEED, MAX_SPEED)


@dataclass(frozen=True)
class PauseAt:
    """Pause at the first recorded sample at or after simulated time t (a reset forgets it)."""

    t: float

    def __post_init__(self) -> None:
        _finite(self.t, "pause at", 0.0, 1e9)


@dataclass(frozen=True)
class Batch:
    """Commands applied one after the other in one go: nothing steps between them (a lesson's
    chapter start, always the same)."""

    commands: tuple


@dataclass(frozen=True)
class SetDisplay:
    """Switch what the shared scene draws beyond the hand (app/loop/view.py Display), for every
    viewer: pairs (name, on) of DISPLAY_KEYS."""

    switches: tuple

    def __post_init__(self) -> None:
        for name, on in self.switches:
            _known(name, DISPLAY_KEYS, "display switch")
            if not isinstance(on, bool):
                raise ConfigError(f"display switch {name}: expected true or false, got {on!r}")


@dataclass(frozen=True)
class DrawingFailed:
    """The page could not be drawn (the drawing thread reports it): on the status line until a Reset."""

    detail: str


@dataclass(frozen=True)
class ResumeFromHere:
    """Branch: restore the instant shown, discard the later history, run on with the settings now."""


@dataclass(frozen=True)
class Live:
    """Back to the present, running as it was."""


@dataclass(frozen=True)
class SetRunOn:
    """Whether the simulation runs on after a scenario's timeline ends (on), or pauses at its end
    (off, the default: its instants stay in the history)."""

    on: bool


Command = (
    Play
    | Pause
    | Step
    | Reset
    | SetSpeed
    | SetGain
    | SetGains
    | SetTerm
    | SetGravity
    | SetTarget
    | Nudge
    | SnapTarget
    | HomeTarget
    | RunTimeline
    | LoadScenario
    | OpenSession
    | SetModels
    | Scrub
    | Back
    | Replay
    | ShowStep
    | ResumeFromHere
    | Live
    | SetRunOn
    | Tap
    | PushDrag
    | PushRelease
    | ReplaySpan
    | PauseAt
    | Batch
    | SetSteer
    | SetDisplay
    | DrawingFailed
)


def merges(first, second) -> bool:
    """Whether `second`, queued right after `first`, supersedes it: consecutive poses of a drag
    (the target gizmo's, the push gizmo's). The order of everything else is kept."""
    if isinstance(first, SetTarget) and isinstance(second, SetTarget):
        return first.drag and second.drag
    return isinstance(first, PushDrag) and isinstance(second, PushDrag)
