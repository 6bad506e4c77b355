"""The panel on a phone: viser's own mobile layout, made to fit the screen.

Below Mantine's `xs` breakpoint (36em, a 390 px phone) viser 1.1.1 shows the panel as a bottom
sheet (client/src/ControlPanel/BottomPanel.tsx) that its top bar collapses and opens; but the
sheet is a fixed 20em wide at the right, so on a 390 px screen it leaves a strip of scene on its
left and cuts the panel's wide lines (the legend) at the right edge. This style sheet, shown in
every panel, makes the sheet the screen's width, at most SHEET_MAX of its height (the scene keeps
the rest; a tap on the sheet's top bar collapses it to that bar), and lets the legend wrap. It selects the sheet by
its inline style (`max-height: 60%`, `width: 20em`): check those in BottomPanel.tsx when viser
is updated (app/web/viser_private.py names the pinned version).

viser puts its notifications at the top left, 20em wide (client/src/App.tsx, NotificationsPanel):
on a phone they covered the top of the scene, where the phone's first view puts the object. Here
they stand at the bottom of the scene instead, just above the open sheet, the screen's width (the
hand's links and the palm are what they cover there), compact (their title, always "blindgrasp"
for the app's own, not shown), and a finger on one reaches the scene under it (its close button
alone takes touches: with the sheet collapsed they stand mid-screen, where the gizmo often is); and
the first view raises the object a little more (RAISE_DEG), so that a few fit between it and the sheet.
"""

from __future__ import annotations

import numpy as np

from blindgrasp.sim.views import FIRST_VIEW, FOV_DEG, GRASP_CENTRE, VIEWS

PHONE_WIDTH = "36em"  # Mantine's xs breakpoint: viser's mobile layout below it
SHEET_MAX = "45%"  # of the screen's height the open sheet takes at most (viser's: 60%), the scene above it
PORTRAIT = 0.8  # width / height below which the first view is framed for a phone
RAISE_DEG = 14.0  # the grasp is shown this far above the screen's centre (above the open sheet and its notes)

PHONE_CSS = f"""<style>
@media (max-width: {PHONE_WIDTH}) {{
  div.mantine-Paper-root[style*="max-height: 60%"],
  div.mantine-Paper-root[style*="max-height: 60%"] div[style^="width: 20em"] {{ width: 100vw !important; }}
  div.mantine-Paper-root[style*="max-height: 60%"] {{ max-height: {SHEET_MAX} !important; }}
  div.mantine-Paper-root[style*="max-height: 60%"] span[style*="white-space:nowrap"] {{
    white-space: normal !important;
  }}
  div.mantine-Notifications-root {{
    top: auto !important; bottom: calc({SHEET_MAX} + 0.5em) !important;
    left: 0.5em !important; right: 0.5em !important; width: auto !important; max-width: none !important;
  }}
  div.mantine-Notifications-root .mantine-Notification-root {{
    padding-top: 0.3em; padding-bottom: 0.3em; pointer-events: none !important;
  }}
  div.mantine-Notifications-root .mantine-Notification-closeButton {{ pointer-events: auto !important; }}
  div.mantine-Notifications-root .mantine-Notification-title {{ display: none; }}
  div.mantine-Notifications-root .mantine-Notification-description {{ font-size: 0.8em; line-height: 1.3; }}
}}
</style>"""


def add_phone_style(gui) -> None:
    """The style sheet above, as an (invisible) element of this viewer's panel."""
    gui.add_html(PHONE_CSS)


def phone_view(aspect: float) -> tuple[np.ndarray, np.ndarray]:
    """The first view (position, look_at) for a portrait screen of `aspect` (width / height): as
    far back as the narrower horizontal field needs to show the hand and the object whole, and
    turned down by RAISE_DEG so they sit in the screen's upper part, above the open sheet."""
    offset = VIEWS[FIRST_VIEW]
    half_v = np.radians(FOV_DEG / 2)
    half_h = np.arctan(np.tan(half_v) * aspect)
    scale = float(np.clip(np.tan(half_v) / np.tan(half_h), 1.0, 3.0))
    eye_offset = offset * scale
    forward = -eye_offset / np.linalg.norm(eye_offset)
    up = np.array([0.0, 0.0, 1.0]) - forward[2] * forward
    up /= np.linalg.norm(up)
    look_at = GRASP_CENTRE - up * np.linalg.norm(eye_offset) * np.tan(np.radians(RAISE_DEG))
    return GRASP_CENTRE + eye_offset, look_at


def frame_for_phone(client) -> None:
    """Whenever this viewer's page turns portrait (a phone, or a window made narrow), its camera is
    put at phone_view once (the viewer moves it freely after)."""
    portrait = False

    @client.camera.on_update
    async def _(camera) -> None:
        nonlocal portrait
        height, width = camera.image_height, camera.image_width
        now = height > 0 and width / height < PORTRAIT
        if now and not portrait:
            position, look_at = phone_view(width / height)
            camera.up_direction = (0.0, 0.0, 1.0)
            camera.position = tuple(position)
            camera.look_at = tuple(look_at)
        portrait = now
