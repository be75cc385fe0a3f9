"""Benchmark: Case E, batch vs the ROS service in lockstep (with the recorder), same run.

    python bench/bench_ros.py [--duration 100] [--case E] [--control-period S]
                              [--no-composed] [--no-separate] [--compare-executors]
                              [--compare-ahead] [--compare-no-intra]
                              [--sim-param NAME:=VALUE] [--no-recorder-run]
                              [--threads] [--py-spy DIR]

One run of each (issue #10's benchmark): the batch ``--control sampled`` run
(in-process, after a JIT warm-up); the service composed (``esail launch --composed``: the
three nodes in one process, its command line); the service as three processes (``esail
launch``: recorder, controller, simulator, their command lines), both on a private
domain, DDS on loopback, recorder on, 20 Hz publishing. Prints for each its wall time
(the simulator's own, first tick to stop), the ratio to batch (targets at a 0.01 s
control period: composed <= 1.5, separate <= 2.5), the lockstep wait per tick, and the
CPU per control tick of each process over the run (user + system from
``/proc/<pid>/stat``, sampled at the first tick and at the stop; the batch run's own
process CPU for comparison), then a summary table; for the separate run also the
recording's topic table and whether the per-tick topics are complete. With
--compare-executors the separate run is repeated with rclpy's SingleThreadedExecutor
in every node; with --compare-ahead with ``predict_commands:=true`` (integrated ahead); with
--compare-no-intra the composed run is repeated with its messages over DDS (``-p
intra_process:=false``: no intra-process delivery, `esail_ros.nodes.intra`). With --threads the
CPU per tick of each process is also split by thread name (``main``: the Python main
thread; ``python``: the stepper's worker, absent if it exited before the stop's sample;
``dds.*``: Fast DDS); with --py-spy DIR a ``py-spy record`` (raw) is attached to every
node process (read with bench/pyspy_summary.py). The command line of each process
started is printed.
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
#: Wall period of the CPU sampling of the node processes, s.
SAMPLE_PERIOD_S = 0.05
TARGETS = {"composed": 1.5, "separate": 2.5}

STOP_RE = re.compile(r"stopped at t = ([0-9.eE+-]+) s: (\w+) after ([0-9.]+) s wall, (\d+) ticks, "
                     r"lockstep wait ([0-9.]+) us/tick"
                     r"(?:, periods integrated ahead: (\d+) adopted, (\d+) redone)?")


def run_batch(case: str, duration_s: float) -> dict:
    """The batch run (sampled control, outputs sampled as `esail run` does)."""
    from esail_ros.batch import run_case
    from esail_ros.model.parameters import load_parameter_file

    params = load_parameter_file(case)
    run_case(params, duration_s=0.05, control="sampled", progress=False)  # JIT warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_case(params, duration_s=duration_s, control="sampled", progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ticks = round(duration_s / params.control_period_s)
    return {"wall_s": wall, "stop_reason": result.summary.get("stop_reason"),
            "control_period_s": params.control_period_s, "ticks": ticks,
            "cpu_us_per_tick": {"batch": 1e6 * cpu / max(1, ticks)}}


def run_ros(case: str, duration_s: float, workdir: Path, executor: str = "events",
            rate_hz: float = 20.0, record: bool = True, extra_env: dict | None = None,
            sim_params: list[str] | None = None, label: str = "run",
            composed: bool = False, threads: bool = False,
            py_spy: Path | None = None, composed_args: list[str] | None = None) -> dict:
    """The service's nodes as `esail launch` starts them (three processes, or with
    ``composed`` the one process of ``--composed``); the simulator's own timing, the
    CPU per tick of each process over the run, and the bag.

    ``threads``: also the CPU per tick of each process's threads, by thread name
    (``cpu_us_per_tick_threads``). ``py_spy``: a directory where a ``py-spy record``
    attached to each node process writes its samples (raw, ``NAME_LABEL.txt``).
    ``composed_args``: more ``--ros-args`` words for the composed process (``-p
    intra_process:=false``)."""
    from esail_ros.model.parameters import resolve_parameter_file
    from esail_ros.ros_tools.domain import reserve_domain_id
    from esail_ros.ros_tools.launch import child_env, composed_command, node_command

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
    if composed:
        commands = {"composed": composed_command(params_file, over) + list(composed_args or [])}
    else:
        commands = {n: node_command(n, params_file, over[n])
                    for n in ("recorder", "controller", "simulator") if n in over}
    main_proc = "composed" if composed else "simulator"  # the one that logs the stop
    procs: dict[str, subprocess.Popen] = {}
    logs = {n: (workdir / f"{n}_{label}.log") for n in commands}
    files = {n: p.open("w") for n, p in logs.items()}
    samples: list[tuple[float, dict[str, float]]] = []  # (monotonic s, CPU s per process)
    thread_samples: list[dict[str, dict[str, float]]] = []  # per process, per thread name
    spies: list[subprocess.Popen] = []
    stop_sample = None
    try:
        for name, command in commands.items():
            print(f"       {label}: {name}: {' '.join(command)}", flush=True)
            procs[name] = subprocess.Popen(
                command, env=env, stdout=files[name],
                stderr=subprocess.STDOUT, pass_fds=(domain.fd,),  # they hold it too
                preexec_fn=((lambda: os.nice(RECORDER_NICE))
                            if name == "recorder" and RECORDER_NICE else None))
            if py_spy is not None:
                spies.append(subprocess.Popen(
                    [_py_spy(), "record", "--pid", str(procs[name].pid), "--rate", "250",
                     "--nonblocking", "--threads", "--format", "raw", "--output",
                     str(py_spy / f"{name}_{label}.txt")],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        while procs[main_proc].poll() is None:
            samples.append((time.monotonic(), {n: _cpu_s(p.pid) for n, p in procs.items()}))
            if threads:
                thread_samples.append({n: _thread_cpu_s(p.pid) for n, p in procs.items()})
            if stop_sample is None and "stopped at t = " in logs[main_proc].read_text():
                stop_sample = samples[-1]
            time.sleep(SAMPLE_PERIOD_S)
    finally:
        for name in ("simulator", "controller", "recorder", "composed"):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in files.values():
            f.close()
        for spy in spies:
            try:
                spy.wait(timeout=30)
            except subprocess.TimeoutExpired:
                spy.kill()
        domain.release()
    text = logs[main_proc].read_text()
    m = STOP_RE.search(text)
    if m is None or stop_sample is None:
        raise RuntimeError(f"simulator did not stop cleanly:\n{text[-2000:]}")
    wall_s, ticks = float(m.group(3)), int(m.group(4))
    # the sample nearest the first tick: the stop's sample less the run's wall time
    start_t = stop_sample[0] - wall_s
    i_start = min(range(len(samples)), key=lambda i: abs(samples[i][0] - start_t))
    start_sample = samples[i_start]
    cpu_us = {n: 1e6 * (stop_sample[1][n] - start_sample[1][n]) / max(1, ticks)
              for n in procs}
    per_thread = {}
    if threads:
        first, last = thread_samples[i_start], thread_samples[samples.index(stop_sample)]
        per_thread = {n: {t: 1e6 * (c - first[n].get(t, 0.0)) / max(1, ticks)
                          for t, c in sorted(last[n].items(), key=lambda kv: -kv[1])}
                      for n in procs}
    return {"t_s": float(m.group(1)), "stop_reason": m.group(2), "wall_s": wall_s,
            "ticks": ticks, "wait_us": float(m.group(5)),
            "ahead_adopted": int(m.group(6) or 0), "ahead_redone": int(m.group(7) or 0),
            "bag": bag if record else None, "cpu_us_per_tick": cpu_us,
            "cpu_us_per_tick_threads": per_thread,
            "cpu_s": samples[-1][1] if samples else {}}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _py_spy() -> str:
    """py-spy beside this interpreter (a venv's bin), else the one on PATH."""
    here = Path(sys.executable).with_name("py-spy")
    return str(here) if here.exists() else "py-spy"


def _thread_cpu_s(pid: int) -> dict[str, float]:
    """User + system CPU seconds of each thread of a live process, summed by thread name
    (the main thread as 'main'); empty once it is gone."""
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    tick = os.sysconf("SC_CLK_TCK")
    for tid in tids:
        try:
            head, tail = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)
        except OSError:
            continue
        fields = tail.split()
        name = "main" if tid == str(pid) else head.split("(", 1)[1]
        name = re.sub(r"\d+$", "", name)  # dds.udp.7411 and dds.udp.7413 together
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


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


def _cpu_words(cpu_us: dict[str, float]) -> str:
    return ", ".join(f"{n} {c:.0f}" for n, c in cpu_us.items())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="E")
    ap.add_argument("--duration", type=float, default=100.0, help="simulated time, s")
    ap.add_argument("--rate", type=float, default=20.0, help="publish_rate_hz")
    ap.add_argument("--no-composed", action="store_true",
                    help="skip the composed run (esail launch --composed)")
    ap.add_argument("--no-separate", action="store_true",
                    help="no run of the three processes (the composed run alone)")
    ap.add_argument("--compare-executors", action="store_true")
    ap.add_argument("--compare-no-intra", action="store_true",
                    help="also composed with every message over DDS (-p intra_process:=false)")
    ap.add_argument("--no-recorder-run", action="store_true",
                    help="also run without the recorder (to split the cost)")
    ap.add_argument("--control-period", type=float, default=None, metavar="S",
                    help="override control_period_s of the case (lockstep tick), s")
    ap.add_argument("--compare-ahead", action="store_true",
                    help="also run with predict_commands:=true (each period integrated ahead)")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra simulator parameter of every ROS run (e.g. clock_rate_hz:=20)")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="extra environment of the nodes (e.g. FASTDDS_BUILTIN_TRANSPORTS=SHM)")
    ap.add_argument("--threads", action="store_true",
                    help="also the CPU per tick of each process's threads, by thread name")
    ap.add_argument("--py-spy", type=Path, default=None, metavar="DIR",
                    help="attach py-spy record (raw samples, 250 Hz) to every node process, "
                         "its output in DIR")
    args = ap.parse_args(argv)
    from esail_ros.ros_tools import loopback_env

    loopback_env(os.environ)  # as esail launch runs the nodes: DDS on loopback only
    if args.control_period is not None:
        args.case = str(_case_with_control_period(args.case, args.control_period))
    print("load average at start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))

    batch = run_batch(args.case, args.duration)
    print(f"control period {batch['control_period_s']:g} s, {batch['ticks']} ticks, "
          f"publishing at {args.rate:g} Hz, recorder on")
    print(f"batch  case {args.case} {args.duration:g} s sim (sampled): {batch['wall_s']:.2f} s "
          f"wall ({batch['stop_reason']}), CPU {batch['cpu_us_per_tick']['batch']:.0f} us/tick",
          flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmp:
        work = Path(tmp)
        extra = dict(e.split("=", 1) for e in args.env)
        common = {"extra_env": extra, "rate_hz": args.rate, "threads": args.threads,
                  "py_spy": args.py_spy}
        if args.py_spy is not None:
            args.py_spy.mkdir(parents=True, exist_ok=True)
        sim = list(args.sim_param)
        runs = {}
        if not args.no_composed:
            runs["composed"] = run_ros(args.case, args.duration, work, "events",
                                       sim_params=sim, label="composed", composed=True,
                                       **common)
        if args.compare_no_intra and not args.no_composed:
            runs["composed, over DDS (intra_process false)"] = run_ros(
                args.case, args.duration, work, "events", sim_params=sim,
                label="composed_dds", composed=True,
                composed_args=["-p", "intra_process:=false"], **common)
        if not args.no_separate:
            runs["separate"] = run_ros(args.case, args.duration, work, "events",
                                       sim_params=sim, label="separate", **common)
        if args.compare_ahead:
            runs["separate, integrated ahead (predict_commands true)"] = run_ros(
                args.case, args.duration, work, "events", label="ahead",
                sim_params=[*sim, "predict_commands:=true"], **common)
        if args.compare_executors:
            runs["separate, single executor"] = run_ros(
                args.case, args.duration, work, "single", sim_params=sim, label="single",
                **common)
        if args.no_recorder_run:
            runs["separate, no recorder"] = run_ros(args.case, args.duration, work, "events",
                                                    record=False, sim_params=sim,
                                                    label="norec", **common)
        for kind, ros in runs.items():
            ratio = ros["wall_s"] / batch["wall_s"]
            per_tick_us = 1e6 * (ros["wall_s"] - batch["wall_s"]) / max(1, ros["ticks"])
            target = TARGETS.get(kind)
            print(f"ROS    lockstep, {kind}: {ros['wall_s']:.2f} s wall "
                  f"({ros['ticks']} ticks to t = {ros['t_s']:g} s, {ros['stop_reason']})")
            print(f"       ratio ROS / batch = {ratio:.3f}"
                  + (f"  (target <= {target})" if target else ""))
            print(f"       lockstep wait (state out -> both commands in): "
                  f"{ros['wait_us']:.0f} us/tick; ROS cost over batch: {per_tick_us:.0f} us/tick")
            print("       CPU us per tick over the run: " + _cpu_words(ros["cpu_us_per_tick"]))
            for n, by_thread in ros["cpu_us_per_tick_threads"].items():
                print(f"         {n} by thread: " + ", ".join(
                    f"{t} {c:.0f}" for t, c in by_thread.items() if c >= 1.0))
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
                                 "/esail/cmd/thrust", "/tf")}
            lost = {t: ros["ticks"] + 1 - n for t, n in per_tick.items() if n < ros["ticks"] + 1}
            print(f"       recording of the per-tick topics: "
                  f"{'complete' if not lost else f'MISSING {lost}'}")
            if kind == "separate":
                print("\n       topic                      type                                "
                      "  msgs   mean B  per sim s")
                for topic, type_name, n, size, per_sim, _ in table:
                    print(f"       {topic:<26} {type_name:<36} {n:>6} {size:>8.0f} "
                          f"{per_sim:>9.2f}")
                print()
    print(f"\nsummary: case {Path(args.case).stem}, {args.duration:g} s sim, control period "
          f"{batch['control_period_s']:g} s, recorder on")
    print(f"  {'run':<44} {'wall s':>8} {'/ batch':>8} {'target':>7}  CPU us per tick")
    print(f"  {'batch --control sampled':<44} {batch['wall_s']:>8.2f} {1:>8.3f} {'':>7}  "
          + _cpu_words(batch["cpu_us_per_tick"]))
    for kind, ros in runs.items():
        target = TARGETS.get(kind)
        print(f"  {kind:<44} {ros['wall_s']:>8.2f} {ros['wall_s'] / batch['wall_s']:>8.3f} "
              f"{f'<= {target}' if target else '':>7}  " + _cpu_words(ros["cpu_us_per_tick"]))
    print("load average at end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
