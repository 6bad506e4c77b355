"""A wheel installs like any Python tool: only blindgrasp/ in it, every command from any folder, and
another distribution's top-level `control` (python-control) cannot clash with ours."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
import tomli_w

from blindgrasp.app.cli import main
from blindgrasp.sim.study.sweep import TIMING_KEYS

ROOT = Path(__file__).resolve().parent.parent
FOREIGN_CONTROL = "FOREIGN = True  # not blindgrasp's: e.g. python-control\n"


def source_copy(dest: Path) -> Path:
    """The clone's files (tracked and new, not ignored) in dest: the build leaves the clone untouched."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True)
    if listed.returncode:
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "runs"))
        return dest
    for name in filter(None, listed.stdout.decode().split("\0")):
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("wheel")
    src = source_copy(base / "src")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(base / "dist")],
        check=True,
        capture_output=True,
    )
    (found,) = (base / "dist").glob("blindgrasp-*.whl")
    return found


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv outside the clone with the wheel and its pinned dependencies, installed by this
    interpreter's pip (--python: the venv needs no pip of its own)."""
    folder = tmp_path_factory.mktemp("venv") / "v"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(folder / "bin" / "python"),
            "install",
            "-q",
            "--no-compile",
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=1200,
    )
    return folder


@pytest.fixture(scope="module")
def numba_cache(tmp_path_factory) -> Path:
    """Where the install's compiled kernels are: the user's cache, which the clone's own runs have
    filled (the cache is keyed to the sources' content and each file's place in its package, so an
    install of the same sources loads them instead of compiling for minutes)."""
    from blindgrasp.compiled import cache_folder

    return cache_folder().parent


def installed_env(numba_cache: Path, pythonpath: str | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["NUMBA_CACHE_DIR"] = str(numba_cache)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    return env


def test_the_wheel_holds_only_blindgrasp(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"blindgrasp", wheel.name.split("-py3")[0] + ".dist-info"}  # no app/, sim/, control/, tests/
    dist = next(t for t in tops if t.endswith(".dist-info"))
    assert zipfile.ZipFile(wheel).read(f"{dist}/top_level.txt").decode().split() == ["blindgrasp"]
    for asset in (
        "assets/hand.xml",
        "assets/scenarios/paper-steps.toml",
        "assets/sweeps/rotation-steps.toml",
        "assets/lessons/squeeze.toml",
    ):
        assert f"blindgrasp/{asset}" in names
    for package in ("app", "app/web/panel", "sim", "sim/backends", "control"):
        assert f"blindgrasp/{package}/__init__.py" in names
    assert "blindgrasp/sim/study/sweep.py" in names and "blindgrasp/sim/output/atomic.py" in names


def test_installed_commands_work_from_any_folder(venv, numba_cache, tmp_path):
    """From a folder that is not the clone: --version, run (the clone's summary), a packaged sweep by name."""
    bin_ = venv / "bin"
    env = installed_env(numba_cache)
    work = tmp_path / "elsewhere"
    work.mkdir()

    def blindgrasp(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(bin_ / "blindgrasp"), *args], cwd=work, env=env, capture_output=True, text=True, timeout=900
        )

    version = blindgrasp("--version")
    assert version.returncode == 0 and version.stdout.split()[0] == "blindgrasp"
    where = subprocess.run(
        [str(bin_ / "python"), "-c", "import blindgrasp.control.paths as p; print(p.HAND_XML)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(venv) and Path(where).is_file()  # the installed copy, not the clone

    done = blindgrasp("run", "--scenario", "paper-steps", "--duration", "1", "--out", "r1", "--no-figures")
    assert done.returncode == 0, done.stderr[-2000:]
    assert (
        main(["run", "--scenario", "paper-steps", "--duration", "1", "--out", str(tmp_path / "clone"), "--no-figures"])
        == 0
    )
    installed = json.loads((work / "r1" / "summary.json").read_text())
    clone = json.loads((tmp_path / "clone" / "summary.json").read_text())
    for key in TIMING_KEYS:
        installed.pop(key), clone.pop(key)
    assert installed == clone

    # The packaged spec by name: found, parsed and checked (24 points x 2 backends), then refused for
    # its --out (a file), so that none of its 48 runs is made.
    (work / "a-file").write_text("")
    named = blindgrasp("sweep", "rotation-steps", "--out", "a-file")
    assert named.returncode == 2 and "rotation-steps: 24 points x 2 backends = 48 runs" in named.stderr
    assert "--out a-file: exists and is not a folder" in named.stderr
    # The same spec trimmed to 2 short points, run: its base scenario is the packaged one, by name.
    spec = tomllib.loads((ROOT / "assets" / "sweeps" / "rotation-steps.toml").read_text())
    spec |= {"backends": ["mujoco"], "duration": 0.2}
    spec["grid"] = {"setpoint.2.rotation_deg": [-1.0, 1.0]}
    (work / "trimmed.toml").write_text(tomli_w.dumps(spec))
    swept = blindgrasp("sweep", "trimmed.toml", "--out", "s1", "--workers", "1", "--no-figures")
    assert swept.returncode == 0, swept.stderr[-2000:]
    rows = (work / "s1" / "results.csv").read_text().splitlines()
    assert len(rows) == 3 and all(r.split(",")[0] in ("id", "0000", "0001") for r in rows)


def foreign_control(folder: Path) -> Path:
    (folder / "control").mkdir(parents=True)
    (folder / "control" / "__init__.py").write_text(FOREIGN_CONTROL)
    return folder


CHECK_NO_CLASH = """
import control
assert control.FOREIGN, control
import blindgrasp
result = blindgrasp.run("hold", duration=0.05)
import control as again
assert again.FOREIGN and sys.modules["control"] is again
assert blindgrasp.control.__name__ == "blindgrasp.control"
print(result.summary["steps"], again.__file__, blindgrasp.control.__file__)
"""


def test_a_foreign_control_package_does_not_clash_in_a_clone(tmp_path):
    fake = foreign_control(tmp_path / "fake")
    env = os.environ | {"PYTHONPATH": f"{fake}{os.pathsep}{ROOT}"}  # the foreign one first, then this clone
    out = subprocess.run(
        [sys.executable, "-c", "import sys" + CHECK_NO_CLASH],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    steps, theirs, ours = out.stdout.split()
    assert int(steps) == 200 and Path(theirs).is_relative_to(fake) and Path(ours).is_relative_to(ROOT)


def test_a_foreign_control_package_does_not_clash_when_installed(venv, numba_cache, tmp_path):
    fake = foreign_control(tmp_path / "fake")
    env = installed_env(numba_cache, pythonpath=str(fake))
    out = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import sys" + CHECK_NO_CLASH],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    steps, theirs, ours = out.stdout.split()
    assert int(steps) == 200 and Path(theirs).is_relative_to(fake) and Path(ours).is_relative_to(venv)
