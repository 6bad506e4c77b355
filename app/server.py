"""`blindgrasp serve`: the viser server, the simulation thread, the scene and the panel."""

from __future__ import annotations

import socket
import sys
import time
from dataclasses import dataclass

import numpy as np
import viser

from app.loop import SimLoop
from app.panel import Panel
from app.scene import HandScene
from control.errors import BlindgraspError
from sim.backend import Backend
from sim.scenario import Scenario

LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}


class PortInUse(BlindgraspError, OSError):
    """The port the user asked for is taken."""


def check_port_free(host: str, port: int) -> None:
    """Raise PortInUse when host:port cannot be bound (viser would silently take the next one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise PortInUse(
                f"port {port} on {host} is already in use ({exc.strerror}); try another, e.g. --port {port + 1}"
            ) from None


@dataclass
class App:
    server: viser.ViserServer
    loop: SimLoop
    scene: HandScene
    panel: Panel

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.server.get_port()}"

    def stop(self) -> None:
        self.loop.stop()
        self.server.stop()


def build_app(backend: Backend, scenario: Scenario | None, host: str = "127.0.0.1", port: int | None = 8080,
              explicit_port: bool = False, verbose: bool = False, publish_hz: float = 50.0) -> App:  # fmt: skip
    """Start the server (not yet the simulation: call app.loop.start())."""
    if explicit_port and port:
        check_port_free(host, port)
    server = viser.ViserServer(host=host, port=port if port is not None else 8080, label="blindgrasp",
                               verbose=verbose)  # fmt: skip
    if explicit_port and port and server.get_port() != port:
        server.stop()
        raise PortInUse(f"port {port} on {host} is already in use; try another, e.g. --port {port + 1}")
    loop = SimLoop(backend, scenario, publish_hz=publish_hz)
    scene = HandScene(server, backend.controller.kinematics, backend.grasp_frame)
    panel = Panel(server, loop, scene)
    scene.set_target(backend.targets)

    def publish(loop: SimLoop, snap) -> None:
        traces = _traces(loop) if panel.show_traces else None
        with server.atomic():
            if loop.target_source == "reset":
                scene.set_grasp_frame(backend.grasp_frame)
            scene.update(snap, panel.show_forces, traces)
            panel.update(time.perf_counter())
        server.flush()

    loop.add_publisher(publish)
    return App(server, loop, scene, panel)


def _traces(loop: SimLoop) -> np.ndarray:
    w = loop.recording.data(-1000, names=("t", "x", "x_m"))
    if len(w["t"]) < 10:
        return np.zeros((1, 2, 3))
    x, x_m = w["x"][::5], w["x_m"][::5]
    return np.concatenate([np.stack([x[:-1], x[1:]], axis=1), np.stack([x_m[:-1], x_m[1:]], axis=1)])


def host_warning(host: str) -> str | None:
    """The warning printed for any address other than this machine's loopback."""
    if host in LOCAL_HOSTS:
        return None
    return (f"warning: listening on {host}: the page has no authentication; anyone who can reach "
            "this address can steer the simulation and change its gains")  # fmt: skip


def serve(backend: Backend, scenario: Scenario | None, host: str, port: int | None, explicit_port: bool) -> int:
    warning = host_warning(host)
    if warning:
        print(warning, file=sys.stderr)
    app = build_app(backend, scenario, host, port, explicit_port)
    if scenario is not None:
        app.loop.request("timeline")  # open on the scenario running, from its initial posture
    app.loop.start()
    print(f"blindgrasp: open {app.url} (backend {backend.name}, scenario "
          f"{scenario.name if scenario else '-'}); Ctrl+C stops", flush=True)  # fmt: skip
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0
