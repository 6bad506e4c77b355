"""Terms and display: the switches of u_s, u_x, u_r, u_g and gravity (and its direction); what the shared
scene draws."""

from __future__ import annotations

import dataclasses

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.sim.gravity import GRAVITY_AXES, gravity_axis

TERM_LABELS = {
    "u_s": "u_s: stable grasping (16)",
    "u_x": "u_x: virtual position (18)",
    "u_r": "u_r: virtual attitude (26)",
    "u_g": "u_g: gravity compensation (not the paper's)",
    "reflex": "reflex: squeeze harder near the cone (not the paper's)",
}
TERM_HINTS = {
    "u_g": "g(q) of the hand's own model + a third of the object's weight per fingertip; it assumes "
    "the gravity vector (the mount) and the object's mass, and senses nothing of the object",
    "reflex": "raises the squeeze f_d toward 2 f_d while a finger's felt cone use is above 0.7 "
    "(control/force_observer.py); blind: from q, q_dot and u",
}


class TermsFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        settings = panel.view.settings
        with gui.add_folder("Terms and display"):
            self.terms = {
                name: self.steerable(gui.add_checkbox(label, getattr(settings.terms, name), hint=TERM_HINTS.get(name)))
                for name, label in TERM_LABELS.items()
            }
            self.gravity = self.steerable(
                gui.add_checkbox(
                    "Gravity",
                    settings.gravity_on,
                    hint="the paper leaves it out; u_g (off by default) is the only term that knows of it",
                )
            )
            self.gravity_axis = self.steerable(
                gui.add_dropdown(
                    "Gravity along",
                    tuple(GRAVITY_AXES),
                    initial_value=gravity_axis(settings.gravity),
                    hint="-z: the paper's pose (palm up); another axis: the hand's mount turned",
                )
            )
            display = dataclasses.asdict(panel.view.display)
            self.forces = self.steerable(
                gui.add_checkbox(
                    "Show F_s / F_x / F_r at the tips",
                    display["forces"],
                    hint="green: grasp, blue: position, red: attitude",
                )
            )
            self.traces = self.steerable(gui.add_checkbox("Show traces of x and x_M", display["traces"]))
            self.trails = self.steerable(
                gui.add_checkbox(
                    "Show contact trails",
                    display["trails"],
                    hint="where each finger touched over the last 2 s: on the object, and on the fingertip",
                )
            )
            self.magnify = self.steerable(
                gui.add_checkbox(
                    "Magnify mismatch x10",
                    display["magnify"],
                    hint="the virtual frame drawn turned away from the true "
                    "frame by ten times their relative turn: a 1 deg creep "
                    "shows as 10 deg",
                )
            )
        # What update() last showed of the loop's settings: what the boxes were made with, so that
        # the first frame does not put it back over a click made before it.
        self._followed: dict[str, object] = {name: getattr(settings.terms, name) for name in TERM_LABELS}
        self._followed["gravity"] = settings.gravity
        self._followed.update({f"display.{k}": v for k, v in display.items()})
        for name, box in self.terms.items():
            self.on_change(box)(self._term(name))

        async def gravity(event) -> None:
            if not panel.submit(event, cmd.SetGravity(bool(self.gravity.value), self.gravity_axis.value)):
                self._show_gravity(panel.view)

        self.on_change(self.gravity)(gravity)
        self.on_change(self.gravity_axis)(gravity)

        for key, box in (
            ("forces", self.forces),
            ("traces", self.traces),
            ("trails", self.trails),
            ("magnify", self.magnify),
        ):
            self.on_change(box)(self._display(key, box))

    def _term(self, name: str):
        async def callback(event) -> None:
            box = self.terms[name]
            if not self.panel.submit(event, cmd.SetTerm(name, bool(box.value))):
                box.value = getattr(self.panel.view.settings.terms, name)

        return callback

    def _display(self, key: str, box):
        async def callback(event) -> None:  # the scene is shared: only those who steer change it
            if not self.panel.submit(event, cmd.SetDisplay(((key, bool(box.value)),))):
                box.value = getattr(self.panel.view.display, key)

        return callback

    def update(self, view: LoopView, shared: Shared) -> None:
        if not shared.readout_due:
            return
        # Only what the loop changed is shown (a reset, another viewer, a lesson), switch by switch:
        # a view that still lags this viewer's own click must not put the old value back (the
        # click after it, to that old value, would then be no change to viser and never sent).
        # So a change of u_r shows u_r alone, not u_s as a view from before the u_s click had it.
        for name, box in self.terms.items():
            value = getattr(view.settings.terms, name)
            if self._followed.get(name) != value:
                self._followed[name] = value
                self.panel.show(box, value)
        if self._followed.get("gravity") != view.settings.gravity:
            self._followed["gravity"] = view.settings.gravity
            self._show_gravity(view)
        for key, box in (
            ("forces", self.forces),
            ("traces", self.traces),
            ("trails", self.trails),
            ("magnify", self.magnify),
        ):  # (as the terms: what the loop changed, switch by switch)
            value = getattr(view.display, key)
            if self._followed.get(f"display.{key}") != value:
                self._followed[f"display.{key}"] = value
                self.panel.show(box, value)

    def _show_gravity(self, view: LoopView) -> None:
        self.panel.show(self.gravity, view.settings.gravity_on)
        if view.settings.gravity_on:
            self.panel.show(self.gravity_axis, gravity_axis(view.settings.gravity))
