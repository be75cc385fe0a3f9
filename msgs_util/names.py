"""Topic, service, node and frame names of the esail_ros service (docs/service.md).

These are the public interface: tests, tools and users rely on them.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

# Nodes
SIMULATOR_NODE = "esail_simulator"
CONTROLLER_NODE = "esail_controller"
RECORDER_NODE = "esail_recorder"
#: Namespace of the service's nodes unless ``-r __ns:=/NAME`` (``esail launch
#: --namespace NAME``) says otherwise; every topic and service below but /clock,
#: /diagnostics (and /tf) is relative to it, so /esail/hub/odom by default.
DEFAULT_NAMESPACE = "/esail"

# Frames
FRAME_HELIOCENTRIC = "heliocentric"
FRAME_BODY = "esail_body"

# Topics published by the simulator (relative: in the nodes' namespace)
CLOCK = "/clock"
HUB_ODOM = "hub/odom"
TETHER_POINTS = "tethers/points"
TETHER_REELS = "tethers/reels"
TETHER_LIBRATION = "tethers/libration"
REMOTE_UNITS = "remote_units"
MARKERS = "markers"
DIAGNOSTICS = "/diagnostics"
FAULT_STATUS = "fault/status"

# Topics published by the controller
CMD_TORQUE = "cmd/torque"
CMD_THRUST = "cmd/thrust"

# Topics published by anyone
FAULT_JAM = "fault/jam"

# Services on the simulator (private names, relative to the node)
SRV_PAUSE = "~/pause"
SRV_STEP = "~/step"
SRV_RESET = "~/reset"
#: The recorder's start handshake (std_srvs/SetBool; data: a controller belongs to the run).
SRV_RECORDER_READY = "~/ready"
#: ... as the simulator calls it: the recorder of its own namespace
RECORDER_READY_SERVICE = f"{RECORDER_NODE}/ready"
#: The recorder's ``~/ready`` answer when it is ready begins with this; the JSON object
#: after it names, by relative command topic, the publishers (full node names) it matched.
RECORDER_READY = "every publisher matched"


def namespace_of(name: str) -> str:
    """A namespace as ROS writes it: '/' or '/a/b' (from 'a/b', '/a/b/', '' ...)."""
    parts = [p for p in str(name).split("/") if p]
    return "/" + "/".join(parts)


def resolve(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """The absolute name of topic or service ``name`` in ``namespace`` (an absolute
    ``name`` is itself): ``resolve(HUB_ODOM)`` is '/esail/hub/odom'."""
    if name.startswith("/"):
        return name
    ns = namespace_of(namespace)
    return f"{ns.rstrip('/')}/{name}"


def hardware_id(namespace: str) -> str:
    """hardware_id of the diagnostic statuses of the service in ``namespace``: the
    namespace without its leading '/' ('esail'), which tells services apart on the shared
    /diagnostics."""
    return namespace_of(namespace).strip("/") or DIAG_HARDWARE_ID


def full_name(node_namespace: str, node_name: str) -> str:
    """``/ns/name`` of a node (``/name`` in the root namespace)."""
    return f"{node_namespace.rstrip('/')}/{node_name}"


def recorder_ready_message(command_publishers: Mapping[str, Sequence[str]]) -> str:
    """The recorder's ready answer: `RECORDER_READY`, then the JSON object of the command
    topics' publishers it matched (relative topic -> full node names)."""
    return f"{RECORDER_READY} " + json.dumps(
        {topic: sorted(set(nodes)) for topic, nodes in command_publishers.items()},
        sort_keys=True)


def ready_message_publishers(message: str) -> dict[str, list[str]]:
    """The publishers named by a `recorder_ready_message` ({} for any other text)."""
    if not message.startswith(RECORDER_READY):
        return {}
    try:
        found = json.loads(message[len(RECORDER_READY):])
    except ValueError:
        return {}
    return found if isinstance(found, dict) else {}


def node_service(node: str, service: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Absolute name of the private service ``service`` of ``node`` ('pause', 'reset'...)."""
    return resolve(f"{node}/{service}", namespace)


#: Topics the simulator publishes, the controller publishes, anyone publishes (the jam).
SIMULATOR_TOPICS: tuple[str, ...] = (CLOCK, HUB_ODOM, TETHER_POINTS, TETHER_REELS,
                                     TETHER_LIBRATION, REMOTE_UNITS, MARKERS, DIAGNOSTICS,
                                     FAULT_STATUS)
CONTROLLER_TOPICS: tuple[str, ...] = (CMD_TORQUE, CMD_THRUST)

#: Topic -> ROS type name ("pkg/msg/Type") of every topic of the service.
TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    HUB_ODOM: "nav_msgs/msg/Odometry",
    TETHER_POINTS: "sensor_msgs/msg/PointCloud2",
    TETHER_REELS: "sensor_msgs/msg/JointState",
    TETHER_LIBRATION: "sensor_msgs/msg/JointState",
    REMOTE_UNITS: "sensor_msgs/msg/JointState",
    MARKERS: "visualization_msgs/msg/MarkerArray",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    FAULT_STATUS: "std_msgs/msg/UInt8MultiArray",
    CMD_TORQUE: "geometry_msgs/msg/WrenchStamped",
    CMD_THRUST: "sensor_msgs/msg/JointState",
    FAULT_JAM: "std_msgs/msg/UInt8",
}

#: Topics the simulator publishes at ``publish_rate_hz`` (sim time).
RATE_TOPICS: tuple[str, ...] = (
    TETHER_POINTS,
    TETHER_REELS,
    TETHER_LIBRATION,
    REMOTE_UNITS,
    MARKERS,
)

#: Topics the simulator publishes at every control tick (the controller's input).
TICK_TOPICS: tuple[str, ...] = (CLOCK, HUB_ODOM)


#: Diagnostic status names on /diagnostics, one per task (docs/service.md): the
#: simulator's stepping (run state, Newton, pace), its command door, the fault (jam)
#: state, and the recorder's recording.
DIAG_RUN = "simulator/stepping"
DIAG_COMMANDS = "simulator/commands"
DIAG_FAULT = "simulator/fault"
DIAG_RECORDER = "recorder/recording"
DIAG_HARDWARE_ID = "esail"
#: Wall period of the periodic /diagnostics (they also go out at once on a change), s.
DIAGNOSTICS_PERIOD_S = 1.0


def tether_joint_name(j: int) -> str:
    """Joint name of tether ``j`` (0-based index -> ``tether_{j+1}``)."""
    return f"tether_{j + 1}"


def libration_joint_names(j: int) -> tuple[str, str]:
    """In-plane and out-of-plane joint names of tether ``j`` (0-based)."""
    return (f"tether_{j + 1}/in_plane", f"tether_{j + 1}/out_of_plane")


def remote_unit_joint_name(j: int) -> str:
    """Joint name of remote unit ``j`` (0-based index -> ``remote_unit_{j+1}``)."""
    return f"remote_unit_{j + 1}"


def is_recorded(topic: str, namespace: str = DEFAULT_NAMESPACE) -> bool:
    """Whether the recorder of ``namespace`` records absolute ``topic``: every topic in
    that namespace, /diagnostics and /clock."""
    ns = namespace_of(namespace)
    return (ns != "/" and topic.startswith(ns + "/")) or topic in (DIAGNOSTICS, CLOCK) or (
        ns == "/" and topic in {resolve(t, ns) for t in TOPIC_TYPES})
