"""Issue 24, the command line: hostile and careless use. One test per defect (4 sweep size, 5 SIGTERM,
6 field path aliases, 7 worker cap, 10 output paths, 12 Ctrl+C on compare/limits/soak, 13 odd inputs).

The signal tests run the commands as subprocesses in their own process group, signal them, and check
the files, the exit status and that no process of the group survives."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from blindgrasp.app.cli import main
from blindgrasp.sim.scenario import load_scenario_table
from blindgrasp.sim.study import pool
from blindgrasp.sim.study.limits import DIRECTIONS, KINDS, tapped_table
from blindgrasp.sim.study.pool import Engine, Task
from blindgrasp.sim.study.sweep import RESULTS, SweepError, load_sweep
from tests.conftest import wait_until

ROOT = Path(__file__).parents[1]
HOLD = 'name = "short-hold"\nduration = 5.0\n[[setpoint]]\nt = 0.0\nx_offset = [0.0, 0.0, 0.0]\n'


STARTED: list[int] = []  # the process groups the tests started, ended at teardown whatever happened


@pytest.fixture(autouse=True)
def _end_groups():
    yield
    while STARTED:
        pgid = STARTED.pop()
        try:
            os.killpg(pgid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def start(args: list[str], tmp_path: Path, executable: list[str] | None = None) -> tuple[subprocess.Popen, Path]:
    """`python -m blindgrasp ARGS` in its own process group (stderr to a file the test reads as it grows)."""
    err = tmp_path / "stderr.txt"
    command = [*(executable or []), sys.executable, "-m", "blindgrasp", *args]
    # SIGINT as a terminal's child has it (the test runner may have inherited it ignored, as a background job)
    proc = subprocess.Popen(
        command,
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=open(err, "w"),
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    STARTED.append(proc.pid)
    return proc, err


def wait_for(proc: subprocess.Popen, ready, what: str, timeout: float = 180.0) -> None:
    def check() -> bool:
        assert proc.poll() is None, f"exited {proc.returncode} before {what}"
        return ready()

    assert wait_until(check, timeout=timeout), f"no {what} within {timeout} s"


def group_gone(pgid: int, timeout: float = 15.0) -> bool:
    """No process of the group is left (zombies included) within `timeout`."""

    def gone() -> bool:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        return False

    return wait_until(gone, timeout=timeout)


def group_size(pgid: int) -> int:
    out = subprocess.run(["pgrep", "-g", str(pgid)], capture_output=True, text=True).stdout
    return len(out.split())


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> str:
    out, _ = proc.communicate(timeout=timeout)
    return out


def test_4_a_sweep_too_large_is_refused_from_the_spec_before_it_is_built(tmp_path, capsys):
    """10 values for each of 9 fields is 10^9 points: refused by its size (exit 2), not built until
    MemoryError; so is a [random] table with bounds longer than any field."""
    gains = ("f_d", "K_px", "K_vx", "K_X", "K_Y", "C_i", "C_m", "C_t")
    grid = "".join(f'"gains.{g}" = [{", ".join(str(0.5 + i / 100) for i in range(10))}]\n' for g in gains)
    spec = tmp_path / "huge.toml"
    spec.write_text(
        f'scenario = "paper-steps"\n[grid]\n{grid}"duration" = [{", ".join(str(i + 1) for i in range(10))}]\n'
    )
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "1,000,000,000 points" in err and "at most 100,000" in err
    bounds = ", ".join(["0.0"] * 10_000)
    spec.write_text(f'scenario = "paper-steps"\n[random]\nn = 100000\n"gains.K_px" = [[{bounds}], [{bounds}]]\n')
    with pytest.raises(SweepError, match="at most 5 numbers"):
        load_sweep(spec)


def test_5_sigterm_on_run_keeps_the_data_and_marks_it(tmp_path):
    """SIGTERM in mid-run (systemd, docker stop, timeout) is Ctrl+C: exit 130, the data so far written,
    summary.json "interrupted": true, no .part file, nothing left of the process group."""
    (tmp_path / "hold.toml").write_text(HOLD)
    out = tmp_path / "out"
    proc, err = start(
        ["run", "--scenario", str(tmp_path / "hold.toml"), "--out", str(out), "--progress", "--no-figures"], tmp_path
    )
    wait_for(proc, lambda: "%" in err.read_text(), "progress")
    os.kill(proc.pid, signal.SIGTERM)
    finish(proc)
    assert proc.returncode == 130, err.read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["sim_time_s"] < 5.0
    assert (out / "trajectory.npz").is_file() and not list(out.glob("*.part"))
    assert group_gone(proc.pid)


def test_5_sigterm_while_writing_still_writes_the_summary(tmp_path, monkeypatch, capsys):
    """A SIGTERM that lands while the files are written: summary.json says so, no .part file is left."""
    import blindgrasp.sim.output.files as files

    real = files.write_trajectory

    def cut_short(out, data, names):
        real(out, data, names[:1])  # a file written, then the signal
        raise KeyboardInterrupt

    monkeypatch.setattr(files, "write_trajectory", cut_short)
    (tmp_path / "hold.toml").write_text(HOLD.replace("5.0", "0.02"))
    out = tmp_path / "out"
    assert main(["run", "--scenario", str(tmp_path / "hold.toml"), "--out", str(out), "--no-figures"]) == 130
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert not list(out.glob(".*part")) and "interrupted while writing" in capsys.readouterr().err


def test_5_sigterm_on_sweep_ends_its_workers(tmp_path):
    """SIGTERM to the sweep's process alone (as docker stop or timeout send it): exit 130, what finished
    kept in results.csv, and its pool workers end with it (none is left blocked on a pipe)."""
    (tmp_path / "hold.toml").write_text(HOLD)
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "hold.toml"\nduration = 3.0\n[grid]\n"gains.f_d" = [0.8, 0.9, 1.0, 1.1]\n')
    out = tmp_path / "out"
    proc, err = start(["sweep", str(spec), "--out", str(out), "--workers", "2", "--no-figures"], tmp_path)
    wait_for(proc, lambda: group_size(proc.pid) >= 3, "the pool's workers")
    time.sleep(0.5)  # the workers take their first points: the signal comes while they run (nothing to wait on)
    os.kill(proc.pid, signal.SIGTERM)
    finish(proc)
    assert proc.returncode == 130, err.read_text()
    assert "the same command resumes" in err.read_text() and (out / RESULTS).is_file()
    assert group_gone(proc.pid)


def test_5_sigterm_as_pid_1(tmp_path):
    """As PID 1 (a container's first process) a signal without a handler is ignored; with one it is
    Ctrl+C like anywhere else."""
    probe = subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", "true"], capture_output=True)
    if shutil.which("unshare") is None or probe.returncode != 0:
        pytest.skip("unshare --pid needs root (or user namespaces), which this machine does not allow")
    (tmp_path / "hold.toml").write_text(HOLD)
    out = tmp_path / "out"
    proc, err = start(
        ["run", "--scenario", str(tmp_path / "hold.toml"), "--out", str(out), "--progress", "--no-figures"],
        tmp_path,
        ["unshare", "--pid", "--fork", "--mount-proc"],
    )
    wait_for(proc, lambda: "%" in err.read_text(), "progress")
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    assert len(children) == 1  # the python process, PID 1 in its namespace
    os.kill(int(children[0]), signal.SIGTERM)
    finish(proc)
    assert proc.returncode == 130, err.read_text()  # unshare passes its child's exit status on
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert group_gone(proc.pid)


def test_6_a_field_path_has_one_spelling(tmp_path):
    """setpoint.2, setpoint.02 and setpoint.002 would be three fields for one value: only the first is
    accepted, also where the grid-vs-random clash check looks."""
    spec = tmp_path / "spec.toml"
    cases = (
        (["setpoint.02.rotation_deg"], []),
        (["setpoint.2.rotation_deg"], ["setpoint.002.rotation_deg"]),
        (["disturbance.+0.t"], []),
        (["setpoint.\u0662.t"], []),
    )
    for grid, random in cases:
        text = 'scenario = "paper-steps"\nduration = 0.01\n[grid]\n' + "".join(f'"{p}" = [1.0]\n' for p in grid)
        text += "[random]\nn = 2\n" + "".join(f'"{p}" = [0.0, 1.0]\n' for p in random) if random else ""
        spec.write_text(text)
        with pytest.raises(SweepError, match="no sign, no leading zero"):
            load_sweep(spec)
    spec.write_text('scenario = "paper-steps"\nduration = 0.01\n[grid]\n"setpoint.2.rotation_deg" = [1.0, 2.0]\n')
    assert load_sweep(spec).fields == ("setpoint.2.rotation_deg",)


def test_7_workers_are_capped_by_the_runs_and_the_memory(tmp_path, monkeypatch, capsys):
    """--workers 1024 for 2 runs starts 2 processes, with a note; memory caps them too."""
    engine = Engine(1024)
    assert "capped to 4 (4 runs)" in engine.cap(4) and engine.workers == 4
    monkeypatch.setattr(pool, "available_mb", lambda: 2.5 * pool.WORKER_MB)
    engine = Engine(8)
    assert "capped to 2" in engine.cap(100) and engine.workers == 2
    monkeypatch.undo()
    assert Engine(2).cap(100) == ""
    (tmp_path / "hold.toml").write_text(HOLD)
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "hold.toml"\nduration = 0.01\n[grid]\n"gains.f_d" = [0.8, 1.0]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1024", "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "--workers 1024 capped to 2 (2 runs)" in err and "on 2 worker processes" in err


def test_10_an_output_path_that_is_a_folder_or_a_file_the_run_writes_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    for html in (out / "trajectory.csv", out / "summary.json", out / "fig4_virtual_position.png", tmp_path, "x/"):
        assert main(["run", "--out", str(out), "--duration", "0.01", "--html", str(html)]) == 2, html
        assert "blindgrasp" in capsys.readouterr().err
    assert not list(out.glob("*")) if out.exists() else True  # refused before the run: nothing written
    assert main(["run", "--out", "", "--duration", "0.01"]) == 2
    assert main(["sweep", "spec.toml", "--out", " "]) == 2
    assert "empty" in capsys.readouterr().err


def test_12_ctrl_c_and_sigterm_on_compare_stop_both_models(tmp_path):
    """compare: a signal during the first model's run stops there (the second is not run); compare.json
    is written and marked."""
    (tmp_path / "hold.toml").write_text(HOLD.replace("5.0", "10.0"))
    out = tmp_path / "out"
    proc, err = start(["compare", "--scenario", str(tmp_path / "hold.toml"), "--out", str(out), "--progress"], tmp_path)
    wait_for(proc, lambda: "%" in err.read_text(), "progress")
    os.kill(proc.pid, signal.SIGINT)
    finish(proc)
    assert proc.returncode == 130, err.read_text()
    report = json.loads((out / "compare.json").read_text())
    assert report["interrupted"] is True and list(report["summaries"]) == ["mujoco"]
    assert group_gone(proc.pid)


def test_12_limits_keeps_its_finished_runs_and_resumes(tmp_path):
    """limits: SIGTERM keeps the runs that finished (limits-runs.jsonl) and ends the workers; the same
    command reads them back instead of running them again."""
    from blindgrasp.sim.study.limits import LIMITS_RUNS, Journal

    (tmp_path / "hold.toml").write_text(HOLD)
    out = tmp_path / "out"
    scenario = str(tmp_path / "hold.toml")
    proc, err = start(
        ["limits", "--scenario", scenario, "--out", str(out), "--at", "0", "--settle", "0.1", "--workers", "2"],
        tmp_path,
    )
    journal = out / LIMITS_RUNS
    wait_for(proc, lambda: journal.is_file() and len(journal.read_text().splitlines()) >= 12, "12 finished runs")
    os.kill(proc.pid, signal.SIGTERM)
    finish(proc)
    assert proc.returncode == 130, err.read_text()
    assert "the same command resumes" in err.read_text()
    assert group_gone(proc.pid)
    base, src = load_scenario_table(scenario)
    first_round = [
        Task(f"{k} {d}", "mujoco", tapped_table(base, k, d, hi, 0.0, 0.1), src)
        for k, (_, hi, _) in KINDS.items()
        for d in DIRECTIONS
    ]

    class Refuses:
        def run(self, tasks):
            assert not list(tasks), "a finished run ran again"
            return iter(())

    kept = list(Journal(journal).run(Refuses(), first_round))
    assert sorted(o.key for o in kept) == sorted(t.key for t in first_round)


@pytest.mark.soak
def test_12_sigterm_on_soak_reports_and_ends_its_children(tmp_path):
    """soak: a signal ends it at once with its report ("interrupted": true), and its viewer farm ends."""
    proc, err = start(["soak", "--sim-minutes", "10", "--wall-limit", "120"], tmp_path)
    wait_for(proc, lambda: group_size(proc.pid) >= 2, "the viewer farm")
    time.sleep(1.0)  # the farm's viewers connect and the soak runs: the signal comes in its course
    os.kill(proc.pid, signal.SIGTERM)
    out = finish(proc)
    assert proc.returncode == 130, err.read_text()
    assert json.loads(out)["interrupted"] is True
    assert "Traceback" not in err.read_text()
    assert group_gone(proc.pid)


ODD = {
    "a 400-digit integer": ("run", 'name = "a"\nduration = ' + "9" * 400 + "\n", "field 'duration'"),
    "100k nested brackets": ("run", 'name = "a"\nduration = 1.0\nx = ' + "[" * 100_000 + "]" * 100_000, "nested"),
    "a 100k-element x_offset": (
        "run",
        'name = "a"\nduration = 1.0\n[[setpoint]]\nt = 0.0\nx_offset = [' + ", ".join(["0.0"] * 100_000) + "]\n",
        "x_offset",
    ),
    "an ANSI escape in the name": ("run", 'name = "\\u001b[31mred"\nduration = 0.01\n', "printable"),
    "a spec that is a folder": ("sweep", None, "is a folder"),
}


@pytest.mark.parametrize("case", ODD)
def test_13_odd_input_is_one_short_line_and_exit_2(case, tmp_path, capsys):
    command, text, expected = ODD[case]
    path = tmp_path / "odd.toml"
    if text is None:
        path.mkdir()
    else:
        path.write_text(text)
    args = ["run", "--scenario", str(path)] if command == "run" else ["sweep", str(path)]
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err) < 600 and err.count("\n") == 1 and "\x1b" not in err


def test_13_odd_paths_hosts_and_files(tmp_path, capsys):
    """--out where nothing can be looked at, --host that is no address, --study that is no results, a
    path with an escape in it (shown escaped), a file with a UTF-8 byte-order mark (read)."""
    assert main(["run", "--out", "/proc/1/cwd/x/y", "--duration", "0.01"]) == 2
    assert main(["serve", "--host", "999.1.1.1"]) == 2
    assert main(["serve", "--study", str(tmp_path)]) == 2
    assert main(["sweep", str(tmp_path / "\x1b[2J.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot write there" in err and "--host" in err and "not a sweep's results.csv" in err
    assert "\x1b" not in err and "\\x1b[2J" in err
    odd = tmp_path / "\x1b[2Jodd"  # a sweep that runs, from a folder whose name clears the screen
    odd.mkdir()
    (odd / "spec.toml").write_text('scenario = "hold"\nduration = 0.01\n[grid]\n"gains.f_d" = [1.0]\n')
    assert main(["sweep", str(odd / "spec.toml"), "--out", str(odd / "o"), "--workers", "1", "--no-figures"]) == 0
    out, err = capsys.readouterr()
    assert "\x1b" not in out + err and "\\x1b[2Jodd" in out + err
    bom = tmp_path / "bom.toml"
    bom.write_text('name = "bom"\nduration = 0.01\n', encoding="utf-8-sig")
    assert main(["run", "--scenario", str(bom), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
