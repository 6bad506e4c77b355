"""Shared fixtures: the models are loaded once per test session."""

import os

os.environ["BLINDGRASP_CHECK_THREADS"] = "1"  # every app of the tests checks that viser is written on its loop alone
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from blindgrasp.app.tools.viser_client import wait_until  # noqa: F401  (the tests' one polling helper)
from blindgrasp.control import BlindController, HandKinematics
from blindgrasp.control.paths import HAND_XML

# Table I initial joint angles (index, middle, thumb).
Q_PAPER = np.array([0.0, -0.91, -0.83, 0.25, 0.0, 1.09, 0.95, -0.35, 0.0, 0.0, 2.05, -0.95, -0.35])


@pytest.fixture(scope="session")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(HAND_XML))


@pytest.fixture(scope="session")
def kinematics() -> HandKinematics:
    return HandKinematics()


@pytest.fixture(scope="session")
def controller(kinematics) -> BlindController:
    return BlindController(kinematics)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20100503)


def random_grasp_q(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    """A joint configuration near the paper's grasp (tips well apart, frame defined)."""
    return Q_PAPER + rng.uniform(-scale, scale, size=13)


def assert_energy_never_rises(backend, seconds: float, sample_dt: float = 1e-3) -> None:
    """Total energy sampled every sample_dt with the targets held: it may fall, never rise."""
    steps = round(sample_dt / backend.dt)
    energy = [backend.checked_snapshot().energy]
    for _ in range(round(seconds / sample_dt)):
        backend.step(steps)
        energy.append(backend.checked_snapshot().energy)
    rise = np.diff(energy)
    assert rise.max() <= 1e-9 * energy[0], f"energy rose by {rise.max():.2e} J"
    assert energy[-1] < energy[0]


@pytest.fixture
def app():
    """The web app on a free port, MuJoCo backend, the `hold` scenario, its simulation running."""
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    application = build_app(MujocoBackend(), load_scenario("hold"), port=0)
    application.loop.start()
    yield application
    application.stop()
    assert_viser_written_on_its_loop()


def assert_viser_written_on_its_loop() -> None:
    """No message reached viser from a thread other than its event loop's (app/web/events.py)."""
    from blindgrasp.app.web import viser_private

    found = viser_private.write_violations()
    assert not found, f"{len(found)} viser writes off its event loop; the first:\n{found[0]}"


@pytest.fixture
def viewer(app):
    """A headless viewer of `app` whose whole panel has arrived (app/tools/viser_client.py)."""
    from blindgrasp.app.tools.viser_client import ViserTestClient

    client = ViserTestClient(app.server.get_port())
    client.gui_uuid("Pause")  # the panel is there
    only_panel(app)
    yield client
    client.close()


def set_value(viewer, label: str, value) -> None:
    """The viewer edits its control `label` (a GUI update message, as the page sends one)."""
    viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid(label), updates={"value": value})


_marks = iter(range(1, 1 << 30))


def roundtrip(app, viewer, timeout: float = 30.0):
    """Every message the viewer sent before this call has been handled by the server, its commands
    applied, and a view holding them drawn; that view. viser handles one viewer's messages in
    order: a camera message sent now, once the server has it, comes after all of them."""
    mark = float(next(_marks))
    viewer.send(
        "ViewerCameraMessage",
        wxyz=[1.0, 0.0, 0.0, 0.0],
        position=[0.15, 0.15, 0.15 + mark * 1e-6],
        fov=1.0,
        near=0.01,
        far=10.0,
        image_height=480,
        image_width=640,
        look_at=[0.0, 0.02, 0.08],
        up_direction=[0.0, 0.0, 1.0],
    )
    z = 0.15 + mark * 1e-6

    def arrived() -> bool:
        return any(_camera_z(c) == pytest.approx(z, abs=1e-10) for c in app.server.get_clients().values())

    assert wait_until(arrived, timeout=timeout), "the viewer's messages never arrived"
    app.events.barrier(timeout)  # the callbacks the earlier messages started have run
    return app.flush(timeout)


def later(clock, seconds: float):
    """`clock` moved on by `seconds` (a hand-moved clock for code that waits on its own clock)."""
    return lambda: clock() + seconds


def _camera_z(client) -> float:
    try:
        return float(client.camera.position[2])
    except AssertionError:  # no camera message yet
        return float("nan")


def only_panel(app):
    """The app's one viewer panel, once the app has registered it: a viewer sees the panel's
    controls while it is still being made, and app.panels gets it only after."""
    assert wait_until(lambda: len(app.panels) == 1), f"{len(app.panels)} panels"
    return next(iter(app.panels.values()))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ray_cluster():
    """A local Ray cluster on loopback only (../shared/design/cluster.md): Ray's local-only mode,
    its own process group, ended by the group's id."""
    ray_bin = shutil.which("ray", path=str(Path(sys.executable).parent))
    assert ray_bin, "Ray is missing: `make test` installs the optional extra blindgrasp[ray]"
    port = free_port()
    temp = tempfile.mkdtemp(prefix="bg-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    env = os.environ | {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    old = os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # the driver too
    head = subprocess.Popen(
        [
            ray_bin,
            "start",
            "--head",
            "--node-ip-address",
            "127.0.0.1",
            "--port",
            str(port),
            "--num-cpus",
            "2",
            "--include-dashboard",
            "false",
            "--temp-dir",
            temp,
            "--block",
        ],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert head.poll() is None, "ray start exited"
            time.sleep(0.5)
        else:
            raise AssertionError("the Ray cluster did not come up in 60 s")
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):  # the whole group, never by name
            try:
                os.killpg(head.pid, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and _group_alive(head.pid):
                head.poll()
                time.sleep(0.2)
        head.wait(timeout=5)
        shutil.rmtree(temp, ignore_errors=True)
        if old is None:
            os.environ.pop("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", None)
        else:
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = old


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def settle(page) -> None:
    """Wait until the scene has its environment map and has drawn a frame with it. The map
    arrives a few seconds after the page opens, and three.js then recompiles every material's
    shader: with SwiftShader that one frame takes about 10 s on an idle 2-core machine and over
    25 s in CI. A picture taken before it is lit differently from one taken after, so a
    comparison of the two would see a change the simulation did not make."""
    lit = "() => { const s = window.__viserMutable && window.__viserMutable.scene; return !!(s && s.environment) }"
    page.wait_for_function(lit)
    page.evaluate("() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")
