"""The history: every 10 ms sample of the models (their snapshots, their full states, the settings
in force), and the instant shown while rewound: scrubbing, replaying, the edits made there (they
go into a branch), and the branch itself (restore that instant, drop the later rows).

It keeps rows and the rewound state only; the loop (app/loop/simloop.py) decides what a command does to
the live models and the status line.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from blindgrasp.app.loop.commands import BY_HAND
from blindgrasp.app.loop.settings import SETTINGS_COLUMNS, Settings, settings_of, settings_row
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.snapshot import OPTIONAL_COLUMNS, ROW, Snapshot
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS, Recording, snapshot_from_row
from blindgrasp.sim.scenario import Scenario


def prefix(model: str, primary: str) -> str:
    """The recording's column prefix of a model: none for the primary, "paper:" for the other."""
    return "" if model == primary else f"{model}:"


def history_columns(models: dict[str, Backend]) -> dict:
    """The recording's columns: every snapshot array of every model (float32, the second model's
    under its prefix), each model's full state (float64), and the settings in force."""
    primary = next(iter(models))
    columns = {"t": ((), np.float64)}
    for name, backend in models.items():
        p = prefix(name, primary)
        columns.update({p + k: (shape, np.float32) for k, shape in SNAPSHOT_COLUMNS.items() if k != "t"})
        columns[p + "state"] = ((backend.state_size,), np.float64)
    return {**columns, **SETTINGS_COLUMNS, "timeline_start": ((), np.float64)}


def recorded_row(row: np.ndarray) -> np.ndarray:
    """A flat sample row as the recording keeps its snapshot: the residual and the multipliers NaN
    where the snapshot has None (snapshot_from_flat)."""
    bad = [part for part in OPTIONAL_COLUMNS if not np.isfinite(row[ROW[part]]).all()]
    if not bad:
        return row
    row = row.copy()
    for part in bad:
        row[ROW[part]] = np.nan
    return row


def _snapshot_values(snap: Snapshot) -> dict:
    out = {}
    for name in SNAPSHOT_COLUMNS:
        value = getattr(snap, name)
        out[name] = np.nan if value is None else value
    return out


class History:
    """The recording of the models, and the row shown while rewound (None: live)."""

    def __init__(self, models: dict[str, Backend], cap: int) -> None:
        self.cap = cap
        self.shown: int | None = None  # the row drawn while rewound
        self.replay: tuple[float, float, float, float] | None = None  # (t from, wall start, speed, t until)
        self.was_running = False  # running before the rewind: Live runs on if it was
        self.edits: dict[str, object] = {}  # settings changed while rewound: they go into a branch
        self.shown_settings: Settings | None = None
        self.branches: list[float] = []  # where branches began [s]
        self.references: dict[str, Snapshot] = {}  # each model's first sample (the mismatch's reference)
        self.new_models(models)

    def new_models(self, models: dict[str, Backend]) -> None:
        """A fresh recording for these models (their columns)."""
        self.models = list(models)
        self.primary = self.models[0]
        self.recording = Recording(history_columns(models), cap=self.cap)
        # Each model's snapshot columns follow one another as in a flat sample row (without t):
        # a row is recorded in one assignment.
        first, last = list(SNAPSHOT_COLUMNS)[1], list(SNAPSHOT_COLUMNS)[-1]
        self._spans = {
            name: self.recording.span(prefix(name, self.primary) + first, prefix(name, self.primary) + last)
            for name in self.models
        }
        # And the settings with the timeline's start, which change seldom: packed once per change.
        self._settings_span = self.recording.span(next(iter(SETTINGS_COLUMNS)), "timeline_start")
        self._settings_packed: tuple | None = None  # (the settings and start packed, their values)

    @property
    def mode(self) -> str:
        """ "live" | "scrub" | "replay"."""
        return "live" if self.shown is None else "scrub" if self.replay is None else "replay"

    # -- recording -----------------------------------------------------------------------------
    def clear(self) -> None:
        """Nothing recorded, nothing shown (a reset)."""
        self.go_live()
        self.recording.clear()
        self.references = {}
        self.branches = []

    def record(
        self,
        t: float,
        timeline_start: float | None,
        settings: Settings,
        live: dict[str, Snapshot],
        states: dict[str, np.ndarray],
        rows: dict[str, np.ndarray] | None = None,
    ) -> None:
        """One sample: each model's snapshot and full state, and the settings in force. rows: each
        model's flat sample row of that snapshot (sim/backends/snapshot.py), recorded as one slice."""
        values, spans = {}, []
        for name in live if rows is None else rows:
            p = prefix(name, self.primary)
            if rows is None:
                values.update({p + k: v for k, v in _snapshot_values(live[name]).items() if k != "t"})
            else:
                spans.append((self._spans[name], recorded_row(rows[name])[1:]))
            values[p + "state"] = states[name]
        spans.append((self._settings_span, self._packed_settings(settings, timeline_start)))
        values["t"] = t
        self.recording.add(values, live[self.primary] if self.recording.first is None else None, tuple(spans))
        if self.recording.count == 1 or not self.references:
            self.references = dict(live)

    def _packed_settings(self, settings: Settings, timeline_start: float | None) -> np.ndarray:
        """The settings and the timeline's start as the values of their span (packed again only
        when one changed: targets, gains and terms are immutable, compared by identity)."""
        key = (settings.targets, settings.gains, settings.terms, settings.gravity, settings.steer, timeline_start)
        packed = self._settings_packed
        same = packed is not None and all(a is b for a, b in zip(packed[0][:3], key[:3], strict=True))
        if not same or packed[0][3:] != key[3:]:
            start = np.nan if timeline_start is None else timeline_start
            values = [np.ravel(v) for v in settings_row(settings).values()] + [np.array([start])]
            packed = self._settings_packed = (key, np.concatenate(values))
        return packed[1]

    def window(self) -> tuple[float, float]:
        """The recorded [first, last] instants [s]."""
        if not len(self.recording):
            return 0.0, 0.0
        return float(self.recording.row(0)["t"]), float(self.recording.row(-1)["t"])

    def index_at(self, t: float) -> int:
        """The row of the recorded instant nearest before t."""
        return self.recording.search("t", t + 1e-9)

    # -- rewound -------------------------------------------------------------------------------
    def show(self, index: int, running: bool) -> float:
        """Show row `index` (the live models are paused by the caller); its instant [s]."""
        if self.shown is None:
            self.was_running = running
        self.replay = None
        self.shown = index
        recorded = settings_of(self.recording.row(index))
        self.shown_settings = dataclasses.replace(
            recorded, **{k: v for k, v in self.edits.items() if k in ("targets", "gains", "terms", "gravity")}
        )
        return float(self.recording.row(index)["t"])

    def shown_row(self) -> dict:
        return self.recording.row(self.shown)

    def shown_snapshots(self) -> dict[str, Snapshot]:
        row = self.shown_row()
        return {name: snapshot_from_row(row, prefix(name, self.primary)) for name in self.models}

    def start_replay(self, start: float, until: float, speed: float, now: float, running: bool) -> float:
        """Play the recorded [start, until] at `speed` x real time from wall time `now`, then hold at
        `until`; the start, within what is recorded [s]."""
        first, last = self.window()
        start = min(max(first, start), last)
        self.show(self.index_at(start), running)
        self.replay = (start, now, speed, min(max(until, start), last))
        return start

    def replay_until(self, now: float) -> float | None:
        """The replay at wall time `now`: the row shown moves on; the instant it holds at once it
        has arrived there (the caller shows it), else None."""
        start, wall0, speed, until = self.replay
        t = start + (now - wall0) * speed
        if t >= until:
            return until
        index = self.index_at(t)
        if index != self.shown:
            self.shown = index
            self.shown_settings = settings_of(self.recording.row(index))
        return None

    def edit(self, what: str, change, source: str) -> None:
        """A setting changed while rewound: a branch from the instant shown will run with it.
        change(settings) is the new value of field `what` given the settings it applies to."""
        value = change(self.shown_settings)
        self.edits[what] = value
        if what == "targets" and source in BY_HAND:
            self.edits["by_hand_target"] = True
        self.shown_settings = dataclasses.replace(self.shown_settings, **{what: value})

    def go_live(self) -> None:
        self.shown, self.replay, self.edits = None, None, {}

    def branch(self) -> tuple[dict, Settings, bool]:
        """Cut the history after the row shown (a branch starts there): that row, the settings to
        run on with, and whether a person set the target while rewound (the timeline then stays off)."""
        row, settings = self.shown_row(), self.shown_settings
        by_hand = bool(self.edits.get("by_hand_target"))
        t = float(row["t"])
        self.recording.truncate(self.shown + 1)
        self.branches = [b for b in self.branches if b < t] + [t]
        self.go_live()
        return row, settings, by_hand

    def setpoint_changes(self, scenario: Scenario | None) -> list[float]:
        """When the scenario's set-points changed the target (after its start), within the history [s]."""
        if not len(self.recording) or scenario is None:
            return []
        starts = self.recording.data(names=("t", "timeline_start"))
        first, last = float(starts["t"][0]), float(starts["t"][-1])
        out = []
        for start in np.unique(starts["timeline_start"][np.isfinite(starts["timeline_start"])]):
            out += [
                float(start) + sp.t for sp in scenario.setpoints if sp.t > 0.0 and first <= float(start) + sp.t <= last
            ]
        return sorted(out)
