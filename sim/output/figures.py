"""The paper's Figs. 4-8 and the virtual-vs-true mismatch, as PNG, PDF or SVG files.

Every figure takes one run or several ({label: data}); several are drawn over each other (solid,
dashed, dotted), which is how `blindgrasp compare` shows the two backends side by side. Thin grey
vertical lines mark where the run's own x_d or R~_d changes. Drawn with matplotlib's object API
(matplotlib.figure.Figure): no backend is chosen and no pyplot state is kept.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from blindgrasp.control.kinematics import FINGER_SLICES, FINGERS, HandKinematics, tip_poses
from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.backends.fingertip import FACE_AXIS, FACE_SIGN
from blindgrasp.sim.mismatch import mismatch_angle_deg, mismatch_position
from blindgrasp.sim.output.atomic import write_atomic
from blindgrasp.sim.output.figure_format import FigureFormat
from blindgrasp.sim.run import SETTLE_S

AXES = ("x", "y", "z")
COLORS = ("tab:red", "tab:green", "tab:blue")
STYLES = ("-", "--", ":")
TARGET = {"color": "k", "ls": (0, (1, 2)), "lw": 1.0}
SETPOINT = {"color": "0.65", "lw": 0.6, "zorder": 0, "gid": "setpoint"}  # gid: how a test finds the markers
# the direction cosines r~_X, r~_Y, r~_Z: one colour family per axis, one shade per component
COSINE_COLORS = (
    ("#7f0000", "#d62728", "#ff9896"),
    ("#00441b", "#2ca02c", "#98df8a"),
    ("#08306b", "#1f77b4", "#9ecae1"),
)


def _save(fig: Figure, path: Path, fmt: FigureFormat) -> Path:
    return write_atomic(path, lambda tmp: fmt.save(fig, tmp))


def _runs(runs) -> dict[str, dict]:
    return runs if isinstance(next(iter(runs.values())), dict) else {"": runs}


def _label(base: str, run: str) -> str:
    return f"{base} ({run})" if run else base


def _plain(text: str) -> str:
    """A name shown as typed (a '$' in a scenario name must not start mathtext)."""
    return text.replace("$", r"\$")


def setpoint_times(data) -> np.ndarray:
    """The times [s] where x_d or R~_d changes: the first sample of each run of changing samples
    (a step is one marker)."""
    t = np.asarray(data["t"])
    n = len(t)
    if n < 2:
        return np.empty(0)
    step = np.hstack(
        [
            np.diff(np.asarray(data["x_d"]).reshape(n, -1), axis=0),
            np.diff(np.asarray(data["r_d"]).reshape(n, -1), axis=0),
        ]
    )
    changed = np.any(np.abs(step) > 1e-12, axis=1)
    starts = changed & ~np.concatenate([[False], changed[:-1]])
    return t[1:][starts]


def _figure(runs, n: int, title: str, height: float = 2.2, height_ratios=None):
    fig = Figure(figsize=(7.5, height * n), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False, height_ratios=height_ratios)[:, 0]
    axes[0].set_title(title)
    axes[-1].set_xlabel("$t$ [s]")
    times = np.unique(np.concatenate([setpoint_times(d) for d in runs.values()]))
    for ax in axes:
        for k, t in enumerate(times):
            ax.axvline(t, **SETPOINT, label="set-point change" if k == 0 and ax is axes[0] else None)
    return fig, axes


def fig4(runs, title) -> Figure:
    fig, axes = _figure(runs, 3, f"Fig. 4: virtual position $x_M$ vs $x_d$ (dotted) - {_plain(title)}")
    for k, (run, d) in enumerate(runs.items()):
        for i, ax in enumerate(axes):
            ax.plot(d["t"], d["x_m"][:, i] * 1e3, STYLES[k], color=COLORS[i], label=_label(f"$x_{{M,{AXES[i]}}}$", run))
            if k == 0:
                ax.plot(d["t"], d["x_d"][:, i] * 1e3, **TARGET, label=f"$x_{{d,{AXES[i]}}}$")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"$x_{{M,{AXES[i]}}}$ [mm]")
        ax.legend(loc="best", fontsize=7)
    return fig


def attitude_error_deg(data) -> np.ndarray:
    """The angle [deg] between the virtual frame R~ and its set-point R~_d, sample by sample."""
    return rotation_angle_deg(data["r_virtual"] @ np.swapaxes(data["r_d"], -1, -2))


def fig5(runs, title) -> Figure:
    """Top: the attitude error angle (R~ against R~_d) in degrees, with the set-point's own turn from
    R~(0) for scale; below: the paper's direction cosines, the nine elements of R~ and R~_d."""
    fig, axes = _figure(
        runs,
        2,
        f"Fig. 5: virtual frame $\\tilde R$ vs its set-point $\\tilde R_d$ - {_plain(title)}",
        3.3,
        height_ratios=(1.0, 1.4),
    )
    top, cosines = axes
    for k, (run, d) in enumerate(runs.items()):
        top.plot(
            d["t"],
            attitude_error_deg(d),
            STYLES[k],
            color="tab:purple",
            gid="attitude_error",
            label=_label(r"$\angle(\tilde R,\ \tilde R_d)$", run),
        )
        if k == 0:
            turn = rotation_angle_deg(d["r_d"] @ np.swapaxes(d["r_d"][0], -1, -2))
            top.plot(d["t"], turn, **TARGET, label=r"$\angle(\tilde R_d,\ \tilde R_d(0))$: the set-point's turn")
        for col in range(3):
            for i in range(3):
                cosines.plot(
                    d["t"],
                    d["r_virtual"][:, i, col],
                    STYLES[k],
                    lw=1.0,
                    color=COSINE_COLORS[col][i],
                    label=f"$\\tilde r_{{{'XYZ'[col]},{AXES[i]}}}$" if k == 0 else None,
                )
                if k == 0:
                    cosines.plot(d["t"], d["r_d"][:, i, col], **TARGET)
    top.set_ylabel("attitude error [deg]")
    top.set_ylim(bottom=0.0)
    top.legend(loc="best", fontsize=7)
    cosines.set_ylabel(r"direction cosines of $\tilde R$")
    cosines.set_ylim(-1.1, 1.1)
    styles = "".join(f"\n{run}: {'solid dashed dotted'.split()[k]}" for k, run in enumerate(runs) if run)
    cosines.legend(
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        fontsize=7,
        title=r"$\tilde R_d$: dotted" + styles,
        title_fontsize=7,
    )
    cosines.set_title(
        r"the paper's view: the columns $\tilde r_X, \tilde r_Y, \tilde r_Z$ of $\tilde R$ (a 1 degree "
        "turn moves them by at most 0.017)",
        fontsize=8,
    )
    return fig


def fig6(runs, title) -> Figure:
    fig, axes = _figure(runs, 3, f"Fig. 6: joint velocities - {_plain(title)}")
    for k, (run, d) in enumerate(runs.items()):
        for ax, finger, sl in zip(axes, FINGERS, FINGER_SLICES, strict=True):
            for n, col in enumerate(range(sl.start, sl.stop)):
                ax.plot(
                    d["t"], d["qd"][:, col], STYLES[k], lw=1, color=f"C{n}", label=_label(f"$\\dot q_{n + 1}$", run)
                )
            ax.set_ylabel(f"{finger} $\\dot q$ [rad/s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=6, ncol=5)
    return fig


def fig7(runs, title) -> Figure:
    fig, axes = _figure(runs, 2, f"Fig. 7: object velocity (true) - {_plain(title)}", 2.6)
    for k, (run, d) in enumerate(runs.items()):
        for i in range(3):
            axes[0].plot(d["t"], d["v"][:, i] * 1e3, STYLES[k], color=COLORS[i], label=_label(f"$v_{AXES[i]}$", run))
            axes[1].plot(
                d["t"], d["omega"][:, i], STYLES[k], color=COLORS[i], label=_label(f"$\\omega_{AXES[i]}$", run)
            )
    axes[0].set_ylabel("$v$ [mm/s]")
    axes[1].set_ylabel(r"$\omega$ [rad/s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def squeeze_asked(data, f_d: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """What the squeeze of (16) asks of each fingertip, sample by sample, (n, 3) each, and sum_k r_k [m]:
    |x_0j - x_M| [m], the size of F_s,j = -(f_d / sum_k r_k)(x_0j - x_M) [N], and its part
    pressing on finger j's face, -F_s,j . n_j [N] (n_j the face's outward normal, (8)).
    The tips come from the joint angles (the controller's own kinematics) when the data has none."""
    kin = HandKinematics()
    x0 = data["x0"] if "x0" in data else tip_poses(np.ascontiguousarray(data["q"], float), *kin.chain[:6])[1]
    offset = x0 - data["x_m"][:, None, :]
    scale = f_d / kin.radii.sum()
    normals = np.moveaxis(data["R"][:, :, FACE_AXIS], 1, 2) * FACE_SIGN[None, :, None]  # (n, finger, 3)
    dist = np.linalg.norm(offset, axis=2)
    return dist, scale * dist, scale * np.einsum("njk,njk->nj", offset, normals), float(kin.radii.sum())


def fig8(runs, title, f_d) -> Figure:
    """The normal forces f_j, f_d, and why they sit below f_d: (16) asks tip j for
    f_d |x_0j - x_M| / sum r, and the tips sit less than sum r from x_M (the note, from the run)."""
    fig, axes = _figure(runs, 1, f"Fig. 8: grasp forces - {_plain(title)}", 4.4)
    ax = axes[0]
    note = None
    for k, (run, d) in enumerate(runs.items()):
        dist, asked, pressing, sum_r = squeeze_asked(d, f_d)
        for j, finger in enumerate(FINGERS):
            ax.plot(
                d["t"], d["f"][:, j], STYLES[k], color=COLORS[j], label=_label(f"$f_{{\\mathrm{{{finger}}}}}$", run)
            )
            if k == 0:
                ax.plot(
                    d["t"],
                    pressing[:, j],
                    color=COLORS[j],
                    lw=0.8,
                    ls=(0, (4, 3)),
                    alpha=0.7,
                    gid="squeeze",
                    label="(16) along the normal" if j == 0 else None,
                )
        if k == 0:
            after = d["t"] >= SETTLE_S
            if not after.any():
                after = np.ones_like(d["t"], bool)
            d_med, a_med = np.median(dist[after], axis=0) * 1e3, np.median(asked[after], axis=0)
            note = (
                f"$f_d$ = {f_d:g} N is the squeeze's gain, not a force: (16) asks tip $j$ for "
                f"$f_d\\,|x_{{0j}} - x_M|\\,/\\,\\Sigma_k r_k$ toward $x_M$.\nThe tips sit "
                f"{d_med.min():.1f}-{d_med.max():.1f} mm from $x_M$, not $\\Sigma_k r_k$ = {sum_r * 1e3:.0f} mm: "
                f"{a_med.min():.2f}-{a_med.max():.2f} N{'' if not run else f' ({run})'}. Dashed: its part along "
                "each face's normal, which $f_j$ follows;\nthe rest lies along the face (friction in MuJoCo, "
                "the rolling constraint in the paper's model)."
            )
    ax.axhline(f_d, **TARGET, label="$f_d$")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("normal force $f_j$ [N]")
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]), top=max(f_d * 1.45, ax.get_ylim()[1]))  # room for the note
    ax.legend(loc="lower right", fontsize=7, ncol=3)
    if note:
        ax.text(
            0.01,
            0.985,
            note,
            transform=ax.transAxes,
            va="top",
            ha="left",
            fontsize=7,
            bbox={"facecolor": "white", "edgecolor": "0.8", "alpha": 0.9},
        )
    return fig


def mismatch_series(data) -> tuple[np.ndarray, np.ndarray]:
    """|x - x_M| [m] and the true-vs-virtual angle [deg] relative to their grasp-time offset."""
    return (
        mismatch_position(data["x"], data["x_m"]),
        mismatch_angle_deg(data["R"], data["R"][0], data["r_virtual"], data["r_virtual"][0]),
    )


def mismatch(runs, title) -> Figure:
    fig, axes = _figure(runs, 2, f"true object vs virtual frame - {_plain(title)}", 2.6)
    for k, (run, d) in enumerate(runs.items()):
        dist, angle = mismatch_series(d)
        axes[0].plot(d["t"], dist * 1e3, STYLES[k], color="tab:purple", label=_label("$|x - x_M|$", run))
        axes[1].plot(
            d["t"],
            angle,
            STYLES[k],
            color="tab:orange",
            label=_label(r"$\angle(R\,R(0)^T,\ \tilde R\,\tilde R(0)^T)$", run),
        )
    axes[0].set_ylabel("$|x - x_M|$ [mm]")
    axes[1].set_ylabel("angle [deg]")
    axes[1].set_title(
        "the object's turn since the grasp against the virtual frame's (their offset at $t$ = 0 removed)", fontsize=8
    )
    for ax in axes:
        ax.legend(loc="best", fontsize=7)
    return fig


FIGURES = (
    "fig4_virtual_position",
    "fig5_virtual_frame",
    "fig6_joint_velocities",
    "fig7_object_velocity",
    "fig8_grasp_forces",
    "mismatch",
)


def write_figures(runs, out: Path, f_d: float, title: str = "", fmt: FigureFormat | None = None) -> list[Path]:
    """The six figures of `blindgrasp run` (one run) or `blindgrasp compare` (several), each
    written whole, as fmt says (default PNG at 110 dpi)."""
    runs, fmt = _runs(runs), fmt or FigureFormat()
    figures = (
        fig4(runs, title),
        fig5(runs, title),
        fig6(runs, title),
        fig7(runs, title),
        fig8(runs, title, f_d),
        mismatch(runs, title),
    )
    return [_save(fig, out / fmt.name(stem), fmt) for fig, stem in zip(figures, FIGURES, strict=True)]
