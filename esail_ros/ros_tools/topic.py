"""``esail topic list | echo TOPIC [--once] | hz TOPIC``: live inspection without ros2cli.

Works on any topic of an installed (standard) message type: the type and the
publishers' QoS are read from the ROS graph (so a transient-local topic such as
/esail/fault/status shows its latched message to ``echo``).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections import deque
from collections.abc import Sequence

import yaml

from . import DISCOVERY_WAIT_S, spin_for, start_node


def _resolve(node, executor, topic: str, wait_s: float,
             flag: Sequence[int] = ()) -> str | None:
    """Type name of ``topic`` once a publisher is seen, within ``wait_s`` seconds (or
    until ``flag`` is not empty)."""
    found: dict[str, str] = {}

    def seen() -> bool:
        if flag:
            return True
        for name, types in node.get_topic_names_and_types():
            if name == topic and types and node.count_publishers(topic) > 0:
                found["type"] = types[0]
                return True
        return False

    spin_for(executor, wait_s, seen)
    return found.get("type")


def _subscription_qos(node, topic: str):
    from msgs_util import qos

    return qos.subscription_profile(i.qos_profile for i in node.get_publishers_info_by_topic(topic))


def _interrupt_flag() -> list[int]:
    """SIGINT/SIGTERM from now on only append to the returned list (the loops poll it)."""
    flag: list[int] = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, _f: flag.append(signum))
    return flag


def _interrupted_code(flag: list[int], code: int) -> int:
    """128 + the signal if one arrived (130/143, as every esail command), else ``code``."""
    return 128 + flag[0] if flag else code


def cmd_list(args) -> int:
    flag = _interrupt_flag()
    node, executor = start_node("esail_topic_list")
    try:
        spin_for(executor, args.wait, lambda: bool(flag))
        if flag:
            return _interrupted_code(flag, 0)
        for name, types in sorted(node.get_topic_names_and_types()):
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
        return 0
    finally:
        _close(node)


def _resolve_or_report(node, executor, args, verb: str, flag: list[int]) -> str | None:
    """The topic's type, or None after saying on stderr that nothing publishes it (or
    quietly if interrupted)."""
    type_name = _resolve(node, executor, args.topic, args.wait, flag)
    if type_name is None and not flag:
        print(f"esail topic {verb}: no publisher on {args.topic} within {args.wait} s",
              file=sys.stderr)
    return type_name


def cmd_echo(args) -> int:
    from msgs_util.conversions import message_class, message_to_dict

    flag = _interrupt_flag()
    node, executor = start_node("esail_topic_echo")
    try:
        type_name = _resolve_or_report(node, executor, args, "echo", flag)
        if type_name is None:
            return _interrupted_code(flag, 1)
        cls = message_class(type_name)
        count = {"n": 0}
        limit = 1 if args.once else args.count

        def on_msg(msg) -> None:
            if limit and count["n"] >= limit:
                return
            count["n"] += 1
            text = yaml.safe_dump(message_to_dict(msg, None if args.full else args.max_array),
                                  sort_keys=False, default_flow_style=None, width=100)
            print(text + "---", flush=True)

        node.create_subscription(cls, args.topic, on_msg, _subscription_qos(node, args.topic))
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else math.inf
        while not flag and not (limit and count["n"] >= limit) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        return _interrupted_code(flag, 0 if count["n"] or not (args.once or args.timeout > 0)
                                 else 1)
    finally:
        _close(node)


def cmd_hz(args) -> int:
    from msgs_util.conversions import message_class

    flag = _interrupt_flag()
    node, executor = start_node("esail_topic_hz")
    try:
        type_name = _resolve_or_report(node, executor, args, "hz", flag)
        if type_name is None:
            return _interrupted_code(flag, 1)
        arrivals: deque[float] = deque(maxlen=args.window + 1)
        total = {"n": 0, "bytes": 0}

        def on_raw(data: bytes) -> None:
            arrivals.append(time.monotonic())
            total["n"] += 1
            total["bytes"] += len(data)

        node.create_subscription(message_class(type_name), args.topic, on_raw,
                                 _subscription_qos(node, args.topic), raw=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        next_report = time.monotonic() + 1.0
        rate = 0.0
        while not flag and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_report:
                next_report += 1.0
                rate = report_rate(list(arrivals), total)
        if total["n"] and rate == 0.0:
            rate = report_rate(list(arrivals), total)
        return _interrupted_code(flag, 0 if total["n"] else 1)
    finally:
        _close(node)


def rate_statistics(arrivals_s: Sequence[float]) -> dict[str, float]:
    """Rate (Hz) and period statistics (s) of arrival times (s, increasing)."""
    if len(arrivals_s) < 2:
        return {"rate_hz": 0.0, "min_s": math.nan, "max_s": math.nan, "std_s": math.nan,
                "window": len(arrivals_s)}
    gaps = [b - a for a, b in zip(arrivals_s[:-1], arrivals_s[1:], strict=True)]
    mean = sum(gaps) / len(gaps)
    std = math.sqrt(sum((g - mean) ** 2 for g in gaps) / len(gaps))
    return {"rate_hz": 1.0 / mean if mean > 0 else math.inf, "min_s": min(gaps),
            "max_s": max(gaps), "std_s": std, "window": len(gaps)}


def report_rate(arrivals_s: Sequence[float], total: dict) -> float:
    """Print one ``ros2 topic hz``-style report; returns the rate (Hz)."""
    st = rate_statistics(arrivals_s)
    if st["window"] < 1 or st["rate_hz"] == 0.0:
        print("no new messages", flush=True)
        return 0.0
    size = total["bytes"] / max(1, total["n"])
    print(f"average rate: {st['rate_hz']:.3f}\n\tmin: {st['min_s']:.6f}s max: {st['max_s']:.6f}s "
          f"std dev: {st['std_s']:.6f}s window: {st['window']}  (mean size {size:.0f} B)",
          flush=True)
    return float(st["rate_hz"])


def _close(node) -> None:
    from esail_ros.nodes import shutdown

    shutdown(node)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="esail topic", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("list", help="list the topics of the graph")
    p.add_argument("-t", "--show-types", action="store_true", help="show the types")
    p.add_argument("--wait", type=float, default=DISCOVERY_WAIT_S, help="discovery wait, s")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("echo", help="print the messages of a topic")
    p.add_argument("topic")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, default=0, help="exit after this many (0: no limit)")
    p.add_argument("--full", action="store_true", help="print arrays in full")
    p.add_argument("--max-array", type=int, default=16, help="array items shown (default 16)")
    p.add_argument("--wait", type=float, default=5.0, help="wait for a publisher, s")
    p.add_argument("--timeout", type=float, default=0.0,
                   help="give up after this many seconds (0: never)")
    p.add_argument("--namespace", default="esail",
                   help="a relative TOPIC is in this namespace (default esail)")
    p.set_defaults(func=cmd_echo)
    p = sub.add_parser("hz", help="print the receive rate of a topic (wall clock)")
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=10000, help="messages in the window")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: never)")
    p.add_argument("--wait", type=float, default=5.0, help="wait for a publisher, s")
    p.add_argument("--namespace", default="esail",
                   help="a relative TOPIC is in this namespace (default esail)")
    p.set_defaults(func=cmd_hz)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """``esail topic ...``; ``argv`` are the arguments after ``topic``. Returns the exit code."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if hasattr(args, "topic"):
        from msgs_util import names

        # 'tethers/reels' is the service's topic in --namespace, as its nodes name it
        args.topic = names.resolve(args.topic, args.namespace)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
