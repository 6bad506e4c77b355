"""The simulation thread: it owns the backends, applies the commands, advances, records, publishes.

Nothing outside this thread touches a backend. Callbacks (viser's threads) submit typed commands
(app/loop/commands.py) to a queue, and targets from a dragged gizmo to a latest-wins slot; `tick()`
drains both, advances the models at the chosen speed (app/loop/pacer.py) in lockstep
(app/loop/lockstep.py), records a sample with the full state every 10 ms of simulated time
(app/loop/history.py: scrub, replay, branch), and publishes a frozen `LoopView` that readers on other
threads use instead of the backends. What it says of itself is a status code and its data
(app/loop/status.py); the words are the panel's.

One or two backends ("models") run: the first is the primary (drawn as the hand and object), a
second one (the paper's model beside MuJoCo) is drawn as a ghost. Both get the same commands,
targets, gains, switches and timeline.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.history import History, prefix
from blindgrasp.app.loop.lockstep import GRID_DT, UNITS_PER_SAMPLE, Lockstep
from blindgrasp.app.loop.pacer import Pacer
from blindgrasp.app.loop.settings import Settings
from blindgrasp.app.loop.status import Code, Status, running_or_paused
from blindgrasp.control import Targets
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.gains import GAIN_SIZES
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.control.rotations import quat_to_matrix
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import SETTLE_S, DropMonitor, SimulationDiverged, TipThrough, Watchdog
from blindgrasp.sim.backends.snapshot import FlatSnapshots, Snapshot, snapshot_row
from blindgrasp.sim.recording import Recording, snapshot_from_row
from blindgrasp.sim.scenario import Scenario

__all__ = ["EXPORT_CAP", "PLOT_WINDOW_S", "SAMPLE_DT", "LoopView", "Settings", "SimLoop", "Status"]

SAMPLE_DT = cmd.SAMPLE_DT
EXPORT_CAP = 18_000  # samples kept: 3 minutes of simulated time at 100 Hz (export and history)
PLOT_WINDOW_S = 10.0
# Statuses the loop's own running/paused line may replace (the others stay until a command or an
# event says something new).
_PASSING = (
    Code.RUNNING,
    Code.PAUSED,
    Code.PAUSED_AT,
    Code.HISTORY_FULL,
    Code.SLOW,
    Code.RESET,
    Code.MODELS,
    Code.SCENARIO_RUNNING,
)
log = logging.getLogger("blindgrasp")


@dataclass(frozen=True)
class LoopView:
    """The simulation thread's published picture of itself, read by the panel and the scene.

    Everything here is immutable or a copy: readers on other threads never see it change."""

    t: float  # the present: simulated time of the live state [s]
    shown_t: float  # the instant drawn (the present when live)
    mode: str  # "live" | "scrub" | "replay"
    running: bool
    speed: float
    rtf: float
    status: Status
    snapshots: dict[str, Snapshot]  # the instant drawn, per model name (the primary first)
    references: dict[str, Snapshot]  # each model's sample at t = 0 (the mismatch's reference)
    settings: Settings  # in force (or, while rewound, what a branch from here would run with)
    grasp_frame: tuple  # (x_M(0), R~(0)) of the primary
    scenario: Scenario | None
    timeline_elapsed: float | None  # s since the scenario's timeline started, None when it is not running
    history: tuple[float, float]  # the recorded window [s]
    branches: tuple[float, ...]  # where branches began [s]
    target_version: int  # bumps whenever the target shown changes
    target_source: str

    @property
    def primary(self) -> str:
        return next(iter(self.snapshots))

    @property
    def snapshot(self) -> Snapshot:
        return self.snapshots[self.primary]

    @property
    def ghost(self) -> str | None:
        """The model drawn beside the primary, if two run."""
        return next(iter(list(self.snapshots)[1:]), None)


class SimLoop:
    """Runs the models in a background thread at `speed` x real time; see the module docstring."""

    def __init__(
        self,
        models: dict[str, Backend] | Backend,
        scenario: Scenario | None = None,
        publish_hz: float = 50.0,
        running: bool = True,
        history_cap: int = EXPORT_CAP,
        make_models: Callable[[str], dict[str, Backend]] | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        """make_models(choice) builds the models for a SetModels command ("mujoco", "paper", "both")."""
        if isinstance(models, Backend):
            models = {models.name: models}
        self.lockstep = Lockstep(models)
        self.history = History(self.lockstep.models, history_cap)
        self._make_models = make_models
        self.scenario = scenario
        self.publish_hz = publish_hz
        self._commands: queue.SimpleQueue[cmd.Command] = queue.SimpleQueue()
        self._slots: dict[type, cmd.Command] = {}  # the newest of a flood (a gizmo drag): SetTarget, PushDrag
        self._slot_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publishers: list[Callable[[LoopView], None]] = []
        self._next_publish = time.perf_counter()
        self.errors: collections.deque = collections.deque(maxlen=100)  # publisher failures, newest last
        self._reported: set[str] = set()  # drawing errors logged already (each once)
        self._drawing_error: Status | None = None  # the last one, on the status line until a reset
        self.publish_count = 0
        self._on_targets: list[Callable[[Targets], None]] = []
        # State owned by the simulation thread:
        self.running = running
        self.pacer = Pacer(clock)
        self.status = running_or_paused(running)
        self._pause_at: float | None = None  # PauseAt: the simulated time to pause at
        self.target_version = 0
        self.target_source = "reset"
        self._timeline_ran = False  # the scenario's timeline was started (and not taken over by hand): Reset reruns it
        self._live = FlatSnapshots({})  # the live instant: each model's flat sample row, and its snapshot when read
        self._diverged = False
        self._drops = DropMonitor()
        for backend in self.models.values():
            if scenario is not None:
                backend.apply_scenario(scenario)
            else:
                backend.reset()
        self._after_reset()
        self.view = self._make_view()

    # -- any thread --------------------------------------------------------------------------
    def submit(self, command: cmd.Command) -> None:
        """Queue a command for the simulation thread (app/loop/commands.py)."""
        if isinstance(command, cmd.PushDrag) or isinstance(command, cmd.SetTarget) and command.source == "gizmo":
            with self._slot_lock:  # a drag floods updates: only the newest matters
                self._slots[type(command)] = command
            return
        self._commands.put(command)

    def execute(self, command: cmd.Command) -> None:
        """Apply a command now, on the calling thread, and publish: for a loop whose thread is not
        started (headless tools, lessons, tests). A refusal raises (BlindgraspError), as the
        handler raised it; submit() is the way in while the thread runs."""
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("the simulation thread is running: submit() the command instead")
        if self._apply(command):
            self.pacer.restart(self.t)
        self.publish()

    def add_publisher(self, fun: Callable[[LoopView], None]) -> None:
        self._publishers.append(fun)

    def on_targets(self, fun: Callable[[Targets], None]) -> None:
        """fun(targets) on the simulation thread whenever the models are given new targets (keep
        it short: a probe, such as the bench's latency clock)."""
        self._on_targets.append(fun)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="blindgrasp-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    # -- what the parts hold -------------------------------------------------------------------------
    @property
    def models(self) -> dict[str, Backend]:
        return self.lockstep.models

    @property
    def primary(self) -> str:
        return self.lockstep.primary

    @property
    def backend(self) -> Backend:
        """The primary model (for the simulation thread and for tests that own the loop)."""
        return self.lockstep.backend

    @property
    def t(self) -> float:
        return self.lockstep.t

    @property
    def recording(self) -> Recording:
        return self.history.recording

    @property
    def mode(self) -> str:
        return self.history.mode

    @property
    def pushing(self) -> bool:
        """A viewer drags the push gizmo."""
        return self.lockstep.pushing

    @property
    def speed(self) -> float:
        return self.pacer.speed

    @property
    def achieved_rtf(self) -> float:
        return self.pacer.rtf

    @property
    def settings(self) -> Settings:
        b = self.backend
        return Settings(b.targets, b.gains, b.terms, tuple(float(g) for g in b.gravity_vector), b.steer)

    # -- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        self._next_publish = time.perf_counter()
        self.pacer.restart(self.t)
        while not self._stop.is_set():
            self.tick(budget=0.8 / self.publish_hz)
            if not self.running or self._caught_up():
                time.sleep(max(0.0, min(self._next_publish - time.perf_counter(), 0.005)))

    def _caught_up(self) -> bool:
        return self.t >= self.pacer.goal() - 0.5 * GRID_DT

    def tick(self, budget: float = 0.016) -> None:
        """One turn: apply the queued commands, advance the live models toward real time x speed
        (or the replay), for at most `budget` seconds (recording each sample reached), and publish
        when a view is due."""
        if self._drain():
            self.pacer.restart(self.t)
        if self.mode == "replay":
            self._advance_replay()
        elif self.running:
            self._advance_toward(self.pacer.goal(), budget)
        self.pacer.mark(self.t)
        now = time.perf_counter()
        if now >= self._next_publish:
            self.publish()
            period = 1.0 / self.publish_hz
            self._next_publish = max(self._next_publish + period, now + 0.25 * period)

    def _advance_toward(self, goal: float, budget: float) -> None:
        budget_end = self.pacer.clock() + budget  # never starve publishing
        while self.running and self.t < goal - 0.5 * GRID_DT and self.pacer.clock() < budget_end:
            self._advance(max(1, min(round((goal - self.t) / GRID_DT), UNITS_PER_SAMPLE)))
        if self.t < goal - 0.1:  # cannot keep up: do not bank the debt (and sleep a little: a loop
            self.pacer.restart(self.t)  # that is always behind would otherwise never yield the CPU)

    def _advance(self, units: int) -> None:
        """Advance every model by `units` ms (never past a sample), then record if a sample is due."""
        try:
            changed, rows = self.lockstep.advance_sampled(units)
        except SimulationDiverged as exc:
            self._diverge(exc)
            return
        self._take_live(rows)
        dropped = self._drops.update_rows(rows[self.primary][None])[1]
        if dropped:  # a physical event: pause there and say so (Play goes on, Reset starts again)
            self.running = False
            self.status = Status(Code.DROPPED, detail=dropped)
        if changed:
            self._targets_changed("timeline")
        if self.lockstep.timeline_finished():
            self.lockstep.stop_timeline()
            self.status = Status(Code.SCENARIO_FINISHED, name=self.scenario.name)
        if self.lockstep.sample_due():
            self._record()
        self._update_status()
        if self._pause_at is not None and self.lockstep.sample_due() and self.t >= self._pause_at - 1e-9:
            self._pause_at, self.running = None, False
            self.status = Status(Code.PAUSED_AT, t=self.t)

    def _take_live(self, rows: dict[str, np.ndarray]) -> None:
        """The live instant: each model's flat sample row (the history records those)."""
        self._live = FlatSnapshots(rows)

    def _record(self) -> None:
        states = {name: b.get_state() for name, b in self.models.items()}
        self.history.record(self.t, self.lockstep.timeline_start, self.settings, self._live, states, self._live.rows)

    def _diverge(self, exc: Exception) -> None:
        self.running = False
        self._diverged = True
        if isinstance(exc, TipThrough):  # a physical event at the contact law's limit, not a failure
            self.status = Status(Code.TIP_THROUGH, detail=str(exc))
        else:
            self.status = Status(Code.DIVERGED, detail=str(exc))

    def _update_status(self) -> None:
        if self.status.level == "error" or self.mode != "live" or self._drops.dropped_at is not None:
            return
        live, primary = self._live, self.primary
        f, t, residual = (live.value(primary, name) for name in ("f", "t", "constraint_residual"))
        detached = tuple(FINGERS[j] for j in range(3) if f[j] <= 0.0)
        if detached and t > SETTLE_S:
            self.status = Status(Code.DETACHED, t=t, names=detached)
        elif residual is not None and residual > Watchdog.WARN_RESIDUAL:
            self.status = Status(Code.RESIDUAL, value=residual)
        elif self.lockstep.timelines is not None:
            self.status = Status(
                Code.SCENARIO_PROGRESS,
                name=self.scenario.name,
                value=self.lockstep.timeline_elapsed,
                seconds=self.scenario.duration,
            )
        elif self.running and self.achieved_rtf < 0.8 * self.speed and self.t > 1.0:
            self.status = Status(Code.SLOW, value=self.achieved_rtf, speed=self.speed)
        elif self.status.level not in ("ok", "note") or self.status.code in _PASSING:
            if self.recording.full:
                self.status = Status(Code.HISTORY_FULL, running=self.running)
            else:
                self.status = running_or_paused(self.running)

    # -- publishing ------------------------------------------------------------------------------
    def publish(self) -> None:
        self.view = view = self._make_view()
        for fun in self._publishers:
            try:
                fun(view)
            except Exception as exc:  # a drawing bug must not kill the simulation, nor hide
                self.report_drawing_error(exc)
        self.publish_count += 1

    def report_drawing_error(self, exc: Exception) -> None:
        """Log a drawing error once (with its traceback) and show it on the status line from the
        next published view on (any thread may call this: the drawing has its own)."""
        text = f"{type(exc).__name__}: {exc}"
        self.errors.append(f"publisher: {exc!r}")
        if text not in self._reported:
            self._reported.add(text)
            log.error("drawing the page failed: %s", text, exc_info=exc)
        self._drawing_error = Status(Code.DRAWING_FAILED, detail=text)

    def _make_view(self) -> LoopView:
        history = self.history
        if history.shown is not None:
            snapshots, settings = history.shown_snapshots(), history.shown_settings
            shown_t = float(history.shown_row()["t"])
        else:
            shown_t, snapshots, settings = self.t, self._live, self.settings
        return LoopView(
            t=self.t,
            shown_t=shown_t,
            mode=self.mode,
            running=self.running,
            speed=self.speed,
            rtf=self.achieved_rtf if self.running else 0.0,
            status=self._drawing_error or self.status,
            snapshots=dict(snapshots),
            references=dict(history.references),
            settings=settings,
            grasp_frame=self.backend.grasp_frame,
            scenario=self.scenario,
            timeline_elapsed=self.lockstep.timeline_elapsed,
            history=history.window(),
            branches=tuple(history.branches),
            target_version=self.target_version,
            target_source=self.target_source,
        )

    # -- settings and targets ---------------------------------------------------------------------
    def _targets_changed(self, source: str) -> None:
        self.target_version += 1
        self.target_source = source

    def _set_target(self, targets: Targets, source: str) -> None:
        self.lockstep.each("set_targets", targets)
        for fun in self._on_targets:
            fun(targets)
        self._targets_changed(source)

    def _change(self, what: str, new, source: str = "gui") -> None:
        """Change one of the settings: in the live models now, and, while rewound, in what a
        branch from the instant shown will run with."""
        value = new(self.settings)
        if what == "targets":
            self._set_target(value, source)
        else:
            self.lockstep.each(
                {"gains": "set_gains", "terms": "set_terms", "gravity": "set_gravity", "steer": "set_steer"}[what],
                value,
            )
        if self.mode != "live":
            self.history.edit(what, new, source)
            if what == "targets":
                self._targets_changed(source)

    def _after_reset(self) -> None:
        self.lockstep.restart()
        self.history.clear()
        self._pause_at = None
        self._diverged = False
        self._drops = DropMonitor()
        self._targets_changed("reset")
        self._take_live(self.lockstep.rows())
        self._record()

    def _start_timeline(self, start_t: float, resume: bool = False) -> None:
        if self.lockstep.start_timeline(self.scenario, start_t, resume):
            self._targets_changed("timeline")

    # -- rewound ------------------------------------------------------------------------------------
    def _show(self, index: int) -> None:
        """Draw recorded row `index` (pausing the live models)."""
        t = self.history.show(index, self.running)
        self.running = False
        self._targets_changed("history")
        self.status = Status(Code.SHOWING, t=t)

    def _shown_snapshot(self) -> Snapshot:
        if self.history.shown is None:
            return self._live[self.primary]
        return snapshot_from_row(self.history.shown_row(), "")

    def _start_replay(self, start: float, until: float, speed: float) -> None:
        start = self.history.start_replay(start, until, speed, self.pacer.clock(), self.running)
        self.running = False
        self._targets_changed("history")
        self.status = Status(Code.REPLAYING, t=start, speed=speed)

    def _advance_replay(self) -> None:
        until = self.history.replay_until(self.pacer.clock())
        if until is not None:  # hold there, rewound: Live returns to the present as it was before the replay
            self._show(self.history.index_at(until))
            self.status = Status(Code.REPLAY_FINISHED, t=until, running=self.history.was_running)

    def _go_live(self, play: bool) -> None:
        self.history.go_live()
        self._targets_changed("live")
        self.running = play and not self._diverged
        self.status = running_or_paused(self.running)

    def _live_only(self, what: str) -> None:
        if self.mode != "live":
            raise BlindgraspError(f"{what} acts on the live models: press Live first")
        if self._diverged:
            raise BlindgraspError(f"{what}: the state is bad, press Reset")

    # -- commands (simulation thread) ----------------------------------------------------------------
    def _drain(self) -> bool:
        """Apply queued commands; True when the real-time anchor must restart."""
        restart = False
        with self._slot_lock:
            pending, self._slots = list(self._slots.values()), {}
        for command in pending:
            restart |= self._apply_command(command)
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return restart
            restart |= self._apply_command(command)

    def _apply_command(self, command: cmd.Command) -> bool:
        try:
            return bool(self._apply(command))
        except BlindgraspError as exc:
            self.status = Status(Code.REFUSED, detail=str(exc))
            return False

    # Each handler applies one command; True when the real-time anchor must restart.
    @functools.singledispatchmethod
    def _apply(self, command: cmd.Command) -> bool:
        raise BlindgraspError(f"unknown command {command!r}")

    @_apply.register(cmd.Pause)
    @_apply.register(cmd.Play)
    def _(self, command) -> bool:
        play = isinstance(command, cmd.Play)
        if play and self._diverged:  # the state is bad: only Reset helps
            return False
        if self.mode != "live":
            self._go_live(play=play)
        self.running = play
        self.status = running_or_paused(play)
        return play

    @_apply.register
    def _(self, command: cmd.Step) -> bool:
        if self._diverged:
            return False
        if self.mode != "live":
            self._go_live(play=False)
        self.running = False
        units = max(1, round(command.seconds / GRID_DT))
        while units > 0 and not self._diverged:
            before = self.lockstep.units
            self._advance(units)
            units -= self.lockstep.units - before
        self.publish()
        return False

    @_apply.register
    def _(self, command: cmd.Reset) -> bool:
        restored: tuple[str, ...] = ()
        if self._diverged and self.scenario is not None and self.settings.gains != self.scenario.gains:
            now, first = self.settings.gains, self.scenario.gains
            restored = tuple(k for k in GAIN_SIZES if not np.array_equal(getattr(now, k), getattr(first, k)))
            self.lockstep.each("set_gains", self.scenario.gains)
        self.lockstep.each("reset", self.scenario.keyframe if self.scenario else "paper")
        self._after_reset()
        self.running = command.play
        self.status = Status(Code.RESET, names=restored)
        self._drawing_error = None  # a Reset is also "try drawing again"
        if self._timeline_ran and self.scenario is not None:  # what was playing plays again from its start
            self._start_timeline(0.0)
            self.status = Status(Code.RESET, name=self.scenario.name, names=restored)
        return True

    @_apply.register
    def _(self, command: cmd.SetSpeed) -> bool:
        self.pacer.speed = command.speed
        return True

    # Each setting change: which setting, and its new value from the settings it applies to.
    _CHANGES = {
        cmd.SetGain: ("gains", lambda c, s: s.gains.replace(**{c.name: c.value})),
        cmd.SetGains: ("gains", lambda c, s: c.gains),
        cmd.SetTerm: ("terms", lambda c, s: dataclasses.replace(s.terms, **{c.name: c.on})),
        cmd.SetGravity: ("gravity", lambda c, s: c.vector),
        cmd.SetSteer: ("steer", lambda c, s: c.mode),
    }

    @_apply.register(cmd.SetGain)
    @_apply.register(cmd.SetGains)
    @_apply.register(cmd.SetTerm)
    @_apply.register(cmd.SetGravity)
    @_apply.register(cmd.SetSteer)
    def _(self, command) -> bool:
        what, new = self._CHANGES[type(command)]
        self._change(what, lambda s: new(command, s))
        return False

    @_apply.register
    def _(self, command: cmd.SetTarget) -> bool:
        if command.by_hand and self.lockstep.timelines is not None and self.mode == "live":
            self.lockstep.stop_timeline()
            self._timeline_ran = False
            self.status = Status(Code.TIMELINE_STOPPED)
        self._change("targets", lambda s: command.targets, source=command.source)
        return False

    @_apply.register
    def _(self, command: cmd.SnapTarget) -> bool:
        snap = self._shown_snapshot()
        return self._apply(cmd.SetTarget(Targets(snap.x_m, snap.r_virtual), "snap"))

    @_apply.register
    def _(self, command: cmd.HomeTarget) -> bool:
        return self._apply(cmd.SetTarget(Targets(*self.backend.grasp_frame), "home"))

    @_apply.register
    def _(self, command: cmd.RunTimeline) -> bool:
        if self.scenario is None:
            raise BlindgraspError("no scenario loaded")
        self._timeline_ran = True
        self._apply(cmd.Reset())
        self.running = True
        self.status = Status(Code.SCENARIO_RUNNING, name=self.scenario.name)
        return True

    @_apply.register
    def _(self, command: cmd.SetModels) -> bool:
        if self._make_models is None:
            raise BlindgraspError("this session runs fixed models")
        models = self._make_models(command.choice)
        if list(models) == list(self.models):
            return False
        settings = self.settings
        for backend in models.values():
            if self.scenario is not None:
                backend.apply_scenario(self.scenario)
            backend.set_gains(settings.gains)
            backend.set_terms(settings.terms)
            backend.set_gravity(settings.gravity)
            backend.set_steer(settings.steer)
        self.lockstep = Lockstep(models)
        self.history.new_models(models)
        self._apply(cmd.Reset())
        self.status = Status(Code.MODELS, names=tuple(self.models))
        return True

    @_apply.register
    def _(self, command: cmd.LoadScenario) -> bool:
        self.scenario = command.scenario
        self._timeline_ran = False
        self.lockstep.each("apply_scenario", command.scenario)
        self._apply(cmd.Reset())
        return True

    @_apply.register
    def _(self, command: cmd.Scrub) -> bool:
        self._show(self.history.index_at(command.t))
        return False

    @_apply.register
    def _(self, command: cmd.Back) -> bool:
        shown = self._shown_snapshot().t if self.history.shown is not None else self.t
        return self._apply(cmd.Scrub(shown - command.seconds))

    @_apply.register
    def _(self, command: cmd.Replay) -> bool:
        if not len(self.recording):
            return False
        self._start_replay(self.t - command.seconds, self.t, command.speed)
        return False

    @_apply.register
    def _(self, command: cmd.ReplaySpan) -> bool:
        if len(self.recording):
            self._start_replay(command.t0, command.t1, command.speed)
        return False

    @_apply.register
    def _(self, command: cmd.PauseAt) -> bool:
        self._pause_at = command.t
        return False

    @_apply.register
    def _(self, command: cmd.Batch) -> bool:
        return any([self._apply(c) for c in command.commands])  # a list: every one applied

    @_apply.register
    def _(self, command: cmd.ShowStep) -> bool:
        changes = self.history.setpoint_changes(self.scenario)
        if not changes:
            raise BlindgraspError("no set-point change of the scenario in the history yet")
        at = changes[-1]
        self._start_replay(at - command.before, at - command.before + command.seconds, command.speed)
        self.status = Status(Code.STEP_AGAIN, t=at, speed=command.speed)
        return False

    @_apply.register
    def _(self, command: cmd.Live) -> bool:
        if self.mode != "live":
            self._go_live(play=self.history.was_running)
        return True

    @_apply.register
    def _(self, command: cmd.ResumeFromHere) -> bool:
        if self.history.shown is None:
            return self._apply(cmd.Play())
        row, settings, by_hand = self.history.branch()
        lock = self.lockstep
        lock.configure(settings.gains, settings.terms, settings.gravity, settings.targets, settings.steer)
        t = float(row["t"])
        lock.restore(t, {name: row[prefix(name, self.primary) + "state"] for name in self.models})
        start = float(row["timeline_start"])
        lock.stop_timeline()
        if math.isfinite(start) and not by_hand:
            self._start_timeline(start, resume=True)
        self._live = FlatSnapshots(
            {name: snapshot_row(snapshot_from_row(row, prefix(name, self.primary))) for name in self.models}
        )
        self._diverged = False
        self.running = True
        self._timeline_ran = lock.timelines is not None
        self._targets_changed("branch")
        self.status = Status(Code.BRANCH, t=t)
        return True

    @_apply.register
    def _(self, command: cmd.Tap) -> bool:
        self._live_only("a tap")
        self.lockstep.tap(np.concatenate([command.force, command.torque]), command.seconds)
        force = np.any(command.force)
        size = float(np.linalg.norm(command.force if force else command.torque))
        self.status = Status(Code.TAP, t=self.t, value=size, names=("N" if force else "N m",), seconds=command.seconds)
        return False

    @_apply.register
    def _(self, command: cmd.PushDrag) -> bool:
        self._live_only("the push")
        rotation = quat_to_matrix(np.asarray(command.wxyz, dtype=float))
        self.lockstep.push(np.asarray(command.position, dtype=float), rotation)
        return False

    @_apply.register
    def _(self, command: cmd.PushRelease) -> bool:
        self.lockstep.push(None)
        return False
