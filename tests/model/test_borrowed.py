"""The rule that makes `kernels.borrowed` safe: no borrowed array leaves a kernel.

`borrowed` gives the compiled entry points (advance_steps, advance_interval,
advance_periods) their records' arrays without a meminfo (no reference counting). Such an
array is only valid while the caller's own arrays live; if compiled code returned one
(or a view of one), numba would box it as an ndarray that neither owns its data nor
keeps an owner alive (`base` None, `owndata` False): a dangling pointer once the
original goes. (An argument returned unchanged is boxed as the original object, which
is safe.) These tests check, from Python, every array the entry points return and every
array a Simulation and a batch result hold after runs through each code path: each owns
its memory or is a view whose base chain ends at an owner.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from esail_ros.batch import run_case
from esail_ros.integrator.gauss import (
    Controls,
    advance_interval,
    advance_periods,
    advance_steps,
    kernel_state,
    new_stats,
)
from esail_ros.integrator.held import bind
from esail_ros.integrator.sampling import allocate_output_series
from esail_ros.model.kernels import BorrowedArray, borrowed
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation


def unowned_arrays(obj, path: str = "obj", seen: set | None = None) -> list[str]:
    """Paths of the ndarrays reachable from `obj` (attributes, tuples and named tuples,
    lists, dicts) whose memory nothing owns: neither the array nor the end of its base
    chain owns its data or holds an owner object."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return []
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        a = obj
        while isinstance(a.base, np.ndarray):
            a = a.base
        return [] if a.flags.owndata or a.base is not None else [path]
    found: list[str] = []
    if isinstance(obj, dict):
        for key, value in obj.items():
            found += unowned_arrays(value, f"{path}[{key!r}]", seen)
    elif isinstance(obj, (tuple, list)):
        names = getattr(obj, "_fields", None)
        for index, value in enumerate(obj):
            label = f".{names[index]}" if names else f"[{index}]"
            found += unowned_arrays(value, path + label, seen)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith(("esail_ros", "tests")):
        for key, value in vars(obj).items():
            found += unowned_arrays(value, f"{path}.{key}", seen)
    return found


@njit
def _return_borrowed_view(a):
    return borrowed(a)[1:]  # the mistake the rule forbids


@njit
def _return_borrowed_argument(a):
    return borrowed(a)  # boxed as the argument itself: safe


def test_a_returned_borrowed_view_is_detected():
    a = np.arange(5.0)
    leaked = _return_borrowed_view(a)
    assert not leaked.flags.owndata and leaked.base is None
    assert unowned_arrays({"leaked": leaked}) == ["obj['leaked']"]
    assert _return_borrowed_argument(a) is a
    assert unowned_arrays((a, a[1:], a.copy())) == []


def _entry_point_returns(params) -> list:
    """What each compiled entry point returns when called straight from Python."""
    sim = Simulation(params)
    st = sim.state
    controls = Controls(sim.last_thrust_n, np.zeros(3))
    held = bind(sim.setup, sim._memory, sim._work)
    returned = [advance_steps(held, kernel_state(st), controls, st.t_s, sim.dt_s, 3,
                              new_stats())]
    st.t_s += 3 * sim.dt_s
    periods = round(st.t_s / sim.control_period_s) + 1
    returned.append(advance_interval(held, kernel_state(st), controls, st.t_s,
                                     periods * sim.control_period_s, new_stats()))
    st.t_s = returned[-1][1]
    outputs = allocate_output_series(4, params.tether_count, every=1)
    returned.append(advance_periods(held, sim._plan, kernel_state(st),
                                    sim.last_thrust_n.copy(), sim.jammed, st.t_s, periods,
                                    3, sim.stats, new_stats(), outputs))
    returned.append(outputs)
    return returned


@pytest.mark.parametrize("control", ["continuous", "sampled", "off"])
def test_entry_points_return_owned_arrays(control):
    params = load_parameter_file("E").replace(dt_s=0.01, control=control,
                                              thrust_law="feedback")
    assert unowned_arrays(_entry_point_returns(params)) == []


@pytest.mark.parametrize(("case", "control", "fixed_dt"), [
    ("E", "continuous", 0.01), ("E", "sampled", None), ("J", None, None)])
def test_simulation_and_results_hold_owned_arrays(case, control, fixed_dt):
    # through the compiled loop, divisions, a jam (J), adaptive steps, forks
    changes = {"end_time_s": 40.0}
    if fixed_dt:
        changes["dt_s"] = fixed_dt
    if control:
        changes["control"] = control
    params = load_parameter_file(case).replace(**changes)
    sim = Simulation(params)
    outputs = allocate_output_series(50, params.tether_count, every=10)
    sim.advance_periods(2000, outputs)
    sim.advance()
    fork = sim.fork()
    fork.advance()
    sim.adopt(fork)
    snapshot = sim.snapshot()
    assert unowned_arrays({"sim": sim, "outputs": outputs, "snapshot": snapshot}) == []
    result = run_case(params, duration_s=20.0, progress=False)
    assert unowned_arrays({"arrays": result.arrays, "summary": result.summary}) == []


class _Pair(NamedTuple):
    a: np.ndarray
    b: np.ndarray


@njit
def _read_borrowed(pair, i):
    pair = borrowed(pair)
    row = pair.b[i]  # a view of a borrowed array
    return row[0] + pair.a[i]


@njit
def _copy_of_borrowed(a):
    return borrowed(a).copy()


def _compiled_body(llvm: str, name: str) -> str:
    """The LLVM IR of the compiled function `name` itself (not its Python wrapper, which
    counts the arrays it unboxes)."""
    bodies = [chunk.split("\n}\n")[0] for chunk in llvm.split("\ndefine ")[1:]]
    (body,) = [b for b in bodies if name in b.split("(")[0] and "cpython" not in
               b.split("(")[0] and "cfunc" not in b.split("(")[0]]
    return body


def test_borrowed_arrays_are_not_reference_counted():
    # BorrowedArray's data model has no meminfo: binding, viewing and dropping the arrays
    # of a borrowed record emits no NRT_incref/NRT_decref call (the reason it exists)
    pair = _Pair(np.arange(3.0), np.arange(12.0).reshape(3, 4))
    assert _read_borrowed(pair, 1) == 4.0 + 1.0
    (sig,) = _read_borrowed.signatures
    body = _compiled_body(_read_borrowed.inspect_llvm(sig), "_read_borrowed")
    assert "call void @NRT_incref" not in body and "call void @NRT_decref" not in body
    _return_borrowed_view(np.arange(5.0))
    view_type = _return_borrowed_view.nopython_signatures[0].return_type
    assert isinstance(view_type, BorrowedArray)


def test_what_is_allocated_from_a_borrowed_array_is_counted():
    # a copy is an ordinary array that holds its memory (typed borrowed, it would never
    # be freed, and a borrowed view of it would be a dangling pointer)
    a = np.arange(4.0)
    b = _copy_of_borrowed(a)
    assert np.array_equal(a, b) and b is not a and unowned_arrays({"b": b}) == []
    copy_type = _copy_of_borrowed.nopython_signatures[0].return_type
    assert not isinstance(copy_type, BorrowedArray)
