"""Command-line front ends: ``esail analyze`` and ``esail study``.

Both are plain functions of ``argv`` returning an exit status, so that
``esail_ros.cli`` only dispatches to them:

* :func:`analyze_main`: ``esail analyze INPUT... [--out DIR]``;
* :func:`study_main`: ``esail study [CASES] [--out DIR] [--duration S]
  [--dt S] [--jobs N] [--scheduler ADDRESS]``, or ``esail study deployment [--out DIR]``
  (:mod:`esail_ros.analysis.deployment`).

Exit status: 0 on success, 2 when an input or an argument is refused (the
message names the file or the argument), 1 when a study case failed.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

__all__ = ["analyze_main", "study_main", "build_analyze_parser", "build_study_parser"]


def _lengths(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--lengths: not numbers: {text!r}") from exc
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"--lengths: need positive lengths in m, got {text!r}")
    return values


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def build_analyze_parser(prog: str = "esail analyze") -> argparse.ArgumentParser:
    """Argument parser of ``esail analyze``."""
    from esail_ros.analysis.plots import FIGURES, SNAPSHOT_COUNT

    ap = argparse.ArgumentParser(
        prog=prog,
        description=(
            "Plots and a summary table from MCAP recordings of the service and/or batch "
            "result files (NPZ) of `esail run`. Several inputs are overlaid."
        ),
    )
    ap.add_argument(
        "inputs", nargs="+", metavar="INPUT",
        help="recording (.mcap), result (.npz), or one sweep directory (esail sweep --out)",
    )  # fmt: skip
    ap.add_argument(
        "--out", default=None, metavar="DIR",
        help="output directory for the PNG figures and summary.md/.csv (default: "
        "results/analysis; for a sweep directory: the map goes into it)",
    )  # fmt: skip
    ap.add_argument("--x", default=None, help="sweep map: x parameter (default: first swept)")
    ap.add_argument("--y", default=None, help="sweep map: y parameter (default: second swept)")
    ap.add_argument(
        "--metric", default="length",
        help="sweep map: length (deployed length at the stop), libration (max in-plane), "
        "or a numeric column of the table (default: %(default)s)",
    )  # fmt: skip
    ap.add_argument(
        "--lengths", type=_lengths, default=None, metavar="L1,L2,...",
        help="deployed lengths (m) of the libration table (default: 110,130,160)",
    )  # fmt: skip
    ap.add_argument(
        "--snapshots", type=int, default=SNAPSHOT_COUNT, metavar="K",
        help="instants shown in the geometry figures (default: %(default)s)",
    )  # fmt: skip
    ap.add_argument(
        "--figures", default=None, metavar="NAME,...",
        help=f"subset of figures (default: all of {', '.join(FIGURES)})",
    )  # fmt: skip
    return ap


def _print_warnings(caught: Sequence[warnings.WarningMessage], stream) -> None:
    seen = set()
    for w in caught:
        text = str(w.message)
        if text not in seen:
            seen.add(text)
            print(f"warning: {text}", file=stream)


def analyze_main(argv: Sequence[str] | None = None) -> int:
    """``esail analyze INPUT... [--out DIR]``: figures and summary table.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after ``analyze``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 on success, 2 if an input is refused.
    """
    from esail_ros.analysis import plots
    from esail_ros.analysis.reader import InputFormatError, read_runs
    from esail_ros.analysis.summary import DEFAULT_LENGTHS_M, summary_markdown, write_summary

    ap = build_analyze_parser()
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    from esail_ros.analysis.sweep_map import is_sweep_dir

    if len(args.inputs) == 1 and is_sweep_dir(args.inputs[0]):
        return _sweep_map_main(args)
    names = None
    if args.figures:
        names = [n.strip() for n in args.figures.split(",") if n.strip()]
        unknown = [n for n in names if n not in plots.FIGURES]
        if unknown:
            ap.error(f"--figures: unknown {unknown}; known: {', '.join(plots.FIGURES)}")
    if args.snapshots < 1:
        ap.error("--snapshots: need at least 1")
    lengths = args.lengths or list(DEFAULT_LENGTHS_M)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            runs = read_runs(args.inputs)
        except InputFormatError as exc:
            _print_warnings(caught, sys.stderr)
            print(f"esail analyze: error: {exc}", file=sys.stderr)
            return 2
    _print_warnings(caught, sys.stderr)
    out = Path(args.out or "results/analysis")
    written = plots.plot_all(runs, out, names=names, snapshot_count=args.snapshots)
    md, csv_path = write_summary(runs, out, lengths)
    print(summary_markdown(runs, lengths))
    for path in list(written.values()) + [md, csv_path]:
        print(f"wrote {path}")
    return 0


def _sweep_map_main(args: argparse.Namespace) -> int:
    """The heat map of a sweep directory (``esail analyze SWEEP_DIR``)."""
    from esail_ros.analysis.sweep_map import plot_sweep_map

    out = None
    if args.out:
        out = Path(args.out) / f"map_{args.metric}.png"
    try:
        data = plot_sweep_map(args.inputs[0], out, x=args.x, y=args.y, metric=args.metric)
    except ValueError as exc:
        print(f"esail analyze: error: {exc}", file=sys.stderr)
        return 2
    print(f"map of {data.metric} over {data.x} x {data.y}: {data.values.shape[1]} x "
          f"{data.values.shape[0]} cells, {int(data.failed.sum())} with a failed run")
    print(f"wrote {data.path}")
    return 0


def build_study_parser(prog: str = "esail study") -> argparse.ArgumentParser:
    """Argument parser of ``esail study``."""
    ap = argparse.ArgumentParser(
        prog=prog,
        description=(
            "Run the paper's cases in batch through the sweep engine (a LocalCluster or "
            "--scheduler) and write one Markdown report (figures and summary table): A, "
            "B vs C, D vs E, E-I, E vs J. `esail study deployment --help`: the deployment "
            "report."
        ),
    )
    ap.add_argument(
        "cases", nargs="*", metavar="CASES",
        help="case letters, e.g. A-J (default), BCE or B,C,E",
    )  # fmt: skip
    ap.add_argument(
        "--out", default="results/study", metavar="DIR",
        help="report, figures and result files (default: %(default)s)",
    )  # fmt: skip
    ap.add_argument(
        "--duration",
        type=_positive,
        default=None,
        metavar="S",
        help="simulated time per case, s (default: the case's T_end)",
    )
    ap.add_argument(
        "--dt", type=_positive, default=None, metavar="S", help="time step, s (default: the case's)"
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="parallel processes (default: os.cpu_count())",
    )
    ap.add_argument(
        "--control",
        choices=("continuous", "sampled"),
        default=None,
        help="control law of the batch runs (default: the case's, the paper's continuous PD)",
    )
    ap.add_argument(
        "--lengths",
        type=_lengths,
        default=None,
        metavar="L1,L2,...",
        help="deployed lengths (m) of the libration table (default: 110,130,160)",
    )
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="reuse result files already in DIR/runs instead of running again",
    )
    ap.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="run on an existing Dask scheduler (tcp://host:port); default a LocalCluster",
    )  # fmt: skip
    ap.add_argument(
        "--no-figures", action="store_true", help="tables only, no figures (faster)",
    )  # fmt: skip
    return ap  # fmt: skip


def study_main(argv: Sequence[str] | None = None) -> int:
    """``esail study [CASES] [--out DIR] [--duration S] [--dt S] [--jobs N]``.

    Returns
    -------
    int
        0 if every case ran, 1 if a case failed, 2 on a bad argument.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["deployment"]:  # the deployment report, its own options
        from esail_ros.analysis.deployment import deployment_main

        return deployment_main(argv[1:])
    from esail_ros.analysis.study import parse_cases, run_study
    from esail_ros.analysis.summary import DEFAULT_LENGTHS_M

    ap = build_study_parser()
    args = ap.parse_args(argv)
    try:
        cases = parse_cases(args.cases or None)
    except ValueError as exc:
        ap.error(str(exc))
    if args.jobs is not None and args.jobs < 1:
        ap.error("--jobs: need at least 1")
    result = run_study(
        cases,
        out_dir=args.out,
        duration_s=args.duration,
        dt_s=args.dt,
        control=args.control,
        jobs=args.jobs,
        lengths_m=args.lengths or list(DEFAULT_LENGTHS_M),
        reuse=args.reuse,
        scheduler=args.scheduler,
        figures=not args.no_figures,
    )
    return 0 if all(oc.ok for oc in result.outcomes) else 1
