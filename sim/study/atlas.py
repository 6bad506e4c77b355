"""The mismatch atlas of a sweep: DIR/atlas_<metric>.png, a heat map of a metric (METRICS: a
summary.json key, or a per-finger column of results.csv) over the first
two swept fields, one row of panels per backend and one panel per combination of the other grid
fields (small multiples). Grid values are cells; random draws are dots coloured alike. Points
where a finger detached or the object dropped are ringed (a cell: outlined), points that diverged or raised are
crossed (and have no colour: their metric is not a result). Axes, ticks and titles name the swept
fields in words ("turn of set-point 2 [deg]", "about z", "$f_d$ [N]"); a path the words do not
know is shown as it is.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blindgrasp.control.gains import GAIN_SIZES, GAIN_UNITS
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.output.atomic import write_atomic
from blindgrasp.sim.output.figure_format import FigureFormat

# metric: (words, unit, scale from summary.json's unit to the one shown, whether a larger value is
# better); each stated once here, for the colour bar, the title and the Study folder alike.
METRICS = {
    "mismatch_angle_deg": ("true-vs-virtual angle at the end", "deg", 1.0, False),
    "min_grasp_force_N": ("smallest grasp force $f_j$", "N", 1.0, True),
    "final_position_error_m": ("final $|x_M - x_d|$", "mm", 1e3, False),
    "observer_angle_error_deg": ("observer's angle error at the end", "deg", 1.0, False),
    "observer_angle_error_max_deg": ("observer's largest angle error after 0.1 s", "deg", 1.0, False),
    "observer_position_error_m": ("observer's position error at the end", "mm", 1e3, False),
    "object_angle_error_deg": ("object's angle from $R_{obj,d}$ at the end", "deg", 1.0, False),
    "object_position_error_m": ("object's $|x - x_{obj,d}|$ at the end", "mm", 1e3, False),
    "slip_angle_share_deg": ("slip's share of the true-vs-virtual angle", "deg", 1.0, False),
}
for _finger in FINGERS:  # results.csv's per-finger columns (sim/study/sweep.py FINGER_COLUMNS)
    METRICS[f"roll_m_{_finger}"] = (f"{_finger}'s contact rolled over its face", "mm", 1e3, False)
for _finger in FINGERS:
    METRICS[f"slip_m_{_finger}"] = (f"{_finger}'s slip", "mm", 1e3, False)
# What a sweep draws unless its spec's `atlas` says otherwise (each figure costs about a second):
# the mismatch, the grasp, the virtual frame's error; how well the observer knew the object, and
# how far the object ended from its own set-point.
ATLAS_METRICS = (
    "mismatch_angle_deg",
    "min_grasp_force_N",
    "final_position_error_m",
    "observer_angle_error_deg",
    "object_angle_error_deg",
)


def metric_value(summary: dict | None, metric: str) -> float | None:
    """A metric's value in summary.json's unit (a per-finger one from its list), None without one."""
    if not summary:
        return None
    key, _, finger = metric.rpartition("_") if metric.startswith(("roll_m_", "slip_m_")) else (metric, "", "")
    value = summary.get(key)
    if finger and isinstance(value, list):
        value = value[FINGERS.index(finger)]
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


# a set-point's or a disturbance's field: (words, unit, scale from the scenario's unit to the one shown)
SETPOINT_WORDS = {
    "t": ("time", "s", 1.0),
    "x_offset": ("$x_d - x_M(0)$", "mm", 1e3),
    "x": ("$x_d$", "mm", 1e3),
    "rotation_axis": ("turn axis", None, 1.0),
    "rotation_deg": ("turn", "deg", 1.0),
}
DISTURBANCE_WORDS = {
    "t": ("start", "s", 1.0),
    "duration": ("duration", "s", 1.0),
    "force": ("force", "N", 1.0),
    "torque": ("torque", "N m", 1.0),
}
GAIN_TEX = {
    "f_d": "$f_d$",
    "K_px": "$K_{px}$",
    "K_vx": "$K_{vx}$",
    "K_X": "$K_X$",
    "K_Y": "$K_Y$",
    "C_i": "$C_i$",
    "C_m": "$C_m$",
    "C_t": "$C_t$",
}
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


def field_words(path: str) -> tuple[str, str | None, float]:
    """A sweep field path in words: (words, unit or None, scale from the scenario's unit to the
    unit shown); a path these words do not know: (the path, None, 1)."""
    parts = path.split(".")
    if parts == ["duration"]:
        return "run duration", "s", 1.0
    if parts == ["gravity"]:
        return "gravity", None, 1.0
    if len(parts) == 2 and parts[0] == "terms":
        return ("steering" if parts[1] == "steer" else f"term ${parts[1]}$"), None, 1.0
    if len(parts) == 2 and parts[0] == "gains" and parts[1] in GAIN_SIZES:
        return GAIN_TEX[parts[1]], GAIN_UNITS[parts[1]], 1.0
    table = {"setpoint": SETPOINT_WORDS, "disturbance": DISTURBANCE_WORDS}.get(parts[0]) if len(parts) == 3 else None
    if table and parts[1].isdigit() and parts[2] in table:
        words, unit, scale = table[parts[2]]
        whose = f"set-point {parts[1]}" if parts[0] == "setpoint" else f"push {parts[1]}"
        return f"{words} of {whose}", unit, scale
    return path, None, 1.0


def _component(path: str, n: int, k: int) -> str:
    """Component k of an n-vector field in words: x, y, z for a spatial vector, else its index."""
    spatial = n == 3 and not path.startswith(("gains.C_",))
    return "xyz"[k] if spatial else str(k + 1)


def axis_label(path: str, component: str | None = None) -> str:
    """The label of an axis that shows a field (or one component of it)."""
    words, unit, _ = field_words(path)
    if words == path:
        return path if component is None else f"{path}[{component}]"
    return words + (f", {component}" if component else "") + (f" [{unit}]" if unit else "")


def value_words(path: str, value) -> str:
    """A field's value in words: an axis-aligned turn axis as "about z", gravity as "off" or "along
    -z", numbers in the unit shown, vectors as (a, b, c)."""
    words, unit, scale = field_words(path)
    if isinstance(value, bool):
        if path == "gravity":
            return "on (along -z)" if value else "off"
        return ("on" if value else "off") if path.startswith("terms.") else str(value).lower()
    arr = np.ravel(np.asarray(value, float)) if not isinstance(value, str) else None
    if arr is None or not np.all(np.isfinite(arr)):
        return str(value)
    if path.endswith(".rotation_axis") or path == "gravity":
        lead = "about" if path != "gravity" else "along"
        nonzero = np.flatnonzero(arr)
        if arr.size == 3 and nonzero.size == 1:
            return f"{lead} {'-' if arr[nonzero[0]] < 0 else ''}{'xyz'[nonzero[0]]}"
        return f"{lead} ({', '.join(f'{c:g}' for c in arr)})"
    shown = arr * scale
    text = f"{shown[0]:g}" if shown.size == 1 else f"({', '.join(f'{c:.3g}' for c in shown)})"
    return text if words == path or unit is None else f"{text} {unit}" if shown.size > 1 else text


def _axis(sweep, path: str) -> Axis:
    """How a field is drawn: a grid field's values as equal cells in the order given, a random
    field by its value (a random vector by its component that varies most)."""
    values = [p.values[path] for p in sweep.points]
    if path in sweep.grid_fields:
        distinct = list(dict.fromkeys(map(repr, values)))
        first = {repr(v): v for v in reversed(values)}
        labels = [value_words(path, first[r]) for r in distinct]
        words, unit, _ = field_words(path)
        label = axis_label(path)
        if unit and any(label.endswith(f"{unit}") for label in labels):  # vectors carry their unit: not twice
            label = words
        return Axis(path, label, lambda v: float(distinct.index(repr(v))), list(range(len(distinct))), labels)
    arr = np.array(values, float).reshape(len(values), -1)
    k = int(np.argmax(np.ptp(arr, axis=0)))
    scale = field_words(path)[2]
    label = axis_label(path) if arr.shape[1] == 1 else axis_label(path, _component(path, arr.shape[1], k))
    return Axis(path, label, lambda v: float(np.ravel(v)[k]) * scale)


def write_atlas(sweep, rows: dict, out: Path, fmt: FigureFormat | None = None, metrics=None) -> list[Path]:
    """atlas_<metric>.png (or .pdf, .svg: fmt) for each metric (default ATLAS_METRICS; none for a
    sweep that varies nothing)."""
    if not sweep.fields:
        return []
    fmt = fmt or FigureFormat()
    written = []
    for metric in ATLAS_METRICS if metrics is None else metrics:
        fig = atlas_figure(sweep, rows, metric)
        written.append(write_atomic(out / fmt.name(f"atlas_{metric}"), lambda tmp, fig=fig: fmt.save(fig, tmp)))
    return written


def atlas_figure(sweep, rows: dict, metric: str):
    """The atlas of one metric (a matplotlib Figure): rows as run_sweep keeps them, id -> (status,
    error, summary)."""
    import matplotlib
    from matplotlib.figure import Figure

    axes_fields = sweep.fields[:2]
    others = [f for f in sweep.fields[2:] if f in sweep.grid_fields]
    combos = list(itertools.product(*(list(dict.fromkeys(repr(p.values[f]) for p in sweep.points)) for f in others)))
    shown = combos[:MAX_PANELS]
    drawn = [_axis(sweep, f) for f in axes_fields]
    n_rows, n_cols = len(sweep.backends), len(shown)
    fig = Figure(figsize=(max(4.2 * n_cols + 1.2, 6.5), 3.6 * n_rows + 0.6), layout="constrained")
    grid = fig.subplots(n_rows, n_cols, squeeze=False)
    words, unit, scale, larger_is_better = METRICS[metric]
    values = [metric_value(s[2], metric) for s in rows.values() if s[0] != "diverged"]
    values = [v * scale for v in values if v is not None]
    lo, hi = (min(values), max(values)) if values else (0.0, 1.0)
    norm = matplotlib.colors.Normalize(lo, hi if hi > lo else lo + 1e-12)
    cmap = matplotlib.colormaps["viridis" if larger_is_better else "magma_r"]
    for r, backend in enumerate(sweep.backends):
        for c, combo in enumerate(shown):
            ax = grid[r][c]
            picked = [
                (sweep.point_id(p, backend), p)
                for p in sweep.points
                if tuple(repr(p.values[f]) for f in others) == combo
            ]
            _panel(ax, picked, rows, metric, drawn, cmap, norm, scale)
            shown_values = [
                next(p.values[f] for _, p in picked if repr(p.values[f]) == v) if picked else v
                for f, v in zip(others, combo, strict=True)
            ]
            where = ", ".join(
                f"{axis_label(f)}: {value_words(f, v)}" for f, v in zip(others, shown_values, strict=True)
            )
            ax.set_title(f"{backend}" + (f": {where}" if where else ""), fontsize=9)
    fig.colorbar(matplotlib.cm.ScalarMappable(norm, cmap), ax=grid.ravel().tolist(), label=f"{words} [{unit}]")
    more = f" (first {MAX_PANELS} of {len(combos)} combinations)" if len(combos) > MAX_PANELS else ""
    fig.suptitle(
        f"{sweep.spec.name}: {words} [{unit}] ({metric}){more}\nringed: a finger detached, the object "
        "dropped or a tip went through; crossed: diverged or failed",
        fontsize=9,
    )
    return fig


def _panel(ax, picked, rows, metric, drawn, cmap, norm, scale: float = 1.0) -> None:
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
        value = metric_value(summary, metric)
        if value is None:  # a summary without it (a run too short for it): no colour, not a failure
            continue
        ok.append((*xy, value * scale))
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
            ax.annotate(
                f"{mean:.3g}",
                (x, y),
                ha="center",
                va="center",
                fontsize=7,
                color="k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w",
            )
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
    for a, set_label, set_ticks in zip(
        drawn, (ax.set_xlabel, ax.set_ylabel), (ax.set_xticks, ax.set_yticks), strict=False
    ):
        set_label(a.label, fontsize=8)
        if a.gridded:
            set_ticks(a.ticks, a.tick_labels, fontsize=7)
    if len(drawn) < 2:
        ax.set_yticks([])
        ax.set_ylim(-0.5, 0.5)
