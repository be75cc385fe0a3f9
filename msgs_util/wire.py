"""Wire-format helpers shared by the recorder, the nodes and the analysis reader.

No rclpy and no message package is imported here, so that the offline analysis
(`esail_ros.analysis`) can use them on messages decoded by ``mcap_ros2``. The
message arguments are duck-typed: an rclpy message and an ``mcap_ros2`` decoded
object of the same type both work.

* `cdr_stamp_ns`: the stamp at the start of a serialized message, without
  deserializing it (the recorder's ``publish_time``, the reader's cloud skipping);
* `point_cloud_dtype`, `point_cloud_array`: a ``sensor_msgs/PointCloud2`` as a
  numpy structured array, fields by name;
* `diagnostic_values`: the key/values of a ``diagnostic_msgs/DiagnosticArray``;
* `odometry_from_cdr`: stamp, pose and twist of a serialized ``nav_msgs/Odometry``
  (the controller's input at every tick, read without deserializing it: rclpy's
  deserialization builds both 36-element covariances, ~100 us per message);
* `clock_cdr`, `odometry_cdr`, `wrench_stamped_cdr`, `joint_state_cdr`: the CDR bytes
  rclpy would serialize for the messages of every control tick, each from one
  precomputed `struct` layout (published raw: a typed fill and publish costs 10-40x
  more in Python, and on a busy 2-core machine each of them is on the lockstep's
  round trip); `velocity_in_body` is the odometry's twist;
* `wrench_stamped_from_cdr`, `joint_state_from_cdr`: the commands as the simulator
  reads them at every tick (None for what is not plain CDR: the caller falls back to
  rclpy's deserialization).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

NS_PER_S = 1_000_000_000

#: CDR encapsulation headers (representation id, options) that rmw writes before the
#: payload: plain CDR (XCDR1) big and little endian.
ENCAPSULATION_CDR_BE = b"\x00\x00\x00\x00"
ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"

#: sensor_msgs/PointField datatype constants -> numpy scalar codes (without byte order).
POINTFIELD_NUMPY: dict[int, str] = {
    1: "i1",  # INT8
    2: "u1",  # UINT8
    3: "i2",  # INT16
    4: "u2",  # UINT16
    5: "i4",  # INT32
    6: "u4",  # UINT32
    7: "f4",  # FLOAT32
    8: "f8",  # FLOAT64
}


def cdr_stamp_ns(data: bytes) -> int | None:
    """Stamp at the start of a CDR payload whose type begins with a Header or Time, ns.

    After the 4-byte encapsulation header come ``int32 sec, uint32 nanosec`` in the
    byte order the header names (``std_msgs/Header``, ``builtin_interfaces/Time``,
    ``rosgraph_msgs/Clock``). Whether the type starts so is the caller's to know
    (`msgs_util.schemas.header_stamp_offset`).

    Returns
    -------
    int or None
        ``sec * 1e9 + nanosec``; None if ``data`` is shorter than 12 bytes or its
        encapsulation is not plain CDR.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * NS_PER_S + nanosec


def point_cloud_dtype(fields: Any, point_step: int, is_bigendian: bool) -> np.dtype:
    """numpy dtype of one point of a PointCloud2 with these ``fields``.

    Parameters
    ----------
    fields : sequence of PointField-like objects (``name``, ``offset``, ``datatype``,
        ``count``); a field of count > 1 becomes a sub-array.
    point_step : bytes per point (the dtype's itemsize; padding is kept).
    is_bigendian : byte order of the data.

    Raises
    ------
    ValueError
        If a field has a datatype that is not a PointField constant; it names the field.
    """
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in fields:
        code = POINTFIELD_NUMPY.get(int(f.datatype))
        if code is None:
            raise ValueError(f"PointCloud2 field {f.name!r}: unknown datatype {f.datatype}")
        count = int(f.count)
        names.append(str(f.name))
        formats.append(order + code if count <= 1 else (order + code, (count,)))
        offsets.append(int(f.offset))
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": int(point_step)})


def point_cloud_array(msg: Any) -> np.ndarray:
    """Points of a PointCloud2 as a structured array (fields by name), shape (width*height,).

    A view on the message's data (read-only); copy it to keep it beyond the message.

    Raises
    ------
    ValueError
        If a field's datatype is unknown, rows are padded (``row_step`` larger than
        ``point_step * width``, which no writer of the service makes), or the data is
        shorter than the points it announces.
    """
    width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
    dtype = point_cloud_dtype(msg.fields, step, bool(msg.is_bigendian))
    count = width * height
    if height > 1 and int(msg.row_step) != step * width:
        raise ValueError(f"PointCloud2: padded rows (row_step {msg.row_step}, "
                         f"point_step {step} x width {width}) are not supported")
    data = bytes(msg.data)
    if len(data) < count * step:
        raise ValueError(f"PointCloud2: {len(data)} bytes of data for {count} points of "
                         f"{step} bytes")
    return np.frombuffer(data, dtype=dtype, count=count)


def diagnostic_values(msg: Any) -> dict[str, dict[str, str]]:
    """``{status name: {key: value}}`` of a DiagnosticArray, plus ``level`` and ``message``.

    ``level`` is the status level as a decimal string (``"0"`` OK .. ``"3"`` STALE;
    rclpy gives the ``byte`` field as bytes, mcap_ros2 as an int).
    """
    out: dict[str, dict[str, str]] = {}
    for st in msg.status:
        level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
        values = {str(kv.key): str(kv.value) for kv in st.values}
        values["level"] = str(int(level))
        values["message"] = str(st.message)
        out[str(st.name)] = values
    return out


class OdometryFields(NamedTuple):
    """What the service reads of a ``nav_msgs/Odometry``: ``stamp_ns`` (header stamp, ns),
    ``position_m`` and ``quaternion_xyzw`` (``pose.pose``), ``velocity_mps`` and
    ``omega_radps`` (``twist.twist`` linear and angular, in the child frame)."""

    stamp_ns: int
    position_m: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    velocity_mps: tuple[float, float, float]
    omega_radps: tuple[float, float, float]


#: float64 of ``pose.pose`` (7) and, 36 covariance values on, of ``twist.twist`` (6).
_POSE = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")
_POSE_BE = struct.Struct(">7d")
_TWIST_BE = struct.Struct(">6d")
_COVARIANCE_BYTES = 36 * 8


def odometry_from_cdr(data: bytes) -> OdometryFields | None:
    """Stamp, pose and twist of the CDR (XCDR1, either byte order) of a nav_msgs/Odometry.

    After the encapsulation header: the stamp (int32 sec, uint32 nanosec), the header's
    frame id and the child frame id (uint32 length counting the NUL, the bytes, each
    4-aligned), then 8-aligned float64: ``pose.pose`` (7), its covariance (36),
    ``twist.twist`` (6). Alignment counts from after the encapsulation header.

    Returns None if ``data`` is not plain CDR or too short for the fields.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    little = data[1] == 1
    order = "<" if little else ">"
    body = memoryview(data)[4:]
    try:
        sec, nanosec = struct.unpack_from(order + "iI", body, 0)
        offset = 8
        for _ in range(2):  # header.frame_id, child_frame_id
            offset += -offset % 4
            (length,) = struct.unpack_from(order + "I", body, offset)
            offset += 4 + length
        offset += -offset % 8
        pose = (_POSE if little else _POSE_BE).unpack_from(body, offset)
        twist = (_TWIST if little else _TWIST_BE).unpack_from(
            body, offset + _POSE.size + _COVARIANCE_BYTES)
    except struct.error:
        return None
    return OdometryFields(sec * NS_PER_S + nanosec, pose[0:3], pose[3:7], twist[0:3],
                          twist[3:6])


class _Layout:
    """The struct format of one XCDR1 little-endian message, field by field; alignment
    counts from after the encapsulation header, padding is written as pad bytes."""

    def __init__(self) -> None:
        self.parts = ["<"]
        self.size = 0

    def field(self, code: str, size: int, count: int = 1) -> None:
        pad = -self.size % size
        if pad:
            self.parts.append(f"{pad}x")
            self.size += pad
        self.parts.append(f"{count}{code}")
        self.size += size * count

    def string(self, text: str) -> bytes:
        """A string field (uint32 length counting the NUL, the bytes); its packed value."""
        data = text.encode("utf-8") + b"\x00"
        self.field("I", 4)
        self.parts.append(f"{len(data)}s")
        self.size += len(data)
        return data

    def float64s(self, count: int) -> None:
        """A sequence<float64>: its length, then (8-aligned, if any) the values."""
        self.field("I", 4)
        if count:
            self.field("d", 8, count)

    def build(self) -> struct.Struct:
        return struct.Struct("".join(self.parts))


_TIME = struct.Struct("<iI")
_ZERO_COVARIANCE = bytes(36 * 8)


def _sec_nanosec(stamp_ns: int) -> tuple[int, int]:
    return divmod(int(stamp_ns), NS_PER_S)


def clock_cdr(stamp_ns: int) -> bytes:
    """CDR of ``rosgraph_msgs/Clock`` at ``stamp_ns`` (simulation time, ns)."""
    return ENCAPSULATION_CDR_LE + _TIME.pack(*_sec_nanosec(stamp_ns))


@functools.lru_cache(maxsize=8)
def _odometry_layout(frame_id: str, child_frame_id: str) -> tuple[struct.Struct, bytes, bytes]:
    lay = _Layout()
    lay.field("i", 4)
    lay.field("I", 4)
    frame, child = lay.string(frame_id), lay.string(child_frame_id)
    lay.field("d", 8, 7)  # pose.pose
    lay.parts.append(f"{len(_ZERO_COVARIANCE)}s")  # pose.covariance (8-aligned already)
    lay.size += len(_ZERO_COVARIANCE)
    lay.field("d", 8, 6)  # twist.twist
    lay.parts.append(f"{len(_ZERO_COVARIANCE)}s")
    lay.size += len(_ZERO_COVARIANCE)
    return lay.build(), frame, child


def odometry_cdr(stamp_ns: int, frame_id: str, child_frame_id: str,
                 position_m: Sequence[float], quaternion_xyzw: Sequence[float],
                 velocity_mps: Sequence[float], omega_radps: Sequence[float]) -> bytes:
    """CDR of a ``nav_msgs/Odometry`` with zero covariances (what the simulator sends).

    ``velocity_mps`` and ``omega_radps`` are the twist, in the child frame; the bytes are
    those of rclpy's ``serialize_message`` of the same message (tests/ros/test_wire.py).
    """
    layout, frame, child = _odometry_layout(frame_id, child_frame_id)
    return ENCAPSULATION_CDR_LE + layout.pack(
        *_sec_nanosec(stamp_ns), len(frame), frame, len(child), child,
        *position_m, *quaternion_xyzw, _ZERO_COVARIANCE, *velocity_mps, *omega_radps,
        _ZERO_COVARIANCE)


def velocity_in_body(quaternion_xyzw: Sequence[float],
                     velocity_mps: Sequence[float]) -> tuple[float, float, float]:
    """R(q)ᵀ v: heliocentric ``velocity_mps`` in the body axes of the attitude (x, y, z, w)."""
    x, y, z, w = (float(c) for c in quaternion_xyzw)
    vx, vy, vz = (float(c) for c in velocity_mps)
    return ((1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + z * w) * vy + 2 * (x * z - y * w) * vz,
            2 * (x * y - z * w) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + x * w) * vz,
            2 * (x * z + y * w) * vx + 2 * (y * z - x * w) * vy + (1 - 2 * (x * x + y * y)) * vz)


@functools.lru_cache(maxsize=8)
def _wrench_layout(frame_id: str) -> tuple[struct.Struct, bytes]:
    lay = _Layout()
    lay.field("i", 4)
    lay.field("I", 4)
    frame = lay.string(frame_id)
    lay.field("d", 8, 6)  # wrench.force, wrench.torque
    return lay.build(), frame


def wrench_stamped_cdr(stamp_ns: int, frame_id: str, force_n: Sequence[float],
                       torque_nm: Sequence[float]) -> bytes:
    """CDR of a ``geometry_msgs/WrenchStamped`` (the controller's torque command)."""
    layout, frame = _wrench_layout(frame_id)
    return ENCAPSULATION_CDR_LE + layout.pack(*_sec_nanosec(stamp_ns), len(frame), frame,
                                              *(float(f) for f in force_n),
                                              *(float(t) for t in torque_nm))


@functools.lru_cache(maxsize=16)
def _joint_state_layout(frame_id: str, joint_names: tuple[str, ...], n_position: int,
                        n_velocity: int, n_effort: int) -> tuple[struct.Struct, tuple]:
    lay = _Layout()
    lay.field("i", 4)
    lay.field("I", 4)
    frame = lay.string(frame_id)
    lay.field("I", 4)  # name: a sequence<string>
    fixed: list = [len(frame), frame, len(joint_names)]
    for name in joint_names:
        data = lay.string(name)
        fixed += [len(data), data]
    for n in (n_position, n_velocity, n_effort):
        lay.float64s(n)
    return lay.build(), tuple(fixed)


def joint_state_cdr(stamp_ns: int, frame_id: str, joint_names: Sequence[str],
                    position: Sequence[float] = (), velocity: Sequence[float] = (),
                    effort: Sequence[float] = ()) -> bytes:
    """CDR of a ``sensor_msgs/JointState`` (the controller's thrust command: names and
    effort, no position or velocity)."""
    layout, fixed = _joint_state_layout(frame_id, tuple(joint_names), len(position),
                                        len(velocity), len(effort))
    values: list = [*_sec_nanosec(stamp_ns), *fixed]
    for seq in (position, velocity, effort):
        values.append(len(seq))
        values += [float(v) for v in seq]
    return ENCAPSULATION_CDR_LE + layout.pack(*values)


class _Reader:
    """XCDR1 reader of one payload (after the encapsulation header; either byte order).
    Raises struct.error when the data ends early."""

    def __init__(self, data: bytes) -> None:
        self.order = "<" if data[1] == 1 else ">"
        self.body = memoryview(data)[4:]
        self.offset = 0

    def _align(self, size: int) -> None:
        self.offset += -self.offset % size

    def values(self, code: str, size: int, count: int = 1) -> tuple:
        self._align(size)
        out = struct.unpack_from(f"{self.order}{count}{code}", self.body, self.offset)
        self.offset += size * count
        return out

    def string(self) -> str:
        (length,) = self.values("I", 4)
        if length == 0 or self.offset + length > len(self.body):
            raise struct.error("string past the end")
        text = bytes(self.body[self.offset:self.offset + length - 1]).decode("utf-8")
        self.offset += length
        return text

    def float64s(self) -> tuple[float, ...]:
        (count,) = self.values("I", 4)
        return self.values("d", 8, count) if count else ()


def _plain_cdr(data: bytes) -> bool:
    return len(data) >= 12 and data[0] == 0 and data[1] in (0, 1)


def wrench_stamped_from_cdr(data: bytes) -> tuple[int, str, tuple, tuple] | None:
    """(stamp ns, frame id, force (3), torque (3)) of a serialized WrenchStamped; None if
    ``data`` is not plain CDR or too short."""
    if not _plain_cdr(data):
        return None
    try:
        r = _Reader(data)
        sec, nanosec = (*r.values("i", 4), *r.values("I", 4))
        frame = r.string()
        wrench = r.values("d", 8, 6)
    except (struct.error, UnicodeDecodeError):
        return None
    return sec * NS_PER_S + nanosec, frame, wrench[0:3], wrench[3:6]


def joint_state_from_cdr(data: bytes) -> tuple[int, str, list, tuple, tuple, tuple] | None:
    """(stamp ns, frame id, names, position, velocity, effort) of a serialized
    JointState; None if ``data`` is not plain CDR or too short."""
    if not _plain_cdr(data):
        return None
    try:
        r = _Reader(data)
        sec, nanosec = (*r.values("i", 4), *r.values("I", 4))
        frame = r.string()
        (count,) = r.values("I", 4)
        if count > len(data):
            return None
        joint_names = [r.string() for _ in range(count)]
        position, velocity, effort = r.float64s(), r.float64s(), r.float64s()
    except (struct.error, UnicodeDecodeError):
        return None
    return sec * NS_PER_S + nanosec, frame, joint_names, position, velocity, effort
