"""Batch runner: one case, no ROS, the same stepping loop and control laws as the node.

Writes the result file (NPZ, arrays documented in docs/results.md) and a summary (JSON)
with the headline figures. The output samples are taken in compiled code
(`integrator.sampling`); the loop returns to Python in chunks (`run_simulation`). The
output path is checked before the run (`run_guard.result_path`); a run interrupted by
SIGINT/SIGTERM (`run_guard.interruption_flag`) stops at the next return to Python, an
output sample, and its result so far is written, with ``stop_reason: interrupted``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .analysis.metrics import LIBRATION_REPORT_LENGTHS_M, libration_at_lengths
from .integrator.sampling import OutputSeries, allocate_output_series
from .model.parameters import ModelParameters, load_parameter_file
from .model.tether import SystemState
from .run_guard import OutputPathError, interruption_flag, result_path  # noqa: F401 (API)
from .simulation import Simulation, Snapshot

# time series recorded at every output sample: result key -> Snapshot attribute (the
# compiled sampler's OutputSeries has the same keys, in this order)
SERIES = {
    "hub_position": "hub_position_m",
    "hub_velocity": "hub_velocity_mps",
    "hub_euler": "hub_euler_rad",
    "hub_omega": "hub_omega_radps",
    "hub_mass": "hub_mass_kg",
    "libration_in_plane": "libration_in_plane_rad",
    "libration_out_of_plane": "libration_out_of_plane_rad",
    "libration_in_plane_rate": "libration_in_plane_rate_radps",
    "libration_out_of_plane_rate": "libration_out_of_plane_rate_radps",
    "remote_unit_spin_rate": "remote_unit_spin_rate_radps",
    "deployed_length": "deployed_length_m",
    "reel_rate": "reel_rate_mps",
    "tension_hub": "tension_hub_n",
    "tension_remote_unit": "tension_remote_unit_n",
    "element_count": "element_count",
    "jammed": "jammed",
    "newton_iterations": "newton_iterations",
    "residual": "residual",
    "constraint_violation": "constraint_violation_m",
    "control_torque": "control_torque_body_nm",
    "thrust": "thrust_n",
}


#: Output and snapshot intervals scale with the run's length so that a long run's files
#: stay small (docs/sweep.md): at most OUTPUT_SAMPLES_MAX samples and SNAPSHOTS_MAX node snapshots
#: per run, never finer than the case's intervals. A 40,000-s run samples every 4 s and
#: snapshots every 400 s; a run of 1,000 s or less keeps the case's 0.1 s and 10 s.
OUTPUT_SAMPLES_MAX = 10_000
SNAPSHOTS_MAX = 100


def scaled_intervals(params: ModelParameters, duration_s: float) -> dict[str, float]:
    """The output and snapshot intervals (s) of a run of duration_s under the rule above.

    Each is max(case value, duration_s / limit); a scaled value is rounded up to a whole
    control period (the recorder samples between periods), a case value is kept as is.
    """
    period = params.control_period_s
    out: dict[str, float] = {}
    for name, limit in (("output_interval_s", OUTPUT_SAMPLES_MAX),
                        ("snapshot_interval_s", SNAPSHOTS_MAX)):
        case_value = getattr(params, name)
        value = duration_s / limit
        out[name] = (math.ceil(value / period - 1e-9) * period if value > case_value
                     else case_value)
    return out


@dataclass
class BatchResult:
    """A finished batch run: time series, node snapshots and the summary."""

    params: ModelParameters
    arrays: dict
    summary: dict
    out_path: Path | None = None
    extra: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]


class _Recorder:
    """Collects output samples (rows of the compiled sampler) and node snapshots of a
    running simulation."""

    def __init__(self) -> None:
        self.series: dict[str, list] = {key: [] for key in ("t", *SERIES)}
        self.snap_rows: dict[str, list] = {k: [] for k in (
            "snapshot_row_index", "node_tether", "node_index", "node_position",
            "node_position_body", "node_velocity", "node_p", "node_p_rate", "node_tension")}
        self.snap_t: list[float] = []
        self.snap_hub: list[np.ndarray] = []
        self.snap_inertia: list[np.ndarray] = []
        self.last_t: float | None = None  # time of the last sample taken

    def take_rows(self, rows: OutputSeries) -> None:
        """Move the rows written so far into the record; the rows start again at 0."""
        n = int(rows.rows[0])
        if n == 0:
            return
        for key, column in self.series.items():
            column.append(getattr(rows, key)[:n].copy())
        self.last_t = float(rows.t[n - 1])
        rows.rows[0] = 0

    def snapshot(self, sim: Simulation, snap: Snapshot) -> None:
        k = len(self.snap_t)
        self.snap_t.append(snap.t_s)
        st = sim.state
        n = snap.node_tether.size
        pdot_nodes = np.zeros(n)
        pdot_nodes[st.node_start] = st.pdot
        rows = self.snap_rows
        rows["snapshot_row_index"].append(np.full(n, k))
        rows["node_tether"].append(snap.node_tether)
        rows["node_index"].append(snap.node_index)
        rows["node_position"].append(snap.node_position_m)
        rows["node_position_body"].append(snap.node_position_body_m)
        rows["node_velocity"].append(snap.node_velocity_mps)
        rows["node_p"].append(snap.node_p_m)
        rows["node_p_rate"].append(pdot_nodes)
        rows["node_tension"].append(snap.node_tension_n)
        self.snap_hub.append(st.hub.copy())
        self.snap_inertia.append(snap.extra["hub_inertia_kg_m2"])

    def arrays(self, params: ModelParameters) -> dict:
        out = {k: np.concatenate(v) for k, v in self.series.items()}
        for k, v in self.snap_rows.items():
            out[k] = np.concatenate(v) if v else np.zeros(0)
        out["snapshot_t"] = np.asarray(self.snap_t)
        out["snapshot_hub_state"] = np.asarray(self.snap_hub)
        out["snapshot_hub_inertia"] = np.asarray(self.snap_inertia)
        out["rho_a_kg_per_m"] = np.float64(params.rho_a_kg_m)
        out["ea_n"] = np.float64(params.ea_n)
        out["remote_unit_mass_kg"] = np.float64(params.remote_unit_mass_kg)
        out["anchor_positions_body"] = params.anchor_positions_body_m
        return out


def _progress_bar(total_s: float, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=round(total_s, 3), unit="sim s", dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s [{elapsed}<{remaining}{postfix}]")


#: A run returns from compiled code to Python about this often (wall time, s): for the
#: progress bar, `stop()` and the signal handlers (a SIGINT waits for the return)
CHUNK_WALL_S = 0.25
#: the most output rows the compiled loop fills before it returns
CHUNK_ROWS_MAX = 1024


def run_simulation(sim: Simulation, duration_s: float, progress: bool = False,
                   label: str = "", stop: Callable[[], bool] | None = None) -> tuple[dict, dict]:
    """Run sim until duration_s (or a stop); return (arrays, summary).

    The output samples are taken in compiled code (`integrator.sampling`); the loop
    returns to Python in chunks of whole output intervals: at every node snapshot, after
    about CHUNK_WALL_S of wall time, at an event Python handles (a division, a jam, a
    failed step) and at the end. ``stop()`` (e.g. an `InterruptionFlag`) is asked at
    each such return at an output sample; when it is true the run ends there with
    ``stop_reason`` ``interrupted``, with that sample and a node snapshot.
    """
    params = sim.params
    rec = _Recorder()
    out_every = max(1, int(round(params.output_interval_s / sim.control_period_s)))
    snap_every = max(1, int(round(params.snapshot_interval_s / sim.control_period_s)))
    # node snapshots are taken at the output samples that fall on a snapshot instant
    snap_step = math.lcm(out_every, snap_every)
    n_periods = int(round(duration_s / sim.control_period_s))
    start_index = sim.period_index
    rows = allocate_output_series(min(snap_step // out_every, CHUNK_ROWS_MAX) + 1,
                                  params.tether_count, every=out_every,
                                  phase=start_index % out_every)
    bar = _progress_bar(n_periods * sim.control_period_s, progress)
    if bar is not None and label:
        bar.set_description(label)
    wall0 = time.perf_counter()
    sim.sample_outputs(rows)
    rec.take_rows(rows)
    rec.snapshot(sim, sim.snapshot())
    k = 0
    chunk = out_every  # periods per return, grown to about CHUNK_WALL_S
    last_bar_t = 0.0
    interrupted = False
    while k < n_periods and not sim.finished and not interrupted:
        target = min(n_periods, (k // snap_step + 1) * snap_step,
                     k // out_every * out_every + chunk)
        wall_chunk = time.perf_counter()
        done = sim.advance_periods(target - k, rows)
        k += done
        wall_chunk = time.perf_counter() - wall_chunk
        rec.take_rows(rows)
        if done > 0:
            fit = int(done * CHUNK_WALL_S / max(wall_chunk, 1e-6)) // out_every * out_every
            chunk = max(out_every, min(4 * chunk, fit))
        at_output = k % out_every == 0
        interrupted = (stop is not None and at_output and not sim.finished and k < n_periods
                       and bool(stop()))
        ending = sim.finished or k == n_periods or interrupted
        if ending and rec.last_t != sim.t_s:
            sim.sample_outputs(rows)  # the last state, where no output instant falls
            rec.take_rows(rows)
        if ending or (at_output and k % snap_every == 0):
            rec.snapshot(sim, sim.snapshot())
        if bar is not None and (sim.t_s - last_bar_t >= 1.0 or sim.finished):
            wall = time.perf_counter() - wall0
            bar.update(round(sim.t_s - last_bar_t, 3))
            last_bar_t = sim.t_s
            rtf = sim.t_s / max(wall, 1e-9)
            last_length = rec.series["deployed_length"][-1][-1]
            last_elements = rec.series["element_count"][-1][-1]
            bar.set_postfix_str(
                f"RTF {rtf:.2f}, L {last_length.mean():.1f} m, "
                f"elements {int(last_elements.sum())}")
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    stop_reason = sim.stop_reason or ("interrupted" if interrupted else "end_time")
    arrays = rec.arrays(params)
    stats = sim.stats[0]
    steps = int(stats["steps"])
    lib = libration_at_lengths(arrays["deployed_length"][:, 0],
                               arrays["libration_in_plane"][:, 0])
    summary = {
        "case": params.case,
        "control": sim.control,
        "stop_reason": stop_reason,
        "stop_time_s": float(sim.t_s),
        "wall_time_s": wall,
        "real_time_factor": float(sim.t_s / wall) if wall > 0 else None,
        "dt_s": sim.dt_s,
        "stages": params.stages,
        "steps": steps,
        "steps_per_second": steps / wall if wall > 0 else None,
        "newton_iterations_mean": float(stats["newton_iterations"] / steps) if steps else 0.0,
        "newton_iterations_max": int(stats["newton_iterations_max"]),
        "jacobian_evaluations": int(stats["jacobian_evaluations"]),
        "residual_max": float(stats["residual_max"]),
        "step_halvings": sim.halvings,
        "divisions": sim.divisions,
        "final_deployed_length_m": arrays["deployed_length"][-1].tolist(),
        "final_element_count": arrays["element_count"][-1].tolist(),
        "tension_hub_min_n": float(arrays["tension_hub"].min()),
        "tension_hub_max_n": float(arrays["tension_hub"].max()),
        "tension_remote_unit_min_n": float(arrays["tension_remote_unit"].min()),
        "tension_remote_unit_max_n": float(arrays["tension_remote_unit"].max()),
        "constraint_violation_max_m": float(arrays["constraint_violation"].max()),
        "libration_in_plane_tether1_deg_at_m": dict(
            zip([f"{L:g}" for L in LIBRATION_REPORT_LENGTHS_M], lib, strict=True)),
        "max_abs_libration_in_plane_deg": float(
            np.degrees(np.abs(arrays["libration_in_plane"]).max())),
        "max_abs_libration_out_of_plane_deg": float(
            np.degrees(np.abs(arrays["libration_out_of_plane"]).max())),
        "hub_spin_rate_final_deg_s": float(np.degrees(arrays["hub_omega"][-1, 2])),
    }
    if sim.stop_detail:
        summary["stop_detail"] = sim.stop_detail
    if sim.adaptive:  # (fixed-step summaries keep their keys: the goldens hold them)
        summary.update(step_control="adaptive", rtol=params.rtol, atol_m=params.atol_m,
                       steps_rejected=int(stats["steps_rejected"]),
                       events_located=int(stats["events_located"]),
                       # the predictor guard's rejections and its largest distance of
                       # an accepted step, in error scales (docs/model.md §18)
                       rejected_predictor=int(stats["rejected_predictor"]),
                       predictor_distance_max=float(stats["predictor_distance_max"]),
                       dt_smallest_s=float(stats["dt_smallest_s"]),
                       dt_mean_s=float(sim.t_s / steps) if steps else None)
    return arrays, summary


def run_case(case_or_yaml: str | Path | ModelParameters, duration_s: float | None = None,
             dt_s: float | None = None, control: str | None = None,
             out_path: str | Path | None = None, progress: bool = True,
             stop: Callable[[], bool] | None = None, **overrides) -> BatchResult:
    """Run one case in batch.

    Parameters
    ----------
    case_or_yaml : case letter A..J, parameter-file path, or ModelParameters.
    duration_s : simulated time (s); default the case's end_time_s.
        The output and snapshot intervals scale with the duration (`scaled_intervals`)
        unless ``output_interval_s`` / ``snapshot_interval_s`` are given as overrides:
        a value set by the user is used as it is.
    dt_s : fixed integration step (s); default the case's step control (adaptive for
        the cases A..J, docs/model.md §18).
    control : "continuous" | "sampled" | "off"; default the case's.
    out_path : NPZ path to write (a .json summary is written beside it), checked before
        the run (`result_path`: a directory gets ``case_<case>.npz``); None: no files.
    stop : asked at every output sample; true ends the run (``stop_reason``
        ``interrupted``), e.g. the flag of `interruption_flag`.
    overrides : further ModelParameters fields.

    Raises
    ------
    ParameterError
        If a parameter is invalid.
    OutputPathError
        If ``out_path`` cannot be written (before any simulation).
    """
    params = (case_or_yaml if isinstance(case_or_yaml, ModelParameters)
              else load_parameter_file(case_or_yaml))
    changes = dict(overrides)
    if dt_s is not None:  # a step given is a fixed step
        changes["dt_s"] = float(dt_s)
        changes["step_control"] = "fixed"
        if dt_s > params.control_period_s:
            changes["control_period_s"] = float(dt_s)
    if control is not None:
        changes["control"] = control
    if duration_s is not None:
        changes["end_time_s"] = float(duration_s)
    if changes:
        params = params.replace(**changes)
    scaled = {k: v for k, v in scaled_intervals(params, params.end_time_s).items()
              if k not in overrides and v != getattr(params, k)}
    if scaled:
        params = params.replace(**scaled)
    if out_path is not None:
        out_path = result_path(out_path, params.case)
    sim = Simulation(params)
    arrays, summary = run_simulation(sim, params.end_time_s, progress=progress,
                                     label=f"case {params.case}", stop=stop)
    result = BatchResult(params, arrays, summary)
    if out_path is not None:
        write_result(result, out_path)
    return result


def write_result(result: BatchResult, out_path: str | Path) -> Path:
    """Write the NPZ result file and its JSON summary (same stem)."""
    path = Path(out_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **result.arrays)
    npz = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
    npz.with_suffix(".json").write_text(json.dumps(result.summary, indent=2) + "\n")
    result.out_path = npz
    return npz


def state_from_snapshot(arrays: dict, k: int) -> SystemState:
    """Rebuild the SystemState of snapshot k of a result file (for energy and momentum
    from the file alone); the stage predictors are left empty."""
    rows = np.asarray(arrays["snapshot_row_index"]) == k
    tether = np.asarray(arrays["node_tether"])[rows]
    m = int(tether.max()) + 1
    counts = np.bincount(tether, minlength=m).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    p = np.asarray(arrays["node_p"])[rows]
    pdot = np.asarray(arrays["node_p_rate"])[rows][starts]
    hub = np.asarray(arrays["snapshot_hub_state"])[k]
    # material that left the hub so far, from the deployed-length series at t = 0
    deployed0 = np.asarray(arrays["deployed_length"])[0]
    p1_initial = p[starts + counts - 1] - deployed0
    return SystemState(
        t_s=float(np.asarray(arrays["snapshot_t"])[k]), hub=hub.copy(),
        x=np.asarray(arrays["node_position"])[rows].copy(),
        v=np.asarray(arrays["node_velocity"])[rows].copy(), p=p.copy(), pdot=pdot.copy(),
        node_start=starts, node_count=counts, p1_initial=p1_initial,
        Ua=np.zeros((0, p.size, 3)), Uh=np.zeros((0, 9)))
