"""The Study folder: a sweep's results.csv, a point picked by id or as the worst of a metric, and
that point loaded into the live simulation and played (its scenario.toml and its timeline).

A results.csv is read on a worker thread, never on viser's event loop every viewer waits on, one
read at a time on the server, and only up to MAX_RESULTS_BYTES; panels that read the same
unchanged file share one copy. Only points of the study read can be loaded (an id, never a path).
"""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.web.markdown import code, literal
from blindgrasp.app.web.panel import Folder
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.scenario import load_scenario
from blindgrasp.sim.study.sweep import RESULTS, WORST, Results, SweepError, read_results

NO_POINT = "(load a results.csv)"
MAX_LISTED = 5000  # points offered by id in the dropdown (the worst-of picks reach every row)
MAX_PATH_CHARS = 1024  # the results.csv field
MAX_RESULTS_BYTES = 16_000_000  # a results.csv read (about 50,000 points)
_reading = threading.Lock()  # one read at a time, server-wide
_shared: dict[tuple, Results] = {}  # (path, size, mtime) -> the last results read


def read_shared(text: str) -> Results:
    """read_results with the size limit, and one copy per unchanged file (a worker thread's work)."""
    if len(text) > MAX_PATH_CHARS:
        raise SweepError(f"a path of at most {MAX_PATH_CHARS} characters")
    try:
        path = Path(text).expanduser()
        if path.is_dir():
            path = path / RESULTS
        stat = path.stat() if path.name == RESULTS and path.is_file() else None
    except (OSError, ValueError, RuntimeError) as exc:
        raise SweepError(f"{text[:200]}: cannot be read ({type(exc).__name__})") from None
    if stat is not None and stat.st_size > MAX_RESULTS_BYTES:
        raise SweepError(
            f"{path}: {stat.st_size / 1e6:.0f} MB; the page reads a results.csv of at most "
            f"{MAX_RESULTS_BYTES / 1e6:.0f} MB"
        )
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns) if stat is not None else None
    if key in _shared:
        return _shared[key]
    results = read_results(path)
    _shared.clear()
    if key is not None:
        _shared[key] = results
    return results


class StudyFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        self.results = None
        self._ids: frozenset[str] = frozenset()
        with gui.add_folder("Study", expand_by_default=panel.app.study is not None):  # open with --study
            self.path = self.steerable(
                gui.add_text("results.csv", panel.app.study or "", hint="a sweep's results.csv, or the folder it is in")
            )
            self.read = self.steerable(gui.add_button("Read the results"))
            self.point = self.steerable(gui.add_dropdown("Point", (NO_POINT,), initial_value=NO_POINT))
            self.worst = self.steerable(gui.add_dropdown("Worst of", ("-", *WORST), initial_value="-"))
            self.about = gui.add_markdown("")
            self.load = self.steerable(gui.add_button("Load this point"))

        @self.read.on_click
        async def _(event) -> None:
            if panel.allowed(event):
                await self._read()

        @self.worst.on_update
        async def _(event) -> None:
            if self.results is None or self.worst.value == "-" or not panel.allowed(event):
                return
            row = self.results.worst(self.worst.value)
            if row is None:
                panel.refuse(f"no finished point has a {self.worst.value}")
                return
            self._offer(row["id"])

        @self.point.on_update
        async def _(event) -> None:
            if self._known(self.point.value):
                self._describe(self.point.value)

        @self.load.on_click
        async def _(event) -> None:
            if not panel.allowed(event):
                return
            if not self._known(self.point.value):
                panel.refuse("choose a point of the study read (Read the results first)")
                return
            try:
                scenario = load_scenario(self.results.scenario_path(self.point.value))
            except BlindgraspError as exc:
                panel.refuse(str(exc))
                return
            if panel.submit(event, cmd.LoadScenario(scenario)):  # its posture, gains and terms, then
                panel.submit(event, cmd.RunTimeline())  # its set-points and pushes, which are what was swept

    def _known(self, point_id) -> bool:
        """A point of the study read: an id from its rows (a hand-made message can send anything)."""
        return self.results is not None and isinstance(point_id, str) and point_id in self._ids

    async def _read(self) -> None:
        text = self.path.value.strip()
        if len(text) > MAX_PATH_CHARS:
            self.panel.refuse(f"results.csv: a path of at most {MAX_PATH_CHARS} characters")
            return
        if not _reading.acquire(blocking=False):
            self.panel.refuse("another viewer's results.csv is being read: try again in a moment")
            return
        try:
            self.results = await asyncio.to_thread(read_shared, text)
        except BlindgraspError as exc:
            self.panel.refuse(str(exc))
            return
        finally:
            _reading.release()
        self._ids = frozenset(r["id"] for r in self.results.rows)
        ids = [r["id"] for r in self.results.rows][:MAX_LISTED]
        self.point.options = ids or (NO_POINT,)
        if ids:
            self._offer(ids[0])
        failed = sum(r["status"] != "ok" for r in self.results.rows)
        fields = ", ".join(code(f) for f in self.results.fields) or "none"
        head = f"{len(self.results.rows)} rows ({failed} diverged or failed), fields: {fields}"
        self.about.content = f"{head}\n\n{self.about.content}"

    def _offer(self, point_id: str) -> None:
        if point_id not in self.point.options:
            self.point.options = (*self.point.options, point_id)
        self.point.value = point_id
        self._describe(point_id)

    def _describe(self, point_id: str) -> None:
        """The point's line: every text of it is the results.csv's (anyone's file), shown literally."""
        row = self.results.row(point_id)
        models = tuple(self.panel.view.snapshots)
        here = (
            ""
            if row["backend"] in models
            else f" (swept on {literal(row['backend'])}; it runs here on {', '.join(models)})"
        )
        values = ", ".join(f"{code(f)} = {literal(row[f])}" for f in self.results.fields)
        metrics = ", ".join(f"{m} {_number(row[m])}" for m in WORST if row.get(m, "") != "")
        error = f" ({literal(row['error'])})" if row["error"] else ""
        metrics = f"; {metrics}" if metrics else ""
        self.about.content = (
            f"**{literal(point_id)}**{here}: {values or 'the base scenario'}; {literal(row['status'])}{error}{metrics}"
        )


def _number(text: str) -> str:
    """A metric of the results.csv: a number as the page shows it, else the text as it is."""
    try:
        return f"{float(text):.4g}"
    except (TypeError, ValueError):
        return literal(text)
