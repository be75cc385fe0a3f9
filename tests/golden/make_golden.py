"""Write the golden results of the ten cases A–J (and Case E at the paper's step) from
the code as it is, for tests/model/test_golden.py to hold a restructuring to.

    PYTHONPATH=<tree to freeze> python tests/golden/make_golden.py [--out tests/golden]

Every run is a plain `run_case`, output every 1 s and node snapshots every 50 s (output
sampling does not change the physics; it keeps the files small). G, I and J run at
dt 0.002 s: at 0.01 s Newton finds spurious non-physical roots in them (issue #13).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from esail_ros.batch import run_case

OUTPUT_INTERVAL_S = 1.0
SNAPSHOT_INTERVAL_S = 50.0

#: name -> (case, dt_s, duration_s, control or None for the case's own)
GOLDEN_RUNS = {
    "A": ("A", 0.01, 750.0, None),
    "B": ("B", 0.01, 750.0, None),
    "C": ("C", 0.01, 750.0, None),
    "D": ("D", 0.01, 750.0, None),
    "E": ("E", 0.01, 750.0, None),
    "F": ("F", 0.01, 750.0, None),
    "G": ("G", 0.002, 750.0, None),
    "H": ("H", 0.01, 750.0, None),
    "I": ("I", 0.002, 750.0, None),
    "J": ("J", 0.002, 750.0, None),
    "E_paper_dt": ("E", 0.0005, 60.0, None),
    "E_sampled": ("E", 0.01, 750.0, "sampled"),
}

#: summary entries that measure the machine, not the run
WALL_CLOCK_KEYS = ("wall_time_s", "real_time_factor", "steps_per_second")


def run_golden(name: str):
    """Run golden case `name`; return (arrays, summary without wall-clock entries)."""
    case, dt_s, duration_s, control = GOLDEN_RUNS[name]
    result = run_case(case, duration_s=duration_s, dt_s=dt_s, control=control,
                      progress=False, output_interval_s=OUTPUT_INTERVAL_S,
                      snapshot_interval_s=SNAPSHOT_INTERVAL_S)
    summary = {k: v for k, v in result.summary.items() if k not in WALL_CLOCK_KEYS}
    return result.arrays, summary, result.summary["wall_time_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent)
    ap.add_argument("names", nargs="*", default=list(GOLDEN_RUNS))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.names:
        t0 = time.perf_counter()
        arrays, summary, wall = run_golden(name)
        np.savez_compressed(args.out / f"golden_{name}.npz", **arrays)
        (args.out / f"golden_{name}.json").write_text(json.dumps(summary, indent=1) + "\n")
        print(f"{name}: {summary['stop_reason']} at {summary['stop_time_s']:.2f} s, "
              f"{summary['steps']} steps, run {wall:.1f} s, total "
              f"{time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
