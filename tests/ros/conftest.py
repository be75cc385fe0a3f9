"""Fixtures of the ROS tests: a private DDS domain per test process (reserved by
tests/conftest.py), node processes that are always stopped, an in-process rclpy node,
short parameter files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from esail_ros.ros_tools import loopback_env
from msgs_util import names

from ..conftest import ROS_DOMAIN, child_env

# Before any rclpy.init in this process or its children. ROS_DOMAIN_ID is this test
# process's reserved domain (tests/conftest.py); DDS binds loopback only (the profile of
# esail_ros.ros_tools.LOOPBACK_PROFILE; tests/conftest.py sets it too).
loopback_env(os.environ)

ROOT = Path(__file__).resolve().parents[2]


ros_env = child_env


def rel(topic: str) -> str:
    """A recorded (absolute) topic name as `msgs_util.names` writes it: relative to the
    service's namespace ('/esail/hub/odom' -> 'hub/odom'), /clock and /diagnostics as
    they are."""
    prefix = names.DEFAULT_NAMESPACE + "/"
    return topic[len(prefix):] if topic.startswith(prefix) else topic


def short_params(tmp_path: Path, name: str = "case_E_short", shared: dict | None = None,
                 nodes: dict | None = None, case: str = "E") -> Path:
    """A copy of config/case_<case>.yaml with changed shared / node values."""
    data = yaml.safe_load((ROOT / "config" / f"case_{case}.yaml").read_text())
    data.setdefault("/**", {}).setdefault("ros__parameters", {}).update(shared or {})
    for node, values in (nodes or {}).items():
        # the case files' key: the node in any namespace (rcl matches it itself)
        key = node if node.startswith("/") else f"/**/{node}"
        data.setdefault(key, {}).setdefault("ros__parameters", {}).update(values)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class Procs:
    """Node (or tool) processes of one test; `stop_all` is always called."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self._files = []

    def start(self, key: str, module: str, *args: str) -> subprocess.Popen:
        log = self.tmp_path / f"{key}.log"
        f = log.open("a")
        self._files.append(f)
        # The node keeps the domain reserved while it lives (were pytest killed first).
        p = subprocess.Popen([sys.executable, "-m", module, *args], env=ros_env(),
                             cwd=self.tmp_path, stdout=f, stderr=subprocess.STDOUT,
                             pass_fds=(ROS_DOMAIN.fd,))
        self.procs[key], self.logs[key] = p, log
        return p

    def node(self, key: str, node: str, params: Path, *overrides: str) -> subprocess.Popen:
        args = ["--ros-args", "--params-file", str(params)]
        for o in overrides:
            args += ["-p", f"esail_{node}:{o}"]
        return self.start(key, f"esail_ros.nodes.{node}", *args)

    def log(self, key: str) -> str:
        return self.logs[key].read_text() if key in self.logs else ""

    def stop(self, key: str, sig: int = signal.SIGINT, wait_s: float = 15.0) -> int | None:
        p = self.procs.get(key)
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        return p.returncode

    def stop_all(self) -> None:
        for key in sorted(self.procs, key=lambda k: k.startswith("recorder")):
            self.stop(key)
        for f in self._files:
            f.close()


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    pr = Procs(tmp_path)
    try:
        yield pr
    finally:
        pr.stop_all()


class RosPeer:
    """An in-process rclpy node with an EventsExecutor, for the test's side of the graph."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        # in the service's namespace: its relative topic names resolve as the nodes' do
        self.node = rclpy.create_node("esail_test_peer", namespace=names.DEFAULT_NAMESPACE)
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)

    def spin(self, seconds: float, until=None) -> bool:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            if until is not None and until():
                return True
            # never past the deadline: spin(0.01) between two publishes is 10 ms, not
            # the 50 ms of one idle spin_once
            self.executor.spin_once(timeout_sec=min(0.05, left))
        return bool(until is not None and until())

    def close(self) -> None:
        import rclpy

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        # The EventsExecutor holds the node's entities (and so the DDS participant) until
        # it is shut down: without this, the test's publishers and subscriptions stay in
        # the graph of the process's domain and later tests' nodes match them.
        self.executor.shutdown()
        rclpy.try_shutdown()


@pytest.fixture
def peer() -> Iterator[RosPeer]:
    p = RosPeer()
    try:
        yield p
    finally:
        p.close()


def core_available() -> bool:
    try:
        import esail_ros.simulation  # noqa: F401
        from esail_ros.model.parameters import load_parameter_file  # noqa: F401
    except ImportError:
        return False
    return (ROOT / "config" / "case_E.yaml").exists()


needs_core = pytest.mark.skipif(not core_available(), reason="the physics core is not there yet")
