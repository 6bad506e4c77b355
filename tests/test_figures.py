"""The headless figures: formats and resolution, Fig. 5's attitude error in degrees, the set-point
markers, mathtext labels, Fig. 8's squeeze note, the atlas axes in words, and no process state
changed by importing the modules that draw."""

from __future__ import annotations

import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blindgrasp.app.cli import main
from blindgrasp.sim.backends import make_backend
from blindgrasp.sim.output import figures
from blindgrasp.sim.output.figure_format import FigureFormat
from blindgrasp.sim.run import SETTLE_S, run_scenario
from blindgrasp.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
STEPS = (0.4, 0.8)  # s: a 2 mm step of x_d, then a 1 degree turn of R~_d
SCENARIO = f"""name = "figure-steps"
duration = 1.2
[[setpoint]]
t = 0.0
[[setpoint]]
t = {STEPS[0]}
x_offset = [0.0, 0.002, 0.0]
[[setpoint]]
t = {STEPS[1]}
x_offset = [0.0, 0.002, 0.0]
rotation_axis = [0.0, 0.0, 1.0]
rotation_deg = 1.0
"""
MAGIC = {"png": b"\x89PNG", "pdf": b"%PDF"}


@pytest.fixture(scope="module")
def scenario_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("figures") / "figure-steps.toml"
    path.write_text(SCENARIO)
    return path


@pytest.fixture(scope="module")
def run(scenario_path):
    return run_scenario(load_scenario(scenario_path), make_backend("mujoco")).data


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:4] == MAGIC["png"]
    return struct.unpack(">II", head[16:24])


def is_format(path: Path, fmt: str) -> bool:
    head = path.read_bytes()[:400]
    return b"<svg" in head if fmt == "svg" else head.startswith(MAGIC[fmt])


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_each_format_writes_files_of_that_format(run, tmp_path, fmt):
    written = figures.write_figures(run, tmp_path, 1.0, "t", FigureFormat(fmt, 72))
    assert [p.name for p in written] == [f"{stem}.{fmt}" for stem in figures.FIGURES]
    assert all(is_format(p, fmt) for p in written)
    assert sorted(tmp_path.iterdir()) == sorted(written)  # nothing else (no temporary file) is left


def test_the_cli_writes_the_format_and_dpi_asked_and_refuses_a_dpi_out_of_range(scenario_path, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--scenario", str(scenario_path), "--duration", "0.1", "--out", str(out)]
    assert main([*args, "--dpi", "60"]) == 0
    low = png_size(out / "fig8_grasp_forces.png")
    assert main([*args, "--dpi", "120"]) == 0
    high = png_size(out / "fig8_grasp_forces.png")
    assert high[0] == pytest.approx(2 * low[0], abs=2) and high[1] == pytest.approx(2 * low[1], abs=2)
    for bad in (["--dpi", "49"], ["--dpi", "601"], ["--dpi", "nan"], ["--figure-format", "tiff"]):
        fresh = tmp_path / "bad"
        assert main([*args[:-1], str(fresh), *bad]) == 2, bad
        assert not fresh.exists()  # refused before anything ran or was written
        assert bad[0] in capsys.readouterr().err


def test_a_figure_format_out_of_range_is_a_config_error():
    from blindgrasp.control.errors import ConfigError

    for fmt, dpi in (("tiff", 100), ("png", 10), ("png", 1000), ("png", float("inf")), ("png", True)):
        with pytest.raises(ConfigError):
            FigureFormat(fmt, dpi)


def test_fig5_first_panel_is_the_attitude_error_in_degrees(run):
    fig = figures.fig5({"": run}, "t")
    top, cosines = fig.axes[:2]
    (error,) = [line for line in top.lines if line.get_gid() == "attitude_error"]
    t, deg = error.get_data()
    after = int(np.searchsorted(t, STEPS[1] - 1e-9))  # the first sample with the turned set-point
    assert 0.8 < deg[after] < 1.2  # the 1 degree step, in degrees
    assert deg[after - 1] < 0.5 and deg[-1] < 0.5  # before it, and once the frame has followed
    assert "deg" in top.get_ylabel()
    assert cosines.get_ylim() == (-1.1, 1.1)  # the paper's direction cosines below


def test_setpoint_changes_are_marked_on_every_panel(run):
    np.testing.assert_allclose(figures.setpoint_times(run), STEPS, atol=1e-9)
    for make in (figures.fig4, figures.fig5, figures.fig6, figures.fig7, figures.mismatch):
        fig = make({"": run}, "t")
        for ax in fig.axes:
            marks = sorted(line.get_xdata()[0] for line in ax.lines if line.get_gid() == "setpoint")
            np.testing.assert_allclose(marks, STEPS, atol=1e-9, err_msg=make.__name__)


def test_labels_use_mathtext(run):
    drawn = {
        "fig4": figures.fig4({"": run}, "t"),
        "fig5": figures.fig5({"": run}, "t"),
        "fig6": figures.fig6({"": run}, "t"),
        "fig7": figures.fig7({"": run}, "t"),
        "fig8": figures.fig8({"": run}, "t", 1.0),
        "mismatch": figures.mismatch({"": run}, "t"),
    }
    texts = {}
    for name, fig in drawn.items():
        for ax in fig.axes:
            legend = ax.get_legend()
            texts[name] = (
                texts.get(name, [])
                + [ax.get_ylabel(), ax.get_xlabel(), ax.get_title()]
                + ([t.get_text() for t in legend.get_texts()] if legend else [])
            )
    plain = re.compile(r"r~|q_dot|x_M|x_d|f_d|w_[xyz]")  # the old plain-text names
    for name, found in texts.items():
        outside = [re.sub(r"\$[^$]*\$", "", t) for t in found]
        assert not [t for t in outside if plain.search(t)], (name, found)
    assert "$x_{M,x}$ [mm]" in texts["fig4"] and "$t$ [s]" in texts["fig4"]
    assert r"$\dot q_1$" in texts["fig6"] and r"$\omega_x$" in texts["fig7"]
    assert r"$\angle(\tilde R,\ \tilde R_d)$" in texts["fig5"]
    assert r"$\angle(R\,R(0)^T,\ \tilde R\,\tilde R(0)^T)$" in texts["mismatch"]


def test_fig8_explains_f_d_by_the_squeeze_of_16(run):
    dist, asked, pressing, sum_r = figures.squeeze_asked(run, 1.0)
    after = run["t"] >= SETTLE_S
    assert sum_r == pytest.approx(0.03)
    assert np.all((dist[after] > 0.015) & (dist[after] < 0.021))  # the tips sit 15-21 mm from x_M, not 30 mm
    np.testing.assert_allclose(asked, dist / sum_r)  # f_d |x_0j - x_M| / sum r, f_d = 1 N
    # the squeeze's part along each face normal is what the contact carries (within 0.05 N once settled)
    assert np.median(np.abs(pressing[after] - run["f"][after])) < 0.05
    fig = figures.fig8({"": run}, "t", 1.0)
    (note,) = fig.axes[0].texts
    assert "not a force" in note.get_text() and r"\Sigma_k r_k$ = 30 mm" in note.get_text()
    assert len([line for line in fig.axes[0].lines if line.get_gid() == "squeeze"]) == 3


def test_atlas_axes_in_words(tmp_path):
    from blindgrasp.sim.study.atlas import ATLAS_METRICS, axis_label, value_words, write_atlas
    from blindgrasp.sim.study.sweep import Point, Sweep

    assert value_words("setpoint.2.rotation_axis", [0.0, 0.0, 1.0]) == "about z"
    assert value_words("setpoint.2.rotation_axis", [0.0, -1.0, 0.0]) == "about -y"
    assert axis_label("gains.f_d") == "$f_d$ [N]"
    assert axis_label("setpoint.2.rotation_deg") == "turn of set-point 2 [deg]"
    assert axis_label("disturbance.0.force", "x") == "force of push 0, x [N]"
    assert axis_label("no.such.path") == "no.such.path"  # the fall-back: the path itself
    assert value_words("gravity", False) == "off"

    fields = ("setpoint.2.rotation_deg", "setpoint.2.rotation_axis")
    points = [
        Point(i, {fields[0]: deg, fields[1]: axis}, {})
        for i, (deg, axis) in enumerate((d, a) for a in ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]) for d in (-1.0, 1.0))
    ]
    sweep = Sweep(tmp_path / "spec.toml", ("mujoco",), fields, fields, points)
    summary = {"mismatch_angle_deg": 3.0, "min_grasp_force_N": 0.4, "final_position_error_m": 2e-4}
    rows = {sweep.point_id(p, "mujoco"): ("ok", None, summary) for p in points}
    drawn = []

    class Keep(FigureFormat):
        def save(self, fig, tmp) -> None:
            drawn.append(fig)
            super().save(fig, tmp)

    written = write_atlas(sweep, rows, tmp_path, Keep("svg", 72))
    assert [p.name for p in written] == [f"atlas_{m}.svg" for m in ATLAS_METRICS]
    ax = drawn[0].axes[0]
    assert ax.get_xlabel() == "turn of set-point 2 [deg]" and ax.get_ylabel() == "turn axis of set-point 2"
    assert [t.get_text() for t in ax.get_yticklabels()] == ["about x", "about z"]
    assert "true-vs-virtual angle" in drawn[0].axes[-1].get_ylabel()  # the colour bar


def test_importing_the_drawing_modules_changes_no_process_state():
    code = (
        "import sys, matplotlib\n"
        "before = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "import blindgrasp.sim.output.figures, blindgrasp.sim.study.atlas, blindgrasp.sim.study.limits\n"
        "import blindgrasp.sim.study.squeeze, blindgrasp.sim.study.compare\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "assert dict.__getitem__(matplotlib.rcParams, 'backend') == before, 'backend switched'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
