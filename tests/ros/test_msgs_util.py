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
from sensor_msgs.msg import PointField

from msgs_util import conversions as conv
from msgs_util import names, qos, schemas
from msgs_util.mcap_writer import Ros2McapWriter
from msgs_util.wire import cdr_stamp_ns

pytestmark = pytest.mark.timeout(60)


SEP = "=" * 80


def _tree(root, files: dict[str, str]):
    """A share/ directory with the given ``pkg/msg/Name.ext`` files."""
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(text.encode())
    return [root]


@pytest.mark.parametrize("type_name", sorted(set(names.TOPIC_TYPES.values())))
def test_schema_text_of_every_service_type_is_decodable(type_name):
    from mcap_ros2._dynamic import generate_dynamic

    encoding, text = schemas.schema_definition(type_name)
    assert encoding == "ros2msg" and text == schemas.schema_text(type_name)
    main = schemas.msg_file(type_name).read_bytes().decode()
    decoders = generate_dynamic(schemas.schema_name(type_name), text)
    assert schemas.schema_name(type_name) in decoders
    # the type's own file verbatim, then each dependency once: "\n", 80 '=', "MSG: pkg/T"
    blocks = text.split("\n" + SEP + "\n")
    assert blocks[0] == main
    heads = [b.split("\n", 1)[0] for b in blocks[1:]]
    assert all(h.startswith("MSG: ") for h in heads) and len(heads) == len(set(heads))
    for block in blocks[1:]:
        head, body = block.split("\n", 1)
        assert body == schemas.msg_file(head[5:]).read_bytes().decode()  # verbatim
    assert SEP not in blocks[0]


def test_header_schema_is_rosbag2s_text():
    """std_msgs/Header as rosbag2 writes it: Header.msg, blank line, separator, Time.msg."""
    header = schemas.msg_file("std_msgs/msg/Header").read_bytes().decode()
    time_msg = schemas.msg_file("builtin_interfaces/msg/Time").read_bytes().decode()
    assert "\nbuiltin_interfaces/Time stamp\n" in header and header.endswith("\n")
    assert header.startswith("# Standard metadata")  # comments are kept
    expected = header + "\n" + SEP + "\nMSG: builtin_interfaces/Time\n" + time_msg
    assert schemas.schema_text("std_msgs/msg/Header") == expected
    assert schemas.schema_text("std_msgs/Header") == expected


def test_schema_layout_of_rosbag2s_own_test(tmp_path):
    # rosbag2_cpp/test/rosbag2_cpp/test_local_message_definition_source.cpp, can_find_msg_deps
    dirs = _tree(tmp_path, {
        "rosbag2_test_msgdefs/msg/ComplexMsg.msg": "rosbag2_test_msgdefs/BasicMsg b\n",
        "rosbag2_test_msgdefs/msg/BasicMsg.msg": "float32 c\n",
    })
    assert schemas.schema_text("rosbag2_test_msgdefs/ComplexMsg", dirs) == (
        "rosbag2_test_msgdefs/BasicMsg b\n"
        "\n"
        "================================================================================\n"
        "MSG: rosbag2_test_msgdefs/BasicMsg\n"
        "float32 c\n")


def test_schema_dependencies_sorted_depth_first_once(tmp_path):
    root = ("# pkg/Commented c is a comment\n"
            "pkg/Zeta z\n"
            "Alpha a  # no package: this package\n"
            "uint8 K=1\n"
            "string<=5 s\n"
            "\n"
            "  pkg/Alpha[3] again\n"
            "Beta[<=2] b\n")
    dirs = _tree(tmp_path, {"pkg/msg/Root.msg": root, "pkg/msg/Alpha.msg": "pkg/Beta x\n",
                            "pkg/msg/Beta.msg": "float64 y", "pkg/msg/Zeta.msg": "Beta q\n"})
    assert schemas.msg_dependencies(root, "pkg") == ["pkg/Alpha", "pkg/Beta", "pkg/Zeta"]
    assert schemas.schema_text("pkg/msg/Root", dirs) == (
        root
        + "\n" + SEP + "\nMSG: pkg/Alpha\npkg/Beta x\n"
        + "\n" + SEP + "\nMSG: pkg/Beta\nfloat64 y"  # no final newline in that file
        + "\n" + SEP + "\nMSG: pkg/Zeta\nBeta q\n")


def test_schema_falls_back_to_idl_as_rosbag2(tmp_path):
    dirs = _tree(tmp_path, {
        "pkg/msg/Root.msg": "pkg/Gone g\n",
        "pkg/msg/Root.idl": '#include "pkg/msg/Gone.idl"\nmodule pkg { };\n',
        "pkg/msg/Gone.idl": "module pkg { };\n",
    })
    with pytest.raises(schemas.SchemaError, match="Gone"):
        schemas.schema_text("pkg/msg/Root", dirs)
    encoding, text = schemas.schema_definition("pkg/msg/Root", dirs)
    assert encoding == "ros2idl"
    assert text == (SEP + "\nIDL: pkg/msg/Root\n" + '#include "pkg/msg/Gone.idl"\nmodule pkg { };\n'
                    + "\n" + SEP + "\nIDL: pkg/msg/Gone\nmodule pkg { };\n")


def test_odometry_dependencies_in_rosbag2_order():
    text = schemas.schema_text("nav_msgs/msg/Odometry")
    heads = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                     "geometry_msgs/Point", "geometry_msgs/Quaternion",
                     "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                     "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]
    assert f"\n\n{SEP}\nMSG: std_msgs/Header\n# Standard metadata" in text


def test_schema_errors_name_the_type():
    with pytest.raises(schemas.SchemaError, match="NoSuchType"):
        schemas.schema_text("std_msgs/msg/NoSuchType")
    with pytest.raises(schemas.SchemaError, match="NoSuchType"):
        schemas.schema_definition("std_msgs/msg/NoSuchType")
    assert schemas.type_hash("std_msgs/msg/UInt8").startswith("RIHS01_")
    assert schemas.header_stamp_offset("sensor_msgs/msg/JointState") == 0
    assert schemas.header_stamp_offset("rosgraph_msgs/msg/Clock") == 0
    assert schemas.header_stamp_offset("visualization_msgs/msg/MarkerArray") is None


#: rosbag2 (Jazzy) channel metadata of a latched topic as rclpy's graph reports it
#: (history unknown, depth 0, infinite durations), written out by hand.
JAZZY_LATCHED_YAML = """- history: unknown
  depth: 0
  reliability: reliable
  durability: transient_local
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false"""


def test_offered_qos_yaml_is_jazzys_layout():
    from rclpy.duration import Infinite
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    graph = QoSProfile(history=HistoryPolicy.UNKNOWN, depth=0,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL, deadline=Infinite,
                       lifespan=Infinite, liveliness=LivelinessPolicy.AUTOMATIC,
                       liveliness_lease_duration=Infinite)
    assert qos.offered_qos_profiles_yaml([graph]) == JAZZY_LATCHED_YAML
    assert qos.offered_qos_profiles_yaml([]) == "[]"
    loaded = yaml.safe_load(qos.offered_qos_profiles_yaml([qos.FAULT_STATUS, qos.STATE]))
    assert [p["durability"] for p in loaded] == ["transient_local", "volatile"]
    assert [p["history"] for p in loaded] == ["keep_last", "keep_last"]
    assert loaded[0]["depth"] == 1 and loaded[0]["reliability"] == "reliable"
    assert loaded[1]["deadline"] == {"sec": 0, "nsec": 0}  # unspecified
    assert loaded[1]["liveliness"] == "system_default"
    assert list(loaded[1]) == ["history", "depth", "reliability", "durability", "deadline",
                               "lifespan", "liveliness", "liveliness_lease_duration",
                               "avoid_ros_namespace_conventions"]
    be = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert yaml.safe_load(qos.offered_qos_profiles_yaml([be]))[0]["reliability"] == "best_effort"


def test_rosbag2_yaml_block_layout():
    # the layout of a rosbag2 metadata.yaml (yaml-cpp's emitter)
    text = qos.rosbag2_yaml({
        "version": 9, "topics_with_message_count": [
            {"topic_metadata": {"name": "/a", "offered_qos_profiles": [{"depth": 1}]},
             "message_count": 3}],
        "compression_format": "", "relative_file_paths": [], "custom_data": None,
        "flag": False, "odd": "12: x"})
    assert text == (
        "version: 9\n"
        "topics_with_message_count:\n"
        "  - topic_metadata:\n"
        "      name: /a\n"
        "      offered_qos_profiles:\n"
        "        - depth: 1\n"
        "    message_count: 3\n"
        'compression_format: ""\n'
        "relative_file_paths:\n"
        "  []\n"
        "custom_data: ~\n"
        "flag: false\n"
        'odd: "12: x"')
    assert yaml.safe_load(text)["odd"] == "12: x"


def test_subscription_qos_adapts_to_offers():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    be = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert qos.profile_for(names.FAULT_STATUS).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.profile_for(names.HUB_ODOM).reliability == ReliabilityPolicy.RELIABLE
    sub = qos.subscription_profile([qos.FAULT_STATUS])
    assert sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert sub.reliability == ReliabilityPolicy.RELIABLE
    mixed = qos.subscription_profile([qos.FAULT_STATUS, qos.STATE])
    assert mixed.durability == DurabilityPolicy.VOLATILE
    assert qos.subscription_profile([qos.COMMAND, be]).reliability == ReliabilityPolicy.BEST_EFFORT
    assert not qos.accepts(qos.recorder_profile(names.CMD_TORQUE), [qos.COMMAND, be])
    assert qos.accepts(qos.subscription_profile([qos.COMMAND, be]), [qos.COMMAND, be])
    assert not qos.accepts(qos.recorder_profile(names.FAULT_STATUS), [qos.STATE])
    assert qos.accepts(qos.recorder_profile(names.HUB_ODOM), [qos.STATE, qos.FAULT_STATUS])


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
    assert [f.datatype for f in msg.fields[:3]] == [PointField.FLOAT32] * 3  # RViz's kind
    # positions rounded to float32 (nearest), nothing more
    np.testing.assert_array_equal(np.column_stack([arr["x"], arr["y"], arr["z"]]),
                                  pos.astype(np.float32))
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
    with Ros2McapWriter(buf, chunk_size_bytes=256, ros_distro="jazzy",
                        extra_metadata={"time_base": "simulation"}) as w:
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
    by_topic = {c.topic: c for c in summary.channels.values()}
    ch = by_topic[names.TETHER_REELS]
    assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["depth"] == qos.STATE_DEPTH
    assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    # rosbag2 writes both keys on every channel, empty if unknown
    assert by_topic[names.CLOCK].metadata == {"offered_qos_profiles": "[]", "topic_type_hash": ""}
    schema = summary.schemas[ch.schema_id]
    assert schema.data.decode() == schemas.schema_text("sensor_msgs/msg/JointState")
    got = [(mm.log_time, mm.publish_time, list(dec.position))
           for _, c, mm, dec in reader.iter_decoded_messages(topics=[names.TETHER_REELS])]
    assert [g[0] for g in got] == [1000 + k for k in range(5)]
    assert [g[1] for g in got] == [50_000_000 * k for k in range(5)]
    assert [g[2][0] for g in got] == [10.0 + k for k in range(5)]

    # the rosbag2 metadata records: at open (no topic yet) and at the end
    records = list(reader.iter_metadata())
    assert [r.name for r in records] == ["rosbag2", "rosbag2", "esail_ros"]
    first, last = (yaml.safe_load(r.metadata["serialized_metadata"]) for r in records[:2])
    assert set(records[0].metadata) == {"serialized_metadata"}
    assert first["version"] == 9 and first["message_count"] == 0
    assert first["topics_with_message_count"] == []
    assert last["version"] == 9 and last["storage_identifier"] == "mcap"
    assert last["ros_distro"] == "jazzy" and last["message_count"] == 10
    assert last["starting_time"] == {"nanoseconds_since_epoch": 1000}
    assert last["duration"] == {"nanoseconds": 4}
    topics = {t["topic_metadata"]["name"]: t for t in last["topics_with_message_count"]}
    reels = topics[names.TETHER_REELS]
    assert reels["message_count"] == 5
    assert reels["topic_metadata"]["type"] == "sensor_msgs/msg/JointState"
    assert reels["topic_metadata"]["serialization_format"] == "cdr"
    # version 9: the QoS is a YAML sequence in the bag metadata, strings for policies
    assert reels["topic_metadata"]["offered_qos_profiles"] == yaml.safe_load(
        ch.metadata["offered_qos_profiles"])
    assert reels["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert records[2].metadata["time_base"] == "simulation"
    assert int(records[2].metadata["wall_last_message_ns"]) >= int(
        records[2].metadata["wall_first_message_ns"]) > 1.6e18
