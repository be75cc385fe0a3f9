"""Issue #8.8: the exit codes of every `esail` tool (0 completed, 1 the run failed, 2 bad
input, 130/143 interrupted), launch options checked, a clean Ctrl-C, the launcher's
summary of a recording whose recorder was killed."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ..cli.helpers import cli_env, esail
from ..conftest import ROS_DOMAIN
from ..ros.conftest import short_params
from .processes import children_running, udp_local_addresses, wait_for


def _one_line_error(done: subprocess.CompletedProcess, prefix: str, *words: str) -> None:
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(prefix) and all(w in lines[0] for w in words), lines[0]


@pytest.mark.parametrize("option, value, words", [
    ("--duration", "-1", ("--duration -1", ">= 0")),
    ("--rate", "-5", ("--rate -5", ">= 0")),
    ("--real-time-factor", "nan", ("--real-time-factor nan",)),
    ("--domain-id", "999", ("--domain-id 999", "0..232")),
    ("--domain-id", "-1", ("--domain-id -1", "0..232")),
])
def test_launch_bad_option_exits_2_at_once(tmp_path, option, value, words):
    done = esail("launch", "E", option, value, "--out", str(tmp_path / "x.mcap"),
                 cwd=tmp_path, timeout_s=60)
    assert done.returncode == 2, done.stdout + done.stderr
    _one_line_error(done, "esail launch: ", *words)
    assert not (tmp_path / "x.mcap").exists()  # no node was started


def test_jam_zero_is_bad_input():
    done = esail("jam", "0", timeout_s=60)
    assert done.returncode == 2, done.stderr
    _one_line_error(done, "esail jam: tether 0", "1..255")


def test_unknown_command_is_bad_input():
    assert esail("frobnicate", timeout_s=60).returncode == 2


def _start_tool(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    err = tmp_path / "stderr.txt"
    with err.open("w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "esail_ros.cli", *args], cwd=tmp_path,
                                env=cli_env(), stdout=subprocess.PIPE, stderr=f, text=True,
                                pass_fds=(ROS_DOMAIN.fd,))
    return proc, err


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_topic_hz_interrupted_while_waiting_exits_cleanly(tmp_path, sig):
    proc, err = _start_tool(tmp_path, "topic", "hz", "/esail/nothing_publishes_this",
                            "--wait", "90")
    try:
        # its DDS participant is up (UDP sockets bound): it waits for a publisher
        wait_for(lambda: proc.poll() is not None or udp_local_addresses(proc.pid), 90,
                 "the tool's DDS participant")
        assert proc.poll() is None, err.read_text()
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = err.read_text()
    assert proc.returncode == 128 + sig, stderr
    assert "Traceback" not in stderr


@pytest.mark.timeout(150)
def test_topic_hz_interrupted_while_measuring_exits_130(tmp_path):
    from std_msgs.msg import UInt8

    from ..ros.conftest import RosPeer

    peer = RosPeer()
    out = tmp_path / "stdout.txt"
    err = tmp_path / "stderr.txt"
    try:
        pub = peer.node.create_publisher(UInt8, "/esail/probe", 10)
        peer.node.create_timer(0.05, lambda: pub.publish(UInt8(data=1)))
        with out.open("w") as o, err.open("w") as e:
            proc = subprocess.Popen([sys.executable, "-m", "esail_ros.cli", "topic", "hz",
                                     "/esail/probe", "--wait", "60"], cwd=tmp_path,
                                    env=cli_env(), stdout=o, stderr=e,
                                    pass_fds=(ROS_DOMAIN.fd,))
        try:
            # spin the publisher until the tool has printed a rate: it is measuring
            assert peer.spin(90, lambda: "average rate" in out.read_text()), err.read_text()
            proc.send_signal(signal.SIGINT)
            peer.spin(30, lambda: proc.poll() is not None)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    finally:
        peer.close()
    assert proc.returncode == 130, err.read_text()
    assert "Traceback" not in err.read_text()


def _launch(tmp_path: Path, params: Path, bag: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "esail_ros.cli", "launch", str(params), "--out", str(bag),
         "--quiet", *extra], cwd=tmp_path, env=cli_env(), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, pass_fds=(ROS_DOMAIN.fd,))


def _finish(proc: subprocess.Popen, timeout_s: float) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=30)


@pytest.mark.timeout(200)
def test_launch_returns_the_simulators_verdict_step_failed(tmp_path):
    # fixed steps: Newton cannot reach 1e-30 in 2 iterations and no halving is allowed,
    # so the first step fails (the batch run of the same file stops with step_failed at
    # t = 0). Adaptive steps would not fail: they also stop Newton on its increment
    # (docs/model.md §7)
    params = short_params(tmp_path, shared={
        "step_control": "fixed", "dt_s": 0.005, "end_time_s": 1.0, "newton_tolerance": 1e-30,
        "newton_max_iterations": 2, "max_step_halvings": 0})
    proc = _launch(tmp_path, params, tmp_path / "failed.mcap")
    out, err = _finish(proc, 180)
    assert proc.returncode == 1, out + err
    assert "step_failed" in out
    assert "the run failed: step_failed" in err


@pytest.mark.timeout(200)
def test_launch_after_recorder_sigkill_summarises_the_cut_recording(tmp_path):
    params = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 600.0})
    bag = tmp_path / "killed.mcap"
    proc = _launch(tmp_path, params, bag)
    try:
        recorder = wait_for(lambda: children_running(proc.pid, "esail_ros.nodes.recorder"),
                            60, "the recorder process")[0]
        # chunks are flushed every second: wait for some past the header
        wait_for(lambda: bag.exists() and bag.stat().st_size > 20_000, 150,
                 "the recording to grow")
        import os

        os.kill(recorder, signal.SIGKILL)
        out, err = _finish(proc, 120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, out + err  # a node died
    assert "recorder" in err
    assert "opcode" not in out and "no summary:" not in out, out
    assert "unfinished recording (no summary), read up to" in out
    assert "/esail/hub/odom" in out and f"recording: {bag}" in out
