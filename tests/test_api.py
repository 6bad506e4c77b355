"""The Python API (app/api.py): the same inputs and outputs as the command line; the examples run."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import tomli_w

import blindgrasp
from blindgrasp.app import api
from blindgrasp.app.cli import main
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.paths import SWEEPS
from blindgrasp.sim.run import TRAJECTORY
from blindgrasp.sim.study.sweep import TIMING_KEYS, SweepError, load_sweep
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def assert_same_summary(a: dict, b: dict) -> None:
    """Every key but the timings equal (numbers to 1e-12)."""
    assert list(a) == list(b)
    for key in a:
        if key in TIMING_KEYS:
            continue
        if isinstance(a[key], float) and isinstance(b[key], float):
            assert math.isclose(a[key], b[key], rel_tol=1e-12, abs_tol=1e-12), key
        else:
            assert a[key] == b[key], key


def test_run_gives_the_cli_summary_and_arrays(tmp_path):
    assert main(["run", "--scenario", "paper-steps", "--duration", "0.3", "--out", str(tmp_path), "--no-figures"]) == 0
    result = blindgrasp.run("paper-steps", "mujoco", duration=0.3)
    assert_same_summary(result.summary, json.loads((tmp_path / "summary.json").read_text()))
    npz = np.load(tmp_path / "trajectory.npz")
    for name in TRAJECTORY:
        np.testing.assert_array_equal(result.data[name], npz[name], err_msg=name)
    assert list(tmp_path.iterdir()) and not list(Path.cwd().glob("summary.json"))  # the API wrote nothing


def test_run_takes_the_cli_overrides(tmp_path):
    args = ["--scenario", "tap", "--duration", "0.1", "--dt", "5e-4", "--control-every", "2", "--gravity=-x", "--u-g"]
    assert main(["run", *args, "--out", str(tmp_path), "--no-figures"]) == 0
    result = api.run("tap", duration=0.1, dt=5e-4, control_every=2, gravity="-x", u_g=True)
    assert result.summary["steps"] == 200  # 0.1 s at 0.5 ms
    assert result.scenario.terms.u_g and result.scenario.gravity[0] < 0
    assert_same_summary(result.summary, json.loads((tmp_path / "summary.json").read_text()))
    plain = api.run("tap", duration=0.1)
    assert plain.summary["steps"] == 400 and plain.summary != result.summary


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"dt": 1.0}, "dt="),
        ({"duration": 0.0}, "duration="),
        ({"control_every": 0}, "control_every="),
        ({"gravity": "up"}, "gravity="),
        ({"backend": "both"}, "backend="),
    ],
)
def test_run_refuses_what_the_cli_refuses(kwargs, named):
    with pytest.raises(ConfigError, match=named):
        api.run("hold", **kwargs)


def test_a_packaged_sweep_resolves_by_name(tmp_path):
    sweep = load_sweep("rotation-steps")
    assert sweep.spec == SWEEPS / "rotation-steps.toml" and len(sweep.points) == 24  # 8 angles x 3 axes
    with pytest.raises(SweepError, match="packaged sweeps: rotation-steps, squeeze-and-push"):
        load_sweep("no-such-sweep")
    # A path is a path: never replaced by the packaged spec of its name.
    with pytest.raises(SweepError, match="no such sweep spec"):
        load_sweep(tmp_path / "rotation-steps.toml")


def tiny_spec(folder: Path) -> Path:
    spec = folder / "tiny.toml"
    spec.write_text(
        tomli_w.dumps(
            {"scenario": "paper-steps", "backends": ["mujoco"], "duration": 0.1, "grid": {"gains.f_d": [0.5, 1.0]}}
        )
    )
    return spec


def test_sweep_gives_the_cli_rows(tmp_path):
    spec = tiny_spec(tmp_path)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "cli"), "--workers", "1", "--no-figures"]) == 0
    with open(tmp_path / "cli" / "results.csv", newline="") as f:
        cli_rows = list(csv.DictReader(f))
    result = blindgrasp.sweep(spec, workers=1)  # in a temporary folder
    assert result.out is None and [r["id"] for r in result.rows] == ["0000", "0001"]
    assert [r["gains.f_d"] for r in result.rows] == [0.5, 1.0]
    for row, text in zip(result.rows, cli_rows, strict=True):
        assert set(row) == set(text) and row["status"] == "ok"
        for key, value in row.items():
            if key in TIMING_KEYS or value is None or isinstance(value, bool | str):
                continue
            if isinstance(value, list):  # per finger (roll_m, slip_m): a JSON list in results.csv
                np.testing.assert_allclose(value, json.loads(text[key]), rtol=1e-12, atol=1e-12, err_msg=key)
                continue
            assert math.isclose(value, float(text[key]), rel_tol=1e-12, abs_tol=1e-12), key
    again = blindgrasp.sweep(spec, tmp_path / "cli", workers=1)  # the CLI's folder: resumed, nothing ran
    assert again.report.skipped == 2 and again.report.done == 0 and len(again.rows) == 2


def test_start_app_calls_the_hook_on_each_view():
    seen, got = [], threading.Event()

    def hook(view) -> None:
        seen.append((view.t, view.snapshot.f.copy()))
        if len(seen) >= 3:
            got.set()

    app = blindgrasp.start_app("hold", port=free_port(), on_view=hook)
    try:
        assert got.wait(300), "no view was published"
        assert app.url.startswith("http://127.0.0.1:")
    finally:
        app.stop()
    times = [t for t, _ in seen]
    assert times == sorted(times) and all(f.shape == (3,) for _, f in seen)


def test_version_and_a_light_import():
    assert main(["--version"]) == 0
    code = (
        "import sys, blindgrasp; print(blindgrasp.__version__, 'blindgrasp.app.api' in sys.modules, "
        "'mujoco' in sys.modules, 'viser' in sys.modules); blindgrasp.run; "
        "print('blindgrasp.app.api' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.split() == [blindgrasp.__version__, "False", "False", "False", "True"]
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        blindgrasp.nope  # noqa: B018


def example(name: str, *args: str, cwd: Path) -> str:
    env = os.environ | {"PYTHONPATH": str(ROOT)}  # this clone's blindgrasp, whatever is installed
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_example_plot_run(tmp_path):
    out = example("plot_run.py", "--duration", "0.3", "--out", "run.png", cwd=tmp_path)
    assert "301 samples" in out
    assert (tmp_path / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_example_small_sweep(tmp_path):
    out = example("small_sweep.py", "--out", "f_d", "--duration", "0.1", cwd=tmp_path)
    lines = out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["0000", "0001"] and all(line.endswith("(ok)") for line in lines)
    assert (tmp_path / "f_d" / "results.csv").is_file()


def test_example_custom_readout(tmp_path):
    out = example("custom_readout.py", "--seconds", "1", "--port", str(free_port()), cwd=tmp_path)
    last = out.splitlines()[-1]
    assert int(last.split()[0]) > 0 and "sum of f_j" in last and "nan" not in last
