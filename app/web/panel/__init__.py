"""One viewer's panel: folders of controls and read-outs, built when the viewer connects.

Every viewer gets its own (client-scoped) GUI and its own /target gizmo: a spectator's are
shown disabled, a refused edit is answered on that viewer's page alone, and the simulation
thread's published `LoopView` is all the panel ever reads. Each folder is a small module that
builds its widgets and wires their callbacks next to them; callbacks are `async def` (viser
runs those in order on its event loop) and only submit commands.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import viser

from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web import viser_private
from blindgrasp.app.web.scene import RING_SENSITIVITY, add_target_gizmo, gizmo_look, gizmo_pose

if TYPE_CHECKING:
    from blindgrasp.app.web.panel.host import Host


@dataclass(frozen=True)
class Shared:
    """What every panel shows alike, computed once per publish (not once per viewer)."""

    view: LoopView
    status: str  # markdown of the status line
    mismatch: str  # markdown of the mismatch read-out
    plots: dict | None  # plot name -> uPlot data, when due
    readout_due: bool
    headline: str = ""  # markdown of the object's error while the set-points steer the object


class Folder:
    """A folder of the panel: builds its widgets, wires their callbacks, updates its read-outs."""

    def __init__(self, panel: Panel) -> None:
        self.panel = panel
        self.gui = panel.gui
        self.controls: list = []  # the handles a spectator sees disabled

    def on_click(self, button, command) -> None:
        """Clicking `button` submits command() on this viewer's behalf (if it steers)."""

        async def clicked(event) -> None:
            self.panel.submit(event, command())

        button.on_click(clicked)

    def on_change(self, handle):
        """Decorator: `handle.on_update(callback)` for a viewer's edits only. viser runs on_update
        for the server's own writes too (panel.show, a value put back), with no client; answered
        as input, such a write was refused and a value put back from a view that could be older
        than the viewer's click, which the click after it then no longer changed (a lost click)."""

        def register(callback):
            async def edited(event) -> None:
                if event.client is None and event.client_id is None:  # our own write, not input
                    return
                await callback(event)

            handle.on_update(edited)
            return callback

        return register

    def steerable(self, *handles):
        """Register controls that only steering viewers may use (a spectator's are disabled at once)."""
        self.controls.extend(handles)
        if not self.panel.steering:
            for handle in handles:
                handle.disabled = True
        return handles[0] if len(handles) == 1 else handles

    def update(self, view: LoopView, shared: Shared) -> None:
        """Read-outs from the published view (on the event loop, with each frame drawn)."""

    def set_steering(self, on: bool) -> None:
        for handle in self.controls:
            handle.disabled = not on


class Panel:
    """The GUI and the target gizmo of one viewer."""

    def __init__(self, app: Host, client: viser.ClientHandle) -> None:
        from blindgrasp.app.web.panel import (
            camera,
            downloads,
            gains,
            history,
            keep,
            keys,
            lesson,
            phone,
            plots,
            presenter,
            push,
            readouts,
            scenario,
            simulation,
            study,
            target,
            terms,
        )

        self.app, self.client, self.gui = app, client, client.gui
        self.view = app.loop.view  # the newest view drawn for this viewer (written and read on the event loop)
        self.steering = app.access.can_steer(client.client_id)
        self.gui.configure_theme(control_width="large")
        self.dragging = False
        self._released = None  # (targets, when) of a drag just ended, until a view holds them
        self._notes: dict[str, tuple[float, object]] = {}  # text -> (when, notification): repeats merge
        phone.add_phone_style(self.gui)
        phone.frame_for_phone(client)
        self.folders: list[Folder] = [readouts.StatusLine(self), readouts.Legend(self)]
        # The Presenter folder above the tabs; with a lesson open, in the Lesson tab under the lesson
        # instead: above the tabs it pushed the chapter's question below the fold (at 900 px).
        hall = () if app.access.everyone_steers else (presenter.PresenterFolder,)
        if app.lesson.lesson is None:
            self.folders += [make(self) for make in hall]
        # Tabs, each a short page (viser's tab group): the order is the panel's build order, and the
        # Export folder's last button stays the last element built (app/tools/viser_client.py waits for it).
        tabs = self.gui.add_tab_group()
        pages = (
            (
                "Steer",
                viser.Icon.STEERING_WHEEL,
                (simulation.SimulationFolder, target.TargetFolder, push.PushFolder, keys.KeysHelp, keep.KeepFolder),
            ),
            ("Time", viser.Icon.CLOCK, (history.TimeFolder,)),
            ("Explain", viser.Icon.CHART_LINE, (readouts.MismatchFolder, plots.PlotsFolder)),
            ("Study", viser.Icon.TABLE, (study.StudyFolder,)),
            (
                "Setup",
                viser.Icon.SETTINGS,
                (
                    gains.GainsFolder,
                    terms.TermsFolder,
                    scenario.ScenarioFolder,
                    camera.CameraFolder,
                    downloads.ExportFolder,
                ),
            ),
        )
        # The Lesson tab: the first (the page opens on it) while a lesson is open, the Presenter
        # folder under the lesson, else after Steer.
        teaching = app.lesson.lesson is not None
        teach = ("Lesson", viser.Icon.SCHOOL, (lesson.LessonFolder, *(hall if teaching else ())))
        pages = (teach, *pages) if teaching else (pages[0], teach, *pages[1:])
        for title, icon, folders in pages:
            with tabs.add_tab(title, icon):
                self.folders += [make(self) for make in folders]
        self._target_version = self.view.target_version
        self.gizmo = None
        self._make_gizmo()

    gizmo_shape = (1.0, False)  # this viewer's gizmo: its size (times GIZMO_SCALE), its handles hidden
    ring = (RING_SENSITIVITY, 0.0)  # this viewer's ring drags: their sensitivity, their snap [deg] (0: none)
    ring_start = None  # the gizmo's turn Q when this viewer's drag began (the ring's turn is scaled from it)

    def shape_gizmo(self, size: float, hidden: bool) -> None:
        """This viewer's gizmo at `size` times GIZMO_SCALE, its handles hidden or not (the Camera
        folder's "Gizmo size" and "Hide gizmo"); the target frame under it stays."""
        self.gizmo_shape = (float(size), bool(hidden))
        if self.gizmo is not None:
            for key, value in gizmo_look(self.steering, *self.gizmo_shape).items():
                if getattr(self.gizmo, key) != value:
                    setattr(self.gizmo, key, value)

    # -- steering --------------------------------------------------------------------------------
    def show(self, handle, value) -> None:
        """Put `value` in a control the viewer can edit, as the published view has it. Called on
        viser's event loop (the panel's update and its callbacks run there), where viser's "store a
        viewer's change, then run its callback" is one step that no write of ours falls into."""
        if handle.value != value:
            handle.value = value

    def allowed(self, event) -> bool:
        """Whether this event may act: it is this viewer's and the viewer steers (its message
        budget is kept where viser reads its socket: app/web/access.py)."""
        client_id = getattr(event, "client_id", None)
        if client_id is None and getattr(event, "client", None) is not None:
            client_id = event.client.client_id
        return client_id == self.client.client_id and self.app.access.can_steer(client_id)

    def submit(self, event, command) -> bool:
        """Submit a command on this viewer's behalf; False (and nothing sent) if it may not steer."""
        if not self.allowed(event):
            return False
        self.app.loop.submit(command)
        return True

    NOTE_S = 5.0  # s a notification stays; the same text again within it is not shown twice

    def refuse(self, text: str) -> None:
        """Tell this viewer alone why its input changed nothing."""
        self.notify(text, color="yellow")

    def notify(self, text: str, color: str | None = None) -> None:
        """A notification to this viewer; a repeat of one still shown merges into it (a drag past
        the clamp sends the same refusal many times a second)."""
        now = time.monotonic()
        self._notes = {t: (w, n) for t, (w, n) in self._notes.items() if now - w < self.NOTE_S}
        if text in self._notes:  # still on the page: at most one per NOTE_S
            return
        note = self.client.add_notification("blindgrasp", text, color=color, auto_close_seconds=self.NOTE_S)
        self._notes[text] = (now, note)

    def set_steering(self, on: bool) -> None:
        """Steer or watch from now on; the gizmo is made again (enabled or not) at the target in
        force, so a drag under way when the controls are taken back ends there."""
        self.steering = on
        self.dragging = False
        for folder in self.folders:
            folder.set_steering(on)
        self._make_gizmo()

    # -- the gizmo ---------------------------------------------------------------------------------
    def _make_gizmo(self) -> None:
        if self.gizmo is not None:
            self.gizmo.remove()
        view = self.view
        self.gizmo = add_target_gizmo(
            self.client, view.grasp_frame[1], view.settings.targets, self.steering, *self.gizmo_shape
        )
        from blindgrasp.app.web.panel.target import wire_gizmo

        wire_gizmo(self, self.gizmo)

    RELEASE_S = 1.0  # s after a drag's end that the gizmo waits for a view holding its last pose

    def release(self, targets) -> None:
        """The drag ended on `targets` (submitted): the gizmo follows the published target again
        from the first view that holds them (the views before are older than the drag's end)."""
        self._released = (targets, time.monotonic())
        self.dragging = False

    def show_target(self, view: LoopView) -> None:
        """Move this viewer's gizmo to the target in force (not while this viewer drags it). On
        viser's event loop, as every write: there viser writes a viewer's move into the handle and
        runs its callback in one step, and no put-back falls in between."""
        if self.gone or self.dragging:
            return
        if self._released is not None:
            targets, when = self._released
            now = view.settings.targets
            taken = np.allclose(now.x_d, targets.x_d, atol=1e-12) and np.allclose(now.r_d, targets.r_d, atol=1e-12)
            if not taken and time.monotonic() - when < self.RELEASE_S:
                return
            self._released = None
        position, wxyz = gizmo_pose(view.settings.targets, view.grasp_frame[1])
        # The handle holds what the viewer last sent. A refused pose of the wrong length cannot be
        # assigned over (viser compares the new pose with it): the gizmo is made again instead.
        now_p, now_q = np.shape(self.gizmo.position), np.shape(self.gizmo.wxyz)
        if now_p != position.shape or now_q != wxyz.shape:
            self._make_gizmo()
        elif not (np.allclose(self.gizmo.position, position, atol=1e-12) and np.allclose(self.gizmo.wxyz, wxyz)):
            self.gizmo.position, self.gizmo.wxyz = position, wxyz

    # -- read-outs (the event loop, with each frame) ---------------------------------------------------
    @property
    def gone(self) -> bool:
        """The viewer has left (its connection is closed): nothing more is sent to it."""
        return viser_private.client_gone(self.client)

    @property
    def wants_plots(self) -> bool:
        """This viewer's Plots folder is live (the drawing thread asks: plots cost bandwidth)."""
        return any(getattr(f, "wants_plots", False) for f in self.folders)

    def update(self, shared: Shared) -> None:
        if self.gone:
            return
        view = self.view = shared.view
        if view.target_version != self._target_version:
            self._target_version = view.target_version
            self.show_target(view)
        for folder in self.folders:
            folder.update(view, shared)
