"""Sweeps (`blindgrasp sweep SPEC.toml --out DIR`, or a packaged spec's name such as
`blindgrasp sweep rotation-steps`): one scenario, many variants, every backend.

The spec format is fixed (other tools write it):

    scenario = "paper-steps"        # base scenario: a name or a path
    backends = ["mujoco"]           # any of "mujoco", "paper"
    duration = 6.0                  # optional override of the scenario's duration
    atlas = ["mismatch_angle_deg", "roll_m_thumb"]  # optional: the atlas metrics drawn
                                    # (sim/study/atlas.py METRICS; default ATLAS_METRICS)
    [grid]                          # every combination of these values
    "setpoint.2.rotation_deg" = [0.5, 1.0, 2.0]
    "gains.f_d" = [0.5, 1.0, 2.0]
    [random]                        # optional: n points drawn uniformly in [low, high] per field
    n = 20
    seed = 0
    "setpoint.1.x_offset" = [[-0.003, -0.003, -0.003], [0.003, 0.003, 0.003]]

A field path names a scenario field: setpoint.<index>.<field> (indexes from 0, in file order),
gains.<name>, gravity, duration, disturbance.<index>.<field>, terms.<name> (a key of [terms]).
With both tables the points are their product (every grid combination with every random draw).
Every point's scenario passes the scenario validation before anything runs.

Outputs, written as the points finish (each file whole or not at all):
DIR/points/<id>/scenario.toml (`blindgrasp run --scenario` on it reproduces the point),
DIR/points/<id>/summary.json (the run's), DIR/results.csv (one row per point and backend: id,
backend, the swept fields by path, every other summary.json key, the per-finger keys once more
as one column per finger (roll_m_index, ..., slip_m_thumb), status, error) and the atlas figures
(sim/study/atlas.py). The id is the point's number (0000, 0001, ...), with "-<backend>" after it when the
spec has several backends, so that each (point, backend) has its own folder. Running the same
command again skips the points whose summary exists (one an older blindgrasp wrote, without every
summary key, runs again: its outcome is not typed and its new columns would be empty).
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import GAIN_SIZES
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.control.paths import SWEEPS, packaged, packaged_names
from blindgrasp.sim.backends import BACKENDS
from blindgrasp.sim.backends.checks import StopReason
from blindgrasp.sim.output.atomic import check_output_dir, write_atomic, write_json
from blindgrasp.sim.output.files import SUMMARY
from blindgrasp.sim.run import SUMMARY_KEYS
from blindgrasp.sim.scenario import (
    TERM_KEYS,
    ScenarioError,
    load_scenario_table,
    parse_scenario,
    read_toml,
    scenario_toml,
    shown,
)
from blindgrasp.sim.study.pool import Engine, Outcome, Task

SPEC_KEYS = {"scenario", "backends", "duration", "atlas", "grid", "random"}
MAX_POINTS = 100_000  # points of one sweep (grid product x random.n), checked before any is built
MAX_FIELD_NUMBERS = max(GAIN_SIZES.values())  # a random field's bounds: the longest diagonal gain
RESULTS = "results.csv"
TIMING_KEYS = ("wall_time_s", "real_time_factor")  # what differs between engines and machines
# summary.json's keys as results.csv's columns; its "backend" is the second column already (one
# column a name: a table tool renames a repeated one).
SUMMARY_COLUMNS = tuple(k for k in SUMMARY_KEYS if k != "backend")
# summary.json's per-finger keys (a list in FINGERS' order; in its column as JSON), again as one
# number a column, for the tools that want a column a number: roll_m_index, ..., slip_m_thumb.
PER_FINGER = ("roll_m", "slip_m")
FINGER_COLUMNS = tuple(f"{key}_{finger}" for key in PER_FINGER for finger in FINGERS)


class SweepError(ConfigError):
    """A sweep spec is wrong; the message names the spec file, the field and the point."""


@dataclass(frozen=True)
class Point:
    index: int
    values: dict  # field path -> value (as written in the point's scenario.toml)
    table: dict  # the point's scenario table


@dataclass
class Sweep:
    spec: Path
    backends: tuple[str, ...]
    fields: tuple[str, ...]  # the swept field paths: the grid's, then the random table's
    grid_fields: tuple[str, ...]
    points: list[Point] = field(default_factory=list)
    atlas: tuple[str, ...] | None = None  # the atlas metrics to draw (None: atlas.ATLAS_METRICS)

    def point_id(self, point: Point, backend: str) -> str:
        width = max(4, len(str(len(self.points) - 1)))
        return f"{point.index:0{width}d}" + (f"-{backend}" if len(self.backends) > 1 else "")

    def rows(self):
        """(id, point, backend) in the results' order: by point, then backend as listed."""
        for point in self.points:
            for backend in self.backends:
                yield self.point_id(point, backend), point, backend


def _fail(spec: Path, what: str, expected: str, got=None) -> SweepError:
    got = "" if got is None else f", got {shown(got)}"
    return SweepError(f"{spec}: field '{shown(what)[1:-1]}': expected {expected}{got}")


_INDEX = re.compile(r"0|[1-9][0-9]*")  # ASCII digits, no leading zero: one spelling per field


def check_path(path: str, spec: Path) -> None:
    """A field path in its one spelling: setpoint.02 and setpoint.2 would be two fields for one value."""
    parts = path.split(".")
    if len(parts) == 3 and parts[0] in ("setpoint", "disturbance") and not _INDEX.fullmatch(parts[1]):
        hint = f" (write {parts[0]}.{int(parts[1])}.{parts[2]})" if parts[1].isascii() and parts[1].isdigit() else ""
        raise _fail(spec, path, f"an index written 0, 1, 2, ... (no sign, no leading zero){hint}")


def set_field(table: dict, path: str, value, spec: Path) -> None:
    """Set a scenario field by its path in a scenario table (in place); a path that names no field
    of the base scenario is an error naming the spec file and the path."""
    parts = path.split(".")
    if parts in (["gravity"], ["duration"]):
        table[parts[0]] = value
        return
    if len(parts) == 2 and parts[0] == "terms":  # its value is checked with the scenario
        if parts[1] not in TERM_KEYS:
            raise _fail(spec, path, f"terms.<name> with a name in {', '.join(TERM_KEYS)}")
        table.setdefault("terms", {})[parts[1]] = value
        return
    if len(parts) == 2 and parts[0] == "gains":
        if parts[1] not in GAIN_SIZES:
            raise _fail(spec, path, f"gains.<name> with a name in {', '.join(GAIN_SIZES)}")
        table.setdefault("gains", {})[parts[1]] = value
        return
    if len(parts) == 3 and parts[0] in ("setpoint", "disturbance"):
        entries = table.get(parts[0], [])
        check_path(path, spec)
        if int(parts[1]) >= len(entries):
            raise _fail(
                spec,
                path,
                f"an index of the base scenario's [[{parts[0]}]] tables (0 to {len(entries) - 1}, in file order)"
                if entries
                else f"a [[{parts[0]}]] table in the base scenario (it has none)",
            )
        entries[int(parts[1])][parts[2]] = value
        return
    raise _fail(
        spec,
        path,
        "a field path: setpoint.<index>.<field>, gains.<name>, gravity, duration, "
        "disturbance.<index>.<field> or terms.<name>",
    )


def _plain(value):
    """TOML's values as Python's (numpy floats are not TOML)."""
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.floating):
        return float(value)
    return value


def _random_values(spec: Path, table: dict) -> tuple[tuple[str, ...], list[dict]]:
    n, seed = table.get("n"), table.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_POINTS:
        raise _fail(spec, "random.n", f"a whole number of points in [1, {MAX_POINTS}]", n)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(spec, "random.seed", "a whole number >= 0", seed)
    ranges = {}
    for path, bounds in table.items():
        if path in ("n", "seed"):
            continue
        check_path(path, spec)
        if not isinstance(bounds, list) or len(bounds) != 2:
            raise _fail(spec, f"random.{path}", "[low, high] (numbers, or lists of numbers of one length)", bounds)
        for end in bounds:
            if isinstance(end, list) and len(end) > MAX_FIELD_NUMBERS:
                raise _fail(
                    spec,
                    f"random.{path}",
                    f"[low, high] of at most {MAX_FIELD_NUMBERS} numbers each (the "
                    f"largest scenario field), got {len(end)}",
                )
        try:
            low, high = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        except (TypeError, ValueError, OverflowError):
            raise _fail(spec, f"random.{path}", "[low, high] of numbers", bounds) from None
        if low.shape != high.shape or low.ndim > 1 or not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise _fail(spec, f"random.{path}", "[low, high] of finite numbers of one shape", bounds)
        if np.any(low > high):
            raise _fail(spec, f"random.{path}", "low <= high", bounds)
        ranges[path] = (low, high)
    if not ranges:
        raise _fail(spec, "random", "at least one field path with [low, high] besides n and seed")
    rng = np.random.default_rng(seed)  # drawn in point order, then field order: the same spec, the same points
    draws = [{path: _plain(rng.uniform(lo, hi)) for path, (lo, hi) in ranges.items()} for _ in range(n)]
    return tuple(ranges), draws


def resolve_sweep_path(name_or_path: str | Path) -> Path:
    """A path as given, else the packaged assets/sweeps/NAME.toml (as scenarios resolve by name)."""
    return packaged(SWEEPS, name_or_path)


def available_sweeps() -> list[str]:
    return packaged_names(SWEEPS)


def check_size(spec: Path, grid: dict, random: dict | None) -> None:
    """The number of points (the grid's product times random.n), refused over MAX_POINTS before anything
    is built: a 10-value, 9-field grid is 10^9 points, which would fill the memory before a check after."""
    n = random.get("n", 1) if isinstance(random, dict) else 1
    n = n if isinstance(n, int) and not isinstance(n, bool) and n >= 1 else 1  # a bad n: _random_values says why
    size = math.prod(len(values) for values in grid.values()) * n
    if size > MAX_POINTS:
        counts = " x ".join([str(len(v)) for v in grid.values()] + ([f"{n} random"] if n > 1 else []))
        size = f"{size:,}" if size < 10**15 else f"about 10^{len(str(size)) - 1}"
        raise SweepError(
            f"{spec}: {counts} = {size} points; a sweep has at most {MAX_POINTS:,} (split it into several specs)"
        )


def load_sweep(spec_path: str | Path) -> Sweep:
    """The spec (a path, or the name of a packaged one), read and checked, with every point built
    and validated as a scenario."""
    spec = resolve_sweep_path(spec_path)
    try:
        data = read_toml(spec, SweepError)
    except SweepError:
        if not os.path.lexists(spec):
            raise SweepError(f"{spec}: no such sweep spec (packaged sweeps: {', '.join(available_sweeps())})") from None
        raise
    unknown = set(data) - SPEC_KEYS
    if unknown:
        raise _fail(spec, sorted(unknown)[0], f"one of {', '.join(sorted(SPEC_KEYS))}")
    if not isinstance(data.get("scenario"), str):
        raise _fail(spec, "scenario", "a scenario name or path (required)", data.get("scenario"))
    backends = data.get("backends", ["mujoco"])
    if not isinstance(backends, list) or not backends or any(b not in BACKENDS for b in backends):
        raise _fail(spec, "backends", f"a list of {' and '.join(repr(b) for b in BACKENDS)}", backends)
    if len(set(backends)) != len(backends):
        raise _fail(spec, "backends", "each backend once", backends)
    scenario = data["scenario"]
    if not Path(scenario).is_absolute() and ("/" in scenario or scenario.endswith(".toml")):
        scenario = str(spec.parent / scenario)  # a path in a spec is relative to the spec
    try:
        base, _ = load_scenario_table(scenario)
    except ScenarioError as exc:
        raise SweepError(f"{spec}: field 'scenario': {exc}") from None
    if "duration" in data:
        base["duration"] = data["duration"]
    atlas = _atlas_metrics(spec, data["atlas"]) if "atlas" in data else None
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise _fail(spec, "grid", "a table [grid] of field path = [values]", grid)
    for path, values in grid.items():
        check_path(path, spec)
        if not isinstance(values, list) or not values:
            raise _fail(spec, f"grid.{path}", "a non-empty list of values", values)
    if not isinstance(data.get("random", {}), dict):
        raise _fail(spec, "random", "a table [random]", data["random"])
    check_size(spec, grid, data.get("random"))  # from the spec alone, before a point is built
    random_fields, draws = _random_values(spec, data["random"]) if "random" in data else ((), [{}])
    if set(random_fields) & set(grid):
        raise _fail(spec, f"random.{sorted(set(random_fields) & set(grid))[0]}", "a field not also in [grid]")
    combos = list(itertools.product(*grid.values()))
    sweep = Sweep(spec, tuple(backends), tuple(grid) + random_fields, tuple(grid), atlas=atlas)
    name = base.get("name", "scenario")
    for index, (combo, draw) in enumerate(itertools.product(combos, draws)):
        values = dict(zip(grid, combo, strict=True)) | draw
        table = copy.deepcopy(base)
        for path, value in values.items():
            set_field(table, path, value, spec)
        table["name"] = f"{name}-{index:04d}"
        point = Point(index, values, table)
        try:
            parse_scenario(table, f"{spec} point {index:04d} ({_describe(values)})")
        except ScenarioError as exc:
            raise SweepError(str(exc)) from None
        sweep.points.append(point)
    return sweep


def _atlas_metrics(spec: Path, metrics) -> tuple[str, ...]:
    from blindgrasp.sim.study.atlas import METRICS

    if not isinstance(metrics, list) or not all(isinstance(m, str) and m in METRICS for m in metrics):
        raise _fail(spec, "atlas", f"a list of metrics from {', '.join(METRICS)}", metrics)
    return tuple(dict.fromkeys(metrics))


def _describe(values: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items()) or "the base scenario"


def status_of(summary: dict) -> tuple[str, str]:
    """A finished point's status and error, from its summary.json's "stop" (StopReason); the error
    is the divergence's sentence, without the "diverged: " stop_reason starts it with."""
    if StopReason(summary["stop"]) is StopReason.DIVERGED:
        return "diverged", (summary.get("stop_reason") or "").removeprefix("diverged: ")
    return "ok", ""


def finished_summary(path: Path) -> dict | None:
    """A point's summary.json if this blindgrasp would write it so (every SUMMARY_KEYS key, "stop"
    a StopReason), else None: the point runs again (a file from an older blindgrasp, or unreadable)."""
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
        StopReason(summary["stop"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return None
    return summary if set(SUMMARY_KEYS) <= set(summary) else None


def finger_values(summary: dict) -> dict:
    """FINGER_COLUMNS' values from a summary's per-finger lists (None where it has none)."""
    values = {}
    for key in PER_FINGER:
        per_finger = summary.get(key)
        for j, finger in enumerate(FINGERS):
            values[f"{key}_{finger}"] = per_finger[j] if isinstance(per_finger, list) else None
    return values


def results_header(sweep: Sweep) -> list[str]:
    return ["id", "backend", *sweep.fields, *SUMMARY_COLUMNS, *FINGER_COLUMNS, "status", "error"]


# results.csv's columns that are not swept fields (a results.csv an older blindgrasp wrote has fewer)
RESULT_COLUMNS = frozenset(("id", "backend", *SUMMARY_KEYS, *FINGER_COLUMNS, "status", "error"))


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return json.dumps(value)
    return str(value)


def results_csv(sweep: Sweep, rows: dict) -> str:
    """results.csv's text: the rows known so far, in point order (so any engine writes the same)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(results_header(sweep))
    for point_id, point, backend in sweep.rows():
        if point_id not in rows:
            continue
        status, error, summary = rows[point_id]
        summary = summary or {}
        fingers = finger_values(summary)
        writer.writerow(
            [
                point_id,
                backend,
                *(_cell(point.values[f]) for f in sweep.fields),
                *(_cell(summary.get(k)) for k in SUMMARY_COLUMNS),
                *(_cell(fingers[k]) for k in FINGER_COLUMNS),
                status,
                error,
            ]
        )
    return buf.getvalue()


@dataclass
class SweepReport:
    total: int
    done: int = 0  # finished in this call
    skipped: int = 0  # found finished (resume)
    failed: int = 0  # diverged or raised
    interrupted: bool = False
    wall_s: float = 0.0
    written: list = field(default_factory=list)


def run_sweep(
    sweep: Sweep, out: Path, engine: Engine, progress: Callable | None = None, figures: bool = True, fmt=None
) -> SweepReport:
    """Run every (point, backend) not finished yet, writing each point's files as it finishes,
    results.csv every second or so and at the end, and the atlas. Ctrl+C keeps what finished."""
    out = check_output_dir(out)
    start = time.perf_counter()
    rows, todo = {}, []
    for point_id, point, backend in sweep.rows():
        folder = out / "points" / point_id
        folder.mkdir(parents=True, exist_ok=True)
        text = scenario_toml(point.table)
        toml_path = folder / "scenario.toml"
        if toml_path.exists() and toml_path.read_text(encoding="utf-8") != text:
            raise SweepError(f"--out {out}: {toml_path} holds another sweep's point; use a new --out folder")
        if not toml_path.exists():
            write_atomic(toml_path, lambda tmp, text=text: tmp.write_text(text, encoding="utf-8"))
        summary = finished_summary(folder / SUMMARY)
        if summary is not None:
            rows[point_id] = (*status_of(summary), summary)
        else:
            todo.append(Task(point_id, backend, point.table, str(toml_path)))
    report = SweepReport(total=len(rows) + len(todo), skipped=len(rows))
    report.failed = sum(1 for status, _, _ in rows.values() if status != "ok")
    last_write = 0.0

    def write_results() -> None:
        write_atomic(out / RESULTS, lambda tmp: tmp.write_text(results_csv(sweep, rows), encoding="utf-8"))

    try:
        for outcome in engine.run(todo):
            _keep(out, outcome, rows)
            report.done += 1
            report.failed += outcome.status != "ok"
            if progress is not None:
                progress(report, time.perf_counter() - start)
            if time.perf_counter() - last_write > 1.0:
                write_results()
                last_write = time.perf_counter()
    except KeyboardInterrupt:
        report.interrupted = True
    write_results()
    report.written.append(out / RESULTS)
    if figures and not report.interrupted:
        from blindgrasp.sim.study.atlas import write_atlas

        report.written += write_atlas(sweep, rows, out, fmt, metrics=sweep.atlas)
    report.wall_s = time.perf_counter() - start
    return report


def _keep(out: Path, outcome: Outcome, rows: dict) -> None:
    """A finished point: its summary.json (a point that raised has none, and runs again on resume)."""
    if outcome.summary is None:
        rows[outcome.key] = (outcome.status, outcome.error, None)
        return
    write_json(out / "points" / outcome.key / SUMMARY, outcome.summary)
    rows[outcome.key] = (*status_of(outcome.summary), outcome.summary)  # as a resumed sweep reads it back


def eta(report: SweepReport, elapsed: float) -> float:
    """Seconds left at the pace of this call so far."""
    left = report.total - report.skipped - report.done
    return elapsed / report.done * left if report.done else math.inf


# What a study's worst point is, per atlas metric: the largest mismatch or error, the smallest force.
WORST = {
    "mismatch_angle_deg": max,
    "min_grasp_force_N": min,
    "final_position_error_m": max,
    "final_attitude_error": max,
    "max_slip_m": max,
    "observer_angle_error_deg": max,
    "object_angle_error_deg": max,
    "object_position_error_m": max,
}


@dataclass
class Results:
    """A results.csv read back (the app's Study folder): its rows and swept fields."""

    path: Path
    rows: list[dict]
    fields: list[str]

    def row(self, point_id: str) -> dict:
        for r in self.rows:
            if r["id"] == point_id:
                return r
        raise SweepError(f"{self.path}: no point {point_id!r}")

    def worst(self, metric: str) -> dict | None:
        """The finished (status ok) row with the worst value of an atlas metric."""
        rows = [r for r in self.rows if r["status"] == "ok" and r.get(metric, "") != ""]
        return WORST[metric](rows, key=lambda r: float(r[metric])) if rows else None

    def scenario_path(self, point_id: str) -> Path:
        return self.path.parent / "points" / point_id / "scenario.toml"


def read_results(path: str | Path) -> Results:
    """A sweep's results.csv (a file of that name, beside its points/ folder)."""
    path = Path(path).expanduser()
    try:
        if path.is_dir():
            path = path / RESULTS
        found = path.name == RESULTS and path.is_file()
    except OSError as exc:  # a name too long for the file system
        raise SweepError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not found:
        raise SweepError(f"{path}: not a sweep's {RESULTS} (give the file, or the folder a sweep wrote)")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            rows = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SweepError(f"{path}: cannot be read ({exc})") from None
    if header[:2] != ["id", "backend"] or "status" not in header or "error" not in header:
        raise SweepError(f"{path}: not a sweep's {RESULTS} (its columns are not id, backend, ..., status, error)")
    return Results(path, rows, [c for c in header if c not in RESULT_COLUMNS])  # the swept fields, in order
