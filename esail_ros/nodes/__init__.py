"""Thin ROS 2 adapters around the shared model: simulator, controller, recorder.

Shared here: reading ``--ros-args --params-file`` from the command line, rclpy
start-up with our own SIGINT/SIGTERM handling, and the spin loop.

rclpy's own signal handlers are not used: with the EventsExecutor they leave
``spin()`` busy-looping after a signal. Each node instead spins in short slices
(`spin_until`) and stops on a flag set by a Python signal handler, so the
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


def _scalar(text: str) -> object:
    """A ``-p`` value as rcl reads it: integer, float, boolean, else a string."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false", "on", "off", "yes", "no"):
        return text.lower() in ("true", "on", "yes")
    return text.strip("'\"")


def _p_args(argv: Sequence[str]) -> list[tuple[str, str, str]]:
    """(node, name, value text) of every ``-p [node:]name:=value`` after ``--ros-args``
    (node '' when not qualified)."""
    out = []
    in_ros = False
    args = list(argv)
    for i, a in enumerate(args):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in ("-p", "--param") and i + 1 < len(args) and ":=" in args[i + 1]:
            key, value = args[i + 1].split(":=", 1)
            node, _, name = key.rpartition(":")
            out.append((node, name, value.strip()))
    return out


def _value_text(text: str) -> object:
    if text.startswith("[") and text.endswith("]"):
        return [_scalar(x.strip()) for x in text[1:-1].split(",") if x.strip()]
    return _scalar(text)


def p_overrides_from_argv(argv: Sequence[str], node_name: str) -> dict[str, object]:
    """The ``-p [NODE:]name:=value`` of the command line (after ``--ros-args``) that apply
    to ``node_name`` (unqualified, or qualified with its name), the last one of each name
    winning; values read as rcl reads them (a ``[...]`` list element by element)."""
    return {name: _value_text(text) for node, name, text in _p_args(argv)
            if not node or node.lstrip("/") in (node_name, "**")}


def namespace_from_argv(argv: Sequence[str], default: str) -> str:
    """The node namespace the command line gives (``-r __ns:=/NAME`` after
    ``--ros-args``), else ``default``."""
    ns = default
    in_ros = False
    args = list(argv)
    for i, a in enumerate(args):
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in ("-r", "--remap") and i + 1 < len(args):
            key, _, value = args[i + 1].partition(":=")
            if key in ("__ns", "__namespace") and value:
                ns = value
    return ns


def _plain(value: object) -> object:
    """A value read by PyYAML as rcl reads it: '1e-5' is a number for rcl; a list of
    numbers with any float in it is a double array."""
    if isinstance(value, str):
        return _scalar(value) if not isinstance(_scalar(value), bool) else value
    if isinstance(value, list):
        items = [_plain(x) for x in value]
        if any(isinstance(x, float) for x in items) and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in items):
            return [float(x) for x in items]
        return items
    return value


def bare_name_overrides(argv: Sequence[str], node_name: str,
                        default_namespace: str) -> tuple[dict[str, object], list[str]]:
    """Values for ``node_name`` that rcl would drop once the node has a namespace, and
    notes saying where they came from.

    rcl matches a parameter-file section ``esail_simulator:`` and ``-p
    esail_simulator:name:=value`` only to a node of that name in the root namespace;
    ours run in ``/esail`` (or ``-r __ns:=``). Such values are therefore applied here, as
    the node's own (the later file, then the -p, winning); the portable key of a file
    is ``/**/esail_simulator``. Empty in the root namespace (rcl applies them itself).
    """
    import yaml

    if namespace_from_argv(argv, default_namespace).strip("/") == "":
        return {}, []
    values: dict[str, object] = {}
    notes: list[str] = []
    for path in params_files_from_argv(argv):
        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError):
            continue  # rcl has refused it already, or will say why
        section = data.get(node_name) if isinstance(data, dict) else None
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if isinstance(params, dict) and params:
            values.update({k: _plain(v) for k, v in params.items()})
            notes.append(f"section '{node_name}' of {path}")
    qualified = [(name, text) for node, name, text in _p_args(argv) if node == node_name]
    for name, text in qualified:
        values[name] = _plain(_value_text(text))
    if qualified:
        notes.append(f"-p {node_name}:…")
    return values, notes


def log_bare_name_notes(node, notes: Sequence[str]) -> None:
    """Say which bare-name values `bare_name_overrides` applied to ``node``."""
    if notes:
        node.get_logger().info(
            f"applied to {node.get_fully_qualified_name()} as its own parameters: "
            + ", ".join(notes) + " (rcl matches a bare node name only in the root "
            f"namespace; the portable file key is '/**/{node.get_name()}')")


def ros_parameters(values: dict[str, object]) -> list:
    """rclpy Parameters of plain values (for a Node's ``parameter_overrides``)."""
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in values.items()]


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


def _ros_value(value: object) -> object:
    """A field's value as a ROS parameter value (a tuple is a double array)."""
    return [float(x) for x in value] if isinstance(value, tuple) else value


def _descriptor(name: str, value: object, tether_count: int):
    """Read-only, typed descriptor of model field ``name`` with its description and range."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    from esail_ros.model.parameters import DESCRIPTIONS, parameter_range

    d = ParameterDescriptor(description=DESCRIPTIONS.get(name, ""), read_only=True)
    bounds = parameter_range(name, tether_count)
    if bounds is not None and not isinstance(value, bool):
        lower, upper, exclusive = bounds
        if isinstance(value, int):
            d.integer_range = [IntegerRange(from_value=int(lower), to_value=int(upper), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lower),
                                                         to_value=float(upper), step=0.0)]
        if exclusive:
            d.additional_constraints = f"> {lower:g}"
    return d


def declare_model_parameters(node, argv: Sequence[str], fields: Sequence[str] | None = None):
    """Declare the model's fields (all, or ``fields``) as read-only parameters of
    ``node`` and return the ModelParameters built from their values.

    The values are what rcl resolved for this node from every ``--params-file`` (its
    ``/**`` section and its own) and ``-p``, in rcl's order; a field given nowhere takes
    the default of the case named by the ``case`` parameter (`base_parameters`). A
    wrong type or value raises `ParameterError` naming the parameter; an integer is
    taken for a float (``-p hub_mass_kg:=500``). Each parameter is first declared
    dynamically typed, to read whatever was given, then again with its type, its
    description and its range, holding the validated value.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    from esail_ros.model.parameters import (
        ParameterError,
        base_parameters,
        check_type,
        field_names,
        parameters_from_dict,
    )

    def given(name: str, default: object) -> object:
        node.declare_parameter(name, _ros_value(default),
                               ParameterDescriptor(dynamic_typing=True))
        value = node.get_parameter(name).value
        node.undeclare_parameter(name)
        # rclpy gives arrays as array.array or numpy: a list, for the loader's checks
        return list(value) if hasattr(value, "__len__") and not isinstance(value, str) \
            else value

    # rcl keeps a value of another type given earlier (a file's double under a later
    # -p string) and rclpy then reads the earlier one: the override would be lost
    # silently, so a -p of the wrong type is refused here, naming it
    for name, value in p_overrides_from_argv(argv, node.get_name()).items():
        if name in field_names():
            check_type(name, value)
    wanted = list(field_names() if fields is None else fields)
    if "case" not in wanted:
        wanted.insert(0, "case")
    case = given("case", "")
    if not isinstance(case, str):
        raise ParameterError(f"parameter 'case' = {case!r} of {node.get_name()}: must be a "
                             "string")
    base = base_parameters(case)
    raw = {name: given(name, getattr(base, name)) for name in wanted if name != "case"}
    raw["case"] = base.case
    source = f"the parameters of {node.get_name()}"
    params = parameters_from_dict(raw, source=source, base=base)
    for name in wanted:
        value = _ros_value(getattr(params, name))
        node.declare_parameter(name, value, _descriptor(name, value, params.tether_count),
                               ignore_override=True)
    return params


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
    """Spin ``executor`` until a signal arrives or ``done()`` becomes true.

    Each slice is one ``spin_until_future_complete`` on a future that nothing completes,
    ``slice_s`` long: the executor dispatches every event of the slice without coming
    back to this loop between them (with the EventsExecutor, 12-24 us less CPU a
    callback than a ``spin_once`` and the checks per event, measured on this machine;
    composed Case E 30 s: 2363-2833 against 2903-2963 us CPU a control tick, same hour).
    The flags are checked between slices, so a stop is seen within ``slice_s``, as
    with ``spin_once(slice_s)``.
    """
    import rclpy
    from rclpy.task import Future

    while not stop and rclpy.ok() and not (done is not None and done()):
        executor.spin_until_future_complete(Future(), timeout_sec=slice_s)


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
