"""Hostile and careless users of the web app, round two (issue 24's web half, issue 22's private API).

Each test is one defect as it was reproduced: another web page steering the local server, stalled
viewers holding seats, download floods, a build outliving its viewer or the server, a large
results.csv, guessing the presenter key, a Study point given as a path, connection churn. All on
loopback: 127.0.0.2 stands for another address (and, for the browser, another origin).
"""

import http.server
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import viser
from websockets.exceptions import InvalidStatus

from blindgrasp.app.tools.soak import rss_mb
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web import access as access_module
from blindgrasp.app.web import traffic
from blindgrasp.app.web.export import BUILD_NICE, MAX_DOWNLOADS
from blindgrasp.app.web.server import build_app
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import PAGES_GROUP, at_dpr, free_port, later, roundtrip, wait_until

ROOT = Path(__file__).resolve().parents[1]
CEILING_MB = 700.0  # a download flood or the soak: the server's growth plus its one build child


def _app(**kwargs):
    application = build_app(MujocoBackend(), load_scenario("hold"), port=0, **kwargs)
    application.loop.start()
    return application


@pytest.fixture
def app():
    application = _app()
    yield application
    application.stop()


def _niceness(pids: list[int]) -> list[int | None]:
    """Each process's niceness (None for one that has ended)."""
    found = []
    for pid in pids:
        try:
            found.append(os.getpriority(os.PRIO_PROCESS, pid))
        except OSError:
            found.append(None)
    return found


def _build_children(pid: int | None = None) -> list[int]:
    """The live multiprocessing children (spawned build processes) of a process."""
    pid = pid or os.getpid()
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for kid in kids:
            try:
                cmdline = Path(f"/proc/{kid}/cmdline").read_bytes()
                state = Path(f"/proc/{kid}/stat").read_text().split(")")[-1].split()[0]
            except OSError:
                continue
            if b"spawn_main" in cmdline and state != "Z":
                found.append(int(kid))
    return found


def _rss_mb(pid: int) -> float:
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except OSError:
        return 0.0


def _fill_history(app, rows: int) -> None:
    """The history filled to `rows` with copies of its last sample (on the simulation thread, its owner)."""

    def fill(state) -> None:
        recording = state.recording
        row = recording.row(-1)
        for k in range(rows - len(recording)):  # values of one real sample
            recording.add({**row, "t": 1000.0 + k * 0.01})

    app.loop.inspect(fill)


# -- 1. another web page ---------------------------------------------------------------------------------
@pytest.fixture
def other_origin_page():
    """A page served from another origin, http://127.0.0.2:<port>, whose script opens a websocket
    to the app, sends a drag of the target, and records what happened in window.result."""
    pages: dict[str, bytes] = {}

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            body = pages.get(self.path.split("?")[0], b"")
            self.send_response(200 if body else 404)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.2", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield pages, f"http://127.0.0.2:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def _hijack_page(app_port: int, x_d) -> bytes:
    camera = {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [0.15, 0.15, 0.15],
        "fov": 1.0,
        "near": 0.01,
        "far": 10.0,
        "image_height": 480,
        "image_width": 640,
        "look_at": [0.0, 0.02, 0.08],
        "up_direction": [0.0, 0.0, 1.0],
    }
    moved = [float(v) for v in np.asarray(x_d) + [0.0, 0.004, 0.0]]
    frames = [
        camera,
        *(
            {"type": t, "name": "/target", "owner": owner, **extra}
            for owner in ("", "0", "1")
            for t, extra in (
                ("TransformControlsDragStartMessage", {}),
                ("TransformControlsUpdateMessage", {"wxyz": [1.0, 0.0, 0.0, 0.0], "position": moved}),
                ("TransformControlsDragEndMessage", {}),
            )
        ),
    ]
    encoded = json.dumps([list(msgspec.msgpack.encode(f)) for f in frames])
    script = f"""
      window.result = {{opened: false, messages: 0, closed: false}};
      const ws = new WebSocket("ws://127.0.0.1:{app_port}", ["viser-v{viser.__version__}"]);
      ws.binaryType = "arraybuffer";
      ws.onopen = () => {{ window.result.opened = true;
                          for (const f of {encoded}) ws.send(new Uint8Array(f)); }};
      ws.onmessage = () => {{ window.result.messages += 1; }};
      ws.onclose = () => {{ window.result.closed = true; }};
    """
    return f"<!doctype html><html><body><script>{script}</script></body></html>".encode()


@PAGES_GROUP
def test_a_page_of_another_origin_cannot_connect(app, other_origin_page, browser):
    """Chromium opens a page from http://127.0.0.2:<port>; its script's websocket to the app on
    127.0.0.1 is refused at the handshake: it never opens, receives nothing, moves nothing."""
    pages, origin = other_origin_page
    x_d = app.loop.view.settings.targets.x_d.copy()
    pages["/"] = _hijack_page(app.server.get_port(), x_d)
    page = browser.new_page()
    try:
        page.goto(origin + "/")
        assert wait_until(lambda: page.evaluate("window.result.closed"))
        result = page.evaluate("window.result")
    finally:
        page.close()
    assert result == {"opened": False, "messages": 0, "closed": True}
    assert app.access.refused_origins >= 1
    view = app.flush()  # the handshake is refused before viser: no command can have come of it
    np.testing.assert_array_equal(view.settings.targets.x_d, x_d)
    assert app.panels == {}


def test_only_the_servers_own_origin_and_the_allowed_ones(capsys):
    """A script sending Origin: http://evil.example is refused (403) before viser sees it; the
    page's own origin and an --allow-origin one connect; a DNS name rebound to this machine is
    not its own origin."""
    application = _app(allow_origins=("https://lecture.example:8443",))
    port = application.server.get_port()
    try:
        with pytest.raises(InvalidStatus, match="403"):
            ViserTestClient(port, origin="http://evil.example")
        with pytest.raises(InvalidStatus, match="403"):
            ViserTestClient(port, origin=f"http://127.0.0.1:{port + 1}")  # another local server's page
        assert application.loop.view.running and application.panels == {}
        own = ViserTestClient(port, origin=f"http://127.0.0.1:{port}")
        embedding = ViserTestClient(port, origin="https://lecture.example:8443")
        # Each steers: the Play / pause button toggles, so one click at a time, its effect seen
        # before the next (two at once: the second, handled after the first's pause was
        # published, played again).
        toggles = [(v, v.gui_uuid("Pause")) for v in (own, embedding)]
        for (viewer, button), running in zip(toggles, (False, True), strict=True):
            viewer.click(button)
            assert wait_until(lambda running=running: application.loop.view.running == running)
        for viewer, _ in toggles:
            viewer.close()
    finally:
        application.stop()
    access = application.access
    assert access.origin_allowed("http://127.0.0.1:8080", "127.0.0.1:8080")
    assert access.origin_allowed("http://[::1]:8080", "[::1]:8080")
    assert not access.origin_allowed("http://evil.example:8080", "evil.example:8080")  # DNS rebinding
    assert not access.origin_allowed("null", "127.0.0.1:8080")
    from blindgrasp.app.cli import main

    assert main(["serve", "--allow-origin", "evil.example/x", "--port", "0"]) == 2
    assert "--allow-origin" in capsys.readouterr().err


# -- 2. stalled viewers ---------------------------------------------------------------------------------
def test_viewers_that_stop_reading_are_dropped_and_free_their_seats():
    """Two raw websockets send their camera and never read; with --max-viewers 2 a third viewer
    gets in once what is queued for them stays over the bound (here 300 kB for 2 s)."""
    application = _app(max_viewers=2, queue_bound=300_000, queue_seconds=2.0)
    port = application.server.get_port()
    stalled = [ViserTestClient(port, read=False) for _ in range(2)]
    try:
        assert wait_until(lambda: len(application.panels) == 2)
        assert wait_until(lambda: len(application.panels) == 0, timeout=40), "the stalled viewers kept their seats"
        assert application.queue_watch.dropped == 2
        viewer = ViserTestClient(port)
        viewer.click(viewer.gui_uuid("Pause"))
        assert wait_until(lambda: not application.loop.view.running)
        assert not any("full" in n for n in viewer.notifications()) and not viewer.closed
        viewer.close()
    finally:
        for s in stalled:
            s.close()
        application.stop()


# -- 3. downloads ----------------------------------------------------------------------------------------
def test_a_build_ends_when_its_viewer_leaves(app, tmp_path, monkeypatch):
    """Connect, click Download replay (HTML) of the full 3-minute history, leave as soon as its
    build has started, three times: each build process ends when its viewer leaves (long before
    it could have finished), and the temporary folders are gone."""
    import tempfile

    from blindgrasp.app.loop.simloop import EXPORT_CAP

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    _fill_history(app, EXPORT_CAP)
    port = app.server.get_port()
    for k in range(3):
        viewer = ViserTestClient(port)
        viewer.click(viewer.gui_uuid("Download replay (HTML)"))
        assert wait_until(lambda: len(_build_children()) == 1), "no build started"
        if k == 0:  # it yields to the simulation: niced by BUILD_NICE (once it has started up)
            assert wait_until(lambda: _niceness(_build_children()) == [os.getpriority(os.PRIO_PROCESS, 0) + BUILD_NICE])
        viewer.close()
        assert wait_until(lambda: not _build_children()), "the build outlived its viewer"
        assert wait_until(lambda: app.exporter.cancelled == k + 1 and not app.exporter.busy_any())
    assert not list(tmp_path.glob("blindgrasp-export-*"))
    assert app.exporter.completed == 0


def test_a_download_flood_is_limited_server_wide(app):
    """Eight viewers click Download replay (HTML) at once: MAX_DOWNLOADS are taken, the rest are
    told the server is busy; one build at a time; the server and its build children stay under
    the stated ceiling; the viewers stay connected."""
    # 5 s: the builds take seconds each, and the eight clicks all arrive long before the first ends
    # (a build's child process alone takes a second to start).
    _fill_history(app, 500)
    # The builds at the niceness of everything else on the machine. This test once failed on a quiet
    # machine: its builds, niced to yield to every other process (then at 10: a tenth of a core
    # against one busy process), yielded to the other test worker's Chromium, and three took over
    # its 120 s. The limits are what is checked here, not priorities: no time is judged (the wait
    # below is a guard against a hang), and the builds take the machine's share the tests take.
    app.exporter.nice = 0
    port = app.server.get_port()
    viewers = [ViserTestClient(port) for _ in range(8)]
    buttons = [v.gui_uuid("Download replay (HTML)") for v in viewers]
    rss0, peak, most = rss_mb(), 0.0, 0
    stop = threading.Event()

    def sample() -> None:
        nonlocal peak, most
        while not stop.is_set():
            kids = _build_children()
            most = max(most, len(kids))
            peak = max(peak, rss_mb() + sum(_rss_mb(k) for k in kids))
            time.sleep(0.05)  # the memory sampler's period (a measurement, not a wait)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        for v, b in zip(viewers, buttons, strict=True):
            v.click(b)
        told = lambda: sum(any("busy" in n for n in v.notifications()) for v in viewers)  # noqa: E731
        assert wait_until(lambda: told() >= len(viewers) - MAX_DOWNLOADS)
        assert wait_until(lambda: app.exporter.completed == MAX_DOWNLOADS and not app.exporter.busy_any(), timeout=600)
        assert not any(v.closed for v in viewers) and app.queue_watch.dropped == 0
    finally:
        stop.set()
        sampler.join(2)
        for v in viewers:
            v.close()
    print(f"download flood: server {rss0:.0f} MB before, peak with build children {peak:.0f} MB, builds at once {most}")
    assert most == 1
    assert peak - rss0 < CEILING_MB, f"{peak - rss0:.0f} MB over the server's own"


@pytest.mark.soak
def test_a_short_soak_of_stalled_readers_download_floods_and_churn():
    """10 s of all of it at once: two viewers that never read, a churning process at full speed,
    viewers that click Download replay (HTML) and leave; the server and its build children stay
    under the stated ceiling, and the seats come back."""
    import multiprocessing as mp

    from blindgrasp.app.tools.viser_client import churn

    application = _app(max_viewers=8, queue_bound=300_000, queue_seconds=2.0)
    application.access._connects = traffic.Budget(1.0, 4.0)  # outrun by a churn at any machine's speed
    _fill_history(application, 2000)
    port = application.server.get_port()
    rss0, peak = rss_mb(), 0.0
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    churner = ctx.Process(target=churn, args=(port, 120, out))
    stalled = [ViserTestClient(port, read=False) for _ in range(2)]
    churner.start()
    end = time.monotonic() + 10.0
    try:
        while time.monotonic() < end:
            try:
                viewer = ViserTestClient(port)
                viewer.click(viewer.gui_uuid("Download replay (HTML)"))
                time.sleep(1.0)  # a viewer stays a second, as in a hall (the soak's pace)
                viewer.close()
            except (InvalidStatus, AssertionError):  # refused by the churn's rate, or a full hall
                time.sleep(0.2)  # refused: the next one a moment later (the soak's pace)
            peak = max(peak, rss_mb() + sum(_rss_mb(k) for k in _build_children()))
        churner.join(60)
        assert wait_until(lambda: not _build_children() and not application.exporter.busy_any())
        # Every seat back: the stalled two too, dropped once what is queued for them has stayed over
        # the bound (their sockets' own buffers fill first: on a loaded machine that outlasts the 10 s).
        assert wait_until(lambda: application.access.viewers == 0, timeout=60), application.access.viewers
        after = rss_mb()
    finally:
        for s in stalled:
            s.close()
        if churner.is_alive():
            churner.kill()
        application.stop()
    access, exporter = application.access, application.exporter
    print(
        f"soak: server {rss0:.0f} MB before, peak {peak:.0f} MB with build children, {after:.0f} MB after; "
        f"{application.queue_watch.dropped} stalled dropped, {access.refused_connections} refused, "
        f"{exporter.cancelled} exports cancelled, {exporter.completed} completed"
    )
    assert application.queue_watch.dropped >= 2 and application.access.refused_connections > 0
    assert peak - rss0 < CEILING_MB


# -- 5. serve stopped during an export -------------------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_serve_stopped_during_an_export_leaves_nothing(tmp_path, sig):
    """serve stopped while a build child makes an HTML replay: Ctrl+C and SIGTERM end the child and
    remove its folder; SIGKILL gives serve no say, and the child dies with it all the same (it asked
    the kernel for a signal when its parent dies: issue 35 item 10) and removes its own folder."""
    port = free_port()
    env = {**os.environ, "TMPDIR": str(tmp_path), "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", "")}
    server = subprocess.Popen(
        [sys.executable, "-m", "blindgrasp", "serve", "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    viewer = None
    try:
        assert wait_until(lambda: _port_open(port), timeout=120), "serve did not start"
        viewer = ViserTestClient(port)
        button = viewer.gui_uuid("Download replay (HTML)")
        assert viewer.wait_for(lambda: len(viewer.positions("/virtual_frame")) > 50, timeout=60)  # a little history
        viewer.click(button)
        assert wait_until(lambda: bool(_build_children(server.pid))), "no build started"
        children = _build_children(server.pid)
        # Signalled once the child has said how it ends (export.build: its SIGTERM handler and its
        # death signal, then its niceness). Before that, in the child's first instants while its
        # interpreter starts (a loaded machine: seconds), a SIGKILLed server leaves the folder to
        # the next serve's sweep (export.py: a folder whose server is gone); that once failed here.
        niced = os.getpriority(os.PRIO_PROCESS, server.pid) + BUILD_NICE
        assert wait_until(lambda: _niceness(children) == [niced]), "the build child never started its work"
        assert list(tmp_path.glob("blindgrasp-export-*"))
        server.send_signal(sig)
        assert server.wait(timeout=30) == (-signal.SIGKILL if sig == signal.SIGKILL else 0), server.stderr.read()
    finally:
        if viewer is not None:
            viewer.close()
        if server.poll() is None:
            server.kill()
            server.wait()
    assert wait_until(lambda: not any(Path(f"/proc/{c}").exists() and _not_zombie(c) for c in children))
    assert wait_until(lambda: not list(tmp_path.glob("blindgrasp-export-*")))


def _not_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


# -- 8 and 11. the Study folder --------------------------------------------------------------------------
def _results(folder: Path, rows: int, pad: int = 0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["id,backend,k_x,scenario,status,error"]
    lines += [f"p{k:06d},mujoco,{k},{'s' * pad},ok," for k in range(rows)]
    (folder / "results.csv").write_text("\n".join(lines) + "\n")
    return folder / "results.csv"


def test_a_large_results_csv_is_refused_unread(app, tmp_path):
    from blindgrasp.app.web.panel.study import MAX_RESULTS_BYTES

    big = _results(tmp_path / "big", 20_000, pad=MAX_RESULTS_BYTES // 20_000)
    viewer = ViserTestClient(app.server.get_port())
    try:
        viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("results.csv"), updates={"value": str(big)})
        rss0 = rss_mb()
        viewer.click(viewer.gui_uuid("Read the results"))
        assert wait_until(lambda: any("at most" in n and "MB" in n for n in viewer.notifications()))
        assert rss_mb() - rss0 < 20.0
        panel = next(iter(app.panels.values()))
        assert next(f for f in panel.folders if type(f).__name__ == "StudyFolder").results is None
    finally:
        viewer.close()


def test_a_study_point_is_an_id_of_the_study_never_a_path(app, tmp_path):
    """A hand-made message sets the Point to a path, or the results field to 5,000 characters:
    both refused with a notice, nothing loaded, no exception."""
    results = _results(tmp_path / "study", 3)
    secret = tmp_path / "elsewhere" / "points" / "x"
    secret.mkdir(parents=True)
    (secret / "scenario.toml").write_text('name = "stolen"\nduration = 1.0\n')
    viewer = ViserTestClient(app.server.get_port())
    try:
        field = viewer.gui_uuid("results.csv")
        viewer.send("GuiUpdateMessage", uuid=field, updates={"value": "a" * 5000})
        viewer.click(viewer.gui_uuid("Read the results"))
        assert wait_until(lambda: any("at most 1024 characters" in n for n in viewer.notifications()))
        viewer.send("GuiUpdateMessage", uuid=field, updates={"value": str(results)})
        viewer.click(viewer.gui_uuid("Read the results"))
        assert wait_until(lambda: "p000000" in str(viewer.props("Point").get("options")))
        point = viewer.gui_uuid("Point")
        for value in ("../../elsewhere/points/x", "../../../" * 3 + str(secret)[1:], "q" * 5000):
            viewer.send("GuiUpdateMessage", uuid=point, updates={"value": value})
            viewer.click(viewer.gui_uuid("Load this point"))
        # Refused each time (repeats of a notice still on screen merge into it: app/web/panel).
        assert wait_until(lambda: any("choose a point of the study" in n for n in viewer.notifications()))
        view = roundtrip(app, viewer)
        assert view.scenario.name == "hold" and view.running
    finally:
        viewer.close()


# -- 9. the presenter key --------------------------------------------------------------------------------
def test_the_presenter_key_cannot_be_guessed(capsys):
    from blindgrasp.app.cli import main
    from blindgrasp.control.errors import ConfigError

    assert main(["serve", "--host", "127.0.0.2", "--presenter-key", "4821", "--port", "0"]) == 2
    assert "8 to 64" in capsys.readouterr().err
    with pytest.raises(ConfigError):
        build_app(MujocoBackend(), None, host="127.0.0.2", port=0, presenter_key="4821")
    application = build_app(
        MujocoBackend(), load_scenario("hold"), host="127.0.0.2", port=0, presenter_key="lecture-42"
    )
    application.loop.start()
    port = application.server.get_port()
    try:
        viewer = ViserTestClient(port, host="127.0.0.2")
        key, become = viewer.gui_uuid("Presenter key"), viewer.gui_uuid("Become presenter")
        for guess in ("0000", "0001"):  # as fast as a script can: the second is too soon
            viewer.send("GuiUpdateMessage", uuid=key, updates={"value": guess})
            viewer.click(become)
        assert wait_until(lambda: any("wait a moment" in n for n in viewer.notifications()))
        for guess in ("0002", "0003"):  # three wrong ones in all, a second apart: disconnected
            roundtrip(application, viewer)  # the guess before is answered, then ...
            application.access.clock = later(application.access.clock, access_module.KEY_GAP_S)  # ... a second later
            viewer.send("GuiUpdateMessage", uuid=key, updates={"value": guess})
            viewer.click(become)
        assert wait_until(lambda: viewer.closed), "three wrong keys and still connected"
        assert not application.access._presenters
        # Server-wide: many viewers guessing at once get "too many tries" past the burst.
        guessers = [ViserTestClient(port, host="127.0.0.2") for _ in range(int(access_module.KEY_BURST) + 3)]
        uuids = [(g.gui_uuid("Presenter key"), g.gui_uuid("Become presenter")) for g in guessers]
        for g, (k, b) in zip(guessers, uuids, strict=True):
            g.send("GuiUpdateMessage", uuid=k, updates={"value": "zzzzzzzz"})
            g.click(b)
        notices = lambda: [n for g in guessers for n in g.notifications()]  # noqa: E731
        assert wait_until(lambda: any("too many tries on this server" in n for n in notices()))
        for g in guessers:
            g.close()
    finally:
        application.stop()


# -- 14. connection churn --------------------------------------------------------------------------------
def test_connection_churn_is_rate_limited(app):
    """Connections opened and closed as fast as another process can (about 45 a second): past
    the burst they are refused (503) at the handshake, before any panel is built, and a watching
    viewer stays connected (its update rate is printed, not asserted: it is the machine's speed)."""
    import multiprocessing as mp

    from blindgrasp.app.tools.viser_client import churn

    port = app.server.get_port()
    watcher = ViserTestClient(port)
    watcher.gui_uuid("Pause")
    # The rate made small enough that a churn at any machine's speed outruns it (a loaded machine
    # opened 3 a second, within the 5 a second allowed, and none was refused): the rule is the same.
    rate, burst = 1.0, 4.0
    app.access._connects = traffic.Budget(rate, burst)
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    churner = ctx.Process(target=churn, args=(port, 120, out))
    churner.start()
    try:
        assert wait_until(lambda: app.access.viewers > 1)
        n0, w0 = len(watcher.positions("/virtual_frame")), time.perf_counter()
        opened, refused, seconds = out.get(timeout=120)
        wall = time.perf_counter() - w0
        updates = (len(watcher.positions("/virtual_frame")) - n0) / wall
        still_connected = not watcher.closed
    finally:
        churner.join(10)
        watcher.close()
    print(f"churn: {120 / seconds:.0f} connections/s tried, {refused} refused, the watcher got {updates:.0f} updates/s")
    assert refused > 0 and app.access.refused_connections == refused
    assert opened <= burst + rate * seconds + 2
    assert still_connected


# -- viser's private API ---------------------------------------------------------------------------------
PRIVATE = re.compile(
    r"_websock_\w+|\b_infra\b|\b_messages\b|_live_connections|_background_event_loop|"
    r"_client_state_from_id|_broadcast_buffer|\._impl\b|_async_message_buffer|_handle_from_node_name"
)


def test_viser_private_api_is_used_in_one_module():
    users = {
        str(p.relative_to(ROOT))
        for folder in ("app", "sim", "control")
        for p in (ROOT / folder).rglob("*.py")
        if PRIVATE.search(p.read_text())
    }
    assert users == {"app/web/viser_private.py"}
    code = ("import viser; viser.__version__ = '9.9.9'\n"
            "try:\n    import blindgrasp.app.web.viser_private\nexcept ImportError as e:\n    print(e)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60).stdout
    assert "viser 9.9.9 is installed" in out and "viser==1.1.1" in out


def _sent(monkeypatch, rate: float, seconds: float) -> list[str]:
    """A viewer's budget's verdicts on messages sent at `rate` a second for `seconds` of a hand-moved clock."""
    clock = [1000.0]
    monkeypatch.setattr(traffic.time, "monotonic", lambda: clock[0])
    budget = traffic.Budget()
    verdicts = []
    for _ in range(round(rate * seconds)):
        clock[0] += 1.0 / rate
        verdicts.append(budget.take())
    return verdicts


def test_a_flood_is_cut_off_and_a_person_is_not(monkeypatch):
    person = _sent(monkeypatch, 60.0, 20.0)  # a drag at 60 Hz for 20 s
    assert set(person) == {"ok"}
    flood = _sent(monkeypatch, 5000.0, 3.0)
    assert "flood" in flood and flood.index("flood") < 5000 * 2.0  # within 2 s
    # A backlog read late (a loaded server) comes in one burst, in much less than FLOOD_SECONDS:
    # counted by the messages dropped, it is still a flood.
    burst = _sent(monkeypatch, 1e6, 0.002)
    assert burst.count("drop") >= traffic.FLOOD_DROPS - 1 and burst[-1] == "flood"


# -- issue 35 (round three), 3: the hand-off ------------------------------------------------------------------
def _presenter_folder(application):
    """The presenter's PresenterFolder (the one viewer who entered the key)."""
    from blindgrasp.app.web.panel.presenter import PresenterFolder

    panels = [p for i, p in application.panels.items() if application.access.is_presenter(i)]
    return next(f for f in panels[0].folders if isinstance(f, PresenterFolder)) if panels else None


def test_35_3_the_hand_off_picks_the_viewer_by_id_never_by_name():
    """The issue's impostor: a spectator who joined before bob renames itself "bob" once the presenter
    has picked bob; "Let steer" still gives the controls to bob. Names are unique on the roster (the
    impostor's rename is refused); once bob is called otherwise the impostor may be "bob", and the
    presenter's pick, which follows bob's id through his rename, is still bob."""
    key, host = "lecture-42", "127.0.0.2"
    application = build_app(MujocoBackend(), load_scenario("hold"), host=host, port=0, presenter_key=key)
    application.loop.start()
    port, access = application.server.get_port(), application.access
    viewers = []
    try:
        impostor = ViserTestClient(port, host=host)  # joins first: "viewer 1"
        viewers.append(impostor)
        assert wait_until(lambda: len(access.roster()) == 1)
        ((impostor_id, _, _),) = access.roster()
        bob = ViserTestClient(port, host=host)
        viewers.append(bob)
        bob.send("GuiUpdateMessage", uuid=bob.gui_uuid("Your name"), updates={"value": "bob"})
        assert wait_until(lambda: "bob" in [name for _, name, _ in access.roster()])
        bob_id = next(c for c, name, _ in access.roster() if name == "bob")
        boss = ViserTestClient(port, host=host)
        viewers.append(boss)
        boss.send("GuiUpdateMessage", uuid=boss.gui_uuid("Presenter key"), updates={"value": key})
        boss.click(boss.gui_uuid("Become presenter"))
        assert wait_until(lambda: boss.props("Let steer")["visible"] is True)

        def option(name):  # the presenter's option for a viewer of this name, as the page offers it
            return next((o for o in boss.props("Viewer")["options"] if o.rsplit(" (#", 1)[0] == name), None)

        def roster_shown():  # the presenter's dropdown made from the roster as it is now
            folder = _presenter_folder(application)
            return folder is not None and folder._roster_seen == access.roster_version

        assert wait_until(lambda: option("bob") is not None)
        picked = option("bob")
        boss.send("GuiUpdateMessage", uuid=boss.gui_uuid("Viewer"), updates={"value": picked})
        assert wait_until(lambda: _presenter_folder(application).pick.value == picked)

        impostor.send("GuiUpdateMessage", uuid=impostor.gui_uuid("Your name"), updates={"value": "bob"})
        assert wait_until(lambda: impostor.notifications() or access.name(impostor_id) == "bob")
        assert wait_until(roster_shown)
        boss.click(boss.gui_uuid("Let steer"))
        assert wait_until(lambda: access.student is not None)
        assert access.student == bob_id, "the impostor got the controls"
        assert access.name(impostor_id) != "bob"
        assert any("another viewer is called 'bob'" in n for n in impostor.notifications())
        box = impostor.gui_uuid("Your name")
        impostor.send("GuiUpdateMessage", uuid=box, updates={"value": "BOB"})  # any case: the same name
        assert wait_until(lambda: any("'BOB'" in n for n in impostor.notifications()))

        # bob renames himself; the impostor takes "bob"; the pick followed bob's id, not the name.
        boss.click(boss.gui_uuid("Take back"))
        assert wait_until(lambda: access.student is None)
        bob.send("GuiUpdateMessage", uuid=bob.gui_uuid("Your name"), updates={"value": "bobby"})
        assert wait_until(lambda: access.name(bob_id) == "bobby")
        impostor.send("GuiUpdateMessage", uuid=box, updates={"value": "bob"})
        assert wait_until(lambda: access.name(impostor_id) == "bob")
        assert wait_until(roster_shown)
        assert _presenter_folder(application).pick.value == option("bobby")
        boss.click(boss.gui_uuid("Let steer"))
        assert wait_until(lambda: access.student is not None)
        assert access.student == bob_id
    finally:
        for viewer in viewers:
            viewer.close()
        application.stop()


# -- issue 35 (round three), 2: text from files reaches the page as text --------------------------------------
# Each payload, if it ran, would leave a trace the page keeps: a title, window.__pwned, a red page.
IFRAME = "<iframe srcdoc=\"<script>parent.document.title='PWNED-{}'</script>\"></iframe>"
STYLE = "<style>body{{background:rgb(255,0,0) !important}} .pwned-{}{{}}</style>"
IMG = '<img src="x" onerror="window.__pwned=\'{}\'">'
LINK = "[click-pwned-{}](javascript:window.__pwned=1)"
WATCH = """
window.__seen = [];
new MutationObserver(records => {
  for (const r of records) for (const n of r.addedNodes) {
    const tags = n.querySelectorAll ? [n, ...n.querySelectorAll("iframe, style, img, a, script")] : [];
    for (const e of tags)
      if (["IFRAME", "STYLE", "IMG", "A", "SCRIPT"].includes(e.tagName) && /pwned/i.test(e.outerHTML))
        window.__seen.push(e.outerHTML.slice(0, 120));
  }
  if (/pwned/i.test(document.title)) window.__seen.push("title " + document.title);
}).observe(document, {childList: true, subtree: true, characterData: true});
// The 3D view, drawn by software WebGL, is not what this test looks at: kept 1 pixel, it leaves the
// page's one thread to the panel (half the time on a loaded 2-core machine).
document.addEventListener("DOMContentLoaded", () => {
  const small = document.createElement("style");
  small.textContent = "canvas { visibility: hidden; width: 1px !important; height: 1px !important }";
  document.head.appendChild(small);
});
"""


def _payload_files(tmp_path):
    """A scenario (its name on the status line), a lesson (title, chapter title, text, question) and a
    sweep's results.csv (field, point id, backend, value, error) carrying the issue's payloads."""
    import tomli_w

    name = IFRAME.format("status") + IMG.format("status")
    assert len(name) <= 200 and name.isprintable()
    scenario = tmp_path / "payload.toml"
    scenario.write_text(tomli_w.dumps({"name": name, "duration": 600.0}))
    text = "\n\n".join((IFRAME.format("text"), STYLE.format("text"), IMG.format("text"), LINK.format("text")))
    text += '\n\n<a href="javascript:window.__pwned=1">anchor-pwned</a> and *emphasis* stays'
    lesson = tmp_path / "payload-lesson.toml"
    chapter = {"title": IMG.format("chapter"), "text": text, "question": IFRAME.format("question"), "scenario": "hold"}
    lesson.write_text(tomli_w.dumps({"name": "payload", "title": STYLE.format("lesson"), "chapter": [chapter]}))
    study = tmp_path / "study"
    study.mkdir()
    field = "gains.f_d`" + IMG.format("field") + "`"
    header = ["id", "backend", field, "status", "error", "mismatch_angle_deg"]
    row = [IFRAME.format("study"), IMG.format("backend"), STYLE.format("value"), "ok", IFRAME.format("error"), "1.5"]
    import csv

    with open(study / "results.csv", "w", newline="", encoding="utf-8") as f:
        csv.writer(f).writerows([header, row])
    return scenario, lesson, study / "results.csv"


@PAGES_GROUP
def test_35_2_text_from_files_reaches_the_page_as_text(browser, tmp_path):
    """A scenario's name (status line), a lesson's title, chapter title, text and question (Lesson
    tab) and a results.csv's fields (Study tab), each carrying an <iframe srcdoc="<script>...">, a
    <style>, an <img onerror> and a javascript: link, in a real page: no script runs (the title is
    unchanged, window.__pwned unset), no iframe, style, image or link of theirs is ever made, the
    page is not red; the payloads are shown as the text they are, and a lesson's *emphasis* stays."""
    from blindgrasp.app.lesson.format import load_lesson
    from blindgrasp.app.loop import commands as cmd

    scenario, lesson, results = _payload_files(tmp_path)
    application = build_app(MujocoBackend(), load_scenario("hold"), port=0)
    application.study = str(results)
    application.lesson.open(load_lesson(lesson))
    application.loop.start()
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    try:
        page.set_default_timeout(90_000)  # software WebGL on a loaded 2-core machine
        page.add_init_script(WATCH)
        page.goto(at_dpr(application.url))
        text = "() => document.body.textContent"
        page.wait_for_function(f"() => ({text})().includes('Question to the class')")  # the Lesson tab
        application.loop.submit(cmd.LoadScenario(load_scenario(scenario)))
        application.loop.submit(cmd.RunTimeline())  # the status line: "scenario 'NAME': t s of 600 s"
        page.wait_for_function(f"() => ({text})().includes(' s of 600 s')")
        page.get_by_role("tab", name="Study").click()
        read = page.get_by_role("button", name="Read the results")
        if not read.is_visible():  # the Study folder (open with --study), in the tab
            page.get_by_text("Study", exact=True).last.click()
        read.click()
        page.wait_for_function(f"() => ({text})().includes('mismatch_angle_deg 1.5')")  # the point's line
        shown = page.evaluate(text)
        seen = page.evaluate(
            """() => ({seen: window.__seen, title: document.title, pwned: window.__pwned === undefined ? null
                : String(window.__pwned), iframes: document.querySelectorAll("iframe").length,
                background: getComputedStyle(document.body).backgroundColor,
                emphasis: [...document.querySelectorAll("em")].some(e => e.textContent === "emphasis")})"""
        )
    finally:
        page.close()  # (the session's browser goes on)
        application.stop()
    assert seen["seen"] == [] and "PWNED" not in seen["title"], seen
    assert seen["pwned"] is None and seen["iframes"] == 0 and seen["background"] != "rgb(255, 0, 0)", seen
    for where in ("status", "text", "question", "study", "error"):  # shown, as text
        assert IFRAME.format(where) in shown, where
    for where in ("chapter", "backend", "field", "text"):
        assert IMG.format(where) in shown, where
    assert STYLE.format("lesson") in shown and STYLE.format("value") in shown and LINK.format("text") in shown
    assert seen["emphasis"], "a lesson's markdown is still markdown"


def test_the_exporter_counts_every_outcome_of_exports_at_once(monkeypatch):
    """The exporter's counts (completed, cancelled, failed), which the tests and the soak read
    exactly, kept under its lock: 96 exports at once from as many threads, with the interpreter
    switching threads every microsecond, are all counted, each once."""
    import sys
    import types

    from blindgrasp.app.web import export

    class Events:
        def call(self, fun, *args):
            fun(*args)

        def run(self, fun, *args, timeout=None):
            return fun(*args)

    monkeypatch.setattr(export, "MAX_DOWNLOADS", 1000)
    monkeypatch.setattr(export, "stream_file", lambda *a, **k: None)  # the file is sent elsewhere
    monkeypatch.setattr(export.viser_private, "client_gone", lambda client: client.client_id % 3 == 1)
    exporter = export.Exporter(Events())
    outcomes = []
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        for k in range(96):
            arrays = (lambda: {"t": np.zeros(3)}) if k % 3 != 2 else (lambda: 1 / 0)  # a third fail
            client = types.SimpleNamespace(client_id=k)
            assert exporter.start(client, f"f{k}.npz", "npz", arrays, done=outcomes.append) is None
        assert wait_until(lambda: len(outcomes) == 96, timeout=60)
    finally:
        sys.setswitchinterval(old)
    assert (exporter.completed, exporter.cancelled, len(exporter.failed)) == (32, 32, 32)


def test_a_video_in_the_making_holds_no_other_download_back(monkeypatch):
    """A video renders for minutes; another viewer's CSV is built and sent meanwhile (it took 83.6 s
    instead of 1.7 s while the video held the one build lock: issue 35 item 7). A second video
    waits for the first: one render at a time."""
    import threading
    import types

    from blindgrasp.app.web import export

    class Events:
        def call(self, fun, *args):
            fun(*args)

        def run(self, fun, *args, timeout=None):
            return fun(*args)

    rendering, release = threading.Event(), threading.Event()
    renders = []

    def slow_render(self, client, data, out, meta) -> None:  # the video child, held until released
        renders.append(client.client_id)
        rendering.set()
        assert release.wait(60)
        out.write_bytes(b"mp4")

    monkeypatch.setattr(export.Exporter, "_render_video", slow_render)
    monkeypatch.setattr(export, "stream_file", lambda *a, **k: None)
    monkeypatch.setattr(export.viser_private, "client_gone", lambda client: False)
    exporter = export.Exporter(Events())
    done = {}
    arrays = {"t": np.arange(3.0), "x": np.zeros((3, 3))}
    try:
        assert (
            exporter.start(types.SimpleNamespace(client_id=1), "v.mp4", "mp4", lambda: arrays, done=done.setdefault)
            is None
        )
        assert rendering.wait(30)
        assert (
            exporter.start(types.SimpleNamespace(client_id=2), "v.mp4", "mp4", lambda: arrays, done=done.setdefault)
            is None
        )
        assert (
            exporter.start(types.SimpleNamespace(client_id=3), "t.csv", "csv", lambda: arrays, done=done.setdefault)
            is None
        )
        assert wait_until(lambda: exporter.completed == 1, timeout=120), "the CSV waited for the video"
        assert renders == [1]  # the second video waits its turn
    finally:
        release.set()
    assert wait_until(lambda: exporter.completed == 3, timeout=60) and renders == [1, 2]
