"""The paper step (fixed 0.0005 s) and adaptive steps (rtol 1e-6, dt_max 0.01 s) of one
case in one process, advanced alternately in 5-s chunks of simulated time, so that both
see the same machine: CPU time of each (time.process_time) and their ratio
(docs/step_control.md).

    python bench/bench_step_pair.py [CASE [END_S [DT,DT...]]]

DT,DT...: further fixed steps (s) advanced alongside, e.g. the steps at which a fixed run
matches the adaptive run's error (docs/step_control.md, "at equal error").
"""
import sys
import time

from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation

case = sys.argv[1] if len(sys.argv) > 1 else "E"
end_s = float(sys.argv[2]) if len(sys.argv) > 2 else 750.0
base = load_parameter_file(case)
configs = {"paper": dict(step_control="fixed", dt_s=0.0005),
           "adaptive": dict(step_control="adaptive", rtol=1e-6, atol_m=1e-6, dt_max_s=0.01)}
for dt in (sys.argv[3].split(",") if len(sys.argv) > 3 else []):
    configs[f"fixed {float(dt):g}"] = dict(step_control="fixed", dt_s=float(dt))
sims, cpu = {}, {}
for name, kw in configs.items():
    warm = Simulation(base.replace(end_time_s=0.05, **kw))  # load the compiled code
    while not warm.finished:
        warm.advance_periods(100)
    sims[name] = Simulation(base.replace(end_time_s=end_s, **kw))
    cpu[name] = 0.0
chunk = int(round(5.0 / base.control_period_s))
while not all(sim.finished for sim in sims.values()):
    for name, sim in sims.items():
        if not sim.finished:
            c0 = time.process_time()
            sim.advance_periods(chunk)
            cpu[name] += time.process_time() - c0
for name, sim in sims.items():
    steps = int(sim.stats[0]["steps"])
    print(f"{case} {name}: {cpu[name]:.2f} s CPU, {steps} steps, "
          f"{1e6 * cpu[name] / steps:.1f} us a step")
for name in configs:
    if name != "adaptive":
        print(f"{case} ratio {name} / adaptive: {cpu[name] / cpu['adaptive']:.2f}")
