"""``esail jam J``: publish the fault that jams tether J (1-based) on /esail/fault/jam
(``--namespace NAME``: /NAME/fault/jam, the service of ``esail launch --namespace NAME``).

Waits for a subscriber (the simulator), publishes once (reliable), and reports
what the simulator answered on /esail/fault/status and /diagnostics.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from . import spin_for, start_node

#: Longest wait for the recorder's subscription to match after the jam, s (longer than
#: Fast DDS's 3 s participant announcement period).
RECORDER_DISCOVERY_S = 3.5


def matched(node, pub, node_name: str) -> bool:
    """The service's node ``node_name`` (of this namespace) subscribes to /esail/fault/jam
    and every subscriber known is matched."""
    from msgs_util import names

    subs = node.get_subscriptions_info_by_topic(names.FAULT_JAM)
    return (any(i.node_name == node_name and i.node_namespace == node.get_namespace()
                for i in subs)
            and pub.get_subscription_count() >= len(subs))


def recorder_matched(node, pub) -> bool:
    """The recorder subscribes to /esail/fault/jam and every subscriber known is matched."""
    from msgs_util import names

    return matched(node, pub, names.RECORDER_NODE)


def main(argv: Sequence[str] | None = None) -> int:
    """``esail jam J [--wait S]``; returns 0 if the simulator confirmed the jam,
    1 if nothing subscribes or it refused (e.g. an index out of range), 2 on bad input."""
    ap = argparse.ArgumentParser(prog="esail jam", description=__doc__.splitlines()[0])
    ap.add_argument("tether", type=int, help="tether number J, 1-based")
    ap.add_argument("--wait", type=float, default=5.0, help="wait for the simulator, s")
    ap.add_argument("--namespace", default="esail",
                    help="namespace of the service (esail launch --namespace; default esail)")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    if not 1 <= args.tether <= 255:  # 1-based, sent as std_msgs/UInt8
        print(f"esail jam: tether {args.tether}: must be 1..255 (1-based, sent as std_msgs/UInt8)",
              file=sys.stderr)
        return 2
    if not math.isfinite(args.wait) or args.wait <= 0:
        print(f"esail jam: --wait {args.wait:g}: must be > 0 s", file=sys.stderr)
        return 2

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.duration import Duration
    from std_msgs.msg import UInt8, UInt8MultiArray

    from msgs_util import conversions as conv
    from msgs_util import names, qos

    node, executor = start_node("esail_jam", names.namespace_of(args.namespace))
    try:
        pub = node.create_publisher(UInt8, names.FAULT_JAM, qos.FAULT_JAM_TOOL)
        answer: dict[str, object] = {}

        def on_status(msg) -> None:
            data = list(msg.data)
            answer["status"] = data
            if len(data) >= args.tether >= 1 and data[args.tether - 1]:
                answer["jammed"] = True

        hw = names.hardware_id(args.namespace)

        def on_diag(msg) -> None:
            if any(s.hardware_id != hw for s in msg.status):
                return  # another service of the domain (or its recorder)
            answer["diagnostics_seen"] = True
            st = conv.diagnostic_values(msg).get(names.DIAG_FAULT)
            if st and st.get("tether") == str(args.tether) and st.get("accepted") == "false":
                answer["refused"] = st.get("message", "refused")

        node.create_subscription(UInt8MultiArray, names.FAULT_STATUS, on_status, qos.FAULT_STATUS)
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, qos.STATE)
        # The simulator's subscription is volatile: a jam published before it is matched
        # is never delivered to it (only the transient-local recorder would get it), so
        # wait for the simulator itself, not any subscriber (the recorder matched first
        # under load: "sent, but no confirmation")
        if not spin_for(executor, args.wait,
                        lambda: matched(node, pub, names.SIMULATOR_NODE)):
            print(f"esail jam: nothing subscribes to {names.FAULT_JAM} (is the simulator "
                  "running on this ROS_DOMAIN_ID?)", file=sys.stderr)
            return 1
        # publish once our /diagnostics subscription is matched too (to see a refusal)
        spin_for(executor, args.wait, lambda: "diagnostics_seen" in answer)
        answer.pop("jammed", None)
        pub.publish(UInt8(data=args.tether))
        spin_for(executor, args.wait, lambda: "jammed" in answer or "refused" in answer)
        # The recorder may be discovered seconds after the simulator (measured: it was
        # not in the graph when the jam went out). The publisher is transient-local, so
        # it gets the jam once matched: stay until it is, and it acknowledged.
        spin_for(executor, RECORDER_DISCOVERY_S, lambda: recorder_matched(node, pub))
        pub.wait_for_all_acked(Duration(seconds=args.wait))
        if "refused" in answer:
            print(f"esail jam: {answer['refused']}", file=sys.stderr)
            return 1
        if "jammed" in answer:
            print(f"tether {args.tether} jammed; fault status {answer['status']}")
            return 0
        print(f"esail jam: sent, but no confirmation within {args.wait} s", file=sys.stderr)
        return 1
    finally:
        from esail_ros.nodes import shutdown

        shutdown(node, executor)


if __name__ == "__main__":
    sys.exit(main())
