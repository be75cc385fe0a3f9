"""The simulator node's lockstep logic without ROS: command matching, and the period
integrated ahead on predicted commands, which must change nothing but the wall time."""

import numpy as np
import pytest

from esail_ros.control.laws import SampledPD, sampled_commands
from esail_ros.lockstep import MISSES_BEFORE_BACKOFF, SpeculativeStepper, TickCommands
from esail_ros.model.outputs import hub_quaternion_xyzw
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

PERIODS = 30


@pytest.fixture(scope="module")
def params():
    # Case E with a coarse step: deployment, thrust and the sampled law all act
    return load_parameter_file("E").replace(dt_s=0.005, control_period_s=0.05)


def controller_answer(params, law, sim):
    """What the controller node computes for the state of `sim` (same function)."""
    st = sim.state
    return sampled_commands(law, params, sim.t_s, hub_quaternion_xyzw(st), st.hub[9:12],
                            st.hub[0:3], sim.jammed)


def same_state(a: Simulation, b: Simulation) -> bool:
    return (a.t_s == b.t_s and np.array_equal(a.state.hub, b.state.hub)
            and np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.v, b.state.v)
            and np.array_equal(a.state.p, b.state.p)
            and np.array_equal(a.jammed, b.jammed)
            and np.array_equal(a.last_thrust_n, b.last_thrust_n))


def run_pair(params, predict_error=0.0, jam_at=None):
    """A plain simulation and one advanced through the stepper, same real commands."""
    law = SampledPD(params)
    plain = Simulation(params, control="external")
    ahead = Simulation(params, control="external")

    def predict():
        torque, thrust = controller_answer(params, law, ahead)
        return torque + predict_error, thrust

    stepper = SpeculativeStepper(ahead, predict)
    try:
        for k in range(PERIODS):
            stepper.start_ahead()
            if k == jam_at:  # a jam arrives while the period is integrated ahead
                stepper.invalidate()
                ahead.jam(0)
                plain.jam(0)
            torque, thrust = controller_answer(params, law, plain)
            plain.advance(torque_body_nm=torque, thrust_n=thrust)
            stepper.advance(torque, thrust)
            assert same_state(plain, ahead), f"differs after period {k + 1}"
    finally:
        stepper.close()
    return plain, ahead, stepper


def test_right_predictions_are_adopted_and_change_nothing(params):
    plain, ahead, stepper = run_pair(params)
    assert stepper.hits == PERIODS and stepper.misses == 0
    assert plain.snapshot().deployed_length_m[0] > params.initial_length_m  # it deployed
    assert np.array_equal(plain.stats, ahead.stats)


def test_wrong_predictions_are_redone_with_the_real_commands(params):
    _, _, stepper = run_pair(params, predict_error=1e-12)
    assert stepper.hits == 0
    # after MISSES_BEFORE_BACKOFF misses in a row it stops predicting for a while
    assert stepper.misses == MISSES_BEFORE_BACKOFF


def test_a_jam_during_the_period_ahead_discards_it(params):
    plain, _, stepper = run_pair(params, jam_at=10)
    assert stepper.misses == 1 and stepper.hits == PERIODS - 1
    assert plain.jammed[0] and plain.state.pdot[0] == 0.0


def test_fork_leaves_the_original_untouched(params):
    sim = Simulation(params, control="external")
    x0, hub0, t0 = sim.state.x.copy(), sim.state.hub.copy(), sim.t_s
    fork = sim.fork()
    for _ in range(3):
        fork.advance()
    fork.jam(2)
    assert sim.t_s == t0 and np.array_equal(sim.state.x, x0)
    assert np.array_equal(sim.state.hub, hub0) and not sim.jammed.any()
    sim.adopt(fork)
    assert sim.t_s == fork.t_s and sim.jammed[2]
    with pytest.raises(ValueError, match="fork"):
        sim.adopt(Simulation(params.replace(dt_s=0.01), control="external"))


def test_tick_commands_match_by_stamp():
    cmds = TickCommands()
    cmds.new_tick(10_000_000)
    torque, thrust = np.array([1.0, 2.0, 3.0]), np.full(4, 0.005)
    # an answer to the previous tick is kept as "latest" but does not complete this one
    assert not cmds.offer("torque", 0, torque)
    assert not cmds.complete and cmds.latest()[0] is torque
    assert cmds.offer("torque", 10_000_000, torque)
    assert not cmds.complete
    assert cmds.offer("thrust", 10_000_000, thrust)
    assert cmds.complete
    got = cmds.take()
    assert got[0] is torque and got[1] is thrust and not cmds.complete
    with pytest.raises(RuntimeError):
        cmds.take()
    # a new tick forgets a half-complete pair
    cmds.offer("torque", 10_000_000, torque)
    cmds.new_tick(20_000_000)
    cmds.offer("thrust", 20_000_000, thrust)
    assert not cmds.complete
    with pytest.raises(ValueError):
        cmds.offer("force", 20_000_000, thrust)
