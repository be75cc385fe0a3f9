"""``esail replay FILE.mcap [--rate R] [--loop] [--start-paused]``: a recording, live again.

Publishes the recorded messages back on the ROS graph (and so through the Foxglove
bridge), like ``ros2 bag play``: node ``esail_replay``, the recorded CDR bytes
published raw (serialized) in log-time order, paced on the wall clock at ``--rate``
times the recorded simulation time, each topic with the QoS its publishers offered
when it was recorded (reliability, durability, depth; the service's own profile if
the recording has none).

**Clock.** The service's recordings hold /clock; it is replayed as recorded and is
then the replay's clock. A recording without /clock gets one from the replay itself,
``rosgraph_msgs/Clock`` at the log time of each message (at most every
``--clock-period`` of simulated time), so nodes with ``use_sim_time`` follow it.

**Pause.** ``~/pause`` (std_srvs/SetBool) pauses and resumes; ``--start-paused``
starts paused. ``--loop`` starts again at the end. ``--wait-for-subscribers S``
waits (at most S seconds of wall time) until every topic has a subscriber before the
first message, so a recorder started beforehand gets everything.
Exit codes: 0 done, 1 failed, 2 bad input, 130/143 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from msgs_util import names, qos

NODE_NAME = "esail_replay"
#: Longest single wait of the pacing loop, s: how fast a signal or ~/pause is seen.
SLICE_S = 0.05


def recorded_profile(topic: str, offered_qos_yaml: str):
    """The QoS to publish ``topic`` with: the first recorded offered profile, else the
    service's own (`msgs_util.qos.profile_for`)."""
    import yaml
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    try:
        profiles = yaml.safe_load(offered_qos_yaml or "[]") or []
    except yaml.YAMLError:
        profiles = []
    if not profiles or not isinstance(profiles[0], dict):
        return qos.profile_for(topic)
    p = profiles[0]
    reliability = {"best_effort": ReliabilityPolicy.BEST_EFFORT}.get(
        str(p.get("reliability")), ReliabilityPolicy.RELIABLE)
    durability = {"transient_local": DurabilityPolicy.TRANSIENT_LOCAL}.get(
        str(p.get("durability")), DurabilityPolicy.VOLATILE)
    depth = int(p.get("depth") or 0) or qos.STATE_DEPTH
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


def read_recording(path: Path):
    """(channels, messages): topic -> (type name, offered QoS YAML); [(log ns, topic, bytes)].

    Raises ValueError naming the file if it is not a readable ros2/cdr MCAP file.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    channels: dict[str, tuple[str, str]] = {}
    messages: list[tuple[int, str, bytes]] = []
    try:
        with path.open("rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                if channel.message_encoding != "cdr" or schema is None:
                    continue
                if channel.topic not in channels:
                    channels[channel.topic] = (schema.name,
                                               channel.metadata.get("offered_qos_profiles", ""))
                messages.append((message.log_time, channel.topic, message.data))
    except (McapError, OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable MCAP recording ({exc})") from exc
    if not messages:
        raise ValueError(f"{path}: no cdr messages to replay")
    return channels, messages


def main(argv: Sequence[str] | None = None) -> int:
    """``esail replay FILE.mcap [options]``; returns the exit code."""
    ap = argparse.ArgumentParser(prog="esail replay", description=__doc__.splitlines()[0])
    ap.add_argument("recording", help="an MCAP recording of the service (esail launch)")
    ap.add_argument("--rate", type=float, default=1.0,
                    help="simulated seconds replayed per wall second (default 1)")
    ap.add_argument("--loop", action="store_true", help="start again at the end")
    ap.add_argument("--start-paused", action="store_true", help="start paused (~/pause false)")
    ap.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                    help="wait up to S s of wall time for a subscriber on every topic")
    ap.add_argument("--clock-period", type=float, default=0.01, metavar="S",
                    help="own /clock period in simulated time if the recording has none")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    if not args.rate > 0:
        print(f"esail replay: --rate {args.rate}: must be > 0", file=sys.stderr)
        return 2
    if not args.clock_period > 0:
        print(f"esail replay: --clock-period {args.clock_period}: must be > 0", file=sys.stderr)
        return 2
    try:
        channels, messages = read_recording(Path(args.recording))
    except ValueError as exc:
        print(f"esail replay: {exc}", file=sys.stderr)
        return 2
    from esail_ros.nodes import init_ros, make_executor, shutdown

    from . import ensure_local_discovery

    ensure_local_discovery()
    _, stop = init_ros([sys.argv[0]])
    node = executor = None
    try:
        node, executor, publishers = _make_node(channels, args)
        if publishers is None:
            return 2
        executor = make_executor("events")
        executor.add_node(node)
        return _play(node, executor, publishers, messages, args, stop)
    finally:
        shutdown(node, executor)


def _make_node(channels, args):
    import rclpy
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool

    from msgs_util import conversions as conv

    node = rclpy.create_node(NODE_NAME)
    publishers = {}
    for topic, (type_name, offered) in channels.items():
        try:
            cls = conv.message_class(type_name)
        except (ValueError, ImportError) as exc:
            node.get_logger().warning(f"not replaying {topic}: {exc}")
            continue
        publishers[topic] = node.create_publisher(cls, topic, recorded_profile(topic, offered))
    node.own_clock = None if names.CLOCK in channels else node.create_publisher(
        Clock, names.CLOCK, qos.CLOCK)
    node.paused = bool(args.start_paused)

    def on_pause(request, response):
        node.paused = bool(request.data)
        response.success = True
        response.message = "paused" if node.paused else "playing"
        return response

    node.create_service(SetBool, "~/pause", on_pause)
    return node, None, publishers


def _play(node, executor, publishers, messages, args, stop) -> int:
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=min(SLICE_S, max(end - time.monotonic(), 0.0)))

    if args.wait_for_subscribers > 0:
        deadline = time.monotonic() + args.wait_for_subscribers
        while not stop and time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 for p in publishers.values()):
            spin_for(SLICE_S)
    clock_period_ns = int(round(args.clock_period * 1e9))
    t0_ns = messages[0][0]
    count = 0
    while not stop:
        # the wall time of sim time t0 moves on while paused
        wall0 = time.monotonic()
        last_clock_ns = None
        for log_ns, topic, data in messages:
            due = wall0 + (log_ns - t0_ns) * 1e-9 / args.rate
            while not stop and (node.paused or time.monotonic() < due):
                if node.paused:
                    paused_from = time.monotonic()
                    spin_for(SLICE_S)
                    wall0 += time.monotonic() - paused_from
                    due = wall0 + (log_ns - t0_ns) * 1e-9 / args.rate
                else:
                    spin_for(min(SLICE_S, due - time.monotonic()))
            if stop:
                break
            if node.own_clock is not None and (last_clock_ns is None
                                               or log_ns - last_clock_ns >= clock_period_ns):
                sec, nanosec = divmod(log_ns, 1_000_000_000)
                node.own_clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
                last_clock_ns = log_ns
            pub = publishers.get(topic)
            if pub is not None:
                pub.publish(data)
                count += 1
        if not args.loop:
            break
    spin_for(0.5)  # let reliable subscribers take the last messages
    node.get_logger().info(f"replayed {count} messages")
    if stop:
        return 130 if stop.signal in (None, 2) else 143
    return 0


if __name__ == "__main__":
    sys.exit(main())
