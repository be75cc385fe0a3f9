"""The output samples taken in compiled code (integrator/sampling.py, issue #9) against
`Simulation.snapshot()` at the same instants, and the chunked batch loop
(`batch.run_simulation`) against the loop it replaced: one snapshot() per output sample
from Python, one period at a time.

The reference runs are separate simulations advanced with `advance()`; the state is
the same bit for bit (tests/model/test_compiled_loop.py), so what is compared here is
the outputs and their bookkeeping: which instants, which commands, which period's
Newton statistics, the jams, the last sample and the node snapshots.
"""

from __future__ import annotations

import numpy as np
import pytest

from esail_ros.batch import SERIES, run_case
from esail_ros.integrator.sampling import SERIES_KEYS, allocate_output_series
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

RTOL = 1e-12


def _agree(key: str, got, want) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{key}: shape {got.shape} != {want.shape}"
    if want.dtype.kind in "biu":
        assert got.dtype.kind == want.dtype.kind and np.array_equal(got, want), key
    else:
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=0.0, err_msg=key)


def test_the_series_keys_are_the_result_keys():
    assert SERIES_KEYS == ("t", *SERIES)


#: name -> (case, parameter overrides, control periods, periods per advance_periods call)
SCENARIOS = {
    # continuous law, fixed steps, divisions inside the chunks (first elements of 30 m
    # divide at 33 m, about 15 s)
    "continuous_divisions": ("E", dict(dt_s=0.01, step_control="fixed", initial_length_m=30.0,
                                       end_time_s=20.0), 2000, 170),
    # sampled law, the feedback thrust law, a jam inside a period
    "sampled_feedback_jam": ("E", dict(dt_s=0.01, step_control="fixed", control="sampled",
                                       thrust_law="feedback", initial_length_m=30.0,
                                       jam_tether=2, jam_time_s=12.3456, end_time_s=20.0,
                                       desired_omega_deg_s=(1.141e-5, 0.0, 0.6)), 2000, 300),
    # adaptive steps (the cases' default), no control, an end time between output instants
    "adaptive_off_end": ("E", dict(control="off", initial_length_m=30.0,
                                   end_time_s=16.37), 2000, 250),
    # failed steps redone as halves by Python inside the compiled chunks, until one
    # fails (step_failed at 1.46 s)
    "halved_steps": ("E", dict(dt_s=0.005, step_control="fixed", jam_tether=2,
                               jam_time_s=1.2375, end_time_s=3.0, newton_max_iterations=1,
                               newton_tolerance=4e-13), 600, 37),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_samples_equal_snapshot(name):
    case, overrides, periods, chunk = SCENARIOS[name]
    params = load_parameter_file(case).replace(**overrides)
    every = 7  # output instants that fall neither on the chunks nor on the events
    compiled, python = Simulation(params), Simulation(params)
    rows = allocate_output_series(5, params.tether_count, every=every, phase=0)
    got = {key: [] for key in SERIES_KEYS}
    done = 0
    while done < periods and not compiled.finished:
        done += compiled.advance_periods(min(chunk, periods - done), rows)
        n = int(rows.rows[0])
        for key in SERIES_KEYS:
            got[key].extend(getattr(rows, key)[:n].copy())
        rows.rows[0] = 0
    want = []
    for _ in range(periods):
        if python.finished:
            break
        python.advance()
        if (python.period_index % every == 0
                and python.stop_reason in (None, "end_time")):
            want.append(python.snapshot())
    assert python.t_s == compiled.t_s and python.stop_reason == compiled.stop_reason
    if name == "continuous_divisions":
        assert compiled.divisions >= 3
    if name == "halved_steps":
        assert compiled.halvings > 0
    assert len(got["t"]) == len(want) > 10
    _agree("t", got["t"], [s.t_s for s in want])
    for key, attr in SERIES.items():
        _agree(key, got[key], [getattr(s, attr) for s in want])


def _reference_run(params, duration_s):
    """The batch loop as it was before issue #9: one period at a time, a snapshot() at
    every output sample and at the last state, node snapshots at the output samples on
    a snapshot instant and at the last state."""
    sim = Simulation(params)
    out_every = max(1, round(params.output_interval_s / sim.control_period_s))
    snap_every = max(1, round(params.snapshot_interval_s / sim.control_period_s))
    n_periods = round(duration_s / sim.control_period_s)
    samples, snapshot_t = [sim.snapshot()], [sim.t_s]
    k = 0
    while k < n_periods and not sim.finished:
        sim.advance()
        k += 1
        if k % out_every == 0 or sim.finished or k == n_periods:
            samples.append(sim.snapshot())
            if k % snap_every == 0 or sim.finished or k == n_periods:
                snapshot_t.append(sim.t_s)
    return sim, samples, snapshot_t


@pytest.mark.parametrize("overrides", [
    # output and snapshot intervals that are not multiples of each other, an end time
    # between output instants, divisions
    dict(dt_s=0.01, step_control="fixed", initial_length_m=30.0, output_interval_s=0.07,
         snapshot_interval_s=0.5, end_time_s=17.005),
    # a wrap inside a period (adaptive steps)
    dict(thrust_n=0.0, wrap_angle_deg=0.5, output_interval_s=0.03, snapshot_interval_s=1.0,
         end_time_s=60.0),
], ids=["intervals", "wrap"])
def test_batch_loop_equals_the_per_sample_loop(overrides):
    params = load_parameter_file("E").replace(**overrides)
    result = run_case(params, progress=False)
    sim, samples, snapshot_t = _reference_run(params, params.end_time_s)
    arrays = result.arrays
    assert result.summary["stop_reason"] == (sim.stop_reason or "end_time")
    if "wrap_angle_deg" in overrides:
        assert sim.stop_reason == "wrap"
    _agree("t", arrays["t"], [s.t_s for s in samples])
    for key, attr in SERIES.items():
        _agree(key, arrays[key], [getattr(s, attr) for s in samples])
    _agree("snapshot_t", arrays["snapshot_t"], snapshot_t)
    assert arrays["t"][-1] == sim.t_s  # the last state sampled, exactly
