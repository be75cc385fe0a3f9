"""Runs to the real end (issue #12 item 2): the wrap's default cap of 20 km of tether,
and output/snapshot intervals that scale with the run's length so that a 40,000-s run's
files stay small (≤ 50 MB), a user-set interval winning."""

from __future__ import annotations

import json

import numpy as np
import pytest

from esail_ros.batch import OUTPUT_SAMPLES_MAX, SNAPSHOTS_MAX, scaled_intervals
from esail_ros.cli import main
from esail_ros.model.parameters import load_parameter_file
from esail_ros.sweep.spec import StopRule

D = load_parameter_file("D")  # 0.2 m/s from 10 m, control period 0.01 s


def test_the_wrap_is_capped_at_20_km_of_tether_by_default():
    # (20,000 − 10 m) / 0.2 m/s = 99,950 s, plus one control period of margin
    assert StopRule("wrap").end_time_s(D) == pytest.approx(99_950.01, abs=1e-6)
    assert StopRule("wrap").end_time_s(D, max_length_m=3000.0) == pytest.approx(14_950.01)
    assert StopRule("wrap").end_time_s(D, max_time_s=500.0) == 500.0
    # a case that does not deploy keeps its own end time
    assert StopRule("wrap").end_time_s(load_parameter_file("A")) == 750.0


@pytest.mark.parametrize("duration_s, period_s, expected", [
    (750.0, 0.01, (0.1, 10.0)),  # the paper's cases keep their 0.1 s and 10 s
    (40_000.0, 0.01, (4.0, 400.0)),  # 40,000 s / 10,000 samples, / 100 snapshots
    (14_950.0, 0.2, (1.6, 149.6)),  # 1.495 s and 149.5 s, up to whole 0.2-s periods
])
def test_intervals_scale_with_the_run_s_length(duration_s, period_s, expected):
    params = D.replace(control_period_s=period_s, dt_s=min(period_s, D.dt_s))
    got = scaled_intervals(params, duration_s)
    assert (got["output_interval_s"], got["snapshot_interval_s"]) == pytest.approx(expected)


@pytest.mark.timeout(180)
def test_a_40000_s_run_s_files_stay_small_and_a_user_set_interval_wins(tmp_path, capsys):
    # Case A (nothing deploys, no control law) in steps of 8 s: 5,000 steps, cheap; at
    # the case's 0.1 s it would record 400,000 samples (~100 MB of series alone)
    common = ["run", "A", "--duration", "40000", "--dt", "8", "--control", "off",
              "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "scaled.npz")]) == 0
    path = tmp_path / "scaled.npz"
    summary = json.loads(path.with_suffix(".json").read_text())
    assert summary["stop_reason"] == "end_time" and summary["stop_time_s"] == 40_000.0
    assert path.stat().st_size <= 50e6
    with np.load(path) as data:
        t, snap_t = data["t"], data["snapshot_t"]
    # 4 s rounded up to the 8-s control period: a sample every 8 s, a snapshot every 400 s
    assert t.size == 5001 and np.allclose(np.diff(t), 8.0)
    assert t.size <= OUTPUT_SAMPLES_MAX + 1 and snap_t.size == SNAPSHOTS_MAX + 1
    # a value given by the user is used as it is
    assert main([*common, "--set", "output_interval_s=800", "--out",
                 str(tmp_path / "user.npz")]) == 0
    with np.load(tmp_path / "user.npz") as data:
        assert data["t"].size == 51
    capsys.readouterr()


@pytest.mark.parametrize("args, message", [
    (["--until", "wrap", "--duration", "5"], "--duration and --until"),
    (["--max-length", "3000"], "--until wrap only"),
    (["--until", "time=5", "--max-time", "9"], "--until wrap only"),
    (["--until", "wrap", "--max-time", "9", "--max-length", "30"], "one cap"),
    (["--until", "length=-3"], "--until"),
])
def test_esail_run_until_refuses_conflicting_options(args, message, tmp_path, capsys):
    assert main(["run", "D", *args, "--out", str(tmp_path / "x.npz")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_esail_run_until_length_stops_at_that_length(tmp_path, capsys):
    # (10.5 − 10 m) / 0.2 m/s = 2.5 s, rounded up to the 0.2-s period plus one period
    out = tmp_path / "d.npz"
    assert main(["run", "D", "--until", "length=10.5", "--dt", "0.2", "--control", "sampled",
                 "--no-progress", "--out", str(out)]) == 0
    capsys.readouterr()
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["stop_time_s"] == pytest.approx(2.6)
    assert min(summary["final_deployed_length_m"]) >= 10.5
