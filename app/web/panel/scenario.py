"""The Scenario folder: presets from assets/scenarios/ and the scenario's timeline."""

from __future__ import annotations

import viser

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.scenario import available_scenarios, load_scenario


class ScenarioFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        names = available_scenarios()
        current = panel.view.scenario.name if panel.view.scenario else names[0]
        with gui.add_folder("Scenario"):
            self.preset = self.steerable(
                gui.add_dropdown("Preset", names if current in names else [current, *names], initial_value=current)
            )
            self.run = self.steerable(gui.add_button("Run the scenario's timeline", icon=viser.Icon.PLAYER_PLAY))

        @self.on_change(self.preset)
        async def _(event) -> None:
            # Only the presets offered: a hand-made message could otherwise name any file.
            if not panel.allowed(event) or self.preset.value not in available_scenarios():
                self.preset.value = panel.view.scenario.name if panel.view.scenario else names[0]
                return
            try:
                scenario = load_scenario(self.preset.value)
            except BlindgraspError as exc:
                panel.refuse(str(exc))
                return
            panel.submit(event, cmd.LoadScenario(scenario))

        self.on_click(self.run, cmd.RunTimeline)

    def update(self, view: LoopView, shared: Shared) -> None:
        if shared.readout_due and view.scenario is not None and self.preset.value != view.scenario.name:
            if view.scenario.name in self.preset.options:
                self.panel.show(self.preset, view.scenario.name)
