"""Benchmark: Case E, batch vs the ROS service in lockstep (with the recorder), same run.

    python bench/bench_ros.py [--duration 100] [--case E] [--compare-executors]
                              [--control-period S]

Prints: the batch wall time (sampled control, in-process), the ROS wall time of the
simulator's run (first tick to stop; the three nodes as separate processes on a
private domain, recorder included), their ratio (target <= 1.5 at a 0.01 s control
period and 20 Hz publishing), the lockstep wait per control tick (publish the state,
the controller answers, both commands received), the ROS cost per tick, the rate of
/esail/tethers/points (per sim second and per wall second) and the topic table
(messages, mean size) from the recording. With --compare-executors the ROS run is
repeated with rclpy's SingleThreadedExecutor in every node.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Nice value of the recorder (0, as `esail launch` runs it). A niced recorder was measured
#: to lose command messages (publisher history overwritten): keep it at 0.
RECORDER_NICE = int(os.environ.get("ESAIL_RECORDER_NICE", "0"))

STOP_RE = re.compile(r"stopped at t = ([0-9.eE+-]+) s: (\w+) after ([0-9.]+) s wall, (\d+) ticks, "
                     r"lockstep wait ([0-9.]+) us/tick")


def run_batch(case: str, duration_s: float) -> dict:
    """The batch run (sampled control, outputs sampled as `esail run` does)."""
    from esail_ros.batch import run_case
    from esail_ros.model.parameters import load_parameter_file

    params = load_parameter_file(case)
    run_case(params, duration_s=0.05, control="sampled", progress=False)  # JIT warm-up
    t0 = time.perf_counter()
    result = run_case(params, duration_s=duration_s, control="sampled", progress=False)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "stop_reason": result.summary.get("stop_reason"),
            "control_period_s": params.control_period_s}


def run_ros(case: str, duration_s: float, workdir: Path, executor: str = "events",
            rate_hz: float = 20.0, record: bool = True, extra_env: dict | None = None) -> dict:
    """The three nodes as processes; returns the simulator's own timing and the bag."""
    from esail_ros.model.parameters import resolve_parameter_file
    from esail_ros.ros_tools.launch import child_env, node_command

    params_file = str(resolve_parameter_file(case).resolve())
    env = child_env(domain_id=1 + os.getpid() % 100)
    env["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
    env.update(extra_env or {})
    bag = workdir / f"bench_{executor}.mcap"
    over = {
        "recorder": [f"output:={bag}", f"executor:={executor}"],
        "controller": [f"executor:={executor}"],
        "simulator": [f"duration_s:={duration_s}", f"wait_for_subscribers:={str(record).lower()}",
                      f"publish_rate_hz:={rate_hz}", f"executor:={executor}"],
    }
    if not record:
        del over["recorder"]
    procs: dict[str, subprocess.Popen] = {}
    logs = {n: (workdir / f"{n}_{executor}.log") for n in over}
    files = {n: p.open("w") for n, p in logs.items()}
    try:
        for name in [n for n in ("recorder", "controller", "simulator") if n in over]:
            procs[name] = subprocess.Popen(
                node_command(name, params_file, over[name]), env=env, stdout=files[name],
                stderr=subprocess.STDOUT,
                preexec_fn=((lambda: os.nice(RECORDER_NICE))
                            if name == "recorder" and RECORDER_NICE else None))
        procs["simulator"].wait(timeout=max(600.0, 50 * duration_s))
        time.sleep(1.0)
    finally:
        for name in ("simulator", "controller", "recorder"):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in files.values():
            f.close()
    text = logs["simulator"].read_text()
    m = STOP_RE.search(text)
    if m is None:
        raise RuntimeError(f"simulator did not stop cleanly:\n{text[-2000:]}")
    return {"t_s": float(m.group(1)), "stop_reason": m.group(2), "wall_s": float(m.group(3)),
            "ticks": int(m.group(4)), "wait_us": float(m.group(5)),
            "bag": bag if record else None}


def topic_table(bag: Path, wall_s: float, sim_s: float) -> list[tuple]:
    """(topic, type, messages, mean bytes, per sim s, per wall s) from the recording."""
    from mcap.reader import make_reader

    counts: dict[str, list[int]] = {}
    types: dict[str, str] = {}
    with bag.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            c = counts.setdefault(channel.topic, [0, 0])
            c[0] += 1
            c[1] += len(message.data)
            types[channel.topic] = schema.name if schema else "?"
    return [(t, types[t], n, b / n, n / sim_s, n / wall_s) for t, (n, b) in sorted(counts.items())]


def _case_with_control_period(case: str, period_s: float) -> Path:
    """A copy of the case's parameter file with another control period."""
    import yaml

    from esail_ros.model.parameters import resolve_parameter_file

    data = yaml.safe_load(resolve_parameter_file(case).read_text())
    data["/**"]["ros__parameters"]["control_period_s"] = float(period_s)
    out = Path(tempfile.mkdtemp(prefix="bench_ros_case_")) / f"case_{case}_tc{period_s:g}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="E")
    ap.add_argument("--duration", type=float, default=100.0, help="simulated time, s")
    ap.add_argument("--rate", type=float, default=20.0, help="publish_rate_hz")
    ap.add_argument("--compare-executors", action="store_true")
    ap.add_argument("--no-recorder-run", action="store_true",
                    help="also run without the recorder (to split the cost)")
    ap.add_argument("--control-period", type=float, default=None, metavar="S",
                    help="override control_period_s of the case (lockstep tick), s")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="extra environment of the nodes (e.g. FASTDDS_BUILTIN_TRANSPORTS=SHM)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.control_period is not None:
        args.case = str(_case_with_control_period(args.case, args.control_period))
        print(f"control period {args.control_period:g} s")

    batch = run_batch(args.case, args.duration)
    print(f"batch  case {args.case} {args.duration:g} s sim (sampled): {batch['wall_s']:.2f} s "
          f"wall ({batch['stop_reason']})", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmp:
        work = Path(tmp)
        extra = dict(e.split("=", 1) for e in args.env)
        runs = {"events": run_ros(args.case, args.duration, work, "events", args.rate,
                                  extra_env=extra)}
        if args.compare_executors:
            runs["single"] = run_ros(args.case, args.duration, work, "single", args.rate,
                                     extra_env=extra)
        if args.no_recorder_run:
            runs["events, no recorder"] = run_ros(args.case, args.duration, work, "events",
                                                  args.rate, record=False, extra_env=extra)
        for kind, ros in runs.items():
            ratio = ros["wall_s"] / batch["wall_s"]
            per_tick_us = 1e6 * (ros["wall_s"] - batch["wall_s"]) / max(1, ros["ticks"])
            print(f"ROS    lockstep, {kind} executor: {ros['wall_s']:.2f} s wall "
                  f"({ros['ticks']} ticks to t = {ros['t_s']:g} s, {ros['stop_reason']})")
            print(f"       ratio ROS / batch = {ratio:.3f}  (target <= 1.5)")
            print(f"       lockstep wait (state out -> both commands in): "
                  f"{ros['wait_us']:.0f} us/tick; ROS cost over batch: {per_tick_us:.0f} us/tick")
            if ros["bag"] is None:
                continue
            table = topic_table(ros["bag"], ros["wall_s"], ros["t_s"])
            for topic, _type_name, _n, size, per_sim, per_wall in table:
                if topic == "/esail/tethers/points":
                    print(f"       /esail/tethers/points: {per_sim:.2f} msg per sim s, "
                          f"{per_wall:.1f} msg per wall s, {size:.0f} B each")
            per_tick = {t: n for t, _, n, _, _, _ in table
                        if t in ("/clock", "/esail/hub/odom", "/esail/cmd/torque",
                                 "/esail/cmd/thrust")}
            lost = {t: ros["ticks"] + 1 - n for t, n in per_tick.items() if n < ros["ticks"] + 1}
            print(f"       recording of the per-tick topics: "
                  f"{'complete' if not lost else f'MISSING {lost}'}")
            if kind == "events":
                print("\n       topic                      type                                "
                      "  msgs   mean B  per sim s")
                for topic, type_name, n, size, per_sim, _ in table:
                    print(f"       {topic:<26} {type_name:<36} {n:>6} {size:>8.0f} "
                          f"{per_sim:>9.2f}")
                print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
