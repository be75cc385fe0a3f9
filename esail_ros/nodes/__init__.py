"""Thin ROS 2 adapters around the shared model: simulator, controller, recorder.

Shared here: reading ``--ros-args --params-file`` from the command line, rclpy
start-up with our own SIGINT/SIGTERM handling, and the spin loop.

rclpy's own signal handlers are not used: with the EventsExecutor they leave
``spin()`` busy-looping after a signal. Each node instead spins in short
``spin_once`` slices and stops on a flag set by a Python signal handler, so the
``finally`` blocks (closing a recording, publishing a last state) always run.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

#: Longest wait of one spin slice, s: the latency of reacting to a signal.
SPIN_SLICE_S = 0.1


def params_files_from_argv(argv: Sequence[str]) -> list[str]:
    """Every ``--params-file PATH`` given after ``--ros-args`` (in order)."""
    out: list[str] = []
    in_ros = False
    args = list(argv)
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file" and i + 1 < len(args):
            out.append(args[i + 1])
            i += 1
        elif in_ros and a.startswith("--params-file="):
            out.append(a.split("=", 1)[1])
        i += 1
    return out


def case_label(params_path: str | None, case: str = "") -> str:
    """A short label of the run: 'case_E' from a file stem, or from the case letter."""
    if params_path:
        return Path(params_path).stem
    return f"case_{case}" if case else "esail"


def declare_node_parameters(node, defaults: dict[str, object]) -> dict[str, object]:
    """Declare a node's own parameters and return their values, typed as the defaults.

    An integer is taken for a float parameter (``-p publish_rate_hz:=50``, which rclpy
    would otherwise refuse with a traceback); any other type mismatch raises
    `ParameterError` naming the parameter, the node and the value. The values are read
    once, so a later ``ros2 param set`` of one of them is refused with that reason.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    from esail_ros.model.parameters import ParameterError

    values: dict[str, object] = {}
    for name, default in defaults.items():
        node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
        value = node.get_parameter(name).value
        kind = type(default)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not kind:
            raise ParameterError(
                f"parameter '{name}' = {value!r} of {node.get_name()}: must be a "
                f"{ {bool: 'boolean', float: 'number', int: 'integer', str: 'string'}[kind] }")
        values[name] = value

    def refuse_changes(changed):
        from rcl_interfaces.msg import SetParametersResult

        mine = [p.name for p in changed if p.name in defaults]
        if not mine:
            return SetParametersResult(successful=True)
        return SetParametersResult(successful=False, reason=(
            f"{node.get_name()} reads {', '.join(mine)} at start only: restart the node "
            "(or pass it in the parameter file) to change it"))

    node.add_on_set_parameters_callback(refuse_changes)
    return values


class StopFlag:
    """Set by SIGINT/SIGTERM (or by the node itself); the spin loop checks it."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self.requested = False

    def __bool__(self) -> bool:
        return self.requested

    def request(self, signum: int | None = None) -> None:
        self.signal = signum
        self.requested = True

    def install(self) -> None:
        """Install SIGINT and SIGTERM handlers that set the flag."""
        def handler(signum, _frame):
            self.request(signum)

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)


def init_ros(argv: Sequence[str] | None = None):
    """rclpy.init without rclpy's signal handlers; returns (context args, StopFlag)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    args = list(sys.argv if argv is None else argv)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag()
    stop.install()
    return args, stop


def make_executor(kind: str = "events"):
    """An executor: 'events' (rclpy.experimental.EventsExecutor, fast) or 'single'."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def spin_until(executor, stop: StopFlag, done: Callable[[], bool] | None = None,
               slice_s: float = SPIN_SLICE_S) -> None:
    """Spin ``executor`` until a signal arrives or ``done()`` becomes true."""
    import rclpy

    while not stop and rclpy.ok() and not (done is not None and done()):
        executor.spin_once(timeout_sec=slice_s)


def shutdown(node=None, executor=None) -> None:
    """Destroy the node and shut rclpy down, ignoring what is already gone."""
    import rclpy

    try:
        if executor is not None and node is not None:
            executor.remove_node(node)
    except Exception:  # noqa: BLE001 - best effort at exit
        pass
    try:
        if node is not None:
            node.destroy_node()
    except Exception:  # noqa: BLE001
        pass
    try:  # an EventsExecutor keeps the node's entities in the graph until shut down
        if executor is not None:
            executor.shutdown()
    except Exception:  # noqa: BLE001
        pass
    rclpy.try_shutdown()


def run_node(prog: str, argv: Sequence[str] | None, make_node: Callable,
             start_errors: tuple = (ValueError,), done: Callable | None = None,
             on_stopped: Callable | None = None, on_exit: Callable | None = None) -> int:
    """The whole life of one node process; the ``main()`` of every node.

    rclpy start-up (exit 2 if rcl refuses the command line or the parameter file),
    ``make_node(args)`` (exit 2 on one of ``start_errors``, whose message names the
    bad parameter), spin until a signal or ``done(node)``, then ``on_stopped(node,
    stop)`` (its return value is the exit code, default 0); ``on_exit(node)`` runs in
    the ``finally``, before shutdown.
    """
    args = list(sys.argv if argv is None else argv)
    try:
        args, stop = init_ros(args)
    except Exception as exc:  # noqa: BLE001 - rcl refuses the command line or the file
        print(f"{prog}: cannot start: {exc}", file=sys.stderr)
        return 2
    node = executor = None
    try:
        try:
            node = make_node(args)
        except start_errors as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        executor = make_executor(str(node.get_parameter("executor").value))
        executor.add_node(node)
        spin_until(executor, stop, done=None if done is None else (lambda: done(node)))
        code = on_stopped(node, stop) if on_stopped is not None else 0
        return int(code or 0)
    finally:
        if on_exit is not None and node is not None:
            on_exit(node)
        shutdown(node, executor)
