"""Shared fixtures: the models are loaded once per test session."""

import contextlib
import math
import os

os.environ["BLINDGRASP_CHECK_THREADS"] = "1"  # every app of the tests checks that viser is written on its loop alone
# Ray's local-only mode (../shared/design/cluster.md: every socket on 127.0.0.1), for every test's
# process before any imports Ray: Ray reads it once, when imported (ray_constants). Set only by
# the Ray fixture, a worker that had imported Ray before (a test of a refused --ray address) joined
# the cluster from the machine's interface address and hung in ray.init.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
import signal  # noqa: E402

# The tests' children get Ctrl+C as a terminal sends it (the tests of SIGINT): a suite started in
# the background of a shell without job control, `( make test & )`, inherits SIGINT ignored, and
# so would every child (once, under tests/stress.py, a `blindgrasp run` ran to its end through its
# Ctrl+C and a serve outlived its SIGINT; that this was the cause is not confirmed).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
import shutil
import socket
import subprocess
import sys
import tempfile
import urllib.parse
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
def server():
    """A bare viser server on loopback (no app): for the scene's and the replay's own tests."""
    import contextlib

    import viser

    with contextlib.redirect_stdout(sys.stderr):  # its banner
        made = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield made
    with contextlib.redirect_stdout(sys.stderr):
        made.stop()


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
    from ray._private import ray_constants

    assert not ray_constants.ENABLE_RAY_CLUSTER, "Ray's local-only mode is off in this process (see the top)"
    env = os.environ | {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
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

        def up() -> bool:
            assert head.poll() is None, "ray start exited"
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0

        assert wait_until(up, timeout=60, poll=0.5), "the Ray cluster did not come up in 60 s"
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):  # the whole group, never by name
            try:
                os.killpg(head.pid, sig)
            except ProcessLookupError:
                break
            wait_until(lambda: head.poll() is not None and not _group_alive(head.pid), timeout=wait, poll=0.2)
        head.wait(timeout=5)
        shutil.rmtree(temp, ignore_errors=True)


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
    page.evaluate(FRAMES)


# -- the browser: one Chromium for the session (per test worker), one page on one app for most tests --
RAY_GROUP = pytest.mark.xdist_group("ray")  # the tests on a Ray cluster: one worker, one cluster (15 s to start)
# The tests with a page, in two groups, each on one worker with its own Chromium: those on the
# Stage (one app, one page, opened once) and those that open pages of their own apps.
BROWSER_GROUP = pytest.mark.xdist_group("browser")  # the Stage's (and its file's)
PAGES_GROUP = pytest.mark.xdist_group("pages")  # pages of their own
STAGE_VIEWPORT = {"width": 1400, "height": 900}
# The pages' 3-D canvas is drawn at PAGE_DPR device pixels per CSS pixel (viser's dev setting
# fixedDpr, which also keeps its adaptive DPR from changing the picture mid-test). Software WebGL's
# cost is its pixels: at 0.5, Chromium's GPU process took 59 CPU-s for test_page and test_truths
# against 128 at the default. The layout, the DOM, the pointer and the screenshots stay in CSS
# pixels (the canvas is drawn at half and shown at its size). A test that judges the 3-D picture's
# fine detail, or keeps a screenshot for the docs, draws at SHARP_DPR (set_dpr, Stage.sharp).
PAGE_DPR = 0.5
SHARP_DPR = 1.0  # the docs' screenshots' size: what a laptop shows
RESTING_VIEWPORT = {"width": 64, "height": 64}


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    from blindgrasp.app.tools.browser import launch

    with sync_playwright() as p:
        chromium = launch(p)
        try:
            yield chromium
        finally:
            chromium.close()


def at_dpr(url: str, dpr: float = PAGE_DPR) -> str:
    """A page address (http or file) with the 3-D canvas' DPR fixed (viser reads ?fixedDpr at load)."""
    parts = urllib.parse.urlsplit(url)
    query = urllib.parse.urlencode([*urllib.parse.parse_qsl(parts.query), ("fixedDpr", f"{dpr:g}")])
    return urllib.parse.urlunsplit(parts._replace(path=parts.path or "/", query=query))


def set_dpr(page, dpr: float) -> None:
    """Draw the page's 3-D canvas at `dpr` from now on (viser's dev settings store, which its
    client exposes to end-to-end tests), then two frames."""
    page.evaluate("dpr => window.__viserTestpoints.devSettings.set({fixedDpr: dpr})", dpr)
    page.wait_for_function("dpr => window.__viserTestpoints.devSettings.get().fixedDpr === dpr", arg=dpr)
    page.evaluate(FRAMES)


def open_page(opener, url: str, ready: str = "Step 10 ms", dpr: float = PAGE_DPR, **page_options):
    """A page of the app at `url` (opener: the browser, or a browser context) once its panel is
    there and its scene lit (see `settle`); its waits allow for software WebGL on a loaded machine."""
    page = opener.new_page(**page_options)
    page.set_default_timeout(120_000)
    page.goto(at_dpr(url, dpr))
    page.wait_for_selector("canvas")
    page.get_by_role("button", name=ready, exact=True).wait_for()
    settle(page)
    return page


class Stage:
    """One app on every model (a switch of models is a command: the page's own model choice) and
    one Chromium page on it, opened once: a page costs 10-50 s of software WebGL to open, so the
    browser tests share it, each from `reset()`."""

    def __init__(self, browser) -> None:
        from blindgrasp.app.web.server import build_app
        from blindgrasp.sim.backends import make_models
        from blindgrasp.sim.scenario import load_scenario

        self.app = build_app(make_models("mujoco"), load_scenario("paper-steps"), port=0)
        self.app.loop.start()
        self.page = open_page(browser, self.app.url, viewport=STAGE_VIEWPORT)
        self.dpr = PAGE_DPR
        assert wait_until(lambda: len(self.app.server.get_clients()) == 1 and len(self.app.panels) == 1, timeout=60)
        self.client = next(iter(self.app.server.get_clients().values()))  # the server's handle: its camera
        assert wait_until(lambda: not math.isnan(_camera_z(self.client)))  # its camera came

    def reset(self, models: str = "mujoco", scenario: str = "paper-steps", run: bool = False):
        """The app as a page first shows it: `models`, `scenario` at its start (its timeline
        running if `run`, else paused there), speed 1, steering the virtual frame, no display switch
        on, the terms as Terms() has them unless the scenario sets its own, pausing where a
        scenario ends (Run on off), the first camera, the Steer tab; the view drawn after it."""
        from blindgrasp.app.loop import commands as cmd
        from blindgrasp.app.loop.view import DISPLAY_KEYS
        from blindgrasp.app.web.scene import FIRST_VIEW, GRASP_CENTRE, VIEWS
        from blindgrasp.control.gains import TERM_NAMES, Terms
        from blindgrasp.sim.scenario import load_scenario

        app = self.app
        app.loop.submit(
            cmd.Batch(
                (
                    cmd.Live(),
                    cmd.SetModels(models),
                    # the terms as a Terms() has them, then the scenario's own: one without [terms]
                    # keeps the app's (a test's reflex switched on changed the next tests' squeeze)
                    *(cmd.SetTerm(name, getattr(Terms(), name)) for name in TERM_NAMES),
                    cmd.LoadScenario(load_scenario(scenario)),
                    cmd.SetSpeed(1.0),
                    cmd.SetSteer("virtual"),
                    cmd.SetRunOn(False),
                    cmd.SetDisplay(tuple((k, models == "both" and k == "trails") for k in DISPLAY_KEYS)),
                    cmd.RunTimeline() if run else cmd.Reset(play=False),
                )
            )
        )
        view = app.flush()

        def first_camera() -> None:
            self.client.camera.up_direction = (0.0, 0.0, 1.0)
            self.client.camera.position = tuple(GRASP_CENTRE + VIEWS[FIRST_VIEW])
            self.client.camera.look_at = tuple(GRASP_CENTRE)

        app.events.run(first_camera)
        if self.page.viewport_size != STAGE_VIEWPORT:
            self.page.set_viewport_size(STAGE_VIEWPORT)
        if self.dpr != PAGE_DPR:
            self.sharp(PAGE_DPR)
        self.page.keyboard.press("Escape")
        self.page.get_by_role("tab", name="Steer").click()
        return view

    def sharp(self, dpr: float = SHARP_DPR) -> None:
        """The 3-D canvas drawn at `dpr` until the next reset (PAGE_DPR's comment)."""
        set_dpr(self.page, dpr)
        self.dpr = dpr

    @contextlib.contextmanager
    def sharpened(self):
        """The 3-D canvas drawn at SHARP_DPR within the block, then at the DPR it had."""
        dpr = self.dpr
        self.sharp()
        try:
            yield
        finally:
            self.sharp(dpr)

    def rest(self) -> None:
        """Between tests: the page shrunk to a few pixels (software WebGL draws a full page all the
        time: some 0.6 of a core, taken from the other tests), the simulation paused."""
        from blindgrasp.app.loop import commands as cmd

        self.app.loop.submit(cmd.Pause())
        self.page.set_viewport_size(RESTING_VIEWPORT)

    def close(self) -> None:
        self.page.close()
        self.app.stop()


@pytest.fixture(scope="session")
def _stage(browser):
    made = Stage(browser)
    yield made
    made.close()


@pytest.fixture
def stage(_stage):
    """The shared app and page (Stage), reset to MuJoCo on paper-steps, paused at its start."""
    _stage.reset()
    yield _stage
    _stage.rest()
    assert_viser_written_on_its_loop()


def page_drawn(app, client, timeout: float = 60.0) -> None:
    """The page of viewer `client` (the server's handle) has drawn every scene message sent to it
    before this call: it answers a render request only after (viser_private.when_drawn)."""
    import concurrent.futures

    from blindgrasp.app.web import viser_private

    app.flush(timeout)
    answered: concurrent.futures.Future = concurrent.futures.Future()
    app.events.run(viser_private.when_drawn, client, answered.set_result, timeout)
    assert answered.result(timeout + 5.0), "the page did not draw in time"


def portrait_of(camera, width: int, height: int) -> bool:
    """The viewer's camera reports a canvas of this CSS size's shape (it reports device pixels: the
    CSS size times the page's fixed DPR, PAGE_DPR)."""
    return camera.image_height > 0 and abs(camera.image_width / camera.image_height - width / height) < 0.01


def canvas_pixels(page, path) -> np.ndarray:
    """The 3-D canvas as the page shows it (RGB in [0, 1])."""
    from matplotlib.image import imread

    page.locator("canvas").first.screenshot(path=str(path))
    return imread(str(path))[..., :3]


def project(camera, point, box) -> np.ndarray:
    """Page pixel of a world point, from the camera the browser reported (camera-to-world
    rotation, x right, y down, z forward; fov vertical) and the canvas' place on the page."""
    from blindgrasp.control.rotations import quat_to_matrix

    rot = quat_to_matrix(np.asarray(camera.wxyz))
    p = rot.T @ (np.asarray(point) - np.asarray(camera.position))
    focal = 0.5 * box["height"] / np.tan(0.5 * camera.fov)
    return np.array(
        [box["x"] + 0.5 * box["width"] + focal * p[0] / p[2], box["y"] + 0.5 * box["height"] + focal * p[1] / p[2]]
    )


def look_at(app, client, point, offset=(0.02, -0.12, 0.06)) -> None:
    """Put this viewer's camera at a known pose near `point` (from the server, on its event loop)
    and wait until the page has taken it and reported it back."""
    eye = np.asarray(point) + np.asarray(offset)

    def put() -> None:
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = eye
        client.camera.look_at = point

    from blindgrasp.control.rotations import quat_to_matrix

    def taken() -> bool:  # the page reports the camera there, and turned to the point (z forward)
        camera = client.camera
        forward = quat_to_matrix(np.asarray(camera.wxyz))[:, 2]
        to_point = (np.asarray(point) - camera.position) / np.linalg.norm(np.asarray(point) - camera.position)
        return np.allclose(camera.position, eye, atol=1e-4) and forward @ to_point > 1.0 - 1e-6

    app.events.run(put)
    assert wait_until(taken), f"the camera is at {client.camera.position}, not turned to {point}"
    page_drawn(app, client)


def mouse_drag(page, client, handle, toward, pixels: float, moves: int = 5, hold: bool = False) -> np.ndarray:
    """Press the mouse on the world point `handle` and move it `pixels` towards `toward` in a few
    moves (each input event waits for the software-rendered page), then let go unless `hold`;
    the point it ends at. The hover first: the handle lights up under the mouse before the press."""
    box = page.locator("canvas").first.bounding_box()
    start = project(client.camera, handle, box)
    along = project(client.camera, toward, box) - start
    along /= np.linalg.norm(along)
    page.mouse.move(*start)
    page.evaluate(FRAMES)  # the hover is drawn (the handle is picked on the next frame)
    page.mouse.down()
    for k in range(1, moves + 1):
        page.mouse.move(*(start + along * pixels * k / moves))
    if not hold:
        page.mouse.up()
    return start + along * pixels


FRAMES = "() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"  # two frames drawn


def pytest_collection_modifyitems(config, items) -> None:
    """Each test runs on the worker of its file (its module fixtures are made once), but for those
    marked BROWSER_GROUP, which all share one worker (its Chromium and its Stage), and those marked
    PAGES_GROUP, which share another (its Chromium). Both are marked `browser`."""
    for item in items:
        groups = [m.args[0] if m.args else m.kwargs.get("name") for m in item.iter_markers("xdist_group")]
        if not groups:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
        elif "browser" in groups or "pages" in groups:
            item.add_marker(pytest.mark.browser)
