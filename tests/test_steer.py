"""Steering the object (control/steer.py; not the paper's): the set-points as the object's pose,
reached through targets corrected from the blind observer's estimate."""

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.control.errors import ConfigError
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.scenario import ScenarioError, load_scenario, parse_scenario
from tests.observed_runs import observed

# At most this share of the paper controller's object error (the bounds); measured on
# paper-steps: 0.11 / 8.14 deg on the paper's model, 0.44 / 13.0 deg on MuJoCo.
SHARE = {"paper": 1 / 3, "mujoco": 1 / 2}


@pytest.mark.parametrize("backend", ["paper", "mujoco"])
def test_steering_the_object_brings_the_object_to_its_set_point(backend):
    virtual, steered = observed("paper-steps", backend).summary, observed("paper-steps", backend, "object").summary
    assert (virtual["steer"], steered["steer"]) == ("virtual", "object")
    assert steered["object_angle_error_deg"] <= SHARE[backend] * virtual["object_angle_error_deg"]
    assert steered["object_position_error_m"] <= virtual["object_position_error_m"]
    assert not steered["detached"] and steered["stop"] == "finished"
    # It is the object that is steered: the virtual frame now leaves its set-point instead.
    assert steered["final_attitude_error"] > 10 * virtual["final_attitude_error"]
    data = observed("paper-steps", backend, "object").data
    np.testing.assert_array_equal(data["x_d"], observed("paper-steps", backend).data["x_d"])  # the same set-points


def test_the_steering_is_checked_where_it_is_given(tmp_path):
    table = {"name": "s", "duration": 1.0, "terms": {"steer": "object"}}
    scenario = parse_scenario(table, "s.toml")
    assert scenario.steer == "object" and scenario.terms is None  # steer alone switches no term
    assert load_scenario("paper-steps").steer is None  # the scenarios keep the backend's (virtual)
    with pytest.raises(ScenarioError, match=r"s\.toml: field 'terms\.steer': expected one of 'virtual', 'object'"):
        parse_scenario(table | {"terms": {"steer": "sideways"}}, "s.toml")
    with pytest.raises(ConfigError, match="steering"):
        cmd.SetSteer("sideways")
    backend = PaperBackend()
    with pytest.raises(ConfigError, match="steer"):
        backend.set_steer("sideways")
    assert backend.steer == "virtual"


def test_the_app_switches_the_steering_and_records_it():
    loop = SimLoop(PaperBackend(), load_scenario("hold"), running=False)
    loop.submit(cmd.SetSteer("object"))
    loop.submit(cmd.Step(0.02))
    loop.tick(budget=10.0)
    assert loop.backend.steer == "object" and loop.settings.steer == "object"  # (the test owns a loop without a thread)
    assert np.all(loop.recording.data(names=("steer",))["steer"][-1:] == 1.0)  # in the history, for a branch
