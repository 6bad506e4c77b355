"""How the scene is looked at, coloured and sized: the camera presets, the frames' colours and axes,
the fingers' colours and the force arrows' scale and colours (true and estimated), read by the web
page (app/web/scene.py, app/web/panel/camera.py), the offscreen video (sim/output/video_render.py)
and the Rerun recording (sim/output/rerun.py) alike.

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
# Axes for the 35 mm object, (length, radius) [m]. The true axes reach out of the object and out of
# the fingertips pressing on its faces: its faces are 17.5 mm (x, z) and 10 mm (y) from its centre,
# and the index tip, red as the x axis, covers that axis to some 32 mm (the middle tip, green as y,
# covers y to some 25 mm), so at 38 mm their ends stand some 6 mm clear (and, in the side and top
# presets, still left of the page's panel). The estimate's, thinner, reach past them (it lies on the
# true frame when it is right: its teal ends show); the virtual ones are thinner still (R~ is turned
# from R by the grasp's offset, some 170 degrees about y); the target's shortest.
TRUE_AXES = (0.038, 0.0009)
VIRTUAL_AXES = (0.032, 0.0005)
TARGET_AXES = (0.014, 0.0005)
ESTIMATED_AXES = (0.044, 0.0007)
FINGER_COLORS = ((220, 80, 60), (60, 170, 80), (60, 110, 220))  # index, middle, thumb (RGB)
DETACHED_COLOR = (255, 0, 255)  # a finger that has let go (f_j <= 0)
FORCE_SCALE = 0.02  # m of contact arrow per N of f_j
# A force's arrow is FORCE_SCALE long per N, but never shorter than these (its direction kept): at
# 0.02 m/N a 0.1 N force is 2 mm, under the arrow's own 3-4 mm head, and the squeeze's F_s (some
# 0.6 N at the grasp) is 12 mm from the tip's centre, its head half inside the 10 mm sphere, while F_x
# and F_r are a few mm, wholly inside it: arrows nobody finds. The contact arrows
# start on the fingertip's surface: at least FORCE_MIN_LENGTH, their head and some shaft. The term
# arrows (F_s, F_x, F_r) start at the tip's centre: at least TERM_MIN_LENGTH, out of the sphere by
# that much again. So a short arrow is longer than its force (docs/page.md says so); a force under
# FORCE_ZERO_N is drawn as it is (a finger that has let go still draws nothing).
TIP_RADIUS = 0.010  # m: the fingertips' spheres as the page draws them
FORCE_MIN_LENGTH = 0.006  # m
TERM_MIN_LENGTH = TIP_RADIUS + FORCE_MIN_LENGTH  # m
FORCE_ZERO_N = 1e-3  # N
# The forces observer's estimate (control/force_observer.py) drawn beside the truth: each finger's
# colour this far toward white, the arrow this far beside the true one along the face (so that
# neither hides the other when they agree), at the same FORCE_SCALE.
ESTIMATE_PALENESS = 0.55
ESTIMATED_FORCE_COLORS = tuple(
    tuple(round(c + ESTIMATE_PALENESS * (255 - c)) for c in rgb) for rgb in FINGER_COLORS
)  # index, middle, thumb (RGB)
ESTIMATED_FORCE_BESIDE = 0.0025  # m


def force_arrow_ends(starts, forces, minimum: float = FORCE_MIN_LENGTH, scale: float = FORCE_SCALE) -> np.ndarray:
    """(..., 3) the ends of the arrows from `starts` (..., 3) [m] that draw `forces` (..., 3) [N,
    world]: `scale` m per N, but at least `minimum` long (the direction kept) for a force of
    FORCE_ZERO_N or more; a smaller force as it is."""
    starts, forces = np.asarray(starts, dtype=float), np.asarray(forces, dtype=float)
    vectors = forces * scale
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    short = (np.linalg.norm(forces, axis=-1, keepdims=True) >= FORCE_ZERO_N) & (length < minimum)
    return starts + np.where(short, vectors * (minimum / np.maximum(length, 1e-300)), vectors)


def view_named(name: str) -> str:
    """The preset's own name for `name` (any case; "three-quarter" -> "Three-quarter"), or KeyError."""
    for view in VIEWS:
        if view.lower() == name.strip().lower():
            return view
    raise KeyError(name)
