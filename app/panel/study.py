"""The Study folder: a sweep's results.csv, a point picked by id or as the worst of a metric, and
that point loaded into the live simulation and played (its scenario.toml and its timeline)."""

from __future__ import annotations

from blindgrasp.app import commands as cmd
from blindgrasp.app.panel import Folder
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.scenario import load_scenario
from blindgrasp.sim.study.sweep import WORST, read_results

NO_POINT = "(load a results.csv)"
MAX_LISTED = 5000  # points offered by id in the dropdown (the worst-of picks reach every row)


class StudyFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        self.results = None
        with gui.add_folder("Study", expand_by_default=False):
            self.path = self.steerable(gui.add_text("results.csv", panel.app.study or "",
                                                    hint="a sweep's results.csv, or the folder it is in"))  # fmt: skip
            self.read = self.steerable(gui.add_button("Read the results"))
            self.point = self.steerable(gui.add_dropdown("Point", (NO_POINT,), initial_value=NO_POINT))
            self.worst = self.steerable(gui.add_dropdown("Worst of", ("-", *WORST), initial_value="-"))
            self.about = gui.add_markdown("")
            self.load = self.steerable(gui.add_button("Load this point"))

        @self.read.on_click
        async def _(event) -> None:
            if panel.allowed(event):
                self._read()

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
            if self.results is not None and self.point.value != NO_POINT:
                self._describe(self.point.value)

        @self.load.on_click
        async def _(event) -> None:
            if self.results is None or self.point.value == NO_POINT or not panel.allowed(event):
                return
            try:
                scenario = load_scenario(self.results.scenario_path(self.point.value))
            except BlindgraspError as exc:
                panel.refuse(str(exc))
                return
            if panel.submit(event, cmd.LoadScenario(scenario)):  # its posture, gains and terms, then
                panel.submit(event, cmd.RunTimeline())  # its set-points and pushes, which are what was swept

    def _read(self) -> None:
        try:
            self.results = read_results(self.path.value.strip())
        except BlindgraspError as exc:
            self.panel.refuse(str(exc))
            return
        ids = [r["id"] for r in self.results.rows][:MAX_LISTED]
        self.point.options = ids or (NO_POINT,)
        if ids:
            self._offer(ids[0])
        failed = sum(r["status"] != "ok" for r in self.results.rows)
        fields = ", ".join(f"`{f}`" for f in self.results.fields) or "none"
        head = f"{len(self.results.rows)} rows ({failed} diverged or failed), fields: {fields}"
        self.about.content = f"{head}\n\n{self.about.content}"

    def _offer(self, point_id: str) -> None:
        if point_id not in self.point.options:
            self.point.options = (*self.point.options, point_id)
        self.point.value = point_id
        self._describe(point_id)

    def _describe(self, point_id: str) -> None:
        row = self.results.row(point_id)
        models = tuple(self.panel.app.loop.models)
        here = "" if row["backend"] in models else f" (swept on {row['backend']}; it runs here on {', '.join(models)})"
        values = ", ".join(f"`{f}` = {row[f]}" for f in self.results.fields)
        metrics = ", ".join(f"{m} {float(row[m]):.4g}" for m in WORST if row.get(m, "") != "")
        error = f" ({row['error']})" if row["error"] else ""
        metrics = f"; {metrics}" if metrics else ""
        self.about.content = f"**{point_id}**{here}: {values or 'the base scenario'}; {row['status']}{error}{metrics}"
