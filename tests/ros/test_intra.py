"""In-process delivery (`esail_ros.nodes.intra`) between rclpy nodes of one process, on
this test process's own domain: deferred to the spin loop, in publishing order, once per
subscription, and on DDS too when a subscription outside its reach has matched."""

from __future__ import annotations

import time

import pytest

from msgs_util import qos

from .conftest import needs_core

pytestmark = needs_core


class _Stop:
    def __init__(self, until) -> None:
        self.until = until

    def __bool__(self) -> bool:
        return bool(self.until())


@pytest.mark.timeout(60)
@pytest.mark.parametrize("typed_subscriber", [False, True])
def test_in_process_delivery_is_deferred_ordered_once_and_dds_only_when_needed(
        peer, typed_subscriber):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import serialize_message
    from std_msgs.msg import UInt8MultiArray

    from esail_ros.nodes.intra import SETTLE_S, IntraProcess

    a = rclpy.create_node("intra_test_a")
    b = rclpy.create_node("intra_test_b")
    raw: list[bytes] = []
    typed: list[list[int]] = []
    pub = a.create_publisher(UInt8MultiArray, "intra_test", qos.STATE)
    b.create_subscription(UInt8MultiArray, "intra_test", raw.append, qos.STATE, raw=True)
    if typed_subscriber:  # rclpy's typed subscription: only DDS reaches it
        b.create_subscription(UInt8MultiArray, "intra_test",
                              lambda msg: typed.append(list(msg.data)), qos.STATE)
    intra = IntraProcess()
    executor = EventsExecutor()
    for node in (a, b):
        intra.adopt(node)
        executor.add_node(node)
    count = 200
    sent: list[bytes] = []
    inside_publish: list[int] = []

    def tick() -> None:
        if len(sent) >= count:
            return
        data = serialize_message(UInt8MultiArray(data=[len(sent) % 256, len(sent) // 256]))
        before = len(raw)
        pub.publish(data)
        inside_publish.append(len(raw) - before)  # delivered inside publish: never
        sent.append(data)

    try:
        # past the settling time of the new subscriptions, DDS matched
        deadline = time.monotonic() + SETTLE_S + 1.0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        timer = a.create_timer(0.002, tick)
        intra.spin(executor, _Stop(lambda: len(raw) >= count
                                   and (not typed_subscriber or len(typed) >= count)
                                   or time.monotonic() > deadline + 30))
        timer.cancel()
        end = time.monotonic() + 0.5  # any late DDS copy would arrive now
        while time.monotonic() < end:
            intra.drain()
            executor.spin_once(timeout_sec=0.05)
    finally:
        for node in (a, b):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
    assert set(inside_publish) == {0}
    assert raw == sent  # every message once, in order (its DDS copy, if any, dropped)
    assert intra.delivered == count
    if typed_subscriber:
        assert typed == [[k % 256, k // 256] for k in range(count)]
        assert intra.also_on_dds == count  # the typed subscription needs DDS
    else:
        assert intra.also_on_dds == 0  # nobody outside: DDS skipped
