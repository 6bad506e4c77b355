"""Playing a lesson: one LessonPlayer for the whole app, which starts a chapter as one batch of
commands and then does its actions in order, each waiting on the simulated time of the published
views (never on the wall clock). The format is app/lesson/format.py."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

from blindgrasp.app.lesson.format import Chapter, Lesson
from blindgrasp.app.loop import commands as cmd
from blindgrasp.sim.scenario import Scenario


class _Step:
    """One step of a chapter's plan: wait until ready(view), then do() (commands to submit)."""

    def __init__(self, ready: Callable | None, do: Callable[[], list], what: str) -> None:
        self.ready, self.do, self.what = ready, do, what


class LessonPlayer:
    """Which lesson and which chapter: one for the whole app, not one per viewer. Its state is
    shared by viser's event loop (a steering viewer's go / next / back) and the simulation thread
    (on_view): `_lock` guards it.

    Only a steering viewer's panel calls go() / next() / back(); every panel shows `version`'s
    chapter. The actions wait on published views (the simulation thread calls on_view): they are
    submitted when the simulated time they wait for has come, whatever the wall clock did."""

    def __init__(self, loop) -> None:
        self.loop = loop
        self.lesson: Lesson | None = None
        self.index = 0
        self.version = 0  # bumps on every chapter start: the panels redraw the text, set the camera
        self._plan: list[_Step] = []
        self._lock = threading.Lock()
        loop.add_publisher(self.on_view)

    @property
    def chapter(self) -> Chapter | None:
        return self.lesson.chapters[self.index] if self.lesson else None

    @property
    def done(self) -> bool:
        """The chapter's actions are all done (the motion may run on)."""
        with self._lock:
            return not self._plan

    def open(self, lesson: Lesson | None) -> None:
        """Open a lesson on its first chapter (None: no lesson)."""
        with self._lock:
            self.lesson = lesson
        if lesson is None:
            with self._lock:
                self._plan, self.version = [], self.version + 1
            return
        self.go(0)

    def next(self) -> None:
        if self.lesson is not None:
            self.go(min(self.index + 1, len(self.lesson.chapters) - 1))

    def back(self) -> None:
        if self.lesson is not None:
            self.go(max(self.index - 1, 0))

    def restart(self) -> None:
        if self.lesson is not None:
            self.go(self.index)

    def go(self, index: int) -> None:
        """Start chapter `index`: everything it names, then its actions in order."""
        with self._lock:
            if self.lesson is None:
                return
            self.index = index
            chapter = self.lesson.chapters[index]
            scenario = dataclasses.replace(chapter.scenario)  # a new object: the views that show it are this start's
            self._plan = self._plan_of(chapter, scenario)
            self.version += 1
            self._advance(None)

    def on_view(self, view) -> None:
        """A published view (the simulation thread): do the steps whose time has come."""
        with self._lock:
            self._advance(view)

    def _advance(self, view) -> None:
        while self._plan:
            step = self._plan[0]
            if step.ready is not None and (view is None or not step.ready(view)):
                return
            self._plan.pop(0)
            for command in step.do():
                self.loop.submit(command)

    def _plan_of(self, chapter: Chapter, scenario: Scenario) -> list[_Step]:
        """The chapter's start (one batch) and its actions as steps."""
        first = [
            cmd.LoadScenario(scenario),
            cmd.SetSpeed(chapter.speed),
            cmd.SetDisplay(tuple(chapter.display.items())),
        ]
        steps: list[_Step] = []
        started = False

        def ours(view) -> bool:
            return view.scenario is scenario

        def emit(commands: list) -> None:
            """Commands before the first wait go into the start's batch (no step can come between)."""
            if any(step.ready is not None for step in steps):
                steps.append(_Step(None, lambda: commands, "commands"))
            else:
                first.extend(commands)

        for action in chapter.actions:
            if action.kind == "run":
                emit([cmd.Play() if started else cmd.RunTimeline()])
                started = True
            elif action.kind == "pause":
                emit([cmd.PauseAt(action.t)])
                steps.append(
                    _Step(
                        lambda v, t=action.t: ours(v) and v.mode == "live" and not v.running and v.t >= t - 1e-9,
                        lambda: [],
                        f"paused at {action.t:g} s",
                    )
                )
            elif action.kind == "magnify":
                steps.append(_Step(None, lambda on=action.on: self._magnify(on), "magnify"))
            elif action.kind == "replay":
                steps.append(
                    _Step(
                        lambda v, t=action.until: ours(v) and v.t >= t - 1e-9,
                        lambda a=action: [cmd.ReplaySpan(a.t, a.until, a.speed)],
                        "replay",
                    )
                )
                steps += _replay_done(ours)
            elif action.kind == "branch":

                def branch(a=action) -> list:
                    return [cmd.Scrub(a.t), *(cmd.SetGain(n, v) for n, v in a.gains), cmd.ResumeFromHere()]

                steps.append(_Step(lambda v, t=action.t: ours(v) and v.t >= t + cmd.SAMPLE_DT, branch, "branch"))
        if not chapter.runs:
            first.append(cmd.Reset(play=False))  # the chapter's initial posture, held
        return [_Step(None, lambda: [cmd.Batch(tuple(first))], "start"), *steps]

    def _magnify(self, on: bool) -> list:
        return [cmd.SetDisplay((("magnify", on),))]


def _replay_done(ours) -> list[_Step]:
    """Wait until a replay has been seen to run and then to end."""
    return [
        _Step(lambda v: ours(v) and v.mode == "replay", lambda: [], "replaying"),
        _Step(lambda v: ours(v) and v.mode != "replay", lambda: [], "replayed"),
    ]
