"""Step-size and tolerance study (issue #13): every case at fixed dt 0.0005, 0.002,
0.005 and 0.01 s and adaptive at three tolerances, with CPU times; the work–precision
plot of Cases E and J (error against CPU time, fixed against adaptive) and their
adaptive step-size history.

    python bench/bench_step_control.py [--cases ABCDEFGHIJ] [--duration S] [--jobs N]
                                       [--out results/step_control]

The reference of each case is its run at the paper's step, 0.0005 s. Errors: tether 1's
in-plane libration at the end (deg), the largest tension (relative), and the stop time
(s) for a run that wraps. Each run is timed in its own process (CPU time,
time.process_time), so compare ratios of one run of this script.

Equal accuracy (the issue's benchmark): for the cases of --fine (default J) a run at
half the paper's step, 0.00025 s fixed, is the fine reference; "Δlib fine" is each
run's libration error against it, so that the paper's step has an error of its own, and
an adaptive run is "at equal accuracy" when its Δlib fine is no larger than the paper
step's. The summary names, for E and J, the cheapest such adaptive run and its ratio.
The --fine cases also run fixed steps of 1/3000 and 0.0004 s; the summary then gives
the cost of a fixed step at the default adaptive run's own error: between the costliest
fixed run less accurate than it and the cheapest one at least as accurate, and
interpolated log-log between the two.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

FIXED_DTS_S = (0.0005, 0.002, 0.005, 0.01)
TOLERANCES = (1e-5, 1e-6, 1e-7)  # rtol; atol_m = rtol x 1 m
REFERENCE = "fixed 0.0005"
FINE_DT_S = 0.00025  # the fine reference of the cases of --fine
FINE = f"fixed {FINE_DT_S:g}"
#: the cases of --fine also run these fixed steps, between the fine reference and the
#: paper step (each divides the 0.01-s control period): the fixed-step work–precision
#: curve where the adaptive run's error lies, for the cost of a fixed step at equal error
FINE_BRACKET_DTS_S = (0.01 / 30, 0.0004)
DEFAULT_ADAPTIVE = "adaptive 1e-06"


def _label(kind: str, value: float) -> str:
    return f"fixed {value:g}" if kind == "fixed" else f"adaptive {value:g}"


def _run(case: str, kind: str, value: float, duration_s: float | None) -> dict:
    from esail_ros.batch import run_case

    kw = (dict(dt_s=value) if kind == "fixed"
          else dict(step_control="adaptive", rtol=value, atol_m=value, dt_max_s=0.01))
    run_case(case, duration_s=0.02, progress=False, **kw)  # load the compiled code
    cpu0 = time.process_time()
    result = run_case(case, duration_s=duration_s, progress=False, **kw)
    cpu = time.process_time() - cpu0
    s, a = result.summary, result.arrays
    return {
        "case": case, "config": _label(kind, value), "kind": kind, "value": value,
        "cpu_s": cpu, "stop_reason": s["stop_reason"], "stop_time_s": s["stop_time_s"],
        "steps": s["steps"], "rejected": s.get("steps_rejected", 0),
        "halvings": s["step_halvings"], "events": s.get("events_located", 0),
        "newton_mean": s["newton_iterations_mean"],
        "jacobians": s["jacobian_evaluations"],
        "libration_end_deg": float(np.degrees(a["libration_in_plane"][-1, 0])),
        "libration_max_deg": s["max_abs_libration_in_plane_deg"],
        "tension_max_n": max(s["tension_hub_max_n"], s["tension_remote_unit_max_n"]),
    }


def _history(case: str, duration_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(t, smallest step of each control period) of the adaptive run at the default
    tolerance."""
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    params = load_parameter_file(case).replace(step_control="adaptive", dt_max_s=0.01)
    if duration_s:
        params = params.replace(end_time_s=duration_s)
    sim = Simulation(params)
    t, h = [], []
    while not sim.finished:
        sim.advance()
        t.append(sim.t_s)
        h.append(float(sim._period_stats[0]["dt_smallest_s"]))
    return np.array(t), np.array(h)


def _errors(rows: list[dict]) -> None:
    ref = {r["case"]: r for r in rows if r["config"] == REFERENCE}
    for r in rows:
        g = ref.get(r["case"])
        if g is None:
            continue
        r["err_libration_deg"] = abs(r["libration_end_deg"] - g["libration_end_deg"])
        r["err_tension_rel"] = abs(r["tension_max_n"] - g["tension_max_n"]) / g["tension_max_n"]
        r["err_stop_time_s"] = abs(r["stop_time_s"] - g["stop_time_s"])
        r["speedup"] = g["cpu_s"] / r["cpu_s"]
    fine = {r["case"]: r for r in rows if r["config"] == FINE}
    for r in rows:
        f = fine.get(r["case"])
        if f is not None:
            r["err_fine_libration_deg"] = abs(r["libration_end_deg"] - f["libration_end_deg"])


def _table(rows: list[dict]) -> str:
    head = ("| case | run | stop | t stop (s) | lib. end (deg) | max tension (N) | steps "
            "| CPU (s) | ×paper | Δlib (deg) | Δtension | Δt stop (s) | Δlib fine (deg) "
            "| events |")
    lines = [head, "|" + "---|" * 14]
    for r in rows:
        fine = r.get("err_fine_libration_deg")
        lines.append(
            f"| {r['case']} | {r['config']} | {r['stop_reason']} | {r['stop_time_s']:.2f} "
            f"| {r['libration_end_deg']:.4f} | {r['tension_max_n']:.4g} | {r['steps']} "
            f"| {r['cpu_s']:.1f} | {r.get('speedup', float('nan')):.1f} "
            f"| {r.get('err_libration_deg', float('nan')):.2e} "
            f"| {r.get('err_tension_rel', float('nan')):.1e} "
            f"| {r.get('err_stop_time_s', float('nan')):.2f} "
            f"| {'' if fine is None else f'{fine:.2e}'} "
            f"| {r['events'] if r['kind'] == 'adaptive' else ''} |")
    return "\n".join(lines)


def _equal_accuracy(rows: list[dict], case: str) -> str | None:
    """The cheapest adaptive run of `case` whose libration error against the fine
    reference is no larger than the paper step's, and its CPU ratio to the paper step."""
    ref = next((r for r in rows if r["case"] == case and r["config"] == REFERENCE), None)
    if ref is None or "err_fine_libration_deg" not in ref:
        return None
    ok = [r for r in rows if r["case"] == case and r["kind"] == "adaptive"
          and r["err_fine_libration_deg"] <= ref["err_fine_libration_deg"]]
    if not ok:
        return (f"Case {case}: no adaptive run within the paper step's error "
                f"{ref['err_fine_libration_deg']:.2e} deg against {FINE}")
    best = min(ok, key=lambda r: r["cpu_s"])
    return (f"Case {case}: at equal accuracy (libration error against {FINE} "
            f"{best['err_fine_libration_deg']:.2e} <= paper step's "
            f"{ref['err_fine_libration_deg']:.2e} deg): {best['config']} "
            f"{best['cpu_s']:.1f} s CPU against {ref['cpu_s']:.1f} s, "
            f"{ref['cpu_s'] / best['cpu_s']:.1f}x")


def _equal_error(rows: list[dict], case: str) -> str | None:
    """The CPU time a fixed step of `case` needs for the default adaptive run's libration
    error against the fine reference: bracketed by the costliest fixed run with a larger
    error and the cheapest with an error no larger, interpolated log-log between them."""
    ada = next((r for r in rows if r["case"] == case and r["config"] == DEFAULT_ADAPTIVE),
               None)
    if ada is None or "err_fine_libration_deg" not in ada:
        return None
    err = ada["err_fine_libration_deg"]
    fixed = [r for r in rows if r["case"] == case and r["kind"] == "fixed"
             and r["config"] != FINE and "err_fine_libration_deg" in r]
    worse = [r for r in fixed if r["err_fine_libration_deg"] > err]
    better = [r for r in fixed if r["err_fine_libration_deg"] <= err]
    if not worse or not better:
        return None
    lo = max(worse, key=lambda r: r["cpu_s"])
    hi = min(better, key=lambda r: r["cpu_s"])
    e_lo, e_hi = lo["err_fine_libration_deg"], max(hi["err_fine_libration_deg"], 1e-15)
    share = np.log(err / e_lo) / np.log(e_hi / e_lo) if e_hi != e_lo else 1.0
    cpu = lo["cpu_s"] * (hi["cpu_s"] / lo["cpu_s"]) ** float(np.clip(share, 0.0, 1.0))
    a = ada["cpu_s"]
    return (f"Case {case}: a fixed step at {DEFAULT_ADAPTIVE}'s error {err:.2e} deg "
            f"(against {FINE}) costs {lo['cpu_s'] / a:.1f}x to {hi['cpu_s'] / a:.1f}x its "
            f"CPU ({lo['config']}: {e_lo:.2e} deg, {lo['cpu_s']:.1f} s; {hi['config']}: "
            f"{hi['err_fine_libration_deg']:.2e} deg, {hi['cpu_s']:.1f} s), "
            f"{cpu / a:.1f}x interpolated log-log")


def _tick_label(value: float, _pos: int) -> str:
    return f"{value:g}"


def _minor_tick_label(value: float, _pos: int) -> str:
    mantissa = value / 10.0 ** np.floor(np.log10(value))
    return f"{value:g}" if round(mantissa) in (2, 3, 5) else ""


def _plots(rows: list[dict], histories: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    cases = [c for c in ("E", "J") if any(r["case"] == c for r in rows)]
    if cases:
        fig, axes = plt.subplots(1, len(cases), figsize=(5.5 * len(cases), 4.2), squeeze=False)
        for ax, case in zip(axes[0], cases, strict=True):
            # against the fine reference where there is one (the paper step then has an
            # error of its own), else against the paper step
            fine = any(r["case"] == case and r["config"] == FINE for r in rows)
            key, against = (("err_fine_libration_deg", FINE) if fine
                            else ("err_libration_deg", REFERENCE))
            for kind, style in (("fixed", "o-"), ("adaptive", "s-")):
                pts = sorted((r["cpu_s"], max(r.get(key, np.nan), 1e-12),
                              r["config"]) for r in rows
                             if r["case"] == case and r["kind"] == kind
                             and r["config"] != against)
                if pts:
                    ax.loglog([p[0] for p in pts], [p[1] for p in pts], style, label=kind)
                    for x, y, label in pts:
                        ax.annotate(label.split()[1], (x, y), fontsize=7,
                                    textcoords="offset points", xytext=(3, 3))
            ax.set_title(f"Case {case}: work–precision")
            ax.set_xlabel("CPU time (s)")
            ax.set_ylabel(f"|tether-1 libration at the end − {against} s| (deg)")
            ax.grid(True, which="both", alpha=0.3)
            # plain numbers; of the minor ticks 2, 3 and 5 only (sci notation overlapped)
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_tick_label))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(_minor_tick_label))
            ax.legend()
        fig.tight_layout()
        fig.savefig(out / "work_precision.png", dpi=110)
        plt.close(fig)
    if histories:
        fig, axes = plt.subplots(len(histories), 1, figsize=(9, 2.6 * len(histories)),
                                 squeeze=False, sharex=True)
        for ax, (case, (t, h)) in zip(axes[:, 0], histories.items(), strict=True):
            ax.semilogy(t, h, lw=0.7)
            ax.set_ylabel("smallest step\nof the period (s)")
            ax.set_title(f"Case {case}, adaptive, rtol 1e-6")
            ax.grid(True, which="both", alpha=0.3)
        axes[-1, 0].set_xlabel("t (s)")
        fig.tight_layout()
        fig.savefig(out / "step_history.png", dpi=110)
        plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="ABCDEFGHIJ")
    ap.add_argument("--duration", type=float, default=None, help="sim time, s (the cases')")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default="results/step_control")
    ap.add_argument("--fine", default="J",
                    help=f"cases that get the fine reference run ({FINE}); '' none")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, "fixed", FINE_DT_S) for c in args.fine if c in args.cases]
    jobs += [(c, "fixed", dt) for c in args.fine if c in args.cases
             for dt in FINE_BRACKET_DTS_S]
    jobs += [(c, "fixed", dt) for c in args.cases for dt in FIXED_DTS_S]
    jobs += [(c, "adaptive", tol) for c in args.cases for tol in TOLERANCES]
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(_run, c, k, v, args.duration) for c, k, v in jobs]
        hist = {c: pool.submit(_history, c, args.duration) for c in "EJ" if c in args.cases}
        for f in futures:
            rows.append(f.result())
            r = rows[-1]
            print(f"{r['case']} {r['config']:16s} {r['stop_reason']:9s} "
                  f"{r['stop_time_s']:8.2f} s  CPU {r['cpu_s']:7.1f} s", flush=True)
        histories = {c: f.result() for c, f in hist.items()}
    _errors(rows)
    table = _table(rows)
    print(table)
    (out / "study.md").write_text(table + "\n")
    with open(out / "study.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=sorted({k for r in rows for k in r}))
        w.writeheader()
        w.writerows(rows)
    _plots(rows, histories, out)
    for case in "EJ":
        ref = next((r for r in rows if r["case"] == case and r["config"] == REFERENCE), None)
        ada = next((r for r in rows if r["case"] == case and r["config"] == DEFAULT_ADAPTIVE),
                   None)
        if ref and ada:
            print(f"Case {case}: adaptive (rtol 1e-6) {ada['cpu_s']:.1f} s CPU against "
                  f"fixed 0.0005 s {ref['cpu_s']:.1f} s: {ref['cpu_s'] / ada['cpu_s']:.1f}x, "
                  f"libration error {ada['err_libration_deg']:.2e} deg")
        for line in (_equal_accuracy(rows, case), _equal_error(rows, case)):
            if line:
                print(line)
    print(f"written: {out}/study.md, study.csv, work_precision.png, step_history.png")


if __name__ == "__main__":
    main()
