"""The simulation thread's state, and what it does to it: the models in lockstep, the history, the
status, and the mechanics the command handlers share (advance, record, show, replay, branch).

One owner: the simulation thread (app/loop/simloop.py) holds the one LoopState and no other thread
touches it; they read the LoopView it makes (app/loop/view.py) and submit commands.
"""

from __future__ import annotations

from collections.abc import Callable

from blindgrasp.app.loop.history import History
from blindgrasp.app.loop.lockstep import GRID_DT, UNITS_PER_SAMPLE, Lockstep
from blindgrasp.app.loop.pacer import Pacer
from blindgrasp.app.loop.settings import Settings
from blindgrasp.app.loop.status import Code, Situation, Status, next_status, running_or_paused
from blindgrasp.app.loop.steering import SteeringLog
from blindgrasp.app.loop.view import Display, LoopView
from blindgrasp.control import Targets
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import DropMonitor, SimulationDiverged, TipThrough
from blindgrasp.sim.backends.snapshot import FlatSnapshots, Snapshot
from blindgrasp.sim.recording import Recording, snapshot_from_row
from blindgrasp.sim.scenario import Scenario

SETTERS = {"gains": "set_gains", "terms": "set_terms", "gravity": "set_gravity", "steer": "set_steer"}


class LoopState:
    """Everything the simulation thread owns. `make_models(choice)` builds the models for a
    SetModels command ("mujoco", "paper", "both"); `clock` is the wall clock of the pacing."""

    def __init__(
        self,
        models: dict[str, Backend],
        scenario: Scenario | None,
        running: bool,
        history_cap: int,
        make_models: Callable[[str], dict[str, Backend]] | None,
        clock: Callable[[], float],
    ) -> None:
        self.lockstep = Lockstep(models)
        self.history = History(self.lockstep.models, history_cap)
        self.make_models = make_models
        self.scenario = scenario
        self.running = running
        self.pacer = Pacer(clock)
        self.status = running_or_paused(running)
        self.drawing_error: Status | None = None  # on the status line until a reset
        self.display = Display(trails=len(models) > 1)  # contact trails on when two models run side by side
        self.pause_at: float | None = None  # PauseAt: the simulated time to pause at
        self.target_version = 0
        self.target_source = "reset"
        self.run_on = False  # after a scenario's timeline ends: run on (True) or pause at its end
        self.timeline_ran = False  # the scenario's timeline was started (and not taken over by hand): Reset reruns it
        self.live = FlatSnapshots({})  # the live instant: each model's flat sample row, and its snapshot when read
        self.diverged = False
        self.drops = DropMonitor()
        self.on_targets: list[Callable[[Targets], None]] = []  # probes told of every new target
        self.steering = SteeringLog()  # what the live models were given since the reset (a scenario)
        for backend in self.models.values():
            if scenario is not None:
                backend.apply_scenario(scenario)
            else:
                backend.reset()
        self.after_reset()

    # -- what the parts hold ---------------------------------------------------------------------
    @property
    def models(self) -> dict[str, Backend]:
        return self.lockstep.models

    @property
    def primary(self) -> str:
        return self.lockstep.primary

    @property
    def backend(self) -> Backend:
        """The primary model."""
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
    def settings(self) -> Settings:
        b = self.backend
        return Settings(b.targets, b.gains, b.terms, tuple(float(g) for g in b.gravity_vector), b.steer)

    # -- advancing --------------------------------------------------------------------------------
    def caught_up(self) -> bool:
        return self.t >= self.pacer.goal() - 0.5 * GRID_DT

    def advance_toward(self, goal: float, budget: float) -> None:
        """Advance toward simulated time `goal` for at most `budget` s of the pacing clock."""
        budget_end = self.pacer.clock() + budget  # never starve publishing
        while self.running and self.t < goal - 0.5 * GRID_DT and self.pacer.clock() < budget_end:
            self.advance(max(1, min(round((goal - self.t) / GRID_DT), UNITS_PER_SAMPLE)))
        if self.t < goal - 0.1:  # cannot keep up: do not bank the debt
            self.pacer.restart(self.t)

    def advance(self, units: int) -> None:
        """Advance every model by `units` ms (never past a sample), then record if a sample is due."""
        try:
            changed, rows = self.lockstep.advance_sampled(units)
        except SimulationDiverged as exc:
            self.diverge(exc)
            return
        self.live = FlatSnapshots(rows)
        dropped = self.drops.update_rows(rows[self.primary][None])[1]
        if dropped:  # a physical event: pause there and say so (Play goes on, Reset starts again)
            self.running = False
            self.status = Status(Code.DROPPED, detail=dropped)
        if changed:
            self.targets_changed("timeline")
        if self.lockstep.timeline_finished():
            self.lockstep.stop_timeline()
            if not self.run_on:  # paused at its end: its instants stay in the history
                self.running = False
            self.status = Status(Code.SCENARIO_FINISHED, name=self.scenario.name, running=self.running)
        if self.lockstep.sample_due():
            self.record()
        self.status = next_status(self.status, self.situation())
        if self.pause_at is not None and self.lockstep.sample_due() and self.t >= self.pause_at - 1e-9:
            self.pause_at, self.running = None, False
            self.status = Status(Code.PAUSED_AT, t=self.t)

    def situation(self) -> Situation:
        live, primary = self.live, self.primary
        f, t, residual = (live.value(primary, name) for name in ("f", "t", "constraint_residual"))
        timeline = None
        if self.lockstep.timelines is not None:
            timeline = (self.scenario.name, self.lockstep.timeline_elapsed, self.scenario.duration)
        return Situation(
            t=t,
            live=self.mode == "live",
            running=self.running,
            dropped=self.drops.dropped_at is not None,
            detached=tuple(FINGERS[j] for j in range(3) if f[j] <= 0.0),
            residual=residual,
            timeline=timeline,
            rtf=self.pacer.rtf,
            speed=self.speed,
            history_full=self.recording.full,
        )

    def record(self) -> None:
        states = {name: b.get_state() for name, b in self.models.items()}
        self.history.record(self.t, self.lockstep.timeline_start, self.settings, self.live, states, self.live.rows)

    def diverge(self, exc: Exception) -> None:
        self.running = False
        self.diverged = True
        if isinstance(exc, TipThrough):  # a physical event at the contact law's limit, not a failure
            self.status = Status(Code.TIP_THROUGH, detail=str(exc))
        else:
            self.status = Status(Code.DIVERGED, detail=str(exc))

    # -- settings and targets ----------------------------------------------------------------------
    def targets_changed(self, source: str) -> None:
        self.target_version += 1
        self.target_source = source

    def set_target(self, targets: Targets, source: str) -> None:
        self.lockstep.each("set_targets", targets)
        for fun in self.on_targets:
            fun(targets)
        self.targets_changed(source)

    def change(self, what: str, new, source: str = "gui") -> None:
        """Change one of the settings: in the live models now, and, while rewound, in what a
        branch from the instant shown will run with. new(settings) is the new value."""
        value = new(self.settings)
        if what == "targets":
            self.set_target(value, source)
        else:
            self.lockstep.each(SETTERS[what], value)
        self.steering.add(self.sim_t, what, value)
        if self.mode != "live":
            self.history.edit(what, new, source)
            if what == "targets":
                self.targets_changed(source)

    @property
    def sim_t(self) -> float:
        """The primary model's simulated time, steps x dt: where a scenario's event lands again."""
        return self.backend.steps * self.backend.dt

    def after_reset(self) -> None:
        self.lockstep.on_event = self.steering.add
        self.steering.restart(self.scenario.keyframe if self.scenario else "paper", self.settings, self.speed)
        self.lockstep.restart()
        self.history.clear()
        self.pause_at = None
        self.diverged = False
        self.drops = DropMonitor()
        self.targets_changed("reset")
        self.live = FlatSnapshots(self.lockstep.rows())
        self.record()

    def start_timeline(self, start_t: float, resume: bool = False) -> None:
        if self.lockstep.start_timeline(self.scenario, start_t, resume):
            self.targets_changed("timeline")

    # -- rewound ----------------------------------------------------------------------------------
    def show(self, index: int) -> None:
        """Draw recorded row `index` (pausing the live models)."""
        t = self.history.show(index, self.running)
        self.running = False
        self.targets_changed("history")
        self.status = Status(Code.SHOWING, t=t)

    def shown_snapshot(self) -> Snapshot:
        if self.history.shown is None:
            return self.live[self.primary]
        return snapshot_from_row(self.history.shown_row(), "")

    def start_replay(self, start: float, until: float, speed: float) -> None:
        start = self.history.start_replay(start, until, speed, self.pacer.clock(), self.running)
        self.running = False
        self.targets_changed("history")
        self.status = Status(Code.REPLAYING, t=start, speed=speed)

    def advance_replay(self) -> None:
        until = self.history.replay_until(self.pacer.clock())
        if until is not None:  # hold there, rewound: Live returns to the present as it was before the replay
            self.show(self.history.index_at(until))
            self.status = Status(Code.REPLAY_FINISHED, t=until, running=self.history.was_running)

    def go_live(self, play: bool) -> None:
        self.history.go_live()
        self.targets_changed("live")
        self.running = play and not self.diverged
        self.status = running_or_paused(self.running)

    def live_only(self, what: str) -> None:
        if self.mode != "live":
            raise BlindgraspError(f"{what} acts on the live models: press Live first")
        if self.diverged:
            raise BlindgraspError(f"{what}: the state is bad, press Reset")

    # -- the view -----------------------------------------------------------------------------------
    def make_view(self, seq: int, applied: int) -> LoopView:
        history = self.history
        if history.shown is not None:
            snapshots, settings = history.shown_snapshots(), history.shown_settings
            shown_t = float(history.shown_row()["t"])
        else:
            shown_t, snapshots, settings = self.t, self.live, self.settings
        return LoopView(
            t=self.t,
            shown_t=shown_t,
            mode=self.mode,
            running=self.running,
            speed=self.speed,
            rtf=self.pacer.rtf if self.running else 0.0,
            status=self.drawing_error or self.status,
            snapshots=dict(snapshots),
            references=dict(history.references),
            settings=settings,
            grasp_frames={name: b.grasp_frame for name, b in self.models.items()},
            scenario=self.scenario,
            timeline_elapsed=self.lockstep.timeline_elapsed,
            history=history.window(),
            branches=tuple(history.branches),
            target_version=self.target_version,
            target_source=self.target_source,
            recording=history.recording.frozen(),
            display=self.display,
            mjcf=str(self.backend.mjcf),
            seq=seq,
            applied=applied,
            run_on=self.run_on,
        )
