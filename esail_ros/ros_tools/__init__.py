"""Command-line tools over the live ROS graph, without ros2cli or launch.

- `launch.main(argv)`: ``esail launch CASE_OR_YAML ...`` (the three nodes as processes)
- `topic.main(argv)`: ``esail topic list | echo TOPIC [--once] | hz TOPIC``
- `jam.main(argv)`: ``esail jam J``

Each ``main`` takes the arguments after the subcommand and returns an exit code.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

#: Wait for DDS discovery before listing or resolving a topic, s.
DISCOVERY_WAIT_S = 1.5


def ensure_local_discovery() -> None:
    """Default ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST (the service runs on one machine)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def start_node(name: str):
    """rclpy.init (no rclpy signal handlers) and a node; returns (node, executor)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from esail_ros.nodes import make_executor

    ensure_local_discovery()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, start_parameter_services=False)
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
