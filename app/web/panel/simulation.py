"""The Simulation folder: play / pause / step / reset, speed, the achieved real-time factor."""

from __future__ import annotations

import viser

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.control.errors import ConfigError


class SimulationFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Simulation"):
            self.play = self.steerable(gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE))
            self.step = self.steerable(gui.add_button("Step 10 ms", icon=viser.Icon.PLAYER_TRACK_NEXT))
            self.reset = self.steerable(gui.add_button("Reset", icon=viser.Icon.REFRESH))
            self.speed = self.steerable(
                gui.add_slider(
                    "Speed (x real time)", min=0.05, max=4.0, step=0.05, initial_value=1.0, hint="0.05x to 4x"
                )
            )
            self.fastest = self.steerable(
                gui.add_checkbox("As fast as it can", False, hint=f"up to {cmd.MAX_SPEED:g}x real time")
            )
            choice = "both" if len(panel.view.snapshots) > 1 else panel.view.primary
            self.model = self.steerable(
                gui.add_dropdown(
                    "Model",
                    cmd.MODEL_CHOICES,
                    initial_value=choice,
                    hint="MuJoCo, the paper's own dynamics (1)-(15), or both side by side (the paper's as a ghost)",
                )
            )
            self.rtf = gui.add_text("Achieved real-time factor", "-", disabled=True)
            self.sim_time = gui.add_text("Simulated time [s]", "0.000", disabled=True)
        self._running = None

        @self.play.on_click
        async def _(event) -> None:
            panel.submit(event, cmd.Pause() if panel.view.running or panel.view.mode == "replay" else cmd.Play())

        self.on_click(self.step, cmd.Step)
        self.on_click(self.reset, cmd.Reset)

        @self.on_change(self.model)
        async def _(event) -> None:
            try:
                command = cmd.SetModels(str(self.model.value))
            except ConfigError:
                command = None
            if command is not None and panel.allowed(event) and command.choice != _choice(panel.view):
                panel.notify(
                    f"Model: {command.choice}: the simulation starts again from the scenario's start; "
                    "the history is cleared (it holds the states of the models that ran)"
                )
            if command is None or not panel.submit(event, command):
                self.model.value = _choice(panel.view)

        @self.on_change(self.speed)
        async def _(event) -> None:
            if not self.fastest.value:
                self._speed(event, float(self.speed.value))

        @self.on_change(self.fastest)
        async def _(event) -> None:
            self._speed(event, cmd.MAX_SPEED if self.fastest.value else float(self.speed.value))

    def _speed(self, event, speed: float) -> None:
        try:
            command = cmd.SetSpeed(speed)
        except ConfigError as exc:  # out of its range (only a hand-made message can send one)
            if self.panel.allowed(event):
                self.panel.refuse(str(exc))
            command = None
        if command is None or not self.panel.submit(event, command):
            self.fastest.value = self.panel.view.speed >= cmd.MAX_SPEED
            self.speed.value = min(max(self.panel.view.speed, 0.05), 4.0)

    def update(self, view: LoopView, shared: Shared) -> None:
        if not shared.readout_due:
            return
        if self.model.value != _choice(view):
            self.panel.show(self.model, _choice(view))
        running = view.running or view.mode == "replay"
        if running != self._running:
            self._running = running
            self.play.label = "Pause" if running else "Play"
            self.play.icon = viser.Icon.PLAYER_PAUSE if running else viser.Icon.PLAYER_PLAY
        rtf = f"{view.rtf:.2f}" if view.running else "0 (paused)"
        if self.rtf.value != rtf:
            self.rtf.value = rtf
        shown = f"{view.shown_t:.3f}"
        if self.sim_time.value != shown:
            self.sim_time.value = shown


def _choice(view: LoopView) -> str:
    return "both" if len(view.snapshots) > 1 else view.primary
