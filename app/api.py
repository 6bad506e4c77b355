"""blindgrasp from Python: what `blindgrasp run`, `sweep` and `serve` do, as functions (the CLI calls them).

    import blindgrasp
    result = blindgrasp.run("paper-steps", "mujoco", duration=2.0)   # nothing is written
    result.summary["mismatch_angle_deg"], result.data["x"]            # summary.json's keys, the npz arrays
    rows = blindgrasp.sweep("rotation-steps", "runs/rot").rows       # results.csv's rows, typed
    app = blindgrasp.start_app("paper-steps", on_view=my_readout)     # the web app; my_readout(view) per frame
    blindgrasp.render_video(result, "step.mp4", speed=0.25, window=(0.75, 2.25))  # a video for the slides

The same inputs as the command line (a scenario's name, a .toml path or a Scenario; a backend's
name; the same overrides, checked against the same ranges) and the same outputs (RunResult.data
holds the arrays of trajectory.npz and more; RunResult.summary is summary.json's dict).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from blindgrasp.app.web.defaults import DEFAULT_HOST, DEFAULT_PORT, MAX_VIEWERS_DEFAULT, MAX_VIEWERS_RANGE
from blindgrasp.control.errors import ConfigError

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


def load(scenario="paper-steps", gravity: str | None = None, u_g: bool = False, steer: str | None = None):
    """A Scenario from a name in assets/scenarios/, a .toml path or a Scenario, with the overrides
    of `blindgrasp run` (gravity: one of sim.gravity.GRAVITY_CHOICES; u_g: switch on u_g; steer:
    "virtual" or "object", None for the scenario's)."""
    from blindgrasp.sim.gravity import GRAVITY_CHOICES
    from blindgrasp.sim.scenario import Scenario, load_scenario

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
    scenario="paper-steps",
    backend="mujoco",
    *,
    duration: float | None = None,
    gravity: str | None = None,
    u_g: bool = False,
    dt: float | None = None,
    control_every: int = 1,
    progress: Callable[[float], None] | None = None,
    columns=None,
    steer: str | None = None,
):
    """`blindgrasp run` without the files: the scenario on the backend, recorded every ms.

    scenario: a name, a .toml path or a Scenario; backend: "mujoco" or "paper" (or a Backend);
    duration [s] in [1e-3, 600] (default the scenario's); gravity: "off", "+x" ... "-z";
    u_g: switch on gravity compensation; dt [s] in [1e-5, 1e-3]; control_every in [1, 100];
    progress(fraction) is called as it goes; columns: what to record (default sim.run.RECORDED);
    steer: "virtual" (the paper's) or "object" (control/steer.py), None for the scenario's.
    Returns sim.run.RunResult: .data (arrays by name, t first), .summary (summary.json's dict),
    .error / .dropped / .tip_through / .interrupted (why it stopped early, else None/False)."""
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
    samples,
    path: str | Path,
    *,
    view: str = "Three-quarter",
    speed: float = 1.0,
    window: tuple[float, float] | None = None,
    progress: Callable[[float], None] | None = None,
) -> dict:
    """`blindgrasp run --video`: a video for slides (.mp4 1280x720 at 30 frames/s, or .gif), written whole
    or not at all. samples: a RunResult, its .data, trajectory.npz's arrays, or any mapping with the
    columns of sim/output/video.py VIDEO_COLUMNS (t, q, x, R, x_m, r_virtual, x_d, r_d, x0), such as
    a lesson chapter's recording. view: a camera preset (sim/views.py VIEWS: "Front", "Side", "Top",
    "Three-quarter"); speed: simulated seconds per video second in [0.01, 10] (0.25: four times slower);
    window: (t0, t1) simulated seconds (default all). Returns {"path", "frames", "duration_s", "bytes",
    "render_s", "cpu_s", "gl"}; VideoUnavailable (a ConfigError) where no offscreen OpenGL exists."""
    from blindgrasp.sim.output.video import render_video as render

    data = samples.data if hasattr(samples, "data") else samples  # a RunResult, or its arrays
    return render(data, path, view=view, speed=speed, window=window, progress=progress)


@dataclass
class SweepResult:
    """A finished sweep: its spec (sim.study.sweep.Sweep), the engine's report and results.csv's rows."""

    sweep: object
    report: object
    rows: list[dict]  # per (point, backend): id, backend, the swept fields, summary.json's keys, status, error
    out: Path | None  # where its files are (None: they were in a temporary folder, now gone)


def sweep(
    spec,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    ray: str | None = None,
    engine=None,
    figures: bool | None = None,
    progress: Callable | None = None,
    read_rows: bool = True,
    fmt=None,
) -> SweepResult:
    """`blindgrasp sweep SPEC --out OUT`: spec is a packaged spec's name (assets/sweeps/), a .toml
    path or a loaded Sweep. out None: in a temporary folder, removed after (no figures). workers in
    [1, 1024] (default the core count); ray: a cluster's address; or an Engine of sim/study/pool.py.
    progress(report, elapsed_s) after each point. Returns the rows with summary.json's values
    (numbers as numbers); a point that raised has only id, backend, its fields, status and error
    (read_rows False: no rows, only the report, as the command line needs). fmt: the atlas'
    FigureFormat (sim/output/figure_format.py; default PNG at 110 dpi)."""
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
    scenario="paper-steps",
    backend="mujoco",
    *,
    on_view: Callable | None = None,
    host: str = DEFAULT_HOST,
    port: int | None = None,
    dt: float | None = None,
    control_every: int = 1,
    wait_for_viewer: bool = False,
    presenter_key: str | None = None,
    open_access: bool = False,
    max_viewers: int = MAX_VIEWERS_DEFAULT,
    study: str | None = None,
):
    """The web app of `blindgrasp serve`, started from a script; returns app.server.App (app.url,
    app.server: the viser server for GUI elements of your own, app.loop: the simulation, app.stop()).

    on_view(view) is called on the simulation thread each time a frame is published (50 per
    second), with app.loop.LoopView: view.t, view.snapshot (the primary model's Snapshot: q, x,
    R, x_m, f, ...), view.settings, view.status (a code and its data: app/loop/status.py; its words:
    app/web/panel/status.py status_text). Keep it short (it runs between physics steps); an exception
    in it is logged once and shown on the page's status line. port None: DEFAULT_PORT (8080) or the
    next free one; a port given must be free. wait_for_viewer: hold until a page opens (as serve
    does); else the scenario's timeline starts at once. backend: "mujoco", "paper" or "both"."""
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.web.server import build_app

    scenario = None if scenario is None else load(scenario)
    if backend == "both" and dt is not None:
        raise ConfigError("dt: with backend 'both' each model keeps its own step (leave dt out)")
    port = _check("port", port, 0, 65535, kind=int)
    max_viewers = _check("max_viewers", max_viewers, *MAX_VIEWERS_RANGE, kind=int)
    models = models_of(backend, dt, control_every)
    app = build_app(
        models,
        scenario,
        host,
        port if port is not None else DEFAULT_PORT,
        port is not None,
        start_on_first_viewer=wait_for_viewer,
        presenter_key=presenter_key,
        open_access=open_access,
        max_viewers=max_viewers,
    )
    app.study = study
    if on_view is not None:
        app.loop.add_publisher(on_view)
    if not wait_for_viewer and scenario is not None:
        app.loop.submit(cmd.RunTimeline())
    app.loop.start()
    return app


def serve_for(app, seconds: float | None = None) -> None:
    """Keep a started app up for `seconds` (None: until Ctrl+C), then stop it."""
    _check("seconds", seconds, 0.0, math.inf)
    end = math.inf if seconds is None else time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
