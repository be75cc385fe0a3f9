"""numpy <-> ROS message conversion for the esail_ros topics (docs/service.md).

Every builder takes plain arrays in SI units (radians, metres, newtons, seconds)
and returns a ready-to-publish message; the readers do the reverse. Tether and
remote-unit numbers on the wire are 1-based (``tether_1`` is index 0 here).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, MultiArrayDimension, UInt8MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from . import names, wire

NS_PER_S = wire.NS_PER_S

#: PointCloud2 layout of /esail/tethers/points: (name, numpy dtype, PointField datatype).
#: Positions FLOAT32, as RViz and Foxglove's point-cloud displays expect (7 digits: 1e-5 m
#: at 160 m); the tension, an extra field, keeps FLOAT64.
POINT_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("x", "<f4", PointField.FLOAT32),
    ("y", "<f4", PointField.FLOAT32),
    ("z", "<f4", PointField.FLOAT32),
    ("tether", "<u4", PointField.UINT32),
    ("node", "<u4", PointField.UINT32),
    ("tension", "<f8", PointField.FLOAT64),
)
POINT_DTYPE = np.dtype({
    "names": [f[0] for f in POINT_FIELDS],
    "formats": [f[1] for f in POINT_FIELDS],
})



def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/Type``), imported by name."""
    parts = type_name.split("/")
    if len(parts) == 3:
        pkg, kind, name = parts
    elif len(parts) == 2:
        pkg, kind, name = parts[0], "msg", parts[1]
    else:
        raise ValueError(f"type name {type_name!r}: expected 'pkg/msg/Type'")
    module = importlib.import_module(f"{pkg}.{kind}")
    try:
        return getattr(module, name)
    except AttributeError as exc:
        raise ValueError(f"type name {type_name!r}: no {name} in {pkg}.{kind}") from exc


# ---------------------------------------------------------------- time
def tf_message_class() -> type | None:
    """``tf2_msgs/msg/TFMessage`` if tf2_msgs is importable (a full ROS install), else None.

    The one place that tries the import: the simulator publishes ``/tf`` live and the
    recorder subscribes to it only with this class; without it (the pip wheels have no
    tf2_msgs) the recorder synthesises ``/tf`` from the odometry (`msgs_util.tf`).
    """
    try:
        return message_class("tf2_msgs/msg/TFMessage")
    except (ImportError, ValueError):
        return None


def ns_from_s(t_s: float) -> int:
    """Seconds -> integer nanoseconds (rounded to nearest)."""
    return int(round(float(t_s) * NS_PER_S))


def time_msg(t_s: float) -> Time:
    """builtin_interfaces/Time of a simulation time ``t_s`` (s, >= 0)."""
    sec, nsec = divmod(ns_from_s(t_s), NS_PER_S)
    return Time(sec=int(sec), nanosec=int(nsec))


def stamp_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_s(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds (float)."""
    return stamp_ns(stamp) / NS_PER_S


def clock_msg(t_s: float, out: Clock | None = None) -> Clock:
    """rosgraph_msgs/Clock of simulation time ``t_s`` (s); fills ``out`` if given."""
    msg = out if out is not None else Clock()
    ns = ns_from_s(t_s)
    msg.clock.sec, msg.clock.nanosec = ns // NS_PER_S, ns % NS_PER_S
    return msg


# ---------------------------------------------------------------- attitude
def rotation_from_quaternion_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3), body -> global, of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def odometry(t_s: float, hub_position_m: np.ndarray, hub_quaternion_xyzw: np.ndarray,
             hub_velocity_mps: np.ndarray, hub_omega_body_radps: np.ndarray,
             out: Odometry | None = None) -> Odometry:
    """nav_msgs/Odometry of the hub.

    Parameters
    ----------
    t_s : simulation time, s.
    hub_position_m : (3,) heliocentric position of the hub's centre of mass, m.
    hub_quaternion_xyzw : (4,) attitude, body -> heliocentric.
    hub_velocity_mps : (3,) heliocentric velocity, m/s (sent in the body frame).
    hub_omega_body_radps : (3,) angular velocity in the body frame, rad/s.
    out : a message to fill in place (reused at every control tick), or None for a new one.
    """
    msg = out if out is not None else Odometry()
    ns = ns_from_s(t_s)
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // NS_PER_S, ns % NS_PER_S
    if out is None:
        msg.header.frame_id = names.FRAME_HELIOCENTRIC
        msg.child_frame_id = names.FRAME_BODY
    p = msg.pose.pose.position
    p.x, p.y, p.z = float(hub_position_m[0]), float(hub_position_m[1]), float(hub_position_m[2])
    x, y, z, w = (float(c) for c in hub_quaternion_xyzw)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = x, y, z, w
    lin = msg.twist.twist.linear
    lin.x, lin.y, lin.z = wire.velocity_in_body((x, y, z, w), hub_velocity_mps)
    ang = msg.twist.twist.angular
    ang.x, ang.y, ang.z = (float(c) for c in hub_omega_body_radps)
    return msg


def odometry_from_snapshot(snap: Any) -> Odometry:
    """nav_msgs/Odometry from an ``esail_ros.simulation.Snapshot``."""
    return odometry(snap.t_s, snap.hub_position_m, snap.hub_quaternion_xyzw,
                    snap.hub_velocity_mps, snap.hub_omega_radps)


def hub_state_from_odometry(msg: Odometry) -> dict[str, Any]:
    """The hub state carried by an Odometry message.

    Returns
    -------
    dict with ``t_s`` (s), ``t_ns`` (int), ``position_m`` (3,), ``quaternion_xyzw`` (4,),
    ``velocity_body_mps`` (3,), ``omega_body_radps`` (3,).
    """
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return {
        "t_ns": stamp_ns(msg.header.stamp),
        "t_s": stamp_s(msg.header.stamp),
        "position_m": np.array([p.x, p.y, p.z]),
        "quaternion_xyzw": np.array([o.x, o.y, o.z, o.w]),
        "velocity_body_mps": np.array([lin.x, lin.y, lin.z]),
        "omega_body_radps": np.array([ang.x, ang.y, ang.z]),
    }


# ---------------------------------------------------------------- point cloud
def point_cloud(t_s: float, position_body_m: np.ndarray, tether_index: np.ndarray,
                node_index: np.ndarray, tension_n: np.ndarray,
                frame_id: str = names.FRAME_BODY) -> PointCloud2:
    """sensor_msgs/PointCloud2 of every tether node, fields x, y, z, tether, node, tension.

    Parameters
    ----------
    t_s : simulation time, s.
    position_body_m : (N, 3) node positions relative to the hub's centre of mass, body frame, m.
    tether_index : (N,) 0-based tether of each node (written 1-based, as ``tether_J``).
    node_index : (N,) node index along its tether, 0 at the anchor.
    tension_n : (N,) tension at each node, N.
    frame_id : frame of the positions.
    """
    pos = np.asarray(position_body_m, dtype=float).reshape(-1, 3)
    n = pos.shape[0]
    arr = np.empty(n, dtype=POINT_DTYPE)
    arr["x"], arr["y"], arr["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
    arr["tether"] = np.asarray(tether_index, dtype=np.int64) + 1
    arr["node"] = np.asarray(node_index, dtype=np.int64)
    arr["tension"] = np.asarray(tension_n, dtype=float)
    msg = PointCloud2()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = n
    msg.fields = [
        PointField(name=name, offset=POINT_DTYPE.fields[name][1], datatype=dt, count=1)
        for name, _, dt in POINT_FIELDS
    ]
    msg.is_bigendian = False
    msg.point_step = POINT_DTYPE.itemsize
    msg.row_step = POINT_DTYPE.itemsize * n
    msg.data = arr.tobytes()
    msg.is_dense = True
    return msg


def point_cloud_from_snapshot(snap: Any) -> PointCloud2:
    """/esail/tethers/points from a Snapshot."""
    return point_cloud(snap.t_s, snap.node_position_body_m, snap.node_tether,
                       snap.node_index, snap.node_tension_n)


def point_cloud_to_array(msg: PointCloud2) -> np.ndarray:
    """Structured array (fields by name) of a PointCloud2 (`msgs_util.wire.point_cloud_array`)."""
    return wire.point_cloud_array(msg)


# ---------------------------------------------------------------- joint states
def joint_state(t_s: float, joint_names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None,
                effort: np.ndarray | None = None) -> JointState:
    """sensor_msgs/JointState; arrays not given are left empty (as the message allows)."""
    msg = JointState()
    msg.header.stamp = time_msg(t_s)
    msg.name = list(joint_names)
    n = len(msg.name)
    for attr, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        if values is not None:
            arr = np.asarray(values, dtype=float).ravel()
            if arr.size != n:
                raise ValueError(f"JointState {attr}: {arr.size} values for {n} names")
            setattr(msg, attr, arr.tolist())
    return msg


def reels(t_s: float, deployed_length_m: np.ndarray, reel_rate_mps: np.ndarray,
          tension_hub_n: np.ndarray) -> JointState:
    """/esail/tethers/reels: name tether_J, position = deployed length (m),
    velocity = reel-out rate (m/s), effort = tension at the hub (N)."""
    m = len(deployed_length_m)
    return joint_state(t_s, [names.tether_joint_name(j) for j in range(m)],
                       deployed_length_m, reel_rate_mps, tension_hub_n)


def libration(t_s: float, in_plane_rad: np.ndarray, out_of_plane_rad: np.ndarray,
              in_plane_rate_radps: np.ndarray, out_of_plane_rate_radps: np.ndarray) -> JointState:
    """/esail/tethers/libration: names tether_J/in_plane, tether_J/out_of_plane (interleaved);
    position = angle (rad), velocity = its rate (rad/s)."""
    m = len(in_plane_rad)
    joint_names = [n for j in range(m) for n in names.libration_joint_names(j)]
    pos = np.column_stack([in_plane_rad, out_of_plane_rad]).ravel()
    vel = np.column_stack([in_plane_rate_radps, out_of_plane_rate_radps]).ravel()
    return joint_state(t_s, joint_names, pos, vel)


def remote_units(t_s: float, spin_rate_radps: np.ndarray,
                 tension_remote_unit_n: np.ndarray) -> JointState:
    """/esail/remote_units: name remote_unit_J; velocity = spin velocity about Z_b (rad/s),
    effort = tension at the remote unit (N)."""
    m = len(spin_rate_radps)
    return joint_state(t_s, [names.remote_unit_joint_name(j) for j in range(m)],
                       velocity=spin_rate_radps, effort=tension_remote_unit_n)


def thrust_command(t_s: float, thrust_n: np.ndarray) -> JointState:
    """/esail/cmd/thrust: name tether_J, effort = tangential thrust (N)."""
    m = len(thrust_n)
    return joint_state(t_s, [names.tether_joint_name(j) for j in range(m)], effort=thrust_n)


def joint_values(msg: JointState, attr: str, joint_names: Sequence[str]) -> np.ndarray:
    """Values of ``attr`` ('position' | 'velocity' | 'effort') in the order of ``joint_names``.

    Raises
    ------
    ValueError
        If a name is missing or the attribute has too few values; the message names it.
    """
    values = list(getattr(msg, attr))
    index = {n: i for i, n in enumerate(msg.name)}
    out = np.empty(len(joint_names))
    for k, name in enumerate(joint_names):
        i = index.get(name)
        if i is None:
            raise ValueError(f"JointState: no joint named {name!r}")
        if i >= len(values):
            raise ValueError(f"JointState: no {attr} for joint {name!r}")
        out[k] = float(values[i])
    return out


def thrust_from_command(msg: JointState, tether_count: int) -> np.ndarray:
    """Thrust per tether (N, shape (m,)) from /esail/cmd/thrust; a non-finite value is refused."""
    out = joint_values(msg, "effort", [names.tether_joint_name(j) for j in range(tether_count)])
    if not np.all(np.isfinite(out)):
        raise ValueError(f"thrust command: non-finite effort {out.tolist()}")
    return out


# ---------------------------------------------------------------- torque
def torque_command(t_s: float, torque_body_nm: np.ndarray,
                   frame_id: str = names.FRAME_BODY) -> WrenchStamped:
    """/esail/cmd/torque: control torque on the hub, body frame, N m; force zero."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = frame_id
    t = msg.wrench.torque
    t.x, t.y, t.z = (float(c) for c in torque_body_nm)
    return msg


def torque_from_command(msg: WrenchStamped) -> np.ndarray:
    """Torque (N m, body, shape (3,)) from /esail/cmd/torque; non-finite values are refused."""
    t = msg.wrench.torque
    out = np.array([t.x, t.y, t.z])
    if not np.all(np.isfinite(out)):
        raise ValueError(f"torque command: non-finite torque {out.tolist()}")
    return out


# ---------------------------------------------------------------- fault status
def fault_status(jammed: np.ndarray) -> UInt8MultiArray:
    """/esail/fault/status: 1 per jammed tether, one entry per tether (index 0 = tether_1)."""
    flags = [1 if bool(v) else 0 for v in np.asarray(jammed).ravel()]
    msg = UInt8MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="tether", size=len(flags), stride=len(flags))]
    msg.data = flags
    return msg


def jammed_from_status(msg: UInt8MultiArray, tether_count: int) -> np.ndarray:
    """Bool array (m,) from /esail/fault/status (missing entries: not jammed)."""
    out = np.zeros(tether_count, dtype=bool)
    data = list(msg.data)[:tether_count]
    out[: len(data)] = np.asarray(data, dtype=np.int64) != 0
    return out


# ---------------------------------------------------------------- diagnostics
def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if value is None:
        return "none"
    return str(value)


def diagnostic_status(name: str, level: int, message: str,
                      values: Mapping[str, Any] | None = None,
                      hardware_id: str = names.DIAG_HARDWARE_ID) -> DiagnosticStatus:
    """diagnostic_msgs/DiagnosticStatus; ``level`` is DiagnosticStatus.OK/WARN/ERROR/STALE
    (bytes) or their integer value 0..3;
    values are written as strings (floats with full precision)."""
    st = DiagnosticStatus()
    st.level = bytes(level) if isinstance(level, bytes | bytearray) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_format_value(v)) for k, v in (values or {}).items()]
    return st


def diagnostic_array(t_s: float, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """diagnostic_msgs/DiagnosticArray stamped at simulation time ``t_s``."""
    msg = DiagnosticArray()
    msg.header.stamp = time_msg(t_s)
    msg.status = list(statuses)
    return msg


def diagnostic_values(msg: DiagnosticArray) -> dict[str, dict[str, str]]:
    """{status name: {key: value}} of a DiagnosticArray (`msgs_util.wire.diagnostic_values`)."""
    return wire.diagnostic_values(msg)


# ---------------------------------------------------------------- markers
_HUB_COLOR = ColorRGBA(r=0.8, g=0.8, b=0.85, a=1.0)
_TETHER_COLOR = ColorRGBA(r=1.0, g=0.75, b=0.1, a=1.0)
_JAMMED_COLOR = ColorRGBA(r=1.0, g=0.1, b=0.1, a=1.0)
_UNIT_COLOR = ColorRGBA(r=0.2, g=0.6, b=1.0, a=1.0)


def markers(t_s: float, position_body_m: np.ndarray, tether_index: np.ndarray,
            jammed: np.ndarray, hub_radius_m: float = 2.0, hub_height_m: float = 2.0,
            frame_id: str = names.FRAME_BODY, out: MarkerArray | None = None) -> MarkerArray:
    """visualization_msgs/MarkerArray: the hub (cylinder), each tether as a line strip
    (red when jammed) and the remote units (sphere list), in the body frame (m).

    ``out``: a MarkerArray made by this function for the same tethers; it is updated in
    place when every tether still has as many nodes (a division rebuilds it), which
    costs a seventh of building one.
    """
    pos = np.asarray(position_body_m, dtype=float).reshape(-1, 3)
    tether_index = np.asarray(tether_index)
    jammed = np.asarray(jammed, dtype=bool)
    if out is not None and _update_markers(out, t_s, pos, tether_index, jammed):
        return out
    stamp = time_msg(t_s)
    out = MarkerArray()

    hub = Marker()
    hub.header.stamp, hub.header.frame_id = stamp, frame_id
    hub.ns, hub.id, hub.type, hub.action = "hub", 0, Marker.CYLINDER, Marker.ADD
    hub.pose.orientation.w = 1.0
    hub.scale.x = hub.scale.y = 2.0 * float(hub_radius_m)
    hub.scale.z = float(hub_height_m)
    hub.color = _HUB_COLOR
    out.markers.append(hub)

    units = Marker()
    units.header.stamp, units.header.frame_id = stamp, frame_id
    units.ns, units.id, units.type, units.action = "remote_units", 0, Marker.SPHERE_LIST, 0
    units.pose.orientation.w = 1.0
    units.scale.x = units.scale.y = units.scale.z = 1.0
    units.color = _UNIT_COLOR
    for j in range(jammed.size):
        rows = np.flatnonzero(tether_index == j)
        line = Marker()
        line.header.stamp, line.header.frame_id = stamp, frame_id
        line.ns, line.id, line.type, line.action = "tethers", j + 1, Marker.LINE_STRIP, 0
        line.pose.orientation.w = 1.0
        line.scale.x = 0.2
        line.color = _JAMMED_COLOR if jammed[j] else _TETHER_COLOR
        line.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pos[rows]]
        out.markers.append(line)
        if rows.size:
            a, b, c = pos[rows[-1]]
            units.points.append(Point(x=float(a), y=float(b), z=float(c)))
    out.markers.append(units)
    return out


def _update_markers(out: MarkerArray, t_s: float, pos: np.ndarray, tether_index: np.ndarray,
                    jammed: np.ndarray) -> bool:
    """Refresh a MarkerArray of `markers` in place; False if its layout no longer fits."""
    lines = out.markers[1:-1]
    if len(lines) != jammed.size or len(out.markers[-1].points) != jammed.size:
        return False
    rows_of = [np.flatnonzero(tether_index == j) for j in range(jammed.size)]
    if any(len(line.points) != rows.size or rows.size == 0
           for line, rows in zip(lines, rows_of, strict=True)):
        return False
    stamp = time_msg(t_s)
    for marker in out.markers:
        marker.header.stamp = stamp
    units = out.markers[-1].points
    for j, (line, rows) in enumerate(zip(lines, rows_of, strict=True)):
        line.color = _JAMMED_COLOR if jammed[j] else _TETHER_COLOR
        for point, (a, b, c) in zip(line.points, pos[rows].tolist(), strict=True):
            point.x, point.y, point.z = a, b, c
        units[j].x, units[j].y, units[j].z = line.points[-1].x, line.points[-1].y, \
            line.points[-1].z
    return True


# ---------------------------------------------------------------- generic
def message_to_dict(msg: Any, max_array: int | None = 32) -> Any:
    """A message as plain Python (dicts, lists, numbers, strings), for printing.

    Parameters
    ----------
    msg : a ROS message instance (or a value inside one).
    max_array : longest array kept in full; longer ones keep their first items and
        a note of how many were left out. None keeps everything.
    """
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: message_to_dict(getattr(msg, f), max_array)
                for f in msg.get_fields_and_field_types()}
    if isinstance(msg, bytes | bytearray):
        msg = list(msg)
    if isinstance(msg, np.ndarray):
        msg = msg.tolist()
    if isinstance(msg, list | tuple) or (hasattr(msg, "__len__") and hasattr(msg, "typecode")):
        items = list(msg)
        if max_array is not None and len(items) > max_array:
            kept = [message_to_dict(v, max_array) for v in items[:max_array]]
            return kept + [f"... ({len(items) - max_array} more)"]
        return [message_to_dict(v, max_array) for v in items]
    if isinstance(msg, float) and not math.isfinite(msg):
        return str(msg)
    return msg
