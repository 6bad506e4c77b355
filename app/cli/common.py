"""What the subcommands share: exit codes, checked number types, the progress bar, the figure,
video and physics flags."""

from __future__ import annotations

import argparse
import math
import sys

from blindgrasp.app.api import CONTROL_EVERY_RANGE, DT_RANGE, DURATION_RANGE
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.output.figure_format import DEFAULT_DPI, DPI_RANGE, FIGURE_FORMATS, FigureFormat

EXIT_OK, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130
SCENARIO_HELP = "a name in assets/scenarios/ or a .toml path (default paper-steps)"


def number(kind, lo, hi, what: str, lo_open: bool = False):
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


def physics_flags(p, backends) -> None:
    """--backend, --scenario, --dt and --control-every (serve and run)."""
    p.add_argument("--backend", default="mujoco", choices=backends, help="default mujoco")
    p.add_argument("--scenario", default="paper-steps", help=SCENARIO_HELP)
    p.add_argument(
        "--dt",
        type=number(float, *DT_RANGE, "a time step in s"),
        help=f"physics time step [s], in [{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] "
        "(default: the backend's, 2.5e-4 MuJoCo, 2e-4 paper)",
    )
    p.add_argument(
        "--control-every",
        type=number(int, *CONTROL_EVERY_RANGE, "a whole number"),
        default=1,
        metavar="N",
        help=f"run the controller every N physics steps, N in [1, {CONTROL_EVERY_RANGE[1]}] (default 1)",
    )


def duration_arg():
    return number(float, *DURATION_RANGE, "a duration in s")


def workers_arg():
    return number(int, 1, 1024, "a whole number")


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
        type=number(float, *DPI_RANGE, "dots per inch"),
        default=DEFAULT_DPI,
        help=f"the figures' resolution in [{DPI_RANGE[0]}, {DPI_RANGE[1]}] dots per inch (default "
        f"{DEFAULT_DPI}; the run figures are 7.5 in wide: 7.5 x dpi pixels)",
    )


def window_arg(text: str):
    from blindgrasp.sim.output.video import parse_window

    try:
        return parse_window(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--video-window {text!r}: ")) from None


def view_arg(text: str) -> str:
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
        type=number(float, *SPEED_RANGE, "simulated seconds per video second"),
        default=1.0,
        metavar="S",
        help=f"simulated seconds per second of video, in [{SPEED_RANGE[0]:g}, "
        f"{SPEED_RANGE[1]:g}] (default 1: real time; 0.25: four times slower), burnt in",
    )
    p.add_argument(
        "--video-window",
        type=window_arg,
        metavar="T0:T1",
        help="the simulated seconds shown (default the "
        "whole run; '1.5:' from 1.5 s on): the video lasts (T1 - T0) / S seconds",
    )
    p.add_argument(
        "--video-view",
        type=view_arg,
        default=FIRST_VIEW,
        metavar="VIEW",
        help=f"the camera preset, one of {', '.join(VIEWS)} (the page's Camera folder; default {FIRST_VIEW})",
    )


def note(text: str) -> None:
    if text:
        print(f"blindgrasp: note: {text}", file=sys.stderr)
