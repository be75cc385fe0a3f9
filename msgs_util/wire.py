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
  rclpy's deserialization); the layout of the last one read is remembered, so a
  message of the same layout (a controller's every command) is two unpacks;
* `point_cloud_cdr` (with `cloud_points`, `CLOUD_FIELDS`), `reels_cdr`,
  `libration_cdr`, `remote_units_cdr`, `markers_cdr` (`markers_cdr_of_rows`): the state
  topics at ``publish_rate_hz``, the messages `msgs_util.conversions` builds, as CDR;
  each message's layout is worked out once per shape (`_Cdr`, cached), the arrays are
  written with numpy ``tobytes`` (tests/ros/test_state_topics.py: rclpy's bytes).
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


class _Shape(NamedTuple):
    """What a parse learnt of one message's layout: its length, the bytes of every span
    that is not a value (encapsulation, frame, names, counts, padding: the stamp
    excepted), where the float64 blocks are, and the parsed non-values."""

    length: int
    spans: tuple[tuple[int, int, bytes], ...]
    blocks: tuple[tuple[int, int], ...]  # (offset, count) of each float64 block
    fixed: tuple


def _shape(data: bytes, blocks: tuple[tuple[int, int], ...], fixed: tuple) -> _Shape:
    """The `_Shape` of a message just parsed, whose float64 blocks (offsets in ``data``)
    are ``blocks``; the stamp (bytes 4..12) is not part of the shape."""
    spans, at = [(0, 4, bytes(data[0:4]))], 12
    for offset, count in blocks:
        if count:
            if offset > at:
                spans.append((at, offset, bytes(data[at:offset])))
            at = offset + 8 * count
    if len(data) > at:
        spans.append((at, len(data), bytes(data[at:])))
    return _Shape(len(data), tuple(spans), blocks, fixed)


def _same_shape(data: bytes, shape: _Shape | None) -> bool:
    """``data`` has the layout of the message that gave ``shape``, so only the stamp and
    the float64 values need reading: same length and same bytes outside the values
    (the structure of a CDR message is in those bytes alone)."""
    return (shape is not None and len(data) == shape.length
            and all(data[a:b] == text for a, b, text in shape.spans))


#: The layout of the last WrenchStamped and JointState read (a controller sends the same
#: layout at every tick: its commands are then read with two unpacks).
_last_wrench: list[_Shape | None] = [None]
_last_joint_state: list[_Shape | None] = [None]
_FORCE_TORQUE = struct.Struct("<6d")


def wrench_stamped_from_cdr(data: bytes) -> tuple[int, str, tuple, tuple] | None:
    """(stamp ns, frame id, force (3), torque (3)) of a serialized WrenchStamped; None if
    ``data`` is not plain CDR or too short."""
    shape = _last_wrench[0]
    if _same_shape(data, shape):
        sec, nanosec = _TIME.unpack_from(data, 4)
        wrench = _FORCE_TORQUE.unpack_from(data, shape.blocks[0][0])
        return sec * NS_PER_S + nanosec, shape.fixed[0], wrench[0:3], wrench[3:6]
    if not _plain_cdr(data):
        return None
    try:
        r = _Reader(data)
        sec, nanosec = (*r.values("i", 4), *r.values("I", 4))
        frame = r.string()
        wrench = r.values("d", 8, 6)
    except (struct.error, UnicodeDecodeError):
        return None
    if data[1] == 1:  # little endian: what the fast path reads
        _last_wrench[0] = _shape(data, ((4 + r.offset - 48, 6),), (frame,))
    return sec * NS_PER_S + nanosec, frame, wrench[0:3], wrench[3:6]


def joint_state_from_cdr(data: bytes) -> tuple[int, str, list, tuple, tuple, tuple] | None:
    """(stamp ns, frame id, names, position, velocity, effort) of a serialized
    JointState; None if ``data`` is not plain CDR or too short."""
    shape = _last_joint_state[0]
    if _same_shape(data, shape):
        sec, nanosec = _TIME.unpack_from(data, 4)
        frame, joint_names = shape.fixed
        values = [struct.unpack_from(f"<{count}d", data, offset) if count else ()
                  for offset, count in shape.blocks]
        return (sec * NS_PER_S + nanosec, frame, list(joint_names), *values)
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
        blocks, values = [], []
        for _ in range(3):  # position, velocity, effort
            seq = r.float64s()
            values.append(seq)
            blocks.append((4 + r.offset - 8 * len(seq), len(seq)))
    except (struct.error, UnicodeDecodeError):
        return None
    if data[1] == 1:
        _last_joint_state[0] = _shape(data, tuple(blocks), (frame, tuple(joint_names)))
    return (sec * NS_PER_S + nanosec, frame, joint_names, *values)


# ---------------------------------------------------------------- the 20 Hz state topics
# Packed as the tick messages are: each message's layout (alignment, constant fields) is
# worked out once per shape and kept as bytes; a message is its template with the stamp
# and the values written in, the arrays with numpy ``tobytes`` (float64 little endian).

class _Cdr:
    """An XCDR1 little-endian payload being laid out (alignment from after the
    encapsulation header), recording where the values to fill go."""

    def __init__(self) -> None:
        self.buf = bytearray()

    @property
    def offset(self) -> int:
        return len(self.buf)

    def align(self, size: int) -> None:
        self.buf += bytes(-len(self.buf) % size)

    def pack(self, code: str, *values) -> int:
        """Values of one struct code (all of one size, aligned to it); their offset."""
        size = struct.calcsize("<" + code[-1])
        self.align(size)
        at = len(self.buf)
        self.buf += struct.pack(f"<{len(values)}{code[-1]}", *values)
        return at

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.pack("I", len(data))
        self.buf += data

    def stamp(self) -> int:
        """A builtin_interfaces/Time (zero); its offset."""
        return self.pack("i", 0, 0)

    def header(self, frame_id: str) -> int:
        """A std_msgs/Header (stamp zero); the stamp's offset."""
        at = self.stamp()
        self.string(frame_id)
        return at

    def doubles(self, count: int) -> int:
        """Room for ``count`` float64 (8-aligned); their offset."""
        self.align(8)
        at = len(self.buf)
        self.buf += bytes(8 * count)
        return at

    def sequence_of_doubles(self, count: int, per_item: int = 1) -> int:
        """A sequence of ``count`` items of ``per_item`` float64 each (sequence<float64>,
        sequence<geometry_msgs/Point>): its length, then room for the values (aligned only
        if there are any, as Fast CDR writes it); the values' offset."""
        self.pack("I", count)
        return self.doubles(count * per_item) if count else self.offset

    def payload(self) -> bytes:
        return ENCAPSULATION_CDR_LE + bytes(self.buf)


#: sensor_msgs/PointField datatypes of the point cloud.
POINTFIELD_UINT32 = 6
POINTFIELD_FLOAT32 = 7
POINTFIELD_FLOAT64 = 8
#: The fields of /esail/tethers/points: (name, offset, PointField datatype), count 1 each;
#: positions FLOAT32 (RViz, Foxglove), tether and node UINT32, tension FLOAT64 (an extra).
CLOUD_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("x", 0, POINTFIELD_FLOAT32), ("y", 4, POINTFIELD_FLOAT32), ("z", 8, POINTFIELD_FLOAT32),
    ("tether", 12, POINTFIELD_UINT32), ("node", 16, POINTFIELD_UINT32),
    ("tension", 20, POINTFIELD_FLOAT64))
#: One point of /esail/tethers/points (28 bytes, unpadded).
CLOUD_DTYPE = np.dtype({"names": [f[0] for f in CLOUD_FIELDS],
                        "formats": ["<" + POINTFIELD_NUMPY[f[2]] for f in CLOUD_FIELDS],
                        "offsets": [f[1] for f in CLOUD_FIELDS], "itemsize": 28})


@functools.lru_cache(maxsize=8)
def _cloud_layout(frame_id: str, width: int, fields: tuple, point_step: int) -> tuple[bytes,
                                                                                   bytes]:
    """(bytes after the stamp up to the data, the bytes after the data) of a one-row
    PointCloud2 of ``width`` points."""
    lay = _Cdr()
    lay.header(frame_id)
    lay.pack("I", 1, width)  # height, width
    lay.pack("I", len(fields))
    for name, offset, datatype in fields:
        lay.string(name)
        lay.pack("I", offset)
        lay.pack("B", datatype)
        lay.pack("I", 1)  # count
    lay.pack("?", False)  # is_bigendian
    lay.pack("I", point_step, point_step * width, point_step * width)  # steps, data length
    return bytes(lay.buf[8:]), b"\x01"  # after the data: is_dense


def point_cloud_cdr(stamp_ns: int, frame_id: str, points: np.ndarray,
                    fields: Sequence[tuple[str, int, int]] = CLOUD_FIELDS) -> bytes:
    """CDR of a one-row, dense, little-endian ``sensor_msgs/PointCloud2`` of ``points``
    (a structured array whose itemsize is the point step, e.g. of `CLOUD_DTYPE`; fields
    ``(name, offset, datatype)``, count 1)."""
    points = np.ascontiguousarray(points)
    head, tail = _cloud_layout(frame_id, points.shape[0], tuple(fields), points.dtype.itemsize)
    return b"".join((ENCAPSULATION_CDR_LE, _TIME.pack(*_sec_nanosec(stamp_ns)), head,
                     points.tobytes(), tail))


def cloud_points(position_m: np.ndarray, tether_index: np.ndarray, node_index: np.ndarray,
                 tension_n: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """The points of /esail/tethers/points (`CLOUD_DTYPE`): positions (N, 3) rounded to
    float32, ``tether_index`` 0-based (written 1-based), node along its tether, tension.
    ``out``: an array of N points to fill."""
    n = len(tension_n)
    arr = out if out is not None and out.shape[0] == n else np.empty(n, dtype=CLOUD_DTYPE)
    pos = np.asarray(position_m, dtype=float).reshape(-1, 3)
    arr["x"], arr["y"], arr["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
    arr["tether"] = np.asarray(tether_index, dtype=np.int64) + 1
    arr["node"] = node_index
    arr["tension"] = tension_n
    return arr


@functools.lru_cache(maxsize=8)
def _joint_names(kind: str, m: int) -> tuple[str, ...]:
    from . import names

    if kind == "tether":
        return tuple(names.tether_joint_name(j) for j in range(m))
    if kind == "libration":
        return tuple(n for j in range(m) for n in names.libration_joint_names(j))
    return tuple(names.remote_unit_joint_name(j) for j in range(m))


def _floats(values) -> list[float]:
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


def reels_cdr(stamp_ns: int, deployed_length_m, reel_rate_mps, tension_hub_n) -> bytes:
    """CDR of /esail/tethers/reels (`msgs_util.conversions.reels`): ``tether_J``,
    position = deployed length, velocity = reel rate, effort = tension at the hub."""
    return joint_state_cdr(stamp_ns, "", _joint_names("tether", len(deployed_length_m)),
                           _floats(deployed_length_m), _floats(reel_rate_mps),
                           _floats(tension_hub_n))


def libration_cdr(stamp_ns: int, in_plane_rad, out_of_plane_rad, in_plane_rate_radps,
                  out_of_plane_rate_radps) -> bytes:
    """CDR of /esail/tethers/libration (`msgs_util.conversions.libration`): names
    ``tether_J/in_plane``, ``tether_J/out_of_plane`` interleaved; angle and rate."""
    m = len(in_plane_rad)
    pos, vel = np.empty(2 * m), np.empty(2 * m)
    pos[0::2], pos[1::2] = in_plane_rad, out_of_plane_rad
    vel[0::2], vel[1::2] = in_plane_rate_radps, out_of_plane_rate_radps
    return joint_state_cdr(stamp_ns, "", _joint_names("libration", m), pos.tolist(),
                           vel.tolist())


def remote_units_cdr(stamp_ns: int, spin_rate_radps, tension_remote_unit_n) -> bytes:
    """CDR of /esail/remote_units (`msgs_util.conversions.remote_units`): ``remote_unit_J``,
    velocity = spin rate, effort = tension at the remote unit."""
    return joint_state_cdr(stamp_ns, "", _joint_names("remote_unit", len(spin_rate_radps)),
                           (), _floats(spin_rate_radps), _floats(tension_remote_unit_n))


#: visualization_msgs/Marker types and colours (r, g, b, a) of /esail/markers.
MARKER_CYLINDER = 3
MARKER_LINE_STRIP = 4
MARKER_SPHERE_LIST = 7
HUB_COLOR = (0.8, 0.8, 0.85, 1.0)
TETHER_COLOR = (1.0, 0.75, 0.1, 1.0)
JAMMED_COLOR = (1.0, 0.1, 0.1, 1.0)
UNIT_COLOR = (0.2, 0.6, 1.0, 1.0)
_COLOR = struct.Struct("<4f")
_JAMMED_RGBA = _COLOR.pack(*JAMMED_COLOR)


class _MarkersLayout(NamedTuple):
    template: bytes
    stamps: tuple[int, ...]  # offsets (in the message, header included) of the stamps
    line_colors: tuple[int, ...]
    line_points: tuple[int, ...]
    unit_points: int


def _marker(lay: _Cdr, frame_id: str, ns: str, marker_id: int, kind: int,
            scale: tuple[float, float, float], color: tuple, points: int) -> tuple[int, ...]:
    """One visualization_msgs/Marker (Jazzy) with ``points`` points, action ADD, identity
    pose, the rest empty; (stamp, colour, points) offsets."""
    stamp = lay.header(frame_id)
    lay.string(ns)
    lay.pack("i", marker_id, kind, 0)  # id, type, action
    lay.pack("d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # pose: position, orientation
    lay.pack("d", *scale)
    rgba = lay.pack("f", *color)
    lay.pack("i", 0, 0)  # lifetime
    lay.pack("?", False)  # frame_locked
    at = lay.sequence_of_doubles(points, 3)
    lay.pack("I", 0)  # colors
    lay.string("")  # texture_resource
    lay.header("")  # texture: sensor_msgs/CompressedImage
    lay.string("")  # format
    lay.pack("I", 0)  # data
    lay.pack("I", 0)  # uv_coordinates
    lay.string("")  # text
    lay.string("")  # mesh_resource
    lay.string("")  # mesh_file.filename
    lay.pack("I", 0)  # mesh_file.data
    lay.pack("?", False)  # mesh_use_embedded_materials
    return stamp, rgba, at


@functools.lru_cache(maxsize=8)
def _markers_layout(frame_id: str, points_per_tether: tuple[int, ...], hub_radius_m: float,
                    hub_height_m: float) -> _MarkersLayout:
    lay = _Cdr()
    m = len(points_per_tether)
    lay.pack("I", m + 2)
    d = 2.0 * float(hub_radius_m)
    stamps = [_marker(lay, frame_id, "hub", 0, MARKER_CYLINDER, (d, d, float(hub_height_m)),
                      HUB_COLOR, 0)[0]]
    colors, points = [], []
    for j, count in enumerate(points_per_tether):
        stamp, rgba, at = _marker(lay, frame_id, "tethers", j + 1, MARKER_LINE_STRIP,
                                  (0.2, 0.0, 0.0), TETHER_COLOR, count)
        stamps.append(stamp)
        colors.append(rgba)
        points.append(at)
    units = sum(1 for c in points_per_tether if c)
    stamp, _, unit_at = _marker(lay, frame_id, "remote_units", 0, MARKER_SPHERE_LIST,
                                (1.0, 1.0, 1.0), UNIT_COLOR, units)
    stamps.append(stamp)
    shift = len(ENCAPSULATION_CDR_LE)
    return _MarkersLayout(lay.payload(), tuple(s + shift for s in stamps),
                          tuple(c + shift for c in colors), tuple(p + shift for p in points),
                          unit_at + shift)


def markers_cdr(stamp_ns: int, position_m: np.ndarray, tether_index: np.ndarray,
                jammed: np.ndarray, hub_radius_m: float = 2.0, hub_height_m: float = 2.0,
                frame_id: str = "esail_body") -> bytes:
    """CDR of /esail/markers (`msgs_util.conversions.markers`, the same message): the hub
    (cylinder), each tether as a line strip of its nodes (red when jammed), the remote
    units (sphere list, the last node of each tether), all stamped ``stamp_ns``.

    ``position_m`` (N, 3) in ``frame_id``, ``tether_index`` (N,) 0-based, ``jammed`` (m,)
    (m tethers, whether they have nodes or not).
    """
    tether_index = np.asarray(tether_index)
    rows = [np.flatnonzero(tether_index == j) for j in range(np.asarray(jammed).size)]
    return markers_cdr_of_rows(stamp_ns, position_m, rows, jammed, hub_radius_m,
                               hub_height_m, frame_id)


def markers_cdr_of_rows(stamp_ns: int, position_m: np.ndarray, rows: Sequence,
                        jammed: Sequence[bool], hub_radius_m: float = 2.0,
                        hub_height_m: float = 2.0, frame_id: str = "esail_body") -> bytes:
    """`markers_cdr` with the rows of each tether's nodes given (index arrays or slices of
    ``position_m``, one per tether, in the order of the line strip; e.g. kept while the
    node layout holds)."""
    pos = np.ascontiguousarray(position_m, dtype="<f8").reshape(-1, 3)
    counts = tuple(len(range(*r.indices(pos.shape[0]))) if isinstance(r, slice) else len(r)
                   for r in rows)
    layout = _markers_layout(frame_id, counts, float(hub_radius_m), float(hub_height_m))
    buf = bytearray(layout.template)
    stamp = _TIME.pack(*_sec_nanosec(stamp_ns))
    for at in layout.stamps:
        buf[at:at + 8] = stamp
    jammed = jammed.tolist() if isinstance(jammed, np.ndarray) else list(jammed)
    tips = []
    for j, (r, count) in enumerate(zip(rows, counts, strict=True)):
        if jammed[j]:
            at = layout.line_colors[j]
            buf[at:at + 16] = _JAMMED_RGBA
        if count:
            at = layout.line_points[j]
            buf[at:at + 24 * count] = pos[r].tobytes()
            tips.append(pos[r][-1])
    if tips:
        buf[layout.unit_points:layout.unit_points + 24 * len(tips)] = b"".join(
            t.tobytes() for t in tips)
    return bytes(buf)
