"""The backends by name: what `--backend` and a sweep's `backends` choose from."""

from __future__ import annotations

from blindgrasp.control.errors import ConfigError

BACKENDS = ("mujoco", "paper")  # the dynamics a run, a sweep or the app can use
SERVE_BACKENDS = (*BACKENDS, "both")  # the app can also run both side by side


def make_backend(name: str, dt: float | None = None, control_every: int = 1):
    """A backend by name; "both" is MuJoCo with the paper's model beside it ({name: backend})."""
    if name == "both":
        return {name: make_backend(name, None, control_every) for name in BACKENDS}
    if name == "mujoco":
        from blindgrasp.sim.backends.mujoco import MujocoBackend

        return MujocoBackend(dt=dt, control_every=control_every)
    if name == "paper":
        from blindgrasp.sim.backends.paper import PaperBackend

        return PaperBackend(dt=dt, control_every=control_every)
    raise ConfigError(f"unknown backend '{name}' (choose: {', '.join(SERVE_BACKENDS)})")
