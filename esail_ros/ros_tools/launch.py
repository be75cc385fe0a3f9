"""``esail launch CASE_OR_YAML``: the simulator, controller and recorder as processes.

The nodes run on a private ROS domain (a free ``ROS_DOMAIN_ID`` reserved here for the
whole run, see `domain`, unless one is set or given), with every DDS socket on the
loopback interface (`loopback_env`) unless ``--network``. The recorder starts first
and the simulator waits for subscribers on every topic, so the recording begins at
t = 0.
Progress is read from /diagnostics. Ctrl-C (or SIGTERM) is forwarded to every node
(simulator first, recorder last, so the recording gets the last state). The recording's
path and a summary are printed at the end. The exit code is the run's verdict, as for
every ``esail`` command: 0 the simulator stopped at the end time or on a wrap, 1 the run
failed (``step_failed``, a node died, the stop reason unknown), 2 a bad option, 130/143
interrupted (SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from msgs_util import names

from . import loopback_env
from .domain import MAX_DOMAIN_ID, DomainReservation, DomainsExhaustedError, reserve_domain_id

NODES = ("recorder", "foxglove", "controller", "simulator")
STOP_ORDER = ("simulator", "controller", "foxglove", "recorder")
#: Grace time per node after SIGINT before SIGTERM, then SIGKILL, s.
STOP_GRACE_S = 10.0
#: Stop reasons of a completed run (both are results); any other is a failure.
COMPLETED = ("end_time", "wrap")
#: The simulator's log line at a stop (esail_ros.nodes.simulator).
_STOPPED_LINE = re.compile(r"stopped at t = (\S+) s: (\w+)")


def _die_with_parent() -> None:
    """In a node process: receive SIGTERM when the launcher dies, even by SIGKILL, so no
    node outlives `esail launch` (Linux prctl PR_SET_PDEATHSIG; elsewhere a no-op)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def domain_id_set() -> bool:
    """Whether ROS_DOMAIN_ID is set (not empty) in this process's environment."""
    return bool(os.environ.get("ROS_DOMAIN_ID", "").strip())


def child_env(domain_id: int | None = None, network: bool = False) -> dict[str, str]:
    """Environment of the node processes: domain, DDS on the loopback interface only
    (`loopback_env`; ``network``: the network), this package importable.

    The domain is this process's ROS_DOMAIN_ID if set, else ``domain_id`` (reserve one
    with `domain.reserve_domain_id` and hold it while the nodes run).
    """
    env = dict(os.environ)
    if not domain_id_set():
        if domain_id is None:
            raise ValueError("no ROS_DOMAIN_ID set and no domain_id given "
                             "(reserve one with esail_ros.ros_tools.domain.reserve_domain_id)")
        env["ROS_DOMAIN_ID"] = str(domain_id)
    loopback_env(env, network)  # the service runs on one machine unless told otherwise
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def node_command(node: str, params_file: str, overrides: Sequence[str] = (),
                 namespace: str = names.DEFAULT_NAMESPACE) -> list[str]:
    """Command line of one node: ``python -m esail_ros.nodes.NODE --ros-args ...``.

    ``overrides`` are ``name:=value``; they are qualified with the node's name
    (``-p esail_NODE:name:=value``) so that they win over the file's node section (the
    node applies them itself under a namespace, `esail_ros.nodes.bare_name_overrides`).
    The node runs in ``namespace`` (``-r __ns:=``).
    """
    cmd = [sys.executable, "-m", f"esail_ros.nodes.{node}", "--ros-args",
           "-r", f"__ns:={names.namespace_of(namespace)}", "--params-file", params_file]
    for o in overrides:
        cmd += ["-p", f"esail_{node}:{o}"]
    return cmd


def composed_command(params_file: str, overrides: dict[str, Sequence[str]],
                     namespace: str = names.DEFAULT_NAMESPACE) -> list[str]:
    """Command line of ``esail launch --composed``: `esail_ros.nodes.composed` with every
    node's overrides, each qualified with its node's name."""
    cmd = node_command("composed", params_file, (), namespace)
    for node in ("simulator", "controller", "recorder"):
        for o in overrides.get(node, ()):
            cmd += ["-p", f"esail_{node}:{o}"]
    return cmd


def controller_command(command: str, params_file: str,
                       namespace: str = names.DEFAULT_NAMESPACE) -> list[str]:
    """The command line of ``esail launch --controller "CMD ..."``: CMD's words, then
    ``--ros-args -r __ns:=/NAME --params-file FILE``, so that an rclpy node handing its
    ``sys.argv`` to ``rclpy.init`` runs in the service's namespace and reads the case."""
    return [*shlex.split(command), "--ros-args", "-r",
            f"__ns:={names.namespace_of(namespace)}", "--params-file", params_file]


class _Progress:
    """A line of progress from /diagnostics (t, state, real-time factor)."""

    def __init__(self, end_s: float, tty: bool, quiet: bool = False,
                 hardware_id: str = names.DIAG_HARDWARE_ID) -> None:
        self.end_s, self.tty, self.quiet = end_s, tty, quiet
        #: this run's statuses (the namespace): /diagnostics is shared by a domain
        self.hardware_id = hardware_id
        self.values: dict[str, str] = {}
        self.node = self.executor = None
        self._last_print = 0.0

    def start(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from msgs_util import conversions as conv
        from msgs_util import names, qos

        from . import start_node

        self.node, self.executor = start_node("esail_launch")

        def on_diag(msg) -> None:
            if any(s.hardware_id != self.hardware_id for s in msg.status):
                return  # another service of the domain
            st = conv.diagnostic_values(msg).get(names.DIAG_RUN)
            if st:
                self.values = st
            for name, values in conv.diagnostic_values(msg).items():
                if name != names.DIAG_RUN and values.get("level") != "0" and not self.quiet:
                    self._line(f"{name}: {values.get('message')}", final=True)

        self.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, qos.STATE)

    def spin(self, seconds: float) -> None:
        if self.executor is None:
            time.sleep(seconds)
            return
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        self.show()

    def show(self) -> None:
        v = self.values
        if not v or self.quiet:
            return
        now = time.monotonic()
        if not self.tty and now - self._last_print < 5.0:
            return
        self._last_print = now
        t = float(v.get("t_s", "nan"))
        pct = f" ({100 * t / self.end_s:5.1f} %)" if self.end_s > 0 else ""
        self._line(f"t = {t:9.3f} s{pct}  {v.get('run_state', '?'):<22} "
                   f"rtf {float(v.get('real_time_factor', 'nan')):7.2f}")

    def _line(self, text: str, final: bool = False) -> None:
        if self.tty:
            print(f"\r{text:<78}", end="\n" if final else "", flush=True)
        else:
            print(text, flush=True)

    def close(self) -> None:
        if self.node is not None:
            from esail_ros.nodes import shutdown

            shutdown(self.node)
            self.node = None


def _stop(procs: dict[str, subprocess.Popen], grace_s: float = STOP_GRACE_S) -> None:
    for name in STOP_ORDER:
        p = procs.get(name)
        if p is None or p.poll() is not None:
            continue
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def summarize_recording(path: Path) -> str:
    """A few lines about a recording: topics, message counts, sim-time span.

    A recording without its summary section (the recorder killed) is counted record
    by record up to where it is cut.
    """
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - a cut file: its summary is unreadable
        summary = None
    if summary is None or summary.statistics is None:
        return _count_records(path)
    st = summary.statistics
    lines = [f"{path}: {st.message_count} messages, "
             f"{(st.message_end_time - st.message_start_time) * 1e-9:.1f} s of simulated time"]
    for cid, ch in sorted(summary.channels.items(), key=lambda kv: kv[1].topic):
        lines.append(f"  {ch.topic:<28} {st.channel_message_counts.get(cid, 0):>7}")
    return "\n".join(lines)


def _count_records(path: Path) -> str:
    """`summarize_recording` of an unfinished file: read in order up to its cut."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    counts: dict[str, int] = {}
    first = last = None
    size = path.stat().st_size
    cut = "its end"
    with path.open("rb") as f:
        records = iter(StreamReader(f, record_size_limit=size).records)
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception:  # noqa: BLE001 - where the file is cut or damaged
                cut = f"byte {f.tell()} of {size}"
                break
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                topic = topics.get(record.channel_id, f"channel {record.channel_id}")
                counts[topic] = counts.get(topic, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)
    span = (last - first) * 1e-9 if first is not None else 0.0
    lines = [f"{path}: unfinished recording (no summary), read up to {cut}: "
             f"{sum(counts.values())} messages, {span:.1f} s of simulated time"]
    lines += [f"  {topic:<28} {n:>7}" for topic, n in sorted(counts.items())]
    return "\n".join(lines)


def simulator_log_status(log: Path) -> dict[str, str]:
    """``t_s`` and ``stop_reason`` of the simulator's last stop line in its log ({} if none)."""
    try:
        found = _STOPPED_LINE.findall(log.read_text(errors="replace"))
    except OSError:
        return {}
    return {"t_s": found[-1][0], "stop_reason": found[-1][1]} if found else {}


def check_options(args: argparse.Namespace) -> str | None:
    """The first bad option of ``esail launch`` as a one-line message, or None."""
    for name, value in (("--duration", args.duration), ("--rate", args.rate),
                        ("--real-time-factor", args.real_time_factor)):
        if not math.isfinite(value) or value < 0:
            zero = {"--duration": "the case's end time", "--rate": "the file's rate",
                    "--real-time-factor": "as fast as possible"}[name]
            return f"{name} {value:g}: must be a number >= 0 (0: {zero})"
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        return (f"--domain-id {args.domain_id}: must be 0..{MAX_DOMAIN_ID} (Fast DDS takes "
                "UDP ports 7400 + 250 * id)")
    if args.domain_id is None and domain_id_set():
        text = os.environ["ROS_DOMAIN_ID"].strip()
        if not (text.isdigit() and 0 <= int(text) <= MAX_DOMAIN_ID):
            return f"ROS_DOMAIN_ID={text}: must be an integer 0..{MAX_DOMAIN_ID}"
    if getattr(args, "composed", False) and (args.no_record or args.foxglove or str(
            getattr(args, "controller", "builtin")) != "builtin"):
        return ("--composed runs the recorder and the builtin controller in the "
                "simulator's process: not with --no-record, --foxglove or --controller")
    controller = str(getattr(args, "controller", "builtin"))
    if controller not in ("builtin", "none"):
        try:
            words = shlex.split(controller)
        except ValueError as exc:
            return f"--controller {controller!r}: {exc}"
        if not words:
            return "--controller '': use builtin, none or a command"
    if not 0 <= args.port <= 65535:
        return f"--port {args.port}: must be 0..65535"
    ns = str(getattr(args, "namespace", "esail"))
    if not re.fullmatch(r"/?([A-Za-z_][A-Za-z0-9_]*)(/[A-Za-z_][A-Za-z0-9_]*)*", ns):
        return (f"--namespace {ns!r}: must be ROS name tokens (a letter or _, then letters, "
                "digits, _) separated by /")
    return None


def verdict(reason: str | None, failed: Sequence[str], interrupted: Sequence[int]) -> int:
    """Exit code of a launch: 1 if a node failed, 128 + signal if interrupted, 0 if the
    simulator stopped at the end time or on a wrap, else 1 (``step_failed``, unknown)."""
    if failed:
        return 1
    if interrupted:
        return 128 + int(interrupted[0])
    if reason == "interrupted":  # the simulator alone was stopped by a signal
        return 128 + signal.SIGINT
    return 0 if reason in COMPLETED else 1


def last_run_status(path: Path) -> dict[str, str]:
    """Key/values of the simulator's last run status recorded on /diagnostics ({} if none).

    The launcher's own progress subscription can miss the final status of a short run
    (the simulator may stop before it is matched); the recording has it.
    """
    from mcap_ros2.reader import read_ros2_messages

    values: dict[str, str] = {}
    try:
        for msg in read_ros2_messages(str(path), topics=[names.DIAGNOSTICS]):
            for status in msg.ros_msg.status:
                if status.name == names.DIAG_RUN:
                    values = {kv.key: kv.value for kv in status.values}
    except Exception:  # noqa: BLE001 - a cut recording: keep what was read
        pass
    return values


def main(argv: Sequence[str] | None = None) -> int:
    """``esail launch CASE_OR_YAML [options]``; returns the run's verdict (module docstring)."""
    ap = argparse.ArgumentParser(prog="esail launch", description=__doc__.splitlines()[0])
    ap.add_argument("case", help="case letter A..J or a parameter file (YAML)")
    ap.add_argument("--duration", type=float, default=0.0, help="simulated time, s (0: case)")
    ap.add_argument("--out", default="", help="recording path (default bags/case_X_<time>.mcap)")
    ap.add_argument("--no-record", action="store_true", help="run without the recorder")
    ap.add_argument("--free-run", action="store_true", help="free-running, not lockstep")
    ap.add_argument("--real-time-factor", type=float, default=0.0,
                    help="pacing, lockstep or free run: at most this many times real "
                    "time (0: as fast as possible)")
    ap.add_argument("--rate", type=float, default=0.0, help="publish_rate_hz (0: file's)")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID to use")
    ap.add_argument("--log-dir", default="", help="node logs here (default: beside the bag)")
    ap.add_argument("--quiet", action="store_true", help="no progress display")
    ap.add_argument("--network", action="store_true",
                    help="DDS on every interface (default: loopback only, docs/network.md)")
    ap.add_argument("--foxglove", action="store_true",
                    help="also run the Foxglove WebSocket bridge (docs/foxglove.md)")
    ap.add_argument("--port", type=int, default=8765, help="Foxglove bridge port (0: any)")
    ap.add_argument("--host", default="127.0.0.1", help="Foxglove bridge bind address")
    ap.add_argument("--namespace", default=names.DEFAULT_NAMESPACE.strip("/"),
                    help="ROS namespace of the nodes and their topics (default esail)")
    ap.add_argument("--composed", action="store_true",
                    help="recorder, controller and simulator as nodes of one process")
    ap.add_argument("--controller", default="builtin",
                    help="builtin (the sampled PD node), none (yours, started by you), or a "
                         "command to run as the controller, e.g. \"python my_ctl.py\" "
                         "(docs/ros-integration.md, Writing a controller)")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    bad = check_options(args)
    if bad is not None:
        print(f"esail launch: {bad}", file=sys.stderr)
        return 2

    from esail_ros.model.parameters import (
        ParameterError,
        load_parameter_file,
        resolve_parameter_file,
    )

    try:
        params_file = str(resolve_parameter_file(args.case).resolve())
        params = load_parameter_file(params_file)
    except ParameterError as exc:
        print(f"esail launch: {exc}", file=sys.stderr)
        return 2
    loopback_env(os.environ, args.network)  # the launcher's own node (progress) too
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    if domain_id_set():  # the user's choice
        return _launch(args, params_file, params, None)
    try:
        reservation = reserve_domain_id()
    except DomainsExhaustedError as exc:
        print(f"esail launch: {exc}", file=sys.stderr)
        return 2
    previous = os.environ.get("ROS_DOMAIN_ID")  # unset or empty
    with reservation:  # held until every node is stopped
        os.environ["ROS_DOMAIN_ID"] = str(reservation.domain_id)  # for the progress node
        try:
            return _launch(args, params_file, params, reservation)
        finally:
            if previous is None:
                os.environ.pop("ROS_DOMAIN_ID", None)
            else:
                os.environ["ROS_DOMAIN_ID"] = previous


def _launch(args: argparse.Namespace, params_file: str, params,
            reservation: DomainReservation | None) -> int:
    """The run of `main` on the domain of ROS_DOMAIN_ID (reserved by ``reservation``)."""
    env = child_env(network=args.network)
    # The nodes hold the reservation too, so that it lasts while any of them lives.
    keep_fds = (reservation.fd,) if reservation is not None else ()
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    bag = Path(args.out) if args.out else Path("bags") / f"{Path(params_file).stem}_{stamp}.mcap"
    bag.parent.mkdir(parents=True, exist_ok=True)
    log_dir = Path(args.log_dir) if args.log_dir else bag.parent / f"{bag.stem}_logs"
    log_dir.mkdir(parents=True, exist_ok=True)

    sim_over = ["wait_for_subscribers:=true" if not args.no_record else "lockstep:=true"]
    if args.controller != "builtin":
        sim_over.append("controller_node:=''")  # any node publishing both commands
    if args.duration > 0:
        sim_over.append(f"duration_s:={args.duration}")
    if args.free_run:
        sim_over.append("lockstep:=false")
    if args.free_run or args.real_time_factor > 0:
        sim_over.append(f"real_time_factor:={args.real_time_factor}")
    if args.rate > 0:
        sim_over.append(f"publish_rate_hz:={args.rate}")
    overrides = {"simulator": sim_over, "controller": [],
                 "recorder": [f"output:={bag.resolve()}"],
                 "foxglove": [f"host:={args.host}", f"port:={args.port}"]}
    end_s = args.duration if args.duration > 0 else float(params.end_time_s)
    how = " (reserved)" if reservation is not None else ""
    print(f"esail launch: {Path(params_file).name} on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}"
          f"{how}, logs in {log_dir}", flush=True)
    if args.foxglove:
        print(f"esail launch: Foxglove on ws://{args.host}:{args.port} "
              "(layout foxglove/esail.json)", flush=True)

    interrupted: list[int] = []
    old = {s: signal.signal(s, lambda signum, _f: interrupted.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM)}
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    progress = _Progress(end_s, sys.stdout.isatty(), args.quiet,
                         names.hardware_id(args.namespace))
    failed: list[str] = []
    try:
        if args.composed:
            # one process: its log is simulator.log (the simulator's stop line is read
            # there), the three nodes' overrides qualified with their names
            logs["simulator"] = (log_dir / "simulator.log").open("w")
            procs["simulator"] = subprocess.Popen(
                composed_command(params_file, overrides, args.namespace), env=env,
                stdout=logs["simulator"], stderr=subprocess.STDOUT, start_new_session=True,
                preexec_fn=_die_with_parent, pass_fds=keep_fds)
        for name in () if args.composed else NODES:
            if (name == "recorder" and args.no_record) or (name == "foxglove"
                                                            and not args.foxglove):
                continue
            if name == "controller" and args.controller == "none":
                continue
            logs[name] = (log_dir / f"{name}.log").open("w")
            command = (controller_command(args.controller, params_file, args.namespace)
                       if name == "controller" and args.controller != "builtin"
                       else node_command(name, params_file, overrides[name], args.namespace))
            procs[name] = subprocess.Popen(
                command, env=env,
                stdout=logs[name], stderr=subprocess.STDOUT, start_new_session=True,
                preexec_fn=_die_with_parent, pass_fds=keep_fds)
            time.sleep(0.3 if name == "recorder" else 0.0)
        progress.start()
        while not interrupted:
            progress.spin(0.5)
            sim = procs["simulator"]
            if sim.poll() is not None:
                break
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                failed.extend(dead)
                print(f"\nesail launch: {', '.join(dead)} exited early", file=sys.stderr)
                break
    finally:
        progress.close()
        _stop(procs)
        for f in logs.values():
            f.close()
        for s, h in old.items():
            signal.signal(s, h)
    print()
    for name, p in procs.items():
        if p.returncode not in (0, None) and name not in failed:
            failed.append(name)
    for name in failed:
        tail = (log_dir / f"{name}.log").read_text().splitlines()[-10:]
        print(f"esail launch: {name} failed (exit {procs[name].returncode}):\n  "
              + "\n  ".join(tail), file=sys.stderr)
    v = progress.values
    if v.get("stop_reason") in (None, "none") and not args.no_record and bag.exists():
        v = last_run_status(bag) or v
    if v.get("stop_reason") in (None, "none"):
        v = simulator_log_status(log_dir / "simulator.log") or v
    reason = v.get("stop_reason")
    reason = None if reason == "none" else reason
    if v:
        shown = reason or ("interrupted" if interrupted else "unknown")
        print(f"stopped at t = {float(v.get('t_s', 'nan')):.3f} s: {shown}")
    if not args.no_record and bag.exists():
        try:
            print(summarize_recording(bag))
        except Exception as exc:  # noqa: BLE001 - the path matters more than the summary
            print(f"(no summary: {exc})")
        print(f"recording: {bag}")
    code = verdict(reason, failed, interrupted)
    if code == 1 and not failed:
        print(f"esail launch: the run failed: {reason or 'stop reason unknown'}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
