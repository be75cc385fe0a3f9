"""`esail-recorder`: the recorder node `esail_recorder`, MCAP written as rosbag2 does.

It subscribes with serialized (raw CDR) subscriptions to every /esail topic,
/diagnostics and /clock: the service's own topics from the start (so nothing of
a run is missed), any other matching topic when a periodic scan of the ROS graph
finds it.

**QoS.** A topic found by the scan is subscribed with the QoS rosbag2 requests
(`msgs_util.qos.subscription_profile`: reliable only if every publisher is,
transient-local only if every publisher is). The service's own topics are
subscribed at start with the service's QoS (or the adapted one if publishers are
already there); when a scan finds a publisher that this subscription cannot
match (a best-effort or volatile third-party publisher), the subscription is
re-created with the adapted QoS, so that publisher is recorded too, and made
reliable again when every publisher is. The replaced subscription is kept for
`RESUBSCRIBE_OVERLAP_SCANS` scans beside the new one, and the copies both receive
are dropped by content, so a switch loses and repeats nothing. The channel's
``offered_qos_profiles`` are the QoS the publishers offer, as the ROS graph
reports them when the first message of the topic arrives (the service's profile
if no publisher is known).

**/tf** (``tf2_msgs/msg/TFMessage``, docs/service.md, Frames). In a full ROS install
(tf2_msgs importable, `msgs_util.conversions.tf_message_class`) the simulator publishes
it live and the recorder subscribes to it like the service's topics, the simulator's
publisher among those the handshake waits for. Otherwise (the pip-only install, no
tf2_msgs), or if the service's simulator is not among the ``/tf`` publishers, the
recorder writes the ``/tf`` of each odometry it records itself (`msgs_util.tf`, schema
from the type's definition text), with the odometry's log time and its stamp as
publish time. `msgs_util.tf.recorded_tf_source` makes that choice (at the handshake, at
each rescan, else at the first odometry), so /tf is never written twice.

**Start handshake.** ``~/ready`` (std_srvs/SetBool; data: a controller belongs to the
run) answers success once every publisher of the service's topics in the graph is
matched, the simulator's and the controller's among them (`RecorderNode.unmatched`).
Its message then names the command topics' publishers
(`msgs_util.names.recorder_ready_message`), and the simulator with
``wait_for_subscribers`` starts only when its controller is among them (a stranger on
the commands could otherwise be all the recorder had discovered yet).

**File layout** (rosbag2 of Jazzy, ``rosbag2_storage_mcap``): profile ``ros2``;
one schema per type, ``ros2msg`` text built as rosbag2 builds it
(`msgs_util.schemas`), ``ros2idl`` if a .msg file is missing; ``cdr`` messages;
channel metadata ``offered_qos_profiles`` (rosbag2 metadata version 9 layout,
`msgs_util.qos`) and ``topic_type_hash``; a Metadata record ``rosbag2`` with key
``serialized_metadata`` (the bag metadata YAML: version 9, storage ``mcap``,
topics with their QoS and counts, ``ros_distro``) when the file is opened and
again when it is finished, as rosbag2 writes it; and a Metadata record
``esail_ros`` at the end with the time base and the wall-clock span of the
recording (``wall_first_message_ns``, ``wall_last_message_ns``).

**Times: one base, simulation time, for every topic.** ``log_time`` is the
simulation time of receipt: the latest /clock the recorder has received (0
before the first), as ``ros2 bag record --use-sim-time`` logs ``node->now()``.
``publish_time`` is the header stamp for types that begin with a
``std_msgs/Header`` or ``builtin_interfaces/Time`` (the service stamps with the
simulation time at which it publishes; /clock: its own time), else the same
receipt time as ``log_time``. rosbag2 would put the DDS source timestamp (wall
clock) in ``publish_time``; it is not used, so that both fields of every message
are on the simulation clock. A message can be logged slightly before its stamp
(the simulator sends odometry just before /clock of the same tick).

The file is finished (summary and index written) in a ``finally`` on SIGINT and
SIGTERM. Chunks are closed and flushed every ``flush_period_s`` and whenever they
reach ``chunk_size_bytes``, so after a SIGKILL everything but the last open chunk
is readable sequentially (the first ``rosbag2`` record is already there).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from msgs_util import names, qos, schemas, tf
from msgs_util.mcap_writer import Ros2McapWriter
from msgs_util.wire import cdr_stamp_ns

from . import (
    bare_name_overrides,
    case_label,
    declare_node_parameters,
    log_bare_name_notes,
    params_files_from_argv,
    ros_parameters,
    run_node,
)

NODE_PARAMETERS: dict[str, object] = {
    "output": "",
    "rescan_period_s": 1.0,
    "flush_period_s": 1.0,
    "chunk_size_bytes": 262144,
    "compression": "zstd",
    "executor": "events",
}
#: Rescans during which a replaced subscription is kept beside its successor (so that
#: nothing is lost while the new one is matched), with duplicates dropped.
RESUBSCRIBE_OVERLAP_SCANS = 2
#: Messages per topic remembered to drop the copies the two subscriptions both receive.
DEDUPE_WINDOW = 20000


def default_output(params_path: str | None) -> Path:
    """bags/<case>_<YYYYmmdd-HHMMSS>.mcap under the working directory."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("bags") / f"{case_label(params_path, '')}_{stamp}.mcap"


#: The recorder's note on its time base, in the ``esail_ros`` metadata record.
TIME_BASE = {
    "time_base": "simulation",
    "log_time": "simulation time of receipt (latest /clock received; 0 before the first)",
    "publish_time": "header stamp (Header or Time first field), else the log_time",
}


def make_node(argv: Sequence[str]):
    """Build the recorder node (rclpy must be initialised); it opens the output file."""
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool

    from msgs_util import conversions as conv

    class RecorderNode(Node):
        def __init__(self) -> None:
            bare, notes = bare_name_overrides(argv, names.RECORDER_NODE,
                                              names.DEFAULT_NAMESPACE)
            super().__init__(names.RECORDER_NODE, namespace=names.DEFAULT_NAMESPACE,
                             parameter_overrides=ros_parameters(bare))
            log_bare_name_notes(self, notes)
            self._values = declare_node_parameters(self, NODE_PARAMETERS)
            g = self._param
            files = params_files_from_argv(argv)
            out = str(g("output")) or str(default_output(files[-1] if files else None))
            for name in ("rescan_period_s", "flush_period_s", "chunk_size_bytes"):
                if not float(g(name)) > 0:
                    raise ValueError(f"parameter '{name}' = {g(name)!r} of "
                                     f"{names.RECORDER_NODE}: must be > 0")
            self._writer_args = (int(g("chunk_size_bytes")), str(g("compression")))
            self.writer = Ros2McapWriter(out, *self._writer_args, extra_metadata=TIME_BASE)
            self.output = Path(out)
            #: every file of this recording: one per run, a ~/reset starts the next
            self.outputs = [self.output]
            #: messages per topic in the files finished before the current one
            self.earlier_counts: dict[str, int] = {}
            self._subs: dict[str, object] = {}
            self._sub_qos: dict[str, object] = {}
            #: topic -> [replaced subscription, scans left] while the new one settles
            self._retiring: dict[str, list] = {}
            #: topic -> hashes of the messages written lately (insertion-ordered)
            self._recent: dict[str, dict[int, None]] = {}
            self._types: dict[str, str] = {}
            self._stamped: dict[str, bool] = {}
            #: simulation time of receipt: the latest /clock received, ns
            self.sim_time_ns = 0
            # every name here is absolute (resolved in this node's namespace), as the
            # graph and the recording's channels name them
            for rel, type_name in names.TOPIC_TYPES.items():
                topic = self.resolve_topic_name(rel)
                if names.is_recorded(topic, self.get_namespace()):
                    offered = self._offered(topic)
                    self._subscribe(topic, type_name,
                                    qos.subscription_profile(offered, qos.RECORDER_DEPTH)
                                    if offered else qos.recorder_profile(rel))
            self._odom_topic = self.resolve_topic_name(names.HUB_ODOM)
            if conv.tf_message_class() is not None:  # a full ROS install: the live /tf
                self._subscribe(tf.TF_TOPIC, tf.TF_MESSAGE_TYPE,
                                qos.recorder_profile(tf.TF_TOPIC))
            #: tf.TF_LIVE or tf.TF_SYNTHESISED; None: decided at the next odometry
            self.tf_source: str | None = None
            # wall-clock timers: they must run before the first /clock, also when
            # use_sim_time is set for every node ('/**')
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(float(g("rescan_period_s")), self.rescan, clock=wall)
            self.create_timer(float(g("flush_period_s")), lambda: self.writer.flush(),
                              clock=wall)
            from diagnostic_msgs.msg import DiagnosticArray

            self._diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS,
                                                   qos.STATE)
            self.create_timer(names.DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                              clock=wall)
            self.rescan()
            self.create_service(SetBool, names.SRV_RECORDER_READY, self._srv_ready)
            self.get_logger().info(f"recording to {self.output}")

        def _param(self, name: str):
            return self._values[name]

        def unmatched(self, with_controller: bool) -> list[str]:
            """What keeps the recording from missing nothing of a run starting now.

            On every topic of the service, each publisher in the graph (strangers too)
            must be matched by this node's subscription, with a QoS that accepts it,
            and the service's own publishers must be among them, known by node name: the
            simulator on its topics and, if ``with_controller``, a controller (a node of
            this namespace) on the commands. Empty when ready.
            """
            missing = []
            ns = self.get_namespace()
            for rel in (names.SIMULATOR_TOPICS + names.CONTROLLER_TOPICS
                        + (names.FAULT_JAM, tf.TF_TOPIC)):
                topic = self.resolve_topic_name(rel)
                sub = self._subs.get(topic)
                if sub is None:
                    continue  # not recordable here (warned at start)
                infos = self._publishers_of_type(topic)
                # the service's nodes: by name, in this namespace (not another service's)
                nodes = {i.node_name for i in infos if i.node_namespace == ns}
                if ((rel in names.SIMULATOR_TOPICS or rel == tf.TF_TOPIC)
                        and names.SIMULATOR_NODE not in nodes):
                    missing.append(f"{topic}: no publisher {names.SIMULATOR_NODE}")
                # the controller: any node of the namespace (esail launch --controller CMD
                # runs one of any name; the simulator's start gate knows which it waits for)
                if (with_controller and rel in names.CONTROLLER_TOPICS
                        and not nodes - {names.RECORDER_NODE}):
                    missing.append(f"{topic}: no publisher (the controller)")
                if not qos.accepts(self._sub_qos[topic], [i.qos_profile for i in infos]):
                    missing.append(f"{topic}: a publisher waits for a QoS switch")
                matched = sub.get_publisher_count()
                if matched < len(infos):
                    missing.append(f"{topic}: {matched} of {len(infos)} publishers matched")
            return missing

        def _srv_ready(self, request, response):
            """~/ready (SetBool, data: a controller belongs to the run): success when
            `unmatched` is empty, else the message says what is missing."""
            missing = self.unmatched(bool(request.data))
            if not missing:
                self.decide_tf_source()  # the simulator's publishers are all known now
            response.success = not missing
            response.message = ("; ".join(missing) if missing
                                else names.recorder_ready_message(self.command_publishers()))
            return response

        def _publishers_of_type(self, topic: str) -> list:
            """The graph's publishers of ``topic`` with the type recorded there (one of
            another type is another DDS topic: it never matches)."""
            return [i for i in self.get_publishers_info_by_topic(topic)
                    if i.topic_type == self._types.get(topic)]

        def command_publishers(self) -> dict[str, list[str]]:
            """Relative command topic -> full names of its publishers (all matched when
            `unmatched` is empty), for the simulator to check its controller is there."""
            out = {}
            for rel in names.CONTROLLER_TOPICS:
                out[rel] = [names.full_name(i.node_namespace, i.node_name)
                            for i in self._publishers_of_type(self.resolve_topic_name(rel))]
            return out

        def decide_tf_source(self) -> str:
            """Record the simulator's live /tf, or synthesise /tf from the odometry
            (`msgs_util.tf.recorded_tf_source` on this node's graph). Live stays live:
            the live /tf of the last states is still queued when the simulator leaves."""
            if self.tf_source == tf.TF_LIVE:
                return self.tf_source
            live = bool(self._subs.get(tf.TF_TOPIC))
            infos = self.get_publishers_info_by_topic(tf.TF_TOPIC) if live else []
            self.tf_source = tf.recorded_tf_source(
                live, [(i.node_name, i.node_namespace, i.topic_type) for i in infos],
                self.get_namespace())
            return self.tf_source

        def _write_tf(self, odom: bytes, log_ns: int, publish_ns: int) -> None:
            """The /tf of one recorded odometry (its log and publish times), unless the
            live /tf is recorded."""
            if (self.tf_source or self.decide_tf_source()) == tf.TF_LIVE:
                return
            data = tf.tf_message_from_odometry_cdr(odom)
            if data is None:
                return
            if self.writer.channel_id(tf.TF_TOPIC) is None:
                # offered: the QoS the simulator gives its live /tf (so a replay matches)
                self.writer.add_channel(
                    tf.TF_TOPIC, tf.TF_MESSAGE_TYPE, qos.offered_qos_profiles_yaml(
                        [qos.profile_for(tf.TF_TOPIC)]),
                    schema=(schemas.SCHEMA_ENCODING, tf.tf_message_schema_text()))
            self.writer.write(tf.TF_TOPIC, data, log_ns, publish_ns)

        def _offered(self, topic: str) -> list:
            return [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]

        def _subscribe(self, topic: str, type_name: str, profile) -> None:
            try:
                cls = conv.message_class(type_name)
                schemas.schema_definition(type_name)
            except (ValueError, ImportError, schemas.SchemaError) as exc:
                self.get_logger().warning(f"not recording {topic}: {exc}")
                self._subs[topic] = None
                return
            self._types[topic] = type_name
            self._stamped[topic] = schemas.header_stamp_offset(type_name) is not None
            self._sub_qos[topic] = profile
            self._subs[topic] = self.create_subscription(
                cls, topic, functools.partial(self._on_message, topic), profile, raw=True)

        def rescan(self) -> None:
            """Subscribe to recorded topics that appeared since the last scan; adapt the QoS
            of a subscription that cannot match a publisher that appeared."""
            for topic in list(self._retiring):
                entry = self._retiring[topic]
                entry[1] -= 1
                if entry[1] == 0:
                    self.destroy_subscription(entry[0])
                elif entry[1] < 0:  # one scan after: its last messages are in
                    del self._retiring[topic]
                    self._recent.pop(topic, None)
            for topic, types in self.get_topic_names_and_types():
                if not names.is_recorded(topic, self.get_namespace()) or not types:
                    continue
                sub = self._subs.get(topic, False)
                if sub is None:
                    continue  # refused (no schema)
                offered = self._offered(topic)
                if not offered:
                    continue  # no publisher yet: its QoS decides ours, scan again later
                wanted = qos.subscription_profile(offered, qos.RECORDER_DEPTH)
                if sub is False:
                    self._subscribe(topic, types[0], wanted)
                    continue
                current = self._sub_qos[topic]
                if not qos.accepts(current, offered):
                    self._resubscribe(topic, wanted, "a publisher the subscription cannot "
                                                     "match appeared")
                elif (current.reliability != wanted.reliability
                      and wanted.reliability == ReliabilityPolicy.RELIABLE):
                    # the best-effort publisher left: reliable again (durability kept, so
                    # no latched sample is replayed)
                    self._resubscribe(topic, QoSProfile(
                        history=wanted.history, depth=wanted.depth,
                        reliability=wanted.reliability, durability=current.durability),
                        "every publisher is reliable again")
            if self._subs.get(tf.TF_TOPIC):
                self.decide_tf_source()

        def _resubscribe(self, topic: str, profile, why: str) -> None:
            old = self._subs[topic]
            self.get_logger().warning(
                f"{topic}: {why}: subscribing again {profile.reliability.name.lower()}, "
                f"{profile.durability.name.lower()}")
            self._subscribe(topic, self._types[topic], profile)
            # keep the old one until the new one is matched; the copies both get are
            # dropped by content (a repeated identical message is a re-send anyway)
            prior = self._retiring.get(topic)
            if prior is not None and prior[1] > 0:
                self.destroy_subscription(prior[0])
            self._retiring[topic] = [old, RESUBSCRIBE_OVERLAP_SCANS]
            self._recent.setdefault(topic, {})
            if self.writer.channel_id(topic) is not None:
                self.writer.update_offered_qos(
                    topic, qos.offered_qos_profiles_yaml(self._offered(topic)))

        def _next_file(self, clock_ns: int) -> None:
            """Simulation time went back (a ~/reset of the simulator): finish this file
            and record the new run to the next one, ``<stem>_reset<N><suffix>``, so that
            each file holds one run on one time base."""
            old = self.writer
            path = self.output.with_name(
                f"{self.output.stem}_reset{len(self.outputs)}{self.output.suffix}")
            self.writer = Ros2McapWriter(path, *self._writer_args, extra_metadata=dict(
                TIME_BASE, run_index=str(len(self.outputs)),
                previous_file=self.outputs[-1].name))
            self.outputs.append(path)
            old.finish()
            for topic, n in old.message_counts.items():
                self.earlier_counts[topic] = self.earlier_counts.get(topic, 0) + n
            self.get_logger().info(
                f"simulation time went back from {self.sim_time_ns * 1e-9:.6g} s to "
                f"{clock_ns * 1e-9:.6g} s (a reset): recording to {path}")
            self.sim_time_ns = clock_ns
            self.publish_diagnostics()

        def publish_diagnostics(self) -> None:
            """The recorder's status on /diagnostics (about 1 Hz, and at a new file):
            the file, what it holds; WARN if a topic of the service cannot be recorded."""
            refused = sorted(t for t, sub in self._subs.items() if sub is None)
            counts = self.writer.message_counts
            values = {"file": str(self.writer.path or self.output),
                      "files": len(self.outputs), "messages": sum(counts.values()),
                      "topics": len(counts),
                      "sim_time_s": self.sim_time_ns * 1e-9}
            if refused:
                values["not_recorded"] = ", ".join(refused)
            level = 1 if refused else 0
            message = (f"recording to {values['file']}" if not refused
                       else f"recording, but not {values['not_recorded']}")
            self._diag_pub.publish(conv.diagnostic_array(self.sim_time_ns * 1e-9, [
                conv.diagnostic_status(names.DIAG_RECORDER, level, message, values,
                                       hardware_id=names.hardware_id(self.get_namespace()))]))

        def _register(self, topic: str) -> None:
            type_name = self._types[topic]
            infos = self.get_publishers_info_by_topic(topic)
            offered = [i.qos_profile for i in infos] or [qos.profile_for(topic)]
            hashes = [h for h in (str(i.topic_type_hash) for i in infos) if h.startswith("RIHS")]
            self.writer.add_channel(topic, type_name, qos.offered_qos_profiles_yaml(offered),
                                    hashes[0] if hashes else schemas.type_hash(type_name))

        def _on_message(self, topic: str, data: bytes) -> None:
            """One message of a subscription: written with the log time of receipt and its
            stamp as publish time (the one Python call of every message recorded)."""
            writer = self.writer
            if writer.finished:
                return
            if topic == names.CLOCK:
                clock_ns = cdr_stamp_ns(data)
                if clock_ns is not None:
                    if clock_ns < self.sim_time_ns:
                        self._next_file(clock_ns)
                        writer = self.writer
                    self.sim_time_ns = clock_ns
            if self._recent:
                recent = self._recent.get(topic)
                if recent is not None:
                    key = hash(data)
                    if key in recent:
                        return  # the other subscription's copy is written already
                    recent[key] = None
                    if len(recent) > DEDUPE_WINDOW:
                        del recent[next(iter(recent))]
            log_ns = self.sim_time_ns
            if writer.channel_id(topic) is None:
                self._register(topic)
            pub_ns = cdr_stamp_ns(data) if self._stamped[topic] else None
            if pub_ns is None:
                pub_ns = log_ns
            writer.write(topic, data, log_ns, pub_ns)
            if topic == self._odom_topic:
                self._write_tf(data, log_ns, pub_ns)

    return RecorderNode()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `esail-recorder` (exit 2 if it cannot start)."""
    t0 = time.monotonic()

    def report(node, _stop) -> int:
        node.writer.finish()
        counts = dict(node.earlier_counts)
        for topic, n in node.writer.message_counts.items():
            counts[topic] = counts.get(topic, 0) + n
        print(f"esail-recorder: {sum(counts.values())} messages on {len(counts)} topics in "
              f"{time.monotonic() - t0:.1f} s -> "
              + ", ".join(str(p) for p in node.outputs), flush=True)
        return 0

    return run_node("esail-recorder", argv, make_node, (ValueError, OSError),
                    on_stopped=report, on_exit=lambda node: node.writer.finish())


if __name__ == "__main__":
    sys.exit(main())
