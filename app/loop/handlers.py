"""The loop's commands as a table: one function per command type, of (command, state), each
returning what changed for the loop (the real-time anchor, an immediate view). A refusal raises
BlindgraspError (the loop puts it on the status line). Only the simulation thread calls these.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.history import history_columns, prefix
from blindgrasp.app.loop.lockstep import GRID_DT, Lockstep
from blindgrasp.app.loop.session import Session, SessionError
from blindgrasp.app.loop.state import LoopState
from blindgrasp.app.loop.status import Code, Status, running_or_paused
from blindgrasp.control import Targets
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.gains import GAIN_SIZES, clamp_targets
from blindgrasp.control.rotations import quat_to_matrix, rotation_from_vector_deg
from blindgrasp.sim.backends.snapshot import FlatSnapshots, snapshot_row
from blindgrasp.sim.recording import snapshot_from_row


class Changed(enum.IntFlag):
    NOTHING = 0
    CLOCK = 1  # the simulation jumped or its speed changed: the real-time anchor restarts
    VIEW = 2  # publish a view at once (a step: its result is shown before the next tick)


class Refused(BlindgraspError):
    """Some commands of a Batch were refused (the others were applied): what did change, and why."""

    def __init__(self, text: str, changed: Changed) -> None:
        super().__init__(text)
        self.changed = changed


HANDLERS: dict[type, Callable[[object, LoopState], Changed]] = {}


def handles(*types: type):
    def register(fun):
        for t in types:
            HANDLERS[t] = fun
        return fun

    return register


def apply(command, state: LoopState) -> Changed:
    """Apply one command to the state (the simulation thread's); BlindgraspError when refused."""
    handler = HANDLERS.get(type(command))
    if handler is None:
        raise BlindgraspError(f"unknown command {command!r}")
    return handler(command, state) or Changed.NOTHING


# -- running ------------------------------------------------------------------------------------------
@handles(cmd.Play, cmd.Pause)
def play_or_pause(command, s: LoopState) -> Changed:
    play = isinstance(command, cmd.Play)
    if play and s.diverged:  # the state is bad: only Reset helps
        return Changed.NOTHING
    if s.mode != "live":
        s.go_live(play=play)
    s.running = play
    s.status = running_or_paused(play)
    return Changed.CLOCK if play else Changed.NOTHING


@handles(cmd.Step)
def step(command: cmd.Step, s: LoopState) -> Changed:
    if s.diverged:
        return Changed.NOTHING
    if s.mode != "live":
        s.go_live(play=False)
    s.running = False
    units = max(1, round(command.seconds / GRID_DT))
    while units > 0 and not s.diverged:
        before = s.lockstep.units
        s.advance(units)
        units -= s.lockstep.units - before
    return Changed.VIEW


@handles(cmd.Reset)
def reset(command: cmd.Reset, s: LoopState) -> Changed:
    restored: tuple[str, ...] = ()
    if s.diverged and s.scenario is not None and s.settings.gains != s.scenario.gains:
        now, first = s.settings.gains, s.scenario.gains
        restored = tuple(k for k in GAIN_SIZES if not np.array_equal(getattr(now, k), getattr(first, k)))
        s.lockstep.each("set_gains", s.scenario.gains)
    s.lockstep.each("reset", s.scenario.keyframe if s.scenario else "paper")
    s.after_reset()
    s.running = command.play
    s.status = Status(Code.RESET, names=restored)
    s.drawing_error = None  # a Reset is also "try drawing again"
    if s.timeline_ran and s.scenario is not None:  # what was playing plays again from its start
        s.start_timeline(0.0)
        s.status = Status(Code.RESET, name=s.scenario.name, names=restored)
    return Changed.CLOCK


@handles(cmd.SetSpeed)
def set_speed(command: cmd.SetSpeed, s: LoopState) -> Changed:
    s.pacer.speed = command.speed
    s.steering.add(s.sim_t, "speed", command.speed)
    return Changed.CLOCK


@handles(cmd.PauseAt)
def pause_at(command: cmd.PauseAt, s: LoopState) -> Changed:
    s.pause_at = command.t
    return Changed.NOTHING


# -- settings and targets -------------------------------------------------------------------------------
# Each setting change: which setting, and its new value from the settings it applies to.
_CHANGES = {
    cmd.SetGain: ("gains", lambda c, s: s.gains.replace(**{c.name: c.value})),
    cmd.SetGains: ("gains", lambda c, s: c.gains),
    cmd.SetTerm: ("terms", lambda c, s: dataclasses.replace(s.terms, **{c.name: c.on})),
    cmd.SetGravity: ("gravity", lambda c, s: c.vector),
    cmd.SetSteer: ("steer", lambda c, s: c.mode),
}


@handles(*_CHANGES)
def change_setting(command, s: LoopState) -> Changed:
    what, new = _CHANGES[type(command)]
    s.change(what, lambda settings: new(command, settings))
    return Changed.NOTHING


@handles(cmd.SetTarget)
def set_target(command: cmd.SetTarget, s: LoopState) -> Changed:
    if command.by_hand and s.lockstep.timelines is not None and s.mode == "live":
        s.lockstep.stop_timeline()
        s.timeline_ran = False
        s.status = Status(Code.TIMELINE_STOPPED)
    s.change("targets", lambda settings: command.targets, source=command.source)
    return Changed.NOTHING


@handles(cmd.Nudge)
def nudge(command: cmd.Nudge, s: LoopState) -> Changed:
    """The target in force (the one shown, while rewound) moved and turned, then clamped."""
    grasp = s.backend.grasp_frame
    offset, turn = np.asarray(command.offset), np.asarray(command.turn)

    def moved(settings) -> Targets:
        now = settings.targets
        turned = rotation_from_vector_deg(turn) @ now.r_d if np.any(turn) else now.r_d
        return clamp_targets(Targets(now.x_d + offset, turned), grasp)[0]

    if s.lockstep.timelines is not None and s.mode == "live":  # a person's: it takes over the timeline
        s.lockstep.stop_timeline()
        s.timeline_ran = False
        s.status = Status(Code.TIMELINE_STOPPED)
    s.change("targets", moved, source=command.source)
    return Changed.NOTHING


@handles(cmd.SnapTarget)
def snap_target(command, s: LoopState) -> Changed:
    snap = s.shown_snapshot()
    return set_target(cmd.SetTarget(Targets(snap.x_m, snap.r_virtual), "snap"), s)


@handles(cmd.HomeTarget)
def home_target(command, s: LoopState) -> Changed:
    return set_target(cmd.SetTarget(Targets(*s.backend.grasp_frame), "home"), s)


@handles(cmd.SetDisplay)
def set_display(command: cmd.SetDisplay, s: LoopState) -> Changed:
    s.display = s.display.replace(**dict(command.switches))
    return Changed.NOTHING


@handles(cmd.DrawingFailed)
def drawing_failed(command: cmd.DrawingFailed, s: LoopState) -> Changed:
    s.drawing_error = Status(Code.DRAWING_FAILED, detail=command.detail)
    return Changed.NOTHING


# -- scenarios and models -------------------------------------------------------------------------------
@handles(cmd.RunTimeline)
def run_timeline(command, s: LoopState) -> Changed:
    if s.scenario is None:
        raise BlindgraspError("no scenario loaded")
    s.timeline_ran = True
    reset(cmd.Reset(), s)
    s.running = True
    s.status = Status(Code.SCENARIO_RUNNING, name=s.scenario.name)
    return Changed.CLOCK


@handles(cmd.SetModels)
def set_models(command: cmd.SetModels, s: LoopState) -> Changed:
    if s.make_models is None:
        raise BlindgraspError("this session runs fixed models")
    models = s.make_models(command.choice)
    if list(models) == list(s.models):
        return Changed.NOTHING
    settings = s.settings
    for backend in models.values():
        if s.scenario is not None:
            backend.apply_scenario(s.scenario)
        backend.set_gains(settings.gains)
        backend.set_terms(settings.terms)
        backend.set_gravity(settings.gravity)
        backend.set_steer(settings.steer)
    s.lockstep = Lockstep(models)
    s.history.new_models(models)  # a new recording: the views published before keep theirs
    reset(cmd.Reset(), s)
    s.status = Status(Code.MODELS, names=tuple(s.models))
    return Changed.CLOCK


@handles(cmd.LoadScenario)
def load_scenario(command: cmd.LoadScenario, s: LoopState) -> Changed:
    s.scenario = command.scenario
    s.timeline_ran = False
    s.lockstep.each("apply_scenario", command.scenario)
    reset(cmd.Reset(), s)
    return Changed.CLOCK


@handles(cmd.OpenSession)
def open_session(command: cmd.OpenSession, s: LoopState) -> Changed:
    restore_session(s, command.session)
    return Changed.CLOCK | Changed.VIEW


def restore_session(state, session: Session) -> float:
    """Put a session back into the loop's state (on the simulation thread, or before it starts):
    its history, its branches, the live models at its last saved instant, paused there. The
    state's models must be the session's (make them with `session_models`). Its last instant [s]."""
    if list(state.models) != session.models:
        raise SessionError(f"the session ran {', '.join(session.models)}, this app {', '.join(state.models)}")
    expected = history_columns(state.models)
    for name, (shape, dtype) in expected.items():
        column = session.columns.get(name)
        if column is None or column.shape[1:] != tuple(shape) or column.dtype != np.dtype(dtype):
            raise SessionError(f"the session's column {name!r} does not fit this version's models")
    n = len(session.columns["t"])
    if n < 1 or any(len(c) != n for c in session.columns.values()):
        raise SessionError("the session's columns are of different lengths")
    if not np.all(np.isfinite(session.columns["t"])) or np.any(np.diff(session.columns["t"]) <= 0):
        raise SessionError("the session's times are not increasing")
    state.scenario = session.scenario()
    state.timeline_ran = False
    history = state.history
    history.clear()
    history.recording.add_block({name: session.columns[name] for name in expected})
    history.recording.first = snapshot_from_row(history.recording.row(0), "")
    history.references = {
        name: snapshot_from_row(history.recording.row(0), "" if name == state.primary else f"{name}:")
        for name in state.models
    }
    state.pacer.speed = float(session.meta.get("speed", 1.0))
    state.show(n - 1)
    resume_from_here(cmd.ResumeFromHere(), state)  # the live models at the last instant ...
    state.running = False  # ... paused there
    history.branches = [float(b) for b in session.meta.get("branches", [])]
    t = float(session.columns["t"][-1])
    state.status = Status(Code.SHOWING, t=t)
    state.steering.inexact.add("the steering before the session was opened (the session file keeps it)")
    return t


# -- time travel ----------------------------------------------------------------------------------------
@handles(cmd.Scrub)
def scrub(command: cmd.Scrub, s: LoopState) -> Changed:
    s.show(s.history.index_at(command.t))
    return Changed.NOTHING


@handles(cmd.Back)
def back(command: cmd.Back, s: LoopState) -> Changed:
    shown = s.shown_snapshot().t if s.history.shown is not None else s.t
    return scrub(cmd.Scrub(shown - command.seconds), s)


@handles(cmd.Replay)
def replay(command: cmd.Replay, s: LoopState) -> Changed:
    if len(s.recording):
        s.start_replay(s.t - command.seconds, s.t, command.speed)
    return Changed.NOTHING


@handles(cmd.ReplaySpan)
def replay_span(command: cmd.ReplaySpan, s: LoopState) -> Changed:
    if len(s.recording):
        s.start_replay(command.t0, command.t1, command.speed)
    return Changed.NOTHING


@handles(cmd.ShowStep)
def show_step(command: cmd.ShowStep, s: LoopState) -> Changed:
    changes = s.history.setpoint_changes(s.scenario)
    if not changes:
        raise BlindgraspError("no set-point change of the scenario in the history yet")
    at = changes[-1]
    s.start_replay(at - command.before, at - command.before + command.seconds, command.speed)
    s.status = Status(Code.STEP_AGAIN, t=at, speed=command.speed)
    return Changed.NOTHING


@handles(cmd.Live)
def live(command, s: LoopState) -> Changed:
    if s.mode != "live":
        s.go_live(play=s.history.was_running)
    return Changed.CLOCK


@handles(cmd.SetRunOn)
def set_run_on(command: cmd.SetRunOn, s: LoopState) -> Changed:
    s.run_on = bool(command.on)
    return Changed.NOTHING


@handles(cmd.ResumeFromHere)
def resume_from_here(command, s: LoopState) -> Changed:
    if s.history.shown is None:
        return play_or_pause(cmd.Play(), s)
    row, settings, by_hand = s.history.branch()
    lock = s.lockstep
    lock.configure(settings.gains, settings.terms, settings.gravity, settings.targets, settings.steer)
    t = float(row["t"])
    lock.restore(t, {name: row[prefix(name, s.primary) + "state"] for name in s.models})
    start = float(row["timeline_start"])
    lock.stop_timeline()
    if math.isfinite(start) and not by_hand:
        s.start_timeline(start, resume=True)
    s.steering.truncate(t)  # the steering kept: up to the branch, then what the branch runs with
    s.steering.settings(t, s.settings, s.speed, lock.taps[s.primary].wrench_at(lock.backend.steps))
    s.live = FlatSnapshots({name: snapshot_row(snapshot_from_row(row, prefix(name, s.primary))) for name in s.models})
    s.diverged = False
    s.running = True
    s.timeline_ran = lock.timelines is not None
    s.targets_changed("branch")
    s.status = Status(Code.BRANCH, t=t)
    return Changed.CLOCK


# -- pushes ---------------------------------------------------------------------------------------------
@handles(cmd.Tap)
def tap(command: cmd.Tap, s: LoopState) -> Changed:
    s.live_only("a tap")
    s.lockstep.tap(np.concatenate([command.force, command.torque]), command.seconds)
    force = np.any(command.force)
    size = float(np.linalg.norm(command.force if force else command.torque))
    s.status = Status(Code.TAP, t=s.t, value=size, names=("N" if force else "N m",), seconds=command.seconds)
    return Changed.NOTHING


@handles(cmd.PushDrag)
def push_drag(command: cmd.PushDrag, s: LoopState) -> Changed:
    s.live_only("the push")
    s.steering.inexact.add("the push gizmo's spring")
    rotation = quat_to_matrix(np.asarray(command.wxyz, dtype=float))
    s.lockstep.push(np.asarray(command.position, dtype=float), rotation)
    return Changed.NOTHING


@handles(cmd.PushRelease)
def push_release(command, s: LoopState) -> Changed:
    s.lockstep.push(None)
    return Changed.NOTHING


# -- several at once --------------------------------------------------------------------------------------
@handles(cmd.Batch)
def batch(command: cmd.Batch, s: LoopState) -> Changed:
    """Every command of the batch is applied, in order, with nothing stepped between them; one
    that is refused is skipped and the rest still apply (a lesson's chapter start must not stop
    half-way). The refusals are then raised together, with what did change."""
    changed, refusals = Changed.NOTHING, []
    for c in command.commands:
        try:
            changed |= apply(c, s)
        except Refused as exc:
            changed |= exc.changed
            refusals.append(str(exc))
        except BlindgraspError as exc:
            refusals.append(str(exc))
    if refusals:
        raise Refused("; ".join(refusals), changed)
    return changed
