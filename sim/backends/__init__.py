"""The backends by name: what `--backend` and a sweep's `backends` choose from."""

from __future__ import annotations

from typing import TYPE_CHECKING

from blindgrasp.control.errors import ConfigError

if TYPE_CHECKING:
    from blindgrasp.sim.backends.base import Backend

BACKENDS = ("mujoco", "paper")  # the dynamics a run, a sweep or the app can use
SERVE_BACKENDS = (*BACKENDS, "both")  # the app can also run both side by side


def make_backend(name: str, dt: float | None = None, control_every: int = 1) -> Backend:
    """One backend by name ("mujoco" or "paper")."""
    if name == "both":
        raise ConfigError("'both' is two backends: make_models('both') builds them")
    if name == "mujoco":
        from blindgrasp.sim.backends.mujoco import MujocoBackend

        return MujocoBackend(dt=dt, control_every=control_every)
    if name == "paper":
        from blindgrasp.sim.backends.paper import PaperBackend

        return PaperBackend(dt=dt, control_every=control_every)
    raise ConfigError(f"unknown backend '{name}' (choose: {', '.join(SERVE_BACKENDS)})")


def make_models(name: str, dt: float | None = None, control_every: int = 1) -> dict[str, Backend]:
    """The models the app runs, by name ({name: backend}, the primary first): one backend, or
    "both": MuJoCo with the paper's model beside it (each with its own step)."""
    if name == "both":
        return {n: make_backend(n, None, control_every) for n in BACKENDS}
    backend = make_backend(name, dt, control_every)
    return {backend.name: backend}


def _compile(name: str) -> str:
    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import load_scenario

    run_scenario(load_scenario("hold"), make_backend(name), duration=0.05)
    return name


def compile_kernels() -> None:
    """Compile (or load from the cache) each backend's kernels, one process a backend, side by side:
    `make test` runs this before the test workers start, so that they do not each compile the same
    kernels at once (several minutes on a clean clone)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(len(BACKENDS), mp_context=mp.get_context("spawn")) as pool:
        for name in pool.map(_compile, BACKENDS):
            print(f"the {name} kernels are compiled")
