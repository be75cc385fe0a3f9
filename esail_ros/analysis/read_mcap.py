"""Read an MCAP recording of the service, as the recorder (`esail_ros.nodes.recorder`) writes it.

The file (profile ``ros2``, ``cdr`` messages, ``ros2msg`` schemas) is decoded with
:mod:`mcap_ros2`, without rclpy. The recorder's conventions that the reader relies on:

* ``log_time`` is the simulation time of receipt (the latest /clock received), so a
  topic without a header (``/esail/fault/status``) is placed on the time axis by it;
* the ``esail_ros`` metadata record holds the wall-clock span of the messages
  (``wall_first_message_ns``, ``wall_last_message_ns``);
* the simulator's topics and /diagnostics keys are those of docs/service.md: joints
  ``tether_J``, ``tether_J/in_plane|out_of_plane``, ``remote_unit_J`` (J = 1..m), the
  cloud's ``tether`` field 1-based, diagnostics ``newton_iterations``, ``residual``,
  ``constraint_violation_m``, ``real_time_factor``, ``element_count_J``, ``jammed_J``,
  ``stop_reason`` (``none`` while running) and ``case``.

The file is read sequentially (`_SequentialRecords`): one that was not finished is read
up to its last complete record (`RecordingTruncatedWarning`), one with a damaged chunk
up to that chunk (`RecordingCorruptedWarning`, naming the chunk's byte offset).
"""

from __future__ import annotations

import math
import re
import struct
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from esail_ros.analysis.align import (
    axis_tolerance_ns,
    latest_at_or_before,
    match_nearest,
    stamp_period_ns,
    unwrap_finite_rows,
)
from esail_ros.analysis.series import (
    InputFormatError,
    RecordingCorruptedWarning,
    RecordingTruncatedWarning,
    RunSeries,
    Snapshots,
    jam_events,
)
from msgs_util import names, wire

__all__ = ["CLOUD_INTERVAL_S", "MCAP_MAGIC", "euler_zyx_from_quaternion", "read_recording"]

MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Node clouds kept from a recording: the first of every interval, s.
CLOUD_INTERVAL_S = 0.1

#: JointState topics, kept as their names and values.
_JOINT_TOPICS = (names.TETHER_REELS, names.TETHER_LIBRATION, names.REMOTE_UNITS,
                 names.CMD_THRUST)
#: Every topic the analysis reads.
_TOPICS_READ = frozenset(_JOINT_TOPICS + (names.HUB_ODOM, names.CMD_TORQUE, names.DIAGNOSTICS,
                                          names.FAULT_STATUS, names.TETHER_POINTS))
#: Fields of /esail/tethers/points the analysis reads (`msgs_util.conversions.point_cloud`).
_CLOUD_FIELDS = frozenset({"x", "y", "z", "tether", "node", "tension"})
_TETHER_NAME = re.compile(r"^tether_(\d+)$")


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




@dataclass
class _Samples:
    """The decoded samples of one topic, in file order (stamps and log times in ns)."""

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
    matched to it by stamp (`esail_ros.analysis.align`). Jams come from the
    ``jammed_J`` values of ``/diagnostics``; without them, from
    ``/esail/fault/status`` at its log time.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    label : str, optional
        Legend label; default: the case (from the diagnostics), else the file stem.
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
    p = Path(path)
    records = _SequentialRecords(p)
    topics, metadata, seen_topics, undecodable = _decode_topics(
        records, int(round(cloud_interval_s * 1e9)))
    notes = [f"{p}: topic {topic} skipped: {why}" for topic, why in sorted(undecodable.items())]
    cut_note = records.cut
    if not records.footer_seen and cut_note is None:
        cut_note = f"{p}: recording has no footer (not finished); read up to its end"
    if names.TETHER_REELS not in topics:
        found = ", ".join(sorted(seen_topics)) or "no topic"
        raise InputFormatError(
            f"{p}: not an esail recording: no {names.TETHER_REELS} message (the file has {found})"
        )
    run = _assemble(p, topics, metadata, notes, label)
    run.truncated = not records.footer_seen
    for note in notes:
        warnings.warn(note, UserWarning, stacklevel=2)
    if cut_note is not None:
        run.notes.insert(0, cut_note)
        category = RecordingCorruptedWarning if records.corrupted else RecordingTruncatedWarning
        warnings.warn(cut_note, category, stacklevel=2)
    return run


def service_topic(recorded: str) -> str | None:
    """The service's name (msgs_util.names) of a recorded topic, or None if the analysis
    does not read it. The service's topics are relative to its namespace (/esail by
    default, any with ``esail launch --namespace``): /esail/tethers/reels and
    /sail_b/tethers/reels are both tethers/reels; /diagnostics stays absolute."""
    if recorded in _TOPICS_READ:
        return recorded
    for name in _TOPICS_READ:
        if not name.startswith("/") and recorded.endswith("/" + name):
            return name
    return None


def _decode_topics(
    records: _SequentialRecords, cloud_interval_ns: int
) -> tuple[dict[str, _Samples], dict[str, str], set[str], dict[str, str]]:
    """Decode the messages of the topics the analysis reads, compacted (`_compact`).

    Returns the samples by topic, the metadata key/values, every topic of the file,
    and why a topic was skipped (a schema or message that does not decode).
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    decoders: dict[int, Any] = {}
    topics: dict[str, _Samples] = {}
    metadata: dict[str, str] = {}
    seen_topics: set[str] = set()
    undecodable: dict[str, str] = {}
    names_cache: dict[tuple[str, ...], tuple[str, ...]] = {}
    cloud_bins: set[int] = set()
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
            topic = service_topic(channel.topic) if channel is not None else None
            if topic is None:
                continue
            decoder = decoders.get(record.channel_id)
            if decoder is None:
                try:
                    decoder = factory.decoder_for(channel.message_encoding,
                                                  schemas.get(channel.schema_id))
                except Exception as exc:  # a schema the decoder cannot parse
                    undecodable[topic] = str(exc)
                    continue
                if decoder is None:
                    undecodable[topic] = f"encoding {channel.message_encoding!r} is not ros2/cdr"
                    continue
                decoders[record.channel_id] = decoder
            is_cloud = topic == names.TETHER_POINTS
            if is_cloud and cloud_interval_ns > 0:
                early = wire.cdr_stamp_ns(record.data)
                if early is not None and early // cloud_interval_ns in cloud_bins:
                    continue  # skip decoding a cloud of an interval already kept
            try:
                msg = decoder(record.data)
            except Exception as exc:  # one damaged message must not stop the read
                undecodable[topic] = f"message decode failed: {exc}"
                continue
            header = getattr(msg, "header", None)
            stamp_ns = (int(header.stamp.sec) * wire.NS_PER_S + int(header.stamp.nanosec)
                        if header is not None else -1)
            if is_cloud:
                bin_ns = stamp_ns // cloud_interval_ns if cloud_interval_ns > 0 else stamp_ns
                if bin_ns in cloud_bins:
                    continue  # a cloud in this interval is kept already
                cloud_bins.add(bin_ns)
            try:
                payload = _compact(topic, msg, names_cache)
            except (AttributeError, TypeError, ValueError) as exc:
                undecodable[topic] = f"unexpected content: {exc}"
                continue
            samples = topics.setdefault(topic, _Samples())
            samples.stamp_ns.append(stamp_ns)
            samples.log_ns.append(int(record.log_time))
            samples.msgs.append(payload)
    return topics, metadata, seen_topics, undecodable


def _compact(topic: str, msg: Any, names_cache: dict[tuple[str, ...], tuple[str, ...]]) -> Any:
    """The few fields the analysis uses, as plain tuples (small in memory)."""
    if topic in _JOINT_TOPICS:
        joint_names = tuple(str(n) for n in msg.name)
        return SimpleNamespace(
            name=names_cache.setdefault(joint_names, joint_names),
            position=tuple(msg.position),
            velocity=tuple(msg.velocity),
            effort=tuple(msg.effort),
        )
    if topic == names.HUB_ODOM:
        q, w = msg.pose.pose.orientation, msg.twist.twist.angular
        return (float(q.x), float(q.y), float(q.z), float(q.w)), (float(w.x), float(w.y),
                                                                  float(w.z))
    if topic == names.CMD_TORQUE:
        t = msg.wrench.torque
        return float(t.x), float(t.y), float(t.z)
    if topic == names.DIAGNOSTICS:
        # the key/values of every status in one map: the keys are distinct across
        # the simulator's statuses (level and message are each status's own)
        merged: dict[str, str] = {}
        for values in wire.diagnostic_values(msg).values():
            merged.update((k, v) for k, v in values.items() if k not in ("level", "message"))
        return merged
    if topic == names.FAULT_STATUS:
        return tuple(int(v) for v in msg.data)
    if topic == names.TETHER_POINTS:
        points = wire.point_cloud_array(msg)
        lacking = _CLOUD_FIELDS - set(points.dtype.names)
        if lacking:
            raise ValueError(f"cloud fields {sorted(points.dtype.names)} lack {sorted(lacking)}")
        return points.copy()  # off the message's buffer
    raise AssertionError(f"no compaction for {topic}")  # _TOPICS_READ lists only these


def _assemble(
    p: Path,
    topics: dict[str, _Samples],
    metadata: dict[str, str],
    notes: list[str],
    label: str | None,
) -> RunSeries:
    """The run's series on the time axis of the reels' stamps."""
    reels = topics[names.TETHER_REELS]
    t_ns, first = np.unique(np.asarray(reels.stamp_ns, dtype=np.int64), return_index=True)
    reels = _Samples(stamp_ns=[reels.stamp_ns[i] for i in first],
                     log_ns=[reels.log_ns[i] for i in first],
                     msgs=[reels.msgs[i] for i in first])  # sorted, duplicates dropped
    n = t_ns.size
    tol_ns = axis_tolerance_ns(t_ns)
    m = _tether_count(p, reels)
    tethers = [names.tether_joint_name(j) for j in range(m)]
    libration = [names.libration_joint_names(j) for j in range(m)]

    def joint(topic: str, joint_names: Sequence[str], attr: str) -> np.ndarray:
        return _joint_matrix(topics.get(topic), t_ns, tol_ns, joint_names, attr)

    # Commands answer the state of their stamp t_k and act over [t_k, t_k + T_c]:
    # shift them by one control period T_c (the odometry's tick) onto the state at
    # the end of the period they acted over, as the batch records them.
    odom = topics.get(names.HUB_ODOM)
    period_ns = stamp_period_ns(np.asarray(odom.stamp_ns)) if odom is not None else 0
    period_ns = period_ns or stamp_period_ns(t_ns)
    thrust = _joint_matrix(_shifted(topics.get(names.CMD_THRUST), period_ns), t_ns, tol_ns,
                           tethers, "effort")

    euler = np.full((n, 3), math.nan)
    omega = np.full((n, 3), math.nan)
    if odom is not None:
        mi, si = match_nearest(t_ns, np.asarray(odom.stamp_ns, dtype=np.int64), tol_ns)
        if mi.size:
            euler[mi] = euler_zyx_from_quaternion(np.array([odom.msgs[k][0] for k in si]))
            omega[mi] = [odom.msgs[k][1] for k in si]
    euler = unwrap_finite_rows(euler)

    torque = np.full((n, 3), math.nan)
    wrench = _shifted(topics.get(names.CMD_TORQUE), period_ns)
    if wrench is not None:
        mi, si = match_nearest(t_ns, np.asarray(wrench.stamp_ns, dtype=np.int64), tol_ns)
        if mi.size:
            torque[mi] = [wrench.msgs[k] for k in si]

    diag = _diagnostics(topics.get(names.DIAGNOSTICS), t_ns, tol_ns, m)
    jammed = _jammed(diag.jammed, topics.get(names.FAULT_STATUS), t_ns, m)
    case = diag.case

    t = t_ns.astype(float) * 1e-9
    wall = math.nan
    try:  # the recorder's wall-clock span (its log times are simulation times)
        wall_ns = int(metadata["wall_last_message_ns"]) - int(metadata["wall_first_message_ns"])
        if wall_ns > 0:
            wall = wall_ns * 1e-9
    except (KeyError, ValueError):
        pass  # not finished: the esail_ros record is written at the end
    # the whole run's real-time factor when its wall span is known; else the last one
    # /diagnostics reported (a 0.2 s window, noisy at the stop)
    rtf = diag.real_time_factor
    if math.isfinite(wall) and n > 1:
        rtf = (t[-1] - t[0]) / wall
    return RunSeries(
        label=label or (case if case else p.stem),
        source=p,
        kind="recording",
        t_s=t,
        hub_euler_rad=euler,
        hub_omega_radps=omega,
        hub_mass_kg=np.full(n, math.nan),  # not on the topics
        deployed_length_m=joint(names.TETHER_REELS, tethers, "position"),
        reel_rate_mps=joint(names.TETHER_REELS, tethers, "velocity"),
        libration_in_plane_rad=joint(names.TETHER_LIBRATION, [a for a, _ in libration],
                                     "position"),
        libration_out_of_plane_rad=joint(names.TETHER_LIBRATION, [b for _, b in libration],
                                         "position"),
        remote_unit_spin_rate_radps=joint(
            names.REMOTE_UNITS, [names.remote_unit_joint_name(j) for j in range(m)], "velocity"),
        tension_hub_n=joint(names.TETHER_REELS, tethers, "effort"),
        tension_remote_unit_n=joint(
            names.REMOTE_UNITS, [names.remote_unit_joint_name(j) for j in range(m)], "effort"),
        element_count=diag.element_count,
        control_torque_body_nm=torque,
        thrust_n=thrust,
        jammed=jammed,
        newton_iterations=diag.newton_iterations,
        residual=diag.residual,
        constraint_violation_m=diag.constraint_violation_m,
        snapshots=_cloud_snapshots(topics.get(names.TETHER_POINTS), m),
        jam_events=jam_events(t, jammed),
        case=case,
        stop_reason=diag.stop_reason,
        stop_time_s=float(t[-1]),
        wall_time_s=wall,
        real_time_factor=rtf,
        notes=notes,
        summary={**metadata, **diag.last_values},
    )


def _tether_count(p: Path, reels: _Samples) -> int:
    """m, from the reels' joint names, which must be ``tether_1 .. tether_m``."""
    numbers = {int(mt.group(1)) for msg in reels.msgs for name in msg.name
               if (mt := _TETHER_NAME.match(name))}
    if not numbers:
        raise InputFormatError(f"{p}: {names.TETHER_REELS} names no joint tether_J")
    if sorted(numbers) != list(range(1, len(numbers) + 1)):
        raise InputFormatError(f"{p}: {names.TETHER_REELS} names tethers {sorted(numbers)}, "
                               f"not 1..m")
    return len(numbers)


def _shifted(samples: _Samples | None, shift_ns: int) -> _Samples | None:
    """The topic with its stamps moved by ``shift_ns``."""
    if samples is None:
        return None
    return _Samples(stamp_ns=[t + shift_ns for t in samples.stamp_ns], log_ns=samples.log_ns,
                    msgs=samples.msgs)


def _joint_matrix(samples: _Samples | None, t_main_ns: np.ndarray, tol_ns: int,
                  joint_names: Sequence[str], attr: str) -> np.ndarray:
    """One JointState attribute on the time axis, (N, len(joint_names)), by joint name;
    NaN where the topic has no sample or the joint no value."""
    out = np.full((t_main_ns.size, len(joint_names)), math.nan)
    if samples is None:
        return out
    main_idx, src_idx = match_nearest(t_main_ns, np.asarray(samples.stamp_ns, dtype=np.int64),
                                      tol_ns)
    index_of: dict[tuple[str, ...], dict[str, int]] = {}
    for i, s in zip(main_idx, src_idx, strict=True):
        msg = samples.msgs[s]
        index = index_of.get(msg.name)
        if index is None:
            index = index_of[msg.name] = {name: k for k, name in enumerate(msg.name)}
        values = getattr(msg, attr)
        for c, name in enumerate(joint_names):
            k = index.get(name)
            if k is not None and k < len(values):
                out[i, c] = values[k]
    return out


@dataclass
class _Diagnostics:
    """What /diagnostics says, on the time axis (NaN where no status was matched)."""

    newton_iterations: np.ndarray
    residual: np.ndarray
    constraint_violation_m: np.ndarray
    element_count: np.ndarray
    jammed: np.ndarray  # 1.0 / 0.0 where jammed_J was reported, else NaN
    real_time_factor: float = math.nan
    stop_reason: str | None = None
    case: str | None = None
    last_values: dict[str, str] = field(default_factory=dict)


def _diagnostics(samples: _Samples | None, t_ns: np.ndarray, tol_ns: int, m: int) -> _Diagnostics:
    n = t_ns.size
    out = _Diagnostics(newton_iterations=np.full(n, math.nan), residual=np.full(n, math.nan),
                       constraint_violation_m=np.full(n, math.nan),
                       element_count=np.full((n, m), math.nan), jammed=np.full((n, m), math.nan))
    if samples is None:
        return out
    mi, si = match_nearest(t_ns, np.asarray(samples.stamp_ns, dtype=np.int64), tol_ns)
    row_of = dict(zip(si.tolist(), mi.tolist(), strict=True))
    for k, values in enumerate(samples.msgs):
        out.last_values.update(values)
        i = row_of.get(k)
        if i is not None:
            out.newton_iterations[i] = _number(values, "newton_iterations")
            out.residual[i] = _number(values, "residual")
            out.constraint_violation_m[i] = _number(values, "constraint_violation_m")
            for j in range(m):
                out.element_count[i, j] = _number(values, f"element_count_{j + 1}")
                flag = values.get(f"jammed_{j + 1}")
                if flag is not None:
                    out.jammed[i, j] = 1.0 if flag == "true" else 0.0
        rtf = _number(values, "real_time_factor")
        if math.isfinite(rtf):
            out.real_time_factor = rtf
        if values.get("stop_reason", "none") != "none":
            out.stop_reason = values["stop_reason"]
        if values.get("case"):
            out.case = values["case"]
    return out


def _number(values: dict[str, str], key: str) -> float:
    """A diagnostics value as float; NaN if absent or not a number."""
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def _jammed(from_diagnostics: np.ndarray, status: _Samples | None, t_ns: np.ndarray,
            m: int) -> np.ndarray:
    """Jam flags (N, m): /diagnostics' jammed_J carried forward over the samples without
    it; without any, /esail/fault/status (published on change) at its log time."""
    n = t_ns.size
    jammed = np.zeros((n, m), dtype=bool)
    if np.isfinite(from_diagnostics).any():
        for j in range(m):
            col = from_diagnostics[:, j]
            have = np.flatnonzero(np.isfinite(col))
            idx = latest_at_or_before(have, np.arange(n))
            ok = idx >= 0
            jammed[ok, j] = col[have[idx[ok]]] > 0.5
    elif status is not None and status.msgs:
        t_status = np.asarray(status.log_ns, dtype=np.int64)  # the recorder's sim time
        order = np.argsort(t_status, kind="stable")
        flags = np.zeros((order.size, m), dtype=bool)
        for r, k in enumerate(order):
            data = status.msgs[k][:m]
            flags[r, : len(data)] = np.asarray(data, dtype=bool)
        idx = latest_at_or_before(t_status[order], t_ns)
        have = idx >= 0
        jammed[have] = flags[idx[have]]
    return jammed


def _cloud_snapshots(samples: _Samples | None, m: int) -> Snapshots:
    """Node snapshots from /esail/tethers/points (its ``tether`` field 1-based)."""
    if samples is None or not samples.msgs:
        return Snapshots.empty()
    times, rows, tethers, nodes, positions, tensions = [], [], [], [], [], []
    for k in np.argsort(np.asarray(samples.stamp_ns, dtype=np.int64), kind="stable"):
        pts = samples.msgs[k]
        column = pts["tether"].astype(np.int64) - 1
        keep = (column >= 0) & (column < m)
        snap = len(times)
        times.append(samples.stamp_ns[k] * 1e-9)
        rows.append(np.full(int(keep.sum()), snap, dtype=np.int64))
        tethers.append(column[keep])
        nodes.append(pts["node"].astype(np.int64)[keep])
        positions.append(np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(float)[keep])
        tensions.append(pts["tension"].astype(float)[keep])
    return Snapshots(
        t_s=np.asarray(times),
        row_snapshot=np.concatenate(rows),
        tether=np.concatenate(tethers),
        node=np.concatenate(nodes),
        position_body_m=np.concatenate(positions).reshape(-1, 3),
        tension_n=np.concatenate(tensions),
    )
