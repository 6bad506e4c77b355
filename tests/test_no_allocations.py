"""MuJoCo's compiled step and sample rows make no new array (issue 31's cost goal: a numba array
costs 60-115 ns to make and free, and the pipeline's budget per physics step is a few us).

Counted by numba's runtime statistics (NUMBA_NRT_STATS=1, read in a process of its own): two calls
of each kernel that differ only in their number of steps or samples, so that what a call costs
once (its arguments' arrays, unboxed) cancels."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# paper-steps with both observers on (the forces observer slip-aware: the backend's default), the
# law given the steered targets, then the push's spring: each step's path through the kernels.
COUNT = """
import json
import numpy as np
from numba.core.runtime import rtsys
from blindgrasp.control.rotations import exp3
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.backends.snapshot import ROW
from blindgrasp.sim.scenario import load_scenario


def allocations(call):
    before = rtsys.get_allocation_stats().alloc
    call()
    return rtsys.get_allocation_stats().alloc - before


def extra(kernel, few, many):  # the allocations of the (many - few) more steps or samples
    return allocations(lambda: kernel(many)) - allocations(lambda: kernel(few))


backend = MujocoBackend()
backend.apply_scenario(load_scenario("paper-steps"))
backend.set_steer("object")
assert backend.force_observer == (True, True)
backend.step(400)  # the grasp settles; every path has run once
backend.record(2, 4)
counts = {
    "step": extra(backend.step, 10, 2010),
    "sample": extra(lambda n: backend.record(n, 4), 1, 201),
}
row = backend.sample_row()
turn = exp3(np.array([0.05, 0.0, 0.02])) @ row[ROW["R"]].reshape(3, 3)
backend.set_push_spring(row[ROW["x"]] + 0.003, turn)
counts["step with the spring"] = extra(backend.step, 10, 1010)
print(json.dumps(counts))
"""


def test_mujoco_steps_and_samples_make_no_array():
    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", COUNT], cwd=ROOT, env=env, capture_output=True, text=True, check=True, timeout=300
    ).stdout
    counts = json.loads(out.splitlines()[-1])
    assert counts == {"step": 0, "sample": 0, "step with the spring": 0}, f"new arrays made: {counts}"
