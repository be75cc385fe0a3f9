"""esail sweep on a real Dask cluster (scheduler + worker processes on 127.0.0.1).

Runs are Case D at dt 0.01 s for a few simulated seconds (well under a second each once
the kernels are compiled); the worker-kill test uses longer ones so the kill lands
mid-sweep.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from esail_ros.batch import run_case
from esail_ros.sweep.cli import sweep_main
from esail_ros.sweep.engine import QUIET_MONITORING, connect, make_row, read_table, run_sweep
from esail_ros.sweep.spec import build_runs, grid_points, parse_set, parse_until

pytestmark = pytest.mark.timeout(240)

TIMING = {"wall_time_s", "real_time_factor", "steps_per_second"}
DT_S = 0.01


def _same(a, b) -> bool:
    """Equal bit for bit (NaN equal to NaN), through lists and dicts."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a.hex() == b.hex()
    return a == b


@pytest.fixture(scope="module")
def grid_sweep(cluster, tmp_path_factory):
    """A 2 x 2 grid of Case D, 2 s each, on the module's cluster."""
    out = tmp_path_factory.mktemp("grid")
    sets = [parse_set("thrust_n=0.005,0.01"), parse_set("deploy_speed_m_s=0.2,0.4")]
    runs = build_runs("D", grid_points(sets), parse_until("time=2"), dt_s=DT_S)
    meta = {"case": "D", "swept": ["thrust_n", "deploy_speed_m_s"], "until": "time=2"}
    result = run_sweep(runs, out, meta, scheduler=cluster.address, progress=False)
    return runs, out, result


def test_every_row_equals_a_direct_run(grid_sweep):
    runs, out, result = grid_sweep
    assert [r["run_id"] for r in result.rows] == [s.run_id for s in runs]
    assert result.ran == 4 and result.skipped == 0 and not result.failed
    table_rows, _ = read_table(out)
    for spec, row in zip(runs, table_rows, strict=True):
        direct = run_case("D", duration_s=spec.end_time_s, dt_s=DT_S, progress=False,
                          **spec.overrides)
        stored = json.loads((out / "runs" / f"{spec.run_id}.json").read_text())
        keys = set(direct.summary) - TIMING
        assert _same({k: stored[k] for k in keys}, {k: direct.summary[k] for k in keys})
        expected = make_row(spec, direct.summary, direct.arrays["tension_hub"])
        for key in set(expected) - TIMING:
            assert _same(row[key], expected[key]), key
        with np.load(out / "runs" / f"{spec.run_id}.npz") as data:
            for key in ("t", "deployed_length", "libration_in_plane", "tension_hub"):
                assert data[key].tobytes() == direct.arrays[key].tobytes(), key
    # the grid really varied: four different outcomes
    assert len({r["max_abs_libration_in_plane_deg"] for r in table_rows}) == 4


def test_rerun_skips_what_is_done(grid_sweep, cluster):
    runs, out, _ = grid_sweep
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    table_before = (read_table(out)[0])
    again = run_sweep(runs, out, {"case": "D", "swept": ["thrust_n", "deploy_speed_m_s"]},
                      scheduler=cluster.address, progress=False)
    assert again.ran == 0 and again.skipped == 4
    after = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    assert after == before
    assert _same(read_table(out)[0], table_before)


def test_map_has_the_grid(grid_sweep, tmp_path):
    from esail_ros.analysis.cli import analyze_main
    from esail_ros.analysis.sweep_map import plot_sweep_map

    _, out, result = grid_sweep
    data = plot_sweep_map(out, tmp_path / "map.png", metric="libration")
    assert data.x == "thrust_n" and data.y == "deploy_speed_m_s"
    assert data.x_values.tolist() == [0.005, 0.01]
    assert data.y_values.tolist() == [0.2, 0.4]
    by_id = {r["run_id"]: r for r in result.rows}
    for row in by_id.values():
        i = data.y_values.tolist().index(row["deploy_speed_m_s"])
        j = data.x_values.tolist().index(row["thrust_n"])
        assert data.values[i, j] == row["max_abs_libration_in_plane_deg"]
    assert not data.failed.any() and (data.count == 1).all()
    assert (tmp_path / "map.png").stat().st_size > 1000
    # the CLI detects the sweep directory by its table
    assert analyze_main([str(out), "--x", "deploy_speed_m_s", "--y", "thrust_n"]) == 0
    assert (out / "map_length_thrust_n_vs_deploy_speed_m_s.png").is_file()
    assert analyze_main([str(out), "--x", "nope"]) == 2


def test_a_failing_run_is_recorded_and_the_others_finish(cluster, tmp_path, capsys):
    # -1 m/s is refused by the model; a tolerance of 1e-30 makes Newton fail every step
    code = sweep_main(["D", "--set", "deploy_speed_m_s=0.2,-1",
                       "--set", "newton_tolerance=1e-10,1e-30", "--until", "time=1",
                       "--dt", str(DT_S), "--scheduler", cluster.address,
                       "--out", str(tmp_path), "--no-progress"])
    assert code == 1
    rows, _ = read_table(tmp_path)
    assert len(rows) == 4
    by = {(r["deploy_speed_m_s"], r["newton_tolerance"]): r for r in rows}
    ok = by[(0.2, 1e-10)]
    assert ok["status"] == "ok" and ok["stop_reason"] == "end_time" and ok["error"] is None
    newton = by[(0.2, 1e-30)]
    assert newton["status"] == "failed" and newton["stop_reason"] == "step_failed"
    assert "step_failed" in newton["error"]
    for tol in (1e-10, 1e-30):
        bad = by[(-1.0, tol)]
        assert bad["status"] == "failed" and "deploy_speed_m_s" in bad["error"]
    assert "failed" in capsys.readouterr().err
    assert len(list((tmp_path / "runs").glob("*.json"))) == 2  # the two that ran


@pytest.mark.parametrize("args, named", [
    (["--set", "thrust=1,2"], "'thrust'"),
    (["--set", "thrust_n=0.1,x"], "thrust_n='x'"),
    (["--set", "thrust_n"], "--set"),
    (["--sample", "4", "--range", "thrust_n=0.2:0.1"], "need lo < hi"),
    (["--sample", "4", "--range", "thrust_n=0.1"], "--range"),
    (["--range", "thrust_n=0:1"], "--range needs --sample"),
    (["--until", "length=abc"], "--until"),
    (["--until", "time=1", "--max-length", "30"], "--max-length applies to --until wrap"),
    (["--max-time", "9", "--max-length", "30"], "give one cap"),
])
def test_bad_input_exits_2_naming_it(args, named, capsys, tmp_path):
    assert sweep_main(["D", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0]
    assert not (tmp_path / "sweep.parquet").exists()


def test_killing_a_worker_mid_sweep_completes_every_run_once(cluster, tmp_path):
    # last in the file: it kills one of the module cluster's two workers for good
    n_runs = 6
    sets = [parse_set("thrust_n=" + ",".join(f"{0.004 + 0.001 * k:g}" for k in range(n_runs)))]
    runs = build_runs("D", grid_points(sets), parse_until("time=6"), dt_s=DT_S)
    killed = []

    from distributed import Client

    def on_row(row):
        if not killed:  # after the first result: both workers hold a run
            workers = client.scheduler_info()["workers"]
            w0 = next(a for a, info in workers.items() if info["name"] == "w0")
            killed.append(len(client.processing()[w0]))  # runs it held when killed
            cluster.kill_worker(0)

    with Client(cluster.address, timeout="30s") as client:
        result = run_sweep(runs, tmp_path / "out", {"case": "D", "swept": ["thrust_n"]},
                           client=client, progress=False, on_row=on_row)
    assert cluster.workers[0].wait(timeout=10) is not None
    assert killed and killed[0] >= 1, "the kill must land while worker w0 holds a run"
    assert [r["run_id"] for r in result.rows] == [s.run_id for s in runs]
    assert all(r["status"] == "ok" for r in result.rows), [r["error"] for r in result.rows]
    runs_dir = tmp_path / "out" / "runs"
    assert sorted(p.stem for p in runs_dir.glob("*.npz")) == sorted(s.run_id for s in runs)
    assert sorted(p.stem for p in runs_dir.glob("*.json")) == sorted(s.run_id for s in runs)
    assert len(read_table(tmp_path / "out")[0]) == n_runs


def test_a_local_cluster_s_workers_run_with_the_quiet_monitoring():
    """The LocalCluster's workers get QUIET_MONITORING (their nannies pass the
    configuration in force when they were made): no 10-ms profiler in the runs' way."""
    import dask

    client, cluster = connect(None, 1)
    try:
        seen = client.run(lambda: {key: dask.config.get(key) for key in QUIET_MONITORING})
    finally:
        client.close()
        cluster.close()
    assert list(seen.values()) == [QUIET_MONITORING]
    assert dask.config.get("distributed.worker.profile.enabled") is True  # not leaked here
