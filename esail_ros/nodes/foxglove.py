"""`esail-foxglove`: the Foxglove bridge node `esail_foxglove` (docs/foxglove.md).

A Foxglove WebSocket server (the ``foxglove-sdk`` package, subprotocol
``foxglove.sdk.v1``) that shows the running service to the Foxglove app:

* every topic of the service (`msgs_util.names.TOPIC_TYPES`) is a channel with the
  ros2msg schema rosbag2 would write (`msgs_util.schemas`) and ``cdr`` encoding; the
  node subscribes to it *serialized* and forwards the CDR bytes unchanged, with the
  header stamp (else the latest /clock) as the message's log time;
* the streams (every topic but the events /diagnostics and fault/status) are forwarded
  at display rate: at most ``stream_rate_hz`` (30) messages per second of wall time
  each, the latest one each time (``stream_rate_hz`` 0: every message). A lockstep run
  faster than real time publishes 100 odometries per simulated second, which no viewer
  draws; forwarding them all cost the lockstep 20-38 % of its speed on two cores
  (bench/bench_foxglove.py). The stream subscriptions belong to a second node,
  ``esail_foxglove_streams``, that no executor spins: DDS keeps each one's latest
  message (depth 1) and a steady-time timer takes it, so a message nobody forwards
  costs no Python;
* it subscribes on demand: a topic's ROS subscription exists only while a client is
  subscribed to its channel (the odometry also for ``/tf``), so the DDS publishers send
  nothing to the bridge that nobody watches;
* the server time is the stamp of a watched per-tick stream (the odometry, else a
  command: each carries the tick's sim time) and /clock only when none is watched, so
  a view of the layout costs one per-tick topic, not two (`time_source`);
* ``/tf`` (``tf2_msgs/msg/TFMessage``) is synthesised from each odometry
  (`msgs_util.tf`): ``heliocentric`` -> ``esail_hub_inertial`` -> ``esail_body``;
* /clock is broadcast as the server time, so the app's timeline is simulation time;
* Foxglove services ``/esail_simulator/pause`` (std_srvs/SetBool), ``.../step`` and
  ``.../reset`` (std_srvs/Trigger) call the simulator's services; a client may
  publish ``/esail/fault/jam`` (std_msgs/UInt8, ``cdr`` or ``json`` ``{"data": J}``).

It never slows the lockstep: it is a subscriber only (best effort, so no publisher
waits for its acknowledgements; /esail/fault/status reliable transient-local to get
the latched state), off the command path, and the SDK keeps a bounded queue per
client (``message_backlog_size``) that drops the oldest data message when a client
does not read; it runs at a lower CPU priority (``nice_increment``, 10), so
on a busy machine the lockstep nodes get the CPU first. The server binds ``host``
(127.0.0.1 unless told otherwise).
"""

from __future__ import annotations

import json
import os
import sys
import threading
from collections.abc import Sequence

from msgs_util import names, qos, schemas, tf
from msgs_util.wire import cdr_stamp_ns

from . import (
    bare_name_overrides,
    declare_node_parameters,
    log_bare_name_notes,
    ros_parameters,
    run_node,
)

NODE_NAME = "esail_foxglove"
NODE_PARAMETERS: dict[str, object] = {
    "host": "127.0.0.1",
    "port": 8765,
    "message_backlog_size": 1024,
    "service_timeout_s": 5.0,
    "nice_increment": 10,
    "executor": "events",
    "stream_rate_hz": 30.0,
}
#: Depth of the bridge's best-effort subscriptions: it forwards, it does not queue.
SUBSCRIPTION_DEPTH = 10
#: Period of the check of which topics clients watch, s (steady time; 13 has_sinks()).
SUBSCRIPTION_CHECK_PERIOD_S = 0.2
#: Longest wait for the WebSocket server to stop at exit, s.
SERVER_STOP_TIMEOUT_S = 2.0
#: Topics forwarded message by message whatever stream_rate_hz: events a viewer must see.
EVENT_TOPICS = (names.DIAGNOSTICS, names.FAULT_STATUS)
#: Stamped topics published at every control tick, in order of preference as the
#: source of the server time (their stamp is the tick's sim time, as /clock's is).
TICK_TIME_TOPICS = (names.HUB_ODOM, names.CMD_TORQUE, names.CMD_THRUST)
#: The unspun node that holds the stream subscriptions (see the module's docstring).
STREAMS_NODE_NAME = f"{NODE_NAME}_streams"
#: Simulator services offered to Foxglove clients: (name, std_srvs type).
SIMULATOR_SERVICES = (("pause", "SetBool"), ("step", "Trigger"), ("reset", "Trigger"))


def service_schema_texts(srv_type: str) -> tuple[str, str]:
    """(request, response) ros2msg texts of ``std_srvs/srv/<srv_type>`` from its .srv file."""
    for d in schemas.share_directories():
        path = d / "std_srvs" / "srv" / f"{srv_type}.srv"
        if path.is_file():
            request, _, response = path.read_text().partition("\n---\n")
            return request + "\n", response
    raise schemas.SchemaError(f"service type std_srvs/srv/{srv_type}: no {srv_type}.srv "
                              "under share/std_srvs/srv")


def subscription_qos(topic: str, depth: int = SUBSCRIPTION_DEPTH):
    """The bridge's QoS on ``topic``: best effort (latched status: reliable transient-local)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if topic == names.FAULT_STATUS:
        return qos.FAULT_STATUS
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)


def make_node(argv: Sequence[str]):
    """Build the bridge node (rclpy must be initialised); it starts the WebSocket server."""
    import foxglove
    from foxglove import (
        Channel,
        MessageSchema,
        Schema,
        Service,
        ServiceSchema,
    )
    from foxglove.websocket import Capability
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import UInt8
    from std_srvs import srv as std_srvs

    from msgs_util import conversions as conv

    class FoxgloveBridge(Node):
        def __init__(self) -> None:
            bare, notes = bare_name_overrides(argv, NODE_NAME, names.DEFAULT_NAMESPACE)
            super().__init__(NODE_NAME, namespace=names.DEFAULT_NAMESPACE,
                             parameter_overrides=ros_parameters(bare))
            log_bare_name_notes(self, notes)
            v = declare_node_parameters(self, NODE_PARAMETERS)
            port = int(v["port"])
            if not 0 <= port <= 65535:
                raise ValueError(f"parameter 'port' = {port} of {NODE_NAME}: must be 0..65535")
            self.stream_rate_hz = float(v["stream_rate_hz"])
            if not self.stream_rate_hz >= 0.0:
                raise ValueError(f"parameter 'stream_rate_hz' = {v['stream_rate_hz']} of "
                                 f"{NODE_NAME}: must be >= 0 (0: every message)")
            if int(v["message_backlog_size"]) < 1:
                raise ValueError(f"parameter 'message_backlog_size' = "
                                 f"{v['message_backlog_size']} of {NODE_NAME}: must be >= 1")
            self.service_timeout_s = float(v["service_timeout_s"])
            if int(v["nice_increment"]) > 0:
                # on a busy machine the lockstep nodes get the CPU first; the bridge
                # is best effort and drops what it cannot forward
                os.nice(int(v["nice_increment"]))
            self.fox_context = foxglove.Context()
            self.channels: dict[str, Channel] = {}
            for topic, type_name in names.TOPIC_TYPES.items():
                encoding, text = schemas.schema_definition(type_name)
                # channels carry the absolute names, as a recording of the service does
                self.channels[topic] = Channel(
                    self.resolve_topic_name(topic), schema=Schema(
                        name=schemas.schema_name(type_name), encoding=encoding,
                        data=text.encode()),
                    message_encoding=schemas.MESSAGE_ENCODING, context=self.fox_context)
            self.tf_channel = Channel(
                tf.TF_TOPIC, schema=Schema(name=tf.TF_MESSAGE_TYPE,
                                           encoding=schemas.SCHEMA_ENCODING,
                                           data=tf.tf_message_schema_text().encode()),
                message_encoding=schemas.MESSAGE_ENCODING, context=self.fox_context)
            self.stamped = {t: schemas.header_stamp_offset(ty) is not None
                            for t, ty in names.TOPIC_TYPES.items()}
            #: simulation time of the latest /clock, ns (log time of unstamped messages)
            self.sim_time_ns = 0
            self.forwarded = 0
            #: topic -> (node holding it, its ROS subscription), while a client watches
            #: it (see _update_subscriptions)
            self.subscriptions_by_topic: dict[str, tuple[Node, object]] = {}
            #: the stream subscriptions' node: never spun, its messages are taken by
            #: _forward_streams (None: stream_rate_hz 0, every message by callback)
            self.streams_node = (Node(STREAMS_NODE_NAME, namespace=self.get_namespace())
                                 if self.stream_rate_hz > 0.0 else None)
            self._update_subscriptions()
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            # the SDK calls on_subscribe on its own threads, the node is the executor's
            # (and the EventsExecutor has no guard conditions): a steady-time poll
            self.create_timer(SUBSCRIPTION_CHECK_PERIOD_S, self._update_subscriptions,
                              clock=steady)
            if self.streams_node is not None:
                self.create_timer(1.0 / self.stream_rate_hz, self._forward_streams,
                                  clock=steady)
            self.jam_publisher = self.create_publisher(UInt8, names.FAULT_JAM, qos.FAULT_JAM)
            self.sim_services = {}
            services = []
            for short, srv_type in SIMULATOR_SERVICES:
                ros_name = self.resolve_service_name(f"{names.SIMULATOR_NODE}/{short}")
                cls = getattr(std_srvs, srv_type)
                self.sim_services[ros_name] = (self.create_client(cls, ros_name), cls)
                req_text, resp_text = service_schema_texts(srv_type)
                schema = ServiceSchema(
                    name=f"std_srvs/srv/{srv_type}",
                    request=MessageSchema(encoding=schemas.MESSAGE_ENCODING, schema=Schema(
                        name=f"std_srvs/srv/{srv_type}_Request",
                        encoding=schemas.SCHEMA_ENCODING, data=req_text.encode())),
                    response=MessageSchema(encoding=schemas.MESSAGE_ENCODING, schema=Schema(
                        name=f"std_srvs/srv/{srv_type}_Response",
                        encoding=schemas.SCHEMA_ENCODING, data=resp_text.encode())))
                services.append(Service(ros_name, schema=schema, handler=self._call_service))
            #: (client id, client channel id) -> topic the client advertised
            self.client_channels: dict[tuple[int, int], tuple[str, str]] = {}
            self.server = foxglove.start_server(
                name="esail_ros", host=str(v["host"]), port=port, context=self.fox_context,
                capabilities=[Capability.Time, Capability.Services, Capability.ClientPublish],
                supported_encodings=[schemas.MESSAGE_ENCODING, "json"], services=services,
                server_listener=self, message_backlog_size=int(v["message_backlog_size"]))
            self.url = f"ws://{v['host']}:{self.server.port}"
            # the test and the user read this line for the port actually bound (port 0)
            self.get_logger().info(f"Foxglove WebSocket server listening on {self.url}")

        # ---------------------------------------------------------- ROS -> Foxglove
        def _needed_for_a_channel(self, topic: str) -> bool:
            """Whether a client watches the topic's channel (the odometry's: or /tf)."""
            return (self.channels[topic].has_sinks()
                    or (topic == names.HUB_ODOM and self.tf_channel.has_sinks()))

        def time_source(self) -> str:
            """The topic whose stamps are the server time: the first watched per-tick
            stream of `TICK_TIME_TOPICS`, else /clock. Each per-tick message costs the
            bridge a DDS delivery whether it is forwarded or not (bench_foxglove), so
            /clock is not taken beside a stream that carries the same time."""
            for topic in TICK_TIME_TOPICS:
                if self._needed_for_a_channel(topic):
                    return topic
            return names.CLOCK

        def _watched(self, topic: str) -> bool:
            """Whether the bridge needs the ROS topic now: a client watches its channel,
            or it is the server time's source."""
            return self._needed_for_a_channel(topic) or topic == self.time_source_topic

        def _update_subscriptions(self) -> None:
            """Subscribe to the watched topics, unsubscribe from the others."""
            self.time_source_topic = self.time_source()
            for topic, type_name in names.TOPIC_TYPES.items():
                watched = self._watched(topic)
                subscribed = topic in self.subscriptions_by_topic
                if watched and not subscribed:
                    cls = conv.message_class(type_name)
                    if self.streams_node is None or topic in EVENT_TOPICS:
                        node, sub = self, self.create_subscription(
                            cls, topic, lambda data, t=topic: self._on_message(t, data),
                            subscription_qos(topic), raw=True)
                    else:  # the latest message only, taken by _forward_streams
                        node = self.streams_node
                        sub = node.create_subscription(cls, topic, lambda _data: None,
                                                       subscription_qos(topic, depth=1),
                                                       raw=True)
                    self.subscriptions_by_topic[topic] = (node, sub)
                elif subscribed and not watched:
                    node, sub = self.subscriptions_by_topic.pop(topic)
                    node.destroy_subscription(sub)

        def _forward_streams(self) -> None:
            """Forward each stream's latest message, if it is new (the display-rate timer)."""
            for topic, (node, sub) in list(self.subscriptions_by_topic.items()):
                if node is self.streams_node:
                    with sub.handle:  # as rclpy's executors take: the handle stays valid
                        taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is not None:
                        self._on_message(topic, taken[0])

        def _on_message(self, topic: str, data: bytes) -> None:
            stamp = (cdr_stamp_ns(data) if self.stamped[topic] or topic == names.CLOCK
                     else None)
            if topic == self.time_source_topic and stamp is not None:
                self.sim_time_ns = stamp  # not a maximum: after a reset time restarts
                self.server.broadcast_time(stamp)
            log_ns = stamp if stamp is not None else self.sim_time_ns
            channel = self.channels[topic]
            if channel.has_sinks():
                channel.log(bytes(data), log_time=log_ns)
                self.forwarded += 1
            if topic == names.HUB_ODOM and self.tf_channel.has_sinks():
                tf_data = tf.tf_message_from_odometry_cdr(data)
                if tf_data is not None:
                    self.tf_channel.log(tf_data, log_time=log_ns)
                    self.forwarded += 1

        # ---------------------------------------------------------- Foxglove -> ROS
        def _call_service(self, request) -> bytes:
            """A Foxglove service call: the simulator's service, answered within the
            timeout (called on the SDK's thread; the executor completes the future)."""
            client, cls = self.sim_services[request.service_name]
            if request.encoding != schemas.MESSAGE_ENCODING:
                raise ValueError(f"{request.service_name}: request encoding "
                                 f"{request.encoding!r}, expected 'cdr'")
            if not client.service_is_ready():
                raise RuntimeError(f"{request.service_name}: the simulator's service is not "
                                   "available")
            ros_request = deserialize_message(request.payload, cls.Request)
            done = threading.Event()
            future = client.call_async(ros_request)
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(self.service_timeout_s):
                client.remove_pending_request(future)
                raise TimeoutError(f"{request.service_name}: no answer within "
                                   f"{self.service_timeout_s} s")
            return serialize_message(future.result())

        # ServerListener protocol of foxglove.websocket (called on the SDK's threads)
        def on_subscribe(self, client, channel) -> None:
            self.get_logger().info(f"client {client.id} subscribed to {channel.topic}")

        def on_unsubscribe(self, client, channel) -> None:
            self.get_logger().info(f"client {client.id} unsubscribed from {channel.topic}")

        def on_client_advertise(self, client, channel) -> None:
            self.client_channels[(client.id, channel.id)] = (channel.topic, channel.encoding)

        def on_client_unadvertise(self, client, client_channel_id: int) -> None:
            self.client_channels.pop((client.id, client_channel_id), None)

        def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
            topic, encoding = self.client_channels.get((client.id, client_channel_id),
                                                        ("", ""))
            if topic != self.resolve_topic_name(names.FAULT_JAM):
                self.get_logger().warning(
                    f"client {client.id} published on {topic or 'an unknown channel'}: only "
                    f"{names.FAULT_JAM} is accepted, message dropped")
                return
            if encoding == "json":
                try:
                    tether = int(json.loads(data)["data"])
                except (ValueError, KeyError, TypeError):
                    self.get_logger().warning(f"{names.FAULT_JAM}: JSON message {data!r} is "
                                              "not {\"data\": J}, dropped")
                    return
                if not 0 <= tether <= 255:
                    self.get_logger().warning(f"{names.FAULT_JAM}: {tether} is not a uint8")
                    return
                self.jam_publisher.publish(UInt8(data=tether))
            else:
                self.jam_publisher.publish(bytes(data))  # CDR, as on the ROS graph

        def close(self) -> bool:
            """Stop the server (and the streams' node); False if the server did not stop
            within `SERVER_STOP_TIMEOUT_S`.

            The SDK's ``stop()`` waits for every client's socket to close, which a
            client that stopped reading never does: it is given a bounded time.
            """
            if self.streams_node is not None:
                self.streams_node.destroy_node()
                self.streams_node = None
            stopper = threading.Thread(target=self.server.stop, daemon=True)
            stopper.start()
            stopper.join(SERVER_STOP_TIMEOUT_S)
            if stopper.is_alive():
                self.get_logger().warning(
                    f"the WebSocket server did not stop within {SERVER_STOP_TIMEOUT_S} s "
                    "(a client that does not read): leaving without it")
                return False
            return True

    return FoxgloveBridge()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `esail-foxglove` (exit 2 if it cannot start, e.g. the port is taken)."""
    stopped: list[bool] = []
    code = run_node("esail-foxglove", argv, make_node, (ValueError, RuntimeError, OSError),
                    on_exit=lambda node: stopped.append(node.close()))
    if stopped and not stopped[0]:
        # the SDK's exit hook would wait for the same stalled client: leave at once
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
