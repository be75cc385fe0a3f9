"""The integrator's held records bound in one structref (`esail_ros.integrator.held`):
a run through them equals a run through the integrator's plain entries bit for bit,
across divisions, a jam and fork/adopt, because the bound records share the arrays
that the Simulation keeps (a copy would leave its Newton memory stale)."""

import numpy as np
import pytest

from esail_ros import simulation as simulation_module
from esail_ros.integrator import gauss
from esail_ros.integrator.held import HeldBinder, HeldRecords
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
def test_a_run_through_the_held_records_equals_the_plain_entries(case, monkeypatch):
    overrides, periods, jam_period, fork_every = CASES[case]
    params = load_parameter_file("E").replace(**overrides)
    held_run = _run(params, periods, jam_period, fork_every)
    assert held_run.divisions > 0 or case == "adaptive"
    with monkeypatch.context() as m:
        m.setattr(simulation_module, "_held", lambda *records: records)
        m.setattr(simulation_module, "advance_interval_held",
                  lambda held, state, controls, t0, t1, stats: gauss.advance_interval(
                      held[0], state, controls, t0, t1, held[1], held[2], stats))
        m.setattr(simulation_module, "advance_steps_held",
                  lambda held, state, controls, t, dt, n, stats: gauss.advance_steps(
                      held[0], state, controls, t, dt, n, held[1], held[2], stats))
        plain_run = _run(params, periods, jam_period, fork_every)
    assert held_run.t_s == plain_run.t_s > 0.0
    assert same_state(held_run, plain_run)
    assert int(held_run.stats["steps"][0]) > 0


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
