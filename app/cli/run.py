"""`blindgrasp run`: a scenario headless; data, summary, figures and, if asked, a replay, an .rrd or a video."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from blindgrasp.app import api
from blindgrasp.app.api import MAX_RUN_SAMPLES, check_samples
from blindgrasp.app.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    ProgressBar,
    duration_arg,
    figure_flags,
    figure_format,
    physics_flags,
    video_flags,
)
from blindgrasp.app.cli.guard import file_arg, folder_arg
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.gains import STEER_MODES, Terms
from blindgrasp.sim.backends import BACKENDS
from blindgrasp.sim.gravity import GRAVITY_CHOICES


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


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import check_distinct, check_out_files, check_output_file, output_dir, run_files
    from blindgrasp.sim.output.files import write_outputs
    from blindgrasp.sim.run import DRAWN, RECORDED

    if args.rrd:  # the optional extra, before anything is made or written
        from blindgrasp.sim.output.rerun import require_rerun

        require_rerun()
    scenario = api.load(args.scenario, args.gravity, args.u_g, args.steer)
    if args.reflex:  # [terms] reflex = true, as the scenario file would say it
        scenario = dataclasses.replace(scenario, terms=dataclasses.replace(scenario.terms or Terms(), reflex=True))
    out = output_dir("--out", args.out)  # before a long simulation, not after it
    check_out_files("--out", out, run_files)  # no device, FIFO or symlink where the run writes
    outputs = (("--html", args.html), ("--rrd", args.rrd), ("--video", args.video))
    for flag, path in outputs:
        if path:
            check_output_file(flag, path, out, run_files)
    check_distinct(outputs)
    for flag, path in outputs:
        if path:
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
    if s["force_error_normal_rel"] is not None:
        delay = s["slip_detection_delay_s"]
        print(
            f"  the forces observer (q, q_dot, u only): normal force {100 * s['force_error_normal_rel']:.2f} % RMS off "
            f"(worst finger), tangential {s['force_error_tangential_rms_N'] * 1e3:.1f} mN; {s['slip_events']} slip "
            f"event(s), flagged: {s['slip_detected']}"
            + (f" (worst delay {delay * 1e3:.0f} ms)" if delay is not None else "")
            + f"; {s['false_slip_alarms']} false alarm(s)"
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


def add(sub) -> None:
    run = sub.add_parser("run", help="run a scenario headless and write data, summary and figures")
    physics_flags(run, BACKENDS)
    run.add_argument("--out", required=True, type=folder_arg, help="output folder (created; checked before the run)")
    run.add_argument(
        "--duration",
        type=duration_arg(),
        help=f"override the scenario's duration [s], in (0, {MAX_RUN_SAMPLES / 1000:g}]",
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
        "--reflex",
        action="store_true",
        help="switch on the squeeze reflex (not the paper's: control/force_observer.py): the squeeze f_d "
        "is raised when a finger's estimated friction-cone use crosses a threshold; default: the "
        "scenario's [terms] reflex",
    )
    run.add_argument(
        "--steer",
        choices=STEER_MODES,
        help="what the set-points steer: virtual, the virtual frame "
        "(the paper's, the default), or object, the object itself through targets corrected from "
        "the blind observer (control/steer.py; not the paper's); default: the scenario's [terms] "
        "steer",
    )
    run.set_defaults(func=command)
