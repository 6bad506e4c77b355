"""Headless runs shared by the observer's and the explanation's tests (each run once per session)."""

import dataclasses
import functools

from blindgrasp.control import Terms
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.run import RunResult, run_scenario
from blindgrasp.sim.scenario import load_scenario

BACKENDS = {"paper": PaperBackend, "mujoco": MujocoBackend}


@functools.cache
def observed(
    scenario: str, backend: str, steer: str | None = None, slip_aware: bool = True, reflex: bool = False
) -> RunResult:
    """`scenario` (a name, or "hard-tap": assets/scenarios/z-tap.toml, 1.5 N along +z, tangential to
    every contact: held (the limit is 2.26 N on MuJoCo), but it slips) on `backend`, steering
    the scenario's way or `steer` ("virtual", "object"); the blind observer told of the forces
    observer's slip flags (slip_aware) or not; the reflex switched on or not."""
    loaded = load_scenario("z-tap" if scenario == "hard-tap" else scenario)
    if steer is not None:
        loaded = dataclasses.replace(loaded, steer=steer)
    if reflex:
        loaded = dataclasses.replace(loaded, terms=dataclasses.replace(loaded.terms or Terms(), reflex=True))
    model = BACKENDS[backend]()
    model.set_force_observer(slip_aware=slip_aware)
    return run_scenario(loaded, model)
