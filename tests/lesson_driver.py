"""Playing a lesson's chapters headless through the app's loop (SimLoop, no server, no browser),
on a clock the caller moves: the same simulated motion whatever the machine's speed."""

from __future__ import annotations

from blindgrasp.app.lesson.player import LessonPlayer
from blindgrasp.app.loop.simloop import SimLoop

LATE_S = 2.0  # s of simulated time past the chapter's motion: it is stuck


class Clock:
    """A wall clock that moves only when told."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def headless(backend) -> tuple[SimLoop, LessonPlayer, Clock]:
    clock = Clock()
    loop = SimLoop(backend, None, running=False, clock=clock)
    return loop, LessonPlayer(loop), clock


def play(
    loop: SimLoop, player: LessonPlayer, clock: Clock, index: int, wall_step: float = 0.05, max_steps: int = 20_000
) -> None:
    """Start chapter `index` and drive the loop until its actions are all done and, if it runs,
    the loop is paused or its motion is over."""
    player.go(index)
    chapter = player.chapter
    for _ in range(max_steps):
        clock.now += wall_step
        loop.tick(budget=1.0)
        loop.publish()
        view = loop.view
        if player.done and (not chapter.runs or not view.running or view.t >= chapter.motion_s - 1e-9):
            return
        if view.t > chapter.motion_s + LATE_S:
            break
    raise AssertionError(f"chapter {index + 1} did not finish: waiting for {player._plan[0].what}")
