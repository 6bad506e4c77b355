"""The mismatch atlas of a sweep: DIR/atlas_<metric>.png, a heat map of the metric over the first
two swept fields, one row of panels per backend and one panel per combination of the other grid
fields (small multiples). Grid values are cells; random draws are dots coloured alike. Points
where a finger detached or the object dropped are ringed (a cell: outlined), points that diverged or raised are
crossed (and have no colour: their metric is not a result).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blindgrasp.sim.output.atomic import write_atomic

ATLAS_METRICS = ("mismatch_angle_deg", "min_grasp_force_N", "final_position_error_m")
UNITS = {"mismatch_angle_deg": "deg", "min_grasp_force_N": "N", "final_position_error_m": "m"}
MAX_PANELS = 12  # small multiples per backend; beyond, the first 12 combinations are drawn (and the title says)


@dataclass(frozen=True)
class Axis:
    path: str  # the swept field
    label: str
    coordinate: Callable  # a value of the field -> where it is drawn
    ticks: list | None = None  # grid fields: one tick per value, labelled with it
    tick_labels: list | None = None

    @property
    def gridded(self) -> bool:
        return self.ticks is not None


def _axis(sweep, path: str) -> Axis:
    """How a field is drawn: a grid field's values as equal cells in the order given, a random
    field by its value (a random vector by its component that varies most)."""
    values = [p.values[path] for p in sweep.points]
    if path in sweep.grid_fields:
        distinct = list(dict.fromkeys(map(repr, values)))
        return Axis(path, path, lambda v: float(distinct.index(repr(v))), list(range(len(distinct))), distinct)
    arr = np.array(values, float).reshape(len(values), -1)
    k = int(np.argmax(np.ptp(arr, axis=0)))
    return Axis(path, path if arr.shape[1] == 1 else f"{path}[{k}]", lambda v: float(np.ravel(v)[k]))


def write_atlas(sweep, rows: dict, out: Path) -> list[Path]:
    """atlas_<metric>.png for each metric (none for a sweep that varies nothing)."""
    if not sweep.fields:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_fields = sweep.fields[:2]
    others = [f for f in sweep.fields[2:] if f in sweep.grid_fields]
    combos = list(itertools.product(*(list(dict.fromkeys(repr(p.values[f]) for p in sweep.points)) for f in others)))
    shown = combos[:MAX_PANELS]
    drawn = [_axis(sweep, f) for f in axes_fields]
    written = []
    for metric in ATLAS_METRICS:
        n_rows, n_cols = len(sweep.backends), len(shown)
        fig, grid = plt.subplots(n_rows, n_cols, figsize=(max(4.2 * n_cols + 1.2, 6.5), 3.6 * n_rows + 0.6),
                                 squeeze=False, layout="constrained")  # fmt: skip
        values = [s[2][metric] for s in rows.values() if s[2] and s[0] != "diverged" and s[2].get(metric) is not None]
        lo, hi = (min(values), max(values)) if values else (0.0, 1.0)
        norm = matplotlib.colors.Normalize(lo, hi if hi > lo else lo + 1e-12)
        cmap = plt.get_cmap("viridis" if metric == "min_grasp_force_N" else "magma_r")
        for r, backend in enumerate(sweep.backends):
            for c, combo in enumerate(shown):
                ax = grid[r][c]
                picked = [(sweep.point_id(p, backend), p) for p in sweep.points
                          if tuple(repr(p.values[f]) for f in others) == combo]  # fmt: skip
                _panel(ax, picked, rows, metric, drawn, cmap, norm)
                where = ", ".join(f"{f} = {v}" for f, v in zip(others, combo, strict=True))
                ax.set_title(f"{backend}" + (f": {where}" if where else ""), fontsize=9)
        fig.colorbar(matplotlib.cm.ScalarMappable(norm, cmap), ax=grid.ravel().tolist(),
                     label=f"{metric} [{UNITS[metric]}]")  # fmt: skip
        more = f" (first {MAX_PANELS} of {len(combos)} combinations)" if len(combos) > MAX_PANELS else ""
        fig.suptitle(f"{sweep.spec.name}: {metric}{more}\nringed: a finger detached, the object dropped or a tip "
                     "went through; crossed: diverged or failed", fontsize=9)  # fmt: skip

        def save(tmp: Path, fig=fig) -> None:
            fig.savefig(tmp, dpi=100, format="png")

        try:
            written.append(write_atomic(out / f"atlas_{metric}.png", save))
        finally:
            plt.close(fig)
    return written


def _panel(ax, picked, rows, metric, drawn, cmap, norm) -> None:
    from matplotlib.patches import Rectangle

    ok, rings, crosses = [], [], []  # ok: (x, y, value)
    for point_id, point in picked:
        if point_id not in rows:
            continue
        status, _, summary = rows[point_id]
        xy = tuple(a.coordinate(point.values[a.path]) for a in drawn) + (0.0,) * (2 - len(drawn))
        if status != "ok" or summary is None:
            crosses.append(xy)
            continue
        ok.append((*xy, summary[metric]))
        if summary.get("detached") or summary.get("dropped") or summary.get("tip_through"):
            rings.append(xy)
    if all(a.gridded for a in drawn):  # cells: the mean of the draws that share one (random fields beyond)
        cells = {}
        for x, y, v in ok:
            cells.setdefault((x, y), []).append(v)
        for (x, y), vs in cells.items():
            mean = float(np.mean(vs))
            ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1.0, 1.0, color=cmap(norm(mean))))
            r, g, b, _ = cmap(norm(mean))
            ax.annotate(f"{mean:.3g}", (x, y), ha="center", va="center", fontsize=7,
                        color="k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w")  # fmt: skip
        for a, set_lim in zip(drawn, (ax.set_xlim, ax.set_ylim), strict=False):
            set_lim(-0.5, len(a.ticks) - 0.5)
    elif ok:
        ax.scatter([p[0] for p in ok], [p[1] for p in ok], c=[cmap(norm(p[2])) for p in ok], s=36)
    if rings and all(a.gridded for a in drawn):
        for x, y in rings:
            ax.add_patch(Rectangle((x - 0.46, y - 0.46), 0.92, 0.92, fill=False, edgecolor="tab:cyan", linewidth=2.5))
    elif rings:
        ax.scatter(*zip(*rings, strict=True), s=160, facecolors="none", edgecolors="tab:cyan", linewidths=1.5)
    if crosses:
        ax.scatter(*zip(*crosses, strict=True), s=80, marker="x", color="k")
    for a, set_label, set_ticks in zip(drawn, (ax.set_xlabel, ax.set_ylabel), (ax.set_xticks, ax.set_yticks),
                                       strict=False):  # fmt: skip
        set_label(a.label, fontsize=8)
        if a.gridded:
            set_ticks(a.ticks, a.tick_labels, fontsize=7)
    if len(drawn) < 2:
        ax.set_yticks([])
        ax.set_ylim(-0.5, 0.5)
