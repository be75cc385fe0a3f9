"""The compiled period loop (`Simulation.advance_periods`, issue #9) against the Python
one (`Simulation.advance` per period): the same state bit for bit, whatever happens
inside a run: element divisions, a scheduled jam, halved steps, the end time, a wrap."""

import numpy as np
import pytest

from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation
from tests.model.test_lockstep import same_state


def _both(params, periods: int, chunk: int):
    python, compiled = Simulation(params), Simulation(params)
    done = 0
    while done < periods and not python.finished:
        python.advance()
        done += 1
    done = 0
    while done < periods and not compiled.finished:
        done += compiled.advance_periods(min(chunk, periods - done))
    return python, compiled


@pytest.mark.parametrize("control", ["continuous", "sampled", "off"])
def test_divisions_and_the_end_time(control):
    # Case E grows its first element to L_max = 33 m at about 115 s: divisions inside
    params = load_parameter_file("E").replace(dt_s=0.01, control=control, end_time_s=130.0)
    python, compiled = _both(params, 13000, chunk=700)
    assert python.divisions == compiled.divisions >= 4
    assert python.stop_reason == compiled.stop_reason == "end_time"
    assert same_state(python, compiled)
    assert np.array_equal(python.stats, compiled.stats)


def test_a_scheduled_jam_mid_period_and_halved_steps():
    # a jam time that is not on a period boundary, and a tolerance that one correction
    # misses at dt but meets at dt/2 (failed steps redone as halves inside the loop)
    params = load_parameter_file("E").replace(
        dt_s=0.005, jam_tether=2, jam_time_s=1.2375, end_time_s=3.0,
        newton_max_iterations=1, newton_tolerance=4e-13)
    python, compiled = _both(params, 300, chunk=37)
    assert python.halvings == compiled.halvings > 0
    assert python.jammed[1] and compiled.jammed[1]
    assert same_state(python, compiled)


def test_a_wrap_stops_both_at_the_same_step():
    params = load_parameter_file("E").replace(dt_s=0.01, thrust_n=0.0, wrap_angle_deg=2.0,
                                              end_time_s=200.0)
    python, compiled = _both(params, 20000, chunk=1000)
    assert python.stop_reason == compiled.stop_reason == "wrap"
    assert python.t_s == compiled.t_s
    assert same_state(python, compiled)


def test_feedback_thrust_through_divisions_and_a_jam_mid_period():
    # the feedback thrust law, evaluated in compiled code at each period's start: first
    # elements of 30 m divide at 33 m (about 15 s), tether 2 jams inside a period, and a
    # faster desired spin makes the tethers lag, so that the law's PD terms act
    params = load_parameter_file("E").replace(
        thrust_law="feedback", dt_s=0.01, initial_length_m=30.0, jam_tether=2,
        jam_time_s=12.3456, end_time_s=20.0, desired_omega_deg_s=(1.141e-5, 0.0, 0.6))
    python, compiled = _both(params, 2000, chunk=170)
    assert python.divisions == compiled.divisions >= 3
    assert python.stop_reason == compiled.stop_reason == "end_time"
    assert same_state(python, compiled)
    assert python.last_thrust_n.tobytes() == compiled.last_thrust_n.tobytes()
    assert compiled.last_thrust_n[1] == 0.0 and (compiled.last_thrust_n[[0, 2, 3]] > 0).all()
