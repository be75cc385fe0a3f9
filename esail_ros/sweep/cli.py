"""``esail sweep CASE_OR_YAML``: a parameter sweep on a Dask cluster.

Exit status: 0 every run completed, 1 a run failed, 2 bad input (one line naming it),
130/143 interrupted (SIGINT/SIGTERM; the table of the runs finished so far is written).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

__all__ = ["build_sweep_parser", "sweep_main"]


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where SIGINT would be so the engine stops the same way."""


def build_sweep_parser(prog: str = "esail sweep") -> argparse.ArgumentParser:
    """Argument parser of ``esail sweep``."""
    ap = argparse.ArgumentParser(
        prog=prog,
        description="Run a case over a grid (--set) or a Latin hypercube (--sample/--range) "
                    "of ModelParameters values on a Dask cluster; one table of outcomes.")
    ap.add_argument("case", help="case letter A..J or a parameter file (YAML)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=V1,V2,...",
                    help="values of one parameter; several --set give their Cartesian product")
    ap.add_argument("--sample", type=int, default=None, metavar="N",
                    help="N Latin-hypercube points over the --range parameters")
    ap.add_argument("--range", action="append", default=[], metavar="NAME=LO:HI",
                    help="range of one parameter for --sample")
    ap.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")
    ap.add_argument("--until", default="wrap", metavar="wrap|length=L|time=T",
                    help="wrap: until the wrap or a cap (--max-time, --max-length; default "
                         "the time to deploy 20 km); length=L: until the deployed length "
                         "reaches L m; time=T: T s")
    ap.add_argument("--max-time", type=float, default=None, metavar="S",
                    help="cap of --until wrap, s of simulated time")
    ap.add_argument("--max-length", type=float, default=None, metavar="M",
                    help="cap of --until wrap, m of deployed tether (default 20000)")
    ap.add_argument("--dt", type=float, default=None, metavar="S", help="time step, s")
    ap.add_argument("--control", choices=["continuous", "sampled", "off"], default=None)
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="existing Dask scheduler (tcp://host:port); default a LocalCluster")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="LocalCluster worker processes (default: the core count)")
    ap.add_argument("--out", default="results/sweep", metavar="DIR",
                    help="table and run files (default: %(default)s)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _bad(message: str) -> int:
    print(f"esail sweep: error: {message}", file=sys.stderr)
    return 2


def sweep_main(argv: Sequence[str] | None = None) -> int:
    """``esail sweep CASE_OR_YAML [--set ...] [--sample N --range ...] [--out DIR]``.

    Returns
    -------
    int
        0 all runs completed, 1 a run failed, 2 bad input, 130/143 interrupted.
    """
    from esail_ros.model.parameters import ParameterError
    from esail_ros.sweep.spec import (
        SweepInputError,
        build_runs,
        grid_points,
        latin_hypercube,
        parse_range,
        parse_set,
        parse_until,
    )

    ap = build_sweep_parser()
    try:
        args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # argparse's own message is one line; keep its exit 2
        return int(exc.code or 0)
    try:
        until = parse_until(args.until)
        sets = [parse_set(s) for s in args.set]
        ranges = [parse_range(r) for r in args.range]
        if ranges and args.sample is None:
            raise SweepInputError("--range needs --sample N")
        if args.sample is not None and not ranges:
            raise SweepInputError("--sample needs at least one --range")
        for name, value in (("--dt", args.dt), ("--max-time", args.max_time),
                            ("--max-length", args.max_length)):
            if value is not None and not value > 0:
                raise SweepInputError(f"{name}: {value}: must be > 0")
        for name, value in (("--max-time", args.max_time), ("--max-length", args.max_length)):
            if value is not None and until.kind != "wrap":
                raise SweepInputError(f"{name} applies to --until wrap only")
        if args.max_time is not None and args.max_length is not None:
            raise SweepInputError("--max-time and --max-length: give one cap")
        if args.workers is not None and args.workers < 1:
            raise SweepInputError(f"--workers: {args.workers}: need at least 1")
        points = grid_points(sets)
        if args.sample is not None:
            lhs = latin_hypercube(ranges, args.sample, args.seed)
            clash = {n for n, _ in sets} & {n for n, _, _ in ranges}
            if clash:
                raise SweepInputError(f"--set and --range both give {sorted(clash)}")
            points = [{**g, **s} for g in points for s in lhs]
        runs = build_runs(args.case, points, until, args.max_time, args.dt, args.control,
                          max_length_m=args.max_length)
    except (SweepInputError, ParameterError) as exc:
        return _bad(str(exc))
    names = [n for n, _ in sets] + [n for n, _, _ in ranges]
    from esail_ros.sweep.engine import run_sweep, spec_meta

    meta = spec_meta(args.case, names, until.label(), dt_s=args.dt, control=args.control,
                     max_time_s=args.max_time, max_length_m=args.max_length,
                     seed=args.seed if ranges else None, sample=args.sample)

    terminated = []

    def _term(signum, frame):  # noqa: ARG001
        terminated.append(signum)
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, _term)
    try:
        result = run_sweep(runs, args.out, meta, scheduler=args.scheduler,
                           n_workers=args.workers, progress=not args.no_progress)
    except _Terminated:
        return 143
    except OSError as exc:  # scheduler unreachable and the like
        print(f"esail sweep: {exc}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{len(result.rows)} runs ({result.ran} run now, {result.skipped} done before, "
          f"{len(result.failed)} failed) in {result.wall_time_s:.1f} s")
    print(f"table: {result.table_path}  csv: {result.csv_path}")
    for rid in result.failed:
        row = next(r for r in result.rows if r["run_id"] == rid)
        print(f"failed {rid}: {row['error']}", file=sys.stderr)
    if result.interrupted:
        return 143 if terminated else 130
    return 1 if result.failed else 0
