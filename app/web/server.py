"""`blindgrasp serve`: the viser server, the simulation thread, the scene, one panel per viewer."""

from __future__ import annotations

import contextlib
import math
import os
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
from blindgrasp.app.web.events import EventLoop
from blindgrasp.app.web.export import VIDEO_COLUMNS, Exporter, export_arrays, export_names, video_meta
from blindgrasp.app.web.panel import Panel, Shared
from blindgrasp.app.web.panel.plots import PLOT_HZ, kept_if_unchanged, plot_data
from blindgrasp.app.web.panel.readouts import mismatch_markdown, object_markdown
from blindgrasp.app.web.panel.status import status_markdown
from blindgrasp.app.web.scene import FIRST_VIEW, FOV_DEG, GRASP_CENTRE, VIEWS, HandScene, load_kernels, traces_of
from blindgrasp.app.web.traffic import QueueWatch
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.scenario import Scenario

READOUT_HZ = 5.0
CHECK_THREADS_ENV = "BLINDGRASP_CHECK_THREADS"  # set (the tests do): each viser write is checked to be on its loop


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
    """The running web app: server, simulation loop, shared scene, viewers' panels.

    Threads and what they own: the simulation thread owns the loop's state (app/loop); viser's
    event loop owns every viser handle (the scene, the panels, the gizmos: app/web/events.py); the
    drawing thread computes a frame from the newest published view and hands its writes to the
    event loop. `panels` is the one thing two threads share here: the event loop adds and removes
    viewers, the drawing thread asks who wants plots (`_panels_lock`)."""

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
        self.events = EventLoop(server)
        self.queue_watch = QueueWatch(server, ws_servers or [], **(queue_bounds or {}))
        self.study: str | None = None  # a results.csv the Study folder offers (serve --study)
        self.exporter = Exporter(self.events)
        self.lesson = LessonPlayer(loop)  # which lesson and chapter: one for every viewer
        self.panels: dict[int, Panel] = {}
        self._panels_lock = threading.Lock()
        self._start_on_first_viewer = start_on_first_viewer
        self._last_readout = self._last_plot = -1e9
        self._plots: dict = {}  # the plots' data last drawn (kept_if_unchanged), the drawing thread's
        self._whole_from = math.inf  # the seq from which a view is drawn whole at once (flush(whole=True))
        self.kinematics = loop.state.backend.controller.kinematics  # (the thread has not started: the loop's to read)
        self.scenes: dict[str, HandScene] = {}
        load_kernels(self.kinematics)  # here, not on the event loop where the scene calls them
        self.events.run(self._set_up, loop.view)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        if os.environ.get(CHECK_THREADS_ENV):  # the tests: every viser write on the event loop
            viser_private.check_writes(server, self.events.thread_id)
        # Drawing runs on its own thread: the simulation thread only hands it the newest view.
        self.drawer = Drawer(self._draw, loop.report_drawing_error)
        loop.add_publisher(self.drawer.offer)

    def _set_up(self, view: LoopView) -> None:
        """The shared scene and the first camera (on the event loop)."""
        self._sync_scenes(view)
        # The first view frames the object and the fingertips (a pixel is about 0.1 mm there).
        camera = self.server.initial_camera
        camera.position = tuple(GRASP_CENTRE + VIEWS[FIRST_VIEW])
        camera.look_at = tuple(GRASP_CENTRE)
        camera.up = (0.0, 0.0, 1.0)
        camera.fov = np.radians(FOV_DEG)

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.server.get_port()}"

    def flush(self, timeout: float = 30.0, whole: bool = False) -> LoopView:
        """Wait until every command submitted before is applied, a view holding it drawn, and the
        drawing's writes done on viser's event loop (they are then on their way to every viewer);
        that view. whole: that frame draws the read-outs, trails and plots too (they are drawn
        a few times a second). The tests' barrier: no sleep needed after a command."""
        view = self.loop.flush(timeout)
        if whole:
            self._whole_from = view.seq + 1  # the next view drawn is drawn whole ...
            view = self.loop.flush(timeout)  # ... and this one is newer
        self.drawer.wait_drawn(view.seq, timeout)
        self.events.barrier(timeout)
        return view

    def stop(self) -> None:
        viser_private.uncheck_writes(self.server)
        self.queue_watch.stop()
        self.exporter.shutdown()  # its children ended, its temporary files removed
        self.loop.stop()
        self.drawer.stop()
        with contextlib.redirect_stdout(sys.stderr):
            self.server.stop()

    # -- steering from a script or a device (app/web/teleop.py) ----------------------------------------
    def steer(self, x_offset=None, turn=None, *, viewer: int | None = None):
        """Set the target as the Target folder's boxes do (x_offset [m] from x_M(0), turn [deg], a
        rotation vector of R~(0)); through the loop's queue, clamped; (targets, clamp note)."""
        from blindgrasp.app.web import teleop

        return teleop.steer(self, x_offset, turn, viewer=viewer)

    def jog(self, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), dt: float = 0.02, *, viewer: int | None = None) -> None:
        """Move the target at v [m/s] and turn it at w [deg/s] for dt [s] (app/web/teleop.py)."""
        from blindgrasp.app.web import teleop

        teleop.jog(self, v, w, dt, viewer=viewer)

    # -- viewers (viser's event loop) -------------------------------------------------------------
    async def _connect(self, client: viser.ClientHandle) -> None:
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
            viser_private.when_drawn(client, lambda drawn: self._start_demo(), self.FIRST_DRAW_TIMEOUT_S)

    FIRST_DRAW_TIMEOUT_S = 20.0  # a viewer that never draws (a headless client) does not hold the demo longer

    def _start_demo(self) -> None:
        """Start the scenario once the first viewer's page has drawn its scene (a render it answers
        comes after every scene message sent before: a software-rendered page takes seconds, and a
        newcomer would miss the step at 1 s), or once it has not in FIRST_DRAW_TIMEOUT_S."""
        if self.lesson.lesson is not None:
            self.lesson.restart()  # the first chapter from its start, to someone
        elif self.loop.view.scenario is not None:
            self.loop.submit(cmd.RunTimeline())  # the demo plays to someone
        else:
            self.loop.submit(cmd.Play())

    async def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._panels_lock:
            self.panels.pop(client.client_id, None)
        self.access.forget(client.client_id)

    def disconnect(self, client: viser.ClientHandle, reason: str, delay: float = 0.0) -> None:
        """Close one viewer's connection (a flood, a full session), after `delay` seconds."""
        viser_private.close_client(self.server, client.client_id, reason, delay)

    # -- drawing: computed on the drawing thread, written on the event loop ------------------------------
    def _sync_scenes(self, view: LoopView) -> None:
        """A scene per model: the primary as the hand, a second one as a ghost under its name."""
        models = list(view.snapshots)
        for name in [n for n in self.scenes if n not in models]:
            self.scenes.pop(name).remove()
        for k, name in enumerate(models):
            if name not in self.scenes or self.scenes[name].prefix != ("" if k == 0 else f"/{name}"):
                if name in self.scenes:
                    self.scenes.pop(name).remove()
                self.scenes[name] = HandScene(
                    self.server,
                    self.kinematics,
                    view.grasp_frames[name],
                    prefix="" if k == 0 else f"/{name}",
                    ghost=k > 0,
                )

    def _draw(self, view: LoopView) -> None:
        """One frame of the view: what it shows is computed here (the plots, the read-outs, the
        traces and trails, all from the view and its frozen recording), then written to the scene
        and every viewer's panel on the event loop. A part that fails is reported (logged once,
        on the status line) and the others are still drawn: the status line, above all."""
        now = time.perf_counter()
        whole = view.seq >= self._whole_from
        if whole:
            self._whole_from = math.inf
        readout_due = whole or now - self._last_readout >= 1.0 / READOUT_HZ
        with self._panels_lock:
            panels = list(self.panels.values())
        plots_due = (whole or now - self._last_plot >= 1.0 / PLOT_HZ) and any(p.wants_plots for p in panels)
        if readout_due:
            self._last_readout = now
        if plots_due:
            self._last_plot = now
        display = view.display
        plots = self._guarded(lambda: plot_data(view, view.recording)) if plots_due else None
        if plots is not None:
            plots = self._plots = kept_if_unchanged(plots, self._plots)
        mismatch = (self._guarded(lambda: mismatch_markdown(view)) or "") if readout_due else ""
        traces = self._guarded(lambda: traces_of(view.recording, view.shown_t)) if display.traces else None
        trails = None
        if readout_due:  # the trails change slowly: five times a second is plenty (bandwidth)
            trails = {
                name: self._guarded(lambda n=name: trail_window(view, n)) if display.trails else None
                for name in view.snapshots
            }
        headline = (self._guarded(lambda: object_markdown(view)) or "") if readout_due else ""
        shared = Shared(
            view, self._guarded(lambda: status_markdown(view)) or "", mismatch, plots, readout_due, headline
        )
        self.events.run(self._write, view, shared, traces, trails)

    def _write(self, view: LoopView, shared: Shared, traces, trails) -> None:
        """The frame's writes (on the event loop): the scene in one atomic batch, then the panels."""
        self._guarded(lambda: self._write_scene(view, traces, trails))
        with self._panels_lock:
            panels = list(self.panels.values())
        for panel in panels:
            self._guarded(lambda panel=panel: panel.update(shared))

    def _write_scene(self, view: LoopView, traces, trails) -> None:
        if list(view.snapshots) != list(self.scenes):
            self._sync_scenes(view)
        with self.server.atomic():
            for name, scene in self.scenes.items():
                scene.magnify = view.display.magnify
                scene.steer_object = getattr(view.settings, "steer", "virtual") == "object"
                scene.update(
                    view.snapshots[name],
                    view.display.forces,
                    traces if name == view.primary else None,
                    view.references.get(name),
                )
                if trails is not None:
                    scene.update_trails(trails[name])
        self.server.flush()

    def _guarded(self, draw):
        """draw(), or None when it raises (reported by the loop: logged once, on the status line)."""
        try:
            return draw()
        except Exception as exc:
            self.loop.report_drawing_error(exc)
            return None

    # -- exports ---------------------------------------------------------------------------------------
    def start_export(
        self, client: viser.ClientHandle, kind: str, filename: str, view: str | None = None, finished=None
    ) -> str | None:
        """Start streaming an export to one viewer, of the history as it stands at the click (the
        view the viewer's panel last drew, whose recording is frozen); the reason when it is
        refused. view: the video's camera preset; finished(error or None) once it is sent or
        failed (not when refused)."""
        panel = self.panels.get(client.client_id)
        shown = panel.view if panel is not None else self.loop.view
        recording = shown.recording
        if len(recording) < 2:
            return "nothing recorded yet"
        models, primary = list(shown.snapshots), shown.primary
        references = {("" if m == primary else f"{m}:"): snap for m, snap in shown.references.items()}
        if kind == "mp4":  # the primary model's drawn columns of the last VIDEO_S seconds of video
            names, meta = list(VIDEO_COLUMNS), video_meta(shown, view)
        elif kind in ("html", "rrd"):  # every column the scene draws, of every model
            names = None
            x_m0, r_virtual0 = shown.grasp_frame
            meta = {
                "models": models,
                "sample_dt": SAMPLE_DT,
                "mjcf": shown.mjcf,
                "x_m0": x_m0.tolist(),
                "r_virtual0": r_virtual0.tolist(),
            }
        else:
            names, meta = export_names(models, primary), {}

        def arrays() -> dict:
            if names is None:
                return {k.replace(":", "_"): v for k, v in recording.data().items() if not k.endswith("state")}
            return export_arrays(recording, names, references)

        def done(error: str | None) -> None:  # (the exporter calls this on the event loop)
            if error:
                client.add_notification("blindgrasp", f"the export failed: {error}", color="red")
            if finished is not None:
                finished(error)

        refusal = self.exporter.start(client, filename, kind, arrays, meta, done, rows=len(recording))
        if refusal:
            return refusal
        client.add_notification("blindgrasp", f"preparing {filename} ...", auto_close_seconds=3.0)
        return None


TRAIL_S = 2.0  # seconds of contact trail
TRAIL_EVERY = 4  # samples (of 10 ms) per trail point


def trail_window(view: LoopView, model: str) -> dict:
    """The contact trail's samples of one model: the last TRAIL_S s up to the instant shown."""
    recording = view.recording
    end = recording.search("t", view.shown_t + 1e-9) + 1
    p = "" if model == view.primary else f"{model}:"
    names = ("q", "x", "R", "contact_point", "in_contact")
    data = recording.data(max(0, end - round(TRAIL_S / SAMPLE_DT)), end, names=[p + k for k in names])
    return {k: data[p + k][::-TRAIL_EVERY][::-1] for k in names}  # thinned from the newest sample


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
    rehearse: bool = False,
) -> App:
    """Start the server (not yet the simulation thread: call app.loop.start()).

    start_on_first_viewer: hold the simulation at its initial posture until someone opens the
    page, then run the scenario's timeline from its start (later viewers join what runs).
    rehearse: the lecture hall's rules (only a presenter steers) on loopback too."""
    bounds = {k: v for k, v in (("bound", queue_bound), ("seconds", queue_seconds)) if v is not None}
    access = Access(
        host,
        presenter_key=presenter_key,
        open_access=open_access,
        max_viewers=max_viewers,
        allow_origins=allow_origins,
        rehearse=rehearse,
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
        loop.state.status = Status(Code.WAITING)
        loop.publish()
    return App(server, loop, access, start_on_first_viewer, ws_servers, bounds)


def host_warning(host: str, access: Access | None = None) -> str | None:
    """What is printed for an address other than this machine's loopback (or for a rehearsal)."""
    if access is not None and access.rehearsing and host in LOCAL_HOSTS:
        return (
            f"rehearsal on {host}: viewers watch as in a lecture hall; only a presenter steers. Presenter key: "
            f"{access.presenter_key}  (enter it in the page's Presenter folder; open a second window to watch)"
        )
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
    session=None,
    rehearse: bool = False,
) -> int:
    app = build_app(
        models,
        scenario,
        host,
        port,
        explicit_port,
        start_on_first_viewer=session is None,
        presenter_key=presenter_key,
        open_access=open_access,
        max_viewers=max_viewers,
        allow_origins=allow_origins,
        rehearse=rehearse,
    )
    app.study = study
    if lesson is not None:  # its first chapter, held until the first viewer's page has drawn
        app.lesson.open(lesson)
    if session is not None:  # a saved session: its history, paused at its last instant
        app.loop.execute(cmd.OpenSession(session))
    message = host_warning(host, app.access)
    if message:
        print(message, file=sys.stderr, flush=True)
    app.loop.start()
    names = ", ".join(app.loop.view.snapshots)
    what = f"lesson {lesson.name}" if lesson is not None else f"scenario {scenario.name if scenario else '-'}"
    when = "it starts when the first viewer's page has drawn"
    if session is not None:
        when = f"a saved session, paused at t = {app.loop.view.t:.3f} s"
    print(f"blindgrasp: open {app.url} (backend {names}, {what}; {when}); Ctrl+C stops", flush=True)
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
