"""The recording: one sample per row, named columns, preallocated chunks, optionally capped.

One class serves the headless run (float64 at 1 kHz, all of it), the web app's plots and export
(float32 at 100 Hz, the last 3 minutes) and the app's history (the backend's full state in
float64 in the same rows, so that any recorded instant can be restored). Columns of one dtype
share a block, so a row is written with a few slice assignments.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from blindgrasp.sim.backends.snapshot import OPTIONAL_COLUMNS, SNAPSHOT_COLUMNS, Snapshot

_UNKNOWN = ("x_est", "R_est", "f_est", "cone_use")  # NaN where not recorded (the observers' "not started")
_NEUTRAL = {"squeeze": 1.0}  # ... and what these are where not recorded (no reflex)


@dataclass(frozen=True)
class Span:
    """Consecutive columns of one block (Recording.span): written as one slice."""

    names: frozenset
    dtype: np.dtype
    cols: slice


class Recording:
    """Rows of named columns in chunks of `chunk` rows.

    columns: name -> (per-row shape, dtype). cap: keep at most about this many rows: beyond it
    the oldest chunk is dropped (and `dropped` counts what went). Thread-safe: the app reads
    (export, plots) from other threads while the simulation thread appends.
    """

    def __init__(
        self, columns: Mapping[str, tuple[tuple[int, ...], type]], cap: int | None = None, chunk: int = 1000
    ) -> None:
        if chunk < 1 or (cap is not None and cap < chunk):
            raise ValueError(f"a recording needs chunk >= 1 and cap >= chunk, got chunk {chunk}, cap {cap}")
        self.cap, self.chunk = cap, chunk
        self.shapes = {name: tuple(shape) for name, (shape, _) in columns.items()}
        self.blocks: dict[np.dtype, int] = {}  # dtype -> block width
        self.where: dict[str, tuple[np.dtype, slice]] = {}  # column -> (block, columns in it)
        for name, (shape, dtype) in columns.items():
            dtype = np.dtype(dtype)
            start = self.blocks.get(dtype, 0)
            size = math.prod(shape)
            self.where[name] = (dtype, slice(start, start + size))
            self.blocks[dtype] = start + size
        self._others: dict[tuple, list] = {}  # add()'s columns not covered by its spans, by their names
        self._lock = threading.Lock()
        self.clear()

    # -- writing (one thread) ------------------------------------------------------------------
    def clear(self) -> None:
        with self._lock:
            self._chunks: list[dict[np.dtype, np.ndarray]] = []
            self._fill = self.chunk  # rows used in the last chunk
            self.dropped = 0  # rows dropped at the front (the cap)
            self.count = 0  # rows ever added since the last clear
            self.first: Snapshot | None = None

    def _make_room(self) -> None:
        """A new chunk when the last is full, dropping the oldest beyond the cap (lock held)."""
        if self._fill == self.chunk:
            self._chunks.append({dt: np.empty((self.chunk, w), dtype=dt) for dt, w in self.blocks.items()})
            self._fill = 0
            if self.cap is not None and (len(self._chunks) - 1) * self.chunk > self.cap:
                self._chunks.pop(0)
                self.dropped += self.chunk

    def span(self, first: str, last: str) -> Span:
        """The columns first..last, in the order they were given, as one slice of one block (they
        must share a dtype): what add() writes in one assignment."""
        names = list(self.where)[list(self.where).index(first) : list(self.where).index(last) + 1]
        dtype, cols = self.where[first]
        width = sum(math.prod(self.shapes[name]) for name in names)
        if any(self.where[name][0] != dtype for name in names) or self.where[last][1].stop - cols.start != width:
            raise ValueError(f"columns {first}..{last} are not one slice of one block")
        return Span(frozenset(names), dtype, slice(cols.start, cols.start + width))

    def add(self, values: Mapping[str, object], snapshot: Snapshot | None = None, spans: tuple = ()) -> None:
        """Append one row; `values` maps every column to its value (missing columns raise), but for
        those of `spans`: pairs (Span, flat values) each written in one slice assignment."""
        key = tuple(span.names for span, _ in spans)
        columns = self._others.get(key)
        if columns is None:
            covered = frozenset().union(*key)
            columns = self._others[key] = [(n, *where) for n, where in self.where.items() if n not in covered]
        with self._lock:
            self._make_room()
            last = self._chunks[-1]
            for span, flat in spans:
                last[span.dtype][self._fill, span.cols] = flat
            for name, dtype, cols in columns:
                last[dtype][self._fill, cols] = np.ravel(values[name])
            self._fill += 1
            self.count += 1
            if self.first is None:
                self.first = snapshot

    def add_block(self, values: Mapping[str, np.ndarray]) -> None:
        """Append len(values["t"]) rows at once; `values` maps every column to an (n, *shape) array."""

        def write(last, at: slice, start: int, take: int) -> None:
            for name, (dtype, cols) in self.where.items():
                last[dtype][at, cols] = np.reshape(values[name][start : start + take], (take, -1))

        self._append(len(values["t"]), write)

    def row_runs(self, layout: Mapping[str, slice]) -> tuple[tuple[np.dtype, slice, slice], ...]:
        """How rows laid out as `layout` says (column -> its slice of a row) fill this recording:
        (block, its columns, the row's columns) runs, columns consecutive in both merged (add_rows)."""
        runs: list[list] = []
        for name, (dtype, cols) in self.where.items():
            src = layout[name]
            if runs and runs[-1][0] == dtype and runs[-1][1].stop == cols.start and runs[-1][2].stop == src.start:
                runs[-1][1], runs[-1][2] = slice(runs[-1][1].start, cols.stop), slice(runs[-1][2].start, src.stop)
            else:
                runs.append([dtype, cols, src])
        return tuple((dtype, cols, src) for dtype, cols, src in runs)

    def add_rows(self, rows: np.ndarray, runs: tuple[tuple[np.dtype, slice, slice], ...]) -> None:
        """Append rows (n, width) at once, a slice copy per run (row_runs; a run's sample rows are
        one run): add_block's rows without a copy per column (a third of its time, 250 rows a block)."""

        def write(last, at: slice, start: int, take: int) -> None:
            for dtype, cols, src in runs:
                last[dtype][at, cols] = rows[start : start + take, src]

        self._append(len(rows), write)

    def _append(self, n: int, write) -> None:
        """n rows appended, chunk by chunk: write(last chunk, its rows to fill, first row, how many)."""
        start = 0
        while start < n:
            with self._lock:
                self._make_room()
                take = min(n - start, self.chunk - self._fill)
                write(self._chunks[-1], slice(self._fill, self._fill + take), start, take)
                self._fill += take
                self.count += take
            start += take

    def add_snapshot(self, snap: Snapshot, **extra) -> None:
        """Append a snapshot's columns (those this recording has), plus any `extra` columns."""
        self.add(_SnapshotValues(snap, extra), snap)

    def truncate(self, rows: int) -> None:
        """Keep the first `rows` rows held (index as in rows()); later ones are discarded. The chunk
        that is cut is copied first: the rows after the cut are written anew, and a frozen view
        taken before must still read the rows it held (copy on write)."""
        with self._lock:
            held = self._held()
            if not 0 <= rows <= held:
                raise IndexError(f"cannot keep {rows} rows of {held}")
            full, part = divmod(rows, self.chunk)
            if part == 0 and full > 0:
                full, part = full - 1, self.chunk
            del self._chunks[full + 1 :]
            if self._chunks:
                self._chunks[-1] = {dt: block.copy() for dt, block in self._chunks[-1].items()}
            self._fill = part if self._chunks else self.chunk
            self.count -= held - rows

    # -- reading (any thread) -------------------------------------------------------------------
    def frozen(self) -> RecordingView:
        """The rows held now, as a view that never changes: later rows, a cap's drop, a branch's
        cut or a reset do not reach it (rows once written are never written again: chunks are
        only appended, and the chunk a branch cuts is copied). Cheap: no row is copied."""
        with self._lock:
            return RecordingView(self, tuple(self._chunks), self._fill, self.dropped, self.count)

    def __len__(self) -> int:
        with self._lock:
            return self._held()

    def _held(self) -> int:
        return 0 if not self._chunks else (len(self._chunks) - 1) * self.chunk + self._fill

    def rows(self, start: int = 0, stop: int | None = None) -> dict[np.dtype, np.ndarray]:
        """Rows start..stop (negative counts from the end) as one copied array per block."""
        return self.frozen().rows(start, stop)

    def columns(self, rows: dict[np.dtype, np.ndarray], names=None) -> dict[str, np.ndarray]:
        """Rows (from rows()) split into named arrays of their per-row shapes."""
        return _columns(self, rows, names)

    def data(self, start: int = 0, stop: int | None = None, names=None) -> dict[str, np.ndarray]:
        """Named columns of rows start..stop."""
        return self.frozen().data(start, stop, names)

    def row(self, index: int) -> dict[str, np.ndarray]:
        """One row, every column in its per-row shape."""
        return self.frozen().row(index)

    def search(self, column: str, value: float) -> int:
        """The index of the last row whose (ascending) `column` is <= value (0 if none is)."""
        return self.frozen().search(column, value)

    @property
    def full(self) -> bool:
        return self.dropped > 0

    @property
    def row_bytes(self) -> int:
        return sum(np.dtype(dt).itemsize * w for dt, w in self.blocks.items())

    @property
    def nbytes(self) -> int:
        with self._lock:
            return len(self._chunks) * self.chunk * self.row_bytes


def _columns(layout, rows: dict[np.dtype, np.ndarray], names=None) -> dict[str, np.ndarray]:
    names = layout.where if names is None else names
    n = len(next(iter(rows.values()))) if rows else 0
    return {
        name: rows[layout.where[name][0]][:, layout.where[name][1]].reshape(n, *layout.shapes[name]) for name in names
    }


class RecordingView:
    """The rows a Recording held at one instant (Recording.frozen): the same reading methods, on
    any thread, without a lock, and never a row more or less. The app's loop publishes one with
    every view; drawing, plots and exports read it while the simulation thread records on."""

    def __init__(self, recording: Recording, chunks: tuple, fill: int, dropped: int, count: int) -> None:
        self.chunk, self.shapes, self.blocks, self.where = (
            recording.chunk,
            recording.shapes,
            recording.blocks,
            recording.where,
        )
        self._chunks, self._fill = chunks, fill
        self.dropped, self.count = dropped, count
        self._held = 0 if not chunks else (len(chunks) - 1) * self.chunk + fill

    def __len__(self) -> int:
        return self._held

    @property
    def full(self) -> bool:
        return self.dropped > 0

    @property
    def row_bytes(self) -> int:
        return sum(np.dtype(dt).itemsize * w for dt, w in self.blocks.items())

    def rows(self, start: int = 0, stop: int | None = None) -> dict[np.dtype, np.ndarray]:
        """Rows start..stop (negative counts from the end) as one copied array per block."""
        begin, end, _ = slice(start, stop).indices(self._held)
        out = {}
        for dtype, width in self.blocks.items():
            parts = []
            for k in range(begin // self.chunk, -(-end // self.chunk)):
                lo = max(begin - k * self.chunk, 0)
                hi = min(end - k * self.chunk, self.chunk)
                parts.append(self._chunks[k][dtype][lo:hi])
            out[dtype] = np.concatenate(parts) if parts else np.empty((0, width), dtype=dtype)
        return out

    def columns(self, rows: dict[np.dtype, np.ndarray], names=None) -> dict[str, np.ndarray]:
        return _columns(self, rows, names)

    def data(self, start: int = 0, stop: int | None = None, names=None) -> dict[str, np.ndarray]:
        """Named columns of rows start..stop."""
        return self.columns(self.rows(start, stop), names)

    def row(self, index: int) -> dict[str, np.ndarray]:
        """One row, every column in its per-row shape."""
        return {name: value[0] for name, value in self.data(index, index + 1 if index != -1 else None).items()}

    def search(self, column: str, value: float) -> int:
        """The index of the last row whose (ascending) scalar `column` is <= value (0 if none is):
        a binary search over the chunks' first values, then within one chunk's column. Nothing
        is copied but that chunk's column (it was every column of every row: 17 ms a call with a
        full history, on every replay tick, scrub, trail and plot)."""
        if not self._held:
            return 0
        dtype, cols = self.where[column]
        col = cols.start
        firsts = [float(c[dtype][0, col]) for c in self._chunks]
        k = max(bisect.bisect_right(firsts, value) - 1, 0)
        n = self.chunk if k < len(self._chunks) - 1 else self._fill
        inside = int(np.searchsorted(self._chunks[k][dtype][:n, col], value, side="right"))
        return max(k * self.chunk + inside - 1, 0)


class _SnapshotValues(Mapping):
    """A snapshot's attributes, and extra values, as the mapping Recording.add reads."""

    def __init__(self, snap: Snapshot, extra: dict) -> None:
        self.snap, self.extra = snap, extra

    def __getitem__(self, name: str):
        if name in self.extra:
            return self.extra[name]
        value = getattr(self.snap, name)
        if value is None:  # residual and multipliers of a backend that has none
            return np.nan
        return value

    def __iter__(self):
        return iter(())

    def __len__(self) -> int:
        return 0


def snapshot_from_row(row: Mapping[str, np.ndarray], prefix: str = "") -> Snapshot:
    """The Snapshot a recorded row holds (columns under `prefix`; float64 again, `t` shared).
    Columns the recording did not keep are zero (residual and multipliers: None; x_est, R_est, f_est,
    cone_use: NaN; squeeze: 1)."""
    values = {}
    for name, shape in SNAPSHOT_COLUMNS.items():
        key = "t" if name == "t" else prefix + name
        value = np.array(
            row[key]
            if key in row
            else np.full(shape, np.nan if name in OPTIONAL_COLUMNS + _UNKNOWN else _NEUTRAL.get(name, 0.0)),
            dtype=np.float64,
        )
        if name in OPTIONAL_COLUMNS and not np.all(np.isfinite(value)):
            value = None
        elif value.ndim == 0:
            value = float(value)
        values[name] = value
    values["in_contact"] = values["in_contact"] > 0.5
    return Snapshot(**values)


def snapshot_columns(names, dtype) -> dict[str, tuple[tuple[int, ...], type]]:
    """Column specs for the named Snapshot arrays, in one dtype (t always float64: it is searched)."""
    return {name: (SNAPSHOT_COLUMNS[name], np.float64 if name == "t" else dtype) for name in names}
