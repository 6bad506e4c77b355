"""The grasp's limits (`blindgrasp limits`): the largest 50 ms tap the grasp still recovers from,
along and about each world axis, found by bisection.

The grasp is the scenario's as it holds at time `at` (its posture, gains, gravity, terms and the
set-points up to then); the tap starts at `at`, and the run goes on for `settle` s after it.
"Recovered" is summary.json's: back within 1 mm of x_d at the end, every finger in contact from
the tap on (sim.run.recovered). Each bisection round runs the midpoints of all twelve directions
at once on a sim.study.Engine. The bisection takes recovery to be monotonic in the tap's size
along a direction (a larger tap of the same direction fails if a smaller one does); the search
checks its upper end and says when even that recovers, and re-runs taps of a quarter, half and
three quarters of each limit to say whether that premise held ({kind}_monotonic).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from blindgrasp.control.errors import ConfigError
from blindgrasp.sim.output.atomic import check_output_dir, write_atomic, write_json
from blindgrasp.sim.output.figure_format import FigureFormat
from blindgrasp.sim.scenario import load_scenario_table, parse_scenario
from blindgrasp.sim.study.pool import Engine, Outcome, Task

TAP_S = 0.05  # s, the tap's duration (as the app's "Tap (50 ms)")
DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
# kind: (limits.json key, the search's upper end, its tolerance); both ends within the scenario ranges
KINDS = {"force": ("force_N", 10.0, 0.01), "torque": ("torque_Nm", 1.0, 1e-4)}
CHECK_BELOW = (0.25, 0.5, 0.75)  # fractions of a limit re-run to check that smaller taps recover too
LIMITS_JSON, LIMITS_FIGURE = "limits.json", "limits"  # the figure: limits.png (or .pdf, .svg: --figure-format)
LIMITS_RUNS = "limits-runs.jsonl"  # each finished run, as it finishes: the same command resumes from it
MOST_AT_ONCE = len(KINDS) * len(DIRECTIONS) * len(CHECK_BELOW)  # the largest round: the premise check


def direction_vector(direction: str) -> list[float]:
    v = [0.0, 0.0, 0.0]
    v["xyz".index(direction[1])] = 1.0 if direction[0] == "+" else -1.0
    return v


def tapped_table(base: dict, kind: str, direction: str, size: float, at: float, settle: float) -> dict:
    """The base scenario's table with the set-points up to `at`, one tap and the run's length."""
    table = copy.deepcopy(base)
    table["setpoint"] = [sp for sp in table.get("setpoint", []) if sp.get("t", 0.0) <= at]
    table["duration"] = at + TAP_S + settle
    table["disturbance"] = [{"t": at, "duration": TAP_S, kind: [size * c for c in direction_vector(direction)]}]
    return table


def failure_of(summary: dict) -> str:
    """What went wrong in a run that did not recover, in a word."""
    if summary.get("tip_through"):
        return "tip_through"
    if summary.get("dropped"):
        return "dropped"
    if summary.get("detached"):
        return "detached"
    return "strayed"  # still held, but not back within 1 mm of x_d


class Journal:
    """The runs a search has finished, one JSON line each in OUT/limits-runs.jsonl, written as they
    finish: an interrupted search (Ctrl+C, SIGTERM) keeps them, and the same command reads them back
    instead of running them again. A run is known by its backend and its scenario table."""

    def __init__(self, path: Path | None) -> None:
        self.path, self.known = path, {}
        if path is not None and path.is_file():
            for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
                with contextlib.suppress(ValueError, KeyError, TypeError):  # a line cut short by a kill
                    entry = json.loads(line)
                    self.known[entry["run"]] = Outcome("", entry["status"], entry["summary"], entry["error"])

    @staticmethod
    def run_id(task: Task) -> str:
        return task.backend + " " + hashlib.sha256(json.dumps(task.data, sort_keys=True).encode()).hexdigest()

    def run(self, engine: Engine, tasks) -> Iterator[Outcome]:
        """The tasks' outcomes: the known ones first, then the others as the engine finishes them."""
        todo = []
        for task in tasks:
            known = self.known.get(self.run_id(task))
            if known is None:
                todo.append(task)
            else:
                yield dataclasses.replace(known, key=task.key)
        by_key = {t.key: t for t in todo}
        for outcome in engine.run(todo):
            run = self.run_id(by_key[outcome.key])
            if self.path is not None and outcome.status != "error":  # a run that raised runs again
                with open(self.path, "a", encoding="utf-8") as f:
                    f.write(
                        json.dumps(
                            {"run": run, "status": outcome.status, "summary": outcome.summary, "error": outcome.error}
                        )
                        + "\n"
                    )
            yield outcome


def find_limits(
    scenario: str,
    backend: str,
    engine: Engine,
    at: float = 0.5,
    settle: float = 1.0,
    progress=None,
    journal: Path | None = None,
) -> dict:
    """Bisect every direction's largest recovered tap; the limits.json document. journal: the file
    of finished runs (Journal), read to resume and written as runs finish."""
    runs_of = Journal(journal)
    if not 0.0 <= at <= 600.0:
        raise ConfigError(f"--at {at:g}: expected 0 to 600 s")
    if not 0.1 <= settle <= 60.0:
        raise ConfigError(f"--settle {settle:g}: expected 0.1 to 60 s")
    base, src = load_scenario_table(scenario)
    parse_scenario(tapped_table(base, "force", "+x", 0.0, at, settle), src)  # a bad scenario fails now
    # Per direction: [lo (recovers), hi (does not), the failure at hi]; hi is checked in round one.
    brackets = {(k, d): [0.0, KINDS[k][1], None] for k in KINDS for d in DIRECTIONS}
    checked_hi, runs, rounds = set(), 0, 0
    total_rounds = 1 + max(math.ceil(math.log2(hi / tol)) for _, hi, tol in KINDS.values())
    while True:
        asks = {}
        for (k, d), (lo, hi, _) in brackets.items():
            if (k, d) not in checked_hi:
                asks[(k, d)] = hi
            elif hi - lo > KINDS[k][2] and hi < math.inf:
                asks[(k, d)] = 0.5 * (lo + hi)
        if not asks:
            break
        tasks = [
            Task(f"{k} {d} {size!r}", backend, tapped_table(base, k, d, size, at, settle), src)
            for (k, d), size in asks.items()
        ]
        by_key = {f"{k} {d} {size!r}": (k, d, size) for (k, d), size in asks.items()}
        for outcome in runs_of.run(engine, tasks):
            k, d, size = by_key[outcome.key]
            runs += 1
            bracket = brackets[(k, d)]
            ok = outcome.status == "ok" and bool(outcome.summary["recovered"])
            failure = None if ok else (outcome.status if outcome.status != "ok" else failure_of(outcome.summary))
            if (k, d) not in checked_hi:
                checked_hi.add((k, d))
                if ok:  # even the upper end recovers: the limit is beyond the search
                    bracket[0], bracket[1] = size, math.inf
                else:
                    bracket[2] = failure
            elif ok:
                bracket[0] = size
            else:
                bracket[1], bracket[2] = size, failure
        rounds += 1
        if progress is not None:
            progress(min(1.0, rounds / total_rounds))
    # The bisection's premise, checked: taps of a quarter, half and three quarters of each limit.
    below = {
        (k, d, f * brackets[(k, d)][0]): None
        for k in KINDS
        for d in DIRECTIONS
        for f in CHECK_BELOW
        if brackets[(k, d)][0] > 0.0
    }
    tasks = {f"check {k} {d} {size!r}": (k, d, size) for k, d, size in below}
    for outcome in runs_of.run(
        engine,
        (Task(key, backend, tapped_table(base, k, d, size, at, settle), src) for key, (k, d, size) in tasks.items()),
    ):
        runs += 1
        below[tasks[outcome.key]] = outcome.status == "ok" and bool(outcome.summary["recovered"])
    document = {
        "scenario": scenario,
        "backend": backend,
        "at_s": at,
        "tap_s": TAP_S,
        "settle_s": settle,
        "recovered_within_m": 1e-3,
        "runs": runs,
    }
    for k, (key, hi, tol) in KINDS.items():
        document[key] = {d: brackets[(k, d)][0] for d in DIRECTIONS}  # the largest tap that recovered
        document[f"{k}_fails_at"] = {
            d: (None if brackets[(k, d)][1] == math.inf else brackets[(k, d)][1]) for d in DIRECTIONS
        }
        document[f"{k}_failure"] = {d: brackets[(k, d)][2] for d in DIRECTIONS}
        document[f"{k}_monotonic"] = {
            d: all(ok for (kk, dd, _), ok in below.items() if (kk, dd) == (k, d)) for d in DIRECTIONS
        }
        document[f"{k}_search_max"] = hi
        document[f"{k}_tolerance"] = tol
    return document


def write_limits(document: dict, out: Path, fmt: FigureFormat | None = None) -> list[Path]:
    out, fmt = check_output_dir(out), fmt or FigureFormat()
    return [write_json(out / LIMITS_JSON, document), write_limits_figure(document, out / fmt.name(LIMITS_FIGURE), fmt)]


def write_limits_figure(document: dict, path: Path, fmt: FigureFormat | None = None) -> Path:
    """Two polar plots (force, torque): one spoke per direction, its length the limit, its marker's
    colour what a slightly larger tap did; a limit marked + never failed within the search."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    order = ("+x", "+y", "+z", "-x", "-y", "-z")  # opposite directions on opposite spokes
    angles = np.linspace(0.0, 2.0 * np.pi, len(order), endpoint=False)
    colors = {
        "tip_through": "tab:red",
        "dropped": "tab:purple",
        "detached": "tab:orange",
        "strayed": "tab:olive",
        None: "tab:green",
    }
    fig = Figure(figsize=(9, 4.8))
    axes = fig.subplots(1, 2, subplot_kw={"projection": "polar"})
    for ax, (kind, (key, _, _)), unit, scale in zip(axes, KINDS.items(), ("N", "mN m"), (1.0, 1e3), strict=True):
        values = np.array([document[key][d] for d in order]) * scale
        closed = np.append(angles, angles[0])
        ax.plot(closed, np.append(values, values[0]), "-", color="tab:blue")
        ax.fill(closed, np.append(values, values[0]), color="tab:blue", alpha=0.15)
        for a, d, v in zip(angles, order, values, strict=True):
            failure = document[f"{kind}_failure"][d]
            ax.plot([a], [v], "o", color=colors.get(failure, "k"))
            ax.annotate(
                f"{v:.3g}{'+' if failure is None else ''}",
                (a, v),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=8,
            )
        ax.set_xticks(angles, order)
        ax.set_title(f"largest {kind} tap recovered [{unit}]", fontsize=10)
    handles = [
        Line2D([], [], marker="o", ls="", color=c, label=f"then: {f or 'never failed'}") for f, c in colors.items()
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(
        f"{document['scenario']} ({document['backend']}): {document['tap_s'] * 1e3:.0f} ms taps at "
        f"t = {document['at_s']:g} s",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fmt = fmt or FigureFormat()
    return write_atomic(path, lambda tmp: fmt.save(fig, tmp))
