"""The 3-D scene: hand, fingertips, object, the true and the virtual frame, contacts, the target.

Scene node names other tools rely on: /object_frame (the true object frame x, R),
/virtual_frame (x_M, R~), /estimated_frame (the blind observer's x_est, R_est; hidden while it has
none), /object/roll (each contact point's move over its face since the grasp), /contacts (each
fingertip's true normal force on the object), /contacts_estimated (the forces observer's estimate
of each fingertip's whole contact force, paler, beside it; hidden while it has none), /target (the
transform gizmo for x_d and R~_d), /push (the gizmo that pushes the object), /push_arrow (the
push on the object, its label the force in N); a second model drawn as a ghost has the same
nodes under its prefix (/paper/object_frame, ...).
The gizmo's orientation is the rotation Q of R~_d = Q . R~(0): at Q = I the target is the
grasp-time frame, and turning the gizmo about a world axis turns R~_d about that axis.

Everything is server-scoped (every viewer sees the same scene) except the gizmo: each viewer
gets its own /target (disabled for a spectator), so that a pose the app refuses never reaches
the other viewers, and the app alone decides what every gizmo shows.
"""

from __future__ import annotations

import numpy as np
import viser

from blindgrasp.app.web import viser_private
from blindgrasp.control import Targets
from blindgrasp.control.kinematics import FINGER_SLICES, NQ, HandKinematics, tip_poses
from blindgrasp.control.rotations import exp3, log3, matrix_to_quat, quat_to_matrix
from blindgrasp.sim.backends.fingertip import FACE_AXIS, FACE_SIGN, TANGENTS
from blindgrasp.sim.backends.snapshot import Snapshot
from blindgrasp.sim.explain import object_goal_of, roll_since, roll_vectors, tips_in_object
from blindgrasp.sim.views import (  # noqa: F401 (their home)
    DETACHED_COLOR,
    ESTIMATED_AXES,
    ESTIMATED_FORCE_BESIDE,
    ESTIMATED_FORCE_COLORS,
    FIRST_VIEW,
    FORCE_MIN_LENGTH,
    FORCE_SCALE,
    FOV_DEG,
    FRAME_COLORS,
    GRASP_CENTRE,
    TARGET_AXES,
    TERM_MIN_LENGTH,
    TIP_RADIUS,
    TRUE_AXES,
    VIEWS,
    VIRTUAL_AXES,
    force_arrow_ends,
)
from blindgrasp.sim.views import FINGER_COLORS as FINGER_RGB

ROLL_SCALE = 3.0  # the face arrows are drawn three times the contact point's move (a few mm on a 35 mm object)
ROLL_LIFT = 0.0006  # m: the arrows stand this far off the face, so the box's surface does not hide them
MAGNIFY = 10.0  # "Magnify mismatch x10": the virtual frame drawn turned by ten times its turn from the true one
# Labels a little above (true, then the estimate, which sits on it when it is right) or below
# (virtual) their frame's origin, the ghost's a further step out, so that no two overlap. "Above"
# is along LABEL_UP, world (0, 1, 1) / sqrt(2) scaled to the step: up on the screen in every camera
# preset (z is up in the front, side and three-quarter views; y in the top view, which looks down z).
LABEL_UP = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
LABEL_STEPS = {
    "true": 0.003,
    "estimated": 0.006,
    "true (paper)": 0.009,
    "estimated (paper)": 0.012,
    "virtual": -0.003,
    "virtual (paper)": -0.007,
}  # m along LABEL_UP (the up component: the step's z in a side view, its y seen from the top)
LABEL_OFFSETS = {text: LABEL_UP * np.sqrt(2.0) * step for text, step in LABEL_STEPS.items()}  # m, world
LABEL_ANCHORS = {
    "true": "bottom-left",
    "virtual": "top-left",
    "true (paper)": "bottom-left",
    "virtual (paper)": "top-left",
    "estimated": "bottom-left",
    "estimated (paper)": "bottom-left",
}
FINGER_COLORS = np.array(FINGER_RGB, dtype=np.uint8)
TERM_COLORS = np.array([[40, 190, 90], [40, 120, 255], [240, 60, 40]], dtype=np.uint8)  # F_s, F_x, F_r
PUSH_SCALE = 0.05  # m of push arrow per N: a 0.3 N tap draws 15 mm (the object is 35 mm)
PUSH_COLOR = (250, 120, 0)
OBJECT_SIZE = (0.035, 0.020, 0.035)
GOAL_AXES = (1.3 * TRUE_AXES[0], 0.0006)  # the object's set-point frame (steering the object) [m]
GIZMO_SCALE = 0.03  # m: the handles' arrows reach past the 35 mm object's faces, so they stand clear of it


def axis_segments(length: float) -> np.ndarray:
    """(3, 2, 3) line segments of a frame's x, y, z axes from its origin."""
    return np.stack([np.zeros((3, 3)), np.eye(3) * length], axis=1)


def add_mono_frame(scene, name: str, color, axes: tuple[float, float], **kwargs):
    """A frame drawn in one colour: an origin sphere and its axes as lines (name/axes)."""
    frame = scene.add_frame(name, show_axes=False, **kwargs)
    scene.add_frame(
        f"{name}/origin", axes_length=1e-6, axes_radius=1e-7, origin_radius=2.2 * axes[1] + 0.0008, origin_color=color
    )
    scene.add_line_segments(f"{name}/axes", axis_segments(axes[0]), color, thickness=axes[1])
    return frame


def load_kernels(kinematics: HandKinematics) -> None:
    """Load the compiled functions that the scene and the gizmos call, for the argument types they
    pass (compiling them on a cold cache), before anything is drawn. They run on viser's event
    loop, where a compile takes seconds (more on a loaded machine) and holds up every viewer's
    websocket handshake, past websockets' 10 s limit: seen, a test's viewer refused so."""
    tip_poses(np.zeros((2, NQ)), *kinematics.chain[:6])
    exp3(log3(np.eye(3)))
    quat_to_matrix(np.array([1.0, 0.0, 0.0, 0.0]))


def magnified(R, R0, r_virtual, r_virtual0, factor: float = MAGNIFY) -> np.ndarray:
    """The virtual frame turned away from the true one by `factor` times their relative turn
    Delta = (R~ R~(0)^T)(R R(0)^T)^T (the turn the mismatch angle measures): Delta^factor R R(0)^T R~(0)."""
    true_turn = R @ R0.T
    delta = (r_virtual @ r_virtual0.T) @ true_turn.T
    return exp3(factor * log3(delta)) @ true_turn @ r_virtual0


def gizmo_pose(targets: Targets, r_virtual0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, wxyz) of the gizmo that stands for these targets: x_d and Q = R~_d R~(0)^T."""
    return np.asarray(targets.x_d, dtype=float), matrix_to_quat(targets.r_d @ r_virtual0.T)


RING_SENSITIVITY = 0.25  # a ring drag turns R~_d by this fraction of the turn the gizmo shows (a viewer's own)
RING_SNAPS = {"off": 0.0, "1 deg": 1.0, "5 deg": 5.0}  # a ring drag's turn rounded to this step


def scaled_turn(q: np.ndarray, q_start: np.ndarray, sensitivity: float, snap_deg: float = 0.0) -> np.ndarray:
    """The gizmo's orientation Q of a ring drag that began at Q_start, as the target takes it: the
    turn Q Q_start^T scaled by `sensitivity` (about the same axis), its angle rounded to `snap_deg`
    (0: not), then applied to Q_start. With the gizmo's rings a 1-degree turn is a few pixels
    (a ring's radius is 0.65 of the gizmo's scale, some 130 px at the first view); at 0.25 it is ~9."""
    w = log3(np.asarray(q, dtype=float) @ np.asarray(q_start, dtype=float).T) * float(sensitivity)
    angle = float(np.degrees(np.linalg.norm(w)))
    if snap_deg > 0.0 and angle > 0.0:
        w = w * (round(angle / snap_deg) * snap_deg / angle)
    return exp3(w) @ q_start


def targets_from_gizmo(position, wxyz, r_virtual0: np.ndarray) -> Targets:
    """x_d and R~_d = Q . R~(0) from a gizmo pose (ConfigError if not finite or not a rotation)."""
    q = quat_to_matrix(np.asarray(wxyz, dtype=float))
    return Targets(np.asarray(position, dtype=float), q @ r_virtual0)


class HandScene:
    """Creates the nodes of one model once; `update` moves them to a snapshot (inside atomic()).

    prefix: "" for the primary model, "/paper" for a ghost drawn beside it (translucent).
    target_frame: also draw the target as a plain frame /target (the HTML replay has no gizmo).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        kinematics: HandKinematics,
        grasp_frame,
        prefix: str = "",
        ghost: bool = False,
        target_frame: bool = False,
    ) -> None:
        self.server = server
        self.prefix = prefix
        self.kinematics = kinematics
        self.link_joints = [list(range(sl.stop - 3, sl.stop)) for sl in FINGER_SLICES]  # the three flexion joints
        self.r_virtual0 = grasp_frame[1]
        scene = server.scene
        p = prefix
        self.palm = None
        if not prefix:
            scene.set_up_direction("+z")
            self.palm = scene.add_grid(
                "/palm",
                width=0.16,
                height=0.16,
                plane="xy",
                cell_size=0.01,
                section_size=0.05,
                position=(0.01, 0.02, 0.0),
            )
        link_color = (200, 150, 90) if ghost else (140, 150, 175)
        self.links = scene.add_line_segments(
            f"{p}/hand/links", np.zeros((9, 2, 3)), link_color, thickness=0.003 if ghost else 0.006
        )
        # The ghost's tips as wireframes: two translucent spheres over a translucent box render
        # with patchy artefacts (the draw order of transparent surfaces in WebGL).
        self.tips = [
            scene.add_icosphere(
                f"{p}/hand/tip_{j}", radius=TIP_RADIUS, color=tuple(FINGER_COLORS[j]), subdivisions=2, wireframe=True
            )
            if ghost
            else scene.add_icosphere(
                f"{p}/hand/tip_{j}", radius=TIP_RADIUS, color=tuple(FINGER_COLORS[j]), opacity=0.55
            )
            for j in range(3)
        ]
        self.object = scene.add_box(
            f"{p}/object",
            color=(240, 170, 80) if ghost else (90, 160, 240),
            dimensions=OBJECT_SIZE,
            opacity=0.25 if ghost else 0.45,
        )
        length, radius = TRUE_AXES
        self.object_frame = scene.add_frame(
            f"{p}/object_frame",
            axes_length=length * (0.8 if ghost else 1.0),
            axes_radius=radius * (0.6 if ghost else 1.0),
            origin_radius=2 * radius,
            origin_color=FRAME_COLORS["true"],
        )
        self.virtual_frame = add_mono_frame(scene, f"{p}/virtual_frame", FRAME_COLORS["virtual"], VIRTUAL_AXES)
        self.estimated_frame = add_mono_frame(
            scene, f"{p}/estimated_frame", FRAME_COLORS["estimated"], ESTIMATED_AXES, visible=False
        )
        self.labels = {}
        for node, text in (("object_frame", "true"), ("virtual_frame", "virtual"), ("estimated_frame", "estimated")):
            text += " (paper)" if ghost else ""
            self.labels[text] = scene.add_label(
                f"{p}/{node}/label", text, anchor=LABEL_ANCHORS[text], font_screen_scale=0.9
            )
        # The fingertip triangle the virtual frame is built from: pale, thin, behind the frame's own lines.
        self.triangle = scene.add_line_segments(
            f"{p}/virtual_frame_triangle", np.zeros((3, 2, 3)), (235, 170, 235), thickness=0.0004
        )
        self.magnify = False
        # While the set-points steer the object: where the object is asked to be (x_obj_d, R_obj_d of
        # sim/explain.py), in the target's colour with the true frame's axes, so that the object's
        # arrival shows as its frame meeting this one (server-scoped: clear of each viewer's gizmo);
        # its axes thinner than the true ones and longer, so that their amber ends show past them.
        self.steer_object = False
        self.object_goal = add_mono_frame(scene, f"{p}/object_goal", FRAME_COLORS["target"], GOAL_AXES, visible=False)
        # Each contact point's move over its face since the grasp (x ROLL_SCALE), in the object's frame.
        self.roll = scene.add_arrows(
            f"{p}/object/roll",
            np.zeros((3, 2, 3)),
            FINGER_COLORS,
            shaft_radius=0.0007,
            head_radius=0.0018,
            head_length=0.003,
            visible=False,
        )
        self.contacts = scene.add_arrows(
            f"{p}/contacts",
            np.zeros((3, 2, 3)),
            FINGER_COLORS,
            shaft_radius=0.0009,
            head_radius=0.002,
            head_length=0.004,
        )
        self.felt = scene.add_arrows(
            f"{p}/contacts_estimated",
            np.zeros((3, 2, 3)),
            np.array(ESTIMATED_FORCE_COLORS, dtype=np.uint8),
            shaft_radius=0.0007,
            head_radius=0.0016,
            head_length=0.0035,
            visible=False,
        )
        self.term_forces = scene.add_arrows(
            f"{p}/term_forces",
            np.zeros((9, 2, 3)),
            np.repeat(TERM_COLORS, 3, axis=0),
            shaft_radius=0.0006,
            head_radius=0.0014,
            head_length=0.003,
            visible=False,
        )
        self.traces = scene.add_line_segments(
            f"{p}/traces", np.zeros((1, 2, 3)), (120, 120, 120), thickness=0.0005, visible=False
        )
        # Contact trails: where each finger touched over the last seconds, drawn on the object (in its
        # frame: the trail rides with it) and on the fingertip (in its link's frame).
        self.trails_object = [
            scene.add_line_segments(
                f"{p}/object/trail_{j}", np.zeros((1, 2, 3)), tuple(FINGER_COLORS[j]), thickness=0.0015, visible=False
            )
            for j in range(3)
        ]
        self.trails_tip = [
            scene.add_line_segments(
                f"{p}/hand/tip_{j}/trail", np.zeros((1, 2, 3)), (30, 30, 30), thickness=0.0015, visible=False
            )
            for j in range(3)
        ]
        # The push on the object (sim/backends/push.py): an arrow from its centre, the force in N beside it.
        self.push_arrow = scene.add_arrows(
            f"{p}/push_arrow",
            np.zeros((1, 2, 3)),
            PUSH_COLOR,
            shaft_radius=0.0012,
            head_radius=0.003,
            head_length=0.005,
            visible=False,
        )
        self.push_tip = scene.add_frame(f"{p}/push_arrow/tip", show_axes=False, visible=False)
        self.push_label = scene.add_label(f"{p}/push_arrow/tip/label", "", font_screen_scale=0.9)
        self.target = None
        if target_frame:
            self.target = scene.add_frame(f"{p}/target", show_axes=False)
            add_mono_frame(
                scene, f"{p}/target/ghost", FRAME_COLORS["target"], TARGET_AXES, wxyz=matrix_to_quat(self.r_virtual0)
            )

        self._nodes = [
            self.links,
            *self.tips,
            self.object,
            self.object_frame,
            self.virtual_frame,
            self.estimated_frame,
            self.object_goal,
            self.roll,
            self.triangle,
            self.contacts,
            self.felt,
            self.term_forces,
            self.traces,
            *self.trails_object,
            self.push_arrow,
        ]
        self._nodes += [self.target] if self.target else []
        self._nodes += [self.palm] if self.palm is not None else []  # (the labels go with their frames)

    def remove(self) -> None:
        """Take this model's nodes out of the scene (the model is no longer run)."""
        for handle in self._nodes:
            if not viser_private.removed(handle):
                handle.remove()

    def update(
        self,
        snap: Snapshot,
        show_forces: bool = False,
        traces: np.ndarray | None = None,
        reference: Snapshot | None = None,
    ) -> None:
        """reference: the sample the mismatch is measured from (t = 0); with `magnify` on, the
        virtual frame is drawn turned by MAGNIFY times its turn away from the true frame."""
        origins = self.kinematics.joint_origins(snap.q)
        segments = np.empty((9, 2, 3))
        for j, joints in enumerate(self.link_joints):
            points = [origins[k] for k in joints] + [snap.x0[j]]
            for s in range(3):
                segments[3 * j + s] = (points[s], points[s + 1])
        self.links.points = segments
        tip_rotations = tip_poses(snap.q[None], *self.kinematics.chain[:6])[0][0]
        for j, tip in enumerate(self.tips):
            tip.position = snap.x0[j]
            tip.wxyz = matrix_to_quat(tip_rotations[j])  # the trail on it turns with it
        wxyz = matrix_to_quat(snap.R)
        self.object.position, self.object.wxyz = snap.x, wxyz
        self.object_frame.position, self.object_frame.wxyz = snap.x, wxyz
        self.virtual_frame.position = snap.x_m
        r_virtual = snap.r_virtual
        if self.magnify and reference is not None:
            r_virtual = magnified(snap.R, reference.R, snap.r_virtual, reference.r_virtual)
        self.virtual_frame.wxyz = matrix_to_quat(r_virtual)
        estimate = estimate_of(snap)
        if estimate is not None:
            self.estimated_frame.position, self.estimated_frame.wxyz = estimate[0], matrix_to_quat(estimate[1])
        if self.estimated_frame.visible != (estimate is not None):  # no estimate: hidden, never drawn wrong
            self.estimated_frame.visible = estimate is not None
        rotations = (snap.R, r_virtual, snap.R if estimate is None else estimate[1])
        for (text, label), rotation in zip(self.labels.items(), rotations, strict=True):
            label.position = rotation.T @ LABEL_OFFSETS[text]  # the world offset, in the frame
        self._update_roll(snap, reference)
        self.triangle.points = np.stack([snap.x0, np.roll(snap.x0, -1, axis=0)], axis=1)
        self.contacts.points = contact_arrows(snap)
        colors = FINGER_COLORS.copy()
        colors[snap.f <= 0.0] = DETACHED_COLOR
        self.contacts.colors = colors
        self._update_felt(snap)
        if show_forces:
            self.term_forces.points = term_arrows(snap)
        self.term_forces.visible = show_forces
        if traces is not None and len(traces) > 1:
            self.traces.points = traces
        self.traces.visible = traces is not None and len(traces) > 1
        self._update_push(snap)
        goal = self.steer_object and reference is not None
        if goal:
            x_obj_d, R_obj_d = object_goal_of(snap.x_d, snap.r_d, reference)
            self.object_goal.position, self.object_goal.wxyz = x_obj_d, matrix_to_quat(R_obj_d)
        if self.object_goal.visible != goal:
            self.object_goal.visible = goal
        if self.target is not None:
            self.target.position, self.target.wxyz = gizmo_pose(Targets(snap.x_d, snap.r_d), self.r_virtual0)

    def _update_roll(self, snap: Snapshot, grasp: Snapshot | None) -> None:
        """The arrows from each grasp-time contact point, on its face, to where it is now (the
        roll of sim/explain.py, scaled by ROLL_SCALE), in the object's frame; hidden without a
        reference, magenta where a finger does not touch now."""
        on = grasp is not None
        if on:
            c_grasp = tips_in_object(grasp.x0, grasp.x, grasp.R)
            rolled = roll_since(tips_in_object(snap.x0, snap.x, snap.R), c_grasp)
            start = face_points(c_grasp) + ROLL_LIFT * FACE_SIGN[:, None] * np.eye(3)[FACE_AXIS]
            self.roll.points = np.stack([start, start + ROLL_SCALE * roll_vectors(rolled) + 1e-6], axis=1)
            colors = FINGER_COLORS.copy()
            colors[~np.asarray(snap.in_contact, dtype=bool)] = DETACHED_COLOR
            self.roll.colors = colors
        if self.roll.visible != on:
            self.roll.visible = on

    def _update_felt(self, snap: Snapshot) -> None:
        """The estimated contact forces beside the true ones (hidden while there is no estimate)."""
        arrows = estimated_force_arrows(snap)
        if arrows is not None:
            self.felt.points = arrows
        if self.felt.visible != (arrows is not None):
            self.felt.visible = arrows is not None

    def _update_push(self, snap: Snapshot) -> None:
        force, torque = snap.push[:3], snap.push[3:]
        on = bool(np.any(snap.push != 0.0))
        if on:
            tip = snap.x + force * PUSH_SCALE
            self.push_arrow.points = np.stack([snap.x, tip])[None]
            self.push_tip.position = tip
            text = f"{np.linalg.norm(force):.2f} N"
            if np.any(torque != 0.0):
                text += f", {np.linalg.norm(torque) * 1e3:.1f} mN m"
            if self.push_label.text != text:
                self.push_label.text = text
        for node in (self.push_arrow, self.push_tip):
            if node.visible != on:
                node.visible = on

    def update_trails(self, window: dict[str, np.ndarray] | None) -> None:
        """The contact trails from the recorded window (q, x, R, contact_point, in_contact of this
        model); None hides them."""
        on = window is not None and len(window["q"]) > 1
        for node in (*self.trails_object, *self.trails_tip):
            if node.visible != on:
                node.visible = on
        if not on:
            return
        q = np.ascontiguousarray(window["q"], dtype=float)  # thinned: strided (one compiled form: load_kernels)
        rots, centres = tip_poses(q, *self.kinematics.chain[:6])
        p, x, R = np.asarray(window["contact_point"], float), np.asarray(window["x"], float), np.asarray(window["R"])
        touching = np.asarray(window["in_contact"]) > 0.5
        for j in range(3):
            on_object = np.einsum("nki,nk->ni", R, p[:, j] - x)  # R^T (p - x)
            on_tip = np.einsum("nki,nk->ni", rots[:, j], p[:, j] - centres[:, j])  # R_tip^T (p - x_0j)
            both = touching[1:, j] & touching[:-1, j]  # a segment where the finger touched at both ends
            for node, points in ((self.trails_object[j], on_object), (self.trails_tip[j], on_tip)):
                segments = np.stack([points[:-1], points[1:]], axis=1)[both]
                node.points = segments if len(segments) else np.zeros((1, 2, 3))


def face_points(c: np.ndarray) -> np.ndarray:
    """(3, 3) the point of each finger's face under its tip centre c_j (object frame): where a
    sphere touches a plane, the contact point's place on the face."""
    out = np.array(c, dtype=float)
    for j in range(3):
        out[j, FACE_AXIS[j]] = FACE_SIGN[j] * 0.5 * OBJECT_SIZE[FACE_AXIS[j]]
    return out


def estimate_of(snap: Snapshot) -> tuple[np.ndarray, np.ndarray] | None:
    """(x_est, R_est) of a snapshot, None while the observer has none (NaN, or not recorded)."""
    x_est, R_est = getattr(snap, "x_est", None), getattr(snap, "R_est", None)
    if x_est is None or R_est is None or not (np.all(np.isfinite(x_est)) and np.all(np.isfinite(R_est))):
        return None
    return np.asarray(x_est, dtype=float), np.asarray(R_est, dtype=float)


def face_axes_world(R: np.ndarray) -> np.ndarray:
    """(3, 3, 3) each finger's face axes in the world, [finger, (n, t1, t2), xyz], for an object at
    attitude R: its outward normal n_j = FACE_SIGN_j R[:, FACE_AXIS_j] and the tangents of TANGENTS."""
    out = np.empty((3, 3, 3))
    for j in range(3):
        out[j, 0] = FACE_SIGN[j] * R[:, FACE_AXIS[j]]
        out[j, 1], out[j, 2] = R[:, TANGENTS[j, 0]], R[:, TANGENTS[j, 1]]
    return out


def estimated_force_arrows(snap: Snapshot) -> np.ndarray | None:
    """(3, 2, 3) the arrows of the forces observer's estimate (control/force_observer.py, (F2)-(F3)):
    each tip's whole estimated contact force on the object, -F_j, back in the world from the
    estimated face's axes it is given in (R_est), FORCE_SCALE long (at least FORCE_MIN_LENGTH:
    force_arrow_ends), from the true contact point moved ESTIMATED_FORCE_BESIDE along the face, so
    that it stands beside the true arrow (the normal force f_j alone). None while there is no
    estimate (NaN, or not recorded)."""
    f_est = getattr(snap, "f_est", None)
    estimate = estimate_of(snap)
    if f_est is None or estimate is None or not np.all(np.isfinite(f_est)):
        return None
    axes = face_axes_world(estimate[1])  # the estimated faces
    on_tip = np.einsum("jc,jcx->jx", np.asarray(f_est, dtype=float), axes)  # F_j, world (F3 inverted)
    start = snap.contact_point + ESTIMATED_FORCE_BESIDE * face_axes_world(snap.R)[:, 1]
    return np.stack([start, force_arrow_ends(start, -on_tip) - 1e-5 * axes[:, 0]], axis=1)


def contact_arrows(snap: Snapshot) -> np.ndarray:
    """(3, 2, 3) the force each fingertip puts on the object: from its contact point along -n_j,
    f_j FORCE_SCALE long but at least FORCE_MIN_LENGTH (force_arrow_ends); a finger that has let
    go (f_j <= 0) a dot (drawn in DETACHED_COLOR)."""
    normal = np.asarray(snap.contact_normal, dtype=float)
    ends = force_arrow_ends(snap.contact_point, -normal * np.maximum(snap.f, 0.0)[:, None], FORCE_MIN_LENGTH)
    return np.stack([snap.contact_point, ends - 1e-5 * normal], axis=1)


def term_arrows(snap: Snapshot) -> np.ndarray:
    """(9, 2, 3) the forces F_s, F_x, F_r (term-major, then finger) each control term asks of each
    tip, from the tip's centre, FORCE_SCALE long but at least TERM_MIN_LENGTH (out of the tip's
    sphere: force_arrow_ends)."""
    tips = np.repeat(np.asarray(snap.x0, dtype=float)[None], 3, axis=0).reshape(9, 3)
    return np.stack([tips, force_arrow_ends(tips, np.reshape(snap.tip_forces, (9, 3)), TERM_MIN_LENGTH)], axis=1)


def gizmo_look(enabled: bool, size: float = 1.0, hidden: bool = False) -> dict:
    """The /target gizmo's props for a viewer who steers (enabled) or watches, at `size` times
    GIZMO_SCALE; hidden: no handles drawn at all (the target frame under it stays)."""
    handles = enabled and not hidden
    return {
        "scale": GIZMO_SCALE * size,
        "disable_axes": not handles,
        "disable_sliders": not handles,
        "disable_rotations": not handles,
        "opacity": 1.0 if handles else 0.35,
    }


def add_target_gizmo(
    client: viser.ClientHandle,
    r_virtual0: np.ndarray,
    targets: Targets,
    enabled: bool,
    size: float = 1.0,
    hidden: bool = False,
) -> viser.TransformControlsHandle:
    """One viewer's /target gizmo and its ghost frame /target/ghost (R~_d drawn at x_d), at `size`
    times GIZMO_SCALE, its handles not drawn when `hidden` (gizmo_look)."""
    position, wxyz = gizmo_pose(targets, r_virtual0)
    gizmo = client.scene.add_transform_controls(
        "/target",
        line_width=2.0,
        depth_test=False,
        position=position,
        wxyz=wxyz,
        **gizmo_look(enabled, size, hidden),
    )
    add_mono_frame(client.scene, "/target/ghost", FRAME_COLORS["target"], TARGET_AXES, wxyz=matrix_to_quat(r_virtual0))
    return gizmo


def add_push_gizmo(client: viser.ClientHandle, snap: Snapshot) -> viser.TransformControlsHandle:
    """One viewer's /push gizmo, at the true object's pose (dragging it pulls the object)."""
    return client.scene.add_transform_controls(
        "/push",
        scale=GIZMO_SCALE,
        line_width=2.5,
        depth_test=False,
        position=snap.x,
        wxyz=matrix_to_quat(snap.R),
        visible=False,
    )


def traces_of(recording, until_t: float | None = None) -> np.ndarray | None:
    """Line segments of x and x_M over the last 10 s of the recording (up to until_t)."""
    w = recording.data(-1000, names=("t", "x", "x_m"))
    if until_t is not None:
        keep = w["t"] <= until_t + 1e-9
        w = {k: v[keep] for k, v in w.items()}
    if len(w["t"]) < 10:
        return None
    x, x_m = w["x"][::5], w["x_m"][::5]
    return np.concatenate([np.stack([x[:-1], x[1:]], axis=1), np.stack([x_m[:-1], x_m[1:]], axis=1)])
