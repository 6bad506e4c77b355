"""Gravity, which the paper leaves out and the controller does not compensate, on both backends."""

import dataclasses

import numpy as np
import pytest

from app.cli import make_backend
from sim.run import run_scenario
from sim.scenario import load_scenario


@pytest.fixture(scope="module")
def sagging():
    scenario = dataclasses.replace(load_scenario("hold"), gravity=True)  # 3 s, targets held
    return {name: run_scenario(scenario, make_backend(name)) for name in ("mujoco", "paper")}


def test_gravity_sags_the_grasp_without_dropping_it(sagging):
    """docs/derivations.md (gravity): x_M ends about 22 mm below x_d, the object about 24 mm lower,
    and no finger lets go (smallest force about 0.3 N), on both backends alike."""
    sag = {}
    for name, result in sagging.items():
        d, s = result.data, result.summary
        assert result.error is None and not s["detached"] and s["min_grasp_force_N"] > 0.2, name
        sag[name] = np.linalg.norm(d["x_m"][-1] - d["x_d"][-1])
        assert 0.018 < sag[name] < 0.026, (name, sag[name])
        drop = d["x"][0, 2] - d["x"][-1, 2]
        assert 0.018 < drop < 0.030, (name, drop)
        assert d["x_m"][-1, 2] < d["x_d"][-1, 2] - 0.015  # it sags downwards
    assert abs(sag["mujoco"] - sag["paper"]) < 1e-3


def test_without_gravity_nothing_sags():
    result = run_scenario(load_scenario("hold"), make_backend("mujoco"), duration=1.0)
    assert np.linalg.norm(result.data["x_m"][-1] - result.data["x_d"][-1]) < 1e-3
