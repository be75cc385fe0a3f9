"""The data classes every reader fills: `RunSeries`, `Snapshots`, `JamEvent`, and the errors.

A `RunSeries` has the same array names, shapes and SI units whether it was read from
a batch result (`esail_ros.analysis.read_npz`) or a recording
(`esail_ros.analysis.read_mcap`). Tethers are indexed from 0 in arrays (``tether_1``
on the topics is column 0) and named from 1 in labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "InputFormatError",
    "JamEvent",
    "RecordingCorruptedWarning",
    "RecordingTruncatedWarning",
    "RunSeries",
    "Snapshots",
    "jam_events",
]


class InputFormatError(ValueError):
    """An input file is not a usable esail recording or batch result."""


class RecordingTruncatedWarning(UserWarning):
    """A recording ended before its footer; it was read up to the cut."""


class RecordingCorruptedWarning(RecordingTruncatedWarning):
    """A chunk of a recording is damaged (undecompressable or CRC mismatch); the file
    was read up to that chunk, as if it were cut there."""


@dataclass(frozen=True)
class JamEvent:
    """A tether reported jammed.

    Attributes
    ----------
    t_s : float
        Simulation time of the first sample reporting the jam, s.
    tether : int
        Tether index, 0-based.
    """

    t_s: float
    tether: int


@dataclass
class Snapshots:
    """Positions of every tether node at a few instants, in flat rows.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
        Simulation time of each snapshot, s.
    row_snapshot : ndarray of int, shape (R,)
        Which snapshot (index into ``t_s``) each row belongs to.
    tether : ndarray of int, shape (R,)
        Tether of the node, 0-based.
    node : ndarray of int, shape (R,)
        Node index along the tether, 0 at the anchor (moving node).
    position_body_m : ndarray, shape (R, 3)
        Node position relative to the hub's centre of mass, body frame, m.
    tension_n : ndarray, shape (R,)
        Tension reported with the node, N (NaN where the source has none).
    """

    t_s: np.ndarray
    row_snapshot: np.ndarray
    tether: np.ndarray
    node: np.ndarray
    position_body_m: np.ndarray
    tension_n: np.ndarray

    @classmethod
    def empty(cls) -> Snapshots:
        """Return a container with no snapshot."""
        return cls(
            t_s=np.zeros(0),
            row_snapshot=np.zeros(0, dtype=np.int64),
            tether=np.zeros(0, dtype=np.int64),
            node=np.zeros(0, dtype=np.int64),
            position_body_m=np.zeros((0, 3)),
            tension_n=np.zeros(0),
        )

    def __len__(self) -> int:
        return int(self.t_s.size)

    def nearest(self, t_s: float) -> int:
        """Index of the snapshot closest in time to ``t_s`` (s)."""
        if len(self) == 0:
            raise IndexError("there is no node snapshot")
        return int(np.argmin(np.abs(self.t_s - t_s)))

    def tether_nodes(self, k: int, tether: int) -> tuple[np.ndarray, np.ndarray]:
        """Nodes of one tether in snapshot ``k``, ordered from anchor to tip.

        Returns
        -------
        position_body_m : ndarray, shape (n, 3)
            Body-frame positions relative to the hub CoM, m.
        tension_n : ndarray, shape (n,)
            Tension reported with each node, N.
        """
        rows = np.flatnonzero((self.row_snapshot == k) & (self.tether == tether))
        rows = rows[np.argsort(self.node[rows], kind="stable")]
        return self.position_body_m[rows], self.tension_n[rows]


@dataclass
class RunSeries:
    """One run (batch result or recording) as time series in SI units.

    Per-step arrays share the time axis ``t_s`` (N samples); per-tether arrays
    have one column per tether (m). Values a source does not provide are NaN
    (or, for ``jammed``, False).

    Attributes
    ----------
    label : str
        Name of the run in legends and tables.
    source : Path
        File the run was read from.
    kind : str
        ``"batch"`` or ``"recording"``.
    t_s : ndarray, shape (N,)
        Simulation time, s.
    hub_euler_rad : ndarray, shape (N, 3)
        Hub Euler angles (roll, pitch, yaw; Z-Y-X), rad, unwrapped in time.
    hub_omega_radps : ndarray, shape (N, 3)
        Hub angular velocity, body frame, rad/s.
    hub_mass_kg : ndarray, shape (N,)
        Hub mass, kg.
    deployed_length_m : ndarray, shape (N, m)
        Unstretched deployed length of each tether, m.
    reel_rate_mps : ndarray, shape (N, m)
        Reel-out rate, m/s.
    libration_in_plane_rad, libration_out_of_plane_rad : ndarray, shape (N, m)
        Libration angles of each tether (docs/model.md §11), rad.
    remote_unit_spin_rate_radps : ndarray, shape (N, m)
        Spin velocity of each remote unit about Z_b, rad/s.
    tension_hub_n, tension_remote_unit_n : ndarray, shape (N, m)
        Tension at the hub and at the remote unit, N.
    element_count : ndarray, shape (N, m)
        Number of elements of each tether (float, NaN where unknown).
    control_torque_body_nm : ndarray, shape (N, 3)
        Control torque on the hub, body frame, N m: the torque that acted
        over the control period ending at ``t_s`` (the batch's convention; a
        recorded command stamped t_k, which acts from t_k on, is therefore
        placed at t_k + T_c, T_c the control period). With continuous control
        the batch gives the PD law's torque at ``t_s``.
    thrust_n : ndarray, shape (N, m)
        Tangential thrust command per remote unit, N, placed as the torque.
    jammed : ndarray of bool, shape (N, m)
        Whether each tether is jammed.
    newton_iterations : ndarray, shape (N,)
        Newton iterations of the step (float, NaN where not reported).
    residual : ndarray, shape (N,)
        Final RMS Newton residual of the step.
    constraint_violation_m : ndarray, shape (N,)
        Anchor constraint (C1) violation, m.
    snapshots : Snapshots
        Node positions at a few instants.
    jam_events : list of JamEvent
        First time each jammed tether was reported jammed.
    case : str or None
        Case name (letter A..J or a file stem) where known.
    stop_reason : str or None
        ``end_time``, ``wrap``, ``step_failed`` or (batch) ``interrupted``; ``None`` if
        not reported.
    stop_time_s : float
        Simulation time at which the run stopped (or the recording ends), s.
    wall_time_s : float
        Wall-clock duration of the run, s (NaN if unknown).
    real_time_factor : float
        Simulated seconds per wall-clock second (NaN if unknown).
    truncated : bool
        True when a recording was cut before its end.
    notes : list of str
        Warnings raised while reading.
    summary : dict
        The batch summary JSON, or diagnostics key/values of a recording.
    """

    label: str
    source: Path
    kind: str
    t_s: np.ndarray
    hub_euler_rad: np.ndarray
    hub_omega_radps: np.ndarray
    hub_mass_kg: np.ndarray
    deployed_length_m: np.ndarray
    reel_rate_mps: np.ndarray
    libration_in_plane_rad: np.ndarray
    libration_out_of_plane_rad: np.ndarray
    remote_unit_spin_rate_radps: np.ndarray
    tension_hub_n: np.ndarray
    tension_remote_unit_n: np.ndarray
    element_count: np.ndarray
    control_torque_body_nm: np.ndarray
    thrust_n: np.ndarray
    jammed: np.ndarray
    newton_iterations: np.ndarray
    residual: np.ndarray
    constraint_violation_m: np.ndarray
    snapshots: Snapshots
    jam_events: list[JamEvent] = field(default_factory=list)
    case: str | None = None
    stop_reason: str | None = None
    stop_time_s: float = math.nan
    wall_time_s: float = math.nan
    real_time_factor: float = math.nan
    truncated: bool = False
    notes: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def tether_count(self) -> int:
        """Number of tethers m."""
        return int(self.deployed_length_m.shape[1])

    @property
    def sample_count(self) -> int:
        """Number of time samples N."""
        return int(self.t_s.size)


def jam_events(t_s: np.ndarray, jammed: np.ndarray) -> list[JamEvent]:
    """The first sample at which each tether is jammed, in time order.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Time axis, s.
    jammed : ndarray of bool, shape (N, m)
        Jam flags per sample and tether.
    """
    events = []
    for j in range(jammed.shape[1]):
        hits = np.flatnonzero(jammed[:, j])
        if hits.size:
            events.append(JamEvent(t_s=float(t_s[hits[0]]), tether=j))
    return sorted(events, key=lambda e: e.t_s)
