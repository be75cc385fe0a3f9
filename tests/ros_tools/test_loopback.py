"""Issue #8.9: the service's nodes bind UDP on the loopback interface only (the Fast DDS
profile shipped with the package), unless `--network`; the tools and nodes find each
other through it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from esail_ros.ros_tools import LOOPBACK_PROFILE, PROFILE_FILE_ENV
from esail_ros.ros_tools.launch import child_env, node_command

from ..conftest import ROS_DOMAIN
from ..ros.conftest import short_params
from .processes import is_loopback, udp_local_addresses, wait_for


def _bound_addresses(proc: subprocess.Popen) -> list[str]:
    """The node's UDP local addresses once its participant is up: the sockets of its
    domain's well-known ports are there and the list is the same on two reads."""
    last: dict[str, list[str]] = {}

    def settled():
        if proc.poll() is not None:
            raise AssertionError(f"the node exited ({proc.returncode})")
        now = sorted(udp_local_addresses(proc.pid))
        same = len(now) >= 3 and now == last.get("a")
        last["a"] = now
        return now if same else None

    return wait_for(settled, 90, "the node's DDS sockets", poll_s=0.5)


def _start_controller(tmp_path: Path, network: bool) -> subprocess.Popen:
    params = short_params(tmp_path)
    env = child_env(network=network)
    return subprocess.Popen(node_command("controller", str(params)), env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            pass_fds=(ROS_DOMAIN.fd,))


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_profile_is_package_data():
    assert LOOPBACK_PROFILE.is_file()
    text = LOOPBACK_PROFILE.read_text()
    assert "<address>127.0.0.1</address>" in text
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text


@pytest.mark.timeout(200)
@pytest.mark.parametrize("network", [False, True], ids=["loopback", "network"])
def test_node_udp_sockets_are_loopback_unless_network(tmp_path, network):
    proc = _start_controller(tmp_path, network)
    try:
        addresses = _bound_addresses(proc)
    finally:
        _stop(proc)
    if network:  # the same check sees the interfaces of the network: it can fail
        assert not all(is_loopback(a) for a in addresses), addresses
    else:
        assert all(is_loopback(a) for a in addresses), addresses


@pytest.mark.timeout(200)
def test_tool_and_node_on_loopback_find_each_other(tmp_path):
    """`esail topic list` (its process on the same profile) sees the node's topics."""
    proc = _start_controller(tmp_path, network=False)
    try:
        _bound_addresses(proc)
        env = child_env()
        assert env[PROFILE_FILE_ENV] == str(LOOPBACK_PROFILE)
        found = subprocess.run([sys.executable, "-m", "esail_ros.cli", "topic", "list",
                                "--wait", "5"], env=env, capture_output=True, text=True,
                               timeout=120, pass_fds=(ROS_DOMAIN.fd,))
    finally:
        _stop(proc)
    assert found.returncode == 0, found.stderr
    assert "/esail/cmd/torque" in found.stdout.split(), found.stdout
