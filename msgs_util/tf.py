"""The service's transform tree as ``tf2_msgs/msg/TFMessage``: schema text and CDR bytes.

tf2_msgs has no pip wheel, so the type cannot be imported here; the Foxglove bridge
(`esail_ros.nodes.foxglove`) synthesises ``/tf`` from each odometry with the
functions below, which import no rclpy:

* `TF_MESSAGE_SCHEMA_TEXT` is the ros2msg schema of ``tf2_msgs/msg/TFMessage`` as
  rosbag2 would write it (`msgs_util.schemas`): the type's definition, then its one
  dependency ``geometry_msgs/TransformStamped`` with its own dependencies, from the
  installed geometry_msgs and std_msgs files;
* `encode_tf_message` serialises a list of `Transform` to CDR (XCDR1, little
  endian, the encapsulation ``00 01 00 00`` that rmw_fastrtps writes);
* `odometry_transforms` gives the two transforms of the service's frames
  (`FRAME_HUB_INERTIAL`): ``heliocentric`` -> ``esail_hub_inertial`` (the hub's
  position, no rotation) -> ``esail_body`` (the hub's attitude);
* `odometry_tf_cdr` is the same bytes from one precomputed layout (every tick);
* `odometry_pose_from_cdr` reads the stamp and pose of a serialized
  ``nav_msgs/Odometry`` without deserializing it, and `tf_message_from_odometry_cdr`
  turns such a message into the CDR of its ``/tf`` (the recorder and the bridge);
* `recorded_tf_source` is the recorder's choice between the simulator's live ``/tf``
  (a full ROS install, where tf2_msgs is importable) and the one synthesised here.

The frames and which way the quaternion maps are in docs/service.md (Frames).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from . import names, schemas
from .wire import ENCAPSULATION_CDR_LE, odometry_from_cdr

TF_TOPIC = "/tf"
TF_MESSAGE_TYPE = "tf2_msgs/msg/TFMessage"
#: The installed text of tf2_msgs/msg/TFMessage.msg (its one field).
TF_MESSAGE_DEFINITION = "geometry_msgs/TransformStamped[] transforms\n"
#: Frame at the hub's centre of mass with the heliocentric axes (not rotating).
FRAME_HUB_INERTIAL = "esail_hub_inertial"
#: `recorded_tf_source`: the simulator's own /tf is recorded / /tf is made from odometry.
TF_LIVE = "live"
TF_SYNTHESISED = "synthesised"


@functools.lru_cache(maxsize=1)
def tf_message_schema_text() -> str:
    """The ros2msg schema text of ``tf2_msgs/msg/TFMessage``, as rosbag2 builds it."""
    dependency = "geometry_msgs/TransformStamped"
    return (TF_MESSAGE_DEFINITION + "\n" + schemas.delimiter(dependency)
            + schemas.schema_text(dependency))


@dataclass(frozen=True)
class Transform:
    """One ``geometry_msgs/TransformStamped``: the pose of ``child_frame`` in ``parent_frame``.

    Attributes
    ----------
    stamp_ns : time stamp, ns (the service's simulation time).
    parent_frame, child_frame : frame ids (header.frame_id, child_frame_id).
    translation_m : (x, y, z) of the child's origin in the parent frame, m.
    rotation_xyzw : unit quaternion (x, y, z, w) of the child's axes in the parent's.
    """

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


class _CdrWriter:
    """XCDR1 little-endian writer; alignment counts from after the encapsulation header."""

    def __init__(self) -> None:
        self.body = bytearray()

    def _align(self, size: int) -> None:
        self.body += b"\x00" * (-len(self.body) % size)

    def uint32(self, value: int) -> None:
        self._align(4)
        self.body += struct.pack("<I", value)

    def int32(self, value: int) -> None:
        self._align(4)
        self.body += struct.pack("<i", value)

    def float64s(self, values: Sequence[float]) -> None:
        self._align(8)
        self.body += struct.pack(f"<{len(values)}d", *values)

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"  # the length counts the terminating NUL
        self.uint32(len(data))
        self.body += data


def encode_tf_message(transforms: Sequence[Transform]) -> bytes:
    """CDR bytes of a ``tf2_msgs/msg/TFMessage`` holding ``transforms`` in order.

    A negative stamp is refused (``builtin_interfaces/Time`` of the service is
    non-negative simulation time).
    """
    w = _CdrWriter()
    w.uint32(len(transforms))
    for tr in transforms:
        if tr.stamp_ns < 0:
            raise ValueError(f"transform {tr.child_frame!r}: negative stamp {tr.stamp_ns} ns")
        sec, nanosec = divmod(int(tr.stamp_ns), 1_000_000_000)
        w.int32(sec)
        w.uint32(nanosec)
        w.string(tr.parent_frame)
        w.string(tr.child_frame)
        w.float64s(tuple(float(v) for v in tr.translation_m))
        w.float64s(tuple(float(v) for v in tr.rotation_xyzw))
    return ENCAPSULATION_CDR_LE + bytes(w.body)


@functools.lru_cache(maxsize=8)
def _tree_layout(frames: tuple[tuple[str, str], ...]) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """A `struct.Struct` for a TFMessage of transforms between fixed ``frames`` (parent,
    child) and the frame ids' bytes it takes: the layout of `encode_tf_message`, padding
    included, so that one ``pack`` writes a message (~1 us instead of ~40)."""
    fmt, size, strings = ["<I"], 4, []

    def pad(to: int) -> None:
        nonlocal size
        n = -size % to
        if n:
            fmt.append(f"{n}x")
            size += n

    for parent, child in frames:
        pad(4)
        fmt.append("iI")
        size += 8
        for name in (parent, child):
            data = name.encode("utf-8") + b"\x00"
            pad(4)
            fmt.append(f"I{len(data)}s")
            size += 4 + len(data)
            strings.append(data)
        pad(8)
        fmt.append("7d")
        size += 56
    return struct.Struct("".join(fmt)), tuple(strings)


#: (parent, child) of the service's two transforms
_TREE = ((names.FRAME_HELIOCENTRIC, FRAME_HUB_INERTIAL), (FRAME_HUB_INERTIAL, names.FRAME_BODY))


def odometry_tf_cdr(stamp_ns: int, hub_position_m: Sequence[float],
                    hub_quaternion_xyzw: Sequence[float]) -> bytes:
    """`encode_tf_message` of `odometry_transforms`, byte for byte, from one precomputed
    layout: what the simulator and the recorder send and write at every tick."""
    if stamp_ns < 0:
        raise ValueError(f"negative stamp {stamp_ns} ns")
    layout, (helio, hub1, hub2, body) = _tree_layout(_TREE)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    x, y, z = (float(v) for v in hub_position_m)
    qx, qy, qz, qw = (float(v) for v in hub_quaternion_xyzw)
    return ENCAPSULATION_CDR_LE + layout.pack(
        2, sec, nanosec, len(helio), helio, len(hub1), hub1, x, y, z, 0.0, 0.0, 0.0, 1.0,
        sec, nanosec, len(hub2), hub2, len(body), body, 0.0, 0.0, 0.0, qx, qy, qz, qw)


def odometry_transforms(stamp_ns: int, hub_position_m: Sequence[float],
                        hub_quaternion_xyzw: Sequence[float]) -> list[Transform]:
    """The service's transform tree at one odometry message.

    ``heliocentric`` -> `FRAME_HUB_INERTIAL` (translation = the hub's heliocentric
    position, identity rotation) -> ``esail_body`` (no translation, rotation = the
    hub's attitude quaternion), both stamped ``stamp_ns``.
    """
    return [
        Transform(stamp_ns, names.FRAME_HELIOCENTRIC, FRAME_HUB_INERTIAL,
                  tuple(hub_position_m)),
        Transform(stamp_ns, FRAME_HUB_INERTIAL, names.FRAME_BODY, (0.0, 0.0, 0.0),
                  tuple(hub_quaternion_xyzw)),
    ]


def odometry_pose_from_cdr(data: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...]] | None:
    """(stamp ns, position (x, y, z) m, orientation (x, y, z, w)) of a serialized Odometry
    (`msgs_util.wire.odometry_from_cdr`); None if ``data`` cannot be read."""
    odom = odometry_from_cdr(data)
    return None if odom is None else (odom.stamp_ns, odom.position_m, odom.quaternion_xyzw)


_ODOM_HEAD = struct.Struct("<iII")  # stamp, header.frame_id's length
_LENGTH = struct.Struct("<I")
_POSE = struct.Struct("<7d")


def tf_message_from_odometry_cdr(data: bytes) -> bytes | None:
    """CDR of the ``/tf`` message (`odometry_transforms`) of one serialized Odometry.

    Stamped with the odometry's stamp; None if ``data`` cannot be read or its stamp is
    negative (the service's stamps are simulation times >= 0). Little-endian CDR (what
    rmw writes here; the recorder's every odometry) is read in place, three unpacks.
    """
    if len(data) >= 12 and data[0] == 0 and data[1] == 1:
        try:
            sec, nanosec, length = _ODOM_HEAD.unpack_from(data, 4)
            offset = 12 + length
            offset += -offset % 4
            (length,) = _LENGTH.unpack_from(data, 4 + offset)
            offset += 4 + length
            offset += -offset % 8
            x, y, z, qx, qy, qz, qw = _POSE.unpack_from(data, 4 + offset)
        except struct.error:
            return None
        if sec < 0:
            return None
        layout, (helio, hub1, hub2, body) = _tree_layout(_TREE)
        return ENCAPSULATION_CDR_LE + layout.pack(
            2, sec, nanosec, len(helio), helio, len(hub1), hub1, x, y, z, 0.0, 0.0, 0.0, 1.0,
            sec, nanosec, len(hub2), hub2, len(body), body, 0.0, 0.0, 0.0, qx, qy, qz, qw)
    pose = odometry_pose_from_cdr(data)
    if pose is None or pose[0] < 0:
        return None
    return odometry_tf_cdr(*pose)


def recorded_tf_source(live_subscribed: bool,
                       tf_publishers: Iterable[tuple[str, str, str]],
                       namespace: str = names.DEFAULT_NAMESPACE,
                       simulator_node: str = names.SIMULATOR_NODE) -> str:
    """Where the recorder of ``namespace`` takes ``/tf`` from: `TF_LIVE` or `TF_SYNTHESISED`.

    Live when the recorder subscribes to ``/tf`` (tf2_msgs is importable) and the graph
    shows the service's own simulator (``simulator_node`` in ``namespace``) publishing
    ``tf2_msgs/msg/TFMessage`` there: that /tf is recorded and none is made from the
    odometry, so the file holds one /tf per state. Otherwise (the pip-only install, or a
    simulator that does not publish it) /tf is synthesised from each odometry.

    Parameters
    ----------
    live_subscribed : whether the recorder has a subscription on ``/tf``.
    tf_publishers : (node name, node namespace, topic type) of each ``/tf`` publisher.
    """
    ns = names.namespace_of(namespace)
    ours = any(node == simulator_node and names.namespace_of(node_ns) == ns
               and topic_type == TF_MESSAGE_TYPE
               for node, node_ns, topic_type in tf_publishers)
    return TF_LIVE if live_subscribed and ours else TF_SYNTHESISED
