"""msgs_util on its own: schema text, QoS metadata, conversions, the MCAP writer.

Messages are real rclpy messages serialized with rclpy; files are read back with
mcap / mcap_ros2. No DDS traffic here.
"""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message

from esail_ros.nodes.recorder import Ros2McapWriter, cdr_stamp_ns
from msgs_util import conversions as conv
from msgs_util import names, qos, schemas

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize("type_name", sorted(set(names.TOPIC_TYPES.values())))
def test_schema_text_of_every_service_type_is_decodable(type_name):
    from mcap_ros2._dynamic import generate_dynamic

    text = schemas.schema_text(type_name)
    pkg, name = schemas.split_type_name(type_name)
    main = schemas.msg_file(type_name).read_text()
    assert text.startswith(main.rstrip("\n"))
    decoders = generate_dynamic(schemas.schema_name(type_name), text)
    assert schemas.schema_name(type_name) in decoders
    # every dependency once, after a separator line and a MSG: line
    blocks = text.split(schemas.SEPARATOR + "\n")
    deps = [b.splitlines()[0] for b in blocks[1:]]
    assert all(d.startswith("MSG: ") for d in deps)
    assert len(deps) == len(set(deps))


def test_schema_dependencies_in_rosbag2_layout():
    text = schemas.schema_text("nav_msgs/msg/Odometry")
    heads = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads[0] == "std_msgs/Header"
    for dep in ("builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                "geometry_msgs/Vector3"):
        assert dep in heads
    assert f"\n{'=' * 80}\nMSG: std_msgs/Header\n" in text


def test_schema_errors_name_the_type():
    with pytest.raises(schemas.SchemaError, match="NoSuchType"):
        schemas.schema_text("std_msgs/msg/NoSuchType")
    assert schemas.type_hash("std_msgs/msg/UInt8").startswith("RIHS01_")
    assert schemas.header_stamp_offset("sensor_msgs/msg/JointState") == 0
    assert schemas.header_stamp_offset("rosgraph_msgs/msg/Clock") == 0
    assert schemas.header_stamp_offset("visualization_msgs/msg/MarkerArray") is None


def test_field_types_skip_constants_and_bounds():
    text = "uint8 A=1\nstring<=5 s\nint32[3] a\nHeader h\nfoo/Bar[<=4] b  # c\n"
    assert schemas.field_types(text, "std_msgs") == ["std_msgs/Header", "foo/Bar"]


def test_qos_profiles_and_yaml():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert qos.profile_for(names.FAULT_STATUS).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.profile_for(names.HUB_ODOM).reliability == ReliabilityPolicy.RELIABLE
    loaded = yaml.safe_load(qos.offered_qos_profiles_yaml([qos.FAULT_STATUS, qos.STATE]))
    assert [p["durability"] for p in loaded] == [1, 2]  # rmw: transient local 1, volatile 2
    assert loaded[0]["depth"] == 1 and loaded[0]["reliability"] == 1
    assert loaded[1]["deadline"] == {"sec": 2147483647, "nsec": 4294967295}
    sub = qos.subscription_profile([qos.FAULT_STATUS])
    assert sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = qos.subscription_profile([qos.FAULT_STATUS, qos.STATE])
    assert mixed.durability == DurabilityPolicy.VOLATILE


def test_point_cloud_fields_and_round_trip():
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(7, 3)) * 100.0
    tether = np.array([0, 0, 0, 1, 1, 2, 3])
    node = np.array([0, 1, 2, 0, 1, 0, 0])
    tension = rng.uniform(0, 1, 7)
    msg = conv.point_cloud(12.34, pos, tether, node, tension)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "tether", "node", "tension"]
    assert msg.header.frame_id == names.FRAME_BODY
    back = deserialize_message(serialize_message(msg), type(msg))
    arr = conv.point_cloud_to_array(back)
    np.testing.assert_array_equal(np.column_stack([arr["x"], arr["y"], arr["z"]]), pos)
    np.testing.assert_array_equal(arr["tether"], tether + 1)  # tether_J, 1-based
    np.testing.assert_array_equal(arr["node"], node)
    np.testing.assert_array_equal(arr["tension"], tension)
    assert conv.stamp_ns(back.header.stamp) == 12_340_000_000


def test_joint_states_names_and_values():
    m = 3
    reels = conv.reels(1.0, [10.0, 11.0, 12.0], [0.2, 0.2, 0.0], [0.1, 0.2, 0.3])
    assert list(reels.name) == ["tether_1", "tether_2", "tether_3"]
    lib = conv.libration(1.0, [0.1, 0.2, 0.3], [-0.1, -0.2, -0.3], [1, 2, 3], [4, 5, 6])
    assert list(lib.name)[:2] == ["tether_1/in_plane", "tether_1/out_of_plane"]
    np.testing.assert_array_equal(
        conv.joint_values(lib, "position", ["tether_3/out_of_plane", "tether_2/in_plane"]),
        [-0.3, 0.2])
    ru = conv.remote_units(1.0, [0.008] * m, [0.5] * m)
    assert list(ru.name) == [f"remote_unit_{j}" for j in (1, 2, 3)] and not list(ru.position)
    cmd = conv.thrust_command(2.0, [0.005, 0.0, 0.005])
    np.testing.assert_array_equal(conv.thrust_from_command(cmd, m), [0.005, 0.0, 0.005])
    with pytest.raises(ValueError, match="tether_4"):
        conv.thrust_from_command(cmd, 4)
    with pytest.raises(ValueError, match="3 values for 2 names"):
        conv.joint_state(0.0, ["a", "b"], position=[1, 2, 3])


def test_odometry_body_twist_and_round_trip():
    from esail_ros.model.frames import (
        euler_from_quaternion_xyzw,
        quaternion_xyzw_from_euler,
        rotation_b2g,
    )

    euler = np.array([0.01, -0.02, 2.9])
    q = quaternion_xyzw_from_euler(euler)
    v_g = np.array([1.0, 29780.0, -3.0])
    snap = SimpleNamespace(t_s=0.25, hub_position_m=np.array([1.495978707e11, 1.5, -2.0]),
                           hub_quaternion_xyzw=q, hub_velocity_mps=v_g,
                           hub_omega_radps=np.array([1e-7, 2e-7, 0.0083776]))
    msg = deserialize_message(serialize_message(conv.odometry_from_snapshot(snap)),
                              type(conv.odometry_from_snapshot(snap)))
    assert (msg.header.frame_id, msg.child_frame_id) == (names.FRAME_HELIOCENTRIC,
                                                         names.FRAME_BODY)
    hub = conv.hub_state_from_odometry(msg)
    np.testing.assert_array_equal(hub["position_m"], snap.hub_position_m)
    np.testing.assert_array_equal(hub["omega_body_radps"], snap.hub_omega_radps)
    np.testing.assert_allclose(hub["velocity_body_mps"], rotation_b2g(euler).T @ v_g,
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(euler_from_quaternion_xyzw(hub["quaternion_xyzw"]), euler,
                               atol=1e-14)
    assert hub["t_ns"] == 250_000_000


def test_commands_fault_status_diagnostics_markers():
    w = conv.torque_command(0.5, [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(conv.torque_from_command(w), [1.0, -2.0, 3.0])
    w.wrench.torque.x = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        conv.torque_from_command(w)
    st = conv.fault_status(np.array([True, False, False, True]))
    assert list(st.data) == [1, 0, 0, 1]
    np.testing.assert_array_equal(conv.jammed_from_status(st, 4), [True, False, False, True])
    d = conv.diagnostic_array(3.0, [conv.diagnostic_status("s", 1, "warned",
                                                           {"residual": 1.25e-11, "ok": True})])
    v = conv.diagnostic_values(deserialize_message(serialize_message(d), type(d)))["s"]
    assert v == {"residual": "1.25e-11", "ok": "true", "level": "1", "message": "warned"}
    pos = np.arange(15, dtype=float).reshape(5, 3)
    mk = conv.markers(1.0, pos, np.array([0, 0, 1, 1, 1]), np.array([False, True]))
    kinds = [(m.ns, m.type) for m in mk.markers]
    assert kinds[0][0] == "hub" and kinds[-1][0] == "remote_units"
    assert len(mk.markers[1].points) == 2 and len(mk.markers[2].points) == 3
    assert len(mk.markers[-1].points) == 2  # one remote unit per tether, at the tip
    assert mk.markers[2].color.r == 1.0 and mk.markers[2].color.g < 0.5  # jammed: red


def test_message_class_and_to_dict():
    cls = conv.message_class("sensor_msgs/msg/JointState")
    d = conv.message_to_dict(cls(name=["a"] * 40), max_array=4)
    assert d["name"][:4] == ["a"] * 4 and d["name"][4] == "... (36 more)"
    with pytest.raises(ValueError, match="NoSuch"):
        conv.message_class("std_msgs/msg/NoSuch")


def test_mcap_writer_round_trip_in_memory():
    buf = io.BytesIO()
    msgs = [conv.reels(0.05 * k, [10.0 + k, 10.0], [0.2, 0.2], [0.1, 0.1]) for k in range(5)]
    clock = [conv.clock_msg(0.01 * k) for k in range(5)]
    with Ros2McapWriter(buf, chunk_size_bytes=256) as w:
        w.add_channel(names.TETHER_REELS, "sensor_msgs/msg/JointState",
                      qos.offered_qos_profiles_yaml([qos.STATE]),
                      schemas.type_hash("sensor_msgs/msg/JointState"))
        w.add_channel(names.CLOCK, "rosgraph_msgs/msg/Clock")
        for k, (m, c) in enumerate(zip(msgs, clock, strict=True)):
            data = serialize_message(m)
            assert cdr_stamp_ns(data) == conv.stamp_ns(m.header.stamp)
            w.write(names.TETHER_REELS, data, 1000 + k, cdr_stamp_ns(data))
            w.write(names.CLOCK, serialize_message(c), 1000 + k, conv.stamp_ns(c.clock))
        w.finish()
    w.finish()  # twice is fine
    buf.seek(0)
    reader = make_reader(buf, decoder_factories=[DecoderFactory()])
    assert reader.get_header().profile == "ros2"
    summary = reader.get_summary()
    assert summary.statistics.message_count == 10
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    ch = next(c for c in summary.channels.values() if c.topic == names.TETHER_REELS)
    assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["depth"] == qos.STATE_DEPTH
    assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    got = [(mm.log_time, mm.publish_time, list(dec.position))
           for _, c, mm, dec in reader.iter_decoded_messages(topics=[names.TETHER_REELS])]
    assert [g[0] for g in got] == [1000 + k for k in range(5)]
    assert [g[1] for g in got] == [50_000_000 * k for k in range(5)]
    assert [g[2][0] for g in got] == [10.0 + k for k in range(5)]
