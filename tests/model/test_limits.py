"""Analytical limits: steady spin tension, in-plane libration frequency, Case A,
1 AU against free space."""

import numpy as np
import pytest

from esail_ros.model.frames import rotation_b2g
from esail_ros.model.outputs import element_tensions
from esail_ros.model.parameters import ModelParameters, load_parameter_file
from esail_ros.simulation import Simulation


def _continuum_element_tensions(params, state, j, omega):
    """Exact tension of a rigidly spinning string, T(p) = m_RU ω² r_tip + ρA ω² ∫_p r dp',
    averaged over each element (what a linear element's force equals for a 1-D bar with
    exactly integrated load), with r(p) the node radii of the state, linear in p."""
    sl = state.nodes_of(j)
    r = np.linalg.norm(state.x[sl][:, :2], axis=1)
    p = state.p[sl]
    w2, rho_a = omega**2, params.rho_a_kg_m
    out = []
    for e in range(p.size - 1):
        # outboard load beyond point q in element e, integrated exactly (r linear)
        outer = params.remote_unit_mass_kg * w2 * r[-1] + rho_a * w2 * np.sum(
            0.5 * (r[e + 2:] + r[e + 1:-1]) * np.diff(p[e + 1:]))
        L, ra, rb = p[e + 1] - p[e], r[e], r[e + 1]
        # mean over q of ∫_q^{p_b} r = L (ra/6 + rb/3)
        out.append(outer + rho_a * w2 * L * (ra / 6.0 + rb / 3.0))
    return np.array(out)


def test_tension_of_a_steadily_spinning_tether():
    # a light remote unit: the tether's own centrifugal load is ~1/3 of the tension
    params = load_parameter_file("A").replace(dt_s=0.001, initial_length_m=60.0,
                                              remote_unit_mass_kg=2e-4,
                                              multiple_elements=True)
    sim = Simulation(params)
    first = [element_tensions(params, sim.state, j) for j in range(4)]
    for _ in range(500):  # 5 s
        sim.advance()
    omega = sim.state.hub[11]
    for j in range(params.tether_count):
        T = element_tensions(params, sim.state, j)
        assert T.size == 3
        own = params.rho_a_kg_m * omega**2 * 0.5 * (62.0**2 - 2.0**2)
        assert own > 0.3 * T[0]
        np.testing.assert_allclose(T, _continuum_element_tensions(params, sim.state, j, omega),
                                   rtol=1e-4)
        # starts at rest in the rotating frame: the tension does not ring
        np.testing.assert_allclose(T, first[j], rtol=1e-5)


@pytest.mark.parametrize("youngs_modulus_pa", [70e9, 7e12])
def test_small_in_plane_libration_frequency(youngs_modulus_pa):
    """A tip mass on a light tether, hub spin held: Ω = ω √(R/L) for an inextensible
    tether. Elasticity couples libration to stretch through Coriolis forces, which adds
    4 m ω²/k to the libration inertia (k = EA/L − m ω², the axial stiffness in the
    rotating frame): Ω² = ω² (R/L) / (1 + 4 m ω²/k). At 70 GPa that is −2.5 %."""
    omega_deg = np.degrees(0.5)
    params = ModelParameters(deploy_speed_m_s=0.0, thrust_n=0.0, multiple_elements=False,
                             youngs_modulus_pa=youngs_modulus_pa,
                             initial_omega_deg_s=(0.0, 0.0, omega_deg),
                             desired_omega_deg_s=(0.0, 0.0, omega_deg),
                             dt_s=0.005, control_period_s=0.01, sun_gravity=False)
    sim = Simulation(params)
    st = sim.state
    R = rotation_b2g(st.hub[6:9])
    yprime = sim.setup.model.thrust_axis_body
    for j in range(st.tether_count):
        tip = st.nodes_of(j).stop - 1
        st.v[tip] += 0.02 * (R @ yprime[j])
    t, alpha = [], []
    for _ in range(6000):  # 60 s, about two libration periods
        sim.advance()
        t.append(sim.t_s)
        alpha.append(sim.snapshot().libration_in_plane_rad[0])
    t, alpha = np.array(t), np.array(alpha)
    alpha -= alpha.mean()
    up = np.nonzero((alpha[:-1] < 0) & (alpha[1:] >= 0))[0]
    crossings = t[up] - alpha[up] * (t[up + 1] - t[up]) / (alpha[up + 1] - alpha[up])
    period = np.mean(np.diff(crossings))
    L = np.linalg.norm(st.x[st.nodes_of(0)][-1] - st.x[st.nodes_of(0)][0])
    m, w = params.remote_unit_mass_kg, 0.5
    k_axial = params.ea_n / params.initial_length_m - m * w**2
    expected = w * np.sqrt(params.anchor_radius_m / L / (1 + 4 * m * w**2 / k_axial))
    assert 2 * np.pi / period == pytest.approx(expected, rel=3e-3)
    if youngs_modulus_pa > 1e12:  # the inextensible limit itself
        assert 2 * np.pi / period == pytest.approx(w * np.sqrt(params.anchor_radius_m / L),
                                                   rel=3e-3)


def test_case_a_holds_spin_and_remote_units_co_rotate():
    params = load_parameter_file("A")
    sim = Simulation(params)
    for _ in range(1500):  # 15 s at the paper's Δt
        sim.advance()
    snap = sim.snapshot()
    spin = np.radians(0.48)
    assert snap.hub_omega_radps[2] == pytest.approx(spin, rel=1e-7)
    np.testing.assert_allclose(snap.remote_unit_spin_rate_radps, spin, rtol=1e-6)
    assert np.abs(snap.libration_in_plane_rad).max() < 1e-6
    assert sim.stats[0]["newton_iterations_max"] <= 18  # the paper: at most 18 iterations
    assert sim.stats[0]["residual_max"] <= params.newton_tolerance


def test_one_au_and_free_space_give_the_same_tensions():
    base = load_parameter_file("E").replace(dt_s=0.001)
    tensions = []
    for sun in (True, False):
        sim = Simulation(base.replace(sun_gravity=sun))
        for _ in range(300):
            sim.advance()
        snap = sim.snapshot()
        tensions.append(np.concatenate([snap.tension_hub_n, snap.tension_remote_unit_n]))
    np.testing.assert_allclose(tensions[0], tensions[1], rtol=1e-6)
