"""Read a batch result of ``esail run`` (`esail_ros.batch`): the NPZ and its summary JSON.

The arrays are those `esail_ros.batch.run_case` writes (docs/results.md); the reader
refuses a file that lacks one it uses, so that a renamed array fails loudly instead
of turning into NaN.
"""

from __future__ import annotations

import json
import math
import struct
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from esail_ros.analysis.series import InputFormatError, RunSeries, Snapshots, jam_events

__all__ = ["REQUIRED_BATCH_ARRAYS", "read_batch_result"]

#: Per-sample arrays of a result the analysis reads: name -> columns (None: m tethers,
#: 0: one value per sample).
_SERIES_COLUMNS: dict[str, int | None] = {
    "t": 0,
    "hub_euler": 3,
    "hub_omega": 3,
    "hub_mass": 0,
    "libration_in_plane": None,
    "libration_out_of_plane": None,
    "remote_unit_spin_rate": None,
    "deployed_length": None,
    "reel_rate": None,
    "tension_hub": None,
    "tension_remote_unit": None,
    "element_count": None,
    "jammed": None,
    "newton_iterations": 0,
    "residual": 0,
    "constraint_violation": 0,
    "control_torque": 3,
    "thrust": None,
}

#: Node-snapshot arrays the analysis reads (one row per node of every snapshot).
_SNAPSHOT_ARRAYS: tuple[str, ...] = (
    "snapshot_t",
    "snapshot_row_index",
    "node_tether",
    "node_index",
    "node_position_body",
    "node_tension",
)

#: Arrays a batch result must hold; a file lacking one is refused.
REQUIRED_BATCH_ARRAYS: tuple[str, ...] = tuple(_SERIES_COLUMNS) + _SNAPSHOT_ARRAYS


def read_batch_result(path: str | Path, label: str | None = None) -> RunSeries:
    """Read a result file of ``esail run`` and its summary JSON.

    Parameters
    ----------
    path : str or Path
        The NPZ file. Its summary is read from the same path with ``.json``;
        a missing or unreadable summary is warned about, not fatal.
    label : str, optional
        Legend label; default: the summary's ``case``, else the file stem.

    Returns
    -------
    RunSeries

    Raises
    ------
    InputFormatError
        If the file is not a readable NPZ, lacks one of
        :data:`REQUIRED_BATCH_ARRAYS`, or its arrays have inconsistent shapes.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, struct.error, zipfile.BadZipFile) as exc:
        raise InputFormatError(f"{p}: not a readable NPZ batch result ({exc})") from exc
    missing = [k for k in REQUIRED_BATCH_ARRAYS if k not in arrays]
    if missing:
        raise InputFormatError(
            f"{p}: not an esail batch result: missing arrays {', '.join(missing)}"
        )
    summary, notes = _read_summary(p.with_suffix(".json"))

    t = np.asarray(arrays["t"], dtype=float).reshape(-1)
    n = t.size
    if n == 0:
        raise InputFormatError(f"{p}: the result holds no time sample")
    m = int(np.shape(arrays["deployed_length"])[-1])
    a = {name: _checked(arrays[name], name, n, m if cols is None else cols, p)
         for name, cols in _SERIES_COLUMNS.items()}
    jammed = a["jammed"].astype(bool)
    case = summary.get("case")
    run = RunSeries(
        label=label or (str(case) if case else p.stem),
        source=p,
        kind="batch",
        t_s=t,
        hub_euler_rad=np.unwrap(a["hub_euler"], axis=0),
        hub_omega_radps=a["hub_omega"],
        hub_mass_kg=a["hub_mass"],
        deployed_length_m=a["deployed_length"],
        reel_rate_mps=a["reel_rate"],
        libration_in_plane_rad=a["libration_in_plane"],
        libration_out_of_plane_rad=a["libration_out_of_plane"],
        remote_unit_spin_rate_radps=a["remote_unit_spin_rate"],
        tension_hub_n=a["tension_hub"],
        tension_remote_unit_n=a["tension_remote_unit"],
        element_count=a["element_count"],
        control_torque_body_nm=a["control_torque"],
        thrust_n=a["thrust"],
        jammed=jammed,
        newton_iterations=a["newton_iterations"],
        residual=a["residual"],
        constraint_violation_m=a["constraint_violation"],
        snapshots=_snapshots(arrays, p),
        jam_events=jam_events(t, jammed),
        case=str(case) if case is not None else None,
        stop_reason=summary.get("stop_reason"),
        stop_time_s=_float(summary.get("stop_time_s"), float(t[-1])),
        wall_time_s=_float(summary.get("wall_time_s")),
        real_time_factor=_float(summary.get("real_time_factor")),
        notes=notes,
        summary=summary,
    )
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return run


def _read_summary(path: Path) -> tuple[dict[str, Any], list[str]]:
    """The summary JSON next to a result, and the notes on why it is missing."""
    if not path.exists():
        return {}, [f"{path}: no summary next to the result file"]
    try:
        return json.loads(path.read_text()), []
    except (OSError, json.JSONDecodeError) as exc:
        return {}, [f"{path}: summary unreadable ({exc})"]


def _float(value: Any, default: float = math.nan) -> float:
    """A JSON number as float; None (the batch's 'not measured') or malformed -> default."""
    try:
        return default if value is None else float(value)
    except (TypeError, ValueError):
        return default


def _checked(a: np.ndarray, name: str, n: int, columns: int, path: Path) -> np.ndarray:
    """Array ``name`` as float of shape (n,) (``columns`` 0) or (n, columns); bool kept."""
    want = (n,) if columns == 0 else (n, columns)
    if a.shape != want:
        raise InputFormatError(f"{path}: array {name} has shape {a.shape}, expected {want}")
    return a if a.dtype == bool else a.astype(float)


def _snapshots(arrays: dict[str, np.ndarray], path: Path) -> Snapshots:
    rows = arrays["snapshot_row_index"].astype(np.int64)
    r = rows.size
    for name in ("node_tether", "node_index", "node_tension"):
        _checked(arrays[name], name, r, 0, path)
    position = arrays["node_position_body"]
    if position.size != 3 * r:  # (R, 3); a run without snapshot writes it empty, (0,)
        raise InputFormatError(f"{path}: array node_position_body has shape "
                               f"{position.shape}, expected ({r}, 3)")
    return Snapshots(
        t_s=arrays["snapshot_t"].astype(float).reshape(-1),
        row_snapshot=rows,
        tether=arrays["node_tether"].astype(np.int64),
        node=arrays["node_index"].astype(np.int64),
        position_body_m=position.astype(float).reshape(r, 3),
        tension_n=arrays["node_tension"].astype(float),
    )
