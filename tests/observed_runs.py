"""Headless runs shared by the observer's and the explanation's tests (each run once per session)."""

import dataclasses
import functools
import tomllib

from blindgrasp.control import Terms
from blindgrasp.control.paths import SCENARIOS
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.run import RunResult, run_scenario
from blindgrasp.sim.scenario import load_scenario, parse_scenario

BACKENDS = {"paper": PaperBackend, "mujoco": MujocoBackend}
HARD_TAP_N = 1.5  # along +z, tangential to every contact: held (the limit is 2.26 N on MuJoCo), but it slips


@functools.cache
def observed(
    scenario: str, backend: str, steer: str | None = None, slip_aware: bool = True, reflex: bool = False
) -> RunResult:
    """`scenario` (a name, or "hard-tap": the tap at HARD_TAP_N along +z) on `backend`, steering
    the scenario's way or `steer` ("virtual", "object"); the blind observer told of the forces
    observer's slip flags (slip_aware) or not; the reflex switched on or not."""
    if scenario == "hard-tap":
        table = tomllib.loads((SCENARIOS / "tap.toml").read_text())
        table["disturbance"][0]["force"] = [0.0, 0.0, HARD_TAP_N]
        table["duration"] = 1.0
        loaded = parse_scenario(table, "hard-tap")
    else:
        loaded = load_scenario(scenario)
    if steer is not None:
        loaded = dataclasses.replace(loaded, steer=steer)
    if reflex:
        loaded = dataclasses.replace(loaded, terms=dataclasses.replace(loaded.terms or Terms(), reflex=True))
    model = BACKENDS[backend]()
    model.set_force_observer(slip_aware=slip_aware)
    return run_scenario(loaded, model)
