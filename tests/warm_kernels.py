"""The inner kernels that tests (and the controller node) call from Python, called once
each with the argument types those callers pass, so that the warm-up compiles them into
the on-disk cache (tests/conftest.py). Python arguments type differently from the ones
these kernels receive inside the compiled loop, so the warm-up's entry points leave them
uncompiled; each would otherwise compile in a test worker, on the suite's critical path
(measured in two cold suites: `gauss._solve_stages` and what it calls 110 and 143 s in
test_newton_increment.py; 27 signatures in all, 91 s when compiled here alone; tests/model
on 2 workers after the warm-up 159.5 s without this, 30.4 s with). The
values do not matter, only the types: tiny problems, no integration. Run as
`python -m tests.warm_kernels` (a warm-up child process)."""

from __future__ import annotations

import os

import numpy as np

from esail_ros.control.laws import feedback_thrust_law
from esail_ros.integrator import gauss
from esail_ros.integrator.events import first_transition, transition_and_strain_jump
from esail_ros.integrator.tableaux import gauss_legendre
from esail_ros.model.kernels import Controls, assemble, model_constants, system_energy_j
from esail_ros.model.parameters import load_parameter_file
from esail_ros.model.tether import initial_state
from esail_ros.simulation import Simulation
from tests.model.test_newton_increment import _converged
from tests.model.test_step_control import _one_element_step


def warm_step_kernels() -> None:
    """A step's parts as test_newton_increment.py and test_residual_check.py call them
    on a fork of Case E: `_solve_stages` (which compiles `assemble`, `factor`, `solve`
    and the rest at these types), the reference Newton, the increment size and
    `_commit`."""
    sim = Simulation(load_parameter_file("E").replace(step_control="adaptive",
                                                      dt_max_s=0.01))
    fork = sim.fork()
    st = gauss.kernel_state(fork.state)
    controls = Controls(fork.last_thrust_n, fork.last_torque_body_nm)
    h = 0.01
    converged, iterations, _ = gauss._solve_stages(
        fork.setup, st, controls, fork.t_s, h, fork._memory, fork._work, gauss.new_stats())
    work = fork._work.assembly
    assemble(fork.setup, st, controls, fork.t_s, h, gauss.RESIDUAL_ONLY, work)
    Ua, Uh = st.Ua.copy(), st.Uh.copy()
    _converged(fork, h)
    gauss._increment_size(fork.setup.tableau.A, fork.setup.tableau.A2, Ua - st.Ua,
                          Uh - st.Uh, st.p, st.node_start, st.node_count,
                          fork.setup.step_control, h)
    gauss._commit(fork.setup, st, h, iterations, fork._memory, fork._work)
    gauss._predicted_residual(gauss.allocate_memory(2, 6, 1, 20), 1e-9)


def warm_small_kernels() -> None:
    """The predictors, the event scan and guards, the wrap test, the energy and the
    feedback thrust law, as their tests (and the controller node) call them."""
    c = gauss_legendre(2).c
    Ua_last, Uh_last = np.zeros((2, 4, 3)), np.zeros((2, 9))
    Ua, Uh = np.zeros_like(Ua_last), np.zeros_like(Uh_last)
    gauss._extrapolate_stages(c, 0.5, Ua_last, Uh_last, Ua, Uh)
    gauss._blend_predictor(c, Ua_last, Uh_last, Ua_last.copy(), Uh_last.copy(), Ua, Uh)
    x0, v0, p0, x1, v1, p1 = _one_element_step(9.995, 2.0)
    start, count = np.array([0]), np.array([2])
    first_transition(x0, v0, p0, x1, v1, p1, start, count, 0.01, 0.02, 300.0, 6e-6, 1e-6,
                     1e-6)
    transition_and_strain_jump(x0, v0, p0, x1, v1, p1, start, count, 0.01, 0.02, 300.0,
                               6e-6, 1e-6, 1e-6)
    gauss._strain_jump_exceeded(x0, p0, x1, p1, start, count, 0.1)
    params = load_parameter_file("E")
    model = model_constants(params)
    gauss.libration_exceeds(model, np.zeros(12), np.zeros((2, 3)),
                            np.array([0], dtype=np.int64), np.array([2], dtype=np.int64))
    st = initial_state(params)
    system_energy_j(model, st.hub, st.x, st.v, st.p, st.pdot, st.node_start, st.node_count,
                    st.p1_initial)
    z = np.zeros(params.tether_count)
    feedback_thrust_law(params).thrust_n(z, z, z, z, 0.0, np.zeros(params.tether_count,
                                                                   dtype=bool))


if __name__ == "__main__":
    # below the warm-up's other two processes (the period loop waits for them, not for
    # this one): a CFS weight of about half theirs
    os.nice(3)
    warm_step_kernels()
    warm_small_kernels()
