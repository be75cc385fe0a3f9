"""Composed mode: the recorder, the controller and the simulator as three nodes of one
process, spun by one executor (``esail launch --composed``; ``python -m
esail_ros.nodes.composed --ros-args --params-file CASE.yaml ...``).

The nodes are the same classes as in their own processes, with the same publishers and
subscriptions in the ROS graph (topics, QoS, the start gate and the recorder's handshake
are unchanged), so a composed run records and computes what three processes do. The
serialized messages they publish to each other are delivered in-process
(`esail_ros.nodes.intra`, as rclcpp's intra-process communication), and on DDS only when
a subscriber outside the process has matched; ``-p intra_process:=false`` sends
everything over DDS instead. With intra-process delivery the simulator's
``predict_commands`` is false unless the command line sets it (`simulator_overrides`).
Parameters: one command line for the three, so qualify
node-specific ones (``-p esail_simulator:name:=v``). Exit codes as for each node: 0 after
a stop, 2 on a bad parameter.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from msgs_util import names

from . import init_ros, make_executor, p_overrides_from_argv, spin_until
from .intra import IntraProcess

#: After the simulator stops, the executor spins this long (wall s) so that the recorder
#: writes the last messages before its file is finished.
RECORDER_DRAIN_S = 1.0


def intra_process_enabled(argv: Sequence[str]) -> bool:
    """``-p intra_process:=BOOL`` of the command line (default true)."""
    value = p_overrides_from_argv(argv, "esail_composed").get("intra_process", True)
    return value is not False


def simulator_overrides(argv: Sequence[str]) -> dict[str, object]:
    """With intra-process delivery the simulator integrates no period ahead
    (``predict_commands`` false, over the case file's true) unless the command line sets
    it (``-p esail_simulator:predict_commands:=true``): the commands come back in this
    thread, right after the odometry, so only the rest of the tick's node work could
    overlap the period, and the fork, the prediction and the thread hand-offs cost more
    (Case E 50 s, load 2.5-2.7, two runs each: 5.97-6.04 s wall and 1126-1198 us CPU a
    tick with it, 3.75-4.56 s and 714-846 us without)."""
    if not intra_process_enabled(argv):
        return {}
    if "predict_commands" in p_overrides_from_argv(argv, names.SIMULATOR_NODE):
        return {}
    return {"predict_commands": False}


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
            nodes["simulator"] = simulator.make_node(args, simulator_overrides(args))
        except (ParameterError, ValueError, OSError) as exc:
            print(f"esail-composed: {exc}", file=sys.stderr)
            return 2
        sim = nodes["simulator"]
        intra = IntraProcess() if intra_process_enabled(args) else None
        executor = make_executor(str(sim.get_parameter("executor").value))
        for node in nodes.values():
            if intra is not None:
                intra.adopt(node)
            executor.add_node(node)
        if intra is None:
            spin_until(executor, stop, done=lambda: sim.done)
        else:
            intra.spin(executor, stop, done=lambda: sim.done)
        simulator._after_stop(sim, stop)
        deadline = time.monotonic() + RECORDER_DRAIN_S  # also after a signal: the
        while time.monotonic() < deadline and rclpy.ok():  # 'interrupted' status
            if intra is not None and intra.pending:
                intra.drain()
            executor.spin_once(timeout_sec=0.05)
        if intra is not None:
            intra.drain(slice_s=RECORDER_DRAIN_S)
        rec = nodes["recorder"]
        rec.writer.finish()
        total = sum(rec.earlier_counts.values()) + sum(rec.writer.message_counts.values())
        intra_note = ("" if intra is None else f"; {intra.delivered} delivered in-process, "
                      f"{intra.also_on_dds} of the publishes also on DDS")
        print(f"esail-composed: {total} messages recorded in {time.monotonic() - t0:.1f} s -> "
              + ", ".join(str(p) for p in rec.outputs) + intra_note, flush=True)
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
