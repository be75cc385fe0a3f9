"""A short real recording made by the running service equals the batch run.

The simulator, controller and recorder run as separate processes on their
own ROS domain, discovery limited to this machine, and are always killed at
the end. In lockstep with the sampled PD law a ROS run is the batch run with
``control="sampled"`` (docs/service.md), so the reader must return the same
series from the recording as from the batch result.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from analysis_helpers import (
    SERIES_ATOL,
    SHORT_DT_S,
    SHORT_OUTPUT_INTERVAL_S,
    assert_same_series,
    truncate_copy,
)

from esail_ros.analysis.reader import (
    RecordingTruncatedWarning,
    read_batch_result,
    read_recording,
)
from esail_ros.ros_tools import loopback_env
from msgs_util import names
from tests.conftest import ROS_DOMAIN

ROOT = Path(__file__).resolve().parents[2]
NODES = ("simulator", "controller", "recorder")
LIVE_DURATION_S = 1.0
LIVE_TIMEOUT_S = 60.0
#: Longest wait for the simulator to be up (its first log line): building the simulation
#: JIT-compiles the kernels when numba's cache is cold (a changed model): measured 234 s
#: on a loaded machine, past the 60 s the whole run had; LIVE_TIMEOUT_S counts from then.
LIVE_STARTUP_TIMEOUT_S = 360.0
#: The simulator's first log line, once its simulation is built.
SIMULATOR_UP = "control period"

# Lockstep ROS and batch runs share the stepping loop and the sampled control
# law: they agree to rounding, the same tolerances as recording vs result file.
LIVE_ATOL = SERIES_ATOL


def _nodes_available() -> bool:
    return all(importlib.util.find_spec(f"esail_ros.nodes.{n}") is not None for n in NODES)


pytestmark = pytest.mark.skipif(
    not _nodes_available(), reason="the ROS nodes (esail_ros.nodes.*) are not there yet"
)


def _short_params_file(tmp_path: Path, bag: Path) -> Path:
    """Case E, 1 s at dt 0.002 s; every state topic at every control tick."""
    data = yaml.safe_load((ROOT / "config" / "case_E.yaml").read_text())
    shared = data.setdefault("/**", {}).setdefault("ros__parameters", {})
    shared["end_time_s"] = LIVE_DURATION_S
    shared["dt_s"] = SHORT_DT_S
    # the case files' node keys: the node in any namespace
    sim = data.setdefault("/**/esail_simulator", {}).setdefault("ros__parameters", {})
    sim["publish_rate_hz"] = 1.0 / float(shared.get("control_period_s", 0.01))
    sim["wait_for_subscribers"] = True  # the recording starts at t = 0
    recorder = data.setdefault("/**/esail_recorder", {}).setdefault("ros__parameters", {})
    recorder["output"] = str(bag)
    path = tmp_path / "case_E_live.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)  # ROS_DOMAIN_ID: this process's, reserved by tests/conftest.py
    loopback_env(env)  # DDS on loopback, as `esail launch` runs the service (tests/conftest.py)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _stop(proc: subprocess.Popen, wait_s: float = 10.0) -> None:
    """SIGINT, then SIGKILL: the process is gone when this returns."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def record_live_run(tmp_path: Path) -> tuple[Path, Path, dict[str, str]]:
    """Run the three nodes until the simulator stops; return (bag, params, logs)."""
    bag = tmp_path / "case_E_live.mcap"
    params = _short_params_file(tmp_path, bag)
    env = _env()
    procs: dict[str, subprocess.Popen] = {}
    logs = {n: (tmp_path / f"{n}.log").open("w") for n in NODES}
    try:
        for name in ("recorder", "controller", "simulator"):  # the recorder first
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", f"esail_ros.nodes.{name}", "--ros-args",
                 "--params-file", str(params)],
                env=env, cwd=tmp_path, stdout=logs[name], stderr=subprocess.STDOUT,
                start_new_session=True, pass_fds=(ROS_DOMAIN.fd,),  # the domain stays reserved
            )  # fmt: skip
        sim_log = tmp_path / "simulator.log"
        deadline = time.monotonic() + LIVE_STARTUP_TIMEOUT_S
        up = False
        while time.monotonic() < deadline:
            if not up and SIMULATOR_UP in sim_log.read_text():
                up = True  # built (compiled): the run itself has LIVE_TIMEOUT_S
                deadline = time.monotonic() + LIVE_TIMEOUT_S
            if procs["simulator"].poll() is not None:
                break  # stopped at end_time (or failed: the asserts tell)
            if any(p.poll() is not None for p in procs.values()):
                break
            time.sleep(0.2)
        time.sleep(0.5)  # the last messages reach the recorder
    finally:
        for name in ("simulator", "controller", "recorder"):  # the recorder last
            if name in procs:
                _stop(procs[name])
        for f in logs.values():
            f.close()
    text = {n: (tmp_path / f"{n}.log").read_text()[-3000:] for n in NODES}
    return bag, params, text


@pytest.mark.timeout(LIVE_STARTUP_TIMEOUT_S + LIVE_TIMEOUT_S + 180)
def test_live_recording_equals_batch(tmp_path):
    from esail_ros.batch import run_case

    bag, params, logs = record_live_run(tmp_path)
    assert bag.exists(), f"no recording; logs: {logs}"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingTruncatedWarning)  # finished on SIGINT
        rec = read_recording(bag)
    assert rec.t_s[0] == 0.0 and rec.t_s[-1] >= LIVE_DURATION_S - 1e-9, f"logs: {logs}"
    assert rec.stop_reason == "end_time", rec.summary
    # the run's real-time factor: simulated span over the recorder's wall-clock span
    assert 0 < rec.wall_time_s < 240
    assert rec.real_time_factor == pytest.approx((rec.t_s[-1] - rec.t_s[0]) / rec.wall_time_s)

    result = tmp_path / "case_E_batch.npz"
    run_case(
        str(params),
        control="sampled",  # the controller node's law, held over the control period
        out_path=result,
        progress=False,
        output_interval_s=SHORT_OUTPUT_INTERVAL_S,
        snapshot_interval_s=LIVE_DURATION_S / 2,
    )
    bat = read_batch_result(result)
    # The start gate waits for the recorder's subscriptions and for the controller, so
    # no command is missing (the first sample may have none: the reader pairs each
    # sample with the command held over the period that ends there).
    missing = np.flatnonzero(~np.isfinite(rec.control_torque_body_nm).all(axis=1))
    assert missing.tolist() in ([], [0]), rec.t_s[missing]
    # /diagnostics (Newton figures) come about once a second of wall time, not per tick;
    # node positions travel as float32 (the cloud's x, y, z): 2^-24 relative
    assert_same_series(rec, bat, series_atol=LIVE_ATOL, position_rtol=1.2e-7,
                       command_fraction=0.5, diagnostics_every_sample=False)

    # the recorder's own file cut as by a crash: read up to the cut, with a warning. The
    # cut goes through the middle of the last chunk holding reels, so that it falls among
    # the samples (a fixed fraction of the bytes may fall after them: the recorder's own
    # status keeps coming after the run, in small chunks)
    from mcap.reader import make_reader

    with bag.open("rb") as f:
        summary = make_reader(f).get_summary()
    reels_id = next(c.id for c in summary.channels.values()
                    if c.topic == names.resolve(names.TETHER_REELS))
    with_reels = [c for c in summary.chunk_indexes if reels_id in c.message_index_offsets]
    assert len(with_reels) >= 2, "the run fits one chunk: nothing to cut between"
    last = max(with_reels, key=lambda c: c.chunk_start_offset)
    middle = last.chunk_start_offset + last.chunk_length // 2
    cut = truncate_copy(bag, tmp_path / "crashed.mcap", middle / bag.stat().st_size)
    with pytest.warns(RecordingTruncatedWarning, match="crashed.mcap"):
        part = read_recording(cut)
    n = part.sample_count
    assert 0 < n < rec.sample_count
    np.testing.assert_array_equal(part.t_s, rec.t_s[:n])
    # The cut now falls among the samples: the messages of the tick at the cut may be
    # split between the last whole chunk and the lost one (each topic is written as it
    # arrives), so the last samples may lack a topic. Only there: every earlier sample is
    # the full recording's, and every value that was read is.
    for name in ("libration_in_plane_rad", "deployed_length_m", "hub_omega_radps"):
        got, want = getattr(part, name), getattr(rec, name)[:n]
        lost = (~np.isfinite(got) & np.isfinite(want)).reshape(n, -1).any(axis=1)
        rows = np.flatnonzero(lost)
        assert rows.tolist() == list(range(n - rows.size, n)) and rows.size <= 2, (name, rows)
        np.testing.assert_array_equal(got[: n - rows.size], want[: n - rows.size], name)
        kept = np.isfinite(got)
        np.testing.assert_array_equal(got[kept], want[kept], name)
