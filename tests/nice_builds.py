"""Issue 35 item 5, measured: the simulation's pace while three HTML replays are built, at each
build niceness, with K busy processes beside the app.

    python tests/nice_builds.py [--nice 0 5 10] [--rows 6000] [--hogs 0]

For each niceness: an app on MuJoCo at 1x, its history filled to `rows` samples (10 ms apart),
three viewers click "Download replay (HTML)" at once (the server builds one at a time). One line
per niceness: the simulation's real-time factor over the builds (median of 2 s windows, and the
worst one) and each build's seconds. Exit status 0 when every build finished.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.stress import _spin  # noqa: E402

WINDOW_S = 2.0  # the real-time factor's window
BUILDS = 3


def measure(nice: int, rows: int) -> tuple[list[float], list[float]]:
    """(the real-time factor of each WINDOW_S window while the builds ran, each build's seconds)."""
    from blindgrasp.app.tools.viser_client import ViserTestClient
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.scenario import load_scenario
    from tests.test_hostile_web import _fill_history

    app = build_app(make_models("mujoco"), load_scenario("hold"), port=0)
    app.exporter.nice = nice
    app.loop.start()
    viewers = [ViserTestClient(app.server.get_port()) for _ in range(BUILDS)]
    try:
        _fill_history(app, rows)
        start = time.monotonic()
        for v in viewers:
            v.click(v.gui_uuid("Download replay (HTML)"))
        samples, ends = [(start, app.loop.view.t)], []
        while app.exporter.completed + len(app.exporter.failed) < BUILDS:
            time.sleep(0.1)  # the sampler's period (a measurement, not a wait)
            now = time.monotonic()
            while len(ends) < app.exporter.completed + len(app.exporter.failed):
                ends.append(now)
            if now - samples[-1][0] >= WINDOW_S:
                samples.append((now, app.loop.view.t))
            if now - start > 3600:
                raise TimeoutError("the builds took over an hour")
        if app.exporter.failed:
            print(f"nice {nice}: {app.exporter.failed} build(s) failed", file=sys.stderr)
        s = np.array(samples)
        rtf = list(np.diff(s[:, 1]) / np.diff(s[:, 0]))
        seconds = list(np.diff([start, *ends]))
        return rtf, seconds
    finally:
        for v in viewers:
            v.close()
        app.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nice", type=int, nargs="+", default=[0, 5, 10])
    parser.add_argument("--rows", type=int, default=6000)
    parser.add_argument("--hogs", type=int, default=0)
    args = parser.parse_args(argv)
    stop = multiprocessing.Event()
    hogs = [multiprocessing.Process(target=_spin, args=(stop,), daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    ok = True
    try:
        for nice in args.nice:
            rtf, seconds = measure(nice, args.rows)
            builds = ", ".join(f"{s:.1f}" for s in seconds)
            print(
                f"nice {nice:2d}, {args.rows} rows, {args.hogs} busy: real-time factor median "
                f"{np.median(rtf):.2f}, worst {min(rtf):.2f} over {len(rtf)} windows; builds {builds} s",
                flush=True,
            )
            ok &= len(seconds) == BUILDS
    finally:
        stop.set()
        for h in hogs:
            h.join(5)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
