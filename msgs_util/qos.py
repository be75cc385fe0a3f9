"""QoS profiles of the esail_ros topics, and their rosbag2 YAML for MCAP channel metadata."""

from __future__ import annotations

from collections.abc import Iterable

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from . import names

#: Depth of the state topics' history: the recorder must not lose a burst.
STATE_DEPTH = 100
#: Depth of the command topics' history (the recorder must not lose a burst either).
COMMAND_DEPTH = 100
#: Depth of the recorder's subscriptions: a slow recorder queues, it does not drop.
RECORDER_DEPTH = 1000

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
#: /esail/fault/jam: reliable, volatile.
FAULT_JAM = COMMAND


def profile_for(topic: str) -> QoSProfile:
    """The QoS profile the service uses for ``topic``."""
    if topic == names.FAULT_STATUS:
        return FAULT_STATUS
    if topic in (names.CMD_TORQUE, names.CMD_THRUST, names.FAULT_JAM):
        return COMMAND
    return STATE


def recorder_profile(topic: str) -> QoSProfile:
    """The recorder's subscription QoS for a topic of the service: its QoS, deeper history."""
    base = profile_for(topic)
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


def _duration_yaml(duration, indent: str) -> list[str]:
    ns = int(duration.nanoseconds)
    if ns <= 0 or ns >= 0x7FFFFFFF * 10**9:  # default / infinite, as rosbag2 writes it
        sec, nsec = 2147483647, 4294967295
    else:
        sec, nsec = divmod(ns, 10**9)
    return [f"{indent}  sec: {sec}", f"{indent}  nsec: {nsec}"]


def offered_qos_profiles_yaml(profiles: Iterable[QoSProfile]) -> str:
    """The rosbag2 ``offered_qos_profiles`` channel metadata: a YAML list of profiles.

    Policies are written as rmw enum integers (history, reliability, durability,
    liveliness) and durations as ``{sec, nsec}``, the layout every rosbag2 since
    Foxy reads.
    """
    lines: list[str] = []
    for q in profiles:
        liveliness = q.liveliness if q.liveliness is not None else LivelinessPolicy.AUTOMATIC
        lines.append(f"- history: {int(q.history)}")
        lines.append(f"  depth: {int(q.depth)}")
        lines.append(f"  reliability: {int(q.reliability)}")
        lines.append(f"  durability: {int(q.durability)}")
        lines.append("  deadline:")
        lines.extend(_duration_yaml(q.deadline, "  "))
        lines.append("  lifespan:")
        lines.extend(_duration_yaml(q.lifespan, "  "))
        lines.append(f"  liveliness: {int(liveliness)}")
        lines.append("  liveliness_lease_duration:")
        lines.extend(_duration_yaml(q.liveliness_lease_duration, "  "))
        avoid = str(bool(q.avoid_ros_namespace_conventions)).lower()
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
    return "\n".join(lines) + ("\n" if lines else "[]")
