"""QoS profiles of the esail_ros topics, and their rosbag2 YAML for MCAP channel metadata.

The ``offered_qos_profiles`` channel metadata is written as rosbag2 of ROS 2 Jazzy
writes it (bag metadata version 9, ``rosbag2_storage/src/rosbag2_storage/qos.cpp``,
``YAML::convert<rclcpp::QoS>::encode`` and ``serialize_rclcpp_qos_vector``): a
YAML sequence, one map per publisher, keys in the order ``history, depth,
reliability, durability, deadline, lifespan, liveliness,
liveliness_lease_duration, avoid_ros_namespace_conventions``; policies as rmw's
strings (``keep_last``, ``reliable``, ``best_effort``, ``transient_local``,
``volatile``, ``automatic``, ``system_default``, ... and ``unknown``);
durations as ``{sec, nsec}`` of the rmw time (infinite: 9223372036 s
854775807 ns, unspecified: 0 0). Humble and Iron wrote the policies as rmw
enum integers (version < 9). rosbag2's MCAP reader
(``rosbag2_storage_mcap/src/mcap_storage.cpp``) takes the version from the
``rosbag2`` metadata record's ``serialized_metadata`` and assumes 8 (integers)
when there is none, so the recorder writes that record (version 9) too.
"""

from __future__ import annotations

from collections.abc import Iterable

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from . import names
from .bag_metadata import METADATA_VERSION, rosbag2_yaml  # noqa: F401 (API)

#: Depth of the state topics' history. A reliable writer keeps at most this many samples
#: a reader has not acknowledged: the recorder may fall 1000 control ticks (10 s of
#: simulated time at 0.01 s) behind under load and still lose nothing.
STATE_DEPTH = 1000
#: Depth of the command topics' history, for the same reason.
COMMAND_DEPTH = 1000
#: Depth of the recorder's subscriptions: a slow recorder queues, it does not drop.
RECORDER_DEPTH = 5000

#: State published by the simulator (/esail/..., /diagnostics): reliable, volatile.
STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=STATE_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
#: /clock: reliable (compatible with rclpy's best-effort time source), volatile.
CLOCK = STATE
#: Controller commands: reliable, volatile.
COMMAND = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=COMMAND_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
#: /esail/fault/status: latched (transient-local, depth 1) so late joiners see it.
FAULT_STATUS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: /esail/fault/jam: reliable, volatile (the simulator's subscription: a jam is applied
#: when it arrives, never replayed).
FAULT_JAM = COMMAND
#: `esail jam`'s publisher: transient-local, depth 1, so that a reader matched only after
#: the jam went out (the recorder, discovered late) still receives it; volatile readers
#: (the simulator) match it too and get nothing replayed.
FAULT_JAM_TOOL = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def profile_for(topic: str) -> QoSProfile:
    """The QoS profile the service uses for ``topic``."""
    if topic == names.FAULT_STATUS:
        return FAULT_STATUS
    if topic in (names.CMD_TORQUE, names.CMD_THRUST, names.FAULT_JAM):
        return COMMAND
    return STATE


def recorder_profile(topic: str) -> QoSProfile:
    """The recorder's subscription QoS for a topic of the service: its QoS, deeper history;
    transient-local on /esail/fault/jam, to get the jam tool's message if matched late."""
    base = FAULT_JAM_TOOL if topic == names.FAULT_JAM else profile_for(topic)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORDER_DEPTH,
                      reliability=base.reliability, durability=base.durability)


def subscription_profile(offered: Iterable[QoSProfile], depth: int = STATE_DEPTH) -> QoSProfile:
    """A subscription QoS that matches every offered publisher QoS, as rosbag2 adapts it.

    Reliable if every publisher is reliable, else best effort; transient-local if
    every publisher is transient-local, else volatile.

    Parameters
    ----------
    offered : publisher QoS profiles on the topic (may be empty: reliable, volatile).
    depth : history depth of the subscription.
    """
    offered = list(offered)
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def accepts(subscription: QoSProfile, offered: Iterable[QoSProfile]) -> bool:
    """Whether a subscription with this QoS matches every offered publisher QoS.

    The two policies that decide matching here: a reliable subscription needs
    reliable publishers; a transient-local one needs transient-local publishers.
    """
    for q in offered:
        if (subscription.reliability == ReliabilityPolicy.RELIABLE
                and q.reliability != ReliabilityPolicy.RELIABLE):
            return False
        if (subscription.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and q.durability != DurabilityPolicy.TRANSIENT_LOCAL):
            return False
    return True


def _policy(value) -> str:
    """rmw's string of a policy (``reliable``, ``keep_last``, ...); ``unknown`` as rosbag2."""
    name = getattr(value, "name", None)
    return name.lower() if name else "unknown"


def _rmw_time(duration) -> dict[str, int]:
    """``{sec, nsec}`` of an rclpy Duration, as rmw_time_t (infinite: 2**63 - 1 ns)."""
    ns = max(int(duration.nanoseconds), 0)
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def profile_dict(q: QoSProfile) -> dict:
    """One profile as rosbag2 (Jazzy) encodes it: keys in its order, strings for policies."""
    return {
        "history": _policy(q.history),
        "depth": int(q.depth),
        "reliability": _policy(q.reliability),
        "durability": _policy(q.durability),
        "deadline": _rmw_time(q.deadline),
        "lifespan": _rmw_time(q.lifespan),
        "liveliness": _policy(q.liveliness),
        "liveliness_lease_duration": _rmw_time(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def offered_qos_profiles_yaml(profiles: Iterable[QoSProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata, byte for byte in rosbag2 Jazzy's layout.

    A YAML sequence of `profile_dict` maps as yaml-cpp's ``YAML::Dump`` emits it
    (block style, two-space indent, no final newline; ``[]`` when empty).
    """
    return rosbag2_yaml([profile_dict(q) for q in profiles])
