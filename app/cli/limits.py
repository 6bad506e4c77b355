"""`blindgrasp limits`: the largest 50 ms tap the grasp recovers from, along and about each axis."""

from __future__ import annotations

import argparse
import sys

from blindgrasp.app.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    SCENARIO_HELP,
    ProgressBar,
    figure_flags,
    figure_format,
    note,
    number,
    workers_arg,
)
from blindgrasp.app.cli.guard import folder_arg
from blindgrasp.sim.backends import BACKENDS


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import check_out_files, figure_file, output_dir
    from blindgrasp.sim.study.limits import LIMITS_JSON, LIMITS_RUNS, MOST_AT_ONCE, find_limits, write_limits
    from blindgrasp.sim.study.pool import Engine

    out = output_dir("--out", args.out)
    check_out_files("--out", out, lambda name: name in (LIMITS_JSON, LIMITS_RUNS) or figure_file(name))
    bar = ProgressBar(f"limits of {args.scenario} on {args.backend}", sys.stderr.isatty() or args.progress)
    engine = Engine(args.workers, args.ray)
    note(engine.cap(MOST_AT_ONCE))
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


def add(sub) -> None:
    limits = sub.add_parser(
        "limits",
        help="find the largest 50 ms tap the grasp recovers from, along and about "
        "each axis (bisection, runs in parallel)",
    )
    limits.add_argument("--scenario", default="paper-steps", help=SCENARIO_HELP + "; its grasp at --at is tapped")
    limits.add_argument("--backend", default="mujoco", choices=BACKENDS, help="default mujoco")
    limits.add_argument(
        "--out",
        default=".",
        type=folder_arg,
        help="output folder for limits.json, limits.png (or "
        ".pdf, .svg) and limits-runs.jsonl (the finished runs: the same command resumes) "
        "(default .)",
    )
    limits.add_argument("--workers", type=workers_arg(), help="processes in [1, 1024] (default: the core count)")
    limits.add_argument("--ray", metavar="ADDRESS", help="run on an existing Ray cluster: host:port, or auto")
    limits.add_argument(
        "--at",
        type=number(float, 0, 600, "a time in s"),
        default=0.5,
        help="the tap's start [s] in [0, 600]; the set-points after it are left out (default 0.5)",
    )
    limits.add_argument(
        "--settle",
        type=number(float, 0.1, 60, "a time in s"),
        default=1.0,
        help="the run goes on this long after the tap [s], in [0.1, 60] (default 1)",
    )
    limits.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    figure_flags(limits)
    limits.set_defaults(func=command)
