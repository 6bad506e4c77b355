"""The simulation thread: the one owner of the loop's state (app/loop/state.py).

Other threads (viser's callbacks, the drawing thread, scripts) talk to it in one ordered queue of
typed commands (app/loop/commands.py); `tick()` drains it, merging consecutive poses of a drag,
applies each command by the table of app/loop/handlers.py, advances the models toward real time
x speed on the injected clock, records a sample every 10 ms, and publishes a frozen `LoopView`
(app/loop/view.py) that the readers use instead of the state.

Checkable: while the thread runs, reading the state from any other thread raises OwnerError
(`loop.view` is what they read; `flush()` waits until what was submitted is in a view, and
`inspect(fun)` runs fun(state) on the thread for a test or a tool).

One or two backends ("models") run: the first is the primary (drawn as the hand and object), a
second one (the paper's model beside MuJoCo) is drawn as a ghost. Both get the same commands.
"""

from __future__ import annotations

import collections
import concurrent.futures
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.handlers import Changed, apply
from blindgrasp.app.loop.settings import Settings
from blindgrasp.app.loop.state import LoopState
from blindgrasp.app.loop.status import Code, Status
from blindgrasp.app.loop.view import LoopView
from blindgrasp.control import Targets
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.scenario import Scenario

__all__ = ["EXPORT_CAP", "PLOT_WINDOW_S", "SAMPLE_DT", "LoopView", "OwnerError", "Settings", "SimLoop", "Status"]

SAMPLE_DT = cmd.SAMPLE_DT
EXPORT_CAP = 18_000  # samples kept: 3 minutes of simulated time at 100 Hz (export and history)
PLOT_WINDOW_S = 10.0
IDLE_WAIT_S = 0.005  # s the idle thread waits for a command before it looks at the clock again
# Views a second while nothing moves (paused, no command since the last view): the read-outs' own
# rate (web/server.py READOUT_HZ), so nothing shown is later; at publish_hz a paused app with one
# viewer drew 50 identical views a second (0.13 of a core, measured).
IDLE_PUBLISH_HZ = 5.0
# What other threads may read of the loop only through `state` (checked): the rest is the queue,
# the view and the thread's lifecycle.
OWNED = frozenset(
    {"lockstep", "history", "models", "primary", "backend", "t", "recording", "mode", "pushing", "speed"}
    | {"settings", "status", "running", "scenario", "display", "pacer"}
)
log = logging.getLogger("blindgrasp")


class OwnerError(RuntimeError):
    """The loop's state was touched from another thread while the simulation thread runs."""


@dataclass(eq=False, frozen=True)
class _Flush:
    """A marker in the queue: `done` is set once every command before it is applied and a view
    holding them is published."""

    done: threading.Event = field(default_factory=threading.Event)


@dataclass(eq=False, frozen=True)
class _Inspect:
    """fun(state) run on the simulation thread, its result (or exception) in `future`."""

    fun: Callable
    future: concurrent.futures.Future = field(default_factory=concurrent.futures.Future)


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
        if isinstance(models, Backend):
            models = {models.name: models}
        self._state = LoopState(models, scenario, running, history_cap, make_models, clock)
        self.publish_hz = publish_hz
        self._commands: queue.SimpleQueue = queue.SimpleQueue()  # the one ordered queue, any thread puts
        self._waiting: list = []  # taken off the queue while the thread idled, applied at the next drain
        self._applied = 0  # commands applied so far
        self._flushes: list[threading.Event] = []  # markers drained, set at the next publish
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publishers: list[Callable[[LoopView], None]] = []
        self._next_publish = clock()
        self._published_at = (-math.inf, -1)  # the clock and the commands applied at the last view
        self._errors_lock = threading.Lock()  # errors and _reported: any thread reports a drawing error
        self.errors: collections.deque = collections.deque(maxlen=100)  # publisher failures, newest last
        self._reported: set[str] = set()  # drawing errors logged already (each once)
        self.publish_count = 0
        self.view = self._state.make_view(0, 0)

    # -- any thread ----------------------------------------------------------------------------
    def submit(self, command: cmd.Command) -> None:
        """Queue a command for the simulation thread, in order (app/loop/commands.py)."""
        self._commands.put(command)

    def flush(self, timeout: float = 30.0) -> LoopView:
        """Wait until every command submitted before is applied and a view holding them published;
        that view (or a newer one). TimeoutError when the thread does not get there in time."""
        if not self._threaded():  # the caller is the owner: drain now and publish
            self._apply_drained()
            return self.view
        marker = _Flush()
        self.submit(marker)
        if not marker.done.wait(timeout):
            raise TimeoutError(f"the simulation thread did not flush in {timeout:g} s")
        return self.view

    def inspect(self, fun: Callable[[LoopState], object], timeout: float = 30.0):
        """fun(state) on the simulation thread (at once when it does not run): a test's or a
        tool's look at what only that thread may read."""
        if not self._threaded():
            return fun(self._state)
        request = _Inspect(fun)
        self.submit(request)
        return request.future.result(timeout)

    def execute(self, command: cmd.Command) -> None:
        """Apply a command now, on the calling thread, and publish: for a loop whose thread is not
        started (headless tools, lessons, tests). A refusal raises (BlindgraspError)."""
        if self._threaded():
            raise RuntimeError("the simulation thread is running: submit() the command instead")
        if apply(command, self._state) & Changed.CLOCK:
            self._state.pacer.restart(self._state.t)
        self._applied += 1
        self.publish()

    def add_publisher(self, fun: Callable[[LoopView], None]) -> None:
        """fun(view) on the simulation thread for every view published (keep it short)."""
        self._publishers.append(fun)

    def on_targets(self, fun: Callable[[Targets], None]) -> None:
        """fun(targets) on the simulation thread whenever the models are given new targets (keep
        it short: a probe, such as the bench's latency clock)."""
        self._state.on_targets.append(fun)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="blindgrasp-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def report_drawing_error(self, exc: Exception) -> None:
        """Log a drawing error once (with its traceback) and put it on the status line (any thread:
        it reaches the state as a command)."""
        text = f"{type(exc).__name__}: {exc}"
        with self._errors_lock:
            self.errors.append(f"publisher: {exc!r}")
            first = text not in self._reported
            self._reported.add(text)
        if first:
            log.error("drawing the page failed: %s", text, exc_info=exc)
        self.submit(cmd.DrawingFailed(text))

    # -- the state, for its owner --------------------------------------------------------------
    def _threaded(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def state(self) -> LoopState:
        """The state itself: for the simulation thread, or anyone while it does not run."""
        if self._threaded() and threading.current_thread() is not self._thread:
            raise OwnerError("the loop's state belongs to the simulation thread: read loop.view, or loop.inspect(fun)")
        return self._state

    def __getattr__(self, name: str):
        if name in OWNED:
            return getattr(self.state, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value) -> None:
        if name in OWNED:  # the state's, checked like a read
            setattr(self.state, name, value)
        else:
            object.__setattr__(self, name, value)

    # -- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        state = self._state
        self._next_publish = state.pacer.clock()
        state.pacer.restart(state.t)
        while not self._stop.is_set():
            self.tick(budget=0.8 / self.publish_hz)
            if not state.running or state.caught_up():
                self._idle(min(self._next_publish - state.pacer.clock(), IDLE_WAIT_S))

    def _idle(self, seconds: float) -> None:
        """Wait up to `seconds` for a command (one that comes ends the wait at once)."""
        if seconds <= 0.0:
            return
        try:
            self._waiting.append(self._commands.get(timeout=seconds))
        except queue.Empty:
            pass

    def _apply_drained(self) -> None:
        if self._drain() & Changed.CLOCK:
            self._state.pacer.restart(self._state.t)
        self.publish()

    def tick(self, budget: float = 0.016) -> None:
        """One turn: apply the queued commands, advance the live models toward real time x speed
        (or the replay), for at most `budget` seconds (recording each sample reached), and publish
        when a view is due (on the pacing clock)."""
        state = self._state
        changed = self._drain()
        if changed & Changed.CLOCK:
            state.pacer.restart(state.t)
        if state.mode == "replay":
            state.advance_replay()
        elif state.running:
            state.advance_toward(state.pacer.goal(), budget)
        state.pacer.mark(state.t)
        now = state.pacer.clock()
        still = not state.running and state.mode != "replay" and self._applied == self._published_at[1]
        period, last = 1.0 / self.publish_hz, self._published_at[0]
        if still:  # the next view at the idle rate (the thread's idle wait is to it), else at publish_hz
            self._next_publish = max(self._next_publish, last + 1.0 / IDLE_PUBLISH_HZ)
        else:
            self._next_publish = min(self._next_publish, last + period)
        if now >= self._next_publish or changed & Changed.VIEW or self._flushes:
            self.publish()
            self._published_at = (now, self._applied)
            self._next_publish = max(self._next_publish + period, now + 0.25 * period)

    def _drain(self) -> Changed:
        """Apply the queued commands in order, consecutive poses of a drag merged into the newest."""
        pending, self._waiting = self._waiting, []
        while True:
            try:
                pending.append(self._commands.get_nowait())
            except queue.Empty:
                break
        changed = Changed.NOTHING
        for k, command in enumerate(pending):
            if k + 1 < len(pending) and cmd.merges(command, pending[k + 1]):
                continue  # superseded by the next pose of the same drag
            changed |= self._apply(command)
        return changed

    def _apply(self, command) -> Changed:
        if isinstance(command, _Flush):
            self._flushes.append(command.done)
            return Changed.NOTHING
        if isinstance(command, _Inspect):
            try:
                command.future.set_result(command.fun(self._state))
            except Exception as exc:  # handed to the caller, who raises it
                command.future.set_exception(exc)
            return Changed.NOTHING
        self._applied += 1
        try:
            return apply(command, self._state)
        except BlindgraspError as exc:
            self._state.status = Status(Code.REFUSED, detail=str(exc))
            return getattr(exc, "changed", Changed.NOTHING)

    # -- publishing ------------------------------------------------------------------------------
    def publish(self) -> None:
        """Make the view and hand it to every publisher (a drawing bug must not kill the
        simulation, nor hide: it is logged and put on the status line)."""
        self.publish_count += 1
        self.view = view = self._state.make_view(self.publish_count, self._applied)
        for fun in self._publishers:
            try:
                fun(view)
            except Exception as exc:
                self.report_drawing_error(exc)
        flushes, self._flushes = self._flushes, []
        for done in flushes:
            done.set()
