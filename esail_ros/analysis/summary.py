"""Summary table of runs: headline figures per run, as Markdown and CSV.

One row per run: stop reason and time, final deployed length, in-plane
libration of every tether at chosen deployed lengths (``n/r`` where the
tether never reached that length), tension range at the hub and at the remote
unit, solver figures and real-time factor.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from esail_ros.analysis.metrics import (
    LIBRATION_REPORT_LENGTHS_M,
    finite_extreme,
    libration_at_length,
    libration_table_deg,
)
from esail_ros.analysis.reader import RunSeries

__all__ = [
    "DEFAULT_LENGTHS_M",
    "NOT_REACHED",
    "libration_at_length",
    "summarize_run",
    "summary_csv_rows",
    "summary_markdown",
    "write_summary",
]

#: Deployed lengths at which the in-plane libration is tabulated, m.
DEFAULT_LENGTHS_M: tuple[float, ...] = LIBRATION_REPORT_LENGTHS_M
#: Table cell for a length a tether did not reach.
NOT_REACHED = "n/r"


def summarize_run(run: RunSeries, lengths_m: Sequence[float] = DEFAULT_LENGTHS_M) -> dict:
    """Headline figures of one run.

    Parameters
    ----------
    run : RunSeries
    lengths_m : sequence of float
        Deployed lengths at which the in-plane libration is taken, m.

    Returns
    -------
    dict
        Keys: ``label``, ``case``, ``kind``, ``source``, ``stop_reason``,
        ``stop_time_s``, ``final_deployed_length_m`` (list per tether),
        ``libration_in_plane_deg`` (dict length -> list per tether, NaN where
        not reached), ``tension_hub_min_n``, ``tension_hub_max_n``,
        ``tension_remote_unit_min_n``, ``tension_remote_unit_max_n``,
        ``newton_iterations_max``, ``constraint_violation_max_m``,
        ``real_time_factor``, ``wall_time_s``, ``jam_events``.
    """
    m = run.tether_count
    final = []
    for j in range(m):
        col = run.deployed_length_m[:, j]
        col = col[np.isfinite(col)]
        final.append(float(col[-1]) if col.size else math.nan)
    lib = libration_table_deg(run.deployed_length_m, run.libration_in_plane_rad, lengths_m)
    return {
        "label": run.label,
        "case": run.case or "",
        "kind": run.kind,
        "source": str(run.source),
        "stop_reason": run.stop_reason or ("truncated" if run.truncated else "unknown"),
        "stop_time_s": float(run.stop_time_s),
        "final_deployed_length_m": final,
        "libration_in_plane_deg": lib,
        "tension_hub_min_n": finite_extreme(run.tension_hub_n, np.min),
        "tension_hub_max_n": finite_extreme(run.tension_hub_n, np.max),
        "tension_remote_unit_min_n": finite_extreme(run.tension_remote_unit_n, np.min),
        "tension_remote_unit_max_n": finite_extreme(run.tension_remote_unit_n, np.max),
        "newton_iterations_max": finite_extreme(run.newton_iterations, np.max),
        "constraint_violation_max_m": finite_extreme(np.abs(run.constraint_violation_m), np.max),
        "real_time_factor": float(run.real_time_factor),
        "wall_time_s": float(run.wall_time_s),
        "jam_events": [(e.tether + 1, e.t_s) for e in run.jam_events],
    }


def _fmt(x: float, spec: str = ".3g") -> str:
    return NOT_REACHED if not math.isfinite(x) else format(x, spec)


def _fmt_missing(x: float, spec: str = ".3g") -> str:
    return "–" if not math.isfinite(x) else format(x, spec)


def _per_tether(values: Sequence[float], spec: str, same_tol: float | None = None) -> str:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return NOT_REACHED
    if same_tol is not None and len(finite) == len(values):
        if max(finite) - min(finite) <= same_tol:
            return format(finite[0], spec)
    cells = [_fmt(v, spec) for v in values]
    if len(cells) > 1 and len(set(cells)) == 1:
        return f"{cells[0]} (all)"
    return " / ".join(cells)


def summary_markdown(
    runs: Sequence[RunSeries], lengths_m: Sequence[float] = DEFAULT_LENGTHS_M
) -> str:
    """The summary table of several runs as Markdown.

    Per-tether cells list tethers 1..m separated by ``/``; one value marked
    ``(all)`` when every tether shows the same, a single ``n/r`` when no
    tether reached the length. The final deployed length is a single number
    when all tethers agree to 0.1 m.
    """
    rows = [summarize_run(r, lengths_m) for r in runs]
    head = ["run", "stop", "t stop (s)", "final L (m)"]
    head += [f"α in-plane at {length:g} m (deg)" for length in lengths_m]
    head += [
        "T hub min–max (N)",
        "T RU min–max (N)",
        "max Newton it.",
        "max C1 viol. (m)",
        "RTF",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in rows:
        cells = [
            s["label"],
            s["stop_reason"],
            _fmt_missing(s["stop_time_s"], ".1f"),
            _per_tether(s["final_deployed_length_m"], ".1f", same_tol=0.1),
        ]
        cells += [_per_tether(s["libration_in_plane_deg"][float(L)], ".3f") for L in lengths_m]
        cells += [
            f"{_fmt_missing(s['tension_hub_min_n'])}–{_fmt_missing(s['tension_hub_max_n'])}",
            f"{_fmt_missing(s['tension_remote_unit_min_n'])}–"
            f"{_fmt_missing(s['tension_remote_unit_max_n'])}",
            _fmt_missing(s["newton_iterations_max"], ".0f"),
            _fmt_missing(s["constraint_violation_max_m"], ".1e"),
            _fmt_missing(s["real_time_factor"], ".2f"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [
        f"α: in-plane libration of tethers 1..{max((r.tether_count for r in runs), default=0)} "
        f"(negative lags the spin), interpolated on the deployed length; "
        f"{NOT_REACHED} = length not reached."
    ]
    for s in rows:
        for tether, t_s in s["jam_events"]:
            notes.append(f"{s['label']}: tether {tether} first reported jammed at t = {t_s:.2f} s.")
    return "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"


#: Figures of a run summary written as CSV columns after the libration, in this order.
_CSV_FIGURES: tuple[str, ...] = (
    "tension_hub_min_n",
    "tension_hub_max_n",
    "tension_remote_unit_min_n",
    "tension_remote_unit_max_n",
    "newton_iterations_max",
    "constraint_violation_max_m",
    "real_time_factor",
    "wall_time_s",
)


def summary_csv_rows(
    runs: Sequence[RunSeries], lengths_m: Sequence[float] = DEFAULT_LENGTHS_M
) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the CSV summary: one column per tether and length.

    Column names carry their units (``_s``, ``_m``, ``_deg``, ``_n``); a
    libration not reached is written ``n/r``, a missing value as empty.
    """
    summaries = [summarize_run(r, lengths_m) for r in runs]
    m = max((r.tether_count for r in runs), default=0)
    header = ["label", "case", "kind", "source", "stop_reason", "stop_time_s"]
    header += [f"final_deployed_length_m_tether_{j + 1}" for j in range(m)]
    for length in lengths_m:
        header += [f"libration_in_plane_deg_tether_{j + 1}_at_{length:g}_m" for j in range(m)]
    header += list(_CSV_FIGURES)

    def num(x: float) -> str:
        return "" if not math.isfinite(x) else repr(float(x))

    rows = []
    for s in summaries:
        final = s["final_deployed_length_m"] + [math.nan] * (m - len(s["final_deployed_length_m"]))
        row = [s["label"], s["case"], s["kind"], s["source"], s["stop_reason"]]
        row.append(num(s["stop_time_s"]))
        row += [num(v) for v in final]
        for length in lengths_m:
            vals = s["libration_in_plane_deg"][float(length)]
            vals = vals + [math.nan] * (m - len(vals))
            row += [NOT_REACHED if not math.isfinite(v) else repr(v) for v in vals]
        row += [num(s[k]) for k in _CSV_FIGURES]
        rows.append(row)
    return header, rows


def write_summary(
    runs: Sequence[RunSeries],
    out_dir: str | Path,
    lengths_m: Sequence[float] = DEFAULT_LENGTHS_M,
    stem: str = "summary",
) -> tuple[Path, Path]:
    """Write ``<stem>.md`` and ``<stem>.csv`` into ``out_dir``.

    Returns
    -------
    (Path, Path)
        The Markdown and CSV files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = out / f"{stem}.md"
    md.write_text(summary_markdown(runs, lengths_m))
    header, rows = summary_csv_rows(runs, lengths_m)
    path_csv = out / f"{stem}.csv"
    with path_csv.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return md, path_csv
