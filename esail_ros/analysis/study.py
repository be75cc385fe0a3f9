"""The paper's case study: run cases in batch in parallel, then one report.

:func:`run_study` runs the chosen cases (default A..J) through the sweep engine
(:func:`esail_ros.sweep.engine.run_sweep`: a LocalCluster of worker processes, or
a Dask scheduler), prints a progress line as each case finishes, then writes
``report.md`` with the figures embedded and the summary table, organised as the
paper's study:

* A: validation (no deployment: the spin is held and the remote units
  co-rotate);
* B vs C: no thrust, one element against many (the tethers lag and wrap);
* D vs E: tangential thrust, one element against many (flexural modes);
* E..I: deployment speed and thrust;
* E vs J: a jammed tether.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from esail_ros.analysis.plots import plot_all
from esail_ros.analysis.reader import RunSeries, read_batch_result
from esail_ros.analysis.summary import DEFAULT_LENGTHS_M, summary_markdown, write_summary
from esail_ros.sweep.spec import RunSpec, StopRule, build_runs

__all__ = [
    "ALL_CASES",
    "CaseOutcome",
    "STUDY_SECTIONS",
    "StudySection",
    "parse_cases",
    "run_cases",
    "run_study",
    "write_report",
]

ALL_CASES: tuple[str, ...] = tuple("ABCDEFGHIJ")


@dataclass(frozen=True)
class StudySection:
    """One comparison of the study: which cases, which figures, what to see."""

    key: str
    title: str
    cases: tuple[str, ...]
    figures: tuple[str, ...]
    text: str


#: The paper's study, in order. Figures are keys of plots.FIGURES.
STUDY_SECTIONS: tuple[StudySection, ...] = (
    StudySection(
        "A",
        "Case A: validation (no deployment, no thrust)",
        ("A",),
        ("spin_vs_time", "libration_vs_time", "hub", "solver"),
        "With nothing deployed, the PD controller should hold the hub spin at 0.48 deg/s "
        "and the remote units should co-rotate with it (their spin velocity on the hub's, "
        "libration near zero). The solver panel shows the cost per step: the paper reports "
        "at most 18 Newton iterations and a residual below 1e-10 for this case.",
    ),
    StudySection(
        "BC",
        "Cases B and C: deployment at 0.2 m/s without thrust, one element against many",
        ("B", "C"),
        ("libration_vs_time", "libration_vs_length", "geometry", "tether_shape"),
        "Without thrust the Coriolis force of reel-out makes every tether lag more and more "
        "(α growing negative) until it wraps past 90° and the run stops. The paper finds B "
        "(one element) and C (many) close to each other; the shape figure shows how much "
        "the many-element tether bends where the one-element tether cannot.",
    ),
    StudySection(
        "DE",
        "Cases D and E: deployment with 0.005 N tangential thrust, one element against many",
        ("D", "E"),
        ("libration_vs_length", "tension", "tether_shape", "spin_vs_length"),
        "The constant tangential thrust cancels most of the Coriolis force: both cases "
        "should reach about 160 m with an in-plane libration of the order of a degree "
        "(lagging). E, with elements inserted every 20 m, shows flexural modes (ripples in "
        "α and in the tension, a bent tether in the shape figure) that D cannot.",
    ),
    StudySection(
        "EI",
        "Cases E to I: deployment speed and thrust",
        ("E", "F", "G", "H", "I"),
        ("libration_vs_length", "spin_vs_length", "tension"),
        "F (0.1 m/s) and G (0.4 m/s) change the deployment speed at 0.005 N; H (0.010 N) and "
        "I (0.002 N) change the thrust at 0.2 m/s. The paper finds that both change the "
        "libration substantially: compare the lag at equal deployed lengths in the table.",
    ),
    StudySection(
        "EJ",
        "Cases E and J: tether 1 jams at 100 s",
        ("E", "J"),
        ("tension", "spin_vs_time", "libration_vs_time", "deployment"),
        "At the jam tether 1 stops reeling and loses its thrust: its tension and remote-unit "
        "spin velocity should change sharply at t = 100 s (dotted line) while tethers 2..4 "
        "behave as in E.",
    ),
)


@dataclass
class CaseOutcome:
    """What one batch run of the study produced."""

    case: str
    result_path: Path
    ok: bool
    message: str = ""
    stop_reason: str | None = None
    stop_time_s: float = math.nan
    wall_time_s: float = math.nan
    real_time_factor: float = math.nan
    reused: bool = False


@dataclass
class StudyResult:
    """Outcome of :func:`run_study`."""

    report_path: Path
    outcomes: list[CaseOutcome]
    runs: list[RunSeries] = field(default_factory=list)
    wall_time_s: float = math.nan


def parse_cases(spec: str | Sequence[str] | None) -> list[str]:
    """Case letters from ``"A-J"``, ``"BCE"``, ``"B,C,E"`` or a list of these.

    Parameters
    ----------
    spec : str, sequence of str or None
        ``None`` or empty means every case A..J.

    Returns
    -------
    list of str
        Upper-case letters in the order given, without repeats.

    Raises
    ------
    ValueError
        On a letter outside A..J or a malformed range.
    """
    if spec is None:
        return list(ALL_CASES)
    parts = [spec] if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for part in parts:
        for token in part.replace(",", " ").split():
            token = token.upper()
            if len(token) == 3 and token[1] == "-":
                a, b = token[0], token[2]
                if a not in ALL_CASES or b not in ALL_CASES or a > b:
                    raise ValueError(f"cases: bad range {token!r} (use e.g. A-J)")
                letters = [c for c in ALL_CASES if a <= c <= b]
            else:
                letters = list(token)
                bad = [c for c in letters if c not in ALL_CASES]
                if bad:
                    raise ValueError(f"cases: unknown case {''.join(bad)!r} (known: A..J)")
            for c in letters:
                if c not in out:
                    out.append(c)
    return out or list(ALL_CASES)


def _case_run(case: str, duration_s: float | None, dt_s: float | None,
              control: str | None) -> RunSpec:
    """The sweep engine's RunSpec of one study case (its own end time unless duration_s).

    Raises
    ------
    ValueError
        The case cannot be loaded (ParameterError, a missing file).
    """
    from esail_ros.model.parameters import load_parameter_file

    try:
        end = duration_s if duration_s is not None else load_parameter_file(case).end_time_s
    except OSError as exc:
        raise ValueError(f"{type(exc).__name__}: {exc}") from None
    return build_runs(case, [{}], StopRule("time", float(end)), dt_s=dt_s, control=control)[0]


def run_cases(
    cases: Sequence[str],
    out_dir: str | Path,
    duration_s: float | None = None,
    dt_s: float | None = None,
    control: str | None = None,
    jobs: int | None = None,
    reuse: bool = False,
    stream: TextIO | None = None,
    scheduler: str | None = None,
) -> list[CaseOutcome]:
    """Run cases in batch through the sweep engine, one progress line per case.

    Parameters
    ----------
    cases : sequence of str
        Case letters (or parameter-file paths).
    out_dir : str or Path
        The sweep directory: the table ``sweep.parquet``/``.csv`` and the result files
        ``runs/<run_id>.npz`` (+ ``.json``).
    duration_s, dt_s : float, optional
        Override the cases' T_end and step, s.
    control : str, optional
        ``"continuous"`` or ``"sampled"``; default: the case's.
    jobs : int, optional
        LocalCluster worker processes; default ``os.cpu_count()`` (at most one per case).
    reuse : bool
        Keep an existing result file of a case (same case, duration, step and control)
        instead of running it again.
    stream : text stream, optional
        Where progress lines go; default ``sys.stdout``.
    scheduler : str, optional
        Address of a Dask scheduler to run on instead of a LocalCluster.

    Returns
    -------
    list of CaseOutcome
        In the order of ``cases``.
    """
    from esail_ros.sweep.engine import RUNS_DIR, run_sweep

    stream = stream or sys.stdout
    out = Path(out_dir)
    runs_dir = out / RUNS_DIR
    total = len(cases)
    outcomes: dict[str, CaseOutcome] = {}
    specs: dict[str, RunSpec] = {}
    for case in cases:
        try:
            specs[case] = _case_run(case, duration_s, dt_s, control)
        except ValueError as exc:  # a case that cannot be loaded must not stop the study
            outcomes[case] = CaseOutcome(case, runs_dir, ok=False, message=str(exc))
    done = 0
    for case, oc in outcomes.items():
        done += 1
        print(f"[{done}/{total}] case {case}: FAILED ({oc.message})", file=stream, flush=True)
    todo = []
    for case, spec in specs.items():
        npz, js = runs_dir / f"{spec.run_id}.npz", runs_dir / f"{spec.run_id}.json"
        if reuse and npz.exists() and js.exists():
            done += 1
            print(f"[{done}/{total}] case {case}: reusing {npz}", file=stream, flush=True)
        else:  # not reused: run again (the engine would skip a finished run)
            npz.unlink(missing_ok=True)
            js.unlink(missing_ok=True)
            todo.append(case)
    if todo:
        where = scheduler or f"{min(jobs or os.cpu_count() or 1, len(todo))} process(es)"
        print(f"running {len(todo)} case(s) on {where}: {' '.join(todo)}", file=stream,
              flush=True)
    case_of = {spec.run_id: case for case, spec in specs.items()}
    t_start = time.perf_counter()

    def progress_line(row: dict) -> None:
        nonlocal done
        done += 1
        case = case_of[row["run_id"]]
        elapsed = time.perf_counter() - t_start
        if row["status"] == "ok":
            print(f"[{done}/{total}] case {case}: {row['stop_reason']} at t = "
                  f"{row['stop_time_s']:.1f} s, wall {row['wall_time_s']:.1f} s, "
                  f"RTF {row['real_time_factor']:.2f} [{elapsed:.0f} s elapsed]",
                  file=stream, flush=True)
        else:
            print(f"[{done}/{total}] case {case}: FAILED ({row['error']}) "
                  f"[{elapsed:.0f} s elapsed]", file=stream, flush=True)

    rows: dict[str, dict] = {}
    if specs:
        n_workers = max(1, min(int(jobs or os.cpu_count() or 1), max(1, len(todo))))
        meta = {"report": "study", "swept": [], "cases": list(specs)}
        result = run_sweep(list(specs.values()), out, meta, scheduler=scheduler,
                           n_workers=n_workers, progress=False, on_row=progress_line)
        rows = {r["run_id"]: r for r in result.rows}
    for case, spec in specs.items():
        row = rows.get(spec.run_id)
        path = runs_dir / f"{spec.run_id}.npz"
        if row is None or row["status"] != "ok":
            outcomes[case] = CaseOutcome(case, path, ok=False,
                                         message=(row or {}).get("error") or "not run")
            continue
        outcomes[case] = CaseOutcome(
            case, path, ok=True, stop_reason=row["stop_reason"],
            stop_time_s=float(row["stop_time_s"]), wall_time_s=float(row["wall_time_s"]),
            real_time_factor=float(row["real_time_factor"] or math.nan),
            reused=case not in todo)
    return [outcomes[c] for c in cases]


def _rel(path: Path, base: Path) -> str:
    return os.path.relpath(path, base).replace(os.sep, "/")


def write_report(
    runs: Sequence[RunSeries],
    out_dir: str | Path,
    lengths_m: Sequence[float] = DEFAULT_LENGTHS_M,
    header_lines: Sequence[str] = (),
    failures: Sequence[CaseOutcome] = (),
    sections: Sequence[StudySection] = STUDY_SECTIONS,
    figures: bool = True,
) -> Path:
    """Write ``report.md`` (figures in ``figures/``) and the summary table.

    ``figures=False`` writes the tables without drawing. Sections whose cases are all
    missing are left out; a section missing
    some of its cases is drawn with the others and says which are missing.

    Returns
    -------
    Path
        The report file.
    """
    out = Path(out_dir)
    figdir = out / "figures"
    by_case = {(r.case or r.label).upper(): r for r in runs}
    lines = ["# E-sail radial deployment: case study", ""]
    lines += list(header_lines)
    if header_lines:
        lines.append("")
    for oc in failures:
        lines.append(f"**Case {oc.case} failed**: {oc.message}")
    if failures:
        lines.append("")
    lines += ["## Summary of all runs", "", summary_markdown(runs, lengths_m)]
    _, csv_path = write_summary(runs, out, lengths_m)
    lines += [f"Machine-readable: [{csv_path.name}]({_rel(csv_path, out)}).", ""]
    for sec in sections:
        present = [by_case[c] for c in sec.cases if c in by_case]
        if not present:
            continue
        missing = [c for c in sec.cases if c not in by_case]
        lines += [f"## {sec.title}", "", sec.text, ""]
        if missing:
            lines += [f"*Not run: {', '.join(missing)}.*", ""]
        lines += [summary_markdown(present, lengths_m)]
        if not figures:
            continue
        figs = plot_all(present, figdir, prefix=f"{sec.key}_", names=sec.figures)
        for name, path in figs.items():
            lines += [f"![{sec.key}: {name}]({_rel(path, out)})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def _timing_line(out: Path, outcomes: Sequence[CaseOutcome], t_runs_s: float, jobs) -> str:
    """How long the batch runs took; kept in ``study.json`` for a later --reuse."""
    record = out / "study.json"
    if outcomes and all(oc.reused for oc in outcomes):
        try:
            earlier = json.loads(record.read_text())
            return (
                f"Result files reused from {out / 'runs'}; when they ran, the batch runs took "
                f"{earlier['batch_wall_time_s']:.0f} s of wall time in all "
                f"({earlier['jobs']} processes)."
            )
        except (OSError, ValueError, KeyError):
            return f"Result files reused from {out / 'runs'}."
    record.write_text(
        json.dumps(
            {
                "batch_wall_time_s": t_runs_s,
                "jobs": jobs or os.cpu_count(),
                "cases": {
                    oc.case: {"ok": oc.ok, "wall_time_s": oc.wall_time_s, "reused": oc.reused}
                    for oc in outcomes
                },
            },
            indent=2,
        )
    )
    return (
        f"Batch runs took {t_runs_s:.0f} s of wall time in all (the real-time factor of "
        "each run is in the table, its wall time in summary.csv)."
    )


def run_study(
    cases: Sequence[str] | None = None,
    out_dir: str | Path = "results/study",
    duration_s: float | None = None,
    dt_s: float | None = None,
    control: str | None = None,
    jobs: int | None = None,
    lengths_m: Sequence[float] = DEFAULT_LENGTHS_M,
    reuse: bool = False,
    stream: TextIO | None = None,
    runner: Callable[..., list[CaseOutcome]] = run_cases,
    scheduler: str | None = None,
    figures: bool = True,
) -> StudyResult:
    """Run the study and write its report.

    Parameters
    ----------
    cases : sequence of str, optional
        Case letters; default A..J.
    out_dir : str or Path
        Report, figures and result files (``runs/``) go here.
    duration_s, dt_s : float, optional
        Override T_end and the step of every case, s.
    control : str, optional
        ``"continuous"`` or ``"sampled"``; default: the case's.
    jobs : int, optional
        Parallel worker processes; default ``os.cpu_count()``.
    lengths_m : sequence of float
        Deployed lengths of the libration table, m.
    reuse : bool
        Reuse result files already in ``out_dir/runs``.
    stream : text stream, optional
        Progress output; default ``sys.stdout``.
    runner : callable
        Runs the cases (the default :func:`run_cases`).
    scheduler : str, optional
        Dask scheduler address; default a LocalCluster of ``jobs`` processes.
    figures : bool
        Draw the figures (False: the report's tables only, much faster).

    Returns
    -------
    StudyResult
    """
    stream = stream or sys.stdout
    chosen = list(cases) if cases else list(ALL_CASES)
    out = Path(out_dir)
    t0 = time.perf_counter()
    outcomes = runner(
        chosen,
        out,
        duration_s=duration_s,
        dt_s=dt_s,
        control=control,
        jobs=jobs,
        reuse=reuse,
        stream=stream,
        scheduler=scheduler,
    )
    t_runs = time.perf_counter() - t0
    runs: list[RunSeries] = []
    failures = [oc for oc in outcomes if not oc.ok]
    for oc in outcomes:
        if not oc.ok:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = read_batch_result(oc.result_path, label=oc.case)
        run.case = run.case or oc.case
        run.label = oc.case
        runs.append(run)
    header = [
        f"Cases: {' '.join(chosen)}; duration: "
        f"{'case default' if duration_s is None else f'{duration_s:g} s'}; step: "
        f"{'case default' if dt_s is None else f'{dt_s:g} s'}; "
        f"control: {control or 'case default'}; "
        f"runs on: {scheduler or f'a LocalCluster of {jobs or os.cpu_count()} processes'} "
        "(the sweep engine).",
        _timing_line(out, outcomes, t_runs, jobs),
    ]
    report = write_report(runs, out, lengths_m, header_lines=header, failures=failures,
                          figures=figures)
    total = time.perf_counter() - t0
    print(f"report: {report} ({total:.0f} s in all)", file=stream, flush=True)
    return StudyResult(report_path=report, outcomes=outcomes, runs=runs, wall_time_s=total)
