"""The guards against non-physical roots (issue #13 item 3, docs/model.md §18): every
case adaptive (its own settings) and at fixed dt 0.01 s, 750 s or to its wrap, with the
guards on, counting the steps each guard rejected and the largest value guards (b) and
(c) saw in accepted steps; the reproduction of Cases G and I's non-physical roots
(strain guard off) with and without the predictor–corrector guard; and the cost of the
guards (Case E, 100 s adaptive, CPU time with and without them in one process; the
energy guard on a conservative Case E).

    python bench/bench_guards.py counts [--cases ABCDEFGHIJ] [--modes adaptive,fixed]
                                        [--set name=value ...] [--out rows.jsonl]
    python bench/bench_guards.py cost [--duration 100] [--repeat 5]
    python bench/bench_guards.py pieces [--duration 100] [--conservative]

`--set predictor_distance_max=1e300` records the distances without rejecting a step
(the bound out of reach). Rows are JSON, one a line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

COUNT_FIELDS = ("rejected_newton", "rejected_error", "rejected_strain",
                "rejected_predictor", "rejected_energy", "steps_rejected")


def _params(case: str, mode: str, duration_s: float, overrides: dict):
    params = load_parameter_file(case)
    if mode == "fixed":
        params = params.replace(dt_s=0.01)  # a step given: step_control fixed
    return params.replace(end_time_s=duration_s, **overrides)


def run(case: str, mode: str, duration_s: float = 750.0, **overrides) -> dict:
    """One run to its end or wrap; statistics and the largest tension (sampled at every
    control period)."""
    sim = Simulation(_params(case, mode, duration_s, overrides))
    cpu0 = time.process_time()
    tension_max = 0.0
    while not sim.finished:
        sim.advance_periods(1)
        out = sim.tether_outputs()
        tension_max = max(tension_max, float(np.max(out.tension_hub_n)),
                          float(np.max(out.tension_remote_unit_n)))
    cpu = time.process_time() - cpu0
    st = sim.stats[0]
    row = {"case": case, "mode": mode, "overrides": overrides,
           "stop_reason": sim.stop_reason, "stop_time_s": round(sim.t_s, 4),
           "stop_detail": sim.stop_detail, "steps": int(st["steps"]),
           "halvings": sim.halvings, "tension_max_n": tension_max, "cpu_s": round(cpu, 2),
           "predictor_distance_max": float(st["predictor_distance_max"]),
           "energy_change_max": float(st["energy_change_max"])}
    row.update({name: int(st[name]) for name in COUNT_FIELDS})
    return row


def _value(text: str):
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        return float(text)


def counts(args) -> None:
    overrides = dict(kv.split("=", 1) for kv in args.set)
    overrides = {k: _value(v) for k, v in overrides.items()}
    out = open(args.out, "a") if args.out else None  # noqa: SIM115
    for case in args.cases:
        for mode in args.modes.split(","):
            row = run(case, mode, args.duration, **overrides)
            line = json.dumps(row)
            print(line, flush=True)
            if out is not None:
                out.write(line + "\n")
                out.flush()


#: the cost variants: Case E (guards (a) and (b); (c) does not apply) and a
#: conservative Case E (no Sun, control, thrust or reeling: (c) applies)
CONSERVATIVE = dict(sun_gravity=False, control="off", thrust_n=0.0, deploy_speed_m_s=0.0)
COST_VARIANTS = {
    "E, no guards": dict(step_guards=False),
    "E, strain guard only": dict(predictor_distance_max=0.0),
    "E, all guards (default)": {},
    "conservative E, no guards": dict(step_guards=False, **CONSERVATIVE),
    "conservative E, strain + predictor": dict(energy_jump_max=0.0, **CONSERVATIVE),
    "conservative E, all guards (default)": dict(CONSERVATIVE),
}


def cost(args) -> None:
    """CPU time of Case E adaptive (and a conservative Case E) with the guards on and
    off, the variants taking turns in one process (the compiled code loaded once), the
    best of `repeat` each."""
    times = {name: [] for name in COST_VARIANTS}
    steps = {}
    for changes in COST_VARIANTS.values():  # load the compiled code of every variant
        Simulation(load_parameter_file("E").replace(end_time_s=0.05, **changes)
                   ).advance_periods(5)
    for _ in range(args.repeat):
        for name, changes in COST_VARIANTS.items():
            sim = Simulation(load_parameter_file("E").replace(end_time_s=args.duration,
                                                              **changes))
            cpu0 = time.process_time()
            while not sim.finished:
                sim.advance_periods(10_000)
            times[name].append(time.process_time() - cpu0)
            steps[name] = int(sim.stats[0]["steps"])
    for name in COST_VARIANTS:
        base = "E, no guards" if name.startswith("E") else "conservative E, no guards"
        best, ref = min(times[name]), min(times[base])
        print(json.dumps({"variant": name, "steps": steps[name], "cpu_s": times[name],
                          "best_s": best, "per_step_us": 1e6 * (best - ref) / steps[name],
                          "relative": best / ref - 1.0}))


def pieces(args) -> None:
    """Each guard's compiled work alone, called as the step calls it, on Case E's state
    after `duration` s (adaptive; the state and stage values of its last step): ns per
    call, the best of five means of many calls."""
    from numba import njit

    from esail_ros.integrator.gauss import (
        _energy_before,
        _guard_failure,
        _predictor_distance,
        _save_state,
        _strain_jump_exceeded,
        kernel_state,
        new_stats,
    )
    from esail_ros.model.kernels import Controls, system_energy_j

    params = load_parameter_file("E").replace(end_time_s=args.duration, **args.changes)
    sim = Simulation(params)
    while not sim.finished:
        sim.advance_periods(10_000)
    st, work, setup = kernel_state(sim.state), sim._work, sim.setup
    controls = Controls(sim.last_thrust_n, sim.last_torque_body_nm)
    stats = new_stats()
    work.Ua_pred[:] = st.Ua
    _save_state(st.x, st.v, st.p, st.hub, work.x_save, work.v_save, work.p_save,
                work.hub_save)

    @njit
    def loop(which, n, setup, st, work, controls, stats, dt):
        sc = setup.step_control
        acc = 0.0
        for _ in range(n):
            if which == 0:
                _save_state(st.x, st.v, st.p, st.hub, work.x_save, work.v_save,
                            work.p_save, work.hub_save)
            elif which == 1:
                acc += _strain_jump_exceeded(work.x_save, work.p_save, st.x, st.p,
                                             st.node_start, st.node_count, 1e-3)
            elif which == 2:
                work.Ua_pred[:] = st.Ua
            elif which == 3:
                acc += _predictor_distance(setup.tableau.A2, st.Ua, work.Ua_pred,
                                           work.p_save, st.node_start, st.node_count,
                                           sc.atol_m, sc.rtol, dt)
            elif which == 4:
                acc += _guard_failure(sc, setup.tableau.A2, setup.model, st, work.x_save,
                                      work.p_save, work.Ua_pred, dt, -1.0, stats, -1.0)
            elif which == 5:
                acc += _energy_before(sc, setup.model, st, controls)
            elif which == 6:
                acc += system_energy_j(setup.model, st.hub, st.x, st.v, st.p, st.pdot,
                                       st.node_start, st.node_count, st.p1_initial)
            else:
                acc += 1.0  # the loop itself
        return acc

    n = 200_000
    names = ("save the state", "(a) strain jump", "(b) copy the predictor",
             "(b) predictor distance", "(a) + (b): _guard_failure",
             "(c) _energy_before", "(c) the energy", "nothing (the loop)")
    for which, name in enumerate(names):
        loop(which, 10, setup, st, work, controls, stats, 0.01)
        best = min(_timed(loop, which, n, setup, st, work, controls, stats)
                   for _ in range(5))
        print(json.dumps({"piece": name, "nodes": int(st.x.shape[0]),
                          "conservative": bool(setup.step_control.conservative),
                          "ns_per_call": 1e9 * best / n}))


def _timed(loop, which, n, setup, st, work, controls, stats) -> float:
    t0 = time.perf_counter()
    loop(which, n, setup, st, work, controls, stats, 0.01)
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    c = sub.add_parser("counts")
    c.add_argument("--cases", default="ABCDEFGHIJ")
    c.add_argument("--modes", default="adaptive,fixed")
    c.add_argument("--duration", type=float, default=750.0)
    c.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    c.add_argument("--out")
    k = sub.add_parser("cost")
    k.add_argument("--duration", type=float, default=100.0)
    k.add_argument("--repeat", type=int, default=5)
    q = sub.add_parser("pieces")
    q.add_argument("--duration", type=float, default=100.0)
    q.add_argument("--conservative", action="store_true")
    args = ap.parse_args(argv)
    if args.what == "pieces":
        args.changes = CONSERVATIVE if args.conservative else {}
    {"counts": counts, "cost": cost, "pieces": pieces}[args.what](args)


if __name__ == "__main__":
    main(sys.argv[1:])
