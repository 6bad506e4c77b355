"""The models in lockstep: one or two backends on a 1 ms grid, with the scenario's timeline and
the app's taps and push spring.

Both step sizes divide the grid (4 MuJoCo steps, 5 paper-model steps), so the models are always
at the same simulated instant; each is stepped up to its next due event (a set-point, a
disturbance, a tap starting or ending), so that every change lands on the step it is due at.
"""

from __future__ import annotations

import numpy as np

from blindgrasp.app.loop.commands import SAMPLE_DT
from blindgrasp.control import Targets
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.scenario import Pushes, Scenario, Timeline

GRID_DT = 1e-3  # s: the loop advances in whole milliseconds
UNITS_PER_SAMPLE = round(SAMPLE_DT / GRID_DT)


class Lockstep:
    """The models (the primary first), the present on the grid, the timeline and the taps."""

    def __init__(self, models: dict[str, Backend]) -> None:
        self.models = dict(models)
        self.primary = next(iter(self.models))
        self.units = 0  # GRID_DT units since the last reset: the present is units * GRID_DT
        self.timelines: dict[str, Timeline] | None = None
        self.timeline_start: float | None = None  # s, when the running timeline started
        self.taps: dict[str, Pushes] = {name: Pushes() for name in self.models}
        self.pushing = False  # a viewer drags the push gizmo
        self.on_event = None  # fun(t, kind, value): what the primary model is given (app/loop/steering.py)

    @property
    def t(self) -> float:
        return self.units * GRID_DT

    @property
    def backend(self) -> Backend:
        return self.models[self.primary]

    def each(self, method: str, *args) -> None:
        """Call one backend method on every model alike."""
        for backend in self.models.values():
            getattr(backend, method)(*args)

    def configure(self, gains, terms, gravity, targets: Targets | None = None, steer: str | None = None) -> None:
        """Give every model the same settings."""
        self.each("set_gains", gains)
        self.each("set_terms", terms)
        self.each("set_gravity", gravity)
        if steer is not None:
            self.each("set_steer", steer)
        if targets is not None:
            self.each("set_targets", targets)

    def advance(self, units: int) -> bool:
        """Advance every model by `units` ms, never past a sample (call again for the rest);
        True when the timeline changed the targets. SimulationDiverged passes through."""
        return self._advance(units, sample=False)[0]

    def advance_sampled(self, units: int) -> tuple[bool, dict[str, np.ndarray]]:
        """advance(), and then each model's checked flat sample row, as rows() gives it. When no
        event lands on a model's last step, its last steps and its row are one compiled call
        (Backend.step_sampled): half the calls from Python, which cost about as much as the
        steps themselves at the app's fastest."""
        return self._advance(units, sample=True)

    def _advance(self, units: int, sample: bool) -> tuple[bool, dict[str, np.ndarray]]:
        units = min(units, UNITS_PER_SAMPLE - self.units % UNITS_PER_SAMPLE)
        changed = False
        rows = {}
        for name, backend in self.models.items():
            timeline, taps = self.timelines[name] if self.timelines else None, self.taps[name]
            steps = round(units * GRID_DT / backend.dt)
            while steps > 0:
                due = (
                    timeline.steps_to_next_event(backend.steps, taps)
                    if timeline
                    else taps.steps_to_next_change(backend.steps)
                )
                if sample and (due is None or due > steps):  # nothing is due at the last step:
                    rows[name] = backend.step_sampled(steps)  # its row is the state after it
                    break
                n = min(steps, due or steps)
                backend.step(n)
                steps -= n
                changed |= self.apply_due(name)  # set-points and pushes land on the step they are due at
            if sample and name not in rows:
                rows[name] = backend.checked_row()
        self.units += units
        return changed, rows

    def sample_due(self) -> bool:
        return self.units % UNITS_PER_SAMPLE == 0

    def rows(self) -> dict[str, np.ndarray]:
        """Each model's checked flat sample row (sim/backends/snapshot.py; SimulationDiverged when one is bad)."""
        return {name: b.checked_row() for name, b in self.models.items()}

    def apply_due(self, name: str) -> bool:
        """What is due for model `name` at its present step: the timeline's set-points and
        disturbances, and the taps; True when the targets changed."""
        backend, taps = self.models[name], self.taps[name]
        if self.timelines:
            timeline = self.timelines[name]
            targets = timeline.apply(backend, taps)
            if self.on_event is not None and name == self.primary:
                t = backend.steps * backend.dt
                for change in timeline.applied_changes:
                    self._log_settings(t, backend)
                    if change.speed is not None:
                        self.on_event(t, "speed", change.speed)
                if targets is not None:
                    self.on_event(t, "targets", targets)
                self.on_event(t, "wrench", timeline.pushes.wrench_at(backend.steps) + taps.wrench_at(backend.steps))
            return targets is not None
        backend.set_push_wrench(taps.wrench_at(backend.steps))
        if self.on_event is not None and name == self.primary:
            self.on_event(backend.steps * backend.dt, "wrench", taps.wrench_at(backend.steps))
        return False

    def _log_settings(self, t: float, backend: Backend) -> None:
        for kind, value in (
            ("gains", backend.gains),
            ("terms", backend.terms),
            ("gravity", backend.gravity_vector),
            ("steer", backend.steer),
        ):
            self.on_event(t, kind, value)

    # -- the timeline ------------------------------------------------------------------------------
    def start_timeline(self, scenario: Scenario, start_t: float, resume: bool = False) -> bool:
        """The scenario's timeline from start_t; resume: pick up a run recorded earlier, whose
        set-points due so far were applied then (and are in the restored settings). True when it
        changed the targets now."""
        self.timeline_start = start_t
        self.timelines = {
            name: Timeline(scenario, b.grasp_frame, b.dt, round(start_t / b.dt)) for name, b in self.models.items()
        }
        changed = False
        for name, backend in self.models.items():
            if resume:
                self.timelines[name].skip_until(backend.steps)
                self.apply_due(name)  # only the disturbances in force
            elif self.apply_due(name):
                changed = True
        return changed

    def stop_timeline(self) -> None:
        """The timeline ends (finished, or a person took over): its disturbances end with it."""
        self.timelines, self.timeline_start = None, None
        for name in self.models:
            self.apply_due(name)

    def timeline_finished(self) -> bool:
        return self.timelines is not None and self.timelines[self.primary].finished(self.backend.steps)

    @property
    def timeline_elapsed(self) -> float | None:
        """s since the timeline started, None when none runs."""
        return None if self.timeline_start is None else self.t - self.timeline_start

    # -- taps and the push spring ----------------------------------------------------------------
    def tap(self, wrench: np.ndarray, seconds: float) -> None:
        """A constant wrench (6,) on the object of every model, from now for `seconds`."""
        for name, backend in self.models.items():
            start = backend.steps
            self.taps[name].add(start, start + max(1, round(seconds / backend.dt)), wrench)
            self.apply_due(name)

    def push(self, position: np.ndarray | None, rotation: np.ndarray | None = None) -> None:
        """The push spring toward the gizmo's pose; None lets go."""
        if position is None:
            self.each("set_push_spring", None)
        else:
            self.each("set_push_spring", position, rotation)
        self.pushing = position is not None

    def restart(self) -> None:
        """The grid at 0, no timeline, no taps, no push (the models were just reset)."""
        self.units = 0
        self.timelines = None
        self.timeline_start = None
        self.taps = {name: Pushes() for name in self.models}
        self.pushing = False
        for backend in self.models.values():
            backend.set_push_wrench(np.zeros(6))
            backend.set_push_spring(None)

    def restore(self, t: float, states: dict[str, np.ndarray]) -> None:
        """Back to a recorded instant: each model's full state; the taps of the discarded future
        go with it, and so does the push."""
        for name, backend in self.models.items():
            backend.set_state(states[name])
        self.units = round(t / GRID_DT)
        for name, backend in self.models.items():
            self.taps[name].forget_after(backend.steps)
            backend.set_push_spring(None)
        self.pushing = False
