"""The initial state: the discrete centrifugal equilibrium of straight radial tethers, at
any initial length (issue #8 item 1: from 160 m fsolve accepted folded roots, from 320 m
it failed), checked against the exact continuum solution, held at rest by the dynamics,
and refused with a one-line error when no stable equilibrium exists."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from esail_ros.model.outputs import element_tensions
from esail_ros.model.parameters import CONFIG_DIR, ParameterError, load_parameter_file
from esail_ros.model.tether import (
    critical_spin_rate_rad_s,
    initial_mesh,
    initial_state,
    radial_equilibrium,
)
from esail_ros.simulation import Simulation

LENGTHS_M = [10.0, 35.0, 100.0, 150.0, 160.0, 162.0, 200.0, 320.0, 640.0, 2000.0, 20000.0]


def _continuum_radius(params, omega, p):
    """Radius r(p) (m) of the exact continuum equilibrium of a spinning elastic string
    with a tip mass, in the material coordinate p from the anchor: EA r'' + ρA ω² r = 0,
    r(0) = r_anchor, EA (r'(L) − 1) = m_RU ω² r(L), so r = r_a cos kp + B sin kp with
    k = ω √(ρA/EA)."""
    ea, m_ru, ra = params.ea_n, params.remote_unit_mass_kg, params.anchor_radius_m
    L = params.initial_length_m
    k = omega * math.sqrt(params.rho_a_kg_m / ea)
    s, c = math.sin(k * L), math.cos(k * L)
    B = (ea + ea * k * ra * s + m_ru * omega**2 * ra * c) / (ea * k * c - m_ru * omega**2 * s)
    return ra * np.cos(k * p) + B * np.sin(k * p)


def _continuum_element_tension(params, omega, pa, pb):
    """The continuum's tension averaged over the material interval [pa, pb] (N): what a
    linear element's constant tension represents."""
    ra, rb = _continuum_radius(params, omega, np.array([pa, pb]))
    return params.ea_n * ((rb - ra) / (pb - pa) - 1.0)


def _radii(state, j):
    return np.linalg.norm(state.x[state.nodes_of(j)][:, :2], axis=1)


@pytest.mark.parametrize("multiple_elements", [True, False])
@pytest.mark.parametrize("length_m", LENGTHS_M)
def test_equilibrium_matches_the_continuum_string(length_m, multiple_elements):
    params = load_parameter_file("E").replace(initial_length_m=length_m,
                                              multiple_elements=multiple_elements)
    omega = params.initial_omega_rad_s[2]
    state = initial_state(params)
    tip_tensions = []
    for j in range(params.tether_count):
        r = _radii(state, j)
        p = state.p[state.nodes_of(j)]
        T = element_tensions(params, state, j)
        assert np.all(np.diff(r) > 0.0) and np.all(T > 0.0)  # monotonic, taut
        # the remote unit's tension: m_RU ω² r_tip and the tether's share of the last
        # element. Linear elements err by O((k L_e)²) on the tether's share (≤ 4 % of the
        # tension here, k L_e ≤ 0.024 for 20 km as one element): 1e-4 is the margin.
        expected = _continuum_element_tension(params, omega, p[-2], p[-1])
        assert T[-1] == pytest.approx(expected, rel=1e-4)
        assert T[0] == pytest.approx(_continuum_element_tension(params, omega, p[0], p[1]),
                                     rel=1e-4)
        # the node radii: the elongation itself, of the continuum's
        elongation = r - (params.anchor_radius_m + p)
        continuum = _continuum_radius(params, omega, p) - (params.anchor_radius_m + p)
        np.testing.assert_allclose(elongation[1:], continuum[1:], rtol=1e-4)
        tip_tensions.append(T[-1])
    # every tether alike (their element lengths differ by 1 % per tether)
    np.testing.assert_allclose(tip_tensions, tip_tensions[0], rtol=1e-5)


@pytest.mark.parametrize("length_m", [160.0, 640.0, 20000.0])
def test_every_node_is_in_the_discrete_equilibrium(length_m):
    """The kernels' forces at rest in the rotating frame: tension drop across each node
    = its consistent-mass centrifugal load ω² (M r)_k, remote unit lumped at the tip."""
    params = load_parameter_file("E").replace(initial_length_m=length_m)
    state = initial_state(params)
    w2 = params.initial_omega_rad_s[2] ** 2
    for j in range(params.tether_count):
        r = _radii(state, j)
        me = params.rho_a_kg_m * np.diff(state.p[state.nodes_of(j)])
        load = np.zeros(r.size)
        load[:-1] += w2 * me * (r[:-1] / 3.0 + r[1:] / 6.0)
        load[1:] += w2 * me * (r[:-1] / 6.0 + r[1:] / 3.0)
        load[-1] += w2 * params.remote_unit_mass_kg * r[-1]
        T = np.concatenate([element_tensions(params, state, j), [0.0]])
        imbalance = T[:-1] - T[1:] - load[1:]  # free nodes
        assert np.max(np.abs(imbalance)) < 1e-8 * T[0]


@pytest.mark.parametrize("tether_count, spin_deg_s, remote_unit_kg, length_m", [
    (3, 2.0, 0.1, 640.0),
    (6, 0.1, 5.0, 2000.0),
    (2, 0.48, 2e-4, 2000.0),  # light remote unit: the tether's own load dominates
    (5, 5.0, 1.5, 100.0),
])
def test_other_tether_counts_spins_and_remote_units(tether_count, spin_deg_s,
                                                     remote_unit_kg, length_m):
    params = load_parameter_file("E").replace(
        tether_count=tether_count, remote_unit_mass_kg=remote_unit_kg,
        initial_length_m=length_m, initial_omega_deg_s=(0.0, 0.0, spin_deg_s),
        desired_omega_deg_s=(0.0, 0.0, spin_deg_s))
    omega = math.radians(spin_deg_s)
    state = initial_state(params)
    for j in range(tether_count):
        p = state.p[state.nodes_of(j)]
        T = element_tensions(params, state, j)
        assert np.all(np.diff(_radii(state, j)) > 0.0) and np.all(T > 0.0)
        assert T[-1] == pytest.approx(_continuum_element_tension(params, omega, p[-2], p[-1]),
                                      rel=1e-4)
        assert T[0] == pytest.approx(_continuum_element_tension(params, omega, p[0], p[1]),
                                     rel=1e-4)


def test_critical_spin_rate_of_one_element_and_of_the_continuum():
    """One element: K − ω² M = EA/L − ω² (m_RU + ρA L/3) vanishes at the critical rate.
    Fine mesh: the continuum's first divergence, tan(kL) = EA k/(m_RU ω²), k = ω √(ρA/EA)."""
    one = load_parameter_file("A").replace(initial_length_m=2000.0)
    L, rho_a = one.initial_length_m, one.rho_a_kg_m
    exact = math.sqrt(one.ea_n / (L * (one.remote_unit_mass_kg + rho_a * L / 3.0)))
    assert critical_spin_rate_rad_s(one, initial_mesh(one, 0)) == pytest.approx(exact,
                                                                                rel=1e-10)
    # a light remote unit, so the tether's own inertia matters; 100 elements of 20 m
    fine = one.replace(multiple_elements=True, remote_unit_mass_kg=0.01)
    k_of = math.sqrt(rho_a / fine.ea_n)
    lo, hi = 1e-6, math.pi / 2 / (k_of * L)  # the root lies below kL = π/2
    for _ in range(200):
        w = 0.5 * (lo + hi)
        k = k_of * w
        gap = math.tan(k * L) - fine.ea_n * k / (fine.remote_unit_mass_kg * w * w)
        lo, hi = (w, hi) if gap < 0.0 else (lo, w)
    assert critical_spin_rate_rad_s(fine, initial_mesh(fine, 0)) == pytest.approx(lo,
                                                                                 rel=1e-3)


def test_just_below_the_critical_spin_is_taut_and_just_above_is_refused():
    params = load_parameter_file("E").replace(initial_length_m=640.0)
    p = initial_mesh(params, 0)
    limit = critical_spin_rate_rad_s(params, p)
    s = radial_equilibrium(params, p, 0.999 * limit)
    assert np.all(np.diff(np.concatenate([[0.0], s])) > np.diff(p))  # every element taut
    with pytest.raises(ParameterError, match="initial_omega_deg_s"):
        radial_equilibrium(params, p, 1.001 * limit)


# ~15 s of compiled stepping in all: dt = 0.01 s (the paper's 0.0005 s would be 20x), the
# longest multi-element tether 640 m (4 x 32 elements), longer ones as one element.
@pytest.mark.parametrize("length_m, multiple_elements, control", [
    (10.0, False, "continuous"),
    (160.0, True, "continuous"),
    (162.0, True, "sampled"),
    (200.0, True, "sampled"),
    (320.0, True, "continuous"),
    (640.0, True, "sampled"),
    (2000.0, False, "continuous"),
    (20000.0, False, "sampled"),
])
def test_steady_spin_starts_at_rest_in_the_rotating_frame(length_m, multiple_elements,
                                                          control):
    """Case A settings (no deployment, no thrust, at 1 AU), 20 s."""
    params = load_parameter_file("A").replace(
        initial_length_m=length_m, multiple_elements=multiple_elements, control=control,
        dt_s=0.01)
    sim = Simulation(params)
    first = sim.snapshot()
    worst_deg = 0.0
    for _ in range(200):
        for _ in range(10):
            sim.advance()
        snap = sim.snapshot()
        worst_deg = max(worst_deg, math.degrees(max(
            np.abs(snap.libration_in_plane_rad).max(),
            np.abs(snap.libration_out_of_plane_rad).max())))
    assert sim.stop_reason is None and sim.t_s == pytest.approx(20.0)
    assert worst_deg < 0.01
    # the tension does not ring, in any tether
    np.testing.assert_allclose(snap.tension_remote_unit_n, first.tension_remote_unit_n,
                               rtol=1e-6)
    np.testing.assert_allclose(snap.tension_hub_n, first.tension_hub_n, rtol=1e-6)


def _case_file(tmp_path, name, **changes):
    data = yaml.safe_load((CONFIG_DIR / "case_E.yaml").read_text())
    data["/**"]["ros__parameters"].update(changes)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _esail_run(*args):
    return subprocess.run([sys.executable, "-m", "esail_ros.cli", "run", *map(str, args),
                           "--no-progress"], capture_output=True, text=True, timeout=300)


def test_reported_160_m_case_e_does_not_wrap(tmp_path):
    """Issue #8 item 1: Case E at 160 m wrapped at 0.01 s, one tether folded."""
    path = _case_file(tmp_path, "case_E_160m", initial_length_m=160.0)
    out = tmp_path / "e160.npz"
    proc = _esail_run(path, "--duration", 5, "--dt", 0.01, "--out", out)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["stop_reason"] == "end_time"
    result = np.load(out)
    assert np.abs(np.degrees(result["libration_in_plane"])).max() < 1.0
    assert np.all(result["tension_remote_unit"] > 0.0)


def test_spin_too_fast_for_the_tether_exits_2_naming_the_parameters(tmp_path):
    # 20 km as one element: the strain runs away above 5.65 deg/s
    path = _case_file(tmp_path, "too_fast", initial_length_m=20000.0,
                      multiple_elements=False, initial_omega_deg_s=[0.0, 0.0, 6.0],
                      desired_omega_deg_s=[0.0, 0.0, 6.0])
    proc = _esail_run(path, "--duration", 1, "--out", tmp_path / "x.npz")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for name in ("initial_omega_deg_s", "initial_length_m", "remote_unit_mass_kg",
                 "youngs_modulus_pa", "tether_diameter_m"):
        assert name in lines[0]
    assert "Traceback" not in proc.stderr
