"""Benchmark: Case E, batch vs the ROS service in lockstep (with the recorder), same run.

    python bench/bench_ros.py [--duration 100] [--case E] [--compare-executors]
                              [--control-period S] [--compare-plain]
                              [--sim-param NAME:=VALUE] [--no-recorder-run]

Prints: the batch wall time (sampled control, in-process), the ROS wall time of the
simulator's run (first tick to stop; the three nodes as separate processes on a
private domain, recorder included), their ratio (target <= 1.5 at a 0.01 s control
period and 20 Hz publishing), the lockstep wait per control tick (publish the state,
the controller answers, both commands received), the ROS cost per tick, the rate of
/esail/tethers/points (per sim second and per wall second) and the topic table
(messages, mean size) from the recording, the CPU seconds of each node process, and
how many periods integrated ahead were adopted. With --compare-executors the ROS run
is repeated with rclpy's SingleThreadedExecutor in every node; with --compare-plain
with ``predict_commands:=false`` (no period integrated ahead).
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
                     r"lockstep wait ([0-9.]+) us/tick"
                     r"(?:, periods integrated ahead: (\d+) adopted, (\d+) redone)?")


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
            rate_hz: float = 20.0, record: bool = True, extra_env: dict | None = None,
            sim_params: list[str] | None = None, label: str = "run") -> dict:
    """The three nodes as processes; returns the simulator's own timing and the bag."""
    from esail_ros.model.parameters import resolve_parameter_file
    from esail_ros.ros_tools.domain import reserve_domain_id
    from esail_ros.ros_tools.launch import child_env, node_command

    params_file = str(resolve_parameter_file(case).resolve())
    domain = reserve_domain_id()  # a private domain for this run, released at the end
    env = child_env(domain.domain_id)
    env["ROS_DOMAIN_ID"] = str(domain.domain_id)  # whatever the shell sets
    env.update(extra_env or {})
    bag = workdir / f"bench_{label}.mcap"
    over = {
        "recorder": [f"output:={bag}", f"executor:={executor}"],
        "controller": [f"executor:={executor}"],
        "simulator": [f"duration_s:={duration_s}", f"wait_for_subscribers:={str(record).lower()}",
                      f"publish_rate_hz:={rate_hz}", f"executor:={executor}",
                      *(sim_params or [])],
    }
    if not record:
        del over["recorder"]
    procs: dict[str, subprocess.Popen] = {}
    logs = {n: (workdir / f"{n}_{label}.log") for n in over}
    files = {n: p.open("w") for n, p in logs.items()}
    try:
        for name in [n for n in ("recorder", "controller", "simulator") if n in over]:
            procs[name] = subprocess.Popen(
                node_command(name, params_file, over[name]), env=env, stdout=files[name],
                stderr=subprocess.STDOUT, pass_fds=(domain.fd,),  # they hold it too
                preexec_fn=((lambda: os.nice(RECORDER_NICE))
                            if name == "recorder" and RECORDER_NICE else None))
        cpu = {}
        while procs["simulator"].poll() is None:
            for name, p in procs.items():
                cpu[name] = _cpu_s(p.pid) or cpu.get(name, 0.0)
            time.sleep(0.05)
        time.sleep(1.0)
        for name, p in procs.items():
            cpu[name] = _cpu_s(p.pid) or cpu.get(name, 0.0)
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
        domain.release()
    text = logs["simulator"].read_text()
    m = STOP_RE.search(text)
    if m is None:
        raise RuntimeError(f"simulator did not stop cleanly:\n{text[-2000:]}")
    return {"t_s": float(m.group(1)), "stop_reason": m.group(2), "wall_s": float(m.group(3)),
            "ticks": int(m.group(4)), "wait_us": float(m.group(5)),
            "ahead_adopted": int(m.group(6) or 0), "ahead_redone": int(m.group(7) or 0),
            "bag": bag if record else None, "cpu_s": cpu}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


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
    ap.add_argument("--compare-plain", action="store_true",
                    help="also run with predict_commands:=false (no period integrated ahead)")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra simulator parameter of every ROS run (e.g. clock_rate_hz:=20)")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="extra environment of the nodes (e.g. FASTDDS_BUILTIN_TRANSPORTS=SHM)")
    args = ap.parse_args(argv)
    from esail_ros.ros_tools import loopback_env

    loopback_env(os.environ)  # as esail launch runs the nodes: DDS on loopback only
    if args.control_period is not None:
        args.case = str(_case_with_control_period(args.case, args.control_period))
        print(f"control period {args.control_period:g} s")

    batch = run_batch(args.case, args.duration)
    print(f"batch  case {args.case} {args.duration:g} s sim (sampled): {batch['wall_s']:.2f} s "
          f"wall ({batch['stop_reason']})", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmp:
        work = Path(tmp)
        extra = dict(e.split("=", 1) for e in args.env)
        common = {"extra_env": extra, "rate_hz": args.rate}
        sim = list(args.sim_param)
        runs = {"events": run_ros(args.case, args.duration, work, "events", sim_params=sim,
                                  label="events", **common)}
        if args.compare_plain:
            runs["events, plain (predict_commands false)"] = run_ros(
                args.case, args.duration, work, "events", label="plain",
                sim_params=[*sim, "predict_commands:=false"], **common)
        if args.compare_executors:
            runs["single"] = run_ros(args.case, args.duration, work, "single", sim_params=sim,
                                     label="single", **common)
        if args.no_recorder_run:
            runs["events, no recorder"] = run_ros(args.case, args.duration, work, "events",
                                                  record=False, sim_params=sim,
                                                  label="norec", **common)
        for kind, ros in runs.items():
            ratio = ros["wall_s"] / batch["wall_s"]
            per_tick_us = 1e6 * (ros["wall_s"] - batch["wall_s"]) / max(1, ros["ticks"])
            print(f"ROS    lockstep, {kind} executor: {ros['wall_s']:.2f} s wall "
                  f"({ros['ticks']} ticks to t = {ros['t_s']:g} s, {ros['stop_reason']})")
            print(f"       ratio ROS / batch = {ratio:.3f}  (target <= 1.5)")
            print(f"       lockstep wait (state out -> both commands in): "
                  f"{ros['wait_us']:.0f} us/tick; ROS cost over batch: {per_tick_us:.0f} us/tick")
            print("       CPU s per process (whole life, start-up included): " + ", ".join(
                f"{n} {c:.2f}" for n, c in ros["cpu_s"].items()))
            print(f"       periods integrated ahead on predicted commands: "
                  f"{ros['ahead_adopted']} adopted, {ros['ahead_redone']} redone")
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
