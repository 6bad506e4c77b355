"""The simulation thread: it owns the backend, steps it at the chosen speed, records, publishes.

Nothing outside this thread touches the backend. GUI and gizmo callbacks call the `request_*`
methods, which put a command on a queue (or, for targets, into a latest-wins slot); the thread
drains both between steps. Publishing (the scene, the plots) happens on this thread too, from
the snapshot it just took, so what is drawn is always one consistent instant.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control import Targets
from control.errors import BlindgraspError
from sim.backend import Backend, SimulationDiverged, Snapshot, Watchdog
from sim.recording import SNAPSHOT_COLUMNS, Recording, snapshot_columns
from sim.run import SETTLE_S
from sim.scenario import Scenario

SAMPLE_DT = 0.01  # s of simulated time between recorded samples (plots and export)
MAX_SPEED = 64.0  # "as fast as it can" is a speed, not a special case
EXPORT_CAP = 18_000  # samples kept: 3 minutes of simulated time at 100 Hz
PLOT_WINDOW_S = 10.0


def app_recording() -> Recording:
    """Every snapshot column in float32 (1e-8 m at the hand's scale), capped at EXPORT_CAP."""
    return Recording(snapshot_columns(SNAPSHOT_COLUMNS, np.float32), cap=EXPORT_CAP)


@dataclass(frozen=True)
class Status:
    """What the status line shows: a level and a sentence."""

    level: str  # "ok" | "warning" | "error"
    text: str


class SimLoop:
    """Runs the backend in a background thread at `speed` x real time."""

    def __init__(self, backend: Backend, scenario: Scenario | None = None, publish_hz: float = 50.0) -> None:
        self.backend = backend
        self.scenario = scenario
        self.publish_hz = publish_hz
        self.recording = app_recording()
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._target_slot: Targets | None = None
        self._target_source_pending = "gui"
        self._active_setpoint = None
        self._target_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publishers: list[Callable[[SimLoop, Snapshot], None]] = []
        # State owned by the sim thread (read-only for others):
        self.running = True
        self.speed = 1.0
        self.status = Status("ok", "running")
        self.timeline_t0: float | None = None  # sim time the scenario timeline started at
        self.achieved_rtf = 0.0
        self.last_snapshot: Snapshot | None = None
        self.target_version = 0  # bumps whenever the target changes (for the gizmo to follow)
        self.target_source = "reset"
        self.publish_count = 0
        self.errors: collections.deque = collections.deque(maxlen=100)  # publisher failures, newest last
        self._rtf_marks: list[tuple[float, float]] = []
        # (time.monotonic(), x_d) of the last targets applied: the bench's latency probe.
        self.applied_targets: collections.deque = collections.deque(maxlen=256)
        self._last_sample_t = -math.inf
        if scenario is not None:
            backend.apply_scenario(scenario)
        else:
            backend.reset()
        self._take_sample(force=True)

    # -- requests (any thread) -------------------------------------------------------------
    def request(self, name: str, value=None) -> None:
        """Queue a command for the sim thread: pause, play, step, reset, speed, gains, terms,
        gravity, timeline, snap_target, scenario."""
        self._commands.put((name, value))

    def request_target(self, targets: Targets, source: str = "gui") -> None:
        """Latest wins: only the newest target is applied at the next step."""
        with self._target_lock:
            self._target_slot = targets
            self._target_source_pending = source

    def add_publisher(self, fun: Callable[[SimLoop, Snapshot], None]) -> None:
        self._publishers.append(fun)

    # -- the thread ----------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="blindgrasp-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        period = 1.0 / self.publish_hz
        next_publish = time.perf_counter()
        wall_anchor, sim_anchor = time.perf_counter(), self.backend.time
        while not self._stop.is_set():
            anchors_changed = self._drain()
            now = time.perf_counter()
            if anchors_changed:
                wall_anchor, sim_anchor = now, self.backend.time
            if self.running:
                goal = sim_anchor + (now - wall_anchor) * self.speed
                budget_end = now + 0.8 * period  # never starve publishing
                while self.running and self.backend.time < goal - 0.5 * self.backend.dt:
                    self._advance(min(SAMPLE_DT, goal - self.backend.time))
                    if time.perf_counter() > budget_end:
                        break
                if self.backend.time < goal - 0.1:  # cannot keep up: do not bank the debt
                    wall_anchor, sim_anchor = time.perf_counter(), self.backend.time
            now = time.perf_counter()
            self._mark_rtf(now)
            if now >= next_publish:
                self._publish()
                next_publish = max(next_publish + period, now + 0.25 * period)
            sleep = next_publish - time.perf_counter()
            if not self.running or self.backend.time >= sim_anchor + (time.perf_counter() - wall_anchor) * self.speed:
                time.sleep(max(0.0, min(sleep, 0.005)))

    def _advance(self, seconds: float) -> None:
        """Step the physics by about `seconds`, then take a sample when one is due."""
        backend = self.backend
        steps = max(1, round(seconds / backend.dt))
        try:
            self._apply_timeline()
            backend.step(steps)
        except SimulationDiverged as exc:
            self.running = False
            self.status = Status("error", f"diverged: {exc}. Paused on the last good state; reset to recover.")
            return
        self._take_sample()

    def _take_sample(self, force: bool = False) -> None:
        t = self.backend.time
        if force or t - self._last_sample_t >= SAMPLE_DT - 1e-9:
            try:
                snap = self.backend.checked_snapshot()
            except SimulationDiverged as exc:
                self.running = False
                self.status = Status("error", f"diverged: {exc}. Paused on the last good state; reset to recover.")
                return
            self.last_snapshot = snap
            self.recording.add_snapshot(snap)
            self._last_sample_t = t
            self._update_warnings(snap)

    def _update_warnings(self, snap: Snapshot) -> None:
        if self.status.level == "error":
            return
        from control.kinematics import FINGERS

        detached = [FINGERS[j] for j in range(3) if snap.f[j] <= 0.0]
        if detached and snap.t > SETTLE_S:
            self.status = Status("warning", f"t = {snap.t:.3f} s: {', '.join(detached)} lost contact")
        elif self.recording.full:
            self.status = Status("warning", "export buffer full: the oldest samples are being dropped")
        elif snap.constraint_residual is not None and snap.constraint_residual > Watchdog.WARN_RESIDUAL:
            self.status = Status("warning", f"constraint residual {snap.constraint_residual:.1e}")
        elif self.timeline_t0 is not None and self.scenario is not None:
            self.status = Status("ok", f"scenario '{self.scenario.name}': {snap.t - self.timeline_t0:.2f} s "
                                       f"of {self.scenario.duration:g} s")  # fmt: skip
        elif self.status.level != "ok" or self.status.text in ("running", "paused", "reset"):
            self.status = Status("ok", "running" if self.running else "paused")

    def _mark_rtf(self, now: float) -> None:
        self._rtf_marks.append((now, self.backend.time))
        while len(self._rtf_marks) > 2 and now - self._rtf_marks[0][0] > 1.0:
            self._rtf_marks.pop(0)
        (w0, s0), (w1, s1) = self._rtf_marks[0], self._rtf_marks[-1]
        self.achieved_rtf = (s1 - s0) / (w1 - w0) if w1 - w0 > 0.2 else self.achieved_rtf

    def _publish(self) -> None:
        snap = self.last_snapshot
        if snap is None:
            return
        for fun in self._publishers:
            try:
                fun(self, snap)
            except Exception as exc:  # a drawing bug must not kill the simulation
                self.errors.append(f"publisher: {exc!r}")
        self.publish_count += 1

    # -- commands (sim thread) -----------------------------------------------------------------
    def _apply_timeline(self) -> None:
        if self.timeline_t0 is None or self.scenario is None:
            return
        setpoint = self.scenario.setpoint_at(self.backend.time - self.timeline_t0)
        if setpoint is not None and setpoint is not self._active_setpoint:
            self._active_setpoint = setpoint
            self._set_target(setpoint.targets(*self.backend.grasp_frame), "timeline")
        if self.backend.time - self.timeline_t0 >= self.scenario.duration:
            self.timeline_t0 = None
            self.status = Status("ok", f"scenario '{self.scenario.name}' finished; holding its last target")

    def _set_target(self, targets: Targets, source: str) -> None:
        self.backend.set_targets(targets)
        self.applied_targets.append((time.monotonic(), targets.x_d))
        self.target_version += 1
        self.target_source = source

    def _drain(self) -> bool:
        """Apply queued commands; True when the real-time anchors must restart."""
        restart = False
        with self._target_lock:
            pending, self._target_slot = self._target_slot, None
            source = self._target_source_pending
        if pending is not None:
            self._set_target(pending, source)
        while True:
            try:
                name, value = self._commands.get_nowait()
            except queue.Empty:
                return restart
            try:
                restart |= self._execute(name, value)
            except BlindgraspError as exc:
                self.status = Status("warning", str(exc))

    def _execute(self, name: str, value) -> bool:
        b = self.backend
        if name == "pause":
            self.running = False
            self.status = Status("ok", "paused")
        elif name == "play":
            if self.status.level == "error":
                self.status = Status("error", self.status.text)
                return False
            self.running = True
            self.status = Status("ok", "running")
            return True
        elif name == "step":
            self.running = False
            self._advance(SAMPLE_DT if value is None else float(value))
        elif name == "reset":
            self.timeline_t0 = None
            b.reset(self.scenario.keyframe if self.scenario else "paper")
            self.recording.clear()
            self._last_sample_t = -math.inf
            self._set_target(b.targets, "reset")
            self.status = Status("ok", "reset")
            self._take_sample(force=True)
            return True
        elif name == "speed":
            self.speed = float(np.clip(value, 0.01, MAX_SPEED))
            return True
        elif name == "gains":
            b.set_gains(value)
        elif name == "terms":
            b.set_terms(value)
        elif name == "gravity":
            b.set_gravity(bool(value))
        elif name == "snap_target":
            snap = b.snapshot()
            self._set_target(Targets(snap.x_m, snap.r_virtual), "snap")
        elif name == "timeline":
            if self.scenario is None:
                raise BlindgraspError("no scenario loaded")
            self._execute("reset", None)
            self.timeline_t0 = b.time
            self._active_setpoint = None
            self.running = True
            self.status = Status("ok", f"running scenario '{self.scenario.name}'")
            return True
        elif name == "scenario":
            self.scenario = value
            b.apply_scenario(value)
            self._execute("reset", None)
        else:
            raise BlindgraspError(f"unknown command {name!r}")
        return False
