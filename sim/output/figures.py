"""The paper's Figs. 4-8 and the virtual-vs-true mismatch, as PNG files (matplotlib, no display).

Every figure takes one run or several ({label: data}); several are drawn over each other (solid,
dashed, dotted), which is how `blindgrasp compare` shows the two backends side by side.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from blindgrasp.control.kinematics import FINGER_SLICES, FINGERS  # noqa: E402
from blindgrasp.sim.mismatch import mismatch_angle_deg, mismatch_position  # noqa: E402
from blindgrasp.sim.output.atomic import atomic_path  # noqa: E402

AXES = ("x", "y", "z")
COLORS = ("tab:red", "tab:green", "tab:blue")
STYLES = ("-", "--", ":")
TARGET = {"color": "k", "ls": (0, (1, 2)), "lw": 1.0}


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _runs(runs) -> dict[str, dict]:
    return runs if isinstance(next(iter(runs.values())), dict) else {"": runs}


def _label(base: str, run: str) -> str:
    return f"{base} ({run})" if run else base


def _figure(n: int, title: str, height: float = 2.2):
    fig, axes = plt.subplots(n, 1, figsize=(7.5, height * n), sharex=True, squeeze=False)
    axes = axes[:, 0]
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def fig4(runs, title) -> plt.Figure:
    fig, axes = _figure(3, f"Fig. 4: virtual position x_M vs x_d (dotted) - {title}")
    for k, (run, d) in enumerate(runs.items()):
        for i, ax in enumerate(axes):
            ax.plot(d["t"], d["x_m"][:, i] * 1e3, STYLES[k], color=COLORS[i], label=_label(f"x_M,{AXES[i]}", run))
            if k == 0:
                ax.plot(d["t"], d["x_d"][:, i] * 1e3, **TARGET, label="x_d")
    for ax in axes:
        ax.set_ylabel("mm")
        ax.legend(loc="best", fontsize=7)
    return fig


def fig5(runs, title) -> plt.Figure:
    fig, axes = _figure(3, f"Fig. 5: virtual frame r~ vs target (dotted) - {title}")
    for k, (run, d) in enumerate(runs.items()):
        for col, ax in enumerate(axes):
            for i in range(3):
                ax.plot(d["t"], d["r_virtual"][:, i, col], STYLES[k], color=COLORS[i],
                        label=_label(f"r~_{'XYZ'[col]},{AXES[i]}", run))  # fmt: skip
                if k == 0:
                    ax.plot(d["t"], d["r_d"][:, i, col], **TARGET)
    for col, ax in enumerate(axes):
        ax.set_ylabel(f"r~_{'XYZ'[col]}")
        ax.legend(loc="best", fontsize=6, ncol=3)
    return fig


def fig6(runs, title) -> plt.Figure:
    fig, axes = _figure(3, f"Fig. 6: joint velocities - {title}")
    for k, (run, d) in enumerate(runs.items()):
        for ax, finger, sl in zip(axes, FINGERS, FINGER_SLICES, strict=True):
            for n, col in enumerate(range(sl.start, sl.stop)):
                ax.plot(d["t"], d["qd"][:, col], STYLES[k], lw=1, color=f"C{n}",
                        label=_label(f"q_dot_{n + 1}", run))  # fmt: skip
            ax.set_ylabel(f"{finger} [rad/s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=6, ncol=5)
    return fig


def fig7(runs, title) -> plt.Figure:
    fig, axes = _figure(2, f"Fig. 7: object velocity (true) - {title}", 2.6)
    for k, (run, d) in enumerate(runs.items()):
        for i in range(3):
            axes[0].plot(d["t"], d["v"][:, i] * 1e3, STYLES[k], color=COLORS[i], label=_label(f"v_{AXES[i]}", run))
            axes[1].plot(d["t"], d["omega"][:, i], STYLES[k], color=COLORS[i], label=_label(f"w_{AXES[i]}", run))
    axes[0].set_ylabel("mm/s")
    axes[1].set_ylabel("rad/s")
    for ax in axes:
        ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def fig8(runs, title, f_d) -> plt.Figure:
    fig, axes = _figure(1, f"Fig. 8: grasp forces - {title}", 4.0)
    ax = axes[0]
    for k, (run, d) in enumerate(runs.items()):
        for j, finger in enumerate(FINGERS):
            ax.plot(d["t"], d["f"][:, j], STYLES[k], color=COLORS[j], label=_label(f"f_{finger}", run))
    ax.axhline(f_d, **TARGET, label="f_d")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("N")
    ax.legend(loc="best", fontsize=7, ncol=2)
    return fig


def mismatch_series(data) -> tuple[np.ndarray, np.ndarray]:
    """|x - x_M| [m] and the true-vs-virtual angle [deg] relative to their grasp-time offset."""
    return (mismatch_position(data["x"], data["x_m"]),
            mismatch_angle_deg(data["R"], data["R"][0], data["r_virtual"], data["r_virtual"][0]))  # fmt: skip


def mismatch(runs, title) -> plt.Figure:
    fig, axes = _figure(2, f"true vs virtual frame - {title}", 2.6)
    for k, (run, d) in enumerate(runs.items()):
        dist, angle = mismatch_series(d)
        axes[0].plot(d["t"], dist * 1e3, STYLES[k], color="tab:purple", label=_label("|x - x_M|", run))
        axes[1].plot(d["t"], angle, STYLES[k], color="tab:orange", label=_label("angle", run))
    axes[0].set_ylabel("|x - x_M| [mm]")
    axes[1].set_ylabel("angle [deg]")
    for ax in axes:
        ax.legend(loc="best", fontsize=7)
    return fig


def write_figures(runs, out: Path, f_d: float, title: str = "") -> list[Path]:
    """The six PNGs of `blindgrasp run` (one run) or `blindgrasp compare` (several)."""
    runs = _runs(runs)
    return [
        _save(fig4(runs, title), out / "fig4_virtual_position.png"),
        _save(fig5(runs, title), out / "fig5_virtual_frame.png"),
        _save(fig6(runs, title), out / "fig6_joint_velocities.png"),
        _save(fig7(runs, title), out / "fig7_object_velocity.png"),
        _save(fig8(runs, title, f_d), out / "fig8_grasp_forces.png"),
        _save(mismatch(runs, title), out / "mismatch.png"),
    ]
