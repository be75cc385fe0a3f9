"""msgs_util.tf: the synthesised /tf, decoded by an independent CDR decoder (mcap_ros2's
dynamic decoder, fed with the schema text the bridge advertises)."""

from __future__ import annotations

import math

import pytest
from mcap_ros2._dynamic import generate_dynamic

from msgs_util import schemas, tf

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
