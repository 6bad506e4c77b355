"""`blindgrasp soak`: the app at full speed for a long stretch, with viewers coming and going.

Every churn period a headless viewer connects and leaves: most drag the target somewhere near
the grasp (every other one leaves mid-drag), every third downloads the history as npz, every
fourth floods (5,000 messages a second until the server cuts it off). The viewers run in other
processes, as they would on other machines, so what is measured is the server alone: the
simulated time, memory growth (beyond the history's own), threads, the real-time factor over
time, and the downloads and floods. All on 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import threading
import time

import numpy as np


def rss_mb() -> float:
    """Resident memory of this process [MB] (Linux /proc)."""
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def _download_done(client) -> bool:
    """The viewer has every part of the download it was sent."""
    with client._lock:
        starts = [m for m in client.messages if m.get("type") == "FileTransferStartDownload"]
        parts = sum(1 for m in client.messages if m.get("type") == "FileTransferPart")
    return bool(starts) and parts >= starts[-1]["part_count"]


def _child() -> None:
    """A soak's child process leaves Ctrl+C and SIGTERM to the soak (which stops it and reports), and
    dies with it if it is killed outright."""
    import signal

    from blindgrasp.sim.study.pool import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()


def _flood(*args) -> None:
    from blindgrasp.app.tools.viser_client import flood

    _child()
    flood(*args)


def churn(port: int, period: float, connections: int, x_m0: list[float], stop, out) -> None:
    """The viewer farm (its own process): `connections` viewers one after another, every
    `period` seconds, until told to stop; puts its counts on `out`."""
    _child()
    rng = np.random.default_rng(0)
    ctx = mp.get_context("spawn")
    flood_out = ctx.Queue()
    floods = []
    counts = {
        "connections": 0,
        "downloads": 0,
        "download_failures": 0,
        "errors": [],
        "floods": 0,
        "flooders_disconnected": 0,
    }
    try:
        _churn(port, period, connections, x_m0, stop, counts, rng, ctx, flood_out, floods)
    finally:
        # Each flooder ends by itself: 3 s of flood, then the server's close (waited for as long as
        # a loaded machine takes): their results are read once they have ended, not by a deadline.
        for process in floods:
            process.join(300.0)  # (bounded: its connection, 3 s of flood, the close it waits for)
        results = []
        with contextlib.suppress(Exception):  # (queue.Empty: a flooder that died without a word)
            while len(results) < len(floods):
                results.append(flood_out.get(timeout=5.0))
        counts["floods"] = len(floods)
        counts["flooders_disconnected"] = sum(1 for _, closed in results if closed)
        out.put(counts)


def _churn(port, period, connections, x_m0, stop, counts, rng, ctx, flood_out, floods) -> None:
    from blindgrasp.app.tools.viser_client import ViserTestClient, wait_until

    while counts["connections"] < connections and not stop.is_set():
        counts["connections"] += 1
        k = counts["connections"]
        try:
            if k % 4 == 0:
                process = ctx.Process(target=_flood, args=(port, 5000.0, 3.0, flood_out), daemon=True)
                process.start()
                floods.append(process)
            else:
                client = ViserTestClient(port)
                if k % 3 == 0:
                    client.click(client.gui_uuid("Download npz"))
                    counts["downloads"] += 1
                    if not wait_until(lambda c=client: _download_done(c), timeout=60):
                        counts["download_failures"] += 1
                else:
                    goal = np.asarray(x_m0) + rng.uniform(-0.003, 0.003, size=3)
                    client.gui_uuid("Pause")
                    client.drag_target(goal, end=bool(k % 2))  # every other one leaves mid-drag
                time.sleep(period)
                client.close()
        except Exception as exc:
            counts["errors"].append(f"viewer {k}: {exc!r}")
        time.sleep(period if k % 4 == 0 else 0.0)


def _history_mb(loop) -> float:
    """The memory the history's rows hold (its chunks are allocated ahead, touched as they fill)."""
    recording = loop.view.recording
    return len(recording) * recording.row_bytes / 1e6


def _viewers_left(app) -> dict:
    """What stays of the viewers once all have left: their panels, viser's client handles, and the
    Panel objects still alive (gc: a panel a closure or a list kept holds its GUI handles)."""
    import gc

    from blindgrasp.app.web.panel import Panel

    gc.collect()
    return {
        "panels_left": len(app.panels),
        "clients_left": len(app.server.get_clients()),
        "panels_alive": sum(isinstance(o, Panel) for o in gc.get_objects()),
    }


def soak(
    sim_seconds: float = 600.0,
    wall_limit: float = 900.0,
    churn_period: float = 1.0,
    max_connections: int | None = None,
    history_cap: int | None = None,
) -> dict:
    """history_cap: samples the history keeps (default the app's 3 minutes); a short soak takes a
    small one, so that the history is full (steady) early and what grows after is a leak."""
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.web.panel.status import status_text
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    with contextlib.redirect_stdout(sys.stderr):
        app = build_app(
            MujocoBackend(), load_scenario("hold"), port=0, **({"history_cap": history_cap} if history_cap else {})
        )
    loop = app.loop
    loop.submit(cmd.SetSpeed(cmd.MAX_SPEED))  # as fast as it can
    samples = []  # (wall, sim, rss, threads, history MB)
    counts, farm, interrupted = None, None, False
    ctx = mp.get_context("spawn")
    stop, out = ctx.Event(), ctx.Queue()
    try:
        loop.start()
        time.sleep(2.0)  # warm up: compiled kernels, caches
        start_wall, start_sim = time.monotonic(), loop.view.t
        rss0, threads0, history0 = rss_mb(), threading.active_count(), _history_mb(loop)
        farm = ctx.Process(
            target=churn,
            args=(
                app.server.get_port(),
                churn_period,
                max_connections or 10**9,
                loop.view.grasp_frame[0].tolist(),
                stop,
                out,
            ),
        )
        # (not a daemon: it starts the flooders' processes itself)
        farm.start()
        while counts is None:
            time.sleep(churn_period)
            samples.append(
                (
                    time.monotonic() - start_wall,
                    loop.view.t - start_sim,
                    rss_mb(),
                    threading.active_count(),
                    _history_mb(loop),
                )
            )
            if loop.view.status.level == "error":
                loop.submit(cmd.Reset())
            if samples[-1][1] >= sim_seconds or samples[-1][0] >= wall_limit:
                stop.set()
            with contextlib.suppress(Exception):
                counts = out.get_nowait()
            if counts is None and not farm.is_alive():  # it died without a word: say so, do not wait
                with contextlib.suppress(Exception):
                    counts = out.get(timeout=5)
                counts = counts or {"connections": 0, "errors": [f"the viewer farm died (exit {farm.exitcode})"]}
    except KeyboardInterrupt:  # Ctrl+C or SIGTERM: stop now, end the farm, report what was measured
        interrupted = True
    finally:
        stop.set()
        if farm is not None:
            farm.join(3.0 if interrupted else 60.0)
            if farm.is_alive():
                farm.kill()  # its flooders die with it (their parent-death signal)
                farm.join(5.0)
        if counts is None:
            with contextlib.suppress(Exception):
                counts = out.get(timeout=1.0)
        if not interrupted:  # the server has seen every viewer go (their disconnects run on its loop), exports ended
            from blindgrasp.app.tools.viser_client import wait_until

            gone = lambda: not app.server.get_clients() and not app.panels and not app.exporter.busy_any()  # noqa: E731
            wait_until(gone, timeout=30.0)
        threads_end, rss_end = threading.active_count(), rss_mb()
        viewers_left = _viewers_left(app)
        thread_names = sorted(t.name for t in threading.enumerate())
        with contextlib.redirect_stdout(sys.stderr):
            app.stop()
    if not samples:
        rss0, threads0, history0 = rss_end, threads_end, _history_mb(loop)
    counts = {
        "connections": 0,
        "downloads": 0,
        "download_failures": 0,
        "errors": [],
        "floods": 0,
        "flooders_disconnected": 0,
    } | (counts or {})
    s = np.array(samples)
    half = len(s) // 2
    rtf = np.diff(s[:, 1]) / np.diff(s[:, 0]) if len(s) > 2 else np.array([np.nan])
    return {
        "interrupted": interrupted,  # Ctrl+C or SIGTERM: the figures cover the time until then
        "sim_seconds": float(s[-1, 1]) if len(s) else 0.0,
        "wall_seconds": float(s[-1, 0]) if len(s) else 0.0,
        **counts,
        "rss_start_mb": rss0,
        "rss_end_mb": rss_end,
        "rss_growth_mb": rss_end - rss0,
        # The history fills up to its cap (3 minutes of simulated time): growth beyond it is a leak.
        "rss_growth_beyond_history_mb": rss_end - rss0 - (_history_mb(loop) - history0),
        # A leak grows steadily; what is paid once (imports, the first download's machinery) comes
        # early. The second half's growth tells them apart.
        "rss_growth_second_half_beyond_history_mb": float(
            rss_end - s[half, 2] - (loop.inspect(lambda state: state.recording.nbytes) / 1e6 - s[half, 4])
        )
        if half
        else 0.0,
        # Every viewer has left: nothing of theirs may stay (a leak per viewer, counted exactly).
        **viewers_left,
        "threads_start": threads0,
        "threads_end": threads_end,
        "threads_max": int(s[:, 3].max()) if len(s) else threads0,
        "threads_at_end": thread_names,
        # viser's callback pool starts its threads as it first needs them: a leak keeps growing.
        "threads_growth_second_half": int(threads_end - s[half, 3]) if half else 0,
        "rtf_first_half": float(np.median(rtf[:half])) if half > 1 else float("nan"),
        "rtf_second_half": float(np.median(rtf[half:])) if half > 1 else float("nan"),
        "rss_trace_mb": [round(float(v), 1) for v in s[:: max(1, len(s) // 12), 2]] if len(s) else [],
        "history_mb": _history_mb(loop),
        "exports_completed": app.exporter.completed,
        "export_failures": list(app.exporter.failed),
        "loop_errors": list(loop.errors),
        "status": status_text(loop.view.status),
    }
