"""The integrator's held records bound in one structref (`esail_ros.integrator.held`):
a run through the binder's kept bindings equals a run that binds the records anew at
every call, bit for bit, across divisions, a jam and fork/adopt, because the bound
records share the arrays that the Simulation keeps (a copy would leave its Newton
memory stale). And every caller takes the one compiled overload of each entry."""

import numpy as np
import pytest

from esail_ros import simulation as simulation_module
from esail_ros.integrator import gauss, sampling
from esail_ros.integrator.held import HeldBinder, HeldRecords, bind
from esail_ros.integrator.sampling import allocate_output_series
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

from .test_lockstep import same_state


def _run(params, periods, jam_period=None, fork_every=0):
    """`periods` control periods of `params`; a jam of tether 1 at `jam_period`; every
    `fork_every`-th period integrated on a fork that is then adopted."""
    sim = Simulation(params)
    torque, thrust = np.zeros(3), np.full(params.tether_count, params.thrust_n)
    for k in range(periods):
        if sim.finished:
            break
        if k == jam_period:
            sim.jam(0)
        if fork_every and k % fork_every == 0:
            fork = sim.fork()
            fork.advance(torque, thrust)
            sim.adopt(fork)
        else:
            sim.advance(torque, thrust)
    return sim


CASES = {
    # adaptive steps (advance_interval), a jam, forks adopted every third period
    "adaptive": (dict(end_time_s=2.0), 200, 100, 3),
    # fixed steps (advance_steps) through three divisions of every tether: 10 m + 0.2 m/s
    # passes 1.65 x 20 m at 115 s; with a short element, sooner
    "fixed_divisions": (dict(step_control="fixed", dt_s=0.01, end_time_s=40.0,
                             standard_element_length_m=5.0), 4000, 2000, 7),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_run_through_kept_bindings_equals_one_bound_anew_at_every_call(case, monkeypatch):
    overrides, periods, jam_period, fork_every = CASES[case]
    params = load_parameter_file("E").replace(**overrides)
    kept_run = _run(params, periods, jam_period, fork_every)
    assert kept_run.divisions > 0 or case == "adaptive"
    with monkeypatch.context() as m:
        m.setattr(simulation_module, "_held", bind)
        fresh_run = _run(params, periods, jam_period, fork_every)
    assert kept_run.t_s == fresh_run.t_s > 0.0
    assert same_state(kept_run, fresh_run)
    assert int(kept_run.stats["steps"][0]) > 0


def _signatures(dispatcher) -> set:
    """The signatures of `dispatcher` compiled in this process or in numba's on-disk
    cache (its index: a function loaded from the cache registers no overload of its
    callees here)."""
    return set(dispatcher.signatures) | {key[0] for key in
                                         dispatcher._cache._cache_file._load_index()}


def test_every_caller_takes_the_one_overload_of_each_entry():
    # the period loop, a period from Python, fixed and adaptive steps, a fork (and the
    # session's warm-up, tests/conftest.py, before): one set of argument types, so each
    # entry compiles once (twice cost minutes of a cold start)
    for overrides in ({}, dict(step_control="fixed", dt_s=0.01)):
        sim = Simulation(load_parameter_file("E").replace(end_time_s=1.0, **overrides))
        sim.advance_periods(3)
        sim.advance(np.zeros(3), np.full(sim.params.tether_count, sim.params.thrust_n))
        sim.sample_outputs(allocate_output_series(1, sim.params.tether_count, every=1))
        fork = sim.fork()
        fork.advance()
    for entry in (gauss.advance_steps, gauss.advance_interval, gauss.advance_periods,
                  sampling.sample_outputs):
        assert len(_signatures(entry)) == 1, (entry.__name__, _signatures(entry))


def test_the_binder_binds_each_triple_once():
    sim = Simulation(load_parameter_file("E").replace(end_time_s=0.1))
    binder = HeldBinder()
    held = binder(sim.setup, sim._memory, sim._work)
    assert isinstance(held, HeldRecords)
    assert binder(sim.setup, sim._memory, sim._work) is held
    fork = sim.fork()  # its own memory and work: a binding of its own
    held_fork = binder(fork.setup, fork._memory, fork._work)
    assert held_fork is not held
    assert binder(sim.setup, sim._memory, sim._work) is held
    for _ in range(HeldBinder.KEPT):  # the oldest bindings make room
        other = sim.fork()
        binder(other.setup, other._memory, other._work)
    assert binder(sim.setup, sim._memory, sim._work) is not held
