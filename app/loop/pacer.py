"""Pacing: where the simulation should be at this wall-clock instant, at `speed` x real time, and
the real-time factor it actually achieves (over the last second). The clock is a parameter, so
that the pacing can be checked against a clock a test moves by hand."""

from __future__ import annotations

import collections
import time
from collections.abc import Callable


class Pacer:
    """speed x real time from an anchor (wall, simulated) that restarts whenever the simulation
    jumps (a reset, a branch, a change of speed) or falls too far behind to catch up."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter, speed: float = 1.0) -> None:
        self.clock = clock
        self.speed = speed
        self.rtf = 0.0  # achieved over the last second
        self._anchor = (clock(), 0.0)
        self._marks: collections.deque = collections.deque()  # (wall, simulated) of the last second

    def restart(self, sim_t: float) -> None:
        """Count from here: sim_t is now."""
        self._anchor = (self.clock(), sim_t)

    def goal(self) -> float:
        """The simulated time that should have been reached by now [s]."""
        wall, sim = self._anchor
        return sim + (self.clock() - wall) * self.speed

    def mark(self, sim_t: float) -> None:
        """Note where the simulation is now (the real-time factor is measured from these)."""
        now = self.clock()
        self._marks.append((now, sim_t))
        while len(self._marks) > 2 and now - self._marks[0][0] > 1.0:
            self._marks.popleft()
        (w0, s0), (w1, s1) = self._marks[0], self._marks[-1]
        if w1 - w0 > 0.2:
            self.rtf = (s1 - s0) / (w1 - w0)
