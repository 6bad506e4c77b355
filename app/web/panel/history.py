"""The Time folder: scrub the recorded history, step back, replay in slow motion, branch, go live.

While the simulation runs live the `Time [s]` slider follows the present (its handle at the right
end, its box the present's time). A viewer who types a time (or drags the handle) is shown that
instant, and the slider stops following for that viewer until the view is live again (`Live`):
a value pushed five times a second never overwrites what a person is typing. Rewound, replaying
or paused, it shows the instant drawn. `Step` moves the instant shown by 10 ms or 100 ms (a
3-minute history on a slider some 180 px wide is a second a pixel). `Run on after a scenario`:
off (the default), the simulation pauses when a scenario's timeline ends, its instants kept."""

from __future__ import annotations

import viser

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared

STEPS = {"-100 ms": 0.1, "-10 ms": 0.01, "+10 ms": -0.01, "+100 ms": -0.1}  # label -> seconds back (cmd.Back)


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
            # (viser cannot disable a button group: a spectator's is hidden, as the Push folder's taps)
            self.step = gui.add_button_group(
                "Step", tuple(STEPS), hint="move the instant shown by 10 ms or 100 ms (pauses)", visible=panel.steering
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
            self.run_on = self.steerable(
                gui.add_checkbox(
                    "Run on after a scenario",
                    False,
                    hint="off: the simulation pauses where a scenario's timeline ends (its instants stay)",
                )
            )
            self.branches = gui.add_markdown("")
        self._branches_shown = ()
        self.following = True  # the slider follows the present while live (until this viewer types a time)
        self._left_live = False  # since this viewer typed, the view was not live (a later live view follows)

        @self.on_change(self.slider)
        async def _(event) -> None:
            if not panel.submit(event, cmd.Scrub(float(self.slider.value))):
                self.slider.value = round(panel.view.shown_t, 2)
            else:
                self.following, self._left_live = False, False

        @self.step.on_click
        async def _(event) -> None:
            seconds = STEPS.get(self.step.value)
            if seconds is not None:
                panel.submit(event, cmd.Back(seconds))

        @self.on_change(self.run_on)
        async def _(event) -> None:
            if not panel.submit(event, cmd.SetRunOn(bool(self.run_on.value))):
                self.run_on.value = panel.view.run_on

        @self.live.on_click
        async def _(event) -> None:
            if panel.submit(event, cmd.Live()):
                self.following = True

        self.on_click(self.back, cmd.Back)
        self.on_click(self.replay, cmd.Replay)
        self.on_click(self.show_step, cmd.ShowStep)
        self.on_click(self.resume, cmd.ResumeFromHere)

    def set_steering(self, on: bool) -> None:
        super().set_steering(on)
        self.step.visible = on

    def update(self, view: LoopView, shared: Shared) -> None:
        if not shared.readout_due:
            return
        first, last = view.history
        last = max(last, first + cmd.SAMPLE_DT)
        if (self.slider.min, self.slider.max) != (first, last):
            self.slider.min, self.slider.max = first, last
        value = round(min(max(view.shown_t, first), last), 2)
        if view.mode != "live":
            self._left_live = True
        elif self._left_live:  # live again since this viewer typed (Live, a lesson, another viewer)
            self.following = True
        if view.mode == "live" and view.running and not self.following:
            pass  # the box stays the viewer's to type into (module docstring)
        elif abs(self.slider.value - value) > 1e-9:
            self.panel.show(self.slider, value)
        if self.run_on.value != view.run_on:
            self.panel.show(self.run_on, view.run_on)
        if view.branches != self._branches_shown:
            self._branches_shown = view.branches
            self.branches.content = (
                "branches began at t = " + ", ".join(f"{b:.2f}" for b in view.branches) + " s" if view.branches else ""
            )
