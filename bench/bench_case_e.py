"""Benchmark of the physics core (issue 2): Case E at the paper's Δt, and a step-size
study of the in-plane libration of tether 1 at 110, 130 and 160 m deployed.

    python bench/bench_case_e.py [--duration S] [--jobs N] [--skip-study]

Prints its figures; the machine is noisy, so compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from esail_ros.batch import LIBRATION_REPORT_LENGTHS_M, libration_at_lengths, run_case

STUDY_DTS_S = (0.0005, 0.001, 0.002, 0.005, 0.01)


def _run(dt_s: float, duration_s: float) -> dict:
    result = run_case("E", duration_s=duration_s, dt_s=dt_s, progress=False)
    lib = libration_at_lengths(result["deployed_length"][:, 0], result["libration_in_plane"][:, 0])
    s = result.summary
    return {"dt_s": dt_s, "libration_deg": lib, "wall_s": s["wall_time_s"],
            "rtf": s["real_time_factor"], "steps": s["steps"],
            "steps_per_s": s["steps_per_second"], "iter_mean": s["newton_iterations_mean"],
            "iter_max": s["newton_iterations_max"], "stop": s["stop_reason"],
            "stop_time_s": s["stop_time_s"], "jac": s["jacobian_evaluations"],
            "residual_max": s["residual_max"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=750.0, help="sim time, s")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--skip-study", action="store_true")
    args = ap.parse_args()
    run_case("E", duration_s=0.05, progress=False)  # compile (numba cache) outside the timing
    print(f"Case E, {args.duration:g} s at dt = 0.0005 s (2-stage Gauss-Legendre), 1 process")
    t0 = time.perf_counter()
    r = _run(0.0005, args.duration)
    print(f"  wall time            {time.perf_counter() - t0:8.1f} s")
    print(f"  real-time factor     {r['rtf']:8.2f}")
    print(f"  steps per second     {r['steps_per_s']:8.0f}  ({r['steps']} steps)")
    print(f"  Newton iterations    mean {r['iter_mean']:.3f}, max {r['iter_max']}")
    print(f"  Jacobian evaluations {r['jac']} ({r['jac'] / r['steps']:.3f} per step)")
    print(f"  max final residual   {r['residual_max']:.2e}")
    print(f"  stop                 {r['stop']} at {r['stop_time_s']:.1f} s")
    if args.skip_study:
        return
    print(f"\nStep-size study, in-plane libration of tether 1 (deg), {args.jobs} processes")
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(_run, STUDY_DTS_S[1:], [args.duration] * (len(STUDY_DTS_S) - 1)))
    rows.insert(0, r)
    ref = np.array([np.nan if v is None else v for v in r["libration_deg"]])
    head = "".join(f"{f'at {L:g} m':>12}" for L in LIBRATION_REPORT_LENGTHS_M)
    print(f"{'dt (s)':>8}{head}{'max |diff| vs 0.0005':>22}{'RTF':>8}{'iter max':>9}  stop")
    for row in rows:
        lib = np.array([np.nan if v is None else v for v in row["libration_deg"]])
        diff = np.nanmax(np.abs(lib - ref)) if np.any(np.isfinite(lib)) else np.nan
        cells = "".join(f"{v:12.5f}" for v in lib)
        print(f"{row['dt_s']:8.4f}{cells}{diff:22.2e}{row['rtf']:8.2f}{row['iter_max']:9d}  "
              f"{row['stop']} {row['stop_time_s']:.0f} s")


if __name__ == "__main__":
    main()
