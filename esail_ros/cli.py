"""`esail`: batch runs, launching the ROS service, live inspection, analysis.

    esail run CASE_OR_YAML [--duration S | --until wrap|length=L|time=T] [--dt S | --rtol R]
              [--control MODE] [--set NAME=V] [--out PATH]
    esail launch CASE_OR_YAML ...        the three nodes as processes (esail_ros.ros_tools)
    esail topic list | echo TOPIC | hz TOPIC
    esail jam J
    esail replay FILE.mcap [--rate R] [--loop] [--start-paused]   a recording, live again
    esail analyze INPUT... [--out DIR]
    esail study [CASES] [--out DIR]
    esail sweep CASE_OR_YAML [--set NAME=V1,V2] [--sample N --range NAME=LO:HI] [--out DIR]

Exit codes, the same for every command: 0 completed (end time or wrap), 1 the run
failed (step_failed, a node died), 2 bad input, 130/143 interrupted (SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from .model.parameters import ParameterError


def _until_duration(args: argparse.Namespace, overrides: dict) -> float | None:
    """The run's simulated time (s) from --duration or --until/--max-time/--max-length.

    Raises
    ------
    SweepInputError, ParameterError
        Conflicting options, or a case that cannot be loaded.
    """
    from .sweep.spec import SweepInputError, parse_until

    caps = {"--max-time": args.max_time, "--max-length": args.max_length}
    for name, value in [("--duration", args.duration), *caps.items()]:
        if value is not None and not value > 0:
            raise SweepInputError(f"{name}: {value}: must be > 0")
    if args.until is None:
        given = [n for n, v in caps.items() if v is not None]
        if given:
            raise SweepInputError(f"{given[0]} applies to --until wrap only")
        return args.duration
    if args.duration is not None:
        raise SweepInputError("--duration and --until: give one")
    rule = parse_until(args.until)
    if rule.kind != "wrap" and any(v is not None for v in caps.values()):
        raise SweepInputError("--max-time/--max-length apply to --until wrap only")
    if args.max_time is not None and args.max_length is not None:
        raise SweepInputError("--max-time and --max-length: give one cap")
    from .model.parameters import load_parameter_file

    params = load_parameter_file(args.case)
    if overrides:
        params = params.replace(**overrides)
    try:
        return rule.end_time_s(params, args.max_time, args.max_length)
    except ValueError as exc:  # length never reached: no deployment
        raise SweepInputError(f"--until: {exc}") from None


def _run(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="esail run", description="Run one case in batch (no ROS).")
    ap.add_argument("case", help="case letter A..J or a parameter file (YAML)")
    ap.add_argument("--duration", type=float, default=None, help="simulated time, s")
    steps = ap.add_mutually_exclusive_group()
    steps.add_argument("--dt", type=float, default=None, help="fixed integration step, s")
    steps.add_argument("--rtol", type=float, default=None,
                       help="adaptive steps at this relative tolerance (the cases' default: "
                            "adaptive at 1e-6)")
    ap.add_argument("--control", choices=["continuous", "sampled", "off"], default=None)
    ap.add_argument("--until", default=None, metavar="wrap|length=L|time=T",
                    help="instead of --duration: wrap, until the wrap or a cap (--max-time, "
                         "--max-length; default the time to deploy 20 km); length=L, until "
                         "L m are deployed; time=T, T s")
    ap.add_argument("--max-time", type=float, default=None, metavar="S",
                    help="cap of --until wrap, s of simulated time")
    ap.add_argument("--max-length", type=float, default=None, metavar="M",
                    help="cap of --until wrap, m of deployed tether (default 20000)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a model parameter for this run (several allowed), e.g. "
                         "thrust_law=feedback")
    ap.add_argument("--out", default=None,
                    help="result file (.npz; a .json summary goes beside), or an existing "
                         "directory for case_<X>.npz in it (default bags/case_<X>.npz)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    from .run_guard import OutputPathError, interruption_flag, result_path
    from .sweep.spec import SweepInputError, parse_set

    overrides = {}
    try:
        for text in args.set:
            name, values = parse_set(text)
            if len(values) != 1 or name in overrides:
                raise SweepInputError(f"--set: {text!r}: one value per parameter")
            overrides[name] = values[0]
        duration = _until_duration(args, overrides)
    except (SweepInputError, ParameterError) as exc:
        print(f"esail run: {exc}", file=sys.stderr)
        return 2
    if args.rtol is not None:
        overrides.update(step_control="adaptive", rtol=args.rtol)
    stem = args.case.upper() if len(args.case) == 1 else Path(args.case).stem
    try:  # before the physics is even imported: a bad --out costs nothing
        out = result_path(args.out or f"bags/case_{stem}.npz", stem)
    except OutputPathError as exc:
        print(f"esail run: {exc}", file=sys.stderr)
        return 2
    # SIGINT/SIGTERM from here on end the run at its next return from compiled code (an
    # output sample, about every 0.25 s of wall time), result written
    with interruption_flag() as interrupted:
        from .batch import run_case

        try:
            result = run_case(args.case, duration_s=duration, dt_s=args.dt,
                              control=args.control, out_path=out,
                              progress=not args.no_progress, stop=interrupted,
                              **overrides)
        except (ParameterError, OutputPathError) as exc:
            print(f"esail run: {exc}", file=sys.stderr)
            return 2
    print(json.dumps(result.summary, indent=2))
    print(f"result: {result.out_path}  summary: {result.out_path.with_suffix('.json')}")
    if interrupted:
        print(f"esail run: interrupted by {signal.Signals(interrupted.signum).name} at "
              f"t = {result.summary['stop_time_s']:.3f} s; the result so far is written",
              file=sys.stderr)
        return interrupted.exit_code
    return 0 if result.summary["stop_reason"] != "step_failed" else 1


def _delegate(module: str, func: str, argv: list[str]) -> int:
    import importlib

    mod = importlib.import_module(module)
    return int(getattr(mod, func)(argv) or 0)


COMMANDS = {
    "run": None,
    "launch": ("esail_ros.ros_tools.launch", "main"),
    "topic": ("esail_ros.ros_tools.topic", "main"),
    "jam": ("esail_ros.ros_tools.jam", "main"),
    "replay": ("esail_ros.ros_tools.replay", "main"),
    "analyze": ("esail_ros.analysis", "analyze_main"),
    "study": ("esail_ros.analysis", "study_main"),
    "sweep": ("esail_ros.sweep.cli", "sweep_main"),
}


def _terminated(signum: int, _frame) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """The ``esail`` command; returns the exit code (the table of the module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print(__doc__)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    cmd, rest = argv[0], argv[1:]
    # SIGTERM ends like Ctrl-C, without a traceback, where a command does not handle it
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
    try:
        if cmd == "run":
            return _run(rest)
        module, func = COMMANDS[cmd]
        return _delegate(module, func, rest)
    except KeyboardInterrupt:
        print(f"esail {cmd}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
