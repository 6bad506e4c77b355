"""The GUI panel: controls (routed through the sim loop's queue), read-outs, live plots, export.

Every callback is `async def` (viser runs those on its event loop, in order) and only queues
commands; values the sim thread writes back into the panel arrive with event.client None and
are ignored, so the panel never echoes its own updates.
"""

from __future__ import annotations

import io
import math

import numpy as np
import viser
import viser.uplot as uplot

from app.loop import MAX_SPEED, PLOT_WINDOW_S, SAMPLE_DT, SimLoop
from app.scene import HandScene
from control import Gains, Targets, Terms
from control.errors import BlindgraspError, ConfigError
from control.gains import GAIN_BOUNDS, clamp_targets
from control.kinematics import FINGERS
from sim.mismatch import mismatch_angle_deg
from sim.outputs import csv_bytes
from sim.run import TRAJECTORY
from sim.scenario import available_scenarios, load_scenario

PLOT_HZ = 2.0
PLOT_POINTS = 150  # per series: uPlot resends whole arrays, to every viewer
READOUT_HZ = 5.0
AXES = "xyz"


def _parse_list(text: str, n: int, name: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"gain {name}: expected {n} numbers separated by commas, got {text!r}") from None
    if len(values) != n:
        raise ConfigError(f"gain {name}: expected {n} numbers, got {len(values)}")
    return np.array(values)


def export_bytes(data: dict[str, np.ndarray], kind: str) -> bytes:
    """The npz arrays of `blindgrasp run` as a CSV or npz file, in memory."""
    if kind == "csv":
        return csv_bytes(data, TRAJECTORY)
    out = io.BytesIO()
    np.savez(out, **{k: data[k] for k in TRAJECTORY})
    return out.getvalue()


class Panel:
    def __init__(self, server: viser.ViserServer, loop: SimLoop, scene: HandScene) -> None:
        self.server, self.loop, self.scene = server, loop, scene
        self.show_forces = False
        self.show_traces = False
        self._last_readout = -math.inf
        self._last_plot = -math.inf
        self._target_version = -1
        self._notice: str | None = None
        self._gizmo_dragging = 0
        gui = server.gui
        gui.configure_theme(control_width="large")
        self.status = gui.add_markdown("**status**: starting")

        with gui.add_folder("Simulation"):
            self.play = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.step = gui.add_button("Step 10 ms", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
            self.speed = gui.add_slider("Speed (x real time)", min=0.05, max=4.0, step=0.05, initial_value=1.0)
            self.fastest = gui.add_checkbox("As fast as it can", False)
            self.rtf = gui.add_text("Achieved real-time factor", "-", disabled=True)
            self.sim_time = gui.add_text("Simulated time [s]", "0.000", disabled=True)

        with gui.add_folder("Target"):
            gui.add_markdown("Drag the gizmo, or enter x_d and R~_d here: x_d relative to x_M(0), "
                             "R~_d as a rotation of R~(0) about world axes.")  # fmt: skip
            self.offset = gui.add_vector3("x_d - x_M(0) [mm]", (0.0, 0.0, 0.0), step=0.1)
            self.turn = gui.add_vector3("turn of R~_d [deg]", (0.0, 0.0, 0.0), step=0.1)
            self.apply_target = gui.add_button("Apply target")
            self.snap = gui.add_button("Snap target to current virtual frame")
            self.home = gui.add_button("Target = grasp frame")

        with gui.add_folder("Gains (Table I)", expand_by_default=False):
            g = loop.backend.gains
            self.f_d = gui.add_number("f_d [N]", g.f_d, min=GAIN_BOUNDS["f_d"][0], max=GAIN_BOUNDS["f_d"][1], step=0.05)
            self.vec_gains = {
                name: gui.add_vector3(f"{name} (diag)", tuple(getattr(g, name)), step=0.1)
                for name in ("K_px", "K_vx", "K_X", "K_Y")
            }
            self.list_gains = {
                name: gui.add_text(f"{name} [N m s/rad]", ", ".join(f"{v:g}" for v in getattr(g, name)))
                for name in ("C_i", "C_m", "C_t")
            }
            self.table1 = gui.add_button("Reset gains to Table I")

        with gui.add_folder("Terms and display"):
            self.u_s = gui.add_checkbox("u_s: stable grasping (16)", True)
            self.u_x = gui.add_checkbox("u_x: virtual position (18)", True)
            self.u_r = gui.add_checkbox("u_r: virtual attitude (26)", True)
            self.gravity = gui.add_checkbox("Gravity", bool(loop.scenario and loop.scenario.gravity))
            self.forces = gui.add_checkbox("Show F_s / F_x / F_r at the tips", False,
                                           hint="green: grasp, blue: position, red: attitude")  # fmt: skip
            self.traces_box = gui.add_checkbox("Show traces of x and x_M", False)

        with gui.add_folder("Scenario"):
            names = available_scenarios()
            current = loop.scenario.name if loop.scenario else names[0]
            self.scenario = gui.add_dropdown("Preset", names, initial_value=current if current in names else names[0])
            self.run_timeline = gui.add_button("Run the scenario's timeline", icon=viser.Icon.PLAYER_PLAY)

        with gui.add_folder("Mismatch: virtual vs true"):
            self.mismatch = gui.add_markdown("-")

        with gui.add_folder("Plots (rolling 10 s)", expand_by_default=False):
            self.live_plots = gui.add_checkbox(
                "Live plots", True, hint="off saves each viewer about 0.1 MB/s (a lecture hall's Wi-Fi)"
            )
            self.plots = self._make_plots(gui)

        with gui.add_folder("Export"):
            cap = loop.recording.cap
            self.export_note = gui.add_markdown(
                f"A sample every 10 ms of simulated time; the last {cap} ({cap // 6000} min) are kept."
            )
            self.csv = gui.add_button("Download CSV", icon=viser.Icon.DOWNLOAD)
            self.npz = gui.add_button("Download npz", icon=viser.Icon.DOWNLOAD)
        self._wire()

    # -- plots -------------------------------------------------------------------------------
    def _make_plots(self, gui) -> dict[str, viser.GuiUplotHandle]:
        def plot(title, labels, colors, dashed=()):
            series = [uplot.Series(label="t [s]")]
            for k, (label, color) in enumerate(zip(labels, colors, strict=True)):
                series.append(uplot.Series(label=label, stroke=color, width=1.5, dash=[4, 4] if k in dashed else None))
            data = tuple(np.zeros(2, dtype=np.float32) for _ in series)
            return gui.add_uplot(data, tuple(series), title=title, aspect=1.6,
                                 scales={"x": uplot.Scale(time=False, auto=True)})  # fmt: skip

        rgb = ("#d33", "#3a3", "#36d")
        return {
            "fig4": plot(
                "Fig. 4: x_M vs x_d, from x_M(0) [mm]",
                [f"x_M,{a}" for a in AXES] + [f"x_d,{a}" for a in AXES],
                rgb + rgb,
                dashed=(3, 4, 5),
            ),  # fmt: skip
            "fig5": plot(
                "Fig. 5: r~_X, r~_Y vs targets",
                [f"r~_X{a}" for a in AXES]
                + [f"r~_Y{a}" for a in AXES]
                + [f"r~_Xd{a}" for a in AXES]
                + [f"r~_Yd{a}" for a in AXES],
                rgb + ("#c6c", "#fa0", "#0cc") + rgb + ("#c6c", "#fa0", "#0cc"),
                dashed=tuple(range(6, 12)),
            ),  # fmt: skip
            "fig6": plot(
                "Fig. 6: joint velocities [rad/s]",
                [f"q_dot_{k}" for k in range(13)],
                ["#d33"] * 4 + ["#3a3"] * 4 + ["#36d"] * 5,
            ),  # fmt: skip
            "fig7": plot(
                "Fig. 7: object velocity",
                [f"v_{a} [mm/s]" for a in AXES] + [f"w_{a} [rad/s]" for a in AXES],
                rgb + rgb,
                dashed=(3, 4, 5),
            ),  # fmt: skip
            "fig8": plot(
                "Fig. 8: grasp forces [N]", [f"f_{f}" for f in FINGERS] + ["f_d"], rgb + ("#000",), dashed=(3,)
            ),  # fmt: skip
            "energy": plot("Total energy [mJ] (never rises while the target is held)", ["E"], ("#a0a",)),
        }

    def _update_plots(self) -> None:
        w = self.loop.recording.data(-round(PLOT_WINDOW_S / SAMPLE_DT))
        n = len(w["t"])
        if n < 2:
            return
        keep = slice(None, None, max(1, n // PLOT_POINTS))  # uPlot resends everything: thin it
        t = w["t"][keep]
        x_m0 = self.loop.backend.grasp_frame[0]
        data = {
            "fig4": [*((w["x_m"][keep] - x_m0) * 1e3).T, *((w["x_d"][keep] - x_m0) * 1e3).T],
            "fig5": [
                *w["r_virtual"][keep, :, 0].T,
                *w["r_virtual"][keep, :, 1].T,
                *w["r_d"][keep, :, 0].T,
                *w["r_d"][keep, :, 1].T,
            ],  # fmt: skip
            "fig6": [*w["qd"][keep].T],
            "fig7": [*(w["v"][keep] * 1e3).T, *w["omega"][keep].T],
            "fig8": [*w["f"][keep].T, np.full(len(t), self.loop.backend.gains.f_d)],
            "energy": [w["energy"][keep] * 1e3],
        }
        for key, series in data.items():
            self.plots[key].data = (t.astype(np.float32), *(np.asarray(s, dtype=np.float32) for s in series))

    # -- callbacks ---------------------------------------------------------------------------
    def _wire(self) -> None:
        loop = self.loop

        @self.play.on_click
        async def _(event) -> None:
            if loop.running:
                loop.request("pause")
            else:
                loop.request("play")

        @self.step.on_click
        async def _(event) -> None:
            loop.request("step")

        @self.reset.on_click
        async def _(event) -> None:
            loop.request("reset")

        @self.speed.on_update
        async def _(event) -> None:
            if event.client is not None and not self.fastest.value:
                loop.request("speed", self.speed.value)

        @self.fastest.on_update
        async def _(event) -> None:
            loop.request("speed", MAX_SPEED if self.fastest.value else self.speed.value)

        @self.apply_target.on_click
        async def _(event) -> None:
            offset = np.asarray(self.offset.value, dtype=float) * 1e-3
            turn = np.asarray(self.turn.value, dtype=float)
            if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(turn))):
                self._warn(event, "target ignored: not a finite number")
                return
            self._submit_target(event, Targets.from_turn(loop.backend.grasp_frame, offset, turn), "gui")

        @self.snap.on_click
        async def _(event) -> None:
            loop.request("snap_target")

        @self.home.on_click
        async def _(event) -> None:
            self._submit_target(event, Targets(*loop.backend.grasp_frame), "gui")

        @self.scene.target.on_update
        async def _(event) -> None:
            if event.phase == "start":
                self._gizmo_dragging += 1
            elif event.phase == "end":
                self._gizmo_dragging = max(0, self._gizmo_dragging - 1)
            position, wxyz = np.asarray(event.target.position, float), np.asarray(event.target.wxyz, float)
            if not (np.all(np.isfinite(position)) and np.all(np.isfinite(wxyz)) and np.linalg.norm(wxyz) > 0.5):
                self._warn(event, "gizmo pose ignored: not finite")
                return
            try:
                targets = self.scene.targets_from_gizmo(position, wxyz)
            except ConfigError as exc:
                self._warn(event, f"gizmo pose ignored: {exc}")
                return
            self._submit_target(event, targets, "gizmo")

        def gains_changed(name):
            async def cb(event) -> None:
                if event.client is None:
                    return
                try:
                    if name == "f_d":
                        value = float(self.f_d.value)
                    elif name in self.vec_gains:
                        value = np.asarray(self.vec_gains[name].value, dtype=float)
                    else:
                        value = _parse_list(self.list_gains[name].value, len(getattr(Gains(), name)), name)
                    gains = loop.backend.gains.replace(**{name: value})
                except (ConfigError, ValueError) as exc:
                    self._warn(event, str(exc))
                    self._show_gains(loop.backend.gains)
                    return
                loop.request("gains", gains)

            return cb

        self.f_d.on_update(gains_changed("f_d"))
        for name, handle in {**self.vec_gains, **self.list_gains}.items():
            handle.on_update(gains_changed(name))

        @self.table1.on_click
        async def _(event) -> None:
            loop.request("gains", Gains())
            self._show_gains(Gains())

        async def terms_changed(event) -> None:
            loop.request("terms", Terms(self.u_s.value, self.u_x.value, self.u_r.value))

        for box in (self.u_s, self.u_x, self.u_r):
            box.on_update(terms_changed)

        @self.gravity.on_update
        async def _(event) -> None:
            loop.request("gravity", self.gravity.value)

        @self.forces.on_update
        async def _(event) -> None:
            self.show_forces = self.forces.value

        @self.traces_box.on_update
        async def _(event) -> None:
            self.show_traces = self.traces_box.value

        @self.scenario.on_update
        async def _(event) -> None:
            if event.client is None:
                return
            try:
                scenario = load_scenario(self.scenario.value)
            except BlindgraspError as exc:
                self._warn(event, str(exc))
                return
            loop.request("scenario", scenario)
            self._show_gains(scenario.gains)

        @self.run_timeline.on_click
        async def _(event) -> None:
            loop.request("timeline")

        @self.csv.on_click
        async def _(event) -> None:
            self._export(event, "csv")

        @self.npz.on_click
        async def _(event) -> None:
            self._export(event, "npz")

    def _submit_target(self, event, targets: Targets, source: str) -> None:
        clamped, note = clamp_targets(targets, self.loop.backend.grasp_frame)
        self._notice = note
        if note:
            self._warn(event, note)
        self.loop.request_target(clamped, source if note is None else "clamped")

    def _warn(self, event, text: str) -> None:
        self._notice = text
        client = getattr(event, "client", None)
        if client is not None:
            client.add_notification("blindgrasp", text, color="yellow", auto_close_seconds=5.0)

    def _show_gains(self, g: Gains) -> None:
        self.f_d.value = g.f_d
        for name, handle in self.vec_gains.items():
            handle.value = tuple(float(v) for v in getattr(g, name))
        for name, handle in self.list_gains.items():
            handle.value = ", ".join(f"{v:g}" for v in getattr(g, name))

    def _export(self, event, kind: str) -> None:
        data = self.loop.recording.data(names=TRAJECTORY)  # a copy: the sim thread keeps appending
        if len(data["t"]) < 2 or event.client is None:
            return
        event.client.send_file_download(f"blindgrasp_trajectory.{kind}", export_bytes(data, kind),
                                        save_immediately=True)  # fmt: skip

    # -- read-outs (sim thread, at publish time) ------------------------------------------------
    def update(self, now: float) -> None:
        loop = self.loop
        snap = loop.last_snapshot
        if loop.target_version != self._target_version and self._gizmo_dragging == 0:
            self._target_version = loop.target_version
            targets = loop.backend.targets
            if loop.target_source != "gizmo":
                self.scene.set_target(targets)
            offset, turn = targets.as_turn(loop.backend.grasp_frame)
            self.offset.value = tuple(float(v) for v in np.round(offset * 1e3, 4))
            self.turn.value = tuple(float(v) for v in np.round(turn, 4))
        if now - self._last_readout >= 1.0 / READOUT_HZ and snap is not None:
            self._last_readout = now
            self.play.label = "Pause" if loop.running else "Play"
            self.play.icon = viser.Icon.PLAYER_PAUSE if loop.running else viser.Icon.PLAYER_PLAY
            self.rtf.value = f"{loop.achieved_rtf:.2f}" if loop.running else "0 (paused)"
            self.sim_time.value = f"{snap.t:.3f}"
            level = {"ok": "", "warning": "⚠️ ", "error": "⛔ "}[loop.status.level]
            extra = f"  \n⚠️ {self._notice}" if self._notice else ""
            self.status.content = f"**status**: {level}{loop.status.text}{extra}"
            self.mismatch.content = self._mismatch_text(snap)
        if self.live_plots.value and now - self._last_plot >= 1.0 / PLOT_HZ:
            self._last_plot = now
            self._update_plots()

    def _mismatch_text(self, snap) -> str:
        first = self.loop.recording.first or snap
        angle = mismatch_angle_deg(snap.R, first.R, snap.r_virtual, first.r_virtual)
        lines = [
            f"|x - x_M| = **{np.linalg.norm(snap.x - snap.x_m) * 1e3:.2f} mm**, "
            f"true-vs-virtual angle = **{angle:.2f} deg** (relative to t = {first.t:.2f} s)",
            "",
            "| finger | f_j [N] | Δr_j [mm] |",
            "|---|---|---|",
        ]
        for j, name in enumerate(FINGERS):
            flag = " (detached)" if snap.f[j] <= 0 else ""
            lines.append(f"| {name} | {snap.f[j]:.3f}{flag} | {snap.dr[j] * 1e3:.2f} |")
        return "\n".join(lines)
