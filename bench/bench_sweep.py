"""Benchmark of the sweep engine (issue 12): throughput of an N-run sweep of Case D with
1 and with 2 LocalCluster workers, and the engine's overhead per run against run_case.

    python bench/bench_sweep.py [--runs 16] [--duration 2000] [--dt 0.01] [--control MODE]

The peer: the same runs on a plain process pool of 1 and 2 processes (no Dask), which
shows what two processes give on this machine at all.

The issue's figures: 16 runs of Case D, 2,000 s each, dt 0.01 s (about 22 s a run at the
core's speed, so about 10 minutes for the whole benchmark on 2 free cores; on a shared
machine use a larger --dt with --control sampled and say so). Prints its figures with
the 1-minute load. The machine is shared: the 2-worker ratio
is bounded by the cores other processes leave free (compare within one run).

Overhead per run = (sweep wall time x workers / runs − direct run_case wall time) /
direct wall time, the sweep's wall time including the cluster's start-up; the figure
"in-task" compares the runs' own wall_time_s instead (what Dask adds around the call
excluded).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from esail_ros.batch import run_case
from esail_ros.sweep.engine import run_sweep
from esail_ros.sweep.spec import build_runs, parse_until


def _direct_run(case_args: tuple[float, float, str | None, dict]) -> float:
    """One direct run_case in a pool process (the peer without Dask); its loop's wall s."""
    duration, dt, control, point = case_args
    res = run_case("D", duration_s=duration, dt_s=dt, control=control, progress=False,
                   out_path=os.path.join(tempfile.mkdtemp(), "p.npz"), **point)
    return res.summary["wall_time_s"]


def _pool_throughput(n: int, args: argparse.Namespace, points: list[dict]) -> float:
    """Runs per second of the same runs on a plain process pool of n processes (warmed
    up first): what n processes give on this machine without Dask."""
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_direct_run, [(1.0, args.dt, args.control, {})] * n))  # warm up
        t0 = time.perf_counter()
        list(pool.map(_direct_run, [(args.duration, args.dt, args.control, p)
                                    for p in points]))
        return len(points) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=2000.0, help="sim time per run, s")
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--control", default=None, help="continuous|sampled (default the case's)")
    ap.add_argument("--workers", default="1,2", help="worker counts to compare")
    ap.add_argument("--no-pool", action="store_true",
                    help="skip the peer: the same runs on a plain process pool")
    args = ap.parse_args()
    # distinct thrusts so every run has its own id (and nothing is skipped)
    points = [{"thrust_n": 0.005 + 1e-5 * k} for k in range(args.runs)]
    runs = build_runs("D", points, parse_until(f"time={args.duration:g}"), dt_s=args.dt,
                      control=args.control)

    run_case("D", duration_s=1.0, dt_s=args.dt, control=args.control,
             progress=False)  # compile / load cache
    direct, direct_loop = [], []
    for k in range(2):
        t0 = time.perf_counter()
        res = run_case("D", duration_s=args.duration, dt_s=args.dt, control=args.control,
                       progress=False, out_path=os.path.join(tempfile.mkdtemp(), f"d{k}.npz"),
                       **points[k])
        direct.append(time.perf_counter() - t0)
        direct_loop.append(res.summary["wall_time_s"])
    direct_s = statistics.mean(direct)
    loop_s = statistics.mean(direct_loop)
    print(f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.1f}; Case D, "
          f"{args.duration:g} s at dt {args.dt:g} s ({args.control or 'case'} control) per "
          f"run, {args.runs} runs")
    print(f"direct run_case (with NPZ/JSON): {direct_s:.2f} s per run ({direct})")
    throughput = {}
    for n in (int(w) for w in args.workers.split(",")):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            result = run_sweep(runs, out, {"case": "D"}, n_workers=n, progress=False)
            wall = time.perf_counter() - t0
        assert result.ran == args.runs and not result.failed, result.failed
        in_task = statistics.mean(r["wall_time_s"] for r in result.rows)
        throughput[n] = args.runs / wall
        print(f"{n} worker(s): {wall:.1f} s (load {os.getloadavg()[0]:.1f}), "
              f"{throughput[n] * 3600:.0f} runs/h, "
              f"overhead per run {100 * (wall * n / args.runs - direct_s) / direct_s:+.1f} % "
              f"(stepping loop in the task {in_task:.2f} s vs {loop_s:.2f} s direct: "
              f"{100 * (in_task - loop_s) / loop_s:+.1f} %)")
    if 1 in throughput and 2 in throughput:
        print(f"2 workers / 1 worker throughput: {throughput[2] / throughput[1]:.2f}x "
              "(target >= 1.8x)")
        if not args.no_pool:
            # the machine's own ceiling: the same runs on 1 and 2 plain processes
            pool = {n: _pool_throughput(n, args, points) for n in (1, 2)}
            print(f"peer, a plain process pool: 1 process {pool[1] * 3600:.0f} runs/h, "
                  f"2 processes {pool[2] * 3600:.0f} runs/h, 2 / 1: "
                  f"{pool[2] / pool[1]:.2f}x (load {os.getloadavg()[0]:.1f}); Dask 2 "
                  f"workers / pool 2 processes: {throughput[2] / pool[2]:.2f}")


if __name__ == "__main__":
    main()
