"""Maps of a sweep's outcome over two of its parameters (``esail analyze SWEEP_DIR``).

A sweep directory is recognised by its table, ``sweep.parquet`` (written by
:mod:`esail_ros.sweep.engine`). The map is a heat map of one metric over the values of
two parameters; a parameter with more distinct values than ``max_cells`` (a Latin
hypercube) is binned into ``max_cells`` equal intervals. A cell holding several runs
(other parameters varied too) shows their mean; a cell with any failed run is marked ×.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["METRICS", "SweepMap", "is_sweep_dir", "sweep_map", "plot_sweep_map"]

#: --metric short names -> table columns
METRICS = {
    "length": ("deployed_length_at_stop_m", "deployed length at the stop (m)"),
    "libration": ("max_abs_libration_in_plane_deg", "max |in-plane libration| (deg)"),
}


def is_sweep_dir(path: str | Path) -> bool:
    """True if path is a directory holding a sweep table."""
    p = Path(path)
    return p.is_dir() and (p / "sweep.parquet").is_file()


@dataclass
class SweepMap:
    """The data a map shows: values[i, j] at y_values[i], x_values[j] (NaN: no run)."""

    x: str
    y: str
    metric: str
    x_values: np.ndarray
    y_values: np.ndarray
    values: np.ndarray
    failed: np.ndarray  # bool, same shape: a run in the cell failed
    count: np.ndarray  # runs per cell
    path: Path | None = None


def _axis(raw: list[Any], max_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(cell centres or values, cell index of every row)."""
    values = np.asarray(raw, dtype=float)
    unique = np.unique(values)
    if unique.size <= max_cells:
        return unique, np.searchsorted(unique, values)
    edges = np.linspace(unique[0], unique[-1], max_cells + 1)
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, max_cells - 1)
    return 0.5 * (edges[:-1] + edges[1:]), index


def sweep_map(rows: list[dict[str, Any]], x: str, y: str, metric: str = "length",
              max_cells: int = 12) -> SweepMap:
    """Bin the rows of a sweep table on (x, y) and average the metric per cell.

    Raises
    ------
    ValueError
        x, y or the metric is not a column, or x == y.
    """
    column = METRICS.get(metric, (metric, metric))[0]
    if not rows:
        raise ValueError("the sweep table is empty")
    for option, name in (("--x", x), ("--y", y), ("--metric", column)):
        if name not in rows[0]:
            raise ValueError(f"{option}: {name!r} is not a column of the sweep table")
    if x == y:
        raise ValueError(f"--x and --y are both {x!r}")
    xs, ix = _axis([r[x] for r in rows], max_cells)
    ys, iy = _axis([r[y] for r in rows], max_cells)
    total = np.zeros((ys.size, xs.size))
    count = np.zeros((ys.size, xs.size), dtype=int)
    failed = np.zeros((ys.size, xs.size), dtype=bool)
    for k, row in enumerate(rows):
        i, j = iy[k], ix[k]
        if row.get("status") != "ok":
            failed[i, j] = True
        value = row.get(column)
        if value is not None and math.isfinite(float(value)):
            total[i, j] += float(value)
            count[i, j] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        values = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return SweepMap(x, y, metric, xs, ys, values, failed, count)


def plot_sweep_map(sweep_dir: str | Path, out_path: str | Path | None = None,
                   x: str | None = None, y: str | None = None, metric: str = "length",
                   max_cells: int = 12) -> SweepMap:
    """Draw the map of a sweep directory to a PNG; return its data.

    Parameters
    ----------
    sweep_dir : directory with ``sweep.parquet``.
    out_path : PNG path; default ``sweep_dir/map_<metric>_<y>_vs_<x>.png``.
    x, y : parameters on the axes; default the first two swept.
    metric : "length" (deployed length at the stop), "libration" (max in-plane
        libration) or any numeric column of the table.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from esail_ros.sweep.engine import read_table

    rows, meta = read_table(sweep_dir)
    swept = list(meta.get("swept") or [])
    if x is None or y is None:
        rest = [n for n in swept if n not in (x, y)]
        if (x is None) + (y is None) > len(rest):
            raise ValueError(f"--x/--y: the sweep varies {swept or 'nothing'}; "
                             "name two columns with --x and --y")
        x = x or rest.pop(0)
        y = y or rest.pop(0)
    data = sweep_map(rows, x, y, metric, max_cells)
    path = Path(out_path) if out_path else Path(sweep_dir) / f"map_{metric}_{y}_vs_{x}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(1.2 + 0.8 * max(4, data.x_values.size),
                                    1.2 + 0.6 * max(4, data.y_values.size)))
    mesh = ax.imshow(np.ma.masked_invalid(data.values), origin="lower", aspect="auto",
                     cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=METRICS.get(metric, (metric, metric))[1])
    for i in range(data.y_values.size):
        for j in range(data.x_values.size):
            if data.failed[i, j]:
                ax.text(j, i, "×", ha="center", va="center", color="red", fontsize=16)
            elif data.count[i, j]:
                ax.text(j, i, f"{data.values[i, j]:.3g}", ha="center", va="center",
                        color="white", fontsize=7)
    ax.set_xticks(range(data.x_values.size), [f"{v:.3g}" for v in data.x_values],
                  rotation=45)
    ax.set_yticks(range(data.y_values.size), [f"{v:.3g}" for v in data.y_values])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    n_failed = int(sum(r.get("status") != "ok" for r in rows))
    ax.set_title(f"{meta.get('case', '')} sweep, {len(rows)} runs ({n_failed} failed: ×), "
                 f"until {meta.get('until', '?')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    data.path = path
    return data
