"""A short real recording made by the running service equals the batch run.

The simulator, controller and recorder run as separate processes on their
own ROS domain, discovery limited to this machine, and are always killed at
the end. In lockstep with the sampled PD law a ROS run is the batch run with
``control="sampled"`` (spec/service.md), so the reader must return the same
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
from analysis_helpers import SHORT_DT_S, SHORT_OUTPUT_INTERVAL_S

from esail_ros.analysis.reader import read_batch_result, read_recording

ROOT = Path(__file__).resolve().parents[2]
NODES = ("simulator", "controller", "recorder")
LIVE_DURATION_S = 1.0
LIVE_TIMEOUT_S = 90.0

# Lockstep ROS and batch runs share the stepping loop: they agree to rounding.
LIVE_ATOL = {
    "deployed_length_m": 1e-9,
    "libration_in_plane_rad": 1e-12,
    "libration_out_of_plane_rad": 1e-12,
    "remote_unit_spin_rate_radps": 1e-12,
    "tension_hub_n": 1e-9,
    "tension_remote_unit_n": 1e-9,
    "hub_omega_radps": 1e-12,
    "hub_euler_rad": 1e-9,
}


def _nodes_available() -> bool:
    return all(importlib.util.find_spec(f"esail_ros.nodes.{n}") is not None for n in NODES)


pytestmark = pytest.mark.skipif(
    not _nodes_available(), reason="the ROS nodes (esail_ros.nodes.*) are not there yet"
)


def _short_params_file(tmp_path: Path, bag: Path) -> Path:
    data = yaml.safe_load((ROOT / "config" / "case_E.yaml").read_text())
    shared = data.setdefault("/**", {}).setdefault("ros__parameters", {})
    shared["end_time_s"] = LIVE_DURATION_S
    shared["dt_s"] = SHORT_DT_S
    shared["control"] = "sampled"
    recorder = data.setdefault("esail_recorder", {}).setdefault("ros__parameters", {})
    recorder["output"] = str(bag)
    path = tmp_path / "case_E_live.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(40 + os.getpid() % 50)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT, wait_s: float = 10.0) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def _recorded_until_s(bag: Path) -> float:
    if not bag.exists() or bag.stat().st_size < 64:
        return -1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return float(read_recording(bag).t_s[-1])
        except Exception:  # not yet a readable recording
            return -1.0


@pytest.mark.timeout(240)
def test_live_recording_equals_batch(tmp_path):
    from esail_ros.batch import run_case

    bag = tmp_path / "case_E_live.mcap"
    params = _short_params_file(tmp_path, bag)
    env = _env()
    logs = {n: (tmp_path / f"{n}.log").open("w") for n in NODES}
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name in ("recorder", "controller", "simulator"):  # the recorder first
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", f"esail_ros.nodes.{name}", "--ros-args",
                 "--params-file", str(params)],
                env=env, cwd=tmp_path, stdout=logs[name], stderr=subprocess.STDOUT,
            )  # fmt: skip
        deadline = time.monotonic() + LIVE_TIMEOUT_S
        while time.monotonic() < deadline:
            if _recorded_until_s(bag) >= LIVE_DURATION_S - 1e-9:
                break
            dead = [n for n, p in procs.items() if p.poll() is not None and n != "simulator"]
            if dead:
                break
            time.sleep(1.0)
        time.sleep(1.0)  # the last messages reach the recorder
    finally:
        for name in ("simulator", "controller", "recorder"):
            if name in procs:
                _stop(procs[name])
        for f in logs.values():
            f.close()
    log_text = {n: (tmp_path / f"{n}.log").read_text()[-2000:] for n in NODES}
    assert bag.exists(), f"no recording; logs: {log_text}"
    rec = read_recording(bag)  # finished by the recorder on SIGINT: no warning expected
    assert not rec.truncated, f"recording not finished; recorder log: {log_text['recorder']}"
    assert rec.t_s[-1] >= LIVE_DURATION_S - 1e-9, f"logs: {log_text}"

    result = tmp_path / "case_E_batch.npz"
    run_case(
        str(params),
        control="sampled",
        out_path=result,
        progress=False,
        output_interval_s=SHORT_OUTPUT_INTERVAL_S,
        snapshot_interval_s=LIVE_DURATION_S / 2,
    )
    bat = read_batch_result(result)
    t_rec = np.round(rec.t_s * 1e6).astype(np.int64)
    t_bat = np.round(bat.t_s * 1e6).astype(np.int64)
    _, i_rec, i_bat = np.intersect1d(t_rec, t_bat, return_indices=True)
    assert i_bat.size >= 0.9 * bat.sample_count
    for name, atol in LIVE_ATOL.items():
        np.testing.assert_allclose(
            getattr(rec, name)[i_rec], getattr(bat, name)[i_bat], rtol=1e-9, atol=atol,
            err_msg=name,
        )  # fmt: skip
