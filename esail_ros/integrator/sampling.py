"""Output sampling in compiled code (issue #9): the time series of a batch run, one row
per output sample, written into preallocated arrays by `sample_outputs`, which the
compiled period loop (`gauss.advance_periods`) calls at every output instant inside it
and Python calls for the samples it takes itself (the first one, after a period that
Python finished: a division, a jam, a failed step redone by halving; the last one).

The values are those of `Simulation.snapshot()` at the same instant, computed by the
same functions: `outputs._tether_kinematics` (libration, spin rate, lengths,
tensions), `outputs.constraint_violation`, `kernels.hub_mass_and_inertia` and, with the
continuous law, `pd.pd_control_torque` (tests/model/test_output_sampling.py compares
them with snapshot() at every sample).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..control.pd import pd_control_torque
from ..model.kernels import hub_mass_and_inertia
from ..model.outputs import _tether_kinematics, constraint_violation


class OutputSeries(NamedTuple):
    """Rows of output samples (the batch result's time series, docs/results.md) and the
    rule of which period ends are sampled: the end of period k (counted from 1) when
    every > 0 and k % every == phase. rows[0] counts the rows written; the compiled loop
    returns once the arrays are full. Field names after `rows` are the result's keys."""

    every: int  # control periods between samples; 0: no sampling
    phase: int
    rows: np.ndarray  # (1,) int64
    t: np.ndarray  # (R,)
    hub_position: np.ndarray  # (R, 3)
    hub_velocity: np.ndarray  # (R, 3)
    hub_euler: np.ndarray  # (R, 3)
    hub_omega: np.ndarray  # (R, 3)
    hub_mass: np.ndarray  # (R,)
    libration_in_plane: np.ndarray  # (R, m)
    libration_out_of_plane: np.ndarray
    libration_in_plane_rate: np.ndarray
    libration_out_of_plane_rate: np.ndarray
    remote_unit_spin_rate: np.ndarray
    deployed_length: np.ndarray
    reel_rate: np.ndarray
    tension_hub: np.ndarray
    tension_remote_unit: np.ndarray
    element_count: np.ndarray  # (R, m) int64
    jammed: np.ndarray  # (R, m) bool
    newton_iterations: np.ndarray  # (R,) int64
    residual: np.ndarray  # (R,)
    constraint_violation: np.ndarray  # (R,)
    control_torque: np.ndarray  # (R, 3)
    thrust: np.ndarray  # (R, m)


#: the time-series keys of OutputSeries (the batch result's, in its order)
SERIES_KEYS = OutputSeries._fields[3:]


def allocate_output_series(rows: int, tether_count: int, every: int = 0,
                           phase: int = 0) -> OutputSeries:
    """An OutputSeries of `rows` empty rows (every = 0: the loop samples nothing)."""
    m = tether_count
    per_tether = {"element_count": np.int64, "jammed": np.bool_}
    columns = {}
    for key in SERIES_KEYS:
        if key in ("t", "hub_mass", "residual", "constraint_violation"):
            columns[key] = np.zeros(rows)
        elif key == "newton_iterations":
            columns[key] = np.zeros(rows, dtype=np.int64)
        elif key.startswith("hub_") or key == "control_torque":
            columns[key] = np.zeros((rows, 3))
        else:
            columns[key] = np.zeros((rows, m), dtype=per_tether.get(key, np.float64))
    return OutputSeries(every=int(every), phase=int(phase), rows=np.zeros(1, dtype=np.int64),
                        **columns)


#: for the calls that sample nothing (the same numba type as a real one)
NO_OUTPUTS = allocate_output_series(0, 1)


@njit(cache=True)
def sample_outputs(setup, state, thrust_n, torque, jammed, period_stats, t, out):
    """Write the outputs of the state at time t (s) into row out.rows[0] and count it.

    thrust_n, torque: the commands held over the period just ended (torque ignored with
    the continuous law, which is evaluated at t); period_stats: that period's STEP_STATS
    (Newton's largest iteration count and final residual: the largest evaluated or, for a
    step that skipped its residual check, predicted, gauss.RESIDUAL_CHECK_MARGIN)."""
    r = out.rows[0]
    hub = state.hub
    model = setup.model
    out.t[r] = t
    for k in range(3):
        out.hub_position[r, k] = hub[k]
        out.hub_velocity[r, k] = hub[3 + k]
        out.hub_euler[r, k] = hub[6 + k]
        out.hub_omega[r, k] = hub[9 + k]
    m = state.node_start.shape[0]
    p1 = np.empty(m)
    for j in range(m):
        p1[j] = state.p[state.node_start[j]]
    out.hub_mass[r] = hub_mass_and_inertia(model, p1, state.p1_initial)[0]
    kin, _ = _tether_kinematics(hub, state.x, state.v, state.p, state.node_start,
                                state.node_count, model.anchor_frames, model.ea_n)
    for j in range(m):
        out.libration_in_plane[r, j] = kin[0, j]
        out.libration_out_of_plane[r, j] = kin[1, j]
        out.libration_in_plane_rate[r, j] = kin[2, j]
        out.libration_out_of_plane_rate[r, j] = kin[3, j]
        out.remote_unit_spin_rate[r, j] = kin[4, j]
        out.deployed_length[r, j] = kin[5, j]
        out.tension_hub[r, j] = kin[6, j]
        out.tension_remote_unit[r, j] = kin[7, j]
        out.reel_rate[r, j] = -state.pdot[j]
        out.element_count[r, j] = state.node_count[j] - 1
        out.jammed[r, j] = jammed[j]
        out.thrust[r, j] = thrust_n[j]
    out.newton_iterations[r] = period_stats[0].newton_iterations_max
    out.residual[r] = period_stats[0].residual_max
    out.constraint_violation[r] = constraint_violation(model.anchor_body_m, hub, state.x,
                                                       state.node_start)
    if setup.continuous_control:
        torque = pd_control_torque(setup.law, t, hub[6:9], hub[9:12], hub[0:3])
    for k in range(3):
        out.control_torque[r, k] = torque[k]
    out.rows[0] = r + 1
