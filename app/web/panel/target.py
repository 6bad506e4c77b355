"""The Target folder (x_d and R~_d as numbers, snap, home) and the viewer's /target gizmo."""

from __future__ import annotations

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.panel.keys import Nudges
from blindgrasp.app.web.scene import scaled_turn, targets_from_gizmo
from blindgrasp.control import Targets
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import REACHABLE_OFFSET_M, REACHABLE_TURN_DEG, clamp_targets

# The page switch of `--steer`: what the targets mean (the set-points of the virtual frame, the
# paper's, or of the object as the blind observer estimates it; not the paper's).
STEER_CHOICES = {"virtual frame (the paper's)": "virtual", "object (estimated)": "object"}


def steer_of(view: LoopView) -> str:
    """The steering in force ("virtual" until the loop says otherwise)."""
    return getattr(view.settings, "steer", "virtual")


def submit_target(panel, event, targets: Targets, source: str, drag: bool = False) -> Targets | None:
    """Clamp to the reachable workspace (telling this viewer when it does), then submit; the
    targets submitted, None if this viewer may not steer. drag: a pose of a gizmo drag (clamped
    or not, it goes into the loop's one queue in order: the last pose let go of is the target)."""
    clamped, note = clamp_targets(targets, panel.view.grasp_frame)
    if not panel.submit(event, cmd.SetTarget(clamped, source if note is None else "clamped", drag=drag)):
        return None
    if note:
        panel.refuse(note)
    return clamped


def wire_gizmo(panel, gizmo) -> None:
    """The gizmo's drag: checked, clamped and submitted; a pose that is refused is taken back on
    this viewer's page (no other viewer ever sees it: the gizmo is this viewer's own)."""

    @gizmo.on_update
    async def _(event) -> None:
        # The pose first, and `dragging` cleared only once it is submitted: the drawing thread puts
        # the handle back at the target in force whenever no drag is under way (a drag's last pose
        # read after that was the old target, and the drag was lost).
        position, wxyz = np.asarray(gizmo.position, float), np.asarray(gizmo.wxyz, float)
        r0 = panel.view.grasp_frame[1]
        if event.phase == "start" or panel.ring_start is None:  # the turn in force when the drag began
            panel.ring_start = panel.view.settings.targets.r_d @ r0.T
        if event.phase == "start":
            panel.dragging = True
        ok = position.shape == (3,) and wxyz.shape == (4,) and np.all(np.isfinite(position))
        ok = ok and np.all(np.isfinite(wxyz)) and 0.5 < np.linalg.norm(wxyz) < 2.0
        submitted = None
        if ok:
            try:
                targets = targets_from_gizmo(position, wxyz, r0)
                sensitivity, snap = panel.ring
                if sensitivity != 1.0 or snap > 0.0:  # the ring's turn as this viewer asks (scene.scaled_turn)
                    q = scaled_turn(targets.r_d @ r0.T, panel.ring_start, sensitivity, snap)
                    targets = Targets(targets.x_d, q @ r0)
                submitted = submit_target(panel, event, targets, "gizmo", drag=True)
            except ConfigError:
                submitted = None
        if event.phase == "end":
            panel.ring_start = None
        if submitted is None:
            if ok is False and panel.steering:
                panel.refuse("gizmo pose ignored: not a finite pose")
            panel.dragging = False
            panel.show_target(panel.view)
        elif event.phase == "end":
            panel.release(submitted)


class TargetFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Target"):
            self._followed = steer_of(panel.view)  # the steering update() last showed
            steer = {mode: label for label, mode in STEER_CHOICES.items()}[self._followed]
            self.steer = self.steerable(
                gui.add_dropdown(
                    "Steer",
                    tuple(STEER_CHOICES),
                    initial_value=steer,
                    hint="what the target moves: the virtual frame of the fingertips (the paper's), or the object "
                    "itself as estimated from q and q_dot alone (the blind observer; not the paper's)",
                )
            )
            gui.add_markdown(
                f"Drag the gizmo, or type x_d (from x_M(0)) and a turn of R~(0): at most "
                f"{REACHABLE_OFFSET_M * 1e3:.0f} mm and {REACHABLE_TURN_DEG:.0f} deg."
            )
            # Made showing the target in force, which update() writes again only when it changes: a
            # value a viewer types before the first drawn frame is not overwritten by it.
            offset, turn = self._shown(panel.view)
            with gui.add_form(None) as self.form:  # Enter in a box applies it (the form's submit)
                self.offset = self.steerable(gui.add_vector3("x_d - x_M(0) [mm]", offset, step=0.1))
                self.turn = self.steerable(gui.add_vector3("turn of R~_d [deg]", turn, step=0.1))
                self.apply = self.steerable(gui.add_button("Apply target"))
            self.nudges = Nudges(self)  # the keys' nudges as buttons, and the step sizes
            self.snap = self.steerable(gui.add_button("Snap target to current virtual frame"))
            self.home = self.steerable(gui.add_button("Target = grasp frame"))
        self._version = panel.view.target_version

        @self.form.on_submit
        async def _(event) -> None:
            if event.client is not None:  # a viewer's Enter (a server's submit has no viewer)
                await applied(event)

        @self.apply.on_click
        async def applied(event) -> None:
            offset = np.asarray(self.offset.value, dtype=float) * 1e-3
            turn = np.asarray(self.turn.value, dtype=float)
            if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(turn))):
                panel.refuse("target ignored: not a finite number")
                return
            submit_target(panel, event, Targets.from_turn(panel.view.grasp_frame, offset, turn), "gui")

        self.on_click(self.snap, cmd.SnapTarget)
        self.on_click(self.home, cmd.HomeTarget)

        @self.on_change(self.steer)
        async def _(event) -> None:
            mode = STEER_CHOICES.get(str(self.steer.value))
            if mode is None or not panel.submit(event, cmd.SetSteer(mode)):  # (the loop ignores a repeat)
                self._show_steer(panel.view)  # refused (a spectator, a hand-made value): back to what is in force

    def set_steering(self, on: bool) -> None:
        super().set_steering(on)
        self.nudges.set_steering(on)

    def _show_steer(self, view: LoopView) -> None:
        shown = {mode: label for label, mode in STEER_CHOICES.items()}.get(steer_of(view))
        if shown is not None and self.steer.value != shown:
            self.panel.show(self.steer, shown)

    def update(self, view: LoopView, shared: Shared) -> None:
        if shared.readout_due and steer_of(view) != self._followed:  # what the loop changed only (see TermsFolder)
            self._followed = steer_of(view)
            self._show_steer(view)
        if view.target_version == self._version:
            return
        self._version = view.target_version
        offset, turn = self._shown(view)
        self.panel.show(self.offset, offset)
        self.panel.show(self.turn, turn)

    @staticmethod
    def _shown(view: LoopView) -> tuple[tuple, tuple]:
        """The boxes' values for the target in force: x_d - x_M(0) [mm] and the turn [deg]."""
        offset, turn = view.settings.targets.as_turn(view.grasp_frame)
        return tuple(float(v) for v in np.round(offset * 1e3, 4)), tuple(float(v) for v in np.round(turn, 4))
