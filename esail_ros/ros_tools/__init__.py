"""Command-line tools over the live ROS graph, without ros2cli or launch.

- `launch.main(argv)`: ``esail launch CASE_OR_YAML ...`` (the three nodes as processes)
- `topic.main(argv)`: ``esail topic list | echo TOPIC [--once] | hz TOPIC``
- `jam.main(argv)`: ``esail jam J``

Each ``main`` takes the arguments after the subcommand and returns an exit code.

`loopback_env` is the DDS environment of the service's processes: the Fast DDS profile
`LOOPBACK_PROFILE` (shipped with the package) binds every UDP socket to 127.0.0.1
(docs/network.md).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, MutableMapping
from pathlib import Path

#: Wait for DDS discovery before listing or resolving a topic, s.
DISCOVERY_WAIT_S = 1.5
#: Fast DDS participant profile: UDP on 127.0.0.1 only, unicast discovery, shared memory.
LOOPBACK_PROFILE = Path(__file__).resolve().with_name("fastdds_loopback.xml")
#: The variable by which Fast DDS 2.x (ROS 2 Jazzy) loads a default profile file.
PROFILE_FILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def loopback_env(env: MutableMapping[str, str], network: bool = False) -> MutableMapping[str, str]:
    """Set the DDS variables of ``env`` (e.g. ``os.environ`` or a child's copy); returns it.

    Parameters
    ----------
    env : the environment to change in place.
    network : False: `LOOPBACK_PROFILE` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``
        (rmw_fastrtps then takes transports and peers from the profile; ``LOCALHOST``
        would add a transport bound to every interface). True: the network, as plain
        ROS 2 does (``SUBNET`` unless a range is set), our profile removed.
    """
    if network:
        if env.get(PROFILE_FILE_ENV) == str(LOOPBACK_PROFILE):
            del env[PROFILE_FILE_ENV]
        if env.get(DISCOVERY_RANGE_ENV, "") in ("", "SYSTEM_DEFAULT", "LOCALHOST"):
            env[DISCOVERY_RANGE_ENV] = "SUBNET"
        return env
    env[PROFILE_FILE_ENV] = str(LOOPBACK_PROFILE)
    env[DISCOVERY_RANGE_ENV] = "SYSTEM_DEFAULT"
    return env


def ensure_local_discovery() -> None:
    """In a tool's own process: the loopback profile, unless a discovery range is set
    (then the user's DDS configuration, e.g. to reach a service run with ``--network``)."""
    if not os.environ.get(DISCOVERY_RANGE_ENV, "").strip():
        loopback_env(os.environ)


def start_node(name: str, namespace: str = "/"):
    """rclpy.init (no rclpy signal handlers) and a node in ``namespace`` (relative topic
    names resolve in it); returns (node, executor)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from esail_ros.nodes import make_executor

    ensure_local_discovery()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, namespace=namespace, start_parameter_services=False)
    executor = make_executor("events")
    executor.add_node(node)
    return node, executor


def spin_for(executor, seconds: float, until: Callable[[], bool] | None = None) -> bool:
    """Spin up to ``seconds`` (wall) or until ``until()``; returns whether it became true."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if until is not None and until():
            return True
        executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))
    return bool(until is not None and until())
