"""Benchmark of the compiled core (issue #9): this checkout against a baseline checkout
of the project (e.g. the commit before the core rewrite), side by side in one run.

    python bench/bench_core.py [--baseline DIR] [--quick] [--repeat N] [--rows LIST]

For each code base, in a fresh process each (numba caches warm, compilation outside
the timing): Case E over 750 s at dt 0.01 s and at the paper's 0.0005 s (real-time factor), and
the cost per element-step with long initial tethers (100, 300 and 1000 elements in
all, dt 0.01 s, no control). CPU time of the process (time.process_time), so that
other load on the machine counts less; compare the ratios. With --repeat N each row is
measured N times, the two code bases alternating, and the median is shown (the machine's
noise between two identical code bases: ~10 % in one measurement).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

# one measurement, run in a child process with the code base on sys.path
CHILD = r"""
import json, sys, time
from esail_ros.batch import run_case
from esail_ros.model.parameters import load_parameter_file
kind, a, b = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
if kind == "case_e":
    dt, duration = a, b
    run_case("E", duration_s=0.05, dt_s=dt, progress=False)
    c = time.process_time()
    r = run_case("E", duration_s=duration, dt_s=dt, progress=False)
    cpu = time.process_time() - c
    print(json.dumps({"cpu_s": cpu, "steps": r.summary["steps"], "rtf": duration / cpu,
                      "jac": r.summary["jacobian_evaluations"]}))
else:  # elements: a = total element count, b = simulated seconds
    per_tether = int(a) // 4
    params = load_parameter_file("E").replace(
        initial_length_m=20.0 * per_tether, standard_element_length_m=20.0,
        deploy_speed_m_s=0.0, thrust_n=0.0, control="off", dt_s=0.01,
        initial_omega_deg_s=(0.0, 0.0, 0.05), desired_omega_deg_s=(0.0, 0.0, 0.05),
        output_interval_s=1.0, snapshot_interval_s=1000.0)
    run_case(params, duration_s=0.05, progress=False)
    c = time.process_time()
    r = run_case(params, duration_s=b, progress=False)
    cpu = time.process_time() - c
    elements = sum(r.summary["final_element_count"])
    steps = r.summary["steps"]
    print(json.dumps({"cpu_s": cpu, "steps": steps, "elements": elements,
                      "us_per_element_step": cpu / steps / elements * 1e6,
                      "us_per_step": cpu / steps * 1e6}))
"""


def _measure(code_dir: Path, kind: str, a: float, b: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code_dir))
    out = subprocess.run([sys.executable, "-c", CHILD, kind, str(a), str(b)], env=env,
                         capture_output=True, text=True, cwd=code_dir, check=False)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, help="a checkout of the code to compare with")
    ap.add_argument("--quick", action="store_true", help="shorter spans")
    ap.add_argument("--repeat", type=int, default=1,
                    help="measurements per row and code base, alternating (median shown)")
    ap.add_argument("--rows", default="",
                    help="comma-separated row numbers to run (1-based; default: all)")
    args = ap.parse_args()
    bases = [("this", HERE)] + ([("baseline", args.baseline.resolve())] if args.baseline
                                else [])
    span = 0.25 if args.quick else 1.0
    # Case E over the 750 s: the tethers grow from 1 to 8 elements, so a shorter
    # span measures a cheaper step (the first 20 s at dt 0.0005 s: RTF 31.5, against
    # 18.2 over 750 s, same code); the first 100 s as the quick view of the early steps
    rows = [("Case E 750 s, dt 0.01 s, RTF", "case_e", 0.01, 750.0 * span, "rtf"),
            ("Case E 750 s, dt 0.0005 s, RTF", "case_e", 0.0005, 750.0 * span, "rtf"),
            ("Case E 0-100 s, dt 0.0005 s, RTF", "case_e", 0.0005, 100.0 * span, "rtf")]
    for n in (100, 300, 1000):
        rows.append((f"{n} elements, us per element-step", "elements", n, 20.0 * span,
                     "us_per_element_step"))
    if args.rows:
        rows = [rows[int(k) - 1] for k in args.rows.split(",")]
    print(f"bench_core {time.strftime('%Y-%m-%d %H:%M')}, CPU time per process, "
          f"load {os.getloadavg()[0]:.1f}, median of {args.repeat}")
    head = "".join(f"{name:>14}" for name, _ in bases)
    print(f"{'':42}{head}{'ratio':>10}")
    for label, kind, a, b, key in rows:
        runs = [[] for _ in bases]
        for _ in range(args.repeat):
            for k, (_, code) in enumerate(bases):
                runs[k].append(_measure(code, kind, a, b).get(key, float("nan")))
        vals = [statistics.median(r) for r in runs]
        cells = "".join(f"{v:14.2f}" for v in vals)
        ratio = ""
        if len(vals) == 2 and vals[1] and vals[0]:
            better = vals[0] / vals[1] if key == "rtf" else vals[1] / vals[0]
            ratio = f"{better:9.1f}x"
        print(f"{label:42}{cells}{ratio:>10}")


if __name__ == "__main__":
    main()
