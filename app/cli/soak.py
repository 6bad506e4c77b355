"""`blindgrasp soak`: the app flat out with viewers coming and going; leaks reported."""

from __future__ import annotations

import argparse
import json
import sys

from blindgrasp.app.cli.common import EXIT_INTERRUPTED, EXIT_OK, number


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.tools.soak import soak

    report = soak(sim_seconds=args.sim_minutes * 60.0, wall_limit=args.wall_limit)
    print(json.dumps(report, indent=2))
    if report["interrupted"]:
        print("blindgrasp: interrupted: the report covers the time until then", file=sys.stderr)
        return EXIT_INTERRUPTED
    leaks = report["rss_growth_second_half_beyond_history_mb"] >= 10.0 or report["threads_growth_second_half"] > 0
    trouble = report["loop_errors"] or report["errors"] or report["download_failures"] or report["export_failures"]
    return EXIT_OK if not trouble and not leaks else 1


def add(sub) -> None:
    soak = sub.add_parser(
        "soak", help="run the app flat out with viewers coming and going, flooding and downloading; report leaks"
    )
    soak.add_argument(
        "--sim-minutes",
        type=number(float, 0, 600, "minutes", lo_open=True),
        default=10.0,
        help="simulated minutes, in (0, 600] (default 10)",
    )
    soak.add_argument(
        "--wall-limit",
        type=number(float, 0, 86400, "seconds", lo_open=True),
        default=900.0,
        help="stop after this many wall seconds, in (0, 86400] (default 900)",
    )
    soak.set_defaults(func=command)
