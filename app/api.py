"""blindgrasp from Python: what `blindgrasp run`, `sweep` and `serve` do, as functions (the CLI calls them).

The same inputs as the command line (a scenario's name, a .toml path or a Scenario; a backend's
name; the same overrides, checked against the same ranges) and the same outputs (RunResult.data
holds the arrays of trajectory.npz and more; RunResult.summary is summary.json's dict). The
docstrings are in Google style, the types in the signatures (the docs site's Python API page is
generated from both)::

    import blindgrasp
    result = blindgrasp.run("paper-steps", "mujoco", duration=2.0)   # nothing is written
    result.summary["mismatch_angle_deg"], result.data["x"]            # summary.json's keys, the npz arrays
    rows = blindgrasp.sweep("rotation-steps", "runs/rot").rows       # results.csv's rows, typed
    app = blindgrasp.start_app("paper-steps", on_view=my_readout)     # the web app; my_readout(view) per frame
    blindgrasp.render_video(result, "step.mp4", speed=0.25, window=(0.75, 2.25))  # a video for the slides
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from blindgrasp.app.web.defaults import DEFAULT_HOST, DEFAULT_PORT, MAX_VIEWERS_DEFAULT, MAX_VIEWERS_RANGE
from blindgrasp.control.errors import ConfigError

if TYPE_CHECKING:  # for the signatures only: `import blindgrasp.app.api` stays light
    import numpy as np

    from blindgrasp.app.loop.session import Session
    from blindgrasp.app.loop.simloop import LoopView
    from blindgrasp.app.web.server import App
    from blindgrasp.sim.backends.base import Backend
    from blindgrasp.sim.output.figure_format import FigureFormat
    from blindgrasp.sim.run import RunResult
    from blindgrasp.sim.scenario import Scenario
    from blindgrasp.sim.study.pool import Engine
    from blindgrasp.sim.study.sweep import Sweep, SweepReport

DT_RANGE = (1e-5, 1e-3)  # s: below, a second of simulation takes minutes; above, the contact is unstable
DURATION_RANGE = (1e-3, 3600.0)  # s
CONTROL_EVERY_RANGE = (1, 100)
MAX_RUN_SAMPLES = 600_000  # a headless run's samples in memory (1 kHz for 10 minutes: 460 MB)


def _check(name: str, value, lo, hi, kind=float):
    """value as `kind`, in [lo, hi], or a ConfigError naming the keyword (None passes through)."""
    if value is None:
        return None
    ok = isinstance(value, int | float) and not isinstance(value, bool) and (kind is float or value == int(value))
    if not ok or not math.isfinite(value) or not lo <= value <= hi:
        raise ConfigError(
            f"{name}={value!r}: expected {'a number' if kind is float else 'a whole number'} in [{lo:g}, {hi:g}]"
        )
    return kind(value)


def check_samples(duration: float) -> None:
    """A run's samples must fit in memory (MAX_RUN_SAMPLES, one per RECORD_DT)."""
    from blindgrasp.sim.run import RECORD_DT

    samples = duration / RECORD_DT
    if samples > MAX_RUN_SAMPLES:
        raise ConfigError(
            f"a {duration:g} s run records {samples:.0f} samples (one per {RECORD_DT * 1e3:g} ms); "
            f"at most {MAX_RUN_SAMPLES} fit in memory: ask for at most "
            f"{MAX_RUN_SAMPLES * RECORD_DT:g} s (--duration)"
        )


def with_overrides(scenario, gravity: str | None = None, u_g: bool = False, steer: str | None = None):
    """The scenario with gravity along an axis (or off), u_g switched on and the steering
    ("virtual" or "object", control/steer.py) set, if asked."""
    from blindgrasp.control import Terms
    from blindgrasp.control.gains import STEER_MODES
    from blindgrasp.sim.gravity import gravity_along

    if steer is not None:
        if steer not in STEER_MODES:
            raise ConfigError(f"steer={steer!r}: expected one of {', '.join(STEER_MODES)}")
        scenario = dataclasses.replace(scenario, steer=steer)

    if gravity is not None:
        scenario = dataclasses.replace(scenario, gravity=gravity_along(gravity))
    if u_g:
        scenario = dataclasses.replace(scenario, terms=dataclasses.replace(scenario.terms or Terms(), u_g=True))
    return scenario


def load(
    scenario: str | Path | Scenario = "paper-steps",
    gravity: str | None = None,
    u_g: bool = False,
    steer: str | None = None,
) -> Scenario | Session:
    """Load a scenario, with the overrides of `blindgrasp run`; or open a saved session.

    Args:
        scenario: A packaged scenario's name (`assets/scenarios/`: `paper-steps`, `hold`,
            `x-step`, `gravity-hold`, `tap`), a `.toml` path, or a Scenario (returned with the
            overrides applied); or a session file (`.bgsession`, the page's Save session), returned
            as a Session (`app/loop/session.py`) that :func:`start_app` opens.
        gravity: `"off"` or an axis, `"+x"` ... `"-z"` (`sim.gravity.GRAVITY_CHOICES`);
            None keeps the scenario's.
        u_g: Switch on the gravity compensation u_g (`control/gravity.py`; not the paper's).
        steer: `"virtual"` (the paper's) or `"object"` (`control/steer.py`); None keeps the
            scenario's.

    Returns:
        The scenario, validated; frozen, so the overrides make a new one. Or the Session.

    Raises:
        ConfigError: A file or field that is not valid (the error names the file and the field),
            or an override out of its choices (the error names the keyword); SessionError (a
            ConfigError) for a session file that is not one, is damaged or of another version.
    """
    from blindgrasp.app.loop.session import is_session_path, read_session
    from blindgrasp.sim.gravity import GRAVITY_CHOICES
    from blindgrasp.sim.scenario import Scenario, load_scenario

    if not isinstance(scenario, Scenario) and is_session_path(scenario):
        if gravity is not None or u_g or steer is not None:
            raise ConfigError("a session is opened as it was saved: no gravity, u_g or steer override")
        return read_session(scenario)

    if gravity is not None and gravity not in GRAVITY_CHOICES:
        raise ConfigError(f"gravity={gravity!r}: expected one of {', '.join(GRAVITY_CHOICES)}")
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    return with_overrides(scenario, gravity, u_g, steer)


def backend_of(backend="mujoco", dt: float | None = None, control_every: int = 1):
    """A backend by name ("mujoco", "paper"), or a Backend as it is."""
    from blindgrasp.sim.backends import make_backend
    from blindgrasp.sim.backends.base import Backend

    if isinstance(backend, Backend):
        _keeps_its_own(dt, control_every)
        return backend
    dt, control_every = _checked_steps(dt, control_every)
    return make_backend(backend, dt, control_every)


def models_of(models="mujoco", dt: float | None = None, control_every: int = 1) -> dict:
    """The app's models by name ("mujoco", "paper", "both"), or a Backend or {name: Backend} as given."""
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.backends.base import Backend

    if isinstance(models, Backend | dict):
        _keeps_its_own(dt, control_every)
        return {models.name: models} if isinstance(models, Backend) else dict(models)
    dt, control_every = _checked_steps(dt, control_every)
    return make_models(models, dt, control_every)


def _keeps_its_own(dt, control_every) -> None:
    if dt is not None or control_every != 1:
        raise ConfigError("dt and control_every belong to a backend given by name (a Backend keeps its own)")


def _checked_steps(dt, control_every) -> tuple:
    return _check("dt", dt, *DT_RANGE), _check("control_every", control_every, *CONTROL_EVERY_RANGE, kind=int)


def run(
    scenario: str | Path | Scenario = "paper-steps",
    backend: str | Backend = "mujoco",
    *,
    duration: float | None = None,
    gravity: str | None = None,
    u_g: bool = False,
    dt: float | None = None,
    control_every: int = 1,
    progress: Callable[[float], None] | None = None,
    columns: Sequence[str] | None = None,
    steer: str | None = None,
) -> RunResult:
    """Run a scenario headless, as `blindgrasp run` does, without writing any file.

    The run is recorded every millisecond of simulated time (`sim.run.RECORD_DT`).

    Args:
        scenario: A packaged scenario's name, a `.toml` path or a Scenario (as :func:`load`
            takes).
        backend: `"mujoco"` or `"paper"`, or a Backend (which keeps its own `dt` and
            `control_every`).
        duration: Simulated seconds, in [0.001, 3600] and at most 600 (what a run's samples may
            take in memory); None: the scenario's.
        gravity: `"off"` or an axis, `"+x"` ... `"-z"`; None keeps the scenario's.
        u_g: Switch on the gravity compensation u_g (not the paper's).
        dt: The physics step [s], in [1e-5, 1e-3]; None: the backend's (2.5e-4 MuJoCo, 2e-4 paper).
        control_every: Run the controller every this many physics steps, in [1, 100].
        progress: Called with the fraction done, in [0, 1], as the run goes.
        columns: The arrays to record (default `sim.run.RECORDED`, the columns of
            `trajectory.npz`).
        steer: `"virtual"` (the paper's) or `"object"` (`control/steer.py`); None keeps the
            scenario's.

    Returns:
        The run, with `.data` (the arrays by name, `t` first, then `q`, `x`, `R`, `x_m`,
        `r_virtual`, `f`, ...), `.summary` (`summary.json`'s dict), and why it stopped early if it
        did (`.error`, `.dropped`, `.tip_through`, `.interrupted`; else None or False).

    Raises:
        ConfigError: A value out of its range or choices (the error names the keyword), or
            `backend="both"` (a run takes one backend).
    """
    from blindgrasp.sim.run import RECORD_DT, RECORDED, run_scenario

    scenario = load(scenario, gravity, u_g, steer)
    duration = scenario.duration if duration is None else _check("duration", duration, *DURATION_RANGE)
    check_samples(duration)
    if isinstance(backend, dict) or backend == "both":  # refused before two models are built
        raise ConfigError(f"backend={backend!r}: a run takes one backend, 'mujoco' or 'paper'")
    model = backend_of(backend, dt, control_every)
    return run_scenario(
        scenario,
        model,
        duration=duration,
        record_dt=RECORD_DT,
        progress=progress,
        columns=RECORDED if columns is None else columns,
    )


def render_video(
    samples: RunResult | Mapping[str, np.ndarray],
    path: str | Path,
    *,
    view: str = "Three-quarter",
    speed: float = 1.0,
    window: tuple[float, float] | None = None,
    progress: Callable[[float], None] | None = None,
) -> dict:
    """Render a run as a video for slides, as `blindgrasp run --video` does.

    An `.mp4` (H.264, 1280x720 at 30 frames a second) or a `.gif` (640x360 at 15), by MuJoCo's
    offscreen renderer, with the simulated time and the speed burnt in; written whole or not at
    all. It needs the optional extra `blindgrasp[video]` and an offscreen OpenGL (EGL or OSMesa).

    Args:
        samples: A RunResult, its `.data`, `trajectory.npz`'s arrays, or any mapping with the
            columns of `sim.output.video.VIDEO_COLUMNS` (`t`, `q`, `x`, `R`, `x_m`, `r_virtual`,
            `x_d`, `r_d`, `x0`), such as a lesson chapter's recording.
        path: The file to write; its suffix, `.mp4` or `.gif`, chooses the format.
        view: A camera preset of the page (`sim.views.VIEWS`: `"Front"`, `"Side"`, `"Top"`,
            `"Three-quarter"`).
        speed: Simulated seconds per second of video, in [0.01, 10] (0.25: four times slower).
        window: The simulated seconds shown, `(t0, t1)`; None: all of them.
        progress: Called with the fraction done, in [0, 1], as the frames are rendered.

    Returns:
        What was written, as `{"path", "frames", "duration_s", "bytes", "render_s", "cpu_s", "gl"}`.

    Raises:
        VideoUnavailable: No offscreen OpenGL or no encoder here (a ConfigError); nothing was
            written.
        ConfigError: A value out of its range, or a window outside the samples' times.
    """
    from blindgrasp.sim.output.video import render_video as render

    data = samples.data if hasattr(samples, "data") else samples  # a RunResult, or its arrays
    return render(data, path, view=view, speed=speed, window=window, progress=progress)


@dataclass
class SweepResult:
    """A finished sweep, as :func:`sweep` returns it.

    Attributes:
        sweep: The spec, loaded and validated.
        report: The engine's report: points done, skipped (found finished: a resume), failed,
            whether it was interrupted, the wall time and the files written.
        rows: One per (point, backend): `id`, `backend`, the swept fields by path,
            `summary.json`'s keys (numbers as numbers), `status` and `error`.
        out: Where its files are; None: they were in a temporary folder, now removed.
    """

    sweep: Sweep
    report: SweepReport
    rows: list[dict]
    out: Path | None


def sweep(
    spec: str | Path | Sweep,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    ray: str | None = None,
    engine: Engine | None = None,
    figures: bool | None = None,
    progress: Callable[[SweepReport, float], None] | None = None,
    read_rows: bool = True,
    fmt: FigureFormat | None = None,
) -> SweepResult:
    """Run a study, as `blindgrasp sweep SPEC --out OUT` does: every point on every backend.

    Running it again on the same `out` resumes: the points whose `summary.json` exists are
    skipped.

    Args:
        spec: A packaged spec's name (`assets/sweeps/`: `rotation-steps`, `squeeze-and-push`), a
            `.toml` path, or a loaded Sweep.
        out: The folder for `points/`, `results.csv` and the atlas; None: a temporary folder,
            removed after (and no figures).
        workers: Worker processes, in [1, 1024]; None: the core count (capped by the runs and
            by the memory available).
        ray: A Ray cluster's address (`"auto"` or `host:port`; needs `blindgrasp[ray]`).
        engine: An Engine (`sim/study/pool.py`) to run on instead of `workers` and `ray`.
        figures: Draw the atlas; None: when `out` is given.
        progress: Called after each point with the report so far and the seconds elapsed.
        read_rows: Read the rows back; False: only the report (as the command line needs).
        fmt: The atlas' figure format (`sim/output/figure_format.py`; default PNG at 110 dpi).

    Returns:
        The spec, the report, and the rows with `summary.json`'s values (numbers as numbers); a
        point that raised has only `id`, `backend`, its fields, `status` and `error`.

    Raises:
        ConfigError: A spec that is not valid (the error names the file and the field), too many
            points, or an engine setting out of its range; refused before any point runs.
    """
    from blindgrasp.sim.study.pool import Engine
    from blindgrasp.sim.study.sweep import Sweep, load_sweep, run_sweep

    loaded = spec if isinstance(spec, Sweep) else load_sweep(spec)
    if engine is None:
        engine = Engine(workers, ray)
        engine.connect()
    with tempfile.TemporaryDirectory(prefix="blindgrasp-sweep-") if out is None else _nothing() as scratch:
        folder = Path(scratch if out is None else out)
        with engine:
            report = run_sweep(
                loaded,
                folder,
                engine,
                progress=progress,
                figures=out is not None if figures is None else figures,
                fmt=fmt,
            )
        rows = _rows(loaded, folder) if read_rows or out is None else []
    return SweepResult(loaded, report, rows, None if out is None else Path(out))


def _rows(loaded, folder: Path) -> list[dict]:
    """results.csv's rows with each point's summary.json values (typed, not text)."""
    from blindgrasp.sim.study.sweep import finger_values, read_results

    csv_rows = {(r["id"], r["backend"]): r for r in read_results(folder).rows}
    rows = []
    for point_id, point, backend in loaded.rows():
        row = csv_rows.get((point_id, backend))
        if row is None:
            continue  # not run (interrupted)
        summary_path = folder / "points" / point_id / "summary.json"
        summary = json.loads(summary_path.read_text(encoding="utf-8")) if summary_path.exists() else {}
        summary.pop("backend", None)
        fingers = finger_values(summary) if summary else {}  # results.csv's roll_m_index, ..., slip_m_thumb
        rows.append(
            {
                "id": point_id,
                "backend": backend,
                **point.values,
                **summary,
                **fingers,
                "status": row["status"],
                "error": row["error"],
            }
        )
    return rows


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc) -> None:
        return None


def start_app(
    scenario: str | Path | Scenario | None = "paper-steps",
    backend: str | Backend | dict[str, Backend] = "mujoco",
    *,
    on_view: Callable[[LoopView], None] | None = None,
    host: str = DEFAULT_HOST,
    port: int | None = None,
    dt: float | None = None,
    control_every: int = 1,
    wait_for_viewer: bool = False,
    presenter_key: str | None = None,
    open_access: bool = False,
    max_viewers: int = MAX_VIEWERS_DEFAULT,
    study: str | None = None,
) -> App:
    """Start the web app of `blindgrasp serve` from a script, and return at once.

    Keep it up with :func:`serve_for` (or your own loop), and stop it with `app.stop()`.

    Args:
        scenario: A packaged scenario's name, a `.toml` path or a Scenario (as :func:`load`
            takes); None: no scenario (the hand at its initial posture). Or a saved session (a
            Session from :func:`load`, or its file): its models (`backend` is then not used) and
            its history, shown paused at its last instant.
        backend: `"mujoco"`, `"paper"` or `"both"` (side by side), a Backend, or a dict of
            them by name.
        on_view: Called on the simulation thread each time a frame is published (50 a second)
            with the LoopView: `view.t`, `view.snapshot` (the primary model's Snapshot: `q`,
            `x`, `R`, `x_m`, `f`, ...), `view.settings`, `view.status` (a code and its data:
            `app/loop/status.py`). Keep it short: it runs between physics steps. An exception in
            it is logged once and shown on the page's status line.
        host: The address to listen on (default 127.0.0.1: this machine only; any other: only a
            presenter steers).
        port: In [0, 65535]; None: 8080 or the next free one. A port given must be free.
        dt: The physics step [s], in [1e-5, 1e-3]; None: the backend's (leave it out with
            `"both"`: each model keeps its own).
        control_every: Run the controller every this many physics steps, in [1, 100].
        wait_for_viewer: Hold the scenario until a page has opened (as `serve` does); False: its
            timeline starts at once.
        presenter_key: Off loopback, the key that makes a viewer the presenter (8 to 64
            characters); None: a new one.
        open_access: Off loopback, let every viewer steer (no presenter).
        max_viewers: Viewers at once, in [1, 256].
        study: A sweep's `results.csv` (or its folder) for the page's Study folder to offer.

    Returns:
        The running app, with `app.url`, `app.server` (the viser server, for GUI elements of your
        own), `app.loop` (the simulation), `app.steer(x_offset, turn)` and `app.jog(v, w, dt)`
        (steering from a script or a device: docs/teleoperation.md) and `app.stop()`.

    Raises:
        ConfigError: A value out of its range (the error names the keyword).
        PortInUse: The port asked for is taken (a BlindgraspError; the error names the next one).
    """
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.loop.session import Session, session_models
    from blindgrasp.app.web.server import build_app

    session = None
    if isinstance(scenario, Session):  # a saved session (blindgrasp.load): its models, its history
        session, scenario = scenario, scenario.scenario()
    scenario = None if scenario is None else load(scenario)
    if isinstance(scenario, Session):  # a session file's path
        session, scenario = scenario, scenario.scenario()
    if backend == "both" and dt is not None:
        raise ConfigError("dt: with backend 'both' each model keeps its own step (leave dt out)")
    port = _check("port", port, 0, 65535, kind=int)
    max_viewers = _check("max_viewers", max_viewers, *MAX_VIEWERS_RANGE, kind=int)
    models = models_of(backend, dt, control_every) if session is None else session_models(session)
    app = build_app(
        models,
        scenario,
        host,
        port if port is not None else DEFAULT_PORT,
        port is not None,
        start_on_first_viewer=wait_for_viewer and session is None,
        presenter_key=presenter_key,
        open_access=open_access,
        max_viewers=max_viewers,
    )
    app.study = study
    if on_view is not None:
        app.loop.add_publisher(on_view)
    if session is not None:  # shown paused at its last instant: scrub, replay, resume from any
        app.loop.execute(cmd.OpenSession(session))
    elif not wait_for_viewer and scenario is not None:
        app.loop.submit(cmd.RunTimeline())
    app.loop.start()
    return app


def serve_for(app: App, seconds: float | None = None) -> None:
    """Keep a started app up, then stop it.

    Args:
        app: The app :func:`start_app` returned.
        seconds: How long, at least 0; None: until Ctrl+C.

    Raises:
        ConfigError: `seconds` negative or not a number (the app keeps running).
    """
    _check("seconds", seconds, 0.0, math.inf)
    end = math.inf if seconds is None else time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
