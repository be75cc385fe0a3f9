"""Stepping-loop behaviour: jams, failed steps, wrap, Newton statistics, batch files."""

import json

import numpy as np
import pytest

from esail_ros.batch import libration_at_lengths, run_case
from esail_ros.model.parameters import ModelParameters, load_parameter_file
from esail_ros.simulation import Simulation


def test_scheduled_jam_stops_the_reel_and_the_thrust():
    params = load_parameter_file("J").replace(jam_time_s=0.5, dt_s=0.001)
    sim = Simulation(params)
    for _ in range(50):
        sim.advance()
    before = sim.snapshot().deployed_length_m
    for _ in range(50):
        sim.advance()
    snap = sim.snapshot()
    assert snap.jammed.tolist() == [True, False, False, False]
    assert snap.thrust_n[0] == 0.0 and np.all(snap.thrust_n[1:] == params.thrust_n)
    assert snap.deployed_length_m[0] == pytest.approx(before[0], abs=1e-12)
    np.testing.assert_allclose(snap.deployed_length_m[1:] - before[1:], 0.1, rtol=1e-9)
    assert snap.reel_rate_mps[0] == 0.0


def test_jam_out_of_range_is_refused():
    sim = Simulation(ModelParameters(dt_s=0.001))
    with pytest.raises(ValueError, match="out of range"):
        sim.jam(4)


def test_unsolvable_step_stops_cleanly_with_its_reason():
    params = ModelParameters(newton_tolerance=1e-300, newton_max_iterations=2,
                             max_step_halvings=2, dt_s=0.001)
    sim = Simulation(params)
    x0 = sim.state.x.copy()
    sim.advance()
    assert sim.stop_reason == "step_failed"
    assert sim.t_s == 0.0
    np.testing.assert_array_equal(sim.state.x, x0)  # nothing half-written
    assert sim.halvings > 0


def test_wrap_stops_the_run():
    params = load_parameter_file("B").replace(wrap_angle_deg=0.001, dt_s=0.001)
    sim = Simulation(params)
    while not sim.finished and sim.t_s < 60:
        sim.advance()
    assert sim.stop_reason == "wrap"
    assert np.degrees(np.abs(sim.snapshot().libration_in_plane_rad).max()) > 0.001


def test_newton_statistics_meet_tolerance():
    params = load_parameter_file("E")
    sim = Simulation(params)
    for _ in range(100):
        sim.advance()
        assert sim.snapshot().residual <= params.newton_tolerance
    assert 1 <= sim.stats[0]["newton_iterations_max"] <= 18


def test_batch_run_writes_documented_arrays(tmp_path):
    out = tmp_path / "e.npz"
    result = run_case("E", duration_s=2.0, dt_s=0.002, out_path=out, progress=False)
    data = np.load(out)
    n = data["t"].size
    m = 4
    for key, shape in [("hub_euler", (n, 3)), ("hub_omega", (n, 3)), ("hub_mass", (n,)),
                       ("libration_in_plane", (n, m)), ("libration_out_of_plane", (n, m)),
                       ("remote_unit_spin_rate", (n, m)), ("deployed_length", (n, m)),
                       ("tension_hub", (n, m)), ("tension_remote_unit", (n, m)),
                       ("element_count", (n, m)), ("newton_iterations", (n,)),
                       ("residual", (n,)), ("constraint_violation", (n,))]:
        assert data[key].shape == shape, key
    assert data["t"][-1] == pytest.approx(2.0)
    summary = json.loads(out.with_suffix(".json").read_text())
    for key in ("case", "stop_reason", "stop_time_s", "wall_time_s", "real_time_factor"):
        assert key in summary
    assert summary["stop_reason"] == "end_time" and summary["case"] == "E"
    # snapshots hold every node of every tether
    k0 = data["snapshot_row_index"] == 0
    assert np.sum(k0) == np.sum(data["element_count"][0] + 1)
    assert result.summary["steps"] == 1000


def test_sampled_control_holds_the_spin():
    params = load_parameter_file("E").replace(control="sampled", dt_s=0.001)
    sim = Simulation(params)
    for _ in range(2000):
        sim.advance()
    assert sim.snapshot().hub_omega_radps[2] == pytest.approx(np.radians(0.48), rel=1e-4)


def test_libration_at_lengths_interpolates():
    L = np.array([100.0, 120.0, 140.0])
    a = np.radians([1.0, 2.0, 4.0])
    out = libration_at_lengths(L, a, (110.0, 130.0, 160.0))
    assert out[0] == pytest.approx(1.5) and out[1] == pytest.approx(3.0) and out[2] is None


def test_energy_and_momentum_recomputed_from_the_result_file(tmp_path):
    from esail_ros.batch import state_from_snapshot
    from esail_ros.model.outputs import momentum_about_com, total_mass_kg

    params = load_parameter_file("C").replace(
        control="off", sun_gravity=False, initial_length_m=30.0, dt_s=0.001,
        snapshot_interval_s=2.0)
    out = tmp_path / "c.npz"
    run_case(params, duration_s=6.0, out_path=out, progress=False)
    data = dict(np.load(out))
    first = state_from_snapshot(data, 0)
    last = state_from_snapshot(data, data["snapshot_t"].size - 1)
    assert last.t_s == pytest.approx(6.0)
    _, L0 = momentum_about_com(params, first)
    _, L1 = momentum_about_com(params, last)
    np.testing.assert_allclose(L1, L0, rtol=1e-11, atol=1e-12 * np.linalg.norm(L0))
    assert total_mass_kg(params, last) == pytest.approx(total_mass_kg(params, first), rel=1e-14)
    assert data["deployed_length"][-1, 0] > data["deployed_length"][0, 0] + 1.0


def test_halved_steps_keep_time_and_accuracy():
    """A tolerance that one Newton correction meets at Δt/2 but not always at Δt:
    failed steps are redone as two halves; time and results stay right."""
    base = load_parameter_file("E").replace(dt_s=0.01, end_time_s=2.0)
    strict = base.replace(newton_max_iterations=1, newton_tolerance=4e-13)
    ref, sim = Simulation(base), Simulation(strict)
    while not sim.finished:
        sim.advance()
        ref.advance()
    assert sim.stop_reason == "end_time" and sim.t_s == 2.0
    assert sim.halvings > 0
    assert sim.stats[0]["steps"] == 200 + sim.halvings  # each halving adds one step
    np.testing.assert_allclose(sim.state.x, ref.state.x, rtol=0, atol=1e-6)
