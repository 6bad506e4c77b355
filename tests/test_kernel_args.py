"""The compiled kernels take named groups of arguments (sim/backends/kernel_args.py), not long
positional lists in which a reorder passes an array of the same type silently."""

import inspect

import numpy as np
import pytest
from numba.core.errors import TypingError

from blindgrasp.sim.backends import mujoco_kernels, paper_kernels
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.backends.paper import PaperBackend

# What the backends (and the bench) call from Python.
ENTRY_POINTS = {
    mujoco_kernels: ("contact_law", "control", "mj_advance", "mj_sample", "mj_record"),
    paper_kernels: ("control", "paper_advance", "paper_sample", "paper_record"),
}
MAX_PARAMETERS = 11


@pytest.mark.parametrize("module, name", [(module, name) for module, names in ENTRY_POINTS.items() for name in names])
def test_every_kernel_entry_point_takes_a_few_named_groups(module, name):
    parameters = inspect.signature(getattr(module, name).py_func).parameters
    assert len(parameters) <= MAX_PARAMETERS, f"{module.__name__}.{name} takes {len(parameters)}: {list(parameters)}"


def test_mujoco_kernels_refuse_two_groups_swapped():
    """Law and Physics both hold float arrays (radii first in each): passed in each other's place
    the kernel does not type, instead of stepping with the wrong numbers."""
    backend = MujocoBackend()
    g = backend.kernel_groups()
    before = backend.get_state()
    with pytest.raises(TypingError):
        mujoco_kernels.mj_advance(1, 1, g.mj, g.contacts, g.hand, g.physics, g.out, g.law, g.push, g.observer)
    with pytest.raises(TypingError):
        mujoco_kernels.mj_sample(
            np.empty_like(backend.sample_row()), g.mj, g.contacts, g.hand, g.law, g.out, g.physics, g.observer, g.push
        )
    assert np.array_equal(backend.get_state(), before)  # nothing stepped
    # Given in order they run (the same call the backend makes).
    assert mujoco_kernels.mj_advance(1, 1, g.mj, g.contacts, g.hand, g.law, g.out, g.physics, g.push, g.observer) == 0
    assert backend.steps == 1


def test_paper_kernels_refuse_two_groups_swapped():
    backend = PaperBackend()
    law, physics = backend._law(), backend._physics
    before = backend.get_state()
    with pytest.raises(TypingError):
        paper_kernels.paper_advance(
            1,
            1,
            backend.dt,
            backend.state,
            backend._chain,
            physics,
            backend._out,
            law,
            backend._push,
            backend._observing,
        )
    assert np.array_equal(backend.get_state(), before)
