"""Composed mode: the recorder, the controller and the simulator as three nodes of one
process, spun by one executor (``esail launch --composed``; ``python -m
esail_ros.nodes.composed --ros-args --params-file CASE.yaml ...``).

The nodes are the same classes as in their own processes and still talk over the ROS
graph (their topics, QoS, the start gate and the recorder's handshake are unchanged), so
a composed run records and computes what three processes do; what goes is two process
start-ups and the scheduling between processes on a busy machine. Parameters: one
command line for the three, so qualify node-specific ones (``-p esail_simulator:name:=v``).
Exit codes as for each node: 0 after a stop, 2 on a bad parameter.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from . import init_ros, make_executor, spin_until

#: After the simulator stops, the executor spins this long (wall s) so that the recorder
#: writes the last messages before its file is finished.
RECORDER_DRAIN_S = 1.0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the composed process (module docstring)."""
    import rclpy

    from esail_ros.model.parameters import ParameterError

    from . import controller, recorder, simulator

    args = list(sys.argv if argv is None else argv)
    try:
        args, stop = init_ros(args)
    except Exception as exc:  # noqa: BLE001 - rcl refuses the command line or the file
        print(f"esail-composed: cannot start: {exc}", file=sys.stderr)
        return 2
    nodes: dict[str, object] = {}
    executor = None
    t0 = time.monotonic()
    try:
        try:
            # the recorder first: the simulator's start gate waits for it anyway
            nodes["recorder"] = recorder.make_node(args)
            nodes["controller"] = controller.make_node(args)
            nodes["simulator"] = simulator.make_node(args)
        except (ParameterError, ValueError, OSError) as exc:
            print(f"esail-composed: {exc}", file=sys.stderr)
            return 2
        sim = nodes["simulator"]
        executor = make_executor(str(sim.get_parameter("executor").value))
        for node in nodes.values():
            executor.add_node(node)
        spin_until(executor, stop, done=lambda: sim.done)
        simulator._after_stop(sim, stop)
        deadline = time.monotonic() + RECORDER_DRAIN_S  # also after a signal: the
        while time.monotonic() < deadline and rclpy.ok():  # 'interrupted' status
            executor.spin_once(timeout_sec=0.05)
        rec = nodes["recorder"]
        rec.writer.finish()
        total = sum(rec.earlier_counts.values()) + sum(rec.writer.message_counts.values())
        print(f"esail-composed: {total} messages recorded in {time.monotonic() - t0:.1f} s -> "
              + ", ".join(str(p) for p in rec.outputs), flush=True)
        return 0
    finally:
        if "simulator" in nodes:
            nodes["simulator"].stepper.close()
        if "recorder" in nodes:
            nodes["recorder"].writer.finish()
        for node in nodes.values():
            try:
                if executor is not None:
                    executor.remove_node(node)
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at exit
                pass
        try:
            if executor is not None:
                executor.shutdown()
        except Exception:  # noqa: BLE001
            pass
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
