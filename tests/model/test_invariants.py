"""Invariants of docs/model.md §16: energy, momentum, mass, node insertion."""

import numpy as np
import pytest

from esail_ros.model.outputs import (
    element_tensions,
    energy_j,
    material_velocity,
    momentum_about_com,
    point_masses,
)
from esail_ros.model.parameters import ModelParameters
from esail_ros.model.tether import divide_first_element
from esail_ros.simulation import Simulation

from .invariant_runs import run_invariants


def _kick_tips(sim):
    """Give every remote unit a different velocity kick: axial, in-plane and
    out-of-plane modes, no symmetry left."""
    st = sim.state
    for j in range(st.tether_count):
        tip = st.nodes_of(j).stop - 1
        st.v[tip] += np.array([0.01, -0.02, 0.005]) * (1.0 + 0.3 * j)


def test_energy_conserved_with_oscillating_tethers():
    params = ModelParameters(deploy_speed_m_s=0.0, thrust_n=0.0, control="off",
                             sun_gravity=False, initial_length_m=50.0, dt_s=0.001)
    sim = Simulation(params)
    _kick_tips(sim)
    st = sim.state
    E0 = energy_j(params, st)
    P0, L0 = momentum_about_com(params, st)
    Es, Ls, Ps = [], [], []
    for k in range(2000):
        sim.advance()
        if k % 20 == 0:
            Es.append(energy_j(params, sim.state))
            P, L = momentum_about_com(params, sim.state)
            Ps.append(P + np.sum(point_masses(params, sim.state)[0]) * sim.state.hub[3:6])
            Ls.append(L)
    Es = np.array(Es)
    rel = np.abs(Es / E0 - 1)
    assert rel.max() < 1e-6, rel.max()
    # bounded, no secular drift: compare the mean of the last and first quarters
    q = len(Es) // 4
    assert abs(Es[-q:].mean() - Es[:q].mean()) / E0 < 2e-7
    Ls = np.array(Ls)
    assert np.abs(Ls - L0).max() / np.linalg.norm(L0) < 1e-11
    Ps = np.array(Ps)
    p_scale = params.remote_unit_mass_kg * 0.5
    assert np.abs(Ps - Ps[0]).max() / p_scale < 1e-10


@pytest.mark.parametrize("sun,tolerance", [(False, 1e-12), (True, 1e-10)])
def test_angular_momentum_conserved_without_deployment(free_spin_params, sun, tolerance):
    """With the Sun, the tidal torque on the asymmetric, oscillating system (~1e-9 N m)
    is the only change allowed; without it, solver tolerance."""
    params = free_spin_params.replace(sun_gravity=sun)
    _, t, E, P, L, M = run_invariants(params, 10.0, setup=_kick_tips)
    assert np.abs(L - L[0]).max() / np.linalg.norm(L[0]) < tolerance


def test_angular_momentum_with_unequal_reel_rates():
    """Known approximation: the stored tether is tracked at the anchors for rotation and
    at the hub CoM for translation; with unequal reel rates this leaves a torque of
    ~1e-9 N m (measured drift 5e-11 relative per second), zero when rates are equal."""
    params = ModelParameters(deploy_speed_m_s=0.2, thrust_n=0.0, control="off",
                             sun_gravity=False, initial_length_m=30.0, dt_s=0.001)

    def unequal(sim):
        sim.state.pdot[:] = [-0.4, -0.2, -0.1, 0.0]

    _, t, E, P, L, M = run_invariants(params, 10.0, setup=unequal)
    assert np.abs(L - L[0]).max() / np.linalg.norm(L[0]) < 2e-9
    assert np.abs(M / M[0] - 1).max() < 1e-14


@pytest.mark.parametrize("sun", [False, True])
def test_angular_momentum_conserved_during_free_reel_out(sun):
    params = ModelParameters(deploy_speed_m_s=0.2, thrust_n=0.0, control="off",
                             sun_gravity=sun, initial_length_m=30.0, dt_s=0.001)
    sim, t, E, P, L, M = run_invariants(params, 20.0)
    assert sim.divisions > 0  # the run crosses a node insertion
    assert np.abs(L - L[0]).max() / np.linalg.norm(L[0]) < 1e-11
    # the spin-down it implies: hub and tips slow as the tethers lengthen
    omega0 = params.initial_omega_rad_s[2]
    assert sim.state.hub[11] < omega0 * (1 - 1e-4)
    snap = sim.snapshot()
    assert np.all(snap.remote_unit_spin_rate_radps < omega0 * (1 - 1e-4))
    # mass: hub + tether + remote units constant while material leaves the hub
    assert np.abs(M / M[0] - 1).max() < 1e-14
    assert snap.hub_mass_kg < params.hub_mass_kg


def test_node_insertion_is_continuous():
    params = ModelParameters(deploy_speed_m_s=0.2, thrust_n=0.005, sun_gravity=False,
                             initial_length_m=30.0, dt_s=0.001, control="off")
    sim = Simulation(params)
    for _ in range(50):
        sim.advance()
    st = sim.state
    before_T = element_tensions(params, st, 0)
    before_E = energy_j(params, st)
    _, before_L = momentum_about_com(params, st)
    before_vm = material_velocity(st, 0)
    new = divide_first_element(st, 0, 20.0)
    after_T = element_tensions(params, new, 0)
    # the variable-length element splits into two with the same strain
    assert after_T.size == before_T.size + 1
    np.testing.assert_allclose(after_T[:2], before_T[0], rtol=1e-9)
    np.testing.assert_allclose(after_T[2:], before_T[1:], rtol=1e-12)
    assert abs(energy_j(params, new) / before_E - 1) < 1e-12
    _, after_L = momentum_about_com(params, new)
    np.testing.assert_allclose(after_L, before_L, rtol=1e-12, atol=1e-14)
    # old nodes untouched, the new one on the straight element at p₂ − L_s
    sl = new.nodes_of(0)
    p = new.p[sl]
    assert p[2] - p[1] == pytest.approx(20.0)
    np.testing.assert_allclose(material_velocity(new, 0)[2:], before_vm[1:], rtol=0, atol=0)


def test_insertion_inside_a_run_keeps_tension_smooth():
    params = ModelParameters(deploy_speed_m_s=0.2, thrust_n=0.005, sun_gravity=False,
                             initial_length_m=30.0, dt_s=0.001, control="continuous")
    sim = Simulation(params)
    tension = []
    counts = []
    for _ in range(1600):  # 16 s: the first division happens at L₁ = 33 m (t = 15 s)
        sim.advance()
        snap = sim.snapshot()
        tension.append(snap.tension_hub_n.copy())
        counts.append(snap.element_count.copy())
    counts = np.array(counts)
    tension = np.array(tension)
    k = int(np.nonzero(counts[:, 0] > counts[0, 0])[0][0])
    jump = np.abs(tension[k, 0] - tension[k - 1, 0])
    typical = np.abs(np.diff(tension[k - 20:k - 1, 0])).max()
    assert jump < 20 * typical + 1e-6 * tension[k, 0]
