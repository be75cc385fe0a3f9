"""Run the ten cases A–J of the paper in batch (in parallel) and print the table of
issue 2: stop reason and time, deployed length, in-plane libration of tether 1 at 110,
130 and 160 m, tension range, Newton iterations, constraint violation, speed.

    python bench/cases_table.py [--cases ABCDEFGHIJ] [--jobs N] [--out results/]
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from esail_ros.batch import run_case


def _one(case: str, out_dir: str) -> dict:
    result = run_case(case, out_path=Path(out_dir) / f"case_{case}.npz", progress=False)
    return result.summary


def _fmt(v) -> str:
    return "n/r" if v is None else f"{v:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", default="ABCDEFGHIJ")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    cases = list(args.cases.upper())
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        summaries = list(pool.map(_one, cases, [args.out] * len(cases)))
    print("| case | stop | at (s) | deployed (m) | α₁ @110 m (°) | α₁ @130 m (°) | α₁ @160 m (°) "
          "| tension hub (N) | Newton max | C1 max (m) | RTF |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for s in summaries:
        lib = s["libration_in_plane_tether1_deg_at_m"]
        dep = s["final_deployed_length_m"]
        print(f"| {s['case']} | {s['stop_reason']} | {s['stop_time_s']:.1f} | "
              f"{min(dep):.1f}–{max(dep):.1f} | {_fmt(lib['110'])} | {_fmt(lib['130'])} | "
              f"{_fmt(lib['160'])} | {s['tension_hub_min_n']:.2e}–{s['tension_hub_max_n']:.2e} | "
              f"{s['newton_iterations_max']} | {s['constraint_violation_max_m']:.1e} | "
              f"{s['real_time_factor']:.1f} |")


if __name__ == "__main__":
    main()
