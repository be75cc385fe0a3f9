"""Shared test helper: run a case and sample its invariants."""

import numpy as np

from esail_ros.model.outputs import energy_j, momentum_about_com, total_mass_kg
from esail_ros.model.parameters import ModelParameters
from esail_ros.simulation import Simulation


def run_invariants(params: ModelParameters, duration_s: float, every: int = 10, setup=None):
    """Run params for duration_s; return (sim, t, energy, P, L, mass) sampled every
    `every` control periods, starting with t = 0. setup(sim) may perturb the state."""
    sim = Simulation(params)
    if setup is not None:
        setup(sim)
    rows = []

    def sample():
        st = sim.state
        P, L = momentum_about_com(params, st)
        rows.append((st.t_s, energy_j(params, st), P, L, total_mass_kg(params, st)))

    sample()
    for k in range(int(round(duration_s / sim.control_period_s))):
        sim.advance()
        if (k + 1) % every == 0:
            sample()
    t = np.array([r[0] for r in rows])
    return (sim, t, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
            np.array([r[3] for r in rows]), np.array([r[4] for r in rows]))
