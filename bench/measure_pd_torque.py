"""The largest sampled-PD torque over the ten cases, which sets the simulator's default
``max_torque_nm`` (esail_ros.command_check.DEFAULT_MAX_TORQUE_NM: ten times it).

    python bench/measure_pd_torque.py [--duration S] [--dt S] [--cases ABCDEFGHIJ]

Runs each case in batch with ``--control sampled`` (the law the controller node runs)
and prints the largest Euclidean norm of the control torque, per case and overall.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from esail_ros.batch import run_case


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time per case, s (default: the case's end time)")
    ap.add_argument("--dt", type=float, default=None, help="step, s (default: the case's)")
    ap.add_argument("--cases", default="ABCDEFGHIJ")
    args = ap.parse_args()
    overall = 0.0
    for case in args.cases:
        t0 = time.perf_counter()
        r = run_case(case, duration_s=args.duration, dt_s=args.dt, control="sampled",
                     progress=False)
        torque = np.asarray(r["control_torque"], dtype=float)
        norm = np.linalg.norm(torque, axis=1)
        k = int(np.argmax(norm))
        peak = float(norm[k])
        overall = max(overall, peak)
        print(f"case {case}: max |torque| {peak:.4g} N m at t = {float(r['t'][k]):.3g} s "
              f"(stop {r.summary['stop_reason']} at {r.summary['stop_time_s']:.4g} s; "
              f"{time.perf_counter() - t0:.0f} s wall)", flush=True)
    print(f"all cases: max |torque| {overall:.4g} N m; 10x = {10 * overall:.4g} N m")


if __name__ == "__main__":
    main()
