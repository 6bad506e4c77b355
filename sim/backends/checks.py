"""What can end a run, checked on every sample: a divergence (non-finite state, energy growing
without bound, a rolling-constraint residual), a fingertip through the object (the contact
law's limit), and the object dropped (a physical event, reported as that)."""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from numba import njit

from blindgrasp.control.errors import BlindgraspError, ConfigError
from blindgrasp.sim.backends.snapshot import R_ENERGY, R_PUSH, R_RESIDUAL, R_T, ROW, Snapshot, snapshot_row

SETTLE_S = 0.05  # s: the grasp settles within the first 50 ms (the thumb starts at 0.2 mm); forces are judged after


class StopReason(StrEnum):
    """Why a run ended: its whole course, or one of the events that end it early. The value is
    what summary.json's "stop" says (its "stop_reason" keeps the sentence)."""

    FINISHED = "finished"
    DIVERGED = "diverged"  # a numerical failure (non-finite, energy without bound, a residual)
    TIP_THROUGH = "tip_through"  # a fingertip went through the object: past the contact law (9)
    DROPPED = "dropped"  # the object left the grasp (a physical event)
    INTERRUPTED = "interrupted"  # Ctrl+C (or SIGTERM): the data so far is kept


# What a compiled step of either backend returns: one set of codes for both.
STATUS_OK = 0
STATUS_NOT_FINITE = 1  # a joint or object position or velocity is NaN/Inf (the paper model checks it)
STATUS_BAD_POSITION = 2  # MuJoCo found a bad qpos (it counts mjWARN_BADQPOS and resets the state)
STATUS_BAD_VELOCITY = 3  # ... a bad qvel (mjWARN_BADQVEL)
STATUS_BAD_ACCELERATION = 4  # ... a bad qacc (mjWARN_BADQACC: unstable)
STATUS_TIP_THROUGH = 10  # + j: fingertip j went through the object (Delta r_j >= r_j)
_STATUS_TEXT = {
    STATUS_NOT_FINITE: "the state is not finite (NaN/Inf)",
    STATUS_BAD_POSITION: "MuJoCo found a bad position (NaN/Inf) and reset",
    STATUS_BAD_VELOCITY: "MuJoCo found a bad velocity (NaN/Inf) and reset",
    STATUS_BAD_ACCELERATION: "MuJoCo found a bad acceleration (unstable) and reset",
}


def raise_for_status(status: int, t: float, depth_of, radii) -> None:
    """Raise what a compiled step's status says (nothing for STATUS_OK): SimulationDiverged, or
    TipThrough for STATUS_TIP_THROUGH + j, with depth_of(j) the tip's Delta r_j [m]."""
    if status == STATUS_OK:
        return
    if status >= STATUS_TIP_THROUGH:
        j = status - STATUS_TIP_THROUGH
        from blindgrasp.control.kinematics import FINGERS

        raise TipThrough.of(t, FINGERS[j], depth_of(j), radii[j])
    raise SimulationDiverged(f"t = {t:.4f} s: {_STATUS_TEXT.get(status, f'status {status}')}")


class SimulationDiverged(BlindgraspError, RuntimeError):
    """The state became non-finite or unphysical; the message says which and when."""


class TipThrough(SimulationDiverged):
    """A fingertip went through the object (Delta r >= r): past the hemisphere's contact law (9).

    A physical event at the model's limit (a hard push, a gain too high), reported as that and
    not as a numerical failure; the state from here on is beyond what the model describes."""

    @classmethod
    def of(cls, t: float, finger: str, depth: float, radius: float) -> TipThrough:
        return cls(
            f"t = {t:.4f} s: the {finger} fingertip went through the object "
            f"(Delta r = {depth * 1e3:.1f} mm >= r = {radius * 1e3:.0f} mm)"
        )


class ModelError(ConfigError):
    """The MJCF lacks something a backend needs (a keyframe, a body, a site)."""


class Watchdog:
    """Checks each recorded snapshot: finite, no tip through the object, bounded energy and
    constraint residual. With constant targets the total energy never rises (the paper's
    passivity argument); after a change of target or gain it is re-based on the next sample, so
    only growth far beyond that (x GROWTH + MARGIN J: gravity and transients) counts. A push does
    work on the object: while one acts (the row's push is not zero) the energy is not checked, and
    the first sample after it is the new reference."""

    GROWTH = 10.0
    MARGIN = 0.05  # J
    MAX_RESIDUAL = 1e-5  # rolling-constraint residual beyond which a run has diverged (paper backend)
    WARN_RESIDUAL = MAX_RESIDUAL / 10  # ... and beyond which the app warns while it still runs

    def __init__(self) -> None:
        self.reference: float | None = None

    def rebase(self) -> None:
        self.reference = None

    _FINITE = np.concatenate([np.arange(ROW[c].start, ROW[c].stop) for c in ("q", "qd", "x", "R", "u", "f", "energy")])

    def check_rows(self, rows: np.ndarray) -> tuple[int, str | None]:
        """check() for a block of flat sample rows (n, ROW_WIDTH), compiled (_scan_rows: the app
        checks one row every 10 ms of simulated time): (how many rows are good, and why the next
        one is not, or None)."""
        if not len(rows):
            return 0, None
        reference = np.nan if self.reference is None else self.reference
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        k, reference, limit = _scan_rows(rows, self._FINITE, reference, self.GROWTH, self.MARGIN, self.MAX_RESIDUAL)
        self.reference = None if np.isnan(reference) else float(reference)
        if k == len(rows):
            return k, None
        row = rows[k]
        finite = bool(np.isfinite(row[self._FINITE]).all())
        return k, self._reason(row[R_T], finite, row[R_ENERGY], limit, row[R_RESIDUAL])

    def check(self, snap: Snapshot) -> None:
        """check_rows() for one snapshot (the same rules: they are written once); raises
        SimulationDiverged with the reason."""
        _, why = self.check_rows(snapshot_row(snap)[None])
        if why is not None:
            raise SimulationDiverged(why)

    def _reason(self, t: float, finite: bool, energy: float, limit: float, residual: float) -> str:
        if not finite:
            return f"t = {t:.4f} s: a non-finite value in the state (NaN/Inf)"
        if energy > limit:
            return f"t = {t:.4f} s: the energy grows without bound ({energy:.3g} J > {limit:.3g} J)"
        return f"t = {t:.4f} s: constraint residual {residual:.2e} > {self.MAX_RESIDUAL:.0e}"


@njit(cache=True)
def _scan_rows(rows, finite_columns, reference, growth, margin, max_residual):
    """Watchdog.check_rows' rules over the rows in order: (the first bad row's index, or len(rows);
    the energy reference after all of them, NaN for none; the energy limit at the bad row).
    A pushed row is not judged on energy and clears the reference; the first unpushed row after
    it sets it."""
    first_bad, limit_at_bad = rows.shape[0], np.inf
    for i in range(rows.shape[0]):
        pushed = False
        for c in range(R_PUSH, R_PUSH + 6):
            if rows[i, c] != 0.0:
                pushed = True
        energy = rows[i, R_ENERGY]
        limit = np.inf
        if pushed:
            reference = np.nan
        else:
            if np.isnan(reference):
                reference = energy
            limit = growth * max(reference, 0.0) + margin
        if first_bad < rows.shape[0]:
            continue  # past the first bad row only the reference goes on
        finite = True
        for c in finite_columns:
            if not np.isfinite(rows[i, c]):
                finite = False
        residual = rows[i, R_RESIDUAL]
        if not finite or energy > limit or (np.isfinite(residual) and residual > max_residual):
            first_bad, limit_at_bad = i, limit
    return first_bad, reference, limit_at_bad


class DropMonitor:
    """Says, once, that the object left the grasp: no finger has touched it for LOST_S.

    A physical event, reported as that and not as a crash: in MuJoCo the contacts are gone; in
    the paper's model (whose rolling constraints keep every tip on its face) every normal force
    has been <= 0, so a real hand would have let go."""

    LOST_S = 0.05

    def __init__(self) -> None:
        self.since: float | None = None
        self.dropped_at: float | None = None

    def update(self, snap: Snapshot) -> str | None:
        """The event's sentence when the object has just been dropped, else None."""
        return self._step(snap.t, bool(np.any(snap.in_contact & (snap.f > 0.0))))

    def update_rows(self, rows: np.ndarray) -> tuple[int, str | None]:
        """update() for a block of flat sample rows: (the row it happened at, or len(rows); the sentence)."""
        held = ((rows[:, ROW["in_contact"]] > 0.5) & (rows[:, ROW["f"]] > 0.0)).any(axis=1)
        if len(rows) and (held | (rows[:, R_T] < SETTLE_S)).all():  # held throughout (almost always):
            self.since = None  # what _step does row by row
            return len(rows), None
        for k in range(len(rows)):
            event = self._step(float(rows[k, R_T]), bool(held[k]))
            if event:
                return k, event
        return len(rows), None

    def _step(self, t: float, held: bool) -> str | None:
        if t < SETTLE_S or held:
            self.since = None
            return None
        if self.since is None:
            self.since = t
        if self.dropped_at is None and t - self.since >= self.LOST_S - 1e-9:
            self.dropped_at = t
            return (
                f"t = {t:.3f} s: object dropped (no finger has held it for {self.LOST_S * 1e3:.0f} ms, "
                f"since t = {self.since:.3f} s)"
            )
        return None
