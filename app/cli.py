"""The `blindgrasp` command: bench (and, as they land, run, compare, serve)."""

from __future__ import annotations

import argparse
import json
import sys

from control.errors import BlindgraspError


def _bench(args: argparse.Namespace) -> int:
    from app.bench import format_report, run_bench

    results = run_bench(quick=args.quick)
    print(json.dumps(results) if args.json else format_report(results))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="blindgrasp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser("bench", help="measure the controller and physics costs side by side")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BlindgraspError as exc:
        print(f"blindgrasp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
