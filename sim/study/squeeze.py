"""The squeeze test: MuJoCo's fingertip normal force against eq. (9), f = k_f dr^2, at the paper posture.

The blind controller holds the object at the grasp frame with f_d swept over a range; once the
grasp has settled, each fingertip's MuJoCo normal force f_j is paired with its deformation dr_j
(from the true object pose, eq. 8). The same run can be repeated at another posture (a target
offset) to see how well the law holds away from the paper posture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blindgrasp.control import Gains, Targets
from blindgrasp.sim.backends.fingertip import K_F
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.output.atomic import write_atomic
from blindgrasp.sim.output.figure_format import FigureFormat

F_D_SWEEP = (0.3, 0.5, 0.8, 1.2, 1.8, 2.6, 3.4)  # N
SQUEEZE_RANGE_N = (0.17, 1.8)  # the normal forces over which assets/README.md states the law's accuracy


def squeeze_curve(f_d_values=F_D_SWEEP, settle_s: float = 0.4, offset=(0.0, 0.0, 0.0), dt=None) -> np.ndarray:
    """Rows (f_d, finger, dr [m], f [N]) after settle_s of holding at x_M(0) + offset."""
    rows = []
    backend = MujocoBackend(dt=dt)
    for f_d in f_d_values:
        backend.set_gains(Gains(f_d=f_d))
        backend.reset()
        x_m0, r0 = backend.grasp_frame
        backend.set_targets(Targets(x_m0 + np.asarray(offset), r0))
        backend.step(round(settle_s / backend.dt))
        snap = backend.snapshot()
        for j in range(3):
            rows.append((f_d, j, snap.dr[j], snap.f[j]))
    return np.array(rows)


def relative_error(curve: np.ndarray) -> np.ndarray:
    """(f - k_f dr^2) / (k_f dr^2) for each row."""
    law = K_F * curve[:, 2] ** 2
    return (curve[:, 3] - law) / law


def plot_squeeze(curves: dict[str, np.ndarray], path: Path, fmt: FigureFormat | None = None) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    dr = np.linspace(0.0, 0.0095, 100)
    ax.plot(dr * 1e3, K_F * dr**2, "k-", label=r"eq. (9): $k_f\,\Delta r^2$")
    ax.fill_between(dr * 1e3, 0.89 * K_F * dr**2, 1.11 * K_F * dr**2, color="0.85", label=r"$\pm$11 %")
    markers = ("o", "s", "^")
    for (label, curve), color in zip(curves.items(), ("tab:blue", "tab:orange", "tab:green"), strict=False):
        for j, name in enumerate(("index", "middle", "thumb")):
            rows = curve[curve[:, 1] == j]
            ax.plot(rows[:, 2] * 1e3, rows[:, 3], markers[j], color=color, ms=5, label=f"{label}: {name}")
    ax.axhspan(*SQUEEZE_RANGE_N, color="tab:green", alpha=0.05)
    ax.set_xlabel(r"deformation $\Delta r$ [mm]")
    ax.set_ylabel("MuJoCo normal force $f$ [N]")
    ax.set_title("squeeze test: MuJoCo fingertip force vs eq. (9)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fmt = fmt or FigureFormat()
    return write_atomic(path, lambda tmp: fmt.save(fig, tmp))
