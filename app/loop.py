"""The simulation thread: it owns the backends, steps them, records the history, publishes a view.

Nothing outside this thread touches a backend. Callbacks (viser's threads) submit typed commands
(app/commands.py) to a queue, and targets from a dragged gizmo to a latest-wins slot; `tick()`
drains both between steps, advances the physics at the chosen speed, records a sample (with the
full state, for rewinding) every 10 ms of simulated time, and publishes a frozen `LoopView` that
readers on other threads use instead of the backends.

One or two backends ("models") run in lockstep: the first is the primary (drawn as the hand and
object), a second one (the paper's model beside MuJoCo) is drawn as a ghost. Both get the same
commands, targets, gains, switches and timeline. Time advances on a 1 ms grid that both step
sizes divide, so both models are always at the same simulated instant.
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

from blindgrasp.app import commands as cmd
from blindgrasp.app.pacer import Pacer
from blindgrasp.control import Gains, Targets, Terms
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.gains import GAIN_SIZES, STEER_MODES, TERM_NAMES
from blindgrasp.control.law import N_PACKED_GAINS, pack_gains, pack_targets, unpack_gains, unpack_targets
from blindgrasp.control.rotations import quat_to_matrix
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import SETTLE_S, DropMonitor, SimulationDiverged, TipThrough, Watchdog
from blindgrasp.sim.backends.snapshot import Snapshot
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS, Recording, snapshot_from_row
from blindgrasp.sim.scenario import Pushes, Scenario, Timeline

SAMPLE_DT = cmd.SAMPLE_DT
GRID_DT = 1e-3  # s: the loop advances in whole milliseconds (4 MuJoCo steps, 5 paper-model steps)
UNITS_PER_SAMPLE = round(SAMPLE_DT / GRID_DT)
EXPORT_CAP = 18_000  # samples kept: 3 minutes of simulated time at 100 Hz (export and history)
PLOT_WINDOW_S = 10.0
GHOST = "paper"  # the model drawn as a ghost when two run side by side
log = logging.getLogger("blindgrasp")


@dataclass(frozen=True)
class Status:
    """What the status line shows: a level and a sentence."""

    level: str  # "ok" | "note" | "warning" | "error"
    text: str


@dataclass(frozen=True)
class Settings:
    """What the controller and the physics are given: targets, gains, term switches, gravity."""

    targets: Targets
    gains: Gains
    terms: Terms
    gravity: tuple  # the gravity vector [m/s^2], zero when off
    steer: str = "virtual"  # what the set-points steer (control/steer.py): "virtual" (the paper's) or "object"

    @property
    def gravity_on(self) -> bool:
        return any(g != 0.0 for g in self.gravity)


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


def _prefix(model: str, primary: str) -> str:
    return "" if model == primary else f"{model}:"


def history_columns(models: dict[str, Backend]) -> dict:
    """The recording's columns: every snapshot array of every model (float32, the ghost's under
    "paper:"), each model's full state (float64), and the settings in force."""
    primary = next(iter(models))
    columns = {"t": ((), np.float64)}
    for name, backend in models.items():
        p = _prefix(name, primary)
        columns.update({p + k: (shape, np.float32) for k, shape in SNAPSHOT_COLUMNS.items() if k != "t"})
        columns[p + "state"] = ((backend.state_size,), np.float64)
    columns.update({"targets": ((12,), np.float64), "gains": ((N_PACKED_GAINS,), np.float64),
                    "terms": ((len(TERM_NAMES),), np.float64), "gravity": ((3,), np.float64),
                    "timeline_start": ((), np.float64), "steer": ((), np.float64)})  # fmt: skip
    return columns


def _unpack_settings(row: dict) -> Settings:
    return Settings(unpack_targets(row["targets"]), unpack_gains(row["gains"]), Terms(*(bool(v) for v in row["terms"])),
                    tuple(float(g) for g in row["gravity"]), STEER_MODES[int(row["steer"])])  # fmt: skip


class SimLoop:
    """Runs the models in a background thread at `speed` x real time; see the module docstring."""

    def __init__(self, models: dict[str, Backend] | Backend, scenario: Scenario | None = None,
                 publish_hz: float = 50.0, running: bool = True, history_cap: int = EXPORT_CAP,
                 make_models: Callable[[str], dict[str, Backend] | Backend] | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:  # fmt: skip
        """make_models(choice) builds the models for a SetModels command ("mujoco", "paper", "both")."""
        if isinstance(models, Backend):
            models = {models.name: models}
        self.models = dict(models)
        self.primary = next(iter(self.models))
        self._make_models = make_models
        self._history_cap = history_cap
        self.scenario = scenario
        self.publish_hz = publish_hz
        self.recording = Recording(history_columns(self.models), cap=history_cap)
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._slots: dict[type, object] = {}  # the newest of a flood (a gizmo drag): SetTarget, PushDrag
        self._slot_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publishers: list[Callable[[LoopView], None]] = []
        self.errors: collections.deque = collections.deque(maxlen=100)  # publisher failures, newest last
        self._reported: set[str] = set()  # drawing errors logged already (each once)
        self._drawing_error: Status | None = None  # the last one, on the status line until a reset
        # (time.monotonic(), x_d) of the last targets applied: the bench's latency probe.
        self.applied_targets: collections.deque = collections.deque(maxlen=256)
        self.publish_count = 0
        # State owned by the simulation thread:
        self.running = running
        self.pacer = Pacer(clock)
        self.status = Status("ok", "running" if running else "paused")
        self.mode = "live"
        self._units = 0  # GRID_DT units since the last reset: the present is _units * GRID_DT
        self._timelines: dict[str, Timeline] | None = None
        self._timeline_start: float | None = None
        self._taps: dict[str, Pushes] = {name: Pushes() for name in self.models}  # the app's taps, per model
        self.pushing = False  # a viewer drags the push gizmo
        self._shown: int | None = None  # recording row drawn while rewound
        self._replay: tuple[float, float, float, float] | None = None  # (t from, wall start, speed, t until)
        self._was_running = False  # running before the rewind: Live runs on if it was
        self._timeline_ran = False  # the scenario's timeline was started (and not taken over by hand): Reset reruns it
        self._edits: dict[str, object] = {}  # settings changed while rewound: they go into a branch
        self._shown_settings: Settings | None = None
        self.branches: list[float] = []
        self.target_version = 0
        self.target_source = "reset"
        self._live: dict[str, Snapshot] = {}
        self._references: dict[str, Snapshot] = {}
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
    def submit(self, command) -> None:
        """Queue a command for the simulation thread (app/commands.py)."""
        if isinstance(command, cmd.PushDrag) or isinstance(command, cmd.SetTarget) and command.source == "gizmo":
            with self._slot_lock:  # a drag floods updates: only the newest matters
                self._slots[type(command)] = command
            return
        self._commands.put(command)

    def execute(self, command) -> None:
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

    @property
    def backend(self) -> Backend:
        """The primary model (for the simulation thread and for tests that own the loop)."""
        return self.models[self.primary]

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="blindgrasp-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    # -- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.publish_hz
        next_publish = time.perf_counter()
        self.pacer.restart(self.t)
        while not self._stop.is_set():
            self.tick(budget=0.8 * period)
            now = time.perf_counter()
            if now >= next_publish:
                self.publish()
                next_publish = max(next_publish + period, now + 0.25 * period)
            if not self.running or self._caught_up():
                time.sleep(max(0.0, min(next_publish - time.perf_counter(), 0.005)))

    @property
    def t(self) -> float:
        return self._units * GRID_DT

    def _caught_up(self) -> bool:
        return self.t >= self.pacer.goal() - 0.5 * GRID_DT

    @property
    def speed(self) -> float:
        return self.pacer.speed

    @property
    def achieved_rtf(self) -> float:
        return self.pacer.rtf

    def tick(self, budget: float = 0.016) -> None:
        """Apply queued commands, then advance the live models (or the replay) toward real time."""
        if self._drain():
            self.pacer.restart(self.t)
        if self.mode == "replay":
            self._advance_replay()
        elif self.running:
            goal = self.pacer.goal()
            budget_end = self.pacer.clock() + budget  # never starve publishing
            while self.running and self.t < goal - 0.5 * GRID_DT and self.pacer.clock() < budget_end:
                self._advance(max(1, min(round((goal - self.t) / GRID_DT), UNITS_PER_SAMPLE)))
            if self.t < goal - 0.1:  # cannot keep up: do not bank the debt
                self.pacer.restart(self.t)
        self.pacer.mark(self.t)

    def _advance(self, units: int) -> None:
        """Advance every model by `units` ms (never past a sample), then sample if one is due."""
        units = min(units, UNITS_PER_SAMPLE - self._units % UNITS_PER_SAMPLE)
        changed = False
        try:
            for name, backend in self.models.items():
                timeline, taps = self._timelines[name] if self._timelines else None, self._taps[name]
                steps = round(units * GRID_DT / backend.dt)
                while steps > 0:
                    due = (timeline.steps_to_next_event(backend.steps, taps) if timeline
                           else taps.steps_to_next_change(backend.steps))  # fmt: skip
                    n = min(steps, due or steps)
                    backend.step(n)
                    steps -= n
                    changed |= self._apply_due(name)  # set-points and pushes land on the step they are due at
            self._units += units
            live = {name: b.checked_snapshot() for name, b in self.models.items()}
        except SimulationDiverged as exc:
            self._diverge(exc)
            return
        self._live = live
        dropped = self._drops.update(live[self.primary])
        if dropped:  # a physical event: pause there and say so (Play goes on, Reset starts again)
            self.running = False
            self.status = Status("warning", f"{dropped}. Paused; Reset starts again.")
        if changed:
            self._targets_changed("timeline")
        if self._timelines is not None and self._timelines[self.primary].finished(self.backend.steps):
            self._stop_timeline()
            self.status = Status("ok", f"scenario '{self.scenario.name}' finished; holding its last target")
        if self._units % UNITS_PER_SAMPLE == 0:
            self._record()
        self._update_status()

    def _record(self) -> None:
        extra = {"t": self.t, "timeline_start": np.nan if self._timeline_start is None else self._timeline_start,
                 "targets": pack_targets(self.settings.targets), "gains": pack_gains(self.settings.gains),
                 "terms": np.array([getattr(self.settings.terms, name) for name in TERM_NAMES], dtype=float),
                 "gravity": np.asarray(self.settings.gravity),
                 "steer": float(STEER_MODES.index(self.settings.steer))}  # fmt: skip
        values = {}
        for name, snap in self._live.items():
            p = _prefix(name, self.primary)
            values.update({p + k: v for k, v in _snapshot_values(snap).items() if k != "t"})
            values[p + "state"] = self.models[name].get_state()
        values.update(extra)
        self.recording.add(values, self._live[self.primary])
        if self.recording.count == 1 or not self._references:
            self._references = dict(self._live)

    def _diverge(self, exc: Exception) -> None:
        self.running = False
        self._diverged = True
        if isinstance(exc, TipThrough):  # a physical event at the contact law's limit, not a failure
            self.status = Status("warning", f"{exc}: past what the soft-fingertip model describes. Paused; "
                                            "Reset starts again.")  # fmt: skip
        else:
            self.status = Status("error", f"diverged: {exc}. Paused on the last good state; Reset recovers.")

    def _update_status(self) -> None:
        if self.status.level == "error" or self.mode != "live" or self._drops.dropped_at is not None:
            return
        snap = self._live[self.primary]
        from blindgrasp.control.kinematics import FINGERS

        detached = [FINGERS[j] for j in range(3) if snap.f[j] <= 0.0]
        if detached and snap.t > SETTLE_S:
            self.status = Status("warning", f"t = {snap.t:.3f} s: {', '.join(detached)} lost contact")
        elif snap.constraint_residual is not None and snap.constraint_residual > Watchdog.WARN_RESIDUAL:
            self.status = Status("warning", f"constraint residual {snap.constraint_residual:.1e}")
        elif self._timelines is not None:
            self.status = Status("ok", f"scenario '{self.scenario.name}': {self.t - self._timeline_start:.2f} s "
                                       f"of {self.scenario.duration:g} s")  # fmt: skip
        elif self.running and self.achieved_rtf < 0.8 * self.speed and self.t > 1.0:
            self.status = Status("ok", f"running, slower than asked: {self.achieved_rtf:.2f}x of {self.speed:g}x "
                                       "(this machine cannot keep up)")  # fmt: skip
        elif self.status.level not in ("ok", "note") or self.status.text.startswith(("running", "paused", "reset")):
            state = "running" if self.running else "paused"
            if self.recording.full:  # the normal course of a long session: a note, not a warning
                self.status = Status("note", f"{state}; the history keeps the last 3 minutes")
            else:
                self.status = Status("ok", state)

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
        self._drawing_error = Status("error", f"the page could not be drawn ({text}); the server's log has the details")

    def _make_view(self) -> LoopView:
        if self._shown is not None:
            row = self.recording.row(self._shown)
            shown_t = float(row["t"])
            snapshots = {name: snapshot_from_row(row, _prefix(name, self.primary)) for name in self.models}
            settings = self._shown_settings
        else:
            shown_t, snapshots, settings = self.t, self._live, self.settings
        held = len(self.recording)
        first = self.recording.row(0)["t"] if held else 0.0
        last = self.recording.row(-1)["t"] if held else 0.0
        return LoopView(
            t=self.t, shown_t=shown_t, mode=self.mode, running=self.running, speed=self.speed,
            rtf=self.achieved_rtf if self.running else 0.0, status=self._drawing_error or self.status,
            snapshots=dict(snapshots),
            references=dict(self._references), settings=settings, grasp_frame=self.backend.grasp_frame,
            scenario=self.scenario, timeline_elapsed=None if self._timeline_start is None
            else self.t - self._timeline_start, history=(float(first), float(last)), branches=tuple(self.branches),
            target_version=self.target_version, target_source=self.target_source,
        )  # fmt: skip

    # -- settings ---------------------------------------------------------------------------------
    @property
    def settings(self) -> Settings:
        b = self.backend
        return Settings(b.targets, b.gains, b.terms, tuple(float(g) for g in b.gravity_vector), b.steer)

    def _each(self, method: str, *args) -> None:
        for backend in self.models.values():
            getattr(backend, method)(*args)

    def _targets_changed(self, source: str) -> None:
        self.target_version += 1
        self.target_source = source

    def _set_target(self, targets: Targets, source: str) -> None:
        self._each("set_targets", targets)
        self.applied_targets.append((time.monotonic(), targets.x_d))
        self._targets_changed(source)

    def _stop_timeline(self) -> None:
        """The timeline ends (finished, or a person took over): its disturbances end with it."""
        self._timelines, self._timeline_start = None, None
        for name in self.models:
            self._apply_due(name)

    def _after_reset(self) -> None:
        self._units = 0
        self._timelines = None
        self._timeline_start = None
        self._taps = {name: Pushes() for name in self.models}
        self.pushing = False
        for backend in self.models.values():
            backend.set_push_wrench(np.zeros(6))
            backend.set_push_spring(None)
        self.recording.clear()
        self._references = {}
        self.branches = []
        self._diverged = False
        self._drops = DropMonitor()
        self._targets_changed("reset")
        self._live = {name: b.checked_snapshot() for name, b in self.models.items()}
        self._record()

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

    def _apply_command(self, command) -> bool:
        try:
            return bool(self._apply(command))
        except BlindgraspError as exc:
            self.status = Status("warning", str(exc))
            return False

    @functools.singledispatchmethod
    def _apply(self, command) -> bool:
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
        self.status = Status("ok", "running" if play else "paused")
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
            before = self._units
            self._advance(units)
            units -= self._units - before
        self.publish()
        return False

    @_apply.register
    def _(self, command: cmd.Reset) -> bool:
        restored = ""
        if self._diverged and self.scenario is not None and self.settings.gains != self.scenario.gains:
            changed = [k for k in GAIN_SIZES if not np.array_equal(getattr(self.settings.gains, k),
                                                                   getattr(self.scenario.gains, k))]  # fmt: skip
            self._each("set_gains", self.scenario.gains)
            restored = f"; the scenario's gains are back ({', '.join(changed)})"
        self.mode, self._shown, self._replay, self._edits = "live", None, None, {}
        self._each("reset", self.scenario.keyframe if self.scenario else "paper")
        self._after_reset()
        self.running = command.play
        self.status = Status("ok", "reset" + restored)
        self._drawing_error = None  # a Reset is also "try drawing again"
        if self._timeline_ran and self.scenario is not None:  # what was playing plays again from its start
            self._start_timeline(0.0)
            self.status = Status("ok", f"reset: scenario '{self.scenario.name}' from its start" + restored)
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
        if command.by_hand and self._timelines is not None and self.mode == "live":
            self._stop_timeline()
            self._timeline_ran = False
            self.status = Status("ok", "timeline stopped: target set by hand")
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
        self.status = Status("ok", f"running scenario '{self.scenario.name}'")
        return True

    @_apply.register
    def _(self, command: cmd.SetModels) -> bool:
        if self._make_models is None:
            raise BlindgraspError("this session runs fixed models")
        models = self._make_models(command.choice)
        models = {models.name: models} if isinstance(models, Backend) else dict(models)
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
        self.models, self.primary = models, next(iter(models))
        self.recording = Recording(history_columns(self.models), cap=self._history_cap)
        self._apply(cmd.Reset())
        self.status = Status(
            "ok", f"running {' and '.join(self.models)}" + (" side by side" if len(models) > 1 else "")
        )
        return True

    @_apply.register
    def _(self, command: cmd.LoadScenario) -> bool:
        self.scenario = command.scenario
        self._timeline_ran = False
        for backend in self.models.values():
            backend.apply_scenario(command.scenario)
        self._apply(cmd.Reset())
        return True

    @_apply.register
    def _(self, command: cmd.Scrub) -> bool:
        self._show(self.recording.search("t", command.t + 1e-9))
        return False

    @_apply.register
    def _(self, command: cmd.Back) -> bool:
        shown = self._shown_snapshot().t if self._shown is not None else self.t
        return self._apply(cmd.Scrub(shown - command.seconds))

    @_apply.register
    def _(self, command: cmd.Replay) -> bool:
        if not len(self.recording):
            return False
        self._start_replay(self.t - command.seconds, self.t, command.speed)
        return False

    @_apply.register
    def _(self, command: cmd.ShowStep) -> bool:
        changes = self._setpoint_changes()
        if not changes:
            raise BlindgraspError("no set-point change of the scenario in the history yet")
        at = changes[-1]
        self._start_replay(at - command.before, at - command.before + command.seconds, command.speed)
        self.status = Status("ok", f"the set-point change at t = {at:.2f} s again, at {command.speed:g}x")
        return False

    @_apply.register
    def _(self, command: cmd.Live) -> bool:
        if self.mode != "live":
            self._go_live(play=self._was_running)
        return True

    @_apply.register
    def _(self, command: cmd.ResumeFromHere) -> bool:
        if self._shown is None:
            return self._apply(cmd.Play())
        index = self._shown
        row = self.recording.row(index)
        settings = self._shown_settings
        for name, backend in self.models.items():
            backend.set_gains(settings.gains)
            backend.set_terms(settings.terms)
            backend.set_gravity(settings.gravity)
            backend.set_targets(settings.targets)
            backend.set_steer(settings.steer)
            backend.set_state(row[_prefix(name, self.primary) + "state"])
        t = float(row["t"])
        self._units = round(t / GRID_DT)
        start = float(row["timeline_start"])
        for name, backend in self.models.items():  # the taps of the discarded future go with it
            self._taps[name].forget_after(backend.steps)
            backend.set_push_spring(None)
        self.pushing = False
        self._stop_timeline()
        if math.isfinite(start) and not self._edits.get("by_hand_target"):
            self._start_timeline(start, resume=True)
        self.recording.truncate(index + 1)
        self.branches = [b for b in self.branches if b < t] + [t]
        self._live = {name: snapshot_from_row(row, _prefix(name, self.primary)) for name in self.models}
        self.mode, self._shown, self._replay, self._edits = "live", None, None, {}
        self._diverged = False
        self.running = True
        self._timeline_ran = self._timelines is not None
        self._targets_changed("branch")
        self.status = Status("ok", f"branch from t = {t:.2f} s (the later history is discarded)")
        return True

    @_apply.register
    def _(self, command: cmd.Tap) -> bool:
        self._live_only("a tap")
        wrench = np.concatenate([command.force, command.torque])
        for name, backend in self.models.items():
            start = backend.steps
            self._taps[name].add(start, start + max(1, round(command.seconds / backend.dt)), wrench)
            self._apply_due(name)
        size = (f"{np.linalg.norm(command.force):.2g} N" if np.any(command.force)
                else f"{np.linalg.norm(command.torque):.2g} N m")  # fmt: skip
        self.status = Status("ok", f"t = {self.t:.3f} s: a tap of {size} for {command.seconds * 1e3:.0f} ms "
                                   "(the controller is not told)")  # fmt: skip
        return False

    @_apply.register
    def _(self, command: cmd.PushDrag) -> bool:
        self._live_only("the push")
        rotation = quat_to_matrix(np.asarray(command.wxyz, dtype=float))
        self._each("set_push_spring", np.asarray(command.position, dtype=float), rotation)
        self.pushing = True
        return False

    @_apply.register
    def _(self, command: cmd.PushRelease) -> bool:
        self._each("set_push_spring", None)
        self.pushing = False
        return False

    # -- helpers of the commands -------------------------------------------------------------------------
    def _live_only(self, what: str) -> None:
        if self.mode != "live":
            raise BlindgraspError(f"{what} acts on the live models: press Live first")
        if self._diverged:
            raise BlindgraspError(f"{what}: the state is bad, press Reset")

    def _apply_due(self, name: str) -> bool:
        """What is due for model `name` at its present step: the timeline's set-points and
        disturbances, and the taps; True when the targets changed."""
        backend, taps = self.models[name], self._taps[name]
        if self._timelines:
            return self._timelines[name].apply(backend, taps) is not None
        backend.set_push_wrench(taps.wrench_at(backend.steps))
        return False

    def _change(self, what: str, new, source: str = "gui") -> None:
        """Change one of the settings: in the live models now, and, while rewound, in what a
        branch from the instant shown will run with."""
        value = new(self.settings)
        {"gains": lambda: self._each("set_gains", value), "terms": lambda: self._each("set_terms", value),
         "gravity": lambda: self._each("set_gravity", value), "steer": lambda: self._each("set_steer", value),
         "targets": lambda: self._set_target(value, source)}[what]()  # fmt: skip
        if self.mode != "live":
            shown_value = new(self._shown_settings)
            self._edits[what] = shown_value
            if what == "targets" and source in ("gizmo", "gui", "snap", "home", "clamped"):
                self._edits["by_hand_target"] = True
            self._shown_settings = dataclasses.replace(self._shown_settings, **{what: shown_value})
            self._targets_changed(source) if what == "targets" else None

    def _start_timeline(self, start_t: float, resume: bool = False) -> None:
        """The scenario's timeline from start_t; resume: pick up a run recorded earlier, whose
        set-points due so far were applied then (and are in the restored settings)."""
        self._timeline_start = start_t
        self._timelines = {name: Timeline(self.scenario, b.grasp_frame, b.dt, round(start_t / b.dt))
                           for name, b in self.models.items()}  # fmt: skip
        for name, backend in self.models.items():
            if resume:
                self._timelines[name].skip_until(backend.steps)
                self._apply_due(name)  # only the disturbances in force
            elif self._apply_due(name):
                self._targets_changed("timeline")

    def _show(self, index: int) -> None:
        """Draw recorded row `index` (pausing the live models)."""
        if self.mode == "live":
            self._was_running = self.running
        self.running = False
        self.mode = "scrub"
        self._replay = None
        self._shown = index
        recorded = _unpack_settings(self.recording.row(index))
        self._shown_settings = dataclasses.replace(
            recorded, **{k: v for k, v in self._edits.items() if k in ("targets", "gains", "terms", "gravity")}
        )
        self._targets_changed("history")
        self.status = Status("ok", f"showing t = {self.recording.row(index)['t']:.2f} s of the history "
                                   "(Live returns, Resume from here branches)")  # fmt: skip

    def _shown_snapshot(self) -> Snapshot:
        if self._shown is None:
            return self._live[self.primary]
        return snapshot_from_row(self.recording.row(self._shown), "")

    def _setpoint_changes(self) -> list[float]:
        """When the scenario's set-points changed the target (after its start), within the history [s]."""
        if not len(self.recording) or self.scenario is None:
            return []
        starts = self.recording.data(names=("t", "timeline_start"))
        first, last = float(starts["t"][0]), float(starts["t"][-1])
        out = []
        for start in np.unique(starts["timeline_start"][np.isfinite(starts["timeline_start"])]):
            out += [float(start) + sp.t for sp in self.scenario.setpoints if sp.t > 0.0
                    and first <= float(start) + sp.t <= last]  # fmt: skip
        return sorted(out)

    def _start_replay(self, start: float, until: float, speed: float) -> None:
        """Play the recorded [start, until] at `speed` x real time, then hold at `until`."""
        first, last = float(self.recording.row(0)["t"]), float(self.recording.row(-1)["t"])
        start = min(max(first, start), last)
        self._show(self.recording.search("t", start + 1e-9))
        self.mode = "replay"
        self._replay = (start, self.pacer.clock(), speed, min(max(until, start), last))
        self.status = Status("ok", f"replaying from t = {start:.2f} s at {speed:g}x")

    def _go_live(self, play: bool) -> None:
        self.mode, self._shown, self._replay = "live", None, None
        self._edits = {}
        self._targets_changed("live")
        self.running = play and not self._diverged
        self.status = Status("ok", "running" if self.running else "paused")

    def _advance_replay(self) -> None:
        start, wall0, speed, until = self._replay
        t = start + (self.pacer.clock() - wall0) * speed
        if t >= until:  # hold there, rewound: Live returns to the present as it was before the replay
            self._show(self.recording.search("t", until + 1e-9))
            self.status = Status("ok", f"replay finished at t = {until:.2f} s (Live: back to the present, "
                                       + ("running)" if self._was_running else "paused)"))  # fmt: skip
            return
        index = self.recording.search("t", t + 1e-9)
        if index != self._shown:
            self._shown = index
            self._shown_settings = _unpack_settings(self.recording.row(index))


def _snapshot_values(snap: Snapshot) -> dict:
    out = {}
    for name in SNAPSHOT_COLUMNS:
        value = getattr(snap, name)
        out[name] = np.nan if value is None else value
    return out
