"""`blindgrasp soak`: the app at full speed for a long stretch, with viewers coming and going.

Every second a headless client connects, drags the target somewhere near the grasp and
leaves (half of them mid-drag); the report gives the simulated time, memory growth, the number
of threads and the real-time factor over time. Everything stays on 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time

import numpy as np


def rss_mb() -> float:
    """Resident memory of this process [MB] (Linux /proc)."""
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def soak(sim_seconds: float = 600.0, wall_limit: float = 900.0, churn_period: float = 1.0,
         max_connections: int | None = None) -> dict:  # fmt: skip
    from app import commands as cmd
    from app.server import build_app
    from app.viser_client import ViserTestClient
    from sim.mujoco_backend import MujocoBackend
    from sim.scenario import load_scenario

    with contextlib.redirect_stdout(sys.stderr):
        app = build_app(MujocoBackend(), load_scenario("hold"), port=0)
    loop = app.loop
    loop.submit(cmd.SetSpeed(cmd.MAX_SPEED))  # as fast as it can
    loop.start()
    port = app.server.get_port()
    rng = np.random.default_rng(0)
    x_m0 = loop.view.grasp_frame[0]
    time.sleep(2.0)  # warm up: first clients, compiled kernels, caches
    start_wall, start_sim = time.monotonic(), loop.view.t
    rss0, threads0, recording0 = rss_mb(), threading.active_count(), loop.recording.nbytes / 1e6
    samples = []  # (wall, sim, rss, threads)
    connections = 0
    try:
        while (loop.view.t - start_sim < sim_seconds and time.monotonic() - start_wall < wall_limit
               and (max_connections is None or connections < max_connections)):  # fmt: skip
            client = ViserTestClient(port)
            connections += 1
            goal = x_m0 + rng.uniform(-0.003, 0.003, size=3)
            client.drag_target(goal, end=bool(connections % 2))  # every other one leaves mid-drag
            time.sleep(churn_period)
            client.close()
            samples.append((time.monotonic() - start_wall, loop.view.t - start_sim, rss_mb(),
                            threading.active_count()))  # fmt: skip
            if loop.view.status.level == "error":
                loop.submit(cmd.Reset())
    finally:
        time.sleep(1.0)
        threads_end = threading.active_count()
        rss_end = rss_mb()
        with contextlib.redirect_stdout(sys.stderr):
            app.stop()
    s = np.array(samples)
    half = len(s) // 2
    rtf = np.diff(s[:, 1]) / np.diff(s[:, 0]) if len(s) > 2 else np.array([np.nan])
    return {
        "sim_seconds": float(s[-1, 1]) if len(s) else 0.0,
        "wall_seconds": float(s[-1, 0]) if len(s) else 0.0,
        "connections": connections,
        "rss_start_mb": rss0,
        "rss_end_mb": rss_end,
        "rss_growth_mb": rss_end - rss0,
        # The history fills up to its cap (3 minutes of simulated time): growth beyond it is a leak.
        "rss_growth_beyond_history_mb": rss_end - rss0 - (loop.recording.nbytes / 1e6 - recording0),
        "threads_start": threads0,
        "threads_end": threads_end,
        "threads_max": int(s[:, 3].max()) if len(s) else threads0,
        "rtf_first_half": float(np.median(rtf[:half])) if half > 1 else float("nan"),
        "rtf_second_half": float(np.median(rtf[half:])) if half > 1 else float("nan"),
        "rss_trace_mb": [round(float(v), 1) for v in s[:: max(1, len(s) // 12), 2]] if len(s) else [],
        "recording_mb": loop.recording.nbytes / 1e6,
        "loop_errors": list(loop.errors),
        "status": loop.view.status.text,
    }
