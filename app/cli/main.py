"""blindgrasp: see, teach and study blind dexterous manipulation (Tahara, Arimoto & Yoshida, ICRA 2010).

Commands: serve (the web app, the default), run, compare, limits, sweep, bench, soak. Every number has a stated
range (in --help); a value outside it is refused with exit status 2 before anything runs.
Exit status: 0 done, 2 bad input, 3 a run diverged or a fingertip went through the object,
130 interrupted (Ctrl+C or SIGTERM; what was computed is written; a sweep or limits resumes where it stopped).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

import blindgrasp
from blindgrasp.app import api
from blindgrasp.app.api import (  # noqa: F401 (with_overrides, check_samples: tests and tools)
    CONTROL_EVERY_RANGE,
    DT_RANGE,
    DURATION_RANGE,
    MAX_RUN_SAMPLES,
    MAX_VIEWERS_RANGE,
    check_samples,
    with_overrides,
)
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.gains import STEER_MODES
from blindgrasp.sim.backends import BACKENDS, SERVE_BACKENDS, make_backend, make_models  # noqa: F401 (tests and tools)
from blindgrasp.sim.gravity import GRAVITY_CHOICES
from blindgrasp.sim.output.figure_format import DEFAULT_DPI, DPI_RANGE, FIGURE_FORMATS, FigureFormat

EXIT_OK, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130


def _number(kind, lo, hi, what: str, lo_open: bool = False):
    """An argparse type: a finite number of `kind` in [lo, hi] ((lo, hi] with lo_open)."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
            bound = f"({lo:g}, {hi:g}]" if lo_open else f"[{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"expected {what} in {bound}, got {text!r}")
        return value

    return parse


def _key(text: str) -> str:
    from blindgrasp.app.web.access import check_presenter_key

    try:
        return check_presenter_key(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _origin(text: str) -> str:
    from blindgrasp.app.web.access import parse_origin

    try:
        return parse_origin(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class ProgressBar:
    """A one-line progress bar on stderr (only when stderr is a terminal or forced)."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled, self.shown = label, enabled, -1

    def __call__(self, fraction: float, note: str = "") -> None:
        """Show the fraction done (and a note after it, such as counts and the time left)."""
        pct = int(min(max(fraction, 0.0), 1.0) * 100)
        if self.enabled and (pct, note) != self.shown:
            self.shown = (pct, note)
            bar = "#" * (pct // 4)
            print(f"\r{self.label} [{bar:<25}] {pct:3d}% {note}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)


def write_replay(result, backend, path):
    """The run as a standalone HTML replay at 50 frames per simulated second (written whole)."""
    from blindgrasp.app.web.replay import frames_every, replay_html
    from blindgrasp.sim.output.atomic import write_atomic
    from blindgrasp.sim.recording import snapshot_from_row
    from blindgrasp.sim.run import RECORD_DT

    data = result.data
    frames = [
        {backend.name: snapshot_from_row({k: v[i] for k, v in data.items()})}
        for i in frames_every(range(len(data["t"])), RECORD_DT)
    ]
    html = replay_html(frames, backend.controller.kinematics, backend.grasp_frame)
    return write_atomic(path, lambda tmp: tmp.write_text(html))


def _run(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import check_output_file, output_dir, run_files
    from blindgrasp.sim.output.files import write_outputs
    from blindgrasp.sim.run import DRAWN, RECORDED

    if args.rrd:  # the optional extra, before anything is made or written
        from blindgrasp.sim.output.rerun import require_rerun

        require_rerun()
    scenario = api.load(args.scenario, args.gravity, args.u_g, args.steer)
    out = output_dir("--out", args.out)  # before a long simulation, not after it
    for flag, path in (("--html", args.html), ("--rrd", args.rrd), ("--video", args.video)):
        if path:
            check_output_file(flag, path, out, run_files)
            output_dir(flag, Path(path).resolve().parent)
    duration = scenario.duration if args.duration is None else args.duration
    check_samples(duration)
    video = _video_options(args, duration) if args.video else None  # and the offscreen GL, before the run
    backend = api.backend_of(args.backend, args.dt, args.control_every)
    bar = ProgressBar(f"{scenario.name} on {args.backend}", sys.stderr.isatty() or args.progress)
    result = api.run(
        scenario,
        backend,
        duration=duration,
        progress=bar,
        columns=RECORDED + DRAWN if args.html or args.rrd else RECORDED,
    )
    bar.close()
    try:
        written = write_outputs(result, out, figures=not args.no_figures, fmt=figure_format(args))
        if args.html:
            written.append(write_replay(result, backend, Path(args.html)))
        if args.rrd:
            from blindgrasp.sim.output.rerun import write_rrd

            written.append(
                write_rrd(
                    Path(args.rrd), result.data, (backend.name,), backend.mjcf, f"{scenario.name} on {backend.name}"
                )
            )
        if video is not None:
            written.append(_write_video(result, backend, Path(args.video), video, args.progress))
    except KeyboardInterrupt:
        return _interrupted_writing(result, out)
    s = result.summary
    print(
        f"{scenario.name} on {args.backend}: {s['sim_time_s']:.3f} s simulated in {s['wall_time_s']:.2f} s "
        f"(real-time factor {s['real_time_factor'] or 0:.1f}); wrote {len(written)} files to {out}"
    )
    print(
        f"  |x_M - x_d| = {s['final_position_error_m'] * 1e3:.3f} mm, "
        f"attitude error {s['final_attitude_error']:.2e}, min grasp force {s['min_grasp_force_N']:.3f} N, "
        f"|x - x_M| = {s['mismatch_position_m'] * 1e3:.2f} mm, "
        f"true-vs-virtual angle {s['mismatch_angle_deg']:.2f} deg, "
        f"max slip {s['max_slip_m'] * 1e3:.3f} mm"
    )
    if s["observer_angle_error_deg"] is not None:
        print(
            f"  the blind observer (q, q_dot only) is {s['observer_angle_error_deg']:.3f} deg off the true object "
            f"(max {s['observer_angle_error_max_deg'] or 0:.3f}); contacts rolled "
            + ", ".join(f"{v * 1e3:.2f}" for v in s["roll_m"])
            + " mm, slipped "
            + ", ".join(f"{v * 1e3:.3f}" for v in s["slip_m"])
            + " mm (index, middle, thumb)"
        )
        print(
            f"  steering the {s['steer']} frame, the object ends {s['object_angle_error_deg']:.3f} deg and "
            f"{s['object_position_error_m'] * 1e3:.3f} mm from its set-point (x(0) + offset, Q R(0))"
        )
    if s["detached"]:
        print("  warning: a finger detached (f_j <= 0 after the first 50 ms)", file=sys.stderr)
    if s["max_push_N"] > 0 or s["recovered"] is not None:
        verdict = {True: "recovered", False: "did not recover", None: "-"}[s["recovered"]]
        print(
            f"  largest push {s['max_push_N']:.3f} N; after the last disturbance the grasp {verdict} "
            f"(|x_M - x_d| <= 1 mm, every finger in contact)"
        )
    if result.dropped:
        print(f"  the run stopped: {result.dropped} (a physical event, not an error)", file=sys.stderr)
    if result.interrupted:
        print(
            f"blindgrasp: interrupted at t = {s['sim_time_s']:.3f} s: the data so far is written "
            '(summary.json: "interrupted": true)',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if result.error:
        print(f"blindgrasp: run diverged: {result.error} (data up to that point written)", file=sys.stderr)
        return EXIT_DIVERGED
    if result.tip_through:  # not a numerical failure, but the model cannot go on from there
        print(
            f"blindgrasp: the run stopped: {result.tip_through}: past the soft fingertip's contact law (9), "
            "the model cannot go on (data up to that point written)",
            file=sys.stderr,
        )
        return EXIT_DIVERGED
    return EXIT_OK


def _video_options(args: argparse.Namespace, duration: float):
    """--video's options checked against the run to come, and an offscreen GL found (else exit 2, nothing run)."""
    from blindgrasp.sim.output.video import VideoOptions, check_video_path, require_video

    check_video_path(args.video)
    options = VideoOptions(args.video_view, args.video_speed, args.video_window).checked()
    t0, t1 = options.window or (0.0, duration)
    if t0 >= duration:
        raise BlindgraspError(f"--video-window {t0:g}:{t1:g}: starts after the run's {duration:g} s (--duration)")
    options.frames_for(t0, min(t1, duration))
    require_video()
    return options


def _write_video(result, backend, path: Path, options, forced: bool) -> Path:
    from blindgrasp.sim.output.video import render_video

    if not len(result.data["t"]):
        raise BlindgraspError(f"--video {path}: the run recorded no sample")
    bar = ProgressBar(f"video {path.name}", sys.stderr.isatty() or forced)
    window = options.window and (options.window[0], min(options.window[1], float(result.data["t"][-1])))
    if window and window[0] >= window[1]:
        raise BlindgraspError(f"--video-window: the run stopped at {result.data['t'][-1]:g} s, before the window")
    info = render_video(
        result.data, path, view=options.view, speed=options.speed, window=window, mjcf=backend.mjcf, progress=bar
    )
    bar.close()
    print(
        f"  video {path}: {info['frames']} frames, {info['duration_s']:.2f} s at {options.speed:g}x from "
        f"{options.view}, {info['bytes'] / 1e6:.2f} MB, rendered in {info['render_s']:.1f} s "
        f"({info['cpu_s']:.1f} s of CPU, {info['gl']})"
    )
    return path


def _interrupted_writing(result, out: Path) -> int:
    """Ctrl+C or SIGTERM while the files were written: summary.json still says so (a small file, written
    whole); the files written before are whole, the others absent (no partial file is left)."""
    from blindgrasp.sim.output.atomic import write_json
    from blindgrasp.sim.output.files import SUMMARY

    summary = dict(result.summary, interrupted=True)
    summary["stop_reason"] = summary["stop_reason"] or "interrupted while writing the files"
    write_json(out / SUMMARY, summary)
    print(
        'blindgrasp: interrupted while writing: summary.json says so ("interrupted": true); the other files '
        "written so far are whole, the rest were not written (no partial file is left)",
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED


def _serve(args: argparse.Namespace) -> int:
    from blindgrasp.app.web.server import serve
    from blindgrasp.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    lesson = None
    if args.lesson is not None:  # checked before the server starts
        from blindgrasp.app.lesson.format import load_lesson

        lesson = load_lesson(args.lesson)
    if args.study is not None:  # checked now, not when the page first opens the Study folder
        from blindgrasp.sim.study.sweep import read_results

        read_results(args.study)
    if args.backend == "both" and args.dt is not None:
        raise BlindgraspError("--dt: with --backend both each model keeps its own step (leave --dt out)")
    models = make_models(args.backend, args.dt, args.control_every)
    return serve(
        models,
        scenario,
        args.host,
        args.port if args.port is not None else 8080,
        args.port is not None,
        presenter_key=args.presenter_key,
        open_access=args.open,
        max_viewers=args.max_viewers,
        study=args.study,
        allow_origins=tuple(args.allow_origin),
        lesson=lesson,
    )


def _bench(args: argparse.Namespace) -> int:
    from blindgrasp.app.tools.bench import format_report, run_bench

    results = run_bench(quick=args.quick)
    print(json.dumps(results) if args.json else format_report(results))
    return EXIT_OK


def _soak(args: argparse.Namespace) -> int:
    from blindgrasp.app.tools.soak import soak

    report = soak(sim_seconds=args.sim_minutes * 60.0, wall_limit=args.wall_limit)
    print(json.dumps(report, indent=2))
    if report["interrupted"]:
        print("blindgrasp: interrupted: the report covers the time until then", file=sys.stderr)
        return EXIT_INTERRUPTED
    leaks = report["rss_growth_second_half_beyond_history_mb"] >= 10.0 or report["threads_growth_second_half"] > 0
    trouble = report["loop_errors"] or report["errors"] or report["download_failures"] or report["export_failures"]
    return EXIT_OK if not trouble and not leaks else 1


def _compare(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import output_dir
    from blindgrasp.sim.scenario import load_scenario
    from blindgrasp.sim.study.compare import compare

    scenario = load_scenario(args.scenario)
    out = output_dir("--out", args.out)
    check_samples(scenario.duration if args.duration is None else args.duration)
    backends = make_models("both")
    bars = {name: ProgressBar(f"{scenario.name} on {name}", sys.stderr.isatty() or args.progress) for name in backends}
    report, results = compare(
        scenario, backends, out, duration=args.duration, progress=lambda name, f: bars[name](f), fmt=figure_format(args)
    )
    for bar in bars.values():
        bar.close()
    print(f"{scenario.name}: mujoco vs paper, written to {out}/compare.json and the figures")
    for d in report["difference"].values():
        print(f"  {d['what']:38s} rms {d['rms']:.3e}  max {d['max']:.3e}")
    if report["interrupted"]:
        print(
            f'blindgrasp: interrupted: {", ".join(results)} kept in {out}/compare.json ("interrupted": true)',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if report["errors"]:
        for name, err in report["errors"].items():
            print(f"blindgrasp: {name} diverged: {err}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _limits(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import output_dir
    from blindgrasp.sim.study.limits import LIMITS_RUNS, MOST_AT_ONCE, find_limits, write_limits
    from blindgrasp.sim.study.pool import Engine

    out = output_dir("--out", args.out)
    bar = ProgressBar(f"limits of {args.scenario} on {args.backend}", sys.stderr.isatty() or args.progress)
    engine = Engine(args.workers, args.ray)
    _note(engine.cap(MOST_AT_ONCE))
    engine.connect()  # a cluster that does not answer is an error before anything runs
    try:
        with engine:
            doc = find_limits(
                args.scenario, args.backend, engine, args.at, args.settle, progress=bar, journal=out / LIMITS_RUNS
            )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"blindgrasp: interrupted: the runs that finished are kept in {out / LIMITS_RUNS}; the same command "
            "resumes",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    bar.close()
    written = write_limits(doc, out, figure_format(args))
    print(
        f"{args.scenario} on {args.backend}: the largest 50 ms tap recovered ({doc['runs']} runs; "
        f"{out}/limits.json, {written[-1].name})"
    )
    for kind, key, unit, scale in (("force", "force_N", "N", 1.0), ("torque", "torque_Nm", "mN m", 1e3)):
        cells = [
            f"{d} {doc[key][d] * scale:.3g}{'+' if doc[f'{kind}_fails_at'][d] is None else ''} "
            f"({doc[f'{kind}_failure'][d] or 'never failed'})"
            for d in doc[key]
        ]
        print(f"  {kind} [{unit}]: " + ", ".join(cells))
        odd = [d for d, ok in doc[f"{kind}_monotonic"].items() if not ok]
        if odd:
            print(
                f"  note: a smaller {kind} tap than the limit did not recover along {', '.join(odd)} (recovery is "
                "not monotonic there: the limit is one boundary of several)",
                file=sys.stderr,
            )
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from blindgrasp.sim.study.pool import Engine
    from blindgrasp.sim.study.sweep import eta, load_sweep

    sweep = load_sweep(args.spec)  # every point validated before anything runs
    engine = Engine(args.workers, args.ray)
    n = len(sweep.points) * len(sweep.backends)
    _note(engine.cap(n))
    engine.connect()  # a cluster that does not answer is an error before anything is written
    bar = ProgressBar("sweep", sys.stderr.isatty() or args.progress)
    print(
        f"{args.spec}: {len(sweep.points)} points x {len(sweep.backends)} backends = {n} runs on {engine.description}",
        file=sys.stderr,
    )

    def progress(report, elapsed: float) -> None:
        finished, left = report.done + report.skipped, eta(report, elapsed)
        bar(
            finished / max(report.total, 1),
            f"{finished}/{report.total} done, {report.failed} failed, "
            f"{'?' if left == float('inf') else f'{left:.0f}'} s left ",
        )

    report = api.sweep(
        sweep,
        Path(args.out),
        engine=engine,
        progress=progress,
        figures=not args.no_figures,
        read_rows=False,
        fmt=figure_format(args),
    ).report
    bar.close()
    print(
        f"{report.done} runs in {report.wall_s:.1f} s ({report.skipped} already done, {report.failed} failed: "
        f"diverged or raised); {args.out}/results.csv" + ("" if args.no_figures else " and the atlas")
    )
    if report.interrupted:
        print(
            f"blindgrasp: interrupted: the {report.done} runs that finished are kept; the same command resumes",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    return EXIT_OK


def figure_format(args: argparse.Namespace) -> FigureFormat:
    return FigureFormat(args.figure_format, args.dpi)


def figure_flags(p) -> None:
    """--figure-format and --dpi, for every command that writes figures."""
    p.add_argument(
        "--figure-format",
        choices=FIGURE_FORMATS,
        default="png",
        help="the figures' file format (default png; pdf and svg are vector, for print)",
    )
    p.add_argument(
        "--dpi",
        type=_number(float, *DPI_RANGE, "dots per inch"),
        default=DEFAULT_DPI,
        help=f"the figures' resolution in [{DPI_RANGE[0]}, {DPI_RANGE[1]}] dots per inch (default "
        f"{DEFAULT_DPI}; the run figures are 7.5 in wide: 7.5 x dpi pixels)",
    )


def _window(text: str):
    from blindgrasp.sim.output.video import parse_window

    try:
        return parse_window(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--video-window {text!r}: ")) from None


def _view(text: str) -> str:
    from blindgrasp.sim.views import VIEWS, view_named

    try:
        return view_named(text)
    except KeyError:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(VIEWS)} (any case), got {text!r}") from None


def video_flags(p) -> None:
    """--video and its options (sim/output/video.py says what they mean)."""
    from blindgrasp.app.cli.guard import file_arg
    from blindgrasp.sim.output.video import FPS, SPEED_RANGE
    from blindgrasp.sim.views import FIRST_VIEW, VIEWS

    p.add_argument(
        "--video",
        metavar="FILE",
        type=file_arg,
        help="also render the run as a video for slides: .mp4 "
        f"(1280x720, {FPS} frames/s) or .gif (640x360, 15 frames/s), by MuJoCo's offscreen renderer "
        "(EGL or OSMesa; needs pip install 'blindgrasp[video]')",
    )
    p.add_argument(
        "--video-speed",
        type=_number(float, *SPEED_RANGE, "simulated seconds per video second"),
        default=1.0,
        metavar="S",
        help=f"simulated seconds per second of video, in [{SPEED_RANGE[0]:g}, "
        f"{SPEED_RANGE[1]:g}] (default 1: real time; 0.25: four times slower), burnt in",
    )
    p.add_argument(
        "--video-window",
        type=_window,
        metavar="T0:T1",
        help="the simulated seconds shown (default the "
        "whole run; '1.5:' from 1.5 s on): the video lasts (T1 - T0) / S seconds",
    )
    p.add_argument(
        "--video-view",
        type=_view,
        default=FIRST_VIEW,
        metavar="VIEW",
        help=f"the camera preset, one of {', '.join(VIEWS)} (the page's Camera folder; default {FIRST_VIEW})",
    )


def _note(text: str) -> None:
    if text:
        print(f"blindgrasp: note: {text}", file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    from blindgrasp.app.cli.guard import file_arg, folder_arg, host_arg

    parser = argparse.ArgumentParser(
        prog="blindgrasp", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"blindgrasp {blindgrasp.__version__}")
    sub = parser.add_subparsers(dest="command")
    dt = _number(float, *DT_RANGE, "a time step in s")
    duration = _number(float, *DURATION_RANGE, "a duration in s")
    every = _number(int, *CONTROL_EVERY_RANGE, "a whole number")
    scenario_help = "a name in assets/scenarios/ or a .toml path (default paper-steps)"

    def physics(p, backends) -> None:
        p.add_argument("--backend", default="mujoco", choices=backends, help="default mujoco")
        p.add_argument("--scenario", default="paper-steps", help=scenario_help)
        p.add_argument(
            "--dt",
            type=dt,
            help=f"physics time step [s], in [{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] "
            "(default: the backend's, 2.5e-4 MuJoCo, 2e-4 paper)",
        )
        p.add_argument(
            "--control-every",
            type=every,
            default=1,
            metavar="N",
            help=f"run the controller every N physics steps, N in [1, {CONTROL_EVERY_RANGE[1]}] (default 1)",
        )

    serve = sub.add_parser("serve", help="start the web app (the default command)")
    serve.add_argument(
        "--host",
        default="127.0.0.1",
        type=host_arg,
        help="address to listen on (default 127.0.0.1: this machine only; any other address: only a presenter steers)",
    )
    serve.add_argument(
        "--port",
        type=_number(int, 0, 65535, "a port"),
        help="port in [0, 65535] (default 8080 or the next free one; a port given must be free)",
    )
    physics(serve, SERVE_BACKENDS)
    serve.add_argument(
        "--presenter-key",
        type=_key,
        help="off loopback: the key that makes a viewer the presenter, "
        "8 to 64 characters (default: a new one, printed at start)",
    )
    serve.add_argument("--open", action="store_true", help="off loopback: let every viewer steer (no presenter)")
    serve.add_argument(
        "--max-viewers",
        type=_number(int, *MAX_VIEWERS_RANGE, "a whole number"),
        default=32,
        help=f"viewers at once, in [{MAX_VIEWERS_RANGE[0]}, {MAX_VIEWERS_RANGE[1]}] (default 32)",
    )
    serve.add_argument(
        "--allow-origin",
        type=_origin,
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also let pages of this origin (http[s]://host[:port]) open the websocket, e.g. a page "
        "that embeds the app; repeatable (default: only the server's own pages)",
    )
    serve.add_argument(
        "--study", metavar="RESULTS", help="a sweep's results.csv (or its folder) for the page's Study folder to offer"
    )
    serve.add_argument(
        "--lesson",
        metavar="NAME",
        help="open the page on this lesson's first chapter: a name in "
        "assets/lessons/ (squeeze, position, attitude, mismatch, blind) or a lesson file",
    )
    serve.set_defaults(func=_serve)

    run = sub.add_parser("run", help="run a scenario headless and write data, summary and figures")
    physics(run, BACKENDS)
    run.add_argument("--out", required=True, type=folder_arg, help="output folder (created; checked before the run)")
    run.add_argument(
        "--duration", type=duration, help=f"override the scenario's duration [s], in (0, {MAX_RUN_SAMPLES / 1000:g}]"
    )
    run.add_argument("--no-figures", action="store_true", help="skip the figures")
    figure_flags(run)
    run.add_argument(
        "--html",
        metavar="FILE",
        type=file_arg,
        help="also write the run as a standalone HTML replay "
        "(50 frames per simulated second; opens offline; not a file the run writes itself)",
    )
    run.add_argument(
        "--rrd",
        metavar="FILE",
        type=file_arg,
        help="also write the run as a Rerun recording (.rrd; "
        "needs pip install 'blindgrasp[rerun]'; not a file the run writes itself)",
    )
    video_flags(run)
    run.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    run.add_argument(
        "--gravity",
        choices=GRAVITY_CHOICES,
        help="override the scenario's gravity: off, or 9.81 m/s^2 "
        "along an axis (-z is the paper's pose, palm up; write --gravity=-x)",
    )
    run.add_argument(
        "--u-g",
        action="store_true",
        help="switch on u_g, the gravity compensation that is not the "
        "paper's (control/gravity.py: it assumes the gravity vector and the object's mass)",
    )
    run.add_argument(
        "--steer",
        choices=STEER_MODES,
        help="what the set-points steer: virtual, the virtual frame "
        "(the paper's, the default), or object, the object itself through targets corrected from "
        "the blind observer (control/steer.py; not the paper's); default: the scenario's [terms] "
        "steer",
    )
    run.set_defaults(func=_run)

    cmp = sub.add_parser("compare", help="run a scenario on both backends and compare them")
    cmp.add_argument("--scenario", default="paper-steps", help=scenario_help)
    cmp.add_argument("--out", required=True, type=folder_arg, help="output folder (created; checked before the runs)")
    cmp.add_argument("--duration", type=duration, help="override the scenario's duration [s]")
    cmp.add_argument("--progress", action="store_true", help="show the progress bars even without a terminal")
    figure_flags(cmp)
    cmp.set_defaults(func=_compare)

    workers = _number(int, 1, 1024, "a whole number")
    limits = sub.add_parser(
        "limits",
        help="find the largest 50 ms tap the grasp recovers from, along and about "
        "each axis (bisection, runs in parallel)",
    )
    limits.add_argument("--scenario", default="paper-steps", help=scenario_help + "; its grasp at --at is tapped")
    limits.add_argument("--backend", default="mujoco", choices=BACKENDS, help="default mujoco")
    limits.add_argument(
        "--out",
        default=".",
        type=folder_arg,
        help="output folder for limits.json, limits.png (or "
        ".pdf, .svg) and limits-runs.jsonl (the finished runs: the same command resumes) "
        "(default .)",
    )
    limits.add_argument("--workers", type=workers, help="processes in [1, 1024] (default: the core count)")
    limits.add_argument("--ray", metavar="ADDRESS", help="run on an existing Ray cluster: host:port, or auto")
    limits.add_argument(
        "--at",
        type=_number(float, 0, 600, "a time in s"),
        default=0.5,
        help="the tap's start [s] in [0, 600]; the set-points after it are left out (default 0.5)",
    )
    limits.add_argument(
        "--settle",
        type=_number(float, 0.1, 60, "a time in s"),
        default=1.0,
        help="the run goes on this long after the tap [s], in [0.1, 60] (default 1)",
    )
    limits.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    figure_flags(limits)
    limits.set_defaults(func=_limits)

    sweep = sub.add_parser(
        "sweep",
        help="run a scenario over a grid and random draws of its fields, on all cores "
        "or a Ray cluster; results.csv and the atlas",
    )
    sweep.add_argument(
        "spec",
        help="the sweep spec: a name in assets/sweeps/ (rotation-steps, squeeze-and-push) or a "
        ".toml path (the format is at the top of sim/study/sweep.py)",
    )
    sweep.add_argument("--out", required=True, type=folder_arg, help="output folder; run again to resume")
    sweep.add_argument("--workers", type=workers, help="processes in [1, 1024] (default: the core count)")
    sweep.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run on an existing Ray cluster: host:port, or auto (needs pip install 'blindgrasp[ray]')",
    )
    sweep.add_argument("--no-figures", action="store_true", help="skip the atlas figures")
    figure_flags(sweep)
    sweep.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    sweep.set_defaults(func=_sweep)

    bench = sub.add_parser("bench", help="measure the costs side by side and print them")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    bench.set_defaults(func=_bench)

    soak = sub.add_parser(
        "soak", help="run the app flat out with viewers coming and going, flooding and downloading; report leaks"
    )
    soak.add_argument(
        "--sim-minutes",
        type=_number(float, 0, 600, "minutes", lo_open=True),
        default=10.0,
        help="simulated minutes, in (0, 600] (default 10)",
    )
    soak.add_argument(
        "--wall-limit",
        type=_number(float, 0, 86400, "seconds", lo_open=True),
        default=900.0,
        help="stop after this many wall seconds, in (0, 86400] (default 900)",
    )
    soak.set_defaults(func=_soak)
    return parser


def main(argv: list[str] | None = None) -> int:
    from blindgrasp.app.cli.guard import sigterm_as_ctrl_c

    with sigterm_as_ctrl_c():
        try:
            return _main(argv)
        except KeyboardInterrupt:  # before a command's own handling (while loading, compiling)
            print("blindgrasp: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["serve", *argv]  # `blindgrasp` and `python -m app` start the web app
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse's own exit (2 for bad input, 0 for --help)
        return int(exc.code or 0)
    from blindgrasp.app.cli.guard import escape_control, escaped_terminal

    # What these commands print names scenarios and paths: a control character in one is shown, not
    # obeyed. (serve, soak and bench print the web app's own coloured banner: left as it is.)
    escaping = escaped_terminal() if args.command in ("run", "compare", "limits", "sweep") else contextlib.nullcontext()
    try:
        with escaping:
            return args.func(args)
    except BlindgraspError as exc:
        text = escape_control(str(exc))
        print(f"blindgrasp: error: {text if len(text) <= 1000 else text[:1000] + '...'}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("blindgrasp: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
