"""The compiled kernels take named groups of arguments (sim/backends/kernel_args.py), not long
positional lists in which a reorder passes an array of the same type silently."""

import inspect

import numpy as np
import pytest
from numba.core.errors import TypingError

from blindgrasp.sim.backends import mujoco_kernels, paper_kernels
from blindgrasp.sim.backends.kernel_args import in_roles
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
    the kernel does not type, instead of stepping with the wrong numbers, and the error names the
    role (kernel_args.in_roles: refused at the kernel's first line, before any callee is compiled)."""
    backend = MujocoBackend()
    g = backend.kernel_groups()
    before = backend.get_state()
    with pytest.raises(TypingError, match="`law` must be a Law"):
        mujoco_kernels.mj_advance(1, 1, g.mj, g.contacts, g.hand, g.physics, g.out, g.law, g.push, g.observer)
    with pytest.raises(TypingError, match="`push` must be a Push"):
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
    with pytest.raises(TypingError, match="`law` must be a Law"):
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


def test_in_roles_refuses_a_group_out_of_place_in_python_too():
    """The kernels' py_func (and any Python caller) get the same check as a TypeError."""
    g = MujocoBackend().kernel_groups()
    assert in_roles("law physics", g.law, g.physics) == (g.law, g.physics)
    with pytest.raises(TypeError, match="`law` must be a Law, not a Physics"):
        in_roles("law physics", g.physics, g.law)
