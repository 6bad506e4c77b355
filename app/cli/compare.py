"""`blindgrasp compare`: a scenario on both backends, compared."""

from __future__ import annotations

import argparse
import sys

from blindgrasp.app.api import check_samples
from blindgrasp.app.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    SCENARIO_HELP,
    ProgressBar,
    duration_arg,
    figure_flags,
    figure_format,
)
from blindgrasp.app.cli.guard import folder_arg
from blindgrasp.sim.backends import make_models


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.cli.guard import check_out_files, figure_file, output_dir
    from blindgrasp.sim.scenario import load_scenario
    from blindgrasp.sim.study.compare import compare

    scenario = load_scenario(args.scenario)
    out = output_dir("--out", args.out)
    check_out_files("--out", out, lambda name: name == "compare.json" or figure_file(name))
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


def add(sub) -> None:
    cmp = sub.add_parser("compare", help="run a scenario on both backends and compare them")
    cmp.add_argument("--scenario", default="paper-steps", help=SCENARIO_HELP)
    cmp.add_argument("--out", required=True, type=folder_arg, help="output folder (created; checked before the runs)")
    cmp.add_argument("--duration", type=duration_arg(), help="override the scenario's duration [s]")
    cmp.add_argument("--progress", action="store_true", help="show the progress bars even without a terminal")
    figure_flags(cmp)
    cmp.set_defaults(func=command)
