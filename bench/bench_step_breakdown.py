"""Where an adaptive (or fixed) run's CPU goes, per time window (0-100-220-340-end s):
CPU time and the STEP_STATS counts (steps, Newton iterations, Jacobian evaluations,
rejections by reason, events located), and every tether's in-plane libration every 1 s
into OUT/NAME.npz (t, lib, tmax) with the counts in OUT/NAME.json, for comparing runs
against a fine reference (docs/step_control.md, "Case J at equal accuracy").

    python bench/bench_step_breakdown.py NAME fixed DT | adaptive RTOL [END [CASE [JSON]]]

JSON: further ModelParameters overrides, e.g. '{"event_fraction_min": 0}'. OUT is
$BREAKDOWN_OUT or results/breakdown.
"""
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

name, kind, val = sys.argv[1], sys.argv[2], float(sys.argv[3])
end = float(sys.argv[4]) if len(sys.argv) > 4 else 750.0
case = sys.argv[5] if len(sys.argv) > 5 else "J"
windows = [w for w in (100.0, 220.0, 340.0, 750.0) if w < end] + [end]
base = load_parameter_file(case)
kw = (dict(step_control="fixed", dt_s=val) if kind == "fixed"
      else dict(step_control="adaptive", rtol=val, atol_m=val, dt_max_s=0.01))
if len(sys.argv) > 6:
    kw.update(json.loads(sys.argv[6]))
# warm up (compile/load)
w = Simulation(base.replace(end_time_s=0.05, **kw))
while not w.finished:
    w.advance_periods(100)
sim = Simulation(base.replace(end_time_s=end, **kw))
fields = ["steps", "newton_iterations", "jacobian_evaluations", "steps_rejected",
          "events_located", "rejected_newton", "rejected_error", "rejected_strain",
          "rejected_predictor", "rejected_energy"]


def snap():
    return {f: int(sim.stats[0][f]) for f in fields}
rows, t_out, lib, tmax = [], [], [], []
prev = snap()
c0 = time.process_time()
t_w0 = 0.0
for wend in windows:
    cw = time.process_time()
    while not sim.finished and sim.t_s < wend - 1e-9:
        sim.advance_periods(100)
        out = sim.tether_outputs()
        t_out.append(sim.t_s)
        lib.append(np.degrees(out.libration_in_plane_rad))
        tmax.append(max(float(np.max(T)) for T in out.element_tension_n))
    cur = snap()
    d = {f: cur[f] - prev[f] for f in fields}
    d["cpu_s"] = time.process_time() - cw
    d["window"] = [t_w0, wend]
    d["us_per_step"] = 1e6 * d["cpu_s"] / max(d["steps"], 1)
    d["it_per_step"] = d["newton_iterations"] / max(d["steps"], 1)
    d["jac_per_step"] = d["jacobian_evaluations"] / max(d["steps"], 1)
    rows.append(d)
    prev, t_w0 = cur, wend
    print(json.dumps(d), flush=True)
tot = snap()
tot["cpu_s"] = time.process_time() - c0
tot["stop"], tot["t"] = sim.stop_reason, sim.t_s
tot["us_per_step"] = 1e6 * tot["cpu_s"] / tot["steps"]
tot["it_per_step"] = tot["newton_iterations"] / tot["steps"]
tot["jac_per_step"] = tot["jacobian_evaluations"] / tot["steps"]
tot["lib_end"] = lib[-1].tolist()
print("TOTAL", json.dumps(tot), flush=True)
out_dir = Path(os.environ.get("BREAKDOWN_OUT", "results/breakdown"))
out_dir.mkdir(parents=True, exist_ok=True)
np.savez(out_dir / f"{name}.npz", t=np.array(t_out), lib=np.array(lib), tmax=np.array(tmax))
json.dump({"windows": rows, "total": tot}, open(out_dir / f"{name}.json", "w"))
