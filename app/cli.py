"""blindgrasp: see, teach and study blind dexterous manipulation (Tahara, Arimoto & Yoshida, ICRA 2010).

Commands: serve (the web app, the default), run, compare, bench, soak."""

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


class ProgressBar:
    """A one-line progress bar on stderr (only when stderr is a terminal or forced)."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled, self.shown = label, enabled, -1

    def __call__(self, fraction: float) -> None:
        pct = int(min(max(fraction, 0.0), 1.0) * 100)
        if self.enabled and pct != self.shown:
            self.shown = pct
            bar = "#" * (pct // 4)
            print(f"\r{self.label} [{bar:<25}] {pct:3d}%", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)


def make_backend(name: str, dt: float | None = None, control_every: int = 1):
    if name == "mujoco":
        from sim.mujoco_backend import MujocoBackend

        return MujocoBackend(dt=dt, control_every=control_every)
    if name == "paper":
        from sim.paper_backend import PaperBackend

        return PaperBackend(dt=dt, control_every=control_every)
    raise BlindgraspError(f"unknown backend '{name}' (choose: mujoco, paper)")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port in 0-65535, got {value}")
    return value


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.outputs import check_output_dir, write_outputs
    from sim.run import DRAWN, RECORDED, run_scenario
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    backend = make_backend(args.backend, args.dt, args.control_every)
    check_output_dir(Path(args.out))
    bar = ProgressBar(f"{scenario.name} on {args.backend}", sys.stderr.isatty() or args.progress)
    result = run_scenario(scenario, backend, duration=args.duration, progress=bar,
                          columns=RECORDED + DRAWN if args.html else RECORDED)  # fmt: skip
    bar.close()
    written = write_outputs(result, Path(args.out), figures=not args.no_figures)
    if args.html:
        written.append(write_replay(result, backend, Path(args.html)))
    s = result.summary
    print(f"{scenario.name} on {args.backend}: {s['sim_time_s']:.3f} s simulated in {s['wall_time_s']:.2f} s "
          f"(real-time factor {s['real_time_factor']:.1f}); wrote {len(written)} files to {args.out}")  # fmt: skip
    print(f"  |x_M - x_d| = {s['final_position_error_m'] * 1e3:.3f} mm, "
          f"attitude error {s['final_attitude_error']:.2e}, min grasp force {s['min_grasp_force_N']:.3f} N, "
          f"|x - x_M| = {s['mismatch_position_m'] * 1e3:.2f} mm, "
          f"true-vs-virtual angle {s['mismatch_angle_deg']:.2f} deg, "
          f"max slip {s['max_slip_m'] * 1e3:.3f} mm")  # fmt: skip
    if s["detached"]:
        print("  warning: a finger detached (f_j <= 0 after the first 50 ms)", file=sys.stderr)
    if result.error:
        print(f"blindgrasp: run diverged: {result.error} (data up to that point written)", file=sys.stderr)
        return 3
    return 0


def write_replay(result, backend, path):
    """The run as a standalone HTML replay at 50 frames per simulated second (written whole)."""
    from app.replay import frames_every, replay_html
    from sim.outputs import write_atomic
    from sim.recording import snapshot_from_row
    from sim.run import RECORD_DT

    data = result.data
    frames = [{backend.name: snapshot_from_row({k: v[i] for k, v in data.items()})}
              for i in frames_every(range(len(data["t"])), RECORD_DT)]  # fmt: skip
    html = replay_html(frames, backend.controller.kinematics, backend.grasp_frame)
    return write_atomic(path, lambda tmp: tmp.write_text(html))


def _serve(args: argparse.Namespace) -> int:
    from app.server import serve
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    backend = make_backend(args.backend, args.dt, args.control_every)
    return serve(backend, scenario, args.host, args.port if args.port is not None else 8080, args.port is not None,
                 presenter_key=args.presenter_key, open_access=args.open, max_viewers=args.max_viewers)  # fmt: skip


def _soak(args: argparse.Namespace) -> int:
    from app.soak import soak

    report = soak(sim_seconds=args.sim_minutes * 60.0, wall_limit=args.wall_limit)
    print(json.dumps(report, indent=2))
    leaks = report["rss_growth_beyond_history_mb"] >= 20.0 or report["threads_end"] > report["threads_start"] + 1
    return 0 if not report["loop_errors"] and not leaks else 1


def _compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.compare import compare
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    backends = {"mujoco": make_backend("mujoco", None, 1), "paper": make_backend("paper", None, 1)}
    bars = {name: ProgressBar(f"{scenario.name} on {name}", sys.stderr.isatty() or args.progress) for name in backends}
    report, _ = compare(scenario, backends, Path(args.out), duration=args.duration,
                        progress=lambda name, f: bars[name](f))  # fmt: skip
    for bar in bars.values():
        bar.close()
    print(f"{scenario.name}: mujoco vs paper, written to {args.out}/compare.json and the figures")
    for d in report["difference"].values():
        print(f"  {d['what']:38s} rms {d['rms']:.3e}  max {d['max']:.3e}")
    if report["errors"]:
        for name, err in report["errors"].items():
            print(f"blindgrasp: {name} diverged: {err}", file=sys.stderr)
        return 3
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="blindgrasp", description=__doc__)
    sub = parser.add_subparsers(dest="command")

    serve = sub.add_parser("serve", help="start the web app (the default command)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default: this machine only)")
    serve.add_argument("--port", type=_port, help="port (default 8080 or the next free one; a port given must be free)")
    serve.add_argument("--backend", default="mujoco", choices=["mujoco", "paper"])
    serve.add_argument("--scenario", default="paper-steps", help="a name in assets/scenarios/ or a .toml path")
    serve.add_argument("--dt", type=_positive, help="physics time step [s] (backend default if omitted)")
    serve.add_argument("--control-every", type=int, default=1, help="run the controller every N physics steps")
    serve.add_argument(
        "--presenter-key",
        help="off loopback: the key that makes a viewer the presenter (default: a new one, printed at start)",
    )
    serve.add_argument("--open", action="store_true", help="off loopback: let every viewer steer (no presenter)")
    serve.add_argument("--max-viewers", type=int, default=32, help="viewers at once (default 32)")
    serve.set_defaults(func=_serve)

    bench = sub.add_parser("bench", help="measure the controller and physics costs side by side")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    bench.set_defaults(func=_bench)

    cmp = sub.add_parser("compare", help="run a scenario on both backends and compare them")
    cmp.add_argument("--scenario", default="paper-steps", help="a name in assets/scenarios/ or a .toml path")
    cmp.add_argument("--out", required=True, help="output folder")
    cmp.add_argument("--duration", type=_positive, help="override the scenario's duration [s]")
    cmp.add_argument("--progress", action="store_true", help="show the progress bars even without a terminal")
    cmp.set_defaults(func=_compare)

    soak = sub.add_parser("soak", help="run the app at full speed with clients coming and going; report leaks")
    soak.add_argument("--sim-minutes", type=_positive, default=10.0, help="simulated minutes (default 10)")
    soak.add_argument("--wall-limit", type=_positive, default=900.0, help="stop after this many wall seconds")
    soak.set_defaults(func=_soak)

    run = sub.add_parser("run", help="run a scenario headless and write data, summary and figures")
    run.add_argument("--scenario", default="paper-steps", help="a name in assets/scenarios/ or a .toml path")
    run.add_argument("--backend", default="mujoco", choices=["mujoco", "paper"])
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--duration", type=_positive, help="override the scenario's duration [s]")
    run.add_argument("--dt", type=_positive, help="physics time step [s] (backend default if omitted)")
    run.add_argument("--control-every", type=int, default=1, help="run the controller every N physics steps")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument(
        "--html",
        metavar="FILE",
        help="also write the run as a standalone HTML replay (50 frames per simulated second; opens offline)",
    )
    run.add_argument("--progress", action="store_true", help="show the progress bar even without a terminal")
    run.set_defaults(func=_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["serve", *argv]  # `blindgrasp` and `python -m app` start the web app
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BlindgraspError as exc:
        print(f"blindgrasp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
