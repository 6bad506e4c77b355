"""The Camera folder: views that frame the grasp (front, top, side) and one that follows the object.

Each viewer's own camera: choosing a view changes nobody else's (spectators may too).
"""

from __future__ import annotations

import numpy as np
import viser

from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.scene import FIRST_VIEW, GRASP_CENTRE, RING_SENSITIVITY, RING_SNAPS, VIEWS


def set_view(camera, look_at: np.ndarray, offset: np.ndarray) -> None:
    """Look at `look_at` from `look_at + offset`, z up. The position first: viser's position
    setter carries the look-at point along with it (set second, it undid the look-at: the first
    click of a view used to show the wrong place, the second the right one)."""
    camera.up_direction = (0.0, 0.0, 1.0)
    camera.position = tuple(look_at + offset)
    camera.look_at = tuple(look_at)


class CameraFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Camera"):
            row = {name: gui.add_button(name, icon=viser.Icon.CAMERA) for name in VIEWS}
            self.follow = gui.add_checkbox("Follow the object", False, hint="keep the true object in the middle")
            self.gizmo_size = gui.add_slider(
                "Gizmo size", min=0.3, max=1.5, step=0.1, initial_value=1.0, hint="the target gizmo's size (yours)"
            )
            self.hide_gizmo = gui.add_checkbox(
                "Hide gizmo", False, hint="draw the target frame without the gizmo's handles (yours alone)"
            )
            self.ring_sensitivity = gui.add_slider(
                "Ring sensitivity",
                min=0.05,
                max=1.0,
                step=0.05,
                initial_value=RING_SENSITIVITY,
                hint="a ring drag turns the target by this fraction of the turn the gizmo shows (1: as drawn)",
            )
            self.ring_snap = gui.add_dropdown(
                "Ring snap", tuple(RING_SNAPS), initial_value="off", hint="round a ring drag's turn to 1 or 5 deg"
            )

        async def shaped(event) -> None:
            if event.client is not None and event.client.client_id == self.panel.client.client_id:
                self.panel.shape_gizmo(self.gizmo_size.value, self.hide_gizmo.value)

        self.gizmo_size.on_update(shaped)
        self.hide_gizmo.on_update(shaped)

        async def ringed(event) -> None:
            if event.client is not None and event.client.client_id == self.panel.client.client_id:
                value = float(self.ring_sensitivity.value)
                sensitivity = min(max(value, 0.05), 1.0) if np.isfinite(value) else RING_SENSITIVITY
                self.panel.ring = (sensitivity, RING_SNAPS.get(str(self.ring_snap.value), 0.0))

        self.ring_sensitivity.on_update(ringed)
        self.ring_snap.on_update(ringed)
        for name, button in row.items():
            button.on_click(self._view(name))
        self._offset = VIEWS[FIRST_VIEW]
        self.preset = FIRST_VIEW  # the last preset chosen (the video download's camera)

    def _view(self, name: str):
        async def callback(event) -> None:
            if event.client is not None and event.client.client_id == self.panel.client.client_id:
                self._offset, self.preset = VIEWS[name], name
                centre = self.panel.view.snapshot.x if self.follow.value else GRASP_CENTRE
                set_view(self.panel.client.camera, centre, VIEWS[name])

        return callback

    def update(self, view: LoopView, shared: Shared) -> None:
        if self.follow.value:
            camera = self.panel.client.camera
            try:  # keep the viewer's own angle and distance, move what it looks at
                offset = np.asarray(camera.position) - np.asarray(camera.look_at)
            except AssertionError:  # the browser has not reported its camera yet
                offset = self._offset
            target = view.snapshot.x
            if np.linalg.norm(np.asarray(camera.look_at) - target) > 2e-4:
                camera.position = tuple(target + offset)
                camera.look_at = tuple(target)
