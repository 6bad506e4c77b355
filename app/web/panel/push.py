"""The Push folder: taps along the world axes, and the /push gizmo that pulls the object.

Pushes act on the object, never on the controller: it still gets q and q_dot only, which is the
point of showing them (sim/backends/push.py). While "Push with the mouse" is on, this viewer's /target
gizmo is hidden and its /push gizmo sits on the true object; dragging it pulls the object with
the push spring, letting go stops the pull and the gizmo returns to the object.
"""

from __future__ import annotations

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.scene import add_push_gizmo
from blindgrasp.control.rotations import matrix_to_quat
from blindgrasp.sim.backends.push import MAX_FORCE_N, SPRING, TAP_N, TAP_NM, TAP_S

AXES = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
MAX_TAP_SLIDER_N = 5.0  # the slider's top (a scenario may push up to MAX_FORCE_N)
assert MAX_TAP_SLIDER_N <= MAX_FORCE_N


class PushFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Push"):
            gui.add_markdown(
                "Push the object: the controller is not told (it sees q and q_dot only). "
                f"A tap is a constant force for {TAP_S * 1e3:.0f} ms at the object's centre."
            )
            self.mode = self.steerable(
                gui.add_checkbox(
                    "Push with the mouse",
                    False,
                    hint=f"drag the gizmo on the object: a spring pulls it toward the gizmo ({SPRING['k']:g} N/m: "
                    f"1 cm is {SPRING['k'] * 0.01:g} N; turning it twists); let go to stop",
                )
            )
            self.size = self.steerable(gui.add_slider("Tap force [N]", 0.05, MAX_TAP_SLIDER_N, 0.05, TAP_N))
            # (viser's button groups cannot be disabled: a spectator does not see them at all)
            self.taps = gui.add_button_group(f"Tap ({TAP_S * 1e3:.0f} ms)", tuple(AXES), visible=panel.steering)
            self.twists = gui.add_button_group(f"Twist ({TAP_NM * 1e3:g} mN m)", tuple(AXES), visible=panel.steering)
        self.gizmo = None
        self.dragging = False

        @self.taps.on_click
        async def _(event) -> None:
            force = tuple(float(self.size.value) * c for c in AXES[self.taps.value])
            panel.submit(event, cmd.Tap(force=force))

        @self.twists.on_click
        async def _(event) -> None:
            panel.submit(event, cmd.Tap(torque=tuple(TAP_NM * c for c in AXES[self.twists.value])))

        @self.on_change(self.mode)
        async def _(event) -> None:
            if not panel.allowed(event):
                self.mode.value = False
                return
            self._show_gizmo(bool(self.mode.value))

    def _show_gizmo(self, on: bool) -> None:
        panel = self.panel
        if on and self.gizmo is None:
            self.gizmo = add_push_gizmo(panel.client, panel.view.snapshot)
            self._wire(self.gizmo)
        if self.gizmo is not None:
            self.gizmo.visible = on
        if panel.gizmo is not None:
            panel.gizmo.visible = not on
        if not on and self.dragging:
            self.dragging = False
            panel.app.loop.submit(cmd.PushRelease())

    def _wire(self, gizmo) -> None:
        panel = self.panel

        @gizmo.on_update
        async def _(event) -> None:
            position, wxyz = np.asarray(gizmo.position, float), np.asarray(gizmo.wxyz, float)
            finite = np.all(np.isfinite(position)) and np.all(np.isfinite(wxyz)) and np.linalg.norm(wxyz) > 0.5
            if event.phase == "end" or not finite or not self.mode.value:
                self.dragging = False
                panel.submit(event, cmd.PushRelease())
                self._follow(panel.view)
                return
            self.dragging = True
            if not panel.submit(event, cmd.PushDrag(tuple(position), tuple(wxyz / np.linalg.norm(wxyz)))):
                self.dragging = False
                self._follow(panel.view)

    def _follow(self, view: LoopView) -> None:
        """The gizmo rests on the true object (drawn where the object is shown)."""
        snap = view.snapshot
        wxyz = matrix_to_quat(snap.R)
        if not (np.allclose(self.gizmo.position, snap.x, atol=2e-5) and np.allclose(self.gizmo.wxyz, wxyz, atol=1e-4)):
            self.gizmo.position, self.gizmo.wxyz = snap.x, wxyz

    def update(self, view: LoopView, shared: Shared) -> None:
        if self.gizmo is not None and self.mode.value and not self.dragging:
            self._follow(view)

    def set_steering(self, on: bool) -> None:
        super().set_steering(on)
        self.taps.visible = self.twists.visible = on
        if not on and self.mode.value:
            self.mode.value = False
            self._show_gizmo(False)
