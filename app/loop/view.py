"""What the simulation thread publishes: a frozen `LoopView`, the one thing other threads read.

The drawing thread, viser's callbacks, a lesson's player and a script's `on_view` never touch the
loop's state: they read the newest view (everything here is immutable, or a copy, or a frozen
view of the recording) and change things by submitting commands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from blindgrasp.app.loop.settings import Settings
from blindgrasp.app.loop.status import Status
from blindgrasp.sim.backends.snapshot import Snapshot
from blindgrasp.sim.recording import RecordingView
from blindgrasp.sim.scenario import Scenario

DISPLAY_KEYS = ("forces", "traces", "trails", "magnify")  # the shared scene's switches (a lesson's [chapter.display])


@dataclass(frozen=True)
class Display:
    """What the shared scene draws beyond the hand, for every viewer alike (the presenter's
    switches, a lesson chapter's): the forces each term asks for, traces of x and x_M, contact
    trails, and the mismatch magnified ten times."""

    forces: bool = False
    traces: bool = False
    trails: bool = False
    magnify: bool = False

    def replace(self, **changes: bool) -> Display:
        unknown = set(changes) - set(DISPLAY_KEYS)
        if unknown:
            raise KeyError(f"unknown display switch {sorted(unknown)[0]!r}; known: {', '.join(DISPLAY_KEYS)}")
        return dataclasses.replace(self, **{k: bool(v) for k, v in changes.items()})


@dataclass(frozen=True)
class LoopView:
    """The simulation thread's published picture of itself, read by the panel and the scene."""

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
    grasp_frames: dict[str, tuple]  # each model's (x_M(0), R~(0)), the primary first
    scenario: Scenario | None
    timeline_elapsed: float | None  # s since the scenario's timeline started, None when it is not running
    history: tuple[float, float]  # the recorded window [s]
    branches: tuple[float, ...]  # where branches began [s]
    target_version: int  # bumps whenever the target shown changes
    target_source: str
    recording: RecordingView  # the history as it stood at this view (plots, trails, exports read it)
    display: Display
    mjcf: str  # the primary model's MJCF (the replay, the video and the .rrd draw from it)
    seq: int  # this view's number: views are published in order
    applied: int  # commands applied before this view was made (a flush waits for its marker's)
    run_on: bool = False  # after a scenario's timeline ends: run on, or pause at its end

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

    @property
    def grasp_frame(self) -> tuple:
        """(x_M(0), R~(0)) of the primary."""
        return self.grasp_frames[self.primary]
