"""The residual check of fixed steps (issue #9, docs/model.md §7): an iteration whose
residual, predicted from the last measured contraction, lies below
`gauss.RESIDUAL_CHECK_MARGIN` of the tolerance is accepted without evaluating it. Such
an iterate must meet the tolerance (the check it skipped would have passed), and the
prediction must follow the model it states (κ scaled by the Jacobian's age)."""

from __future__ import annotations

import numpy as np
import pytest

from esail_ros.integrator import gauss
from esail_ros.model.kernels import Controls, assemble
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation


def test_the_prediction_scales_the_measured_contraction_with_the_jacobian_age():
    memory = gauss.allocate_memory(2, 6, 1, 20)
    memory.jacobian_age[0] = 5
    assert gauss._predicted_residual(memory, 1e-9) == np.inf  # none measured yet
    memory.residual_contraction[:] = (1e-3, 3.0)  # κ = 1e-3 measured at age 3
    # a Jacobian 4 steps old (age 5) against 2 then: twice the contraction
    assert gauss._predicted_residual(memory, 1e-9) == pytest.approx(2e-12, rel=1e-12)
    memory.jacobian_age[0] = 1  # evaluated in this step: Newton's own contraction
    assert gauss._predicted_residual(memory, 1e-9) == np.inf


@pytest.mark.timeout(300)
@pytest.mark.parametrize("dt_s, start_s, periods", [(0.01, 150.0, 60), (0.0005, 20.0, 6)])
def test_an_iterate_accepted_without_its_check_meets_the_tolerance(dt_s, start_s, periods):
    # Case E with several elements a tether (1.75 Newton iterations a step at 0.01 s,
    # one at 0.0005 s): every step of a period solved on a fork of the simulation; where
    # a step skipped its residual check (counted in its stats), the residual at its
    # accepted stage values is evaluated here and must meet newton_tolerance
    params = load_parameter_file("E").replace(dt_s=dt_s)
    sim = Simulation(params)
    sim.advance_periods(int(round(start_s / params.control_period_s)))
    h = sim.dt_s
    per_period = int(round(params.control_period_s / h))
    tolerance = params.newton_tolerance
    skipped = 0
    worst = 0.0
    for _ in range(periods):
        fork = sim.fork()
        st = gauss.kernel_state(fork.state)
        controls = Controls(fork.last_thrust_n, fork.last_torque_body_nm)
        t = fork.t_s
        for _ in range(per_period):
            stats = gauss.new_stats()
            converged, iterations, rms = gauss._solve_stages(
                fork.setup, st, controls, t, h, fork._memory, fork._work, stats)
            assert converged
            if stats[0]["residual_checks_skipped"]:  # the check skipped
                # the residual reported is the predicted one, within the margin
                assert 0.0 < rms <= gauss.RESIDUAL_CHECK_MARGIN * tolerance
                skipped += 1
                work = fork._work.assembly
                assemble(fork.setup, st, controls, t, h, gauss.RESIDUAL_ONLY, work)
                rms_now = gauss._rms(work.res_a, work.res_h, st.node_start, st.node_count)
                worst = max(worst, rms_now / tolerance)
            gauss._commit(fork.setup, st, h, iterations, fork._memory, fork._work)
            t += h
        sim.advance_periods(1)  # the next period from the simulation's own state
    assert worst <= 1.0
    # most steps skip the check (measured over 750 s: 87 % at 0.01 s, 80 % at 0.0005 s)
    assert skipped >= periods * per_period // 2
