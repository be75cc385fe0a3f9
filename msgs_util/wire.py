"""Wire-format helpers shared by the recorder, the nodes and the analysis reader.

No rclpy and no message package is imported here, so that the offline analysis
(`esail_ros.analysis`) can use them on messages decoded by ``mcap_ros2``. The
message arguments are duck-typed: an rclpy message and an ``mcap_ros2`` decoded
object of the same type both work.

* `cdr_stamp_ns`: the stamp at the start of a serialized message, without
  deserializing it (the recorder's ``publish_time``, the reader's cloud skipping);
* `point_cloud_dtype`, `point_cloud_array`: a ``sensor_msgs/PointCloud2`` as a
  numpy structured array, fields by name;
* `diagnostic_values`: the key/values of a ``diagnostic_msgs/DiagnosticArray``.
"""

from __future__ import annotations

import struct
from typing import Any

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
