"""`blindgrasp bench`: the measured costs, side by side."""

from __future__ import annotations

import argparse
import json

from blindgrasp.app.cli.common import EXIT_OK


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.tools.bench import format_report, run_bench

    results = run_bench(quick=args.quick)
    print(json.dumps(results) if args.json else format_report(results))
    return EXIT_OK


def add(sub) -> None:
    bench = sub.add_parser("bench", help="measure the costs side by side and print them")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    bench.set_defaults(func=command)
