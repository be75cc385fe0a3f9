"""The simulator node's lockstep logic without ROS: command matching, and the period
integrated ahead on predicted commands, which must change nothing but the wall time."""

import numpy as np
import pytest

from esail_ros.control.laws import SampledPD, sampled_commands
from esail_ros.integrator.block_solve import Factorization
from esail_ros.lockstep import MISSES_BEFORE_BACKOFF, Pacer, SpeculativeStepper, TickCommands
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
    """Every evolving attribute equal, bit for bit (the state's every array too)."""
    for name in Simulation.EVOLVING:
        x, y = getattr(a, name), getattr(b, name)
        if name == "state":
            fields = ("hub", "x", "v", "p", "pdot", "node_start", "node_count",
                      "p1_initial", "Ua", "Uh")
            if x.t_s != y.t_s or any(getattr(x, f).tobytes() != getattr(y, f).tobytes()
                                     for f in fields):
                return False
        elif isinstance(x, np.ndarray):
            if x.shape != y.shape or x.tobytes() != y.tobytes():
                return False
        elif name == "_memory":  # Newton's memory: factorization, predictor, ages
            leaves = lambda mem: [leaf for value in mem for leaf in (  # noqa: E731
                value if isinstance(value, Factorization) else (value,))]
            if any(p.shape != q.shape or p.tobytes() != q.tobytes()
                   for p, q in zip(leaves(x), leaves(y), strict=True)):
                return False
        elif x != y:
            return False
    return True


def run_pair(params, predict_error=0.0, jam_at=None, periods=PERIODS):
    """A plain simulation and one advanced through the stepper, same real commands."""
    law = SampledPD(params)
    plain = Simulation(params, control="external")
    ahead = Simulation(params, control="external")

    def predict():
        torque, thrust = controller_answer(params, law, ahead)
        return torque + predict_error, thrust

    stepper = SpeculativeStepper(ahead, predict)
    try:
        for k in range(periods):
            if plain.finished:
                break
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


def test_divisions_a_scheduled_jam_mid_period_and_the_end_time_ahead(params):
    # short standard elements: the first element divides within a few periods; tether 2
    # jams in the middle of a period; the case ends after 26 periods
    eventful = params.replace(standard_element_length_m=6.1, jam_tether=2, jam_time_s=0.525,
                              end_time_s=1.3)
    plain, ahead, stepper = run_pair(eventful, periods=40)
    assert plain.divisions >= 1 and plain.jammed.tolist() == [False, True, False, False]
    assert plain.stop_reason == "end_time" and plain.t_s == pytest.approx(1.3)
    assert stepper.hits == 26 and stepper.misses == 0


def test_a_failing_worker_is_counted_and_the_period_redone(params):
    sim = Simulation(params, control="external")
    plain = Simulation(params, control="external")
    calls = {"n": 0}

    def predict():
        calls["n"] += 1
        if calls["n"] == 2:  # the fork of the second period gets a bad thrust vector
            return np.zeros(3), np.zeros(7)
        return np.zeros(3), np.full(4, params.thrust_n)

    stepper = SpeculativeStepper(sim, predict)
    try:
        for _ in range(3):
            stepper.start_ahead()
            stepper.advance(np.zeros(3), np.full(4, params.thrust_n))
            plain.advance(torque_body_nm=np.zeros(3), thrust_n=np.full(4, params.thrust_n))
    finally:
        stepper.close()
    assert stepper.worker_errors == 1 and stepper.hits == 2 and stepper.misses == 1
    assert "Error" in stepper.last_worker_error  # e.g. ValueError: shapes
    assert same_state(plain, sim)


def test_a_minus_zero_is_not_a_zero():
    # the comparison is bitwise: -0.0 predicted, +0.0 received is a miss
    from esail_ros.lockstep import _same_bits

    assert _same_bits(np.array([0.0, 1.0]), [0.0, 1.0])
    assert not _same_bits(np.array([-0.0, 1.0]), [0.0, 1.0])
    assert not _same_bits(np.array([0.0, 1.0]), [0.0, 1.0, 2.0])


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
    before = sim.fork()  # a copy of every evolving attribute, to compare with
    fork = sim.fork()
    for _ in range(3):
        fork.advance()
    fork.jam(2)
    assert same_state(sim, before)
    assert sim.t_s == t0 and np.array_equal(sim.state.x, x0)
    assert np.array_equal(sim.state.hub, hub0) and not sim.jammed.any()
    sim.adopt(fork)
    assert sim.t_s == fork.t_s and sim.jammed[2]
    with pytest.raises(ValueError, match="fork"):
        sim.adopt(Simulation(params.replace(dt_s=0.01), control="external"))


def test_a_fork_after_adopt_reuses_the_replaced_memory_and_equals_a_copy(params):
    """The fork writes Newton's memory into the one `adopt` replaced (one of two objects
    from then on): its values are those of a fresh copy, bit for bit, and advancing the
    fork leaves the original's memory as it was; after a division (another node count)
    the replaced memory does not fit and the fork gets a new one."""
    from esail_ros.integrator.gauss import copy_memory

    sim = Simulation(params, control="external")
    sim.advance()
    first = sim.fork()
    first.advance()
    replaced = sim._memory
    sim.adopt(first)
    fork = sim.fork()
    assert fork._memory is replaced
    fresh = Simulation(params, control="external")
    fresh._memory = copy_memory(sim._memory)
    for name in Simulation.EVOLVING:
        setattr(fresh, name, getattr(fork, name) if name != "_memory" else fresh._memory)
    assert same_state(fork, fresh)
    before = copy_memory(sim._memory)
    fork.advance()
    twin = Simulation(params, control="external")
    for name in Simulation.EVOLVING:
        setattr(twin, name, getattr(sim, name))
    twin._memory = before
    assert same_state(sim, twin)  # the original's memory untouched by the fork's period
    # through the first division: the replaced memory is of the old layout
    nodes = sim.state.x.shape[0]
    while sim.state.x.shape[0] == nodes and not sim.finished:
        ahead = sim.fork()
        ahead.advance()
        old = sim._memory
        sim.adopt(ahead)
    assert sim.state.x.shape[0] != nodes
    assert sim._spare_memory is old and old.Ua_prev.shape != sim._memory.Ua_prev.shape
    after = sim.fork()
    assert after._memory is not old
    assert after._memory.Ua_prev.shape == sim._memory.Ua_prev.shape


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


def test_command_watchdog_in_lockstep_and_free_run():
    from esail_ros.lockstep import CommandWatchdog

    w = CommandWatchdog(timeout_s=2.0, lockstep=True, now_s=100.0)
    w.state_sent(100.0)
    # no controller yet: reported once, never a timeout (nothing to hold)
    assert w.check(101.9) is None
    assert w.check(102.5) == ("no_controller", 2.5)
    assert w.check(110.0) is None and not w.timed_out
    # commands flow; lockstep times out from the last state sent, not the last command
    w.command_received(110.0)
    w.state_sent(110.1)
    assert w.check(112.0) is None
    kind, waited = w.check(112.2)
    assert kind == "timed_out" and waited == pytest.approx(2.1) and w.timed_out
    assert w.check(120.0) is None  # reported once
    w.resumed()
    w.rearm(130.0)  # e.g. unpaused: the paused time does not count
    assert w.check(131.0) is None and w.last_command_age_s(131.0) == pytest.approx(1.0)

    free = CommandWatchdog(timeout_s=1.0, lockstep=False, now_s=0.0)
    assert free.check(5.0) is None  # free run reports no missing controller
    free.command_received(5.0)
    free.state_sent(5.9)  # states do not reset a free-run timeout
    assert free.check(6.05) == ("timed_out", pytest.approx(1.05))


def test_rate_schedule_picks_ticks_without_drift():
    from esail_ros.lockstep import RateSchedule

    tick = 0.01
    ticks = [round(k * tick, 10) for k in range(1001)]  # 10 s of 0.01 s ticks
    at_20hz = RateSchedule(20.0, tick)
    due = [t for t in ticks if at_20hz.due(t)]
    assert len(due) == 201 and due[:3] == [0.0, 0.05, 0.1] and due[-1] == 10.0
    assert all(t == pytest.approx(0.05 * k) for k, t in enumerate(due))  # no drift
    every = RateSchedule(0.0, tick)
    assert all(every.due(t) for t in ticks[:50])
    forced = RateSchedule(20.0, tick)
    assert forced.due(0.0) and not forced.due(0.01) and forced.due(0.02, force=True)
    # a forced publication does not shift the schedule: 0.05 s is still due, then 0.1 s
    assert forced.due(0.05) and not forced.due(0.07) and forced.due(0.1)


def test_pacer_holds_ticks_to_the_factor_and_never_races_to_catch_up():
    pacer = Pacer(2.0, 0.01)  # 2x real time, 0.01-s ticks: a tick every 5 ms of wall
    assert pacer.wait_s(100.0, 0.0) == 0.0  # the first tick anchors the schedule
    # sim 0.01 s is due at wall 100.005 s: early ticks wait the difference
    assert pacer.wait_s(100.001, 0.01) == pytest.approx(0.004)
    assert pacer.wait_s(100.005, 0.01) == 0.0
    assert pacer.wait_s(100.006, 0.02) == pytest.approx(0.004)
    # late by less than a tick: no wait, the schedule kept (the next waits less)
    assert pacer.wait_s(100.017, 0.03) == 0.0  # due at 100.015
    assert pacer.wait_s(100.017, 0.04) == pytest.approx(0.003)  # due at 100.020
    # after a pause of 5 s: re-anchored, the next tick one period later, not at once
    assert pacer.wait_s(105.0, 0.05) == 0.0
    assert pacer.wait_s(105.0, 0.06) == pytest.approx(0.005)
    # 0: as fast as it computes
    assert Pacer(0.0, 0.01).wait_s(1.0, 5.0) == 0.0
