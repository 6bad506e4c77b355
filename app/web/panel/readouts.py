"""The status line (its words: app/web/panel/status.py) and the mismatch read-out (what the controller
believes against the truth)."""

from __future__ import annotations

import numpy as np

from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.scene import FRAME_COLORS, ROLL_SCALE, estimate_of
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.explain import explain_snapshot, object_error
from blindgrasp.sim.mismatch import mismatch_angle_deg, mismatch_position


def steers_object(view: LoopView) -> bool:
    """The set-points steer the object (Steer: object (estimated)), not the virtual frame."""
    return getattr(view.settings, "steer", "virtual") == "object"


def object_readout(view: LoopView) -> dict | None:
    """The primary's object against its set-point and the observer's error beside it, at the
    instant shown: 'angle_deg', 'position_mm', 'estimate_deg', 'estimate_mm' (None while the
    observer has no estimate); None before there is a reference."""
    snap, grasp = view.snapshot, view.references.get(view.primary)
    if grasp is None:
        return None
    angle, distance = object_error(snap.x, snap.R, snap.x_d, snap.r_d, grasp)
    estimate = estimate_of(snap)
    return {
        "angle_deg": float(angle),
        "position_mm": float(distance) * 1e3,
        "estimate_deg": None if estimate is None else float(rotation_angle_deg(estimate[1] @ snap.R.T)),
        "estimate_mm": None if estimate is None else float(np.linalg.norm(estimate[0] - snap.x)) * 1e3,
    }


def object_markdown(view: LoopView) -> str:
    """The headline while the set-points steer the object: the object against its set-point, in
    deg and mm, with the observer's error (what the steering corrects from) beside it; "" otherwise."""
    if not steers_object(view):
        return ""
    got = object_readout(view)
    if got is None:
        return ""
    seen = (
        "no estimate yet"
        if got["estimate_deg"] is None
        else f"estimated vs true {got['estimate_deg']:.2f} deg, {got['estimate_mm']:.2f} mm"
    )
    return (
        f"**object vs its set-point: {got['angle_deg']:.2f} deg, {got['position_mm']:.2f} mm** "
        f"(the observer it steers by: {seen})"
    )


def motion_readout(view: LoopView) -> dict | None:
    """Since t = 0, of the primary at the instant shown: 'x_m_moved_mm' (3,) x_M - x_M(0), 'moved_mm'
    |x - x(0)|, 'turned_deg' the object's turn R R(0)^T; the controller's own error against its
    targets: 'position_error_mm' |x_M - x_d|, 'attitude_error_deg' R~ against R~_d; the
    true-vs-virtual angle 'mismatch_deg' and |x - x_M| 'apart_mm'; None before a reference."""
    snap, ref = view.snapshot, view.references.get(view.primary)
    if ref is None:
        return None
    return {
        "x_m_moved_mm": (snap.x_m - ref.x_m) * 1e3,
        "moved_mm": float(np.linalg.norm(snap.x - ref.x)) * 1e3,
        "turned_deg": float(rotation_angle_deg(snap.R @ ref.R.T)),
        "position_error_mm": float(np.linalg.norm(snap.x_m - snap.x_d)) * 1e3,
        "attitude_error_deg": float(rotation_angle_deg(snap.r_virtual @ snap.r_d.T)),
        "mismatch_deg": float(mismatch_angle_deg(snap.R, ref.R, snap.r_virtual, ref.r_virtual)),
        "apart_mm": mismatch_position(snap.x, snap.x_m) * 1e3,
        "f": [float(v) for v in snap.f],
    }


def motion_lines(view: LoopView) -> list[str]:
    """What moved since t = 0 and the controller's own error (motion_readout), in words."""
    got = motion_readout(view)
    if got is None:
        return []
    dx = ", ".join(f"{v:.2f}" for v in got["x_m_moved_mm"])
    return [
        "",
        f"since t = 0: x_M - x_M(0) = **({dx}) mm**; the object moved **{got['moved_mm']:.2f} mm** and "
        f"turned **{got['turned_deg']:.2f} deg**",
        "",
        f"the controller's own error: |x_M - x_d| = **{got['position_error_mm']:.2f} mm**, "
        f"R~ vs R~_d = **{got['attitude_error_deg']:.3f} deg**",
    ]


def mismatch_markdown(view: LoopView) -> str:
    """|x - x_M|, the true-vs-virtual angle, and f_j, dr_j of each model shown (while steering the
    object, its error against its set-point first)."""
    headline = object_markdown(view)
    lines = [headline, ""] if headline else []
    for name, snap in view.snapshots.items():
        ref = view.references.get(name, snap)
        angle = mismatch_angle_deg(snap.R, ref.R, snap.r_virtual, ref.r_virtual)
        label = "" if len(view.snapshots) == 1 else f"**{name}**: "
        lines.append(
            f"{label}|x - x_M| = **{mismatch_position(snap.x, snap.x_m) * 1e3:.2f} mm**, "
            f"true-vs-virtual angle = **{angle:.2f} deg** (relative to t = {ref.t:.2f} s)"
        )
    lines += motion_lines(view)
    names = list(view.snapshots)
    lines += [
        "",
        "| finger | " + " | ".join(f"f_j [N] {n}" if len(names) > 1 else "f_j [N]" for n in names) + " | Δr_j [mm] |",
        "|---" * (len(names) + 2) + "|",
    ]
    first = view.snapshots[names[0]]
    for j, finger in enumerate(FINGERS):
        forces = " | ".join(
            f"{view.snapshots[n].f[j]:.3f}" + (" (detached)" if view.snapshots[n].f[j] <= 0 else "") for n in names
        )
        lines.append(f"| {finger} | {forces} | {first.dr[j] * 1e3:.2f} |")
    if len(names) > 1:
        a, b = (view.snapshots[n] for n in names)
        turn = mismatch_angle_deg(a.R, b.R, np.eye(3), np.eye(3))
        lines += [
            "",
            f"between the models: |x_M| {np.linalg.norm(a.x_m - b.x_m) * 1e3:.3f} mm, "
            f"|x| {np.linalg.norm(a.x - b.x) * 1e3:.3f} mm, attitude {turn:.2f} deg",
        ]
    for name in names:
        lines += explanation_lines(view, name)
        lines += felt_lines(view, name)
    return "\n".join(lines)


def explanation(view: LoopView, name: str) -> dict | None:
    """sim/explain.py's explanation of the instant shown of model `name` against its grasp-time
    sample, and the observer's error 'estimate_deg' (None while it has no estimate); None
    before there is a reference."""
    snap, grasp = view.snapshots[name], view.references.get(name)
    if grasp is None:
        return None
    out = explain_snapshot(snap, grasp)
    estimate = estimate_of(snap)
    out["estimate_deg"] = None if estimate is None else rotation_angle_deg(estimate[1] @ snap.R.T)
    return out


def explanation_lines(view: LoopView, name: str) -> list[str]:
    """Why the frames part, per finger: how far its contact point rolled over its face since the
    grasp, how far it slipped, and its share of the true-vs-virtual angle (sim/explain.py)."""
    why = explanation(view, name)
    if why is None:
        return []
    model = f" ({name})" if len(view.snapshots) > 1 else ""
    seen = "no estimate" if why["estimate_deg"] is None else f"**{why['estimate_deg']:.2f} deg**"
    lines = [
        "",
        f"**Why they part{model}**: the angle {why['angle']:.2f} deg is each finger's rolling "
        f"(arrows on the faces, x{ROLL_SCALE:g}); estimated vs true (from q, q_dot alone): {seen}",
        "",
        "| finger | rolled [mm] | slipped [mm] | share [deg] |",
        "|---|---|---|---|",
    ]
    for j, finger in enumerate(FINGERS):
        rolled, slipped = why["rolled"][j] * 1e3, why["slip"][j] * 1e3
        lines.append(f"| {finger} | {rolled:.2f} | {slipped:.2f} | {why['share'][j]:.2f} |")
    lines.append(f"| together | | | {why['together']:.2f} |")
    return lines


def felt_lines(view: LoopView, name: str) -> list[str]:
    """What the forces observer feels of model `name` (control/force_observer.py, from q, q_dot and
    u alone) against the truth, per finger: the normal and the tangential force, the friction cone's
    use |f_t| / (mu f_n) and the slip flag; nothing while it has no estimate."""
    snap = view.snapshots[name]
    f_est, f_true = getattr(snap, "f_est", None), getattr(snap, "f_true", None)
    if f_est is None or f_true is None or not np.all(np.isfinite(f_est)):
        return []
    model = f" ({name})" if len(view.snapshots) > 1 else ""
    lines = [
        "",
        f"**Felt{model}** (from q, q_dot, u alone; paler arrows): estimated / true [N]"
        + (f", squeeze x{snap.squeeze:.2f} (reflex)" if snap.squeeze != 1.0 else ""),
        "",
        "| finger | f_n | abs(f_t) | cone use | |",
        "|---|---|---|---|---|",
    ]
    for j, finger in enumerate(FINGERS):
        t_est, t_true = np.linalg.norm(f_est[j, 1:]), np.linalg.norm(f_true[j, 1:])
        flag = "**slips**" if snap.slip_flag[j] > 0.5 else ""
        lines.append(
            f"| {finger} | {f_est[j, 0]:.3f} / {f_true[j, 0]:.3f} | {t_est:.3f} / {t_true:.3f} "
            f"| {snap.cone_use[j]:.2f} | {flag} |"
        )
    return lines


class StatusLine(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        self.markdown = self.gui.add_markdown("**status**: starting")
        self._shown = ""

    def update(self, view: LoopView, shared: Shared) -> None:
        if not shared.readout_due:
            return
        text = shared.status
        if not self.panel.steering:
            text += "  \nspectator: the presenter steers"
        if shared.headline:  # steering the object: its error, on every tab
            text += "  \n" + shared.headline
        if text != self._shown:
            self._shown = self.markdown.content = text


class MismatchFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        with self.gui.add_folder("Mismatch: virtual vs true"):
            self.markdown = self.gui.add_markdown("-")
        self._shown = ""

    def update(self, view: LoopView, shared: Shared) -> None:
        if shared.readout_due and shared.mismatch != self._shown:
            self._shown = self.markdown.content = shared.mismatch


def legend_html() -> str:
    """The scene's colours, as the scene, the read-outs and the plots use them."""
    items = (
        ("true", "true object frame x, R (axes: x red, y green, z blue)"),
        ("virtual", "virtual frame x_M, R~ (what the controller believes)"),
        ("estimated", "estimated object frame x_est, R_est (from q, q_dot alone)"),
        ("target", "target x_d, R~_d (steering the object: where the object is asked to be)"),
    )
    spans = "".join(
        f'<span style="white-space:nowrap;margin-right:10px"><span style="display:inline-block;'
        f'width:10px;height:10px;border-radius:5px;background:rgb{FRAME_COLORS[key]};margin-right:4px">'
        f"</span>{text}</span> "
        for key, text in items
    )
    spans += (
        f"<br><span>arrows on the faces: each contact point's roll since the grasp "
        f"(x{ROLL_SCALE:g}, in its finger's colour)</span>"
    )
    spans += "<br><span>force arrows: true normal force, and beside it, paler, the force felt from q, q_dot, u</span>"
    return f'<div style="font-size:12px;line-height:1.5;padding:0 2px">{spans}</div>'


class Legend(Folder):
    """A line of colour keys under the status line."""

    def __init__(self, panel) -> None:
        super().__init__(panel)
        self.html = self.gui.add_html(legend_html())
