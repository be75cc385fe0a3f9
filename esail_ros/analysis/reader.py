"""Read batch results (NPZ + JSON) and MCAP recordings into one time series.

Two sources describe the same deployment:

* a batch result written by ``esail run`` (:mod:`esail_ros.batch`): an NPZ file
  of arrays sampled on the run's time axis, plus a summary JSON next to it;
* an MCAP recording of the ROS service (profile ``ros2``, ``cdr`` messages,
  ``ros2msg`` schemas), decoded with :mod:`mcap_ros2` (no rclpy needed).

:func:`read_run` turns either into a :class:`RunSeries`, whose arrays have the
same names, shapes and SI units whatever the source. Tethers are indexed from 0
in arrays (``tether_1`` on the topics is column 0) and named from 1 in labels.

A recording that was not finished (the recorder killed, bytes cut off the end,
no footer) is read sequentially up to the last complete record, with a
:class:`RecordingTruncatedWarning`; one with a damaged chunk (its compressed data
or CRC wrong) is read up to that chunk, with a :class:`RecordingCorruptedWarning`
naming the chunk's byte offset; anything that is neither a recording nor a
result raises :class:`InputFormatError` naming the file.
"""

from __future__ import annotations

import json
import math
import re
import struct
import warnings
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = [
    "InputFormatError",
    "JamEvent",
    "RecordingCorruptedWarning",
    "RecordingTruncatedWarning",
    "REQUIRED_BATCH_ARRAYS",
    "RunSeries",
    "Snapshots",
    "TOPICS",
    "detect_format",
    "euler_zyx_from_quaternion",
    "read_batch_result",
    "read_recording",
    "read_run",
    "read_runs",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
ZIP_MAGIC = b"PK\x03\x04"

#: Topics of the service read from a recording (docs/service.md).
TOPICS = {
    "clock": "/clock",
    "odom": "/esail/hub/odom",
    "points": "/esail/tethers/points",
    "reels": "/esail/tethers/reels",
    "libration": "/esail/tethers/libration",
    "remote_units": "/esail/remote_units",
    "torque": "/esail/cmd/torque",
    "thrust": "/esail/cmd/thrust",
    "diagnostics": "/diagnostics",
    "fault_status": "/esail/fault/status",
    "fault_jam": "/esail/fault/jam",
}

#: Arrays a batch result must hold; a file lacking one is refused.
REQUIRED_BATCH_ARRAYS: tuple[str, ...] = (
    "t",
    "hub_euler",
    "hub_omega",
    "libration_in_plane",
    "libration_out_of_plane",
    "remote_unit_spin_rate",
    "deployed_length",
    "tension_hub",
    "tension_remote_unit",
    "newton_iterations",
    "residual",
    "constraint_violation",
)

#: Node-snapshot arrays of a batch result; all or none must be present.
SNAPSHOT_BATCH_ARRAYS: tuple[str, ...] = (
    "snapshot_t",
    "snapshot_row_index",
    "node_tether",
    "node_index",
    "node_position_body",
)

#: Node clouds kept from a recording: the first of every interval, s.
CLOUD_INTERVAL_S = 0.1

# PointField datatypes (sensor_msgs/PointField) -> numpy scalar codes.
_POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

_TETHER_NAME = re.compile(r"^tether_(\d+)$")
_LIBRATION_NAME = re.compile(r"^tether_(\d+)/(in_plane|out_of_plane)$")
_REMOTE_UNIT_NAME = re.compile(r"^remote_unit_(\d+)$")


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
        ``end_time``, ``wrap`` or ``step_failed`` (``None`` if not reported).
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


# --------------------------------------------------------------------------- detection


def detect_format(path: str | Path) -> str:
    """Say whether a file is an MCAP recording or an NPZ batch result.

    Parameters
    ----------
    path : str or Path
        File to inspect (its first 8 bytes are read). A directory holding
        exactly one ``.mcap`` file (a rosbag2 folder) is accepted as that file.

    Returns
    -------
    str
        ``"recording"`` or ``"batch"``.

    Raises
    ------
    InputFormatError
        If the file does not exist, is empty, or is neither format.
    """
    p = _resolve_input(Path(path))
    with p.open("rb") as f:
        head = f.read(8)
    if head.startswith(MCAP_MAGIC[:5]):
        return "recording"
    if head.startswith(ZIP_MAGIC):
        return "batch"
    if p.suffix == ".json" and p.with_suffix(".npz").exists():
        raise InputFormatError(
            f"{p}: this is a run summary; pass the result file {p.with_suffix('.npz')} instead"
        )
    raise InputFormatError(
        f"{p}: not an esail recording (MCAP) or batch result (NPZ); its first bytes are {head!r}"
    )


def _resolve_input(p: Path) -> Path:
    if p.is_dir():
        found = sorted(p.glob("*.mcap"))
        if len(found) != 1:
            raise InputFormatError(
                f"{p}: a directory is accepted only if it holds exactly one .mcap file "
                f"(found {len(found)})"
            )
        return found[0]
    if not p.exists():
        raise InputFormatError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise InputFormatError(f"{p}: the file is empty")
    return p


def read_run(path: str | Path, label: str | None = None) -> RunSeries:
    """Read a batch result or a recording, whichever ``path`` is.

    Parameters
    ----------
    path : str or Path
        NPZ batch result, MCAP recording, or a folder holding one MCAP file.
    label : str, optional
        Legend label; default: the case name, else the file stem.

    Returns
    -------
    RunSeries

    Raises
    ------
    InputFormatError
        If the file is neither, or lacks what the analysis needs.
    """
    p = _resolve_input(Path(path))
    kind = detect_format(p)
    if kind == "batch":
        return read_batch_result(p, label=label)
    return read_recording(p, label=label)


def read_runs(paths: Sequence[str | Path]) -> list[RunSeries]:
    """Read several inputs and give them distinct legend labels.

    Runs whose default labels collide (e.g. the batch result and the
    recording of the same case) are labelled by their file names instead.
    """
    runs = [read_run(p) for p in paths]
    labels = [r.label for r in runs]
    for r in runs:
        if labels.count(r.label) > 1:
            r.label = f"{r.label} ({r.source.name})"
    return runs


# --------------------------------------------------------------------------- batch


def read_batch_result(path: str | Path, label: str | None = None) -> RunSeries:
    """Read a result file of ``esail run`` and its summary JSON.

    Parameters
    ----------
    path : str or Path
        The NPZ file. Its summary is read from the same path with ``.json``;
        a missing summary is warned about, not fatal.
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

    notes: list[str] = []
    summary_path = p.with_suffix(".json")
    summary: dict[str, Any] = {}
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            notes.append(f"{summary_path}: summary unreadable ({exc})")
    else:
        notes.append(f"{summary_path}: no summary next to the result file")

    t = np.asarray(arrays["t"], dtype=float).reshape(-1)
    n = t.size
    if n == 0:
        raise InputFormatError(f"{p}: the result holds no time sample")
    deployed = _as_matrix(arrays["deployed_length"], n, None, "deployed_length", p)
    m = deployed.shape[1]

    def per_tether(name: str, default: float = math.nan) -> np.ndarray:
        if name in arrays:
            return _as_matrix(arrays[name], n, m, name, p)
        return np.full((n, m), default)

    def per_step(name: str) -> np.ndarray:
        if name in arrays:
            a = np.asarray(arrays[name], dtype=float).reshape(-1)
            if a.size != n:
                raise InputFormatError(f"{p}: array {name} has {a.size} samples, t has {n}")
            return a
        return np.full(n, math.nan)

    def vector3(name: str) -> np.ndarray:
        if name in arrays:
            return _as_matrix(arrays[name], n, 3, name, p)
        return np.full((n, 3), math.nan)

    jammed = (
        _as_matrix(arrays["jammed"], n, m, "jammed", p).astype(bool)
        if "jammed" in arrays
        else np.zeros((n, m), dtype=bool)
    )
    reel = per_tether("reel_rate")
    if "reel_rate" not in arrays and n > 1:
        reel = np.gradient(deployed, t, axis=0)

    snapshots = _batch_snapshots(arrays, p)
    case = summary.get("case")
    stop_time = _float(summary.get("stop_time_s"), float(t[-1]))
    run = RunSeries(
        label=label or (str(case) if case else p.stem),
        source=p,
        kind="batch",
        t_s=t,
        hub_euler_rad=np.unwrap(vector3("hub_euler"), axis=0),
        hub_omega_radps=vector3("hub_omega"),
        hub_mass_kg=per_step("hub_mass"),
        deployed_length_m=deployed,
        reel_rate_mps=reel,
        libration_in_plane_rad=per_tether("libration_in_plane"),
        libration_out_of_plane_rad=per_tether("libration_out_of_plane"),
        remote_unit_spin_rate_radps=per_tether("remote_unit_spin_rate"),
        tension_hub_n=per_tether("tension_hub"),
        tension_remote_unit_n=per_tether("tension_remote_unit"),
        element_count=per_tether("element_count"),
        control_torque_body_nm=vector3("control_torque"),
        thrust_n=per_tether("thrust"),
        jammed=jammed,
        newton_iterations=per_step("newton_iterations"),
        residual=per_step("residual"),
        constraint_violation_m=per_step("constraint_violation"),
        snapshots=snapshots,
        jam_events=_jam_events(t, jammed),
        case=str(case) if case is not None else None,
        stop_reason=summary.get("stop_reason"),
        stop_time_s=stop_time,
        wall_time_s=_float(summary.get("wall_time_s")),
        real_time_factor=_float(summary.get("real_time_factor")),
        notes=notes,
        summary=summary,
    )
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return run


def _float(value: Any, default: float = math.nan) -> float:
    """A JSON number as float; None, missing or malformed -> default."""
    try:
        return default if value is None else float(value)
    except (TypeError, ValueError):
        return default


def _as_matrix(a: Any, n: int, m: int | None, name: str, path: Path) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim == 1 and m in (None, 1):
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2 or arr.shape[0] != n or (m is not None and arr.shape[1] != m):
        want = f"({n}, {m if m is not None else 'm'})"
        raise InputFormatError(f"{path}: array {name} has shape {arr.shape}, expected {want}")
    return arr.astype(float) if arr.dtype != bool else arr


def _batch_snapshots(arrays: dict[str, np.ndarray], path: Path) -> Snapshots:
    present = [k for k in SNAPSHOT_BATCH_ARRAYS if k in arrays]
    if not present:
        return Snapshots.empty()
    if len(present) != len(SNAPSHOT_BATCH_ARRAYS):
        missing = sorted(set(SNAPSHOT_BATCH_ARRAYS) - set(present))
        raise InputFormatError(
            f"{path}: node snapshots are incomplete: missing arrays {', '.join(missing)}"
        )
    rows = np.asarray(arrays["snapshot_row_index"]).reshape(-1).astype(np.int64)
    r = rows.size
    pos = np.asarray(arrays["node_position_body"], dtype=float).reshape(r, 3)
    tension = (
        np.asarray(arrays["node_tension"], dtype=float).reshape(r)
        if "node_tension" in arrays
        else np.full(r, math.nan)
    )
    return Snapshots(
        t_s=np.asarray(arrays["snapshot_t"], dtype=float).reshape(-1),
        row_snapshot=rows,
        tether=np.asarray(arrays["node_tether"]).reshape(r).astype(np.int64),
        node=np.asarray(arrays["node_index"]).reshape(r).astype(np.int64),
        position_body_m=pos,
        tension_n=tension,
    )


def _jam_events(t_s: np.ndarray, jammed: np.ndarray) -> list[JamEvent]:
    events = []
    for j in range(jammed.shape[1]):
        hits = np.flatnonzero(jammed[:, j])
        if hits.size:
            events.append(JamEvent(t_s=float(t_s[hits[0]]), tether=j))
    return sorted(events, key=lambda e: e.t_s)


# --------------------------------------------------------------------------- recording


def euler_zyx_from_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles of unit quaternions (body to heliocentric).

    The attitude matrix is T_b2g = Rz(psi) Ry(theta) Rx(phi) (docs/model.md
    §2).

    Parameters
    ----------
    q_xyzw : ndarray, shape (N, 4)
        Quaternions (x, y, z, w); normalised here.

    Returns
    -------
    ndarray, shape (N, 3)
        (roll phi, pitch theta, yaw psi), rad, each in (-pi, pi].
    """
    q = np.asarray(q_xyzw, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    phi = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([phi, theta, psi])


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass
class _Topic:
    """Decoded samples of one topic, in file order."""

    stamp_ns: list[int] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    msgs: list[Any] = field(default_factory=list)


class _SequentialRecords:
    """Records of an MCAP file in file order, read without its summary section.

    Iterating stops quietly where the file is cut (a crashed recorder) or at the
    first damaged chunk (its data does not decompress, or its CRC does not match)
    and says so in ``cut`` (``corrupted`` for a damaged chunk); ``footer_seen``
    tells a finished file.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.footer_seen = False
        self.cut: str | None = None
        self.corrupted = False

    def __iter__(self) -> Iterator[Any]:
        from mcap.exceptions import McapError
        from mcap.records import Chunk, Footer
        from mcap.stream_reader import StreamReader, breakup_chunk

        damaged = _chunk_decode_errors()
        size = self.path.stat().st_size
        with self.path.open("rb") as f:
            # no record can be longer than the file: a cut length field must not
            # make the reader allocate gigabytes; chunks are opened here, so that a
            # damaged one is told apart from a cut file
            records = iter(StreamReader(f, record_size_limit=size, emit_chunks=True).records)
            while True:
                start = f.tell()
                try:
                    record = next(records)
                except StopIteration:
                    return
                except (McapError, EOFError, struct.error, ValueError, MemoryError) as exc:
                    if f.tell() <= len(MCAP_MAGIC):
                        raise InputFormatError(
                            f"{self.path}: not a readable MCAP file ({exc})"
                        ) from exc
                    self.cut = (
                        f"{self.path}: recording truncated or damaged near byte {f.tell()} of "
                        f"{size} ({type(exc).__name__}: {exc}); read up to the cut"
                    )
                    return
                if isinstance(record, Footer):
                    self.footer_seen = True
                if not isinstance(record, Chunk):
                    yield record
                    continue
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except damaged as exc:
                    self.corrupted = True
                    self.cut = (
                        f"{self.path}: recording corrupted: the chunk at byte {start} of "
                        f"{size} is damaged ({type(exc).__name__}: {exc}); read up to it"
                    )
                    return
                yield from inner


def _chunk_decode_errors() -> tuple[type[BaseException], ...]:
    """Exceptions of decompressing and splitting a damaged chunk (zstd, lz4, CRC, records)."""
    from mcap.exceptions import McapError

    errors: list[type[BaseException]] = [McapError, ValueError, RuntimeError, EOFError,
                                         MemoryError, struct.error]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # mcap reads zstd chunks only with it
        pass
    return tuple(errors)


def read_recording(
    path: str | Path, label: str | None = None, cloud_interval_s: float = CLOUD_INTERVAL_S
) -> RunSeries:
    """Read an MCAP recording of the esail service.

    The file is read sequentially (without its summary section), so a
    recording cut short by a crash is read up to its last complete record; a
    :class:`RecordingTruncatedWarning` says so. The time axis is the header
    stamp (simulation time) of ``/esail/tethers/reels``; other topics are
    matched to it by stamp. Jams come from the ``jammed_J`` values of
    ``/diagnostics``; without them, from ``/esail/fault/status``, which has no
    header: it takes the simulation time of the latest ``/clock`` sample
    logged before it.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    label : str, optional
        Legend label; default: the case (from the diagnostics or the file's
        metadata), else the file stem.
    cloud_interval_s : float
        Keep the first node cloud of every interval of this length (s of
        simulation time, aligned on multiples of it); 0 keeps every cloud.

    Returns
    -------
    RunSeries

    Raises
    ------
    InputFormatError
        If the file is not MCAP, not a ROS 2 recording, or holds none of the
        service's state topics.
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap_ros2.decoder import DecoderFactory

    p = Path(path)
    notes: list[str] = []
    wanted = set(TOPICS.values())
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    topics: dict[str, _Topic] = {}
    metadata: dict[str, str] = {}
    seen_topics: set[str] = set()
    undecodable: dict[str, str] = {}
    names_cache: dict[tuple[str, ...], tuple[str, ...]] = {}
    cloud_interval_ns = int(round(cloud_interval_s * 1e9))
    cloud_bins: set[int] = set()

    records = _SequentialRecords(p)
    for record in records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            seen_topics.add(record.topic)
        elif isinstance(record, Metadata):
            metadata.update(record.metadata)
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None or channel.topic not in wanted:
                continue
            decoder = decoders.get(record.channel_id)
            if decoder is None:
                schema = schemas.get(channel.schema_id)
                try:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                except Exception as exc:  # a schema the decoder cannot parse
                    undecodable[channel.topic] = str(exc)
                    decoder = None
                if decoder is None:
                    undecodable.setdefault(
                        channel.topic, f"encoding {channel.message_encoding!r} is not ros2/cdr"
                    )
                    continue
                decoders[record.channel_id] = decoder
            if channel.topic == TOPICS["points"] and cloud_interval_ns > 0:
                early = _cdr_header_stamp_ns(record.data)
                if early is not None and early // cloud_interval_ns in cloud_bins:
                    continue  # skip decoding a cloud of an interval already kept
            try:
                msg = decoder(record.data)
            except Exception as exc:  # one damaged message must not stop the read
                undecodable[channel.topic] = f"message decode failed: {exc}"
                continue
            header = getattr(msg, "header", None)
            stamp_ns = _stamp_ns(header) if header is not None else -1
            if channel.topic == TOPICS["points"]:
                bin_ns = stamp_ns // cloud_interval_ns if cloud_interval_ns > 0 else stamp_ns
                if bin_ns in cloud_bins:
                    continue  # a cloud in this interval is kept already
                cloud_bins.add(bin_ns)
            try:
                payload = _compact(channel.topic, msg, names_cache)
            except (AttributeError, TypeError, ValueError, InputFormatError) as exc:
                undecodable[channel.topic] = f"unexpected content: {exc}"
                continue
            bucket = topics.setdefault(channel.topic, _Topic())
            bucket.stamp_ns.append(stamp_ns)
            bucket.log_ns.append(int(record.log_time))
            bucket.msgs.append(payload)

    truncated = not records.footer_seen
    cut_note = records.cut
    if truncated and cut_note is None:
        cut_note = f"{p}: recording has no footer (not finished); read up to its end"
    for topic, why in sorted(undecodable.items()):
        notes.append(f"{p}: topic {topic} skipped: {why}")

    if TOPICS["reels"] not in topics:
        found = ", ".join(sorted(seen_topics)) or "no topic"
        raise InputFormatError(
            f"{p}: not an esail recording: no {TOPICS['reels']} message (the file has {found})"
        )
    run = _assemble_recording(p, topics, metadata, notes, label)
    run.truncated = truncated
    for note in notes:
        warnings.warn(note, UserWarning, stacklevel=2)
    if cut_note is not None:
        run.notes.insert(0, cut_note)
        category = RecordingCorruptedWarning if records.corrupted else RecordingTruncatedWarning
        warnings.warn(cut_note, category, stacklevel=2)
    return run


def _cdr_header_stamp_ns(data: bytes) -> int | None:
    """Stamp of a CDR message that starts with std_msgs/Header, without decoding it.

    The 4-byte encapsulation header is followed by the stamp (int32 sec,
    uint32 nanosec) in the byte order it names; None if it is not CDR.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def _compact(topic: str, msg: Any, names_cache: dict) -> Any:
    """The few fields the analysis uses, as plain tuples (small in memory)."""
    if topic in (TOPICS["reels"], TOPICS["libration"], TOPICS["remote_units"], TOPICS["thrust"]):
        names = tuple(str(n) for n in msg.name)
        names = names_cache.setdefault(names, names)
        return SimpleNamespace(
            name=names,
            position=tuple(msg.position),
            velocity=tuple(msg.velocity),
            effort=tuple(msg.effort),
        )
    if topic == TOPICS["odom"]:
        return (_quat(msg.pose.pose.orientation), _vec(msg.twist.twist.angular))
    if topic == TOPICS["torque"]:
        return _vec(msg.wrench.torque)
    if topic == TOPICS["diagnostics"]:
        return _diagnostic_values(msg)
    if topic == TOPICS["fault_status"]:
        return tuple(int(v) for v in msg.data)
    if topic == TOPICS["clock"]:
        return int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
    if topic == TOPICS["points"]:
        pts = _cloud_array(msg)
        return None if pts is None else pts.copy()
    if topic == TOPICS["fault_jam"]:
        return int(msg.data)
    return None


def _names_index(names: Sequence[str], pattern: re.Pattern[str]) -> dict[tuple, int]:
    out: dict[tuple, int] = {}
    for i, name in enumerate(names):
        mt = pattern.match(name)
        if mt:
            out[tuple(mt.groups())] = i
    return out


def _align(t_main_ns: np.ndarray, t_src_ns: np.ndarray, tol_ns: int) -> tuple[np.ndarray, ...]:
    """Match every main sample with the source sample closest in stamp.

    A main sample gets a source sample only if their stamps differ by at
    most ``tol_ns`` and by at most a quarter of the source's own spacing; a
    source published faster than the main axis (odometry at every control
    tick) thus gives the sample at the same stamp, never a neighbour.

    Returns
    -------
    (ndarray, ndarray)
        Main indices and the matching source indices (into ``t_src_ns`` as
        given, which need not be sorted).
    """
    empty = np.zeros(0, dtype=np.int64)
    if t_src_ns.size == 0 or t_main_ns.size == 0:
        return empty, empty
    order = np.argsort(t_src_ns, kind="stable")
    src = t_src_ns[order]
    steps = np.diff(src)
    steps = steps[steps > 0]
    if steps.size:
        tol_ns = min(tol_ns, max(1, int(0.25 * np.median(steps))))
    pos = np.searchsorted(src, t_main_ns)
    lo = np.clip(pos - 1, 0, src.size - 1)
    hi = np.clip(pos, 0, src.size - 1)
    pick = np.where(np.abs(src[hi] - t_main_ns) < np.abs(src[lo] - t_main_ns), hi, lo)
    ok = np.abs(src[pick] - t_main_ns) <= tol_ns
    return np.flatnonzero(ok), order[pick[ok]]


def _joint_matrix(
    bucket: _Topic | None,
    t_main_ns: np.ndarray,
    tol_ns: int,
    pattern: re.Pattern[str],
    keys: Sequence[tuple],
    attr: str,
) -> np.ndarray:
    """Gather one JointState attribute into (N, len(keys)) by joint name."""
    out = np.full((t_main_ns.size, len(keys)), math.nan)
    if bucket is None:
        return out
    stamps = np.asarray(bucket.stamp_ns, dtype=np.int64)
    main_idx, src_idx = _align(t_main_ns, stamps, tol_ns)
    cache: dict[tuple[str, ...], dict[tuple, int]] = {}
    for i, s in zip(main_idx, src_idx, strict=True):
        msg = bucket.msgs[s]
        names = tuple(msg.name)
        index = cache.get(names)
        if index is None:
            index = cache[names] = _names_index(names, pattern)
        values = getattr(msg, attr)
        for c, key in enumerate(keys):
            k = index.get(key)
            if k is not None and k < len(values):
                out[i, c] = values[k]
    return out


def _assemble_recording(
    p: Path,
    topics: dict[str, _Topic],
    metadata: dict[str, str],
    notes: list[str],
    label: str | None,
) -> RunSeries:
    reels = topics[TOPICS["reels"]]
    stamps = np.asarray(reels.stamp_ns, dtype=np.int64)
    t_ns, first = np.unique(stamps, return_index=True)  # sorted, duplicates dropped
    reels = _Topic(
        stamp_ns=[reels.stamp_ns[i] for i in first],
        log_ns=[reels.log_ns[i] for i in first],
        msgs=[reels.msgs[i] for i in first],
    )
    n = t_ns.size
    tol_ns = int(max(1, 0.25 * np.median(np.diff(t_ns)))) if n > 1 else 1

    tether_ids: set[int] = set()
    for msg in reels.msgs:
        for name in msg.name:
            mt = _TETHER_NAME.match(name)
            if mt:
                tether_ids.add(int(mt.group(1)))
    if not tether_ids:
        raise InputFormatError(f"{p}: {TOPICS['reels']} names no joint tether_J")
    ids = sorted(tether_ids)
    if ids != list(range(1, len(ids) + 1)):
        notes.append(f"{p}: tether numbers {ids} are not 1..m; columns follow their order")
    m = len(ids)
    tk = [(str(j),) for j in ids]

    def joint(topic: str, pattern: re.Pattern[str], keys: Sequence[tuple], attr: str):
        return _joint_matrix(topics.get(TOPICS[topic]), t_ns, tol_ns, pattern, keys, attr)

    deployed = joint("reels", _TETHER_NAME, tk, "position")
    reel_rate = joint("reels", _TETHER_NAME, tk, "velocity")
    tension_hub = joint("reels", _TETHER_NAME, tk, "effort")
    alpha = joint("libration", _LIBRATION_NAME, [(str(j), "in_plane") for j in ids], "position")
    beta = joint("libration", _LIBRATION_NAME, [(str(j), "out_of_plane") for j in ids], "position")
    spin = joint("remote_units", _REMOTE_UNIT_NAME, tk, "velocity")
    tension_ru = joint("remote_units", _REMOTE_UNIT_NAME, tk, "effort")
    # Commands answer the state of their stamp t_k and act over [t_k, t_k + T_c]:
    # shift them by one control period T_c (the odometry's tick) onto the state at
    # the end of the period they acted over, as the batch records them.
    period_ns = _tick_ns(topics.get(TOPICS["odom"]), t_ns)
    thrust = _joint_matrix(
        _shifted(topics.get(TOPICS["thrust"]), period_ns), t_ns, tol_ns, _TETHER_NAME, tk, "effort"
    )

    euler = np.full((n, 3), math.nan)
    omega = np.full((n, 3), math.nan)
    odom = topics.get(TOPICS["odom"])
    if odom is not None:
        s = np.asarray(odom.stamp_ns, dtype=np.int64)
        mi, si = _align(t_ns, s, tol_ns)
        q = np.array([odom.msgs[k][0] for k in si]).reshape(-1, 4)
        w = np.array([odom.msgs[k][1] for k in si]).reshape(-1, 3)
        if mi.size:
            euler[mi] = euler_zyx_from_quaternion(q)
            omega[mi] = w
    euler = _unwrap_nan(euler)

    torque = np.full((n, 3), math.nan)
    wrench = _shifted(topics.get(TOPICS["torque"]), period_ns)
    if wrench is not None:
        s = np.asarray(wrench.stamp_ns, dtype=np.int64)
        mi, si = _align(t_ns, s, tol_ns)
        if mi.size:
            torque[mi] = np.array([wrench.msgs[k] for k in si])

    diag_keys: dict[str, Any] = {}
    newton = np.full(n, math.nan)
    residual = np.full(n, math.nan)
    violation = np.full(n, math.nan)
    rtf_values: list[float] = []
    stop_reason: str | None = None
    case: str | None = metadata.get("case")
    element_count = np.full((n, m), math.nan)
    jammed_diag = np.full((n, m), math.nan)  # 1/0 where /diagnostics says, else NaN
    diag = topics.get(TOPICS["diagnostics"])
    if diag is not None:
        s = np.asarray(diag.stamp_ns, dtype=np.int64)
        mi, si = _align(t_ns, s, tol_ns)
        where = dict(zip(si.tolist(), mi.tolist(), strict=True))
        for k, values in enumerate(diag.msgs):
            diag_keys.update(values)
            i = where.get(k)
            if i is not None:
                newton[i] = _number(values, "newton_iterations", newton[i])
                residual[i] = _number(values, "residual", residual[i])
                violation[i] = _number(values, "constraint_violation", violation[i])
                for j in range(m):
                    element_count[i, j] = _number(
                        values, f"element_count_{ids[j]}", element_count[i, j]
                    )
                    flag = values.get(f"jammed_{ids[j]}")
                    if flag is not None:
                        jammed_diag[i, j] = 1.0 if flag.strip().lower() in ("true", "1") else 0.0
            rtf = _number(values, "real_time_factor", math.nan)
            if math.isfinite(rtf):
                rtf_values.append(rtf)
            reason = values.get("stop_reason")
            if reason not in (None, "", "none", "None", "running"):
                stop_reason = str(reason)
            if values.get("case"):
                case = str(values["case"])

    jammed = np.zeros((n, m), dtype=bool)
    status = topics.get(TOPICS["fault_status"])
    if np.isfinite(jammed_diag).any():
        # /diagnostics reports jammed_J with every state sample: forward-fill the gaps
        for j in range(m):
            col = jammed_diag[:, j]
            have = np.flatnonzero(np.isfinite(col))
            idx = np.searchsorted(have, np.arange(n), side="right") - 1
            ok = idx >= 0
            jammed[ok, j] = col[have[idx[ok]]] > 0.5
    elif status is not None and status.msgs:
        t_status = _log_to_sim_ns(topics.get(TOPICS["clock"]), status.log_ns, reels)
        order = np.argsort(t_status, kind="stable")
        flags = np.zeros((len(order), m), dtype=bool)
        for r, k in enumerate(order):
            data = list(status.msgs[k])[:m]
            flags[r, : len(data)] = np.asarray(data, dtype=bool)
        idx = np.searchsorted(t_status[order], t_ns, side="right") - 1
        have = idx >= 0
        jammed[have] = flags[idx[have]]

    snapshots = _cloud_snapshots(topics.get(TOPICS["points"]), ids, notes, p)

    t = t_ns.astype(float) * 1e-9
    wall = math.nan
    try:  # the recorder's wall-clock span (its log times are simulation times)
        wall_ns = int(metadata["wall_last_message_ns"]) - int(metadata["wall_first_message_ns"])
    except (KeyError, ValueError):
        # other writers: log time = receive time on the wall clock
        wall_ns = reels.log_ns[-1] - reels.log_ns[0] if len(reels.log_ns) > 1 else 0
    if wall_ns > 0:
        wall = wall_ns * 1e-9
    # the whole run's real-time factor when its wall span is known; else the last one
    # /diagnostics reported (a 0.2 s window, noisy at the stop)
    rtf = rtf_values[-1] if rtf_values else math.nan
    if math.isfinite(wall) and n > 1 and t[-1] > t[0]:
        rtf = (t[-1] - t[0]) / wall
    return RunSeries(
        label=label or (case if case else p.stem),
        source=p,
        kind="recording",
        t_s=t,
        hub_euler_rad=euler,
        hub_omega_radps=omega,
        hub_mass_kg=np.full(n, math.nan),
        deployed_length_m=deployed,
        reel_rate_mps=reel_rate,
        libration_in_plane_rad=alpha,
        libration_out_of_plane_rad=beta,
        remote_unit_spin_rate_radps=spin,
        tension_hub_n=tension_hub,
        tension_remote_unit_n=tension_ru,
        element_count=element_count,
        control_torque_body_nm=torque,
        thrust_n=thrust,
        jammed=jammed,
        newton_iterations=newton,
        residual=residual,
        constraint_violation_m=violation,
        snapshots=snapshots,
        jam_events=_jam_events(t, jammed),
        case=case,
        stop_reason=stop_reason,
        stop_time_s=float(t[-1]),
        wall_time_s=wall,
        real_time_factor=rtf,
        notes=notes,
        summary={**metadata, **diag_keys},
    )


def _tick_ns(odom: _Topic | None, t_main_ns: np.ndarray) -> int:
    """Control period of a recording, ns: the odometry's stamp spacing (every tick)."""
    for stamps in (odom.stamp_ns if odom is not None else [], t_main_ns):
        u = np.unique(np.asarray(stamps, dtype=np.int64))
        if u.size > 1:
            return int(np.median(np.diff(u)))
    return 0


def _shifted(bucket: _Topic | None, shift_ns: int) -> _Topic | None:
    """The topic with its stamps moved by ``shift_ns``."""
    if bucket is None:
        return None
    return _Topic(
        stamp_ns=[t + shift_ns for t in bucket.stamp_ns], log_ns=bucket.log_ns, msgs=bucket.msgs
    )


def _quat(q: Any) -> tuple[float, float, float, float]:
    return (float(q.x), float(q.y), float(q.z), float(q.w))


def _vec(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _unwrap_nan(a: np.ndarray) -> np.ndarray:
    """np.unwrap along time, skipping rows with NaN."""
    out = a.copy()
    ok = np.all(np.isfinite(a), axis=1)
    if ok.any():
        out[ok] = np.unwrap(a[ok], axis=0)
    return out


def _normalise_key(key: str) -> str:
    k = re.sub(r"[^a-z0-9]+", "_", key.strip().lower()).strip("_")
    aliases = {
        "newton_iters": "newton_iterations",
        "iterations": "newton_iterations",
        "rtf": "real_time_factor",
        "realtime_factor": "real_time_factor",
        "constraint_violation_m": "constraint_violation",
        "residual_rms": "residual",
    }
    return aliases.get(k, k)


def _diagnostic_values(msg: Any) -> dict[str, str]:
    """Key/values of every status of a DiagnosticArray, keys normalised."""
    out: dict[str, str] = {}
    for status in getattr(msg, "status", []):
        for kv in status.values:
            out[_normalise_key(kv.key)] = kv.value
    return out


def _number(values: dict[str, str], key: str, default: float) -> float:
    raw = values.get(key)
    if raw is None:
        return default
    try:
        return float(raw)
    except ValueError:
        return default


def _log_to_sim_ns(clock: _Topic | None, log_ns: Sequence[int], reels: _Topic) -> np.ndarray:
    """Simulation time of messages without a header, from their log time.

    Uses the latest /clock sample logged at or before each message, else the
    latest reels sample; before any, the first sample's time.
    """
    ref = clock if clock is not None and clock.msgs else None
    if ref is not None:
        ref_log = np.asarray(ref.log_ns, dtype=np.int64)
        ref_sim = np.array(
            ref.msgs,
            dtype=np.int64,
        )
    else:
        ref_log = np.asarray(reels.log_ns, dtype=np.int64)
        ref_sim = np.asarray(reels.stamp_ns, dtype=np.int64)
    order = np.argsort(ref_log, kind="stable")
    ref_log, ref_sim = ref_log[order], ref_sim[order]
    idx = np.searchsorted(ref_log, np.asarray(log_ns, dtype=np.int64), side="right") - 1
    return ref_sim[np.clip(idx, 0, None)]


def _cloud_snapshots(
    bucket: _Topic | None, ids: Sequence[int], notes: list[str], path: Path
) -> Snapshots:
    """Node snapshots from /esail/tethers/points (PointCloud2)."""
    if bucket is None or not bucket.msgs:
        return Snapshots.empty()
    column = {j: c for c, j in enumerate(ids)}
    order = np.argsort(np.asarray(bucket.stamp_ns, dtype=np.int64), kind="stable")
    times, rows, tethers, nodes, positions, tensions = [], [], [], [], [], []
    lookup = np.full(max(ids) + 2, -1, dtype=np.int64)
    for j, c in column.items():
        lookup[j] = c
    for k in order:
        pts = bucket.msgs[k]
        if pts is None:
            continue
        raw_tether = np.asarray(pts["tether"]).astype(np.int64)
        # tether field: 1-based like the topic names (tether_1 is column 0)
        if raw_tether.size and raw_tether.min() == 0 and 0 not in column:
            mapped = raw_tether  # a 0-based field: already a column index
        else:
            ok = (raw_tether >= 0) & (raw_tether < lookup.size)
            mapped = np.where(ok, lookup[np.clip(raw_tether, 0, lookup.size - 1)], -1)
        keep = mapped >= 0
        snap = len(times)
        times.append(bucket.stamp_ns[k] * 1e-9)
        rows.append(np.full(int(keep.sum()), snap, dtype=np.int64))
        tethers.append(mapped[keep])
        nodes.append(np.asarray(pts["node"]).astype(np.int64)[keep])
        positions.append(np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(float)[keep])
        tensions.append(
            np.asarray(pts["tension"], dtype=float)[keep]
            if "tension" in pts.dtype.names
            else np.full(int(keep.sum()), math.nan)
        )
    if not times:
        return Snapshots.empty()
    return Snapshots(
        t_s=np.asarray(times),
        row_snapshot=np.concatenate(rows),
        tether=np.concatenate(tethers),
        node=np.concatenate(nodes),
        position_body_m=np.concatenate(positions).reshape(-1, 3),
        tension_n=np.concatenate(tensions),
    )


def _cloud_array(msg: Any) -> np.ndarray | None:
    """Structured array of a PointCloud2's points (fields by name)."""
    names, formats, offsets = [], [], []
    for f in msg.fields:
        code = _POINTFIELD_DTYPES.get(int(f.datatype))
        if code is None:
            raise InputFormatError(f"field {f.name} has unknown datatype {f.datatype}")
        if int(getattr(f, "count", 1)) not in (0, 1):
            continue
        names.append(str(f.name))
        formats.append((">" if msg.is_bigendian else "<") + code)
        offsets.append(int(f.offset))
    need = {"x", "y", "z", "tether", "node"}
    if not need.issubset(names):
        raise InputFormatError(f"fields {sorted(names)} lack {sorted(need - set(names))}")
    count = int(msg.width) * int(msg.height)
    if count == 0:
        return None
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)}
    )
    data = bytes(msg.data)
    row_step = int(msg.row_step) or int(msg.point_step) * int(msg.width)
    if msg.height > 1 and row_step != int(msg.point_step) * int(msg.width):
        rows = [
            np.frombuffer(data, dtype=dtype, count=int(msg.width), offset=r * row_step)
            for r in range(int(msg.height))
        ]
        return np.concatenate(rows)
    if len(data) < count * int(msg.point_step):
        raise InputFormatError(f"cloud holds {len(data)} bytes for {count} points")
    return np.frombuffer(data, dtype=dtype, count=count)
