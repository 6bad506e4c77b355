"""The paper's Figs. 4-8 and the virtual-vs-true mismatch, as PNG files (matplotlib, no display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from control.kinematics import FINGER_SLICES, FINGERS  # noqa: E402

AXES = ("x", "y", "z")
COLORS = ("tab:red", "tab:green", "tab:blue")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _tracking(t, panels, title: str, scale: float = 1.0) -> plt.Figure:
    """One subplot per panel (ylabel, [(label, actual, target), ...]): actual solid, target dashed."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels)), sharex=True)
    for ax, (ylabel, curves) in zip(axes, panels, strict=True):
        for (label, actual, target), color in zip(curves, COLORS, strict=False):
            ax.plot(t, actual * scale, color=color, label=label)
            ax.plot(t, target * scale, "--", color=color, lw=0.8)
        ax.set_ylabel(ylabel)
        ax.legend(loc="best", fontsize=7, ncol=3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return fig


def fig4(data, title) -> plt.Figure:
    panels = [("mm", [(f"x_M,{AXES[i]}", data["x_m"][:, i], data["x_d"][:, i])]) for i in range(3)]
    return _tracking(data["t"], panels, f"Fig. 4: virtual position x_M (solid) vs x_d (dashed) - {title}", 1e3)


def fig5(data, title) -> plt.Figure:
    panels = [
        (f"r~_{'XYZ'[col]}", [(f"r~_{'XYZ'[col]},{AXES[i]}", data["r_virtual"][:, i, col], data["r_d"][:, i, col])
                              for i in range(3)])
        for col in range(3)
    ]  # fmt: skip
    return _tracking(data["t"], panels, f"Fig. 5: virtual frame (solid) vs target (dashed) - {title}")


def fig6(data, title) -> plt.Figure:
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, finger, sl in zip(axes, FINGERS, FINGER_SLICES, strict=True):
        for k in range(sl.start, sl.stop):
            ax.plot(data["t"], data["qd"][:, k], lw=1, label=f"q_dot_{k - sl.start + 1}")
        ax.set_ylabel(f"{finger} [rad/s]")
        ax.legend(loc="best", fontsize=7, ncol=5)
    axes[0].set_title(f"Fig. 6: joint velocities - {title}")
    axes[-1].set_xlabel("t [s]")
    return fig


def fig7(data, title) -> plt.Figure:
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i in range(3):
        axes[0].plot(data["t"], data["v"][:, i] * 1e3, color=COLORS[i], label=f"v_{AXES[i]}")
        axes[1].plot(data["t"], data["omega"][:, i], color=COLORS[i], label=f"omega_{AXES[i]}")
    axes[0].set_ylabel("mm/s")
    axes[1].set_ylabel("rad/s")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(f"Fig. 7: object velocity (true) - {title}")
    axes[-1].set_xlabel("t [s]")
    return fig


def fig8(data, title, f_d) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(7, 4))
    for j, finger in enumerate(FINGERS):
        ax.plot(data["t"], data["f"][:, j], color=COLORS[j], label=f"f_{finger}")
    ax.axhline(f_d, color="k", ls="--", lw=1, label="f_d")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("N")
    ax.set_xlabel("t [s]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"Fig. 8: grasp forces - {title}")
    return fig


def mismatch_series(data) -> tuple[np.ndarray, np.ndarray]:
    """|x - x_M| [m] and the true-vs-virtual angle [deg] relative to their grasp-time offset."""
    dist = np.linalg.norm(data["x"] - data["x_m"], axis=1)
    true_turn = data["R"] @ data["R"][0].T
    virtual_turn = data["r_virtual"] @ data["r_virtual"][0].T
    rel = true_turn @ np.transpose(virtual_turn, (0, 2, 1))
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return dist, np.degrees(np.arccos(cos))


def mismatch(data, title) -> plt.Figure:
    dist, angle = mismatch_series(data)
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axes[0].plot(data["t"], dist * 1e3, color="tab:purple")
    axes[0].set_ylabel("|x - x_M| [mm]")
    axes[1].plot(data["t"], angle, color="tab:orange")
    axes[1].set_ylabel("angle [deg]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"true vs virtual frame - {title}")
    return fig


def write_figures(data: dict, out: Path, f_d: float, title: str = "") -> list[Path]:
    return [
        _save(fig4(data, title), out / "fig4_virtual_position.png"),
        _save(fig5(data, title), out / "fig5_virtual_frame.png"),
        _save(fig6(data, title), out / "fig6_joint_velocities.png"),
        _save(fig7(data, title), out / "fig7_object_velocity.png"),
        _save(fig8(data, title, f_d), out / "fig8_grasp_forces.png"),
        _save(mismatch(data, title), out / "mismatch.png"),
    ]
