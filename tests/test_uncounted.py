"""The physics step's loop runs without numba's reference counts, and nothing else does by accident.

mj_advance is compiled with `_nrt=False` (sim/backends/mujoco_kernels.py says why). A compiled
function that it calls takes the caller's mode unless it states its own, and numba keeps one
machine code per signature for every caller: a function compiled uncounted that returns an array
to a caller that counts would have that caller release a reference it never got (a heap
corruption, seen in a five-line example). So every function the loop calls that is not inlined
states `_nrt=True`, and only the kernels in UNCOUNTED run uncounted (the loop, and the bench's
loops that time its pieces as it runs them). Both read off the code, with no compiling: the
functions a compiled function calls are the module globals its code names.
"""

from __future__ import annotations

import importlib
import pkgutil
import types

from numba.core.registry import CPUDispatcher

import blindgrasp.control
import blindgrasp.sim
from blindgrasp.app.tools import bench
from blindgrasp.sim.backends import mujoco_kernels

# the step's loop, and the bench's loops that time its pieces as it runs them
UNCOUNTED = {mujoco_kernels.mj_advance, bench._control_loop, bench._observer_steps, bench._force_steps}


def _codes(code: types.CodeType):
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _codes(const)


def callees(dispatcher: CPUDispatcher) -> list[CPUDispatcher]:
    """The compiled functions that a compiled function's code names (as globals or module.name)."""
    function = dispatcher.py_func
    names = {name for code in _codes(function.__code__) for name in code.co_names}
    found = []
    for name in names:
        value = function.__globals__.get(name)
        if isinstance(value, types.ModuleType):
            found += [v for n in names if isinstance(v := getattr(value, n, None), CPUDispatcher)]
        elif isinstance(value, CPUDispatcher):
            found.append(value)
    return found


def counts(dispatcher: CPUDispatcher) -> bool:
    """It states `_nrt=True`: compiled with reference counts, whoever calls it."""
    return dispatcher.targetoptions.get("_nrt") is True


def inlined(dispatcher: CPUDispatcher) -> bool:
    return dispatcher.targetoptions.get("inline") == "always"


def called_in_mode_of(kernel: CPUDispatcher) -> set[CPUDispatcher]:
    """The functions compiled in the kernel's mode unless they state their own: those it calls that
    are not inlined, directly or through inlined ones (an inlined function's code becomes the
    caller's)."""
    seen, todo, called = set(), [kernel], set()
    while todo:
        function = todo.pop()
        for callee in callees(function):
            if not inlined(callee):
                called.add(callee)
            elif callee not in seen:
                seen.add(callee)
                todo.append(callee)
    return called - {kernel}


def project_dispatchers() -> set[CPUDispatcher]:
    found = set()
    for package in (blindgrasp.control, blindgrasp.sim):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            found |= {v for v in vars(module).values() if isinstance(v, CPUDispatcher)}
    return found | {v for v in vars(bench).values() if isinstance(v, CPUDispatcher)}


def test_only_the_named_kernels_run_uncounted():
    uncounted = {d for d in project_dispatchers() if d.targetoptions.get("_nrt") is False}
    assert {d.py_func.__qualname__ for d in uncounted} == {d.py_func.__qualname__ for d in UNCOUNTED}


def test_each_function_an_uncounted_kernel_calls_states_that_it_counts():
    for kernel in UNCOUNTED:
        called = called_in_mode_of(kernel)
        inheriting = sorted(f"{d.py_func.__module__}.{d.py_func.__qualname__}" for d in called if not counts(d))
        assert not inheriting, f"{kernel.py_func.__qualname__} calls these without `_nrt=True`: {inheriting}"


def test_the_walk_sees_calls_through_inlined_functions():
    from blindgrasp.control import law, observer

    called = called_in_mode_of(mujoco_kernels.mj_advance)
    # mj_advance -> observe -> observer_step (inlined) -> solve_rows_into; -> control_at ->
    # control_into (inlined) -> evaluate_into
    assert observer.solve_rows_into in called
    assert law.evaluate_into in called
    assert observer.observer_step not in called  # inlined: its code is mj_advance's
