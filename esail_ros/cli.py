"""`esail`: batch runs, launching the ROS service, live inspection, analysis.

    esail run CASE_OR_YAML [--duration S] [--dt S] [--control MODE] [--out PATH]
    esail launch CASE_OR_YAML ...        the three nodes as processes (esail_ros.ros_tools)
    esail topic list | echo TOPIC | hz TOPIC
    esail jam J
    esail analyze INPUT... [--out DIR]
    esail study [CASES] [--out DIR]
    esail sweep CASE_OR_YAML [--set NAME=V1,V2] [--sample N --range NAME=LO:HI] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .model.parameters import ParameterError


def _run(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="esail run", description="Run one case in batch (no ROS).")
    ap.add_argument("case", help="case letter A..J or a parameter file (YAML)")
    ap.add_argument("--duration", type=float, default=None, help="simulated time, s")
    ap.add_argument("--dt", type=float, default=None, help="integration step, s")
    ap.add_argument("--control", choices=["continuous", "sampled", "off"], default=None)
    ap.add_argument("--out", default=None, help="result file (.npz); a .json summary goes beside")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    from .batch import run_case

    try:
        stem = args.case.upper() if len(args.case) == 1 else Path(args.case).stem
        out = args.out or f"bags/case_{stem}.npz"
        result = run_case(args.case, duration_s=args.duration, dt_s=args.dt,
                          control=args.control, out_path=out, progress=not args.no_progress)
    except ParameterError as exc:
        print(f"esail run: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result.summary, indent=2))
    print(f"result: {result.out_path}  summary: {result.out_path.with_suffix('.json')}")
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
    "analyze": ("esail_ros.analysis", "analyze_main"),
    "study": ("esail_ros.analysis", "study_main"),
    "sweep": ("esail_ros.sweep.cli", "sweep_main"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print(__doc__)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "run":
        return _run(rest)
    module, func = COMMANDS[cmd]
    return _delegate(module, func, rest)


if __name__ == "__main__":
    sys.exit(main())
