"""msgs_util.wire against rclpy's own serialisation, and the rclpy-free layering.

Every byte string here comes from rclpy.serialization.serialize_message on the real
message types (or, for big-endian CDR, is built by hand and checked by rclpy's
deserialize_message); the helpers must read what rclpy wrote, from rclpy's messages
and from mcap_ros2's decoded objects (the offline reader's path) alike.
"""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import UInt8MultiArray

from msgs_util import schemas, wire
from tests.conftest import ROOT, child_env

pytestmark = pytest.mark.timeout(60)

#: (sec, nanosec) at the edges of builtin_interfaces/Time (int32, uint32 < 1e9).
STAMPS = [(0, 0), (0, 1), (12, 340_000_000), (2**31 - 1, 999_999_999), (-5, 3)]


def _mcap_ros2_decode(msg) -> object:
    """``msg`` serialized by rclpy, decoded by mcap_ros2 from the rosbag2 schema text."""
    type_name = type(msg).__module__.split(".")[0] + "/msg/" + type(msg).__name__
    schema = Schema(id=1, name=type_name, encoding=schemas.SCHEMA_ENCODING,
                    data=schemas.schema_text(type_name).encode())
    return DecoderFactory().decoder_for("cdr", schema)(serialize_message(msg))


def _stamped(cls, sec: int, nanosec: int):
    msg = cls()
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    return msg


@pytest.mark.parametrize("sec,nanosec", STAMPS)
@pytest.mark.parametrize("cls", [Odometry, JointState, PointCloud2, WrenchStamped,
                                 DiagnosticArray])
def test_cdr_stamp_of_headed_messages_is_the_header_stamp(cls, sec, nanosec):
    data = serialize_message(_stamped(cls, sec, nanosec))
    assert data[:4] == wire.ENCAPSULATION_CDR_LE  # what rmw writes on this machine
    assert wire.cdr_stamp_ns(data) == sec * 1_000_000_000 + nanosec


@pytest.mark.parametrize("sec,nanosec", STAMPS)
def test_cdr_stamp_of_clock_is_its_time(sec, nanosec):
    data = serialize_message(Clock(clock=Time(sec=sec, nanosec=nanosec)))
    assert wire.cdr_stamp_ns(data) == sec * 1_000_000_000 + nanosec


@pytest.mark.parametrize("sec,nanosec", STAMPS)
def test_cdr_stamp_of_big_endian_cdr_agrees_with_rclpy(sec, nanosec):
    """A big-endian Clock (built by hand), which rclpy deserializes to the same time."""
    data = wire.ENCAPSULATION_CDR_BE + struct.pack(">iI", sec, nanosec)
    back = deserialize_message(data, Clock)
    assert (back.clock.sec, back.clock.nanosec) == (sec, nanosec)
    assert wire.cdr_stamp_ns(data) == sec * 1_000_000_000 + nanosec


def test_cdr_stamp_refuses_what_is_not_plain_cdr():
    good = serialize_message(Clock(clock=Time(sec=1, nanosec=2)))
    assert wire.cdr_stamp_ns(good[:11]) is None  # too short for a stamp
    assert wire.cdr_stamp_ns(b"\x00\x07" + good[2:]) is None  # XCDR2 / unknown kind
    assert wire.cdr_stamp_ns(b"\x01\x01" + good[2:]) is None
    # an empty UInt8MultiArray is 4 + 12 bytes of layout: readable but not a stamp;
    # only the caller knows whether the type starts with one (schemas.header_stamp_offset)
    assert schemas.header_stamp_offset("std_msgs/msg/UInt8MultiArray") is None
    assert schemas.header_stamp_offset("sensor_msgs/msg/JointState") == 0
    assert len(serialize_message(UInt8MultiArray())) >= 12


def _cloud(points: np.ndarray, fields: list[PointField], is_bigendian: bool = False,
           height: int = 1) -> PointCloud2:
    msg = _stamped(PointCloud2, 3, 5)
    msg.height, msg.width = height, points.size // height
    msg.fields = fields
    msg.is_bigendian = is_bigendian
    msg.point_step = points.dtype.itemsize
    msg.row_step = msg.point_step * msg.width
    msg.data = points.tobytes()
    return msg


def _service_like_points(n: int, order: str = "<") -> np.ndarray:
    """float32 positions and tension, uint32 tether and node (RViz's layout), padded."""
    rng = np.random.default_rng(7)
    dtype = np.dtype({"names": ["x", "y", "z", "tension", "tether", "node"],
                      "formats": [order + "f4"] * 4 + [order + "u4"] * 2,
                      "offsets": [0, 4, 8, 16, 20, 24], "itemsize": 32})
    pts = np.zeros(n, dtype=dtype)
    for name in ("x", "y", "z", "tension"):
        pts[name] = rng.normal(size=n) * 100.0
    pts["tether"] = rng.integers(1, 5, n)
    pts["node"] = np.arange(n)
    return pts


def _fields(pts: np.ndarray) -> list[PointField]:
    code = {"f4": PointField.FLOAT32, "u4": PointField.UINT32, "f8": PointField.FLOAT64}
    return [PointField(name=name, offset=off, count=1,
                       datatype=code[dt.base.str[1:]])
            for name, (dt, off) in pts.dtype.fields.items()]


@pytest.mark.parametrize("order", ["<", ">"])
def test_point_cloud_array_reads_the_bytes_rclpy_carried(order):
    pts = _service_like_points(11, order)
    msg = _cloud(pts, _fields(pts), is_bigendian=order == ">")
    for decoded in (deserialize_message(serialize_message(msg), PointCloud2),
                    _mcap_ros2_decode(msg)):
        got = wire.point_cloud_array(decoded)
        assert got.dtype.names == pts.dtype.names
        for name in pts.dtype.names:
            np.testing.assert_array_equal(got[name], pts[name], err_msg=name)


def test_point_cloud_array_keeps_a_multi_count_field_and_several_rows():
    dtype = np.dtype([("xyz", "<f8", (3,)), ("rgb", "<u1", (4,))])
    pts = np.zeros(6, dtype=dtype)
    pts["xyz"] = np.arange(18, dtype=float).reshape(6, 3)
    pts["rgb"] = np.arange(24).reshape(6, 4)
    fields = [PointField(name="xyz", offset=0, datatype=PointField.FLOAT64, count=3),
              PointField(name="rgb", offset=24, datatype=PointField.UINT8, count=4)]
    msg = _cloud(pts, fields, height=2)
    got = wire.point_cloud_array(deserialize_message(serialize_message(msg), PointCloud2))
    np.testing.assert_array_equal(got["xyz"], pts["xyz"])
    np.testing.assert_array_equal(got["rgb"], pts["rgb"])


def test_point_cloud_array_refuses_bad_layouts_naming_them():
    pts = _service_like_points(4)
    bad_type = _fields(pts)
    bad_type[3] = PointField(name="tension", offset=16, datatype=9, count=1)
    with pytest.raises(ValueError, match="'tension'.*datatype 9"):
        wire.point_cloud_array(_cloud(pts, bad_type))
    short = _cloud(pts, _fields(pts))
    short.data = short.data[:-1]
    with pytest.raises(ValueError, match="127 bytes of data for 4 points"):
        wire.point_cloud_array(deserialize_message(serialize_message(short), PointCloud2))
    padded = _cloud(pts, _fields(pts), height=2)
    padded.row_step += 8
    with pytest.raises(ValueError, match="padded rows"):
        wire.point_cloud_array(padded)


def test_diagnostic_values_are_the_same_from_rclpy_and_mcap_ros2():
    msg = _stamped(DiagnosticArray, 9, 0)
    msg.status = [
        DiagnosticStatus(level=DiagnosticStatus.WARN, name="esail_simulator: run",
                         message="running", hardware_id="esail",
                         values=[KeyValue(key="residual", value="1.25e-11"),
                                 KeyValue(key="jammed_1", value="false")]),
        DiagnosticStatus(level=DiagnosticStatus.STALE, name="other", message="",
                         values=[]),
    ]
    want = {"esail_simulator: run": {"residual": "1.25e-11", "jammed_1": "false",
                                     "level": "1", "message": "running"},
            "other": {"level": "3", "message": ""}}
    assert wire.diagnostic_values(deserialize_message(serialize_message(msg),
                                                      DiagnosticArray)) == want
    assert wire.diagnostic_values(_mcap_ros2_decode(msg)) == want


def _odometry(frames: tuple[str, str], sec: int, nanosec: int) -> Odometry:
    msg = _stamped(Odometry, sec, nanosec)
    msg.header.frame_id, msg.child_frame_id = frames
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = 1.495978707e11, -2.5e-3, 7.0
    q.x, q.y, q.z, q.w = 0.01, -0.02, 0.7, 0.7137
    msg.pose.covariance = [float(i) for i in range(36)]  # between pose and twist
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = 29784.7, -1.25, 3e-7
    ang.x, ang.y, ang.z = 1.9e-7, -4e-9, 0.0083776
    msg.twist.covariance = [-1.0] * 36
    return msg


def _odometry_be(msg: Odometry) -> bytes:
    """Big-endian CDR of ``msg``, by hand (rclpy writes little endian here)."""
    body = bytearray(struct.pack(">iI", msg.header.stamp.sec, msg.header.stamp.nanosec))
    for text in (msg.header.frame_id, msg.child_frame_id):
        data = text.encode() + b"\x00"
        body += b"\x00" * (-len(body) % 4) + struct.pack(">I", len(data)) + data
    body += b"\x00" * (-len(body) % 8)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    body += struct.pack(">7d36d6d36d", p.x, p.y, p.z, q.x, q.y, q.z, q.w,
                        *msg.pose.covariance, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z,
                        *msg.twist.covariance)
    return wire.ENCAPSULATION_CDR_BE + bytes(body)


@pytest.mark.parametrize("frames", [("heliocentric", "esail_body"), ("", ""), ("ab", "c"),
                                    ("abcdefg", "h" * 9)])
@pytest.mark.parametrize("sec,nanosec", STAMPS)
def test_odometry_from_cdr_reads_what_rclpy_reads(frames, sec, nanosec):
    msg = _odometry(frames, sec, nanosec)
    for data in (serialize_message(msg), _odometry_be(msg)):
        back = deserialize_message(data, Odometry)  # the reference: rclpy's reading
        p, q = back.pose.pose.position, back.pose.pose.orientation
        lin, ang = back.twist.twist.linear, back.twist.twist.angular
        assert wire.odometry_from_cdr(data) == (
            sec * 1_000_000_000 + nanosec, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
            (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z))
        assert wire.odometry_from_cdr(data)[4][2] == 0.0083776


def test_odometry_from_cdr_refuses_what_it_cannot_read():
    data = serialize_message(_odometry(("heliocentric", "esail_body"), 1, 2))
    assert wire.odometry_from_cdr(data[:-36 * 8 - 1]) is None  # cut inside the twist
    assert wire.odometry_from_cdr(b"\x00\x07" + data[2:]) is None  # not plain CDR
    assert wire.odometry_from_cdr(data[:11]) is None


def _same_message(data: bytes, msg) -> bool:
    """``data`` is ``msg`` as rclpy reads it back, and mcap_ros2 too. (Not compared with
    rclpy's bytes: it leaves padding bytes unset and may add a few after the message.)"""
    return deserialize_message(data, type(msg)) == msg and data[:4] == \
        wire.ENCAPSULATION_CDR_LE and _mcap_ros2_decode_bytes(msg, data) is not None


def _mcap_ros2_decode_bytes(msg, data: bytes):
    type_name = type(msg).__module__.split(".")[0] + "/msg/" + type(msg).__name__
    schema = Schema(id=1, name=type_name, encoding=schemas.SCHEMA_ENCODING,
                    data=schemas.schema_text(type_name).encode())
    return DecoderFactory().decoder_for("cdr", schema)(data)


@pytest.mark.parametrize("sec,nanosec", [s for s in STAMPS if s[0] >= 0])
def test_tick_messages_precomputed_are_what_rclpy_serializes(sec, nanosec):
    """The raw messages of every tick read back by rclpy as the typed messages."""
    from msgs_util import conversions as conv

    ns = sec * 1_000_000_000 + nanosec
    t_s = ns / 1e9
    clock = conv.clock_msg(0.0)
    clock.clock = Time(sec=sec, nanosec=nanosec)
    assert _same_message(wire.clock_cdr(ns), clock)

    pos, quat = (1.495978707e11, -2.5e-3, 7.0), (0.01, -0.02, 0.7, 0.7137)
    vel, omega = (29784.7, -1.25, 3e-7), (1.9e-7, -4e-9, 0.0083776)
    odom = conv.odometry(0.0, np.array(pos), np.array(quat), np.array(vel), np.array(omega))
    odom.header.stamp = Time(sec=sec, nanosec=nanosec)
    for frames in (("heliocentric", "esail_body"), ("", "abc"), ("odd_len", "")):
        odom.header.frame_id, odom.child_frame_id = frames
        assert _same_message(wire.odometry_cdr(
            ns, *frames, pos, quat, wire.velocity_in_body(quat, vel), omega), odom), frames
    # and the reader gives back what was written
    assert wire.odometry_from_cdr(serialize_message(odom))[1:3] == (pos, quat)

    for frame in ("esail_body", "", "abcd"):
        torque = conv.torque_command(t_s, np.array([1e-3, -2.0, 3.5]), frame_id=frame)
        torque.header.stamp = Time(sec=sec, nanosec=nanosec)
        assert _same_message(
            wire.wrench_stamped_cdr(ns, frame, (0.0, 0.0, 0.0), (1e-3, -2.0, 3.5)), torque)

    for m in (1, 4, 9):
        thrust = np.linspace(0.0, 0.005, m)
        msg = conv.thrust_command(0.0, thrust)
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        assert _same_message(wire.joint_state_cdr(ns, "", list(msg.name), effort=thrust),
                             msg), m
    # every sequence filled, names of every length residue
    msg = JointState(name=["a", "bb", "ccc", "dddd"], position=[1.0, 2.0, 3.0, 4.0],
                     velocity=[-1.0, 0.5, 0.25, 0.0], effort=[])
    msg.header.stamp, msg.header.frame_id = Time(sec=sec, nanosec=nanosec), "f"
    assert _same_message(wire.joint_state_cdr(ns, "f", msg.name, msg.position, msg.velocity),
                         msg)


@pytest.mark.parametrize("sec,nanosec", STAMPS)
def test_commands_from_cdr_read_what_rclpy_serialized(sec, nanosec):
    for frame in ("esail_body", "", "abc"):
        msg = _stamped(WrenchStamped, sec, nanosec)
        msg.header.frame_id = frame
        f, tq = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, tq.x, tq.y, tq.z = 1.0, -2.0, 3.0, 4e-3, -5e-3, float("nan")
        got = wire.wrench_stamped_from_cdr(serialize_message(msg))
        assert got[:3] == (sec * 1_000_000_000 + nanosec, frame, (1.0, -2.0, 3.0))
        assert got[3][:2] == (4e-3, -5e-3) and np.isnan(got[3][2])
    for names_, pos, vel, eff in [
            (["tether_1", "tether_2", "tether_3", "tether_4"], [], [], [0.005, 0, 0.005, 1]),
            (["a", "bb", "ccc"], [1.0, 2.0, 3.0], [], [-1.0, 0.0, 2.0]),
            ([], [], [], []), (["x"], [], [7.5], [])]:
        msg = _stamped(JointState, sec, nanosec)
        msg.header.frame_id = "fr"
        msg.name, msg.position, msg.velocity, msg.effort = names_, pos, vel, eff
        assert wire.joint_state_from_cdr(serialize_message(msg)) == (
            sec * 1_000_000_000 + nanosec, "fr", names_, tuple(pos), tuple(vel),
            tuple(float(e) for e in eff))
    data = serialize_message(msg)
    assert wire.joint_state_from_cdr(data[:-9]) is None  # cut inside the velocity
    assert wire.wrench_stamped_from_cdr(b"\x00\x03" + data[2:]) is None


def test_wire_writer_and_analysis_import_no_rclpy():
    """The offline analysis and the shared wire modules run where rclpy is absent."""
    code = (
        "import sys\n"
        "for name in ('rclpy', 'sensor_msgs', 'std_msgs', 'builtin_interfaces'):\n"
        "    sys.modules[name] = None  # any import of them fails\n"
        "import msgs_util.wire, msgs_util.mcap_writer, msgs_util.bag_metadata, msgs_util.tf\n"
        "import esail_ros.analysis.reader, esail_ros.analysis.cli\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_commands_of_a_known_layout_read_fast_read_the_same():
    """The layout of the last command read is remembered (two unpacks for the next one of
    that layout); what it reads must be what a full parse reads, and a message of the
    same length but another layout (names, frame, counts) must be parsed in full."""
    def full(reader, data):
        wire._last_wrench[0] = wire._last_joint_state[0] = None
        return reader(data)

    rng = np.random.default_rng(5)
    joint_states = [
        wire.joint_state_cdr(10 ** 9 * k + 7, "", ["tether_1", "tether_2"],
                             effort=rng.normal(size=2)) for k in range(3)]
    joint_states += [
        wire.joint_state_cdr(5, "", ["tether_1", "tether_3"], effort=[1.0, 2.0]),  # names
        wire.joint_state_cdr(5, "x", ["tether_1", "tether_2"], effort=[1.0, 2.0]),
        wire.joint_state_cdr(5, "", ["a", "b"], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]),
        wire.joint_state_cdr(6, "", ["a", "b"], [-1.0, 2.0], [3.0, 4.5], [5.0, -0.0]),
        wire.joint_state_cdr(6, "", ["a", "b"], [1.0, 2.0, 3.0, 4.0], [], [5.0, 6.0]),
        serialize_message(JointState(name=["tether_1", "tether_2"], effort=[1.0, 2.0])),
    ]
    assert len(joint_states[3]) == len(joint_states[0])  # same length, other names
    wrenches = [wire.wrench_stamped_cdr(k, frame, (0.0, 0.0, 0.0), rng.normal(size=3))
                for k, frame in enumerate(["esail_body", "esail_body", "esail_bodx", "", ""])]
    wire._last_wrench[0] = wire._last_joint_state[0] = None
    for data in joint_states + joint_states[::-1]:
        got = wire.joint_state_from_cdr(data)
        assert got == full(wire.joint_state_from_cdr, data)
        assert wire.joint_state_from_cdr(data) == got  # the layout now known
    for data in wrenches + wrenches[::-1]:
        got = wire.wrench_stamped_from_cdr(data)
        assert got == full(wire.wrench_stamped_from_cdr, data)
        assert wire.wrench_stamped_from_cdr(data) == got
    assert wire.joint_state_from_cdr(joint_states[0][:-1]) is None  # cut: not the layout
    assert wire.wrench_stamped_from_cdr(b"\x00\x00" + wrenches[0][2:]) != \
        wire.wrench_stamped_from_cdr(wrenches[0])  # big endian: parsed as such
