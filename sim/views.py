"""How the scene is looked at and coloured: the camera presets and the frames' colours, read by the
web page (app/web/scene.py, app/web/panel/camera.py) and the offscreen video (sim/output/video.py) alike.

A view is an offset from what the camera looks at (GRASP_CENTRE, or the object when following),
z up, with a vertical field of view of FOV_DEG.
"""

from __future__ import annotations

import numpy as np

GRASP_CENTRE = np.array([0.006, 0.025, 0.086])  # m: between the fingertips at the paper's posture
# Camera offsets from what it looks at: the grasp fills the view, and at an 800-pixel-high page
# a pixel is about 0.15 mm at the object (a 60-pixel drag of the gizmo: about 9 mm).
VIEWS = {
    "Front": np.array([0.0, -0.14, 0.03]),  # from -y, the thumb's side
    "Side": np.array([0.14, 0.0, 0.03]),  # from +x, the index finger's side
    "Top": np.array([0.0, -0.01, 0.14]),
    "Three-quarter": np.array([0.08, -0.09, 0.07]),  # the first view
}
FIRST_VIEW = "Three-quarter"
FOV_DEG = 45.0
# One colour per frame, the same in the scene (origin, axes or label's neighbour), the legend, the
# read-outs, the plots and the video. The true frame keeps red-green-blue axes (x, y, z) with a black origin.
FRAME_COLORS = {"true": (20, 20, 20), "virtual": (214, 0, 214), "target": (240, 150, 0), "estimated": (0, 160, 160)}


def view_named(name: str) -> str:
    """The preset's own name for `name` (any case; "three-quarter" -> "Three-quarter"), or KeyError."""
    for view in VIEWS:
        if view.lower() == name.strip().lower():
            return view
    raise KeyError(name)
