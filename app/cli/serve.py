"""`blindgrasp serve`: the web app (the default command)."""

from __future__ import annotations

import argparse

from blindgrasp.app.cli.common import number, physics_flags
from blindgrasp.app.cli.guard import host_arg
from blindgrasp.app.web.defaults import DEFAULT_HOST, DEFAULT_PORT, MAX_VIEWERS_DEFAULT, MAX_VIEWERS_RANGE
from blindgrasp.control.errors import BlindgraspError
from blindgrasp.sim.backends import SERVE_BACKENDS, make_models


def _key(text: str) -> str:
    from blindgrasp.app.web.checks import check_presenter_key

    try:
        return check_presenter_key(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _origin(text: str) -> str:
    from blindgrasp.app.web.checks import parse_origin

    try:
        return parse_origin(text)
    except BlindgraspError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def command(args: argparse.Namespace) -> int:
    from blindgrasp.app.web.server import serve
    from blindgrasp.sim.scenario import load_scenario

    session = None
    if isinstance(args.open, str):  # --open FILE: a saved session (checked before anything starts)
        from blindgrasp.app.loop.session import read_session, session_models

        session = read_session(args.open)
    scenario = load_scenario(args.scenario) if session is None else session.scenario()
    lesson = None
    if args.lesson is not None:  # checked before the server starts
        from blindgrasp.app.lesson.format import load_lesson

        lesson = load_lesson(args.lesson)
    if args.study is not None:  # checked now, not when the page first opens the Study folder
        from blindgrasp.sim.study.sweep import read_results

        read_results(args.study)
    if args.backend == "both" and args.dt is not None:
        raise BlindgraspError("--dt: with --backend both each model keeps its own step (leave --dt out)")
    models = make_models(args.backend, args.dt, args.control_every) if session is None else session_models(session)
    return serve(
        models,
        scenario,
        args.host,
        args.port if args.port is not None else DEFAULT_PORT,
        args.port is not None,
        presenter_key=args.presenter_key,
        open_access=args.open is True,
        max_viewers=args.max_viewers,
        study=args.study,
        allow_origins=tuple(args.allow_origin),
        lesson=lesson,
        session=session,
        rehearse=args.rehearse,
    )


def add(sub) -> None:
    serve = sub.add_parser("serve", help="start the web app (the default command)")
    serve.add_argument(
        "--host",
        default=DEFAULT_HOST,
        type=host_arg,
        help="address to listen on (default 127.0.0.1: this machine only; any other address: only a presenter steers)",
    )
    serve.add_argument(
        "--port",
        type=number(int, 0, 65535, "a port"),
        help=f"port in [0, 65535] (default {DEFAULT_PORT} or the next free one; a port given must be free)",
    )
    physics_flags(serve, SERVE_BACKENDS)
    serve.add_argument(
        "--presenter-key",
        type=_key,
        help="off loopback: the key that makes a viewer the presenter, "
        "8 to 64 characters (default: a new one, printed at start)",
    )
    serve.add_argument(
        "--open",
        nargs="?",
        const=True,
        default=False,
        metavar="FILE",
        help="off loopback: let every viewer steer (no presenter); --open FILE: open a saved session "
        "(the page's Save session): its history, shown paused at its last instant",
    )
    serve.add_argument(
        "--rehearse",
        action="store_true",
        help="the lecture hall's rules on loopback too: only a presenter steers (the key is printed), "
        "every other window of this machine watches, to try the spectators' view before a lecture",
    )
    serve.add_argument(
        "--max-viewers",
        type=number(int, *MAX_VIEWERS_RANGE, "a whole number"),
        default=MAX_VIEWERS_DEFAULT,
        help=f"viewers at once, in [{MAX_VIEWERS_RANGE[0]}, {MAX_VIEWERS_RANGE[1]}] (default {MAX_VIEWERS_DEFAULT})",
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
    serve.set_defaults(func=command)
