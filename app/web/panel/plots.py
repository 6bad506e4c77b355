"""The Plots folder: the mismatch, the paper's Figs. 4-8 and the energy over a rolling 10 s window.

uPlot resends whole arrays on every assignment, to every viewer: the data is computed once per
publish for all viewers (plot_data), thinned to PLOT_POINTS, at PLOT_HZ. A vertical line marks
the instant shown while rewound, another where branches began.

The x-axis is time relative to the instant shown, in [-10 s, 0]. viser's chart keeps its x-range
relative to the data's span from one update to the next: with absolute times that range drifted
away from the data (a 1 s wide window seconds behind it, every chart drawn empty). A fixed x-range
does not drift, but then a chart made when its tab is shown could keep the axes it computed before
it had a size (no ticks at all): the automatic range, moving a little with each update, recomputes them.
"""

from __future__ import annotations

import numpy as np
import viser.uplot as uplot

from blindgrasp.app.loop.simloop import PLOT_WINDOW_S, SAMPLE_DT, LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.app.web.panel.readouts import steers_object
from blindgrasp.app.web.scene import FRAME_COLORS
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.explain import object_error
from blindgrasp.sim.mismatch import mismatch_angle_deg
from blindgrasp.sim.views import ESTIMATED_FORCE_COLORS, FINGER_COLORS

PLOT_HZ = 2.0
PLOT_POINTS = 150  # per series
AXES = "xyz"
RGB = ("#d33", "#3a3", "#36d")
HEX = {k: "#" + "".join(f"{v:02x}" for v in c) for k, c in FRAME_COLORS.items()}
FINGER_HEX = tuple("#" + "".join(f"{v:02x}" for v in c) for c in FINGER_COLORS)
ESTIMATED_HEX = tuple("#" + "".join(f"{v:02x}" for v in c) for c in ESTIMATED_FORCE_COLORS)
PLOTS = {  # name -> (title, series labels, colours, dashed series)
    "object": (  # shown while the set-points steer the object
        "Object vs its set-point (steering the object)",
        ["angle [deg]", "distance [mm]", "estimated vs true [deg]"],
        (HEX["target"], HEX["true"], HEX["estimated"]),
        (1,),
    ),
    "mismatch": (
        "Mismatch: true vs virtual (angle from the grasp-time offset)",
        ["angle [deg]", "|x - x_M| [mm]", "|x_M - x_d| [mm]"],
        (HEX["virtual"], HEX["true"], HEX["target"]),
        (1,),
    ),
    "observer": (
        "Estimated vs true, virtual vs true (blind: from q, q_dot alone) [deg]",
        ["estimated vs true [deg]", "virtual vs true [deg]"],
        (HEX["estimated"], HEX["virtual"]),
        (),
    ),
    # The forces observer (control/force_observer.py): each finger's normal and tangential force,
    # estimated (dashed, paler: as its arrow) against the truth, in the face's axes (force_series).
    "forces": (
        "Contact force: estimated vs true",
        [f"f_n,{f} true [N]" for f in FINGERS]
        + [f"f_n,{f} est. [N]" for f in FINGERS]
        + [f"|f_t|,{f} true [N]" for f in FINGERS]
        + [f"|f_t|,{f} est. [N]" for f in FINGERS],
        FINGER_HEX + ESTIMATED_HEX + FINGER_HEX + ESTIMATED_HEX,
        (3, 4, 5, 9, 10, 11),
    ),
    "fig4": (
        "Fig. 4: x_M vs x_d, from x_M(0) [mm]",
        [f"x_M,{a}" for a in AXES] + [f"x_d,{a}" for a in AXES],
        RGB + RGB,
        (3, 4, 5),
    ),
    "fig5": (
        "Fig. 5: r~_X, r~_Y vs targets",
        [f"r~_X{a}" for a in AXES]
        + [f"r~_Y{a}" for a in AXES]
        + [f"r~_Xd{a}" for a in AXES]
        + [f"r~_Yd{a}" for a in AXES],
        RGB + ("#c6c", "#fa0", "#0cc") + RGB + ("#c6c", "#fa0", "#0cc"),
        tuple(range(6, 12)),
    ),
    "fig6": (
        "Fig. 6: joint velocities [rad/s]",
        [f"q_dot_{k}" for k in range(13)],
        ("#d33",) * 4 + ("#3a3",) * 4 + ("#36d",) * 5,
        (),
    ),
    "fig7": (
        "Fig. 7: object velocity",
        [f"v_{a} [mm/s]" for a in AXES] + [f"w_{a} [rad/s]" for a in AXES],
        RGB + RGB,
        (3, 4, 5),
    ),
    "fig8": ("Fig. 8: grasp forces [N]", [f"f_{f}" for f in FINGERS] + ["f_d"], RGB + ("#000",), (3,)),
    "energy": ("Total energy [mJ] (never rises while the target is held)", ["E"], ("#a0a",), ()),
    "models": (
        "MuJoCo vs the paper's model",
        ["|dx_M| [mm]", "|dx| [mm]", "attitude [deg]"]
        + [f"f_{f} mujoco [N]" for f in FINGERS]
        + [f"f_{f} paper [N]" for f in FINGERS],
        ("#a0a", "#08c", "#f80") + RGB + RGB,
        (6, 7, 8),
    ),
}
GHOST_COLUMNS = ("x_m", "x", "R", "f")
ESTIMATE_COLUMNS = ("R_est", "f_est", "f_true")  # plotted where the recording has them (the observers' estimates)
# Angles are never negative: the y-axis stops at 0, so a sample without an estimate, drawn at OFF,
# falls below it (clipped, as the markers are) and every value stays finite (see _with_markers).
Y_SCALES = {
    # The angle and |x_M - x_d| are 0 at the grasp and while a target is held: padded below 0 (no
    # soft limit there), so that a zero line is drawn inside the chart, not on its bottom border.
    "mismatch": {
        "y": uplot.Scale(
            range={
                "min": {"pad": 0.1, "soft": 0.0, "mode": 0},
                "max": {"pad": 0.1, "soft": 0.0, "mode": 3},
            }
        )
    },
    "object": {
        "y": uplot.Scale(
            range={
                "min": {"pad": 0.1, "soft": 0.0, "mode": 3, "hard": 0.0},
                "max": {"pad": 0.1, "soft": 0.0, "mode": 3},
            }
        )
    },
    "observer": {
        "y": uplot.Scale(
            range={
                "min": {"pad": 0.1, "soft": 0.0, "mode": 3, "hard": 0.0},
                "max": {"pad": 0.1, "soft": 0.0, "mode": 3},
            }
        )
    },
}
MARKERS = (("shown", "#000"), ("branch", "#f80"))
T_LABEL = "t - t shown [s]"  # the x-axis: seconds before the instant shown (the present when live)


def _series(w: dict, view: LoopView, name: str) -> list[np.ndarray]:
    x_m0 = view.grasp_frame[0]
    if name == "mismatch":
        ref = view.references.get(view.primary, view.snapshot)
        angle = mismatch_angle_deg(w["R"], ref.R, w["r_virtual"], ref.r_virtual)
        return [
            angle,
            np.linalg.norm(w["x"] - w["x_m"], axis=1) * 1e3,
            np.linalg.norm(w["x_m"] - w["x_d"], axis=1) * 1e3,
        ]
    if name == "observer":
        ref = view.references.get(view.primary, view.snapshot)
        virtual = mismatch_angle_deg(w["R"], ref.R, w["r_virtual"], ref.r_virtual)
        if "R_est" not in w:
            return [np.full(len(w["t"]), OFF), virtual]
        estimated = rotation_angle_deg(w["R_est"] @ np.swapaxes(w["R"], -1, -2))
        return [np.where(np.isfinite(estimated), estimated, OFF), virtual]
    if name == "object":
        ref = view.references.get(view.primary, view.snapshot)
        angle, distance = object_error(w["x"], w["R"], w["x_d"], w["r_d"], ref)
        estimated = np.full(len(w["t"]), OFF)
        if "R_est" in w:
            turn = rotation_angle_deg(w["R_est"] @ np.swapaxes(w["R"], -1, -2))
            estimated = np.where(np.isfinite(turn), turn, OFF)
        return [angle, distance * 1e3, estimated]
    if name == "models":
        if "paper:x_m" not in w:
            return [np.full(len(w["t"]), np.nan)] * 9
        turn = mismatch_angle_deg(w["R"], w["paper:R"], np.eye(3), np.eye(3))
        return [
            np.linalg.norm(w["x_m"] - w["paper:x_m"], axis=1) * 1e3,
            np.linalg.norm(w["x"] - w["paper:x"], axis=1) * 1e3,
            turn,
            *w["f"].T,
            *w["paper:f"].T,
        ]
    if name == "forces":
        return force_series(w)
    if name == "fig4":
        return [*((w["x_m"] - x_m0) * 1e3).T, *((w["x_d"] - x_m0) * 1e3).T]
    if name == "fig5":
        r, d = w["r_virtual"], w["r_d"]
        return [*r[:, :, 0].T, *r[:, :, 1].T, *d[:, :, 0].T, *d[:, :, 1].T]
    if name == "fig6":
        return [*w["qd"].T]
    if name == "fig7":
        return [*(w["v"] * 1e3).T, *w["omega"].T]
    if name == "fig8":
        return [*w["f"].T, np.full(len(w["t"]), view.settings.gains.f_d)]
    return [w["energy"] * 1e3]


def force_series(w: dict) -> list[np.ndarray]:
    """The "forces" plot's 12 series: f_n true, f_n estimated, |f_t| true, |f_t| estimated, each per
    finger, from the recorded f_true and f_est (N, 3, 3: finger, n / t1 / t2); 0 where there is no
    estimate (before the grasp, or a recording without it: a NaN would blank the whole chart)."""
    n = len(w["t"])
    if "f_est" not in w or "f_true" not in w:
        return [np.zeros(n)] * 12
    true, est = np.asarray(w["f_true"], dtype=float), np.nan_to_num(np.asarray(w["f_est"], dtype=float), nan=0.0)
    t_true, t_est = np.linalg.norm(true[:, :, 1:], axis=2), np.linalg.norm(est[:, :, 1:], axis=2)
    return [*true[:, :, 0].T, *est[:, :, 0].T, *t_true.T, *t_est.T]


MARKER_SCALE = "marker"  # the markers' own y-scale, fixed to [0, 1]: a marker line is 1 at its time, -1 elsewhere
OFF = -1.0  # below the marker scale's range: clipped, not drawn


def _with_markers(t: np.ndarray, series: list[np.ndarray], marks: dict[str, list[float]]):
    """Insert three rows at each marker time and a series per marker kind that is OFF
    everywhere but for a stroke up and down at its times: uPlot draws a vertical line there.

    Every value stays finite. viser sends uPlot's data as float64 arrays, where a gap can only
    be a NaN, and a NaN in any series makes uPlot's automatic y-range NaN: the whole chart then
    draws nothing. The other series take their interpolated value at the inserted rows."""
    values = np.array(series, dtype=np.float64)
    cols = np.full((len(MARKERS), len(t)), OFF)
    for k, (kind, _) in enumerate(MARKERS):
        for m in marks.get(kind, ()):
            if not t.size or m < t[0] or m > t[-1]:
                continue
            at = int(np.searchsorted(t, m))
            here = np.array([np.interp(m, t, v) for v in values])[:, None]
            t = np.insert(t, at, (m, m, m))
            values = np.insert(values, [at] * 3, here, axis=1)
            cols = np.insert(cols, [at] * 3, OFF, axis=1)
            cols[k, at + 1] = 1.0
    return t, [*values, *cols]


def plot_data(view: LoopView, recording) -> dict[str, tuple]:
    """Each plot's uPlot data for the 10 s before the instant shown (one computation for all
    viewers); its times are relative to that instant (T_LABEL)."""
    end = recording.search("t", view.shown_t + 1e-9) + 1 if len(recording) else 0
    names = ["t", "x", "R", "x_m", "x_d", "r_virtual", "r_d", "qd", "v", "omega", "f", "energy"]
    if len(view.snapshots) > 1:
        names += [f"{view.ghost}:{k}" for k in GHOST_COLUMNS]
    names += [k for k in ESTIMATE_COLUMNS if k in recording.shapes]
    w = recording.data(max(0, end - round(PLOT_WINDOW_S / SAMPLE_DT)), end, names=names)
    n = len(w["t"])
    if n < 2:
        return {}
    step = max(1, n // PLOT_POINTS)
    keep = slice((n - 1) % step, None, step)  # thinned from the end: the lines reach the instant shown
    w = {k: v[keep] for k, v in w.items()}
    marks = {"shown": [view.shown_t] if view.mode != "live" else [], "branch": list(view.branches)}
    out = {}
    for name in PLOTS:
        if (name == "models" and len(view.snapshots) < 2) or (name == "object" and not steers_object(view)):
            continue
        t, series = _with_markers(w["t"].astype(np.float64), _series(w, view, name), marks)
        out[name] = ((t - view.shown_t).astype(np.float32), *(np.asarray(s, dtype=np.float32) for s in series))
    return out


def kept_if_unchanged(new: dict, last: dict) -> dict:
    """`new` plot data with each plot equal to its `last` data replaced by that very tuple: a panel
    sends a plot only when it is not the one it sent (a paused app's plots do not change, and uPlot
    would be sent them whole at PLOT_HZ, ~0.1 MB/s a viewer for nothing, each redrawn by the page)."""

    def same(a, b) -> bool:
        if b is None or len(a) != len(b):
            return False
        return all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b, strict=True))  # (NaN: a gap)

    return {name: last[name] if same(data, last.get(name)) else data for name, data in new.items()}


# viser shows a chart's "Expand plot" button in its top right corner while the mouse is on it, over
# the end of a title that fills the line (the titles looked cut off): each title keeps clear of it
# on both sides (centred), a long one wrapping onto a second line.
TITLE_CSS = "<style>.uplot-container .uplot .u-title { padding-left: 34px; padding-right: 34px; }</style>"


class PlotsFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Plots (rolling 10 s)"):
            gui.add_html(TITLE_CSS)
            self.live = gui.add_checkbox(
                "Live plots", True, hint="off saves this viewer about 0.1 MB/s (a lecture hall's Wi-Fi)"
            )
            self.plots = {}
            self._sent: dict[str, tuple] = {}  # each plot's data as last sent to this viewer
            for name, (title, labels, colors, dashed) in PLOTS.items():
                series = [uplot.Series(label=T_LABEL)]
                for k, (label, color) in enumerate(zip(labels, colors, strict=True)):
                    series.append(
                        uplot.Series(label=label, stroke=color, width=1.5, dash=[4, 4] if k in dashed else None)
                    )
                for label, color in MARKERS:
                    series.append(uplot.Series(label=label, stroke=color, width=1.0, scale=MARKER_SCALE))
                times = np.array([-PLOT_WINDOW_S, 0.0], dtype=np.float32)
                data = (times, *(np.zeros(2, dtype=np.float32) for _ in series[1:]))
                self.plots[name] = gui.add_uplot(
                    data,
                    tuple(series),
                    title=title,
                    aspect=1.6,
                    # y: wide enough for "-0.0025" and "18.7215" (the default 50 px cut their first digits)
                    axes=(uplot.Axis(label=T_LABEL, labelSize=16, labelGap=0), uplot.Axis(size=64)),
                    padding=(10, 24, 0, 0),  # top: room for the highest tick's label
                    scales={
                        "x": uplot.Scale(time=False, auto=True),
                        MARKER_SCALE: uplot.Scale(auto=False, range=(0.0, 1.0)),
                        **Y_SCALES.get(name, {}),
                    },
                    visible=self._wanted(name, panel.view),
                )

    @property
    def wants_plots(self) -> bool:
        return bool(self.live.value)

    @staticmethod
    def _wanted(name: str, view: LoopView) -> bool:
        """Whether a plot is shown: the models' with two models, the object's while it is steered."""
        if name == "models":
            return len(view.snapshots) > 1
        if name == "object":
            return steers_object(view)
        return True

    def update(self, view: LoopView, shared: Shared) -> None:
        for name in ("models", "object"):
            wanted = self._wanted(name, view)
            if self.plots[name].visible != wanted:
                self.plots[name].visible = wanted
        if shared.plots and self.live.value:
            for name, data in shared.plots.items():
                if self._sent.get(name) is not data:
                    self.plots[name].data = data
                    self._sent[name] = data
