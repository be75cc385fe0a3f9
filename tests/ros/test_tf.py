"""/tf: msgs_util.tf's CDR decoded by an independent decoder (mcap_ros2's dynamic decoder,
fed with the schema text the recorder and the bridge write), its reading of rclpy's
serialized Odometry, the recorder's choice of source, and the /tf of real recorded runs
composed and compared with the odometry."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names, schemas, tf

from .conftest import needs_core, rel, ros_env, short_params

pytestmark = pytest.mark.timeout(60)


def _decode(data: bytes):
    return generate_dynamic(tf.TF_MESSAGE_TYPE, tf.tf_message_schema_text())[
        tf.TF_MESSAGE_TYPE](data)


def test_schema_text_is_definition_then_transform_stamped():
    text = tf.tf_message_schema_text()
    assert text.startswith(tf.TF_MESSAGE_DEFINITION + "\n" + "=" * 80
                           + "\nMSG: geometry_msgs/TransformStamped\n")
    # the dependency's own text follows as rosbag2 writes it for that type
    assert text.endswith(schemas.schema_text("geometry_msgs/msg/TransformStamped"))
    for dep in ("std_msgs/Header", "geometry_msgs/Transform", "geometry_msgs/Vector3",
                "geometry_msgs/Quaternion", "builtin_interfaces/Time"):
        assert text.count(f"\nMSG: {dep}\n") == 1, dep


def test_odometry_transforms_decode_to_the_values_given():
    stamp_ns = 12 * 1_000_000_000 + 340_000_000
    position = (1.495978707e11, -2.5e-3, 7.0)
    s = math.sqrt(0.5)
    quat = (0.0, 0.0, s, s)
    data = tf.encode_tf_message(tf.odometry_transforms(stamp_ns, position, quat))
    assert data[:4] == b"\x00\x01\x00\x00"
    msg = _decode(data)
    assert len(msg.transforms) == 2
    first, second = msg.transforms
    assert (first.header.frame_id, first.child_frame_id) == ("heliocentric",
                                                             "esail_hub_inertial")
    assert (second.header.frame_id, second.child_frame_id) == ("esail_hub_inertial",
                                                               "esail_body")
    for t in (first, second):
        assert (t.header.stamp.sec, t.header.stamp.nanosec) == (12, 340_000_000)
    tr = first.transform.translation
    assert (tr.x, tr.y, tr.z) == position
    r = first.transform.rotation
    assert (r.x, r.y, r.z, r.w) == (0.0, 0.0, 0.0, 1.0)
    tr = second.transform.translation
    assert (tr.x, tr.y, tr.z) == (0.0, 0.0, 0.0)
    r = second.transform.rotation
    assert (r.x, r.y, r.z, r.w) == quat


@pytest.mark.parametrize("stamp_ns,position,quat", [
    (0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
    (2**31 * 1_000_000_000 - 1, (1.495978707e11, -1e-300, 7.5), (-0.5, 0.5, -0.5, 0.5)),
    (123_456_789, (-3.0, 2.0, -1.0), (1.0, 0.0, 0.0, 0.0)),
])
def test_precomputed_layout_is_the_general_encoding(stamp_ns, position, quat):
    assert tf.odometry_tf_cdr(stamp_ns, position, quat) == tf.encode_tf_message(
        tf.odometry_transforms(stamp_ns, position, quat))
    with pytest.raises(ValueError, match="negative stamp"):
        tf.odometry_tf_cdr(-1, position, quat)


@pytest.mark.parametrize("frames", [("a", "bc"), ("abc", "d"), ("", "esail_body_x")])
def test_alignment_with_odd_frame_lengths(frames):
    # string lengths that leave every residue mod 8 before the float64 fields
    trs = [tf.Transform(5, frames[0], frames[1], (1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9)),
           tf.Transform(6, frames[1], frames[0] + "z", (4.0, 5.0, 6.0))]
    msg = _decode(tf.encode_tf_message(trs))
    assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [
        (frames[0], frames[1]), (frames[1], frames[0] + "z")]
    assert msg.transforms[0].transform.rotation.w == 0.9
    assert msg.transforms[1].transform.translation.z == 6.0
    assert msg.transforms[1].header.stamp.nanosec == 6


def test_empty_message_and_negative_stamp():
    assert len(_decode(tf.encode_tf_message([])).transforms) == 0
    with pytest.raises(ValueError, match="negative stamp"):
        tf.encode_tf_message([tf.Transform(-1, "a", "b", (0.0, 0.0, 0.0))])


@pytest.mark.parametrize("frames", [("heliocentric", "esail_body"), ("", "b"),
                                    ("abc", "defgh"), ("x" * 13, "")])
@pytest.mark.parametrize("stamp", [(0, 0), (7, 5), (2**31 - 1, 999_999_999)])
def test_odometry_pose_from_cdr_reads_what_rclpy_serialized(frames, stamp):
    # frame ids of every length residue: the pose's 8-alignment moves with them
    from builtin_interfaces.msg import Time
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    msg = Odometry()
    msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    msg.header.frame_id, msg.child_frame_id = frames
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = 1.495978707e11, -3.25, 0.125
    q.x, q.y, q.z, q.w = 0.1, -0.2, 0.3, math.sqrt(1 - 0.14)
    msg.pose.covariance[0] = 99.0  # what follows the pose is not read
    msg.twist.twist.angular.z = 0.0084
    data = serialize_message(msg)
    stamp_ns = stamp[0] * 1_000_000_000 + stamp[1]
    assert tf.odometry_pose_from_cdr(data) == (
        stamp_ns, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
    assert tf.tf_message_from_odometry_cdr(data) == tf.encode_tf_message(
        tf.odometry_transforms(stamp_ns, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)))


def test_odometry_pose_from_cdr_refuses_what_it_cannot_read():
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    data = serialize_message(Odometry())
    assert tf.odometry_pose_from_cdr(data[:40]) is None  # cut inside the pose
    assert tf.odometry_pose_from_cdr(b"\x00\x02\x00\x00" + data[4:]) is None  # XCDR2
    assert tf.tf_message_from_odometry_cdr(b"") is None
    assert tf.tf_message_from_odometry_cdr(data[:40]) is None
    assert tf.tf_message_from_odometry_cdr(b"\x00\x02\x00\x00" + data[4:]) is None
    from builtin_interfaces.msg import Time

    msg = Odometry()
    msg.header.stamp = Time(sec=-1, nanosec=0)
    assert tf.tf_message_from_odometry_cdr(serialize_message(msg)) is None  # negative


SIM = (names.SIMULATOR_NODE, names.DEFAULT_NAMESPACE, tf.TF_MESSAGE_TYPE)


@pytest.mark.parametrize("subscribed,publishers,namespace,want", [
    # the pip-only install: no /tf subscription, whatever the graph shows
    (False, [], "/esail", tf.TF_SYNTHESISED),
    (False, [SIM], "/esail", tf.TF_SYNTHESISED),
    # a full install: the service's simulator publishes it
    (True, [SIM], "/esail", tf.TF_LIVE),
    (True, [("robot_state_publisher", "/", tf.TF_MESSAGE_TYPE), SIM], "esail/", tf.TF_LIVE),
    # ... not this service's simulator, or not that type: made from the odometry
    (True, [], "/esail", tf.TF_SYNTHESISED),
    (True, [SIM], "/other", tf.TF_SYNTHESISED),
    (True, [("robot_state_publisher", "/esail", tf.TF_MESSAGE_TYPE)], "/esail",
     tf.TF_SYNTHESISED),
    (True, [(names.SIMULATOR_NODE, "/esail", "std_msgs/msg/String")], "/esail",
     tf.TF_SYNTHESISED),
])
def test_recorded_tf_source(subscribed, publishers, namespace, want):
    assert tf.recorded_tf_source(subscribed, publishers, namespace) == want


def _quat_mul(a, b):
    """Hamilton product of (x, y, z, w) quaternions: the rotation b, then a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def _rotate(q, v):
    """v rotated by the unit quaternion q (x, y, z, w): q v q*."""
    u = np.array(q[:3])
    return 2 * np.dot(u, v) * u + (q[3] ** 2 - np.dot(u, u)) * v + 2 * q[3] * np.cross(u, v)


@needs_core
@pytest.mark.timeout(150)
def test_recorded_tf_composes_to_the_odometry_pose(tmp_path):
    """An `esail launch` run (three processes over DDS, recorder on): each recorded
    odometry stamp has exactly one /tf, heliocentric -> esail_hub_inertial -> esail_body,
    whose composition is the odometry's pose (1e-9 relative), and esail_body's Z axis,
    the spin axis, starts along the heliocentric Z (docs/model.md, section 2)."""
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 0.2})
    bag = tmp_path / "tf.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file),
         "--out", str(bag), "--quiet", "--log-dir", str(tmp_path / "logs")],
        env=ros_env(), text=True, capture_output=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr

    odom, tfs = {}, []
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, ch, msg, dec in reader.iter_decoded_messages():
            if ch.topic == tf.TF_TOPIC:
                assert (schema.name, schema.encoding) == (tf.TF_MESSAGE_TYPE,
                                                          schemas.SCHEMA_ENCODING)
                tfs.append((msg, dec))
            elif rel(ch.topic) == names.HUB_ODOM:
                odom.setdefault(_ns(dec.header.stamp), []).append(dec)
    # every tick from t = 0 to 0.2 s at case E's 0.01 s control period
    assert set(odom) == {k * 10_000_000 for k in range(21)}
    by_stamp: dict[int, list] = {}
    for msg, dec in tfs:
        stamps = {_ns(t.header.stamp) for t in dec.transforms}
        assert len(stamps) == 1 and msg.publish_time in stamps
        by_stamp.setdefault(stamps.pop(), []).append(dec)
    assert set(by_stamp) == set(odom)
    # one /tf per odometry message received (a state re-sent while waiting, twice)
    assert {s: len(v) for s, v in by_stamp.items()} == {s: len(v) for s, v in odom.items()}

    for stamp, (first, *_rest) in sorted(by_stamp.items()):
        helio, body = first.transforms
        assert (helio.header.frame_id, helio.child_frame_id,
                body.header.frame_id, body.child_frame_id) == (
            names.FRAME_HELIOCENTRIC, tf.FRAME_HUB_INERTIAL,
            tf.FRAME_HUB_INERTIAL, names.FRAME_BODY)
        t1, q1 = _vec(helio.transform.translation), _quat(helio.transform.rotation)
        t2, q2 = _vec(body.transform.translation), _quat(body.transform.rotation)
        # esail_body in heliocentric: p_h = t1 + R(q1) (t2 + R(q2) p_b)
        position = t1 + _rotate(q1, t2)
        rotation = _quat_mul(q1, q2)
        pose = odom[stamp][0].pose.pose
        want_p, want_q = _vec(pose.position), _quat(pose.orientation)
        assert np.max(np.abs(position - want_p)) <= 1e-9 * np.max(np.abs(want_p))
        rotation *= np.sign(np.dot(rotation, want_q))  # q and -q are one rotation
        assert np.max(np.abs(rotation - want_q)) <= 1e-9
        if stamp == 0:
            z_b = _rotate(rotation, np.array([0.0, 0.0, 1.0]))
            assert np.allclose(z_b, [0.0, 0.0, 1.0], atol=1e-9), z_b
            w = odom[stamp][0].twist.twist.angular  # body frame: the spin about Z_b
            assert abs(w.z) > 100 * max(abs(w.x), abs(w.y))


@needs_core
@pytest.mark.skipif(conv.tf_message_class() is None, reason=(
    "tf2_msgs is not importable (the pip-only install has no wheel): the simulator "
    "publishes no live /tf; the recording's /tf is synthesised "
    "(test_recorded_tf_composes_to_the_odometry_pose)"))
@pytest.mark.timeout(150)
def test_live_tf_goes_out_with_each_odometry(tmp_path, procs, peer):
    """A full ROS install: the simulator publishes /tf with each odometry (same stamp,
    same pose, sim time), and the recording holds that live /tf once per state."""
    from nav_msgs.msg import Odometry

    from msgs_util import qos

    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 0.2})
    bag = tmp_path / "live.mcap"
    odom, live = [], []
    peer.node.create_subscription(Odometry, names.HUB_ODOM, odom.append, qos.STATE)
    peer.node.create_subscription(conv.tf_message_class(), tf.TF_TOPIC, live.append,
                                  qos.STATE)
    procs.node("recorder", "recorder", params_file, f"output:={bag}")
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file, "wait_for_subscribers:=true")
    assert peer.spin(120, lambda: procs.procs["simulator"].poll() is not None)
    assert procs.procs["simulator"].returncode == 0, procs.log("simulator")
    peer.spin(1.0)
    assert procs.stop("recorder") == 0, procs.log("recorder")
    poses = {conv.stamp_ns(m.header.stamp): m.pose.pose for m in odom}
    assert len(poses) == 21
    for msg in live:
        helio, body = msg.transforms
        stamp = conv.stamp_ns(helio.header.stamp)
        assert stamp == conv.stamp_ns(body.header.stamp) and stamp in poses
        assert helio.transform.translation.x == poses[stamp].position.x
        assert body.transform.rotation.w == poses[stamp].orientation.w
    assert {conv.stamp_ns(m.transforms[0].header.stamp) for m in live} == set(poses)
    with bag.open("rb") as f:
        recorded = [m for _, ch, m in make_reader(f).iter_messages()
                    if ch.topic == tf.TF_TOPIC]
        f.seek(0)
        n_odom = sum(1 for _, ch, _ in make_reader(f).iter_messages()
                     if rel(ch.topic) == names.HUB_ODOM)
    assert len(recorded) == n_odom  # the live one only, none synthesised beside it


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _quat(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w])
