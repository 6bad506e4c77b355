"""The 3-D scene: hand, fingertips, object, the true and the virtual frame, contacts, the target.

Scene node names other tools rely on: /object_frame (the true object frame x, R),
/virtual_frame (x_M, R~), /target (the transform gizmo for x_d and R~_d).
The gizmo's orientation is the rotation Q of R~_d = Q . R~(0): at Q = I the target is the
grasp-time frame, and turning the gizmo about a world axis turns R~_d about that axis.
"""

from __future__ import annotations

import numpy as np
import viser

from control import Targets
from control.kinematics import FINGER_SLICES, HandKinematics
from control.rotations import matrix_to_quat, quat_to_matrix
from sim.backend import Snapshot

FINGER_COLORS = np.array([[220, 80, 60], [60, 170, 80], [60, 110, 220]], dtype=np.uint8)
DETACHED_COLOR = (255, 0, 255)
TERM_COLORS = np.array([[40, 190, 90], [40, 120, 255], [240, 60, 40]], dtype=np.uint8)  # F_s, F_x, F_r
FORCE_SCALE = 0.02  # m of arrow per N
OBJECT_SIZE = (0.035, 0.020, 0.035)


class HandScene:
    """Creates the scene nodes once; `update` moves them to a snapshot (call inside atomic())."""

    def __init__(self, server: viser.ViserServer, kinematics: HandKinematics, grasp_frame) -> None:
        self.server = server
        self.kinematics = kinematics
        # The three flexion joints of each finger (the links start there).
        self.link_joints = [list(range(sl.stop - 3, sl.stop)) for sl in FINGER_SLICES]
        self.r_virtual0 = grasp_frame[1]
        scene = server.scene
        scene.set_up_direction("+z")
        server.initial_camera.position = (0.10, -0.085, 0.145)
        server.initial_camera.look_at = (0.01, 0.022, 0.075)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        scene.add_grid("/palm", width=0.16, height=0.16, plane="xy", cell_size=0.01, section_size=0.05,
                       position=(0.01, 0.02, 0.0))  # fmt: skip
        self.links = scene.add_line_segments("/hand/links", np.zeros((9, 2, 3)), (140, 150, 175), thickness=0.006)
        self.tips = [
            scene.add_icosphere(f"/hand/tip_{j}", radius=0.010, color=tuple(FINGER_COLORS[j]), opacity=0.55)
            for j in range(3)
        ]
        self.object = scene.add_box("/object", color=(90, 160, 240), dimensions=OBJECT_SIZE, opacity=0.45)
        self.object_frame = scene.add_frame("/object_frame", axes_length=0.03, axes_radius=0.0014,
                                            origin_color=(20, 20, 20))  # fmt: skip
        scene.add_label("/object_frame/label", "true", position=(0.0, 0.0, 0.034))
        self.virtual_frame = scene.add_frame("/virtual_frame", axes_length=0.04, axes_radius=0.0006,
                                             origin_radius=0.0025, origin_color=(255, 0, 255))  # fmt: skip
        scene.add_label("/virtual_frame/label", "virtual", position=(0.0, 0.0, -0.044))
        self.triangle = scene.add_line_segments("/virtual_frame_triangle", np.zeros((3, 2, 3)), (255, 0, 255),
                                                thickness=0.0008)  # fmt: skip
        self.contacts = scene.add_arrows("/contacts", np.zeros((3, 2, 3)), FINGER_COLORS, shaft_radius=0.0009,
                                         head_radius=0.002, head_length=0.004)  # fmt: skip
        self.term_forces = scene.add_arrows("/term_forces", np.zeros((9, 2, 3)), np.repeat(TERM_COLORS, 3, axis=0),
                                            shaft_radius=0.0006, head_radius=0.0014, head_length=0.003,
                                            visible=False)  # fmt: skip
        self.target = scene.add_transform_controls("/target", scale=0.028, line_width=2.0, depth_test=False)
        self.ghost = scene.add_frame("/target/ghost", axes_length=0.04, axes_radius=0.0004, origin_radius=0.0012,
                                     origin_color=(255, 200, 0), wxyz=matrix_to_quat(self.r_virtual0))  # fmt: skip
        self.traces = scene.add_line_segments("/traces", np.zeros((1, 2, 3)), (120, 120, 120), thickness=0.0005,
                                              visible=False)  # fmt: skip

    def set_grasp_frame(self, grasp_frame) -> None:
        self.r_virtual0 = grasp_frame[1]
        self.ghost.wxyz = matrix_to_quat(self.r_virtual0)

    def targets_from_gizmo(self, position, wxyz) -> Targets:
        """x_d and R~_d = Q . R~(0) from a gizmo pose (raises ConfigError if not finite)."""
        q = quat_to_matrix(np.asarray(wxyz, dtype=float))
        return Targets(np.asarray(position, dtype=float), q @ self.r_virtual0)

    def set_target(self, targets: Targets) -> None:
        self.target.position = targets.x_d
        self.target.wxyz = matrix_to_quat(targets.r_d @ self.r_virtual0.T)

    def update(self, snap: Snapshot, show_forces: bool, traces: np.ndarray | None = None) -> None:
        origins = self.kinematics.joint_origins(snap.q)
        segments = np.empty((9, 2, 3))
        for j, joints in enumerate(self.link_joints):
            points = [origins[k] for k in joints] + [snap.x0[j]]
            for s in range(3):
                segments[3 * j + s] = (points[s], points[s + 1])
        self.links.points = segments
        for j, tip in enumerate(self.tips):
            tip.position = snap.x0[j]
        wxyz = matrix_to_quat(snap.R)
        self.object.position, self.object.wxyz = snap.x, wxyz
        self.object_frame.position, self.object_frame.wxyz = snap.x, wxyz
        self.virtual_frame.position = snap.x_m
        self.virtual_frame.wxyz = matrix_to_quat(snap.r_virtual)
        self.triangle.points = np.stack([snap.x0, np.roll(snap.x0, -1, axis=0)], axis=1)
        # The force each fingertip puts on the object: along -n_j, length f_j.
        arrows = np.stack([snap.contact_point, snap.contact_point - snap.contact_normal *
                           (np.maximum(snap.f, 0.0) * FORCE_SCALE + 1e-5)[:, None]], axis=1)  # fmt: skip
        self.contacts.points = arrows
        colors = FINGER_COLORS.copy()
        colors[snap.f <= 0.0] = DETACHED_COLOR
        self.contacts.colors = colors
        if show_forces:
            tips = np.repeat(snap.x0[None], 3, axis=0).reshape(9, 3)
            ends = tips + snap.tip_forces.reshape(9, 3) * FORCE_SCALE
            self.term_forces.points = np.stack([tips, ends], axis=1)
        self.term_forces.visible = show_forces
        if traces is not None and len(traces) > 1:
            self.traces.points = traces
            self.traces.visible = True
