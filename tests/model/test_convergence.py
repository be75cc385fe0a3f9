"""Step-size convergence: halving Δt divides the error by 2^(2s) (order 2s)."""

import numpy as np
import pytest

from esail_ros.model.parameters import ModelParameters
from esail_ros.simulation import Simulation


def _final_tip(params, dt):
    sim = Simulation(params.replace(dt_s=dt))
    for _ in range(int(round(params.end_time_s / params.control_period_s))):
        sim.advance()
    st = sim.state
    return np.concatenate([st.x[st.nodes_of(j)][-1] for j in range(st.tether_count)])


@pytest.mark.parametrize("stages,order", [(1, 2), (2, 4)])
def test_order_of_gauss_legendre(stages, order):
    # smooth case: one element, reel-out on, no control, thrust on; RU axial mode 4.5 rad/s.
    # The finest error (s = 2, dt 0.02 s) is about 1e-13 m: Newton must converge well
    # below it, or its stopping error (up to e_max over the stiffness, and depending on
    # the age of the reused Jacobian) hides the order.
    params = ModelParameters(stages=stages, deploy_speed_m_s=0.2, thrust_n=0.005,
                             multiple_elements=False, control="off", sun_gravity=False,
                             control_period_s=0.16, end_time_s=3.2, newton_tolerance=1e-14)
    dts = [0.08, 0.04, 0.02]
    ref = _final_tip(params, 0.0025)
    errors = [np.abs(_final_tip(params, dt) - ref).max() for dt in dts]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > order - 0.4), (errors, rates)
    assert np.all(rates < order + 0.6), (errors, rates)
