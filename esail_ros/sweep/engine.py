"""The sweep engine: many batch runs on a Dask distributed cluster, one table of outcomes.

Each run is one :func:`esail_ros.batch.run_case` call in a worker process; its result
(NPZ) and summary (JSON) land in ``DIR/runs/<run_id>.npz|.json``. The files are written
in a private temporary directory and moved into place NPZ first, JSON last, so a summary
JSON exists only beside a complete NPZ: it is the "done" mark that a rerun skips on.
A worker that dies mid-run leaves at most a temporary directory; the scheduler gives the
task to another worker (``distributed.scheduler.allowed-failures`` times).

The directory must be visible at the same path to every worker (local disk for a
``LocalCluster``, a shared file system for a remote cluster).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from esail_ros.batch import LIBRATION_REPORT_LENGTHS_M
from esail_ros.sweep.spec import RunSpec

__all__ = [
    "SweepResult",
    "QUIET_MONITORING",
    "TABLE_NAME",
    "connect",
    "execute_run",
    "make_row",
    "read_table",
    "run_sweep",
    "write_table",
]

TABLE_NAME = "sweep"  # DIR/sweep.parquet, DIR/sweep.csv, DIR/sweep.json (the spec)
RUNS_DIR = "runs"

#: summary figures copied into the table under the same name
SUMMARY_COLUMNS = ("stop_reason", "stop_time_s", "max_abs_libration_in_plane_deg",
                   "max_abs_libration_out_of_plane_deg", "tension_hub_max_n",
                   "wall_time_s", "real_time_factor")


def _lib_column(length_m: float) -> str:
    return f"libration_in_plane_tether1_deg_at_{length_m:g}m"


def metric_columns() -> list[str]:
    """The outcome columns of the table, in order (after run_id, case, the parameters)."""
    return (["until", "end_time_s", "status", "error", "stop_reason", "stop_time_s",
             "deployed_length_at_stop_m"]
            + [_lib_column(L) for L in LIBRATION_REPORT_LENGTHS_M]
            + ["max_abs_libration_in_plane_deg", "max_abs_libration_out_of_plane_deg",
               "tension_hub_max_n", "slack_fraction", "wall_time_s", "real_time_factor"])


def make_row(spec: RunSpec, summary: dict | None, tension_hub_n: np.ndarray | None,
             error: str | None = None) -> dict[str, Any]:
    """One table row from a run's summary and hub-tension series (N×m).

    status is "ok", or "failed" when the run raised (``error``) or stopped with
    step_failed. slack_fraction is the fraction of output samples in which at least
    one tether has zero hub tension.
    """
    row: dict[str, Any] = {"run_id": spec.run_id, "case": spec.case, **spec.overrides}
    row.update({c: None for c in metric_columns()})
    row["until"] = spec.until
    row["end_time_s"] = spec.end_time_s
    if summary is None:
        row["status"] = "failed"
        row["error"] = error or "no result"
        return row
    for key in SUMMARY_COLUMNS:
        row[key] = summary.get(key)
    row["deployed_length_at_stop_m"] = float(np.mean(summary["final_deployed_length_m"]))
    for key, value in summary["libration_in_plane_tether1_deg_at_m"].items():
        row[_lib_column(float(key))] = value
    if tension_hub_n is not None:
        slack = np.any(np.asarray(tension_hub_n) <= 0.0, axis=1)
        row["slack_fraction"] = float(slack.mean()) if slack.size else None
    failed = summary.get("stop_reason") == "step_failed"
    row["status"] = "failed" if failed else "ok"
    row["error"] = "step_failed: Newton did not converge after the step halvings" if failed \
        else None
    return row


def _paths(runs_dir: Path, rid: str) -> tuple[Path, Path]:
    return runs_dir / f"{rid}.npz", runs_dir / f"{rid}.json"


def _row_from_files(spec: RunSpec, runs_dir: Path) -> dict[str, Any]:
    npz, js = _paths(runs_dir, spec.run_id)
    summary = json.loads(js.read_text())
    with np.load(npz) as data:  # only this array is decompressed
        tension = data["tension_hub"]
    return make_row(spec, summary, tension)


def execute_run(spec: RunSpec, runs_dir: str) -> dict[str, Any]:
    """Worker task: run one parameter set with run_case, write its files, return its row.

    Never raises for a failing run: the exception becomes the row's error, so one bad
    parameter set cannot drop the others.
    """
    runs = Path(runs_dir)
    if spec.error is not None:
        return make_row(spec, None, None, spec.error)
    npz, js = _paths(runs, spec.run_id)
    if js.exists() and npz.exists():  # done by an attempt that died after the move
        return _row_from_files(spec, runs)
    from esail_ros.batch import run_case

    runs.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{spec.run_id}-", dir=runs))
    try:
        result = run_case(spec.case, duration_s=spec.end_time_s, dt_s=spec.dt_s,
                          control=spec.control, out_path=tmp / f"{spec.run_id}.npz",
                          progress=False, **spec.overrides)
        os.replace(tmp / npz.name, npz)
        os.replace(tmp / js.name, js)  # last: the JSON marks the run done
        return make_row(spec, result.summary, result.arrays["tension_hub"])
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded
        return make_row(spec, None, None, f"{type(exc).__name__}: {exc}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_table(rows: list[dict[str, Any]], out_dir: Path, meta: dict) -> tuple[Path, Path]:
    """Write DIR/sweep.parquet (pyarrow), DIR/sweep.csv and DIR/sweep.json (the spec)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    table = table.replace_schema_metadata({"esail_sweep": json.dumps(meta)})
    out_dir.mkdir(parents=True, exist_ok=True)
    parquet, csv = out_dir / f"{TABLE_NAME}.parquet", out_dir / f"{TABLE_NAME}.csv"
    pq.write_table(table, parquet)
    pacsv.write_csv(table, csv)
    (out_dir / f"{TABLE_NAME}.json").write_text(json.dumps(meta, indent=2) + "\n")
    return parquet, csv


def read_table(sweep_dir: str | Path) -> tuple[list[dict[str, Any]], dict]:
    """(rows, meta) of a sweep directory's table."""
    import pyarrow.parquet as pq

    path = Path(sweep_dir) / f"{TABLE_NAME}.parquet"
    table = pq.read_table(path)
    meta = json.loads((table.schema.metadata or {}).get(b"esail_sweep", b"{}"))
    return table.to_pylist(), meta


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`."""

    rows: list[dict[str, Any]]
    table_path: Path
    csv_path: Path
    ran: int
    skipped: int
    wall_time_s: float
    interrupted: bool = False
    failed: list[str] = field(default_factory=list)


#: Dask's own monitoring in a LocalCluster, made rarer. Its defaults (a statistical
#: profiler sampling each worker every 10 ms, event-loop checks every 20 ms, memory every
#: 100 ms) cost the runs CPU on a machine whose every core runs one (measured: two workers'
#: runs 19 % slower than two plain processes' on 2 cores); a run lasts seconds to hours,
#: so second-scale monitoring loses nothing. docs/sweep.md gives the same settings for a
#: cluster of your own.
QUIET_MONITORING = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def connect(scheduler: str | None, n_workers: int | None):
    """(client, cluster): a client of the scheduler at ``scheduler`` (cluster None), or
    of a new LocalCluster of ``n_workers`` (default the core count) single-threaded
    worker processes on 127.0.0.1 with `QUIET_MONITORING`. The caller closes both."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler, timeout="30s"), None
    # one single-threaded process per core: the kernels hold the GIL between steps; the
    # workers (their nannies) take the configuration in force when they are made
    with dask.config.set(QUIET_MONITORING):
        cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1,
                               threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def run_sweep(runs: list[RunSpec], out_dir: str | Path, meta: dict | None = None,
              scheduler: str | None = None, n_workers: int | None = None,
              progress: bool = True,
              on_row: Callable[[dict[str, Any]], None] | None = None,
              client: Any = None) -> SweepResult:
    """Run every RunSpec not done yet on a Dask cluster; write the table.

    Parameters
    ----------
    runs : the sweep's runs (from :func:`esail_ros.sweep.spec.build_runs`).
    out_dir : output directory: the table, and the run files in ``runs/``.
    meta : stored with the table (case, swept names, stop rule, ...).
    scheduler : address of an existing Dask scheduler; None: a LocalCluster on
        127.0.0.1 with ``n_workers`` (default: the core count) single-threaded processes.
    progress : a tqdm bar over the runs, with the estimated time left.
    on_row : called in the client with each row as its run finishes.
    client : an open ``distributed.Client`` to use (and leave open) instead of
        ``scheduler``/``n_workers``.

    Returns
    -------
    SweepResult
        Rows in the order of ``runs``; on KeyboardInterrupt the rows finished so far
        (``interrupted`` set) — the table is written in every case.
    """
    from distributed import as_completed

    out = Path(out_dir)
    runs_dir = out / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    pending: list[RunSpec] = []
    for spec in runs:
        npz, js = _paths(runs_dir, spec.run_id)
        if spec.error is None and js.exists() and npz.exists():
            rows[spec.run_id] = _row_from_files(spec, runs_dir)
        else:
            pending.append(spec)
    skipped = len(runs) - len(pending)
    interrupted = False
    if pending:
        own = client is None
        if own:
            client, cluster = connect(scheduler, n_workers)
        bar = None
        try:
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(pending), unit="run", dynamic_ncols=True,
                           desc=f"sweep ({skipped} done before)" if skipped else "sweep")
            # pure=False and an explicit key: a rerun of a task never reuses a stale result
            futures = {client.submit(execute_run, spec, str(runs_dir), pure=False,
                                     key=f"esail-run-{spec.run_id}-{time.time_ns()}"): spec
                       for spec in pending}
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after retries
                    row = make_row(futures[future], None, None, f"{type(exc).__name__}: {exc}")
                rows[row["run_id"]] = row
                if on_row is not None:
                    on_row(row)
                if bar is not None:
                    bar.update(1)
                    if row["status"] != "ok":
                        bar.set_postfix_str(f"failed {row['run_id']}")
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    ordered = [rows[s.run_id] for s in runs if s.run_id in rows]
    table, csv = write_table(ordered, out, meta)
    return SweepResult(ordered, table, csv, ran=len(ordered) - skipped, skipped=skipped,
                       wall_time_s=time.perf_counter() - t0, interrupted=interrupted,
                       failed=[r["run_id"] for r in ordered if r["status"] != "ok"])


def spec_meta(case: str, names: list[str], until: str, **extra: Any) -> dict:
    """The sweep's description stored with its table (the map's default axes)."""
    return {"case": case, "swept": names, "until": until, **extra}
