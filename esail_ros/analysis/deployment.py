"""The deployment report (``esail study deployment``, issue #12 item 5).

Three questions the paper's 750-s cases leave open, each answered by runs to their real
end, all submitted at once through the sweep engine (:func:`esail_ros.sweep.engine.
run_sweep`: a LocalCluster or ``--scheduler``; a rerun skips the runs already done):

* **Constant thrust:** where Case D (one element) and Case E (elements of 20 m) really
  wrap, against the paper's straight-line extrapolations, 7,515 m and 9,104 m.
* **Speed × thrust map:** the deployed length at the wrap (or at the cap) over a grid of
  ``deploy_speed_m_s`` × ``thrust_n`` around Case D, drawn by the sweep map.
* **Feedback law** (``thrust_law: feedback``, docs/model.md §17): Case D's parameters to
  target lengths (2,000 m and 20 km) without wrap, and Case E's (multi-element) to
  1,000 m.

Step and control: every run uses steps of ``dt_s`` (0.2 s by default) with the sampled
attitude law at the same period. tests/control/test_thrust.py shows that these settings
give Case D's wrap at 1,521.44 m, against 1,521.16 m at dt 0.01 s with the paper's
continuous law: the libration evolves over thousands of seconds.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from esail_ros.sweep.engine import RUNS_DIR, run_sweep, write_table
from esail_ros.sweep.spec import RunSpec, StopRule, build_runs

__all__ = ["PAPER_WRAP_LENGTH_M", "DeploymentSettings", "DeploymentReport",
           "run_deployment_report", "deployment_main"]

#: The paper's straight-line extrapolations of the wrap (m), Case D and Case E
PAPER_WRAP_LENGTH_M = {"D": 7515.0, "E": 9104.0}
#: The paper's Table 4 points for Case D that its 7,515 m extrapolates: (m, deg)
PAPER_D_POINTS = ((110.0, 1.14), (160.0, 1.74))


@dataclass(frozen=True)
class DeploymentSettings:
    """What the report runs. Lengths in m, speeds in m/s, thrusts in N, times in s."""

    dt_s: float = 0.2
    wrap_cap_m: float = 3000.0  # cap of the constant-thrust runs (--until wrap)
    constant_cases: tuple[str, ...] = ("D", "E")
    map_speeds_m_s: tuple[float, ...] = (0.1, 0.2, 0.4)
    map_thrusts_n: tuple[float, ...] = (0.002, 0.005, 0.01)
    map_cap_m: float = 2000.0  # cap of the map's runs (--until wrap)
    feedback_lengths_m: tuple[float, ...] = (2000.0, 20000.0)  # one element (Case D)
    multi_feedback_length_m: float | None = 1000.0  # Case E; None: not run
    multi_feedback_element_m: float = 100.0  # element length of that run

    def describe(self) -> str:
        """One Markdown paragraph with the settings (quoted at the top of the report)."""
        multi = ("not run" if self.multi_feedback_length_m is None else
                 f"Case E to {self.multi_feedback_length_m:g} m with "
                 f"{self.multi_feedback_element_m:g}-m elements")
        return (f"Settings: step dt = {self.dt_s:g} s, sampled attitude law at the same "
                f"period (`--dt {self.dt_s:g} --control sampled`); constant-thrust runs "
                f"`--until wrap` capped at {self.wrap_cap_m:g} m; map runs capped at "
                f"{self.map_cap_m:g} m; feedback: Case D to "
                f"{' and '.join(f'{L:g}' for L in self.feedback_lengths_m)} m, "
                f"{multi}. Output samples and snapshots scale with the run's length "
                "(`batch.scaled_intervals`).")


@dataclass
class DeploymentReport:
    """Outcome of :func:`run_deployment_report`: the report, its tables as rows."""

    report_path: Path
    constant: list[dict[str, Any]]
    grid: list[dict[str, Any]]
    feedback: list[dict[str, Any]]
    failed: list[str] = field(default_factory=list)
    wall_time_s: float = math.nan


def _runs(settings: DeploymentSettings) -> dict[str, list[RunSpec]]:
    dt, ctl = settings.dt_s, "sampled"
    wrap = StopRule("wrap")
    constant = [r for case in settings.constant_cases
                for r in build_runs(case, [{"thrust_law": "constant"}], wrap, dt_s=dt,
                                    control=ctl, max_length_m=settings.wrap_cap_m)]
    grid = build_runs("D", [{"deploy_speed_m_s": v, "thrust_n": f}
                            for v in settings.map_speeds_m_s for f in settings.map_thrusts_n],
                      wrap, dt_s=dt, control=ctl, max_length_m=settings.map_cap_m)
    feedback = [r for length in settings.feedback_lengths_m
                for r in build_runs("D", [{"thrust_law": "feedback"}],
                                    StopRule("length", length), dt_s=dt, control=ctl)]
    if settings.multi_feedback_length_m is not None:
        feedback += build_runs(
            "E", [{"thrust_law": "feedback",
                   "standard_element_length_m": settings.multi_feedback_element_m}],
            StopRule("length", settings.multi_feedback_length_m), dt_s=dt, control=ctl)
    return {"constant": constant, "grid": grid, "feedback": feedback}


def _series(runs_dir: Path, run_id: str, *keys: str) -> dict[str, np.ndarray]:
    with np.load(runs_dir / f"{run_id}.npz") as data:
        return {k: np.asarray(data[k]) for k in keys}


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return format(value, spec)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines + [""]


def _constant_section(rows: list[dict[str, Any]], runs_dir: Path, figdir: Path,
                      settings: DeploymentSettings) -> tuple[list[str], list[dict]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table, out = [], []
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for row in rows:
        case = row["case"]
        paper = PAPER_WRAP_LENGTH_M.get(case, math.nan)
        length = row["deployed_length_at_stop_m"]
        wrapped = row["stop_reason"] == "wrap"
        out.append({"case": case, "stop_reason": row["stop_reason"],
                    "stop_time_s": row["stop_time_s"], "length_m": length,
                    "paper_m": paper, "wall_time_s": row["wall_time_s"]})
        table.append([case, "one" if case == "D" else "many (20 m)", row["stop_reason"],
                      _fmt(row["stop_time_s"], ",.1f"), _fmt(length, ",.1f"),
                      _fmt(paper, ",.0f"),
                      _fmt(paper / length if wrapped and length else None, ".2f"),
                      _fmt(row["wall_time_s"], ".0f")])
        if row["status"] == "ok":
            s = _series(runs_dir, row["run_id"], "deployed_length", "libration_in_plane")
            ax.plot(s["deployed_length"][:, 0], np.degrees(np.abs(s["libration_in_plane"][:, 0])),
                    label=f"Case {case} (this model)")
        if math.isfinite(paper):
            ax.axvline(paper, ls="--", lw=0.8, color="grey")
            ax.text(paper, 45, f" paper {case}: {paper:,.0f} m", rotation=90, va="center",
                    fontsize=8, color="grey")
    (l0, a0), (l1, a1) = PAPER_D_POINTS
    if "D" in [r["case"] for r in rows]:  # (90 − 1.74)/((1.74 − 1.14)/50) + 160 = 7,515 m
        ax.plot([l0, PAPER_WRAP_LENGTH_M["D"]], [a0, a0 + (a1 - a0) / (l1 - l0)
                                                 * (PAPER_WRAP_LENGTH_M["D"] - l0)],
                ls=":", color="tab:blue", label="paper's straight line (D)")
    ax.axhline(90.0, lw=0.8, color="red")
    ax.set(xlabel="deployed length, tether 1 (m)", ylabel="|in-plane libration| (deg)",
           title="Constant thrust 0.005 N: libration to the wrap")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    figdir.mkdir(parents=True, exist_ok=True)
    path = figdir / "constant_libration_vs_length.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    lines = ["## Constant thrust: the real wrap against the paper's extrapolation", "",
             "Case D's and Case E's parameters (0.2 m/s, 0.005 N) run `--until wrap` "
             f"(cap {settings.wrap_cap_m:g} m). The paper extrapolates the libration of its "
             "first 160 m in a straight line to 90°; the libration grows faster than "
             "linearly and the tether's own Coriolis load brings the wrap forward.", ""]
    lines += _table(["case", "elements", "stop", "stop time (s)", "length at stop (m)",
                     "paper (m)", "paper / this", "wall (s)"], table)
    lines += [f"![constant thrust](figures/{path.name})", ""]
    return lines, out


def _grid_section(rows: list[dict[str, Any]], out: Path,
                  settings: DeploymentSettings) -> tuple[list[str], list[dict]]:
    from esail_ros.analysis.sweep_map import plot_sweep_map

    map_dir = out / "map"
    write_table(rows, map_dir, {"case": "D", "swept": ["deploy_speed_m_s", "thrust_n"],
                                "until": "wrap", "max_length_m": settings.map_cap_m})
    figure = out / "figures" / "map_length_thrust_vs_speed.png"
    plot_sweep_map(map_dir, figure, x="deploy_speed_m_s", y="thrust_n", metric="length")
    table = [[_fmt(r["deploy_speed_m_s"], "g"), _fmt(r["thrust_n"], "g"),
              str(r["stop_reason"] or r["error"]), _fmt(r["stop_time_s"], ",.1f"),
              _fmt(r["deployed_length_at_stop_m"], ",.1f"),
              _fmt(r["max_abs_libration_in_plane_deg"], ".2f")] for r in rows]
    lines = ["## Deployment speed × constant thrust", "",
             f"Case D (one element) over a {len(settings.map_speeds_m_s)} × "
             f"{len(settings.map_thrusts_n)} grid, `--until wrap` capped at "
             f"{settings.map_cap_m:g} m: the deployed length at the stop (the cap where "
             "nothing wrapped; × a failed run). The thrust that cancels the remote unit's "
             "Coriolis force is 2 m ω v (5.0 mN at 0.2 m/s, 2.5 mN at 0.1 m/s); a "
             "constant thrust cannot also follow the tether's growing share, and a "
             "thrust too large pushes the tether forward past 90°.", ""]
    lines += _table(["speed (m/s)", "thrust (N)", "stop", "stop time (s)",
                     "length at stop (m)", "max abs α (deg)"], table)
    lines += [f"![speed x thrust map](figures/{figure.name})",
              "Table: [map/sweep.csv](map/sweep.csv).", ""]
    return lines, [dict(r) for r in rows]


def _feedback_section(rows: list[dict[str, Any]], runs_dir: Path,
                      settings: DeploymentSettings) -> tuple[list[str], list[dict]]:
    from esail_ros.model.parameters import load_parameter_file

    table, out = [], []
    for row in rows:
        limit = load_parameter_file(row["case"]).max_feedback_thrust_n
        f_min = f_max = math.nan
        elements = None
        if row["status"] == "ok":
            s = _series(runs_dir, row["run_id"], "thrust", "element_count")
            f_min, f_max = float(s["thrust"].min()), float(s["thrust"].max())
            elements = int(s["element_count"][-1].min())
        target = float(row["until"].partition("=")[2])
        reached = (row["stop_reason"] == "end_time"
                   and row["deployed_length_at_stop_m"] >= target - 1e-6)
        out.append({"case": row["case"], "target_m": target, "reached": reached,
                    "stop_reason": row["stop_reason"],
                    "length_m": row["deployed_length_at_stop_m"],
                    "max_libration_deg": row["max_abs_libration_in_plane_deg"],
                    "thrust_min_n": f_min, "thrust_max_n": f_max, "limit_n": limit,
                    "elements": elements, "wall_time_s": row["wall_time_s"]})
        table.append([row["case"], _fmt(target, ",.0f"), str(elements), str(row["stop_reason"]),
                      _fmt(row["deployed_length_at_stop_m"], ",.1f"),
                      _fmt(row["max_abs_libration_in_plane_deg"], ".4f"),
                      f"{_fmt(f_min * 1e3, '.3f')} – {_fmt(f_max * 1e3, '.3f')}",
                      _fmt(limit * 1e3, "g"), _fmt(row["wall_time_s"], ".0f")])
    lines = ["## Feedback thrust law: reaching the target", "",
             "`thrust_law: feedback` (docs/model.md §17): Coriolis feed-forward of the "
             "remote unit and half the tether, PD on the libration, limited to "
             "[0, max_feedback_thrust_n]. Case D's parameters with one element; Case E's "
             f"with elements of {settings.multi_feedback_element_m:g} m.", ""]
    lines += _table(["case", "target (m)", "elements per tether", "stop", "length (m)",
                     "max abs α (deg)", "thrust range (mN)", "limit (mN)", "wall (s)"], table)
    return lines, out


def run_deployment_report(out_dir: str | Path = "results/deployment",
                          settings: DeploymentSettings = DeploymentSettings(),  # noqa: B008 - frozen
                          scheduler: str | None = None, n_workers: int | None = None,
                          progress: bool = True) -> DeploymentReport:
    """Run the report's runs through the sweep engine and write ``out_dir/report.md``.

    The run files go to ``out_dir/runs`` (a rerun skips those done), the figures to
    ``out_dir/figures``, the map's table to ``out_dir/map``.
    """
    out = Path(out_dir)
    t0 = time.perf_counter()
    groups = _runs(settings)
    # the longest (multi-element to the wrap) first, so that it does not end the sweep alone
    order = sorted((s for g in groups.values() for s in g),
                   key=lambda s: s.case != "E" or "standard_element_length_m" in s.overrides)
    result = run_sweep(order, out, {"report": "deployment", "swept": []},
                       scheduler=scheduler, n_workers=n_workers, progress=progress)
    by_id = {r["run_id"]: r for r in result.rows}
    rows = {k: [by_id[s.run_id] for s in g] for k, g in groups.items()}
    runs_dir = out / RUNS_DIR
    constant_lines, constant = _constant_section(rows["constant"], runs_dir,
                                                 out / "figures", settings)
    grid_lines, grid = _grid_section(rows["grid"], out, settings)
    feedback_lines, feedback = _feedback_section(rows["feedback"], runs_dir, settings)
    wall = time.perf_counter() - t0
    where = (f"scheduler {scheduler}" if scheduler
             else f"LocalCluster, {n_workers or os.cpu_count()} workers")
    record = out / "deployment.json"  # the sweep's wall time, quoted again on a rerun
    if result.ran:
        record.write_text(json.dumps({"wall_time_s": result.wall_time_s, "ran": result.ran,
                                      "where": where, "cores": os.cpu_count(),
                                      "load_1min": os.getloadavg()[0]}, indent=2) + "\n")
        timing = (f"{result.ran} run now in {result.wall_time_s:.0f} s of wall time "
                  f"({where}, {os.cpu_count()} cores, 1-min load {os.getloadavg()[0]:.1f})")
    else:
        try:
            rec = json.loads(record.read_text())
            timing = (f"reused; when they ran: {rec['wall_time_s']:.0f} s of wall time "
                      f"({rec['where']}, {rec['cores']} cores, 1-min load "
                      f"{rec['load_1min']:.1f})")
        except (OSError, ValueError, KeyError):
            timing = "reused"
    longest = max((r["wall_time_s"] or 0.0 for r in result.rows), default=0.0)
    lines = ["# E-sail deployment to the real end", "", settings.describe(), "",
             f"{len(result.rows)} runs through the sweep engine, {timing}; the longest "
             f"run took {longest:.0f} s. All runs: [sweep.csv](sweep.csv).", ""]
    if result.failed:
        lines += [f"**Failed runs:** {', '.join(result.failed)} (see sweep.csv).", ""]
    lines += constant_lines + grid_lines + feedback_lines
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return DeploymentReport(report, constant, grid, feedback, result.failed, wall)


def _floats(text: str) -> tuple[float, ...]:
    import argparse

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from None
    if not values or not all(math.isfinite(v) and v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"need numbers >= 0: {text!r}")
    return values


def deployment_main(argv: Sequence[str] | None = None) -> int:
    """``esail study deployment [--out DIR] [--dt S] [--speeds ...] [--thrusts ...] ...``.

    Returns 0 if every run completed, 1 if one failed; argparse exits 2 on bad input.
    """
    import argparse

    d = DeploymentSettings()
    ap = argparse.ArgumentParser(
        prog="esail study deployment",
        description="Deployment report: constant-thrust wraps of D and E against the "
                    "paper's extrapolation, a speed x thrust map, the feedback law to its "
                    "target; runs through the sweep engine.")
    ap.add_argument("--out", default="results/deployment", metavar="DIR")
    ap.add_argument("--dt", type=float, default=d.dt_s, metavar="S",
                    help="step and control period, s (default %(default)s)")
    ap.add_argument("--wrap-cap", type=float, default=d.wrap_cap_m, metavar="M",
                    help="length cap of the constant-thrust runs, m (default %(default)s)")
    ap.add_argument("--cases", default=",".join(d.constant_cases),
                    help="constant-thrust cases (default %(default)s)")
    ap.add_argument("--speeds", type=_floats, default=d.map_speeds_m_s, metavar="V,...",
                    help="map: deploy_speed_m_s values (default 0.1,0.2,0.4)")
    ap.add_argument("--thrusts", type=_floats, default=d.map_thrusts_n, metavar="F,...",
                    help="map: thrust_n values (default 0.002,0.005,0.01)")
    ap.add_argument("--map-cap", type=float, default=d.map_cap_m, metavar="M",
                    help="length cap of the map's runs, m (default %(default)s)")
    ap.add_argument("--feedback-length", type=_floats, default=d.feedback_lengths_m,
                    metavar="M,...", help="targets of the feedback runs, one element, m "
                                          "(default 2000,20000)")
    ap.add_argument("--multi-feedback-length", type=float, default=d.multi_feedback_length_m,
                    metavar="M", help="target of the multi-element feedback run, m; 0: "
                                      "not run (default %(default)s)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS")
    ap.add_argument("--workers", type=int, default=None, metavar="N")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    for name in ("dt", "wrap_cap", "map_cap"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')}: must be > 0")
    if not all(v > 0 for v in args.feedback_length):
        ap.error("--feedback-length: must be > 0")
    settings = DeploymentSettings(
        dt_s=args.dt, wrap_cap_m=args.wrap_cap,
        constant_cases=tuple(c.strip().upper() for c in args.cases.split(",") if c.strip()),
        map_speeds_m_s=args.speeds, map_thrusts_n=args.thrusts, map_cap_m=args.map_cap,
        feedback_lengths_m=args.feedback_length,
        multi_feedback_length_m=args.multi_feedback_length or None)
    report = run_deployment_report(args.out, settings, scheduler=args.scheduler,
                                   n_workers=args.workers, progress=not args.no_progress)
    print(f"report: {report.report_path} ({report.wall_time_s:.0f} s)")
    return 1 if report.failed else 0
