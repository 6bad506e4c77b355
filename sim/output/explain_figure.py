"""mismatch_explained.png: each finger's share of the true-vs-virtual angle over time, stacked, with
"together" on top, the mismatch itself and the blind observer's error (sim/explain.py)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.explain import observer_errors, shares
from blindgrasp.sim.output.atomic import atomic_path
from blindgrasp.sim.output.figure_format import FigureFormat

EXPLAINED_PNG = "mismatch_explained.png"
MAX_POINTS = 600  # the shares are recomputed per drawn sample: a 6 s run at 1 kHz is drawn at 100 Hz
COLORS = ("tab:red", "tab:green", "tab:blue", "tab:gray")


def explained_figure(data: dict, title: str = "") -> Figure:
    """The figure of one run's data (t, R, x, x0, R_est, x_est)."""
    every = max(1, len(data["t"]) // MAX_POINTS)
    part = {k: data[k][::every] for k in ("t", "R", "x", "x0", "R_est", "x_est")}
    t = part["t"] - part["t"][0]
    split = shares(part)
    error_deg = observer_errors(part)[0]
    fig = Figure(figsize=(7.5, 4.2))
    ax = fig.add_subplot()
    layers = [split["share"][:, j] for j in range(3)] + [split["together"]]
    labels = [f"{name}'s share" for name in FINGERS] + ["together"]
    ax.stackplot(t, *layers, labels=labels, colors=COLORS, alpha=0.55)
    ax.plot(t, split["angle"], color="k", lw=1.4, label="mismatch (true vs virtual)")
    ax.plot(t, error_deg, color="tab:purple", lw=1.4, ls="--", label="observer error (estimate vs true)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle [deg]")
    ax.set_title(f"The mismatch explained{': ' + title if title else ''}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def write_explained(data: dict, out: Path, title: str = "", fmt=None) -> Path:
    """Write mismatch_explained.png (or .pdf, .svg: fmt, a FigureFormat) into out, atomically."""
    fmt = FigureFormat() if fmt is None else fmt
    fig = explained_figure(data, title)
    path = Path(out) / fmt.name(Path(EXPLAINED_PNG).stem)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=fmt.dpi, format=fmt.format)
    return path
