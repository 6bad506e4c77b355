"""The Time folder: scrub the recorded history, step back, replay in slow motion, branch, go live.

While the simulation runs live the `Time [s]` slider's value is left alone (its range still
grows): a value pushed five times a second would overwrite what a person types into its box.
Rewound, replaying or paused, it shows the instant drawn."""

from __future__ import annotations

import viser

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared


class TimeFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Time"):
            self.slider = self.steerable(
                gui.add_slider(
                    "Time [s]",
                    min=0.0,
                    max=0.01,
                    step=cmd.SAMPLE_DT,
                    initial_value=0.0,
                    hint="the last 3 minutes: drag to rewind",
                )
            )
            self.back = self.steerable(gui.add_button("Back 1 s", icon=viser.Icon.PLAYER_SKIP_BACK))
            self.replay = self.steerable(gui.add_button("Replay last 5 s (0.25x)", icon=viser.Icon.PLAYER_PLAY))
            self.show_step = self.steerable(
                gui.add_button(
                    "Show the step again",
                    icon=viser.Icon.REPEAT,
                    hint="the scenario's last set-point change: from 0.5 s before it, 2 s at 0.25x",
                )
            )
            self.resume = self.steerable(
                gui.add_button(
                    "Resume from here",
                    icon=viser.Icon.GIT_BRANCH,
                    hint="branch: run on from the instant shown, with the gains, targets and switches set now",
                )
            )
            self.live = self.steerable(gui.add_button("Live", icon=viser.Icon.PLAYER_TRACK_NEXT))
            self.branches = gui.add_markdown("")
        self._branches_shown = ()

        @self.on_change(self.slider)
        async def _(event) -> None:
            if not panel.submit(event, cmd.Scrub(float(self.slider.value))):
                self.slider.value = round(panel.view.shown_t, 2)

        self.on_click(self.back, cmd.Back)
        self.on_click(self.replay, cmd.Replay)
        self.on_click(self.show_step, cmd.ShowStep)
        self.on_click(self.resume, cmd.ResumeFromHere)
        self.on_click(self.live, cmd.Live)

    def update(self, view: LoopView, shared: Shared) -> None:
        if not shared.readout_due:
            return
        first, last = view.history
        last = max(last, first + cmd.SAMPLE_DT)
        if (self.slider.min, self.slider.max) != (first, last):
            self.slider.min, self.slider.max = first, last
        value = round(min(max(view.shown_t, first), last), 2)
        if view.mode == "live" and view.running:
            pass  # the box stays the viewer's to type into (module docstring)
        elif abs(self.slider.value - value) > 1e-9:
            self.panel.show(self.slider, value)
        if view.branches != self._branches_shown:
            self._branches_shown = view.branches
            self.branches.content = (
                "branches began at t = " + ", ".join(f"{b:.2f}" for b in view.branches) + " s" if view.branches else ""
            )
