"""`blindgrasp sweep`: a scenario over a grid and random draws of its fields; results.csv and the atlas."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from blindgrasp.app import api
from blindgrasp.app.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    ProgressBar,
    figure_flags,
    figure_format,
    note,
    workers_arg,
)
from blindgrasp.app.cli.guard import folder_arg


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import check_out_folder, figure_file
    from blindgrasp.sim.study.pool import Engine
    from blindgrasp.sim.study.sweep import RESULTS, eta, load_sweep

    sweep = load_sweep(args.spec)  # every point validated before anything runs
    check_out_folder("--out", args.out, lambda name: name == RESULTS or figure_file(name))
    engine = Engine(args.workers, args.ray)
    n = len(sweep.points) * len(sweep.backends)
    note(engine.cap(n))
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


def add(sub) -> None:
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
    sweep.add_argument("--workers", type=workers_arg(), help="processes in [1, 1024] (default: the core count)")
    sweep.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run on an existing Ray cluster: host:port, or auto (needs pip install 'blindgrasp[ray]')",
    )
    sweep.add_argument("--no-figures", action="store_true", help="skip the atlas figures")
    figure_flags(sweep)
    sweep.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    sweep.set_defaults(func=command)
