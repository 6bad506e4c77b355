"""The mismatch the app exists to show: where the true object is against the virtual frame.

|x - x_M|                       the true object centre against the virtual position (17)
angle((R R(0)^T) (R~ R~(0)^T)^T)  how far the true object has turned against the virtual
                                frame since the grasp (their fixed offset at t = 0 removed)
"""

from __future__ import annotations

import numpy as np

from blindgrasp.control.rotations import rotation_angle_deg


def mismatch_position(x: np.ndarray, x_m: np.ndarray) -> np.ndarray | float:
    """|x - x_M| [m] of one sample (3,) or many (n, 3)."""
    d = np.linalg.norm(np.asarray(x) - np.asarray(x_m), axis=-1)
    return float(d) if d.ndim == 0 else d


def mismatch_angle_deg(R, R0, r_virtual, r_virtual0) -> np.ndarray | float:
    """The true-vs-virtual angle [deg] of one sample ((3, 3) arrays) or many ((n, 3, 3), the
    references one (3, 3) or one per sample), relative to the grasp-time offset between the two
    frames (R0, r_virtual0 at t = 0)."""
    true_turn = np.asarray(R) @ np.swapaxes(R0, -1, -2)
    virtual_turn = np.asarray(r_virtual) @ np.swapaxes(r_virtual0, -1, -2)
    return rotation_angle_deg(true_turn @ np.swapaxes(virtual_turn, -1, -2))
