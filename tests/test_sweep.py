"""`blindgrasp sweep`: the spec (fields, product, validation), the outputs, resume and Ctrl+C, a
point that fails as a row, and the same results.csv from one process, two workers and Ray."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import blindgrasp.sim.run as run_module
from blindgrasp.app.cli import main
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.backends.checks import StopReason
from blindgrasp.sim.run import SUMMARY_KEYS, RunResult
from blindgrasp.sim.scenario import load_scenario
from blindgrasp.sim.study import pool
from blindgrasp.sim.study.atlas import METRICS, atlas_figure
from blindgrasp.sim.study.pool import Engine, Task, run_task
from blindgrasp.sim.study.sweep import (
    FINGER_COLUMNS,
    RESULTS,
    TIMING_KEYS,
    SweepError,
    finished_summary,
    load_sweep,
    read_results,
    run_sweep,
    status_of,
)
from tests.conftest import RAY_GROUP, free_port, wait_until

SMALL = """
scenario = "paper-steps"
backends = ["mujoco", "paper"]
duration = 0.3
[grid]
"setpoint.0.x_offset" = [[0.0, 0.0, 0.0], [0.0, 0.002, 0.0]]
"gains.f_d" = [0.8, 1.2]
[random]
n = 2
seed = 7
"disturbance.0.force" = [[-0.3, -0.3, 0.0], [0.3, 0.3, 0.0]]
"""
PUSHED = """
name = "pushed-hold"
duration = 1.0
[[setpoint]]
t = 0.0
x_offset = [0.0, 0.0, 0.0]
[[setpoint]]
t = 0.2
x_offset = [0.0, 0.0, 0.001]
[[disturbance]]
t = 0.1
duration = 0.05
force = [0.3, 0.0, 0.0]
"""


def write_spec(folder: Path, text: str = SMALL, scenario: str = PUSHED) -> Path:
    (folder / "pushed-hold.toml").write_text(scenario)
    spec = folder / "spec.toml"
    spec.write_text(text.replace('scenario = "paper-steps"', 'scenario = "pushed-hold.toml"'))
    return spec


REAL_RUN_TASK = pool.run_task


def crashes_on_point_3(task):
    """A worker that dies on one point, as a segfault or the out-of-memory killer would end it."""
    if task.key == "0003":
        os._exit(3)
    return REAL_RUN_TASK(task)


def table(path: Path, drop=TIMING_KEYS) -> list[dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def test_the_spec_gives_the_product_of_grid_and_random_points(tmp_path):
    sweep = load_sweep(write_spec(tmp_path))
    assert len(sweep.points) == 2 * 2 * 2 and sweep.backends == ("mujoco", "paper")
    assert sweep.fields == ("setpoint.0.x_offset", "gains.f_d", "disturbance.0.force")
    grid = {(tuple(p.values["setpoint.0.x_offset"]), p.values["gains.f_d"]) for p in sweep.points}
    assert len(grid) == 4  # every grid combination ...
    draws = {tuple(p.values["disturbance.0.force"]) for p in sweep.points}
    assert len(draws) == 2  # ... with each of the 2 random draws
    for p in sweep.points:
        force = np.array(p.values["disturbance.0.force"])
        assert np.all(force[:2] >= -0.3) and np.all(force[:2] <= 0.3) and force[2] == 0.0
        assert p.table["disturbance"][0]["force"] == p.values["disturbance.0.force"]  # the field really set
        assert p.table["gains"]["f_d"] == p.values["gains.f_d"] and p.table["duration"] == 0.3
        assert p.table["setpoint"][0]["x_offset"] == p.values["setpoint.0.x_offset"]
    again = load_sweep(write_spec(tmp_path))  # the seed fixes the draws
    assert [p.values for p in again.points] == [p.values for p in sweep.points]
    other = load_sweep(write_spec(tmp_path, SMALL.replace("seed = 7", "seed = 8")))
    assert [p.values for p in other.points] != [p.values for p in sweep.points]


@pytest.mark.parametrize(
    ("change", "names"),
    [
        (('"gains.f_d" = [0.8, 1.2]', '"gains.f_d" = [0.8, -1.0]'), ["spec.toml", "point 0002", "gains"]),
        (('"gains.f_d"', '"gains.nope"'), ["spec.toml", "gains.nope"]),
        (('"gains.f_d"', '"setpoint.3.t"'), ["spec.toml", "setpoint.3.t", "index"]),
        (
            ('"gains.f_d" = [0.8, 1.2]', '"setpoint.0.rotation_deg" = [10.0, 120.0]'),
            ["spec.toml", "point 0002", "setpoint[0].rotation_deg"],
        ),
        (('"gains.f_d"', '"mass"'), ["spec.toml", "'mass'", "field path"]),
        (('backends = ["mujoco", "paper"]', 'backends = ["bullet"]'), ["spec.toml", "backends"]),
        (("n = 2", "n = 0"), ["spec.toml", "random.n"]),
        (
            ("[[-0.3, -0.3, 0.0], [0.3, 0.3, 0.0]]", "[[0.3, 0.3, 0.0], [-0.3, -0.3, 0.0]]"),
            ["random.disturbance.0.force", "low <= high"],
        ),
        (("duration = 0.3", "duration = 0.3\nspeed = 2"), ["spec.toml", "'speed'"]),
        (("duration = 0.3", 'duration = 0.3\natlas = ["roll_m_pinky"]'), ["spec.toml", "'atlas'", "roll_m_thumb"]),
        (('"gains.f_d" = [0.8, 1.2]', '"terms.u_q" = [true]'), ["spec.toml", "terms.u_q", "u_g"]),
        (('"gains.f_d" = [0.8, 1.2]', '"terms.u_g" = [1.5]'), ["spec.toml", "point 0000", "terms.u_g"]),
    ],
)
def test_a_bad_spec_is_refused_before_anything_runs(tmp_path, change, names, capsys):
    spec = write_spec(tmp_path, SMALL.replace(*change))
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    for name in names:
        assert name in err, err
    assert not out.exists()  # nothing ran, nothing written


def run_cli(spec: Path, out: Path, *extra) -> None:
    assert main(["sweep", str(spec), "--out", str(out), *extra]) == 0


def test_serial_two_workers_and_a_point_run_again_agree(tmp_path):
    spec = write_spec(tmp_path)
    run_cli(spec, tmp_path / "serial", "--workers", "1")
    run_cli(spec, tmp_path / "two", "--workers", "2", "--no-figures")
    serial, two = table(tmp_path / "serial" / RESULTS), table(tmp_path / "two" / RESULTS)
    assert len(serial) == 8 * 2 and serial == two
    header = next(csv.reader(open(tmp_path / "serial" / RESULTS)))
    summary_keys = [k for k in SUMMARY_KEYS if k != "backend"]  # the backend is the second column
    assert header == ["id", "backend", *load_sweep(spec).fields, *summary_keys, *FINGER_COLUMNS, "status", "error"]
    assert len(set(header)) == len(header)
    assert {r["status"] for r in serial} == {"ok"}
    assert len({r["final_position_error_m"] for r in serial}) == 16  # every point is its own run
    for metric in ("mismatch_angle_deg", "min_grasp_force_N", "final_position_error_m"):
        assert (tmp_path / "serial" / f"atlas_{metric}.png").read_bytes()[:4] == b"\x89PNG"
    # `blindgrasp run --scenario DIR/points/<id>/scenario.toml` reproduces the point exactly.
    point = tmp_path / "serial" / "points" / "0005-paper"
    assert (
        main(
            [
                "run",
                "--scenario",
                str(point / "scenario.toml"),
                "--backend",
                "paper",
                "--out",
                str(tmp_path / "again"),
                "--no-figures",
            ]
        )
        == 0
    )
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    kept = json.loads((point / "summary.json").read_text())
    for key in TIMING_KEYS:
        again.pop(key), kept.pop(key)
    assert again == kept


def test_resume_runs_only_what_is_missing(tmp_path, monkeypatch):
    spec = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]'))
    out = tmp_path / "out"
    run_cli(spec, out, "--workers", "1", "--no-figures")
    first = table(out / RESULTS)
    assert [r["id"] for r in first] == [f"{i:04d}" for i in range(8)]  # one backend: the id is the point's number
    (out / "points" / "0003" / "summary.json").unlink()
    (out / RESULTS).unlink()
    ran = []
    real = pool.run_task
    monkeypatch.setattr(pool, "run_task", lambda task: ran.append(task.key) or real(task))
    run_cli(spec, out, "--workers", "1", "--no-figures")
    assert ran == ["0003"]
    assert table(out / RESULTS) == first
    # Another spec into the same folder is refused, not mixed in.
    other = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]').replace("seed = 7", "seed = 9"))
    assert main(["sweep", str(other), "--out", str(out), "--workers", "1"]) == 2


class StopsAfter(Engine):
    """Ctrl+C after `n` points have finished."""

    def __init__(self, n: int) -> None:
        super().__init__(1)
        self.n = n

    def run(self, tasks):
        for k, task in enumerate(tasks):
            if k == self.n:
                raise KeyboardInterrupt
            yield run_task(task)


def test_ctrl_c_keeps_what_finished_and_the_same_command_resumes(tmp_path):
    spec = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]'))
    out = tmp_path / "out"
    report = run_sweep(load_sweep(spec), out, StopsAfter(3), figures=False)
    assert report.interrupted and report.done == 3
    assert [r["id"] for r in table(out / RESULTS)] == ["0000", "0001", "0002"]
    assert sorted(p.parent.name for p in out.glob("points/*/summary.json")) == ["0000", "0001", "0002"]
    report = run_sweep(load_sweep(spec), out, Engine(1), figures=False)
    assert not report.interrupted and report.skipped == 3 and report.done == 5
    assert len(table(out / RESULTS)) == 8


def test_a_point_that_diverges_or_raises_is_a_row_not_the_end(tmp_path, monkeypatch):
    spec = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]'))
    real = run_module.run_scenario

    def flaky(scenario, backend, *args, **kwargs):
        if scenario.name.endswith("0002"):
            raise RuntimeError("a bad point")
        result = real(scenario, backend, *args, **kwargs)
        if scenario.name.endswith("0005"):  # as a divergence reports itself
            result.summary["stop_reason"] = "diverged: the object left the reachable space"
            result.summary["stop"] = StopReason.DIVERGED.value
            return RunResult(
                result.scenario,
                result.backend,
                result.data,
                result.summary,
                "the object left the reachable space",
                stop=StopReason.DIVERGED,
            )
        return result

    monkeypatch.setattr(run_module, "run_scenario", flaky)
    out = tmp_path / "out"
    report = run_sweep(load_sweep(spec), out, Engine(1))
    rows = {r["id"]: r for r in table(out / RESULTS)}
    assert len(rows) == 8 and report.failed == 2
    assert rows["0002"]["status"] == "error" and "RuntimeError: a bad point" in rows["0002"]["error"]
    assert rows["0002"]["final_position_error_m"] == ""
    assert rows["0005"]["status"] == "diverged" and rows["0005"]["error"] == "the object left the reachable space"
    assert {rows[k]["status"] for k in rows if k not in ("0002", "0005")} == {"ok"}
    assert not (out / "points" / "0002" / "summary.json").exists()  # runs again on resume
    assert (out / "atlas_mismatch_angle_deg.png").exists()


def test_a_warm_backend_does_not_carry_one_point_into_the_next():
    """A worker reuses its backend: a point after one with other terms, gains and gravity gives
    what a fresh backend gives."""
    import tomllib

    base = tomllib.loads(PUSHED)
    other = base | {"terms": {"u_g": True, "u_r": False}, "gravity": True, "gains": {"f_d": 1.5}}
    pool._WARM.clear()
    fresh = run_task(Task("a", "mujoco", base, "<test>")).summary
    run_task(Task("b", "mujoco", other, "<test>"))
    after = run_task(Task("c", "mujoco", base, "<test>")).summary
    for key in TIMING_KEYS:
        fresh.pop(key), after.pop(key)
    assert after == fresh


@RAY_GROUP
def test_a_ray_cluster_gives_the_same_results(tmp_path, ray_cluster):
    spec = write_spec(tmp_path)
    run_cli(spec, tmp_path / "serial", "--workers", "1", "--no-figures")
    run_cli(spec, tmp_path / "ray", "--ray", ray_cluster, "--no-figures")
    assert table(tmp_path / "ray" / RESULTS) == table(tmp_path / "serial" / RESULTS)
    import ray

    nodes = ray.nodes()
    assert [n["NodeManagerAddress"] for n in nodes if n["Alive"]] == ["127.0.0.1"]  # stayed on loopback


def test_a_ray_address_nobody_answers_is_refused_before_anything_is_written(tmp_path, capsys):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--ray", f"127.0.0.1:{free_port()}"]) == 2
    assert "no Ray cluster answers there" in capsys.readouterr().err
    assert not out.exists()


def test_the_points_are_scenarios_load_scenario_reads(tmp_path):
    spec = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]'))
    sweep = load_sweep(spec)
    out = tmp_path / "out"
    run_sweep(sweep, out, StopsAfter(0), figures=False)  # writes every scenario.toml, runs nothing
    for point in sweep.points:
        s = load_scenario(out / "points" / f"{point.index:04d}" / "scenario.toml")
        assert s.gains.f_d == point.values["gains.f_d"]
        assert list(s.disturbances[0].force) == point.values["disturbance.0.force"]


def test_sweep_rejects_a_bad_spec_path(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such sweep spec" in capsys.readouterr().err
    with pytest.raises(SweepError, match="not valid TOML"):
        (tmp_path / "bad.toml").write_text("scenario = ")
        load_sweep(tmp_path / "bad.toml")


def test_a_real_ctrl_c_stops_the_pool_and_keeps_what_finished(tmp_path):
    """SIGINT to a running `blindgrasp sweep` and its two workers, as a terminal's Ctrl+C sends it:
    exit 130 at once, every finished point kept (results.csv and summaries agree), and the same
    command then runs only the rest."""
    import glob
    import sys

    spec = write_spec(
        tmp_path,
        SMALL.replace('["mujoco", "paper"]', '["paper"]')
        .replace("duration = 0.3", "duration = 2.0")
        .replace("n = 2", "n = 4"),
    )
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "blindgrasp",
        "sweep",
        str(spec),
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-figures",
    ]
    # The test runner may have inherited SIGINT ignored (a background job): a terminal's child has it default.
    # Its own process group, which gets the SIGINT as a terminal's foreground group does.
    proc = subprocess.Popen(
        command,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    def three_done() -> bool:
        assert proc.poll() is None, proc.communicate()
        return len(glob.glob(str(out / "points" / "*" / "summary.json"))) >= 3

    assert wait_until(three_done, timeout=120)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "the same command resumes" in err
    kept = sorted(p.parent.name for p in out.glob("points/*/summary.json"))
    assert 3 <= len(kept) < 16
    assert [r["id"] for r in table(out / RESULTS)] == kept
    run_cli(spec, out, "--workers", "2", "--no-figures")
    assert len(table(out / RESULTS)) == 16


def test_a_worker_that_dies_is_a_row_not_the_end(tmp_path, monkeypatch):
    """A point that kills its worker process breaks the pool: the others run again and finish,
    that one is an error row (and runs again on resume)."""
    spec = write_spec(tmp_path, SMALL.replace('["mujoco", "paper"]', '["mujoco"]'))
    monkeypatch.setattr(pool, "run_task", crashes_on_point_3)  # the forked workers inherit it
    out = tmp_path / "out"
    with Engine(2) as engine:
        report = run_sweep(load_sweep(spec), out, engine, figures=False)
    rows = {r["id"]: r for r in table(out / RESULTS)}
    assert len(rows) == 8 and report.failed == 1
    assert rows["0003"]["status"] == "error" and "worker process died" in rows["0003"]["error"]
    assert {r["status"] for k, r in rows.items() if k != "0003"} == {"ok"}
    assert not (out / "points" / "0003" / "summary.json").exists()


def _parsed_field(scenario, path: str):
    """A swept field read back from the parsed scenario (not from the table it was set in)."""
    parts = path.split(".")
    if parts[0] == "gains":
        return getattr(scenario.gains, parts[1])
    if parts[0] in ("setpoint", "disturbance"):
        entries = scenario.setpoints if parts[0] == "setpoint" else scenario.disturbances
        return getattr(entries[int(parts[1])], parts[2])
    return getattr(scenario, parts[0])


RUNS_IN_THE_README = {"rotation-steps": 48, "squeeze-and-push": 80}  # README: A study


@pytest.mark.parametrize(
    "spec", sorted((Path(__file__).parents[1] / "assets" / "sweeps").glob("*.toml")), ids=lambda p: p.stem
)
def test_the_example_specs_are_valid(spec):
    """Each packaged spec gives the README's number of runs: every grid combination once with each
    random draw (inside its bounds), each point's scenario holding its values where they belong."""
    import itertools
    import tomllib

    from blindgrasp.sim.scenario import parse_scenario

    data = tomllib.loads(spec.read_text())
    grid, random = data.get("grid", {}), dict(data.get("random", {}))
    n, _ = random.pop("n", 1), random.pop("seed", 0)
    sweep = load_sweep(spec)
    assert sweep.fields == (*grid, *random) and sweep.backends == tuple(data["backends"])
    assert len(sweep.points) * len(sweep.backends) == RUNS_IN_THE_README[spec.stem]
    assert len({point_id for point_id, _, _ in sweep.rows()}) == len(sweep.points) * len(sweep.backends)
    combos = [tuple(repr(p.values[f]) for f in grid) for p in sweep.points]
    assert sorted(combos) == sorted(tuple(map(repr, c)) for c in itertools.product(*grid.values()) for _ in range(n))
    for point in sweep.points:
        scenario = parse_scenario(point.table, str(spec))
        assert scenario.duration == data.get("duration", scenario.duration)
        for path, value in point.values.items():
            np.testing.assert_allclose(_parsed_field(scenario, path), value, err_msg=path)
            if path in random:
                low, high = (np.asarray(b, float) for b in random[path])
                assert np.all(low <= value) and np.all(np.asarray(value) <= high), (path, value)
    assert [p.values for p in load_sweep(spec).points] == [p.values for p in sweep.points]  # the seed fixes them


OBSERVED = """
scenario = "paper-steps"
backends = ["mujoco"]
duration = 0.15
atlas = ["observer_angle_error_deg", "roll_m_thumb"]
[grid]
"gains.f_d" = [0.6, 1.4]
"terms.u_g" = [false]
"""
OBSERVER_KEYS = (
    "observer_angle_error_deg",
    "observer_angle_error_max_deg",
    "observer_position_error_m",
    "object_angle_error_deg",
    "object_position_error_m",
    "slip_angle_share_deg",
)


def test_the_observers_keys_are_columns_and_atlas_metrics(tmp_path):
    """Issue 19: results.csv carries the observer's summary keys, and each finger's roll and slip in a
    column of its own, equal to the runs' summaries; the spec's atlas colours by them."""
    (tmp_path / "observed.toml").write_text(OBSERVED)
    sweep = load_sweep(tmp_path / "observed.toml")
    assert sweep.fields == ("gains.f_d", "terms.u_g") and sweep.points[1].table["terms"] == {"u_g": False}
    out = tmp_path / "out"
    report = run_sweep(sweep, out, Engine(1))
    assert report.done == 2 and report.failed == 0
    rows, kept = table(out / RESULTS, drop=()), {}
    assert [r["id"] for r in rows] == ["0000", "0001"]
    for row in rows:
        summary = json.loads((out / "points" / row["id"] / "summary.json").read_text())
        kept[row["id"]] = ("ok", "", summary)
        for key in OBSERVER_KEYS:
            assert isinstance(summary[key], float) and float(row[key]) == summary[key], key
        for key in ("roll_m", "slip_m"):
            assert json.loads(row[key]) == summary[key]  # the list, as summary.json has it
            assert [float(row[f"{key}_{finger}"]) for finger in FINGERS] == summary[key]
    assert rows[0]["roll_m_thumb"] != rows[1]["roll_m_thumb"]  # two runs, not one row twice
    assert read_results(out).fields == ["gains.f_d", "terms.u_g"]  # found from the schema, not a column's name
    assert sorted(p.name for p in out.glob("atlas_*")) == [
        "atlas_observer_angle_error_deg.png",
        "atlas_roll_m_thumb.png",
    ]
    # The atlas of one finger's roll: each cell is its point's value, in mm, coloured by it.
    fig = atlas_figure(sweep, kept, "roll_m_thumb")
    ax, bar = fig.axes[0], fig.axes[-1]
    words, unit, scale, larger_is_better = METRICS["roll_m_thumb"]
    assert bar.get_ylabel() == f"{words} [{unit}]" == "thumb's contact rolled over its face [mm]"
    values = [kept[r["id"]][2]["roll_m"][2] * scale for r in rows]
    assert [t.get_text() for t in ax.texts] == [f"{v:.3g}" for v in values]
    cmap = matplotlib.colormaps["viridis" if larger_is_better else "magma_r"]  # more roll: darker
    colours = [p.get_facecolor() for p in ax.patches[:2]]
    low, high = np.argmin(values), np.argmax(values)
    assert np.allclose(colours[low], cmap(0.0)) and np.allclose(colours[high], cmap(1.0))


def test_outcomes_are_read_from_the_stop_not_from_sentences(tmp_path):
    """Issue 22: the status is summary.json's "stop" (a StopReason), never its stop_reason's words; a
    summary without every key (an older blindgrasp's, or cut short) is not a finished point; the
    swept fields of a results.csv are its columns that are not results, wherever they stand."""
    assert status_of({"stop": "finished", "stop_reason": "diverged: only words"}) == ("ok", "")
    assert status_of({"stop": "dropped", "stop_reason": "the object dropped"}) == ("ok", "")
    assert status_of({"stop": "diverged", "stop_reason": "diverged: not finite"}) == ("diverged", "not finite")
    path = tmp_path / "summary.json"
    full = dict.fromkeys(SUMMARY_KEYS) | {"stop": "finished"}
    path.write_text(json.dumps(full))
    assert finished_summary(path) == full
    for broken in (
        {k: v for k, v in full.items() if k != "stop"} | {"stop_reason": "diverged: x"},
        {k: v for k, v in full.items() if k != "roll_m"},
        full | {"stop": "exploded"},
    ):
        path.write_text(json.dumps(broken))
        assert finished_summary(path) is None, broken
    path.write_text('{"stop": "fini')
    assert finished_summary(path) is None
    (tmp_path / RESULTS).write_text(
        "id,backend,gains.f_d,mismatch_angle_deg,terms.u_g,roll_m_thumb,status,error\n"
        "0000,mujoco,0.5,8.1,true,0.001,ok,\n"
    )
    assert read_results(tmp_path).fields == ["gains.f_d", "terms.u_g"]


def test_the_pool_forks_only_from_a_process_of_one_thread(tmp_path):
    """A sweep inside a process that runs other threads (a web app's) starts its workers by a fork
    server, not by fork (a fork copies the other threads' locks as they are); the results are the
    same. Under pytest-xdist and this test's thread, more than one thread runs here."""
    import threading

    from blindgrasp.sim.study.pool import Engine, start_method
    from blindgrasp.sim.study.sweep import load_sweep, run_sweep

    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    try:
        assert start_method() == "forkserver"
        spec = tmp_path / "spec.toml"
        spec.write_text('scenario = "hold"\nduration = 0.05\n[grid]\n"gains.f_d" = [0.8, 1.2]\n')
        with Engine(2) as engine:
            report = run_sweep(load_sweep(spec), tmp_path / "out", engine, figures=False)
            assert engine.start_method == "forkserver"
        assert report.done == 2 and report.failed == 0
    finally:
        stop.set()
