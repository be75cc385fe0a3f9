"""Issue #8.5 and #8.6: `esail run` checks --out before any work, and an interrupted run
(SIGINT, SIGTERM) writes its result so far and exits 130/143 without a traceback."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .helpers import cli_env, esail

CASE_E_END_S = 750.0


@pytest.mark.parametrize("out, why", [
    ("/proc/x.npz", "cannot write in /proc"),
    ("/dev/null", "not a regular file or a directory"),
    ("{tmp}/ro/x.npz", "cannot write in"),
])
def test_unwritable_out_exits_2_before_running(tmp_path, out, why):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        target = out.format(tmp=tmp_path)
        if target.startswith(str(ro)) and _writable_anyway(ro):
            pytest.skip("this user writes in read-only directories (root)")
        done = esail("run", "E", "--out", target, "--no-progress", cwd=tmp_path)
    finally:
        ro.chmod(0o755)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("esail run: --out ") and why in lines[0]
    assert done.stdout == ""  # no summary: nothing ran
    assert not Path("/dev/null.npz").exists() and not Path("/dev/null.json").exists()


def _writable_anyway(directory: Path) -> bool:
    probe = directory / ".probe"
    try:
        probe.write_text("")
    except OSError:
        return False
    probe.unlink()
    return True


def test_out_directory_gets_case_file_inside(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    done = esail("run", "E", "--duration", "0.2", "--out", str(results), "--no-progress",
                 cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    npz = results / "case_E.npz"
    assert npz.is_file() and (results / "case_E.json").is_file()
    assert not (tmp_path / "results.npz").exists()
    with np.load(npz) as arrays:
        assert arrays["t"][-1] == pytest.approx(0.2)


def test_stop_callable_ends_the_run_at_that_output_sample():
    """The loop asks ``stop`` whenever it returns from compiled code at an output sample
    (in chunks of output intervals, about CHUNK_WALL_S of wall time each); true on the
    3rd ends the run there, with the sample and a node snapshot of that time."""
    from esail_ros.batch import run_simulation
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    params = load_parameter_file("E").replace(end_time_s=5.0)
    sim = Simulation(params)
    asked = []

    def stop() -> bool:
        asked.append(sim.t_s)
        return len(asked) >= 3

    arrays, summary = run_simulation(sim, params.end_time_s, stop=stop)
    stopped_s = asked[-1]
    assert len(asked) == 3 and 0.0 < asked[0] < asked[1] < stopped_s < params.end_time_s
    periods = stopped_s / params.output_interval_s
    assert periods == pytest.approx(round(periods), abs=1e-9)  # at an output sample
    assert summary["stop_reason"] == "interrupted"
    assert summary["stop_time_s"] == stopped_s
    assert arrays["t"][-1] == stopped_s and arrays["t"].size == round(periods) + 1
    assert arrays["snapshot_t"][-1] == stopped_s


_PROGRESS = re.compile(r"\|\s*(\d+\.\d)/750 s")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_writes_result_so_far(tmp_path, sig):
    from esail_ros.analysis.reader import read_batch_result

    out = tmp_path / "e.npz"
    err_path = tmp_path / "stderr.txt"
    with err_path.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "esail_ros.cli", "run", "E", "--out",
                                 str(out)], cwd=tmp_path, env=cli_env(),
                                stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            # until the progress bar shows stepping (numba's cache is loaded first; that
            # can take longer on a loaded machine), and a second more: the signal comes
            # mid-run, with output samples written (a fixed 5 s cost 10 s of the suite)
            started = time.monotonic()
            deadline = started + 240.0
            while time.monotonic() < deadline and proc.poll() is None:
                stepped = [float(x) for x in _PROGRESS.findall(err_path.read_text())]
                if stepped and max(stepped) > 0 and time.monotonic() - started >= 1.0:
                    break
                time.sleep(0.2)
            assert proc.poll() is None, "the run ended before it was interrupted"
            proc.send_signal(sig)
            stdout, _ = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    stderr = err_path.read_text()
    assert proc.returncode == 128 + sig, stderr
    assert "Traceback" not in stderr
    assert f"interrupted by {sig.name}" in stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["stop_reason"] == "interrupted"
    assert 0.0 < summary["stop_time_s"] < CASE_E_END_S
    assert json.loads(stdout[:stdout.rindex("}") + 1]) == summary
    run = read_batch_result(out)
    assert run.stop_reason == "interrupted"
    assert run.t_s[-1] == pytest.approx(summary["stop_time_s"])
    assert np.all(np.isfinite(run.deployed_length_m))
    assert run.snapshots.t_s[-1] == pytest.approx(summary["stop_time_s"])
