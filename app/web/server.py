"""`blindgrasp serve`: the viser server, the simulation thread, the scene, one panel per viewer."""

from __future__ import annotations

import contextlib
import signal
import socket
import sys
import threading
import time

import numpy as np
import viser

from blindgrasp.app.lesson.format import Lesson
from blindgrasp.app.lesson.player import LessonPlayer
from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import EXPORT_CAP, SAMPLE_DT, LoopView, SimLoop
from blindgrasp.app.loop.status import Code, Status
from blindgrasp.app.web import viser_private
from blindgrasp.app.web.access import Access
from blindgrasp.app.web.defaults import DEFAULT_HOST, DEFAULT_PORT, LOCAL_HOSTS, MAX_VIEWERS_DEFAULT
from blindgrasp.app.web.drawing import Drawer
from blindgrasp.app.web.export import VIDEO_COLUMNS, Exporter, export_arrays, export_names, video_meta
from blindgrasp.app.web.panel import Panel, Shared
from blindgrasp.app.web.panel.plots import PLOT_HZ, plot_data
from blindgrasp.app.web.panel.readouts import mismatch_markdown
from blindgrasp.app.web.panel.status import status_markdown
from blindgrasp.app.web.scene import FIRST_VIEW, FOV_DEG, GRASP_CENTRE, VIEWS, HandScene, traces_of
from blindgrasp.app.web.traffic import QueueWatch
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.scenario import Scenario

READOUT_HZ = 5.0


class PortInUse(BlindgraspError, OSError):
    """The port the user asked for is taken."""


def check_port_free(host: str, port: int) -> None:
    """Raise PortInUse when host:port cannot be bound (viser would silently take the next one).

    SO_REUSEADDR, as the server itself binds: a socket of a server stopped a moment ago lingers
    in TIME-WAIT for about a minute, and without it every restart on the same port would fail."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise PortInUse(
                f"port {port} on {host} is already in use ({exc.strerror}); try another, e.g. --port {port + 1}"
            ) from None


class App:
    """The running web app: server, simulation loop, shared scene, viewers' panels."""

    def __init__(
        self,
        server: viser.ViserServer,
        loop: SimLoop,
        access: Access,
        start_on_first_viewer: bool,
        ws_servers: list | None = None,
        queue_bounds: dict | None = None,
    ) -> None:
        self.server, self.loop, self.access = server, loop, access
        self.queue_watch = QueueWatch(server, ws_servers or [], **(queue_bounds or {}))
        self.study: str | None = None  # a results.csv the Study folder offers (serve --study)
        self.exporter = Exporter()
        # What the shared scene draws beyond the hand (the presenter's switches); the contact trails
        # are on when two models run side by side.
        self.display = {"forces": False, "traces": False, "trails": len(loop.models) > 1, "magnify": False}
        self.lesson = LessonPlayer(loop, self.display)  # which lesson and chapter: one for every viewer
        self.panels: dict[int, Panel] = {}
        self._panels_lock = threading.Lock()
        self._start_on_first_viewer = start_on_first_viewer
        self._last_readout = self._last_plot = -1e9
        kinematics = loop.backend.controller.kinematics
        self.kinematics = kinematics
        self.scenes: dict[str, HandScene] = {}
        self._sync_scenes(list(loop.models))
        # The first view frames the object and the fingertips (a pixel is about 0.1 mm there).
        server.initial_camera.position = tuple(GRASP_CENTRE + VIEWS[FIRST_VIEW])
        server.initial_camera.look_at = tuple(GRASP_CENTRE)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        server.initial_camera.fov = np.radians(FOV_DEG)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        # Drawing runs on its own thread: the simulation thread only hands it the newest view.
        self.drawer = Drawer(self._publish, loop.report_drawing_error)
        loop.add_publisher(self.drawer.offer)

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.server.get_port()}"

    def stop(self) -> None:
        self.queue_watch.stop()
        self.exporter.shutdown()  # its children ended, its temporary files removed
        self.loop.stop()
        self.drawer.stop()
        with contextlib.redirect_stdout(sys.stderr):
            self.server.stop()

    # -- viewers ----------------------------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        if not self.access.admit(client.client_id):
            client.add_notification(
                "blindgrasp", f"the session is full ({self.access.max_viewers} viewers)", color="red"
            )
            self.disconnect(client, "full", delay=0.5)  # time for the notification to go out first
            return
        panel = Panel(self, client)
        with self._panels_lock:
            self.panels[client.client_id] = panel
            first = len(self.panels) == 1
        if first and self._start_on_first_viewer:
            self._start_on_first_viewer = False
            threading.Thread(
                target=self._start_when_drawn, args=(client,), name="blindgrasp-first-view", daemon=True
            ).start()

    FIRST_DRAW_TIMEOUT_S = 20.0  # a viewer that never draws (a headless client) does not hold the demo longer

    def _start_when_drawn(self, client: viser.ClientHandle) -> None:
        """Start the scenario once the first viewer's page has drawn its scene: a render request
        is answered after every scene message sent before it is drawn (a software-rendered page
        takes seconds, and a newcomer would miss the step at 1 s)."""
        end = time.monotonic() + self.FIRST_DRAW_TIMEOUT_S
        try:
            while time.monotonic() < end:  # a render request needs the viewer's camera
                try:
                    client.camera.update_timestamp  # noqa: B018 (raises until the first camera message)
                    break
                except AssertionError:
                    time.sleep(0.05)
            client.get_render(8, 8, timeout=max(0.1, end - time.monotonic()))
        except Exception:  # gone, or it never drew: start anyway
            pass
        if self.lesson.lesson is not None:
            self.lesson.restart()  # the first chapter from its start, to someone
        elif self.loop.scenario is not None:
            self.loop.submit(cmd.RunTimeline())  # the demo plays to someone
        else:
            self.loop.submit(cmd.Play())

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._panels_lock:
            self.panels.pop(client.client_id, None)
        self.access.forget(client.client_id)

    def disconnect(self, client: viser.ClientHandle, reason: str, delay: float = 0.0) -> None:
        """Close one viewer's connection (a flood, a full session), after `delay` seconds."""
        viser_private.close_client(self.server, client.client_id, reason, delay)

    # -- publishing (the simulation thread) -----------------------------------------------------------
    def _sync_scenes(self, models: list[str]) -> None:
        """A scene per model: the primary as the hand, a second one as a ghost under its name."""
        for name in [n for n in self.scenes if n not in models]:
            self.scenes.pop(name).remove()
        for k, name in enumerate(models):
            if name not in self.scenes or self.scenes[name].prefix != ("" if k == 0 else f"/{name}"):
                if name in self.scenes:
                    self.scenes.pop(name).remove()
                self.scenes[name] = HandScene(
                    self.server,
                    self.kinematics,
                    self.loop.models[name].grasp_frame,
                    prefix="" if k == 0 else f"/{name}",
                    ghost=k > 0,
                )

    def _publish(self, view: LoopView) -> None:
        """Draw the view: the scene, then every viewer's panel. A part that fails is reported
        (logged once, on the status line) and the others are still drawn: the status line, which
        says what failed, above all."""
        if list(view.snapshots) != list(self.scenes):
            self._sync_scenes(list(view.snapshots))
        now = time.perf_counter()
        readout_due = now - self._last_readout >= 1.0 / READOUT_HZ
        with self._panels_lock:
            panels = list(self.panels.values())
        plots_due = now - self._last_plot >= 1.0 / PLOT_HZ and any(p.folders and _wants_plots(p) for p in panels)
        if readout_due:
            self._last_readout = now
        if plots_due:
            self._last_plot = now
        plots = self._guarded(lambda: plot_data(view, self.loop.recording)) if plots_due else None
        mismatch = (self._guarded(lambda: mismatch_markdown(view)) or "") if readout_due else ""
        self._guarded(lambda: self._draw_scene(view, readout_due))
        # A failure above is on the status line from the next view on (the loop folds it in).
        shared = Shared(view, status_markdown(view), mismatch, plots, readout_due)
        for panel in panels:
            self._guarded(lambda panel=panel: panel.update(shared))

    def _guarded(self, draw):
        """draw(), or None when it raises (reported by the loop: logged once, on the status line)."""
        try:
            return draw()
        except Exception as exc:
            self.loop.report_drawing_error(exc)
            return None

    def _draw_scene(self, view: LoopView, readout_due: bool) -> None:
        traces = traces_of(self.loop.recording, view.shown_t) if self.display["traces"] else None
        with self.server.atomic():
            for name, scene in self.scenes.items():
                scene.magnify = self.display["magnify"]
                scene.update(
                    view.snapshots[name],
                    self.display["forces"],
                    traces if name == view.primary else None,
                    view.references.get(name),
                )
                if readout_due:  # the trails change slowly: five times a second is plenty (bandwidth)
                    scene.update_trails(self._trail_window(view, name) if self.display["trails"] else None)
        self.server.flush()

    TRAIL_S = 2.0  # seconds of contact trail
    TRAIL_EVERY = 4  # samples (of 10 ms) per trail point

    def _trail_window(self, view: LoopView, model: str) -> dict:
        recording = self.loop.recording
        end = recording.search("t", view.shown_t + 1e-9) + 1
        p = "" if model == view.primary else f"{model}:"
        names = ("q", "x", "R", "contact_point", "in_contact")
        data = recording.data(max(0, end - round(self.TRAIL_S / SAMPLE_DT)), end, names=[p + k for k in names])
        return {k: data[p + k][:: -self.TRAIL_EVERY][::-1] for k in names}  # thinned from the newest sample

    # -- exports ---------------------------------------------------------------------------------------
    def start_export(
        self, client: viser.ClientHandle, kind: str, filename: str, view: str | None = None, finished=None
    ) -> str | None:
        """Start streaming an export to one viewer; the reason when it is refused. view: the video's
        camera preset; finished(error or None) once it is sent or failed (not when refused)."""
        recording = self.loop.recording
        if len(recording) < 2:
            return "nothing recorded yet"
        loop = self.loop
        if kind == "mp4":  # the primary model's drawn columns of the last VIDEO_S seconds of video
            names, meta = list(VIDEO_COLUMNS), video_meta(loop, view)
        elif kind in ("html", "rrd"):  # every column the scene draws, of every model
            names = None
            meta = {
                "models": list(loop.models),
                "sample_dt": SAMPLE_DT,
                "mjcf": str(loop.backend.mjcf),
                "x_m0": loop.backend.grasp_frame[0].tolist(),
                "r_virtual0": loop.backend.grasp_frame[1].tolist(),
            }
        else:
            names, meta = export_names(loop.models, loop.primary), {}

        def arrays() -> dict:
            if names is None:
                return {k.replace(":", "_"): v for k, v in recording.data().items() if not k.endswith("state")}
            return export_arrays(recording, names)

        def done(error: str | None) -> None:
            if error:
                client.add_notification("blindgrasp", f"the export failed: {error}", color="red")
            if finished is not None:
                finished(error)

        refusal = self.exporter.start(client, filename, kind, arrays, meta, done)
        if refusal:
            return refusal
        client.add_notification("blindgrasp", f"preparing {filename} ...", auto_close_seconds=3.0)
        return None


def _wants_plots(panel: Panel) -> bool:
    from blindgrasp.app.web.panel.plots import PlotsFolder

    return any(isinstance(f, PlotsFolder) and f.live.value for f in panel.folders)


def build_app(
    models: dict[str, Backend] | Backend,
    scenario: Scenario | None,
    host: str = DEFAULT_HOST,
    port: int | None = DEFAULT_PORT,
    explicit_port: bool = False,
    verbose: bool = False,
    publish_hz: float = 50.0,
    start_on_first_viewer: bool = False,
    presenter_key: str | None = None,
    open_access: bool = False,
    max_viewers: int = MAX_VIEWERS_DEFAULT,
    history_cap: int = EXPORT_CAP,
    allow_origins: tuple[str, ...] = (),
    queue_bound: int | None = None,
    queue_seconds: float | None = None,
) -> App:
    """Start the server (not yet the simulation thread: call app.loop.start()).

    start_on_first_viewer: hold the simulation at its initial posture until someone opens the
    page, then run the scenario's timeline from its start (later viewers join what runs)."""
    bounds = {k: v for k, v in (("bound", queue_bound), ("seconds", queue_seconds)) if v is not None}
    access = Access(
        host, presenter_key=presenter_key, open_access=open_access, max_viewers=max_viewers, allow_origins=allow_origins
    )
    if explicit_port and port:
        check_port_free(host, port)
    ws_servers: list = []
    with contextlib.redirect_stdout(sys.stderr), viser_private.checked_handshakes(access.check_handshake, ws_servers):
        server = viser.ViserServer(
            host=host, port=port if port is not None else DEFAULT_PORT, label="blindgrasp", verbose=verbose
        )
    if explicit_port and port and server.get_port() != port:
        server.stop()
        raise PortInUse(f"port {port} on {host} is already in use; try another, e.g. --port {port + 1}")
    from blindgrasp.sim.backends import make_models

    loop = SimLoop(
        models,
        scenario,
        publish_hz=publish_hz,
        running=not start_on_first_viewer,
        history_cap=history_cap,
        make_models=make_models,
    )
    if start_on_first_viewer:
        loop.status = Status(Code.WAITING)
        loop.publish()
    return App(server, loop, access, start_on_first_viewer, ws_servers, bounds)


def host_warning(host: str, access: Access | None = None) -> str | None:
    """What is printed for an address other than this machine's loopback."""
    if host in LOCAL_HOSTS:
        return None
    if access is not None and not access.everyone_steers:
        return (
            f"listening on {host}: viewers there watch; only a presenter steers. Presenter key: "
            f"{access.presenter_key}  (enter it in the page's Presenter folder)"
        )
    return (
        f"warning: listening on {host}: the page has no authentication; anyone who can reach "
        "this address can steer the simulation and change its gains"
    )


def serve(
    models,
    scenario: Scenario | None,
    host: str,
    port: int | None,
    explicit_port: bool,
    presenter_key: str | None = None,
    open_access: bool = False,
    max_viewers: int = MAX_VIEWERS_DEFAULT,
    study: str | None = None,
    allow_origins: tuple[str, ...] = (),
    lesson: Lesson | None = None,
) -> int:
    app = build_app(
        models,
        scenario,
        host,
        port,
        explicit_port,
        start_on_first_viewer=True,
        presenter_key=presenter_key,
        open_access=open_access,
        max_viewers=max_viewers,
        allow_origins=allow_origins,
    )
    app.study = study
    if lesson is not None:  # its first chapter, held until the first viewer's page has drawn
        app.lesson.open(lesson)
    message = host_warning(host, app.access)
    if message:
        print(message, file=sys.stderr, flush=True)
    app.loop.start()
    names = ", ".join(app.loop.models)
    what = f"lesson {lesson.name}" if lesson is not None else f"scenario {scenario.name if scenario else '-'}"
    print(
        f"blindgrasp: open {app.url} (backend {names}, {what}; it starts "
        "when the first viewer's page has drawn); Ctrl+C stops",
        flush=True,
    )
    previous = signal.signal(signal.SIGTERM, _terminated)  # SIGTERM stops like Ctrl+C: exports cleaned up
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        app.stop()
    return 0


def _terminated(signum, frame) -> None:
    raise KeyboardInterrupt
