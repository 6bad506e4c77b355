"""blindgrasp: see, teach and study blind dexterous manipulation (Tahara, Arimoto & Yoshida, ICRA 2010).

Commands: serve (the web app, the default), run, compare, limits, sweep, bench, soak. Every number has a stated
range (in --help); a value outside it is refused with exit status 2 before anything runs.
Exit status: 0 done, 2 bad input, 3 a run diverged or a fingertip went through the object,
130 interrupted (Ctrl+C or SIGTERM; what was computed is written; a sweep or limits resumes where it stopped).
"""

from __future__ import annotations

import argparse
import contextlib
import sys

import blindgrasp
from blindgrasp.app.cli import bench, compare, limits, run, serve, soak, sweep
from blindgrasp.app.cli.common import EXIT_BAD_INPUT, EXIT_INTERRUPTED
from blindgrasp.control.errors import BlindgraspError

SUBCOMMANDS = (serve, run, compare, limits, sweep, bench, soak)  # in --help's order


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: each subcommand module adds its own parser (its add(sub))."""
    parser = argparse.ArgumentParser(
        prog="blindgrasp", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"blindgrasp {blindgrasp.__version__}")
    sub = parser.add_subparsers(dest="command")
    for module in SUBCOMMANDS:
        module.add(sub)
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
