"""Figures of one run or several overlaid runs (PNG, headless).

Every function takes a list of :class:`~esail_ros.analysis.reader.RunSeries`
and draws them on the same axes, one colour per run, with a figure legend.
Per-tether quantities get one panel per tether (columns), so that several
runs stay readable. Angles are shown in degrees, every axis has its unit.

Figures are built on :class:`matplotlib.figure.Figure` directly (Agg canvas,
no pyplot state), so they work without a display and in worker processes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from esail_ros.analysis.reader import RunSeries

__all__ = [
    "FIGURES",
    "MAX_LINE_POINTS",
    "plot_all",
    "plot_deployment",
    "plot_geometry",
    "plot_hub",
    "plot_libration_vs_length",
    "plot_libration_vs_time",
    "plot_solver",
    "plot_spin_vs_length",
    "plot_spin_vs_time",
    "plot_tension",
    "plot_tether_shape",
    "snapshot_instants",
]

#: Longest line drawn; longer series are reduced to a min/max envelope per bin.
MAX_LINE_POINTS = 6000
#: Resolution of the PNG files, dots per inch.
DPI = 110
#: Default number of instants shown in the geometry figures.
SNAPSHOT_COUNT = 4
#: Smallest half-range of the bending axis, mm (a straight tether stays readable).
MIN_DEFLECTION_RANGE_MM = 1.0

_RUN_COLOURS = [
    "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
    "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan",
]  # fmt: skip
_TENSION_CMAP = "viridis"
_DEG = 180.0 / math.pi


def _colour(i: int) -> str:
    return _RUN_COLOURS[i % len(_RUN_COLOURS)]


def _alpha(runs: Sequence[RunSeries]) -> float:
    """Line opacity: overlaid runs stay visible through each other's bands."""
    return 1.0 if len(runs) == 1 else 0.7


def envelope(x: np.ndarray, y: np.ndarray, max_points: int = MAX_LINE_POINTS):
    """Reduce a long series to its min and max per bin, in time order.

    Keeps the visible extent of fast oscillations (flexural modes, Newton
    iteration spikes) that plain striding would alias away.

    Parameters
    ----------
    x, y : ndarray, shape (N,)
    max_points : int
        Upper bound on the number of points returned.

    Returns
    -------
    (ndarray, ndarray)
        The reduced x and y.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.size
    if n <= max_points:
        return x, y
    bins = max(1, max_points // 2)
    size = int(math.ceil(n / bins))
    bins = int(math.ceil(n / size))  # only the last bin is padded, never empty
    pad = bins * size - n
    xp = np.concatenate([x, np.full(pad, np.nan)]).reshape(bins, size)
    yp = np.concatenate([y, np.full(pad, np.nan)]).reshape(bins, size)
    lo = np.argmin(np.where(np.isnan(yp), np.inf, yp), axis=1)
    hi = np.argmax(np.where(np.isnan(yp), -np.inf, yp), axis=1)
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    rows = np.arange(bins)
    idx_x = np.column_stack([xp[rows, first], xp[rows, second]]).reshape(-1)
    idx_y = np.column_stack([yp[rows, first], yp[rows, second]]).reshape(-1)
    return idx_x, idx_y


def _figure(nrows: int, ncols: int, width_in: float, height_in: float) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _legend(fig: Figure, runs: Sequence[RunSeries], extra: Sequence[Line2D] = ()) -> None:
    handles = [Line2D([], [], color=_colour(i), lw=2) for i in range(len(runs))]
    labels = [r.label for r in runs]
    handles += list(extra)
    labels += [h.get_label() for h in extra]
    fig.legend(
        handles, labels, loc="outside lower center", ncols=min(len(labels), 6), frameon=False
    )


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _jam_lines(ax, run: RunSeries, colour: str, tether: int | None = None) -> None:
    for event in run.jam_events:
        if tether is None or event.tether == tether:
            ax.axvline(event.t_s, color=colour, ls=":", lw=1.2)


def _tether_count(runs: Sequence[RunSeries]) -> int:
    return max(r.tether_count for r in runs)


def _no_data(ax, text: str = "not in this source") -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.5")


def _has(a: np.ndarray) -> bool:
    return bool(np.isfinite(a).any())


# --------------------------------------------------------------------------- (a) libration


def _libration(runs: Sequence[RunSeries], path: Path, against: str) -> Path:
    m = _tether_count(runs)
    fig, axes = _figure(2, m, 3.6 * m + 1.0, 6.6)
    for i, run in enumerate(runs):
        c = _colour(i)
        for j in range(run.tether_count):
            x = run.deployed_length_m[:, j] if against == "length" else run.t_s
            for row, series in enumerate(
                (run.libration_in_plane_rad, run.libration_out_of_plane_rad)
            ):
                ax = axes[row, j]
                ax.plot(*envelope(x, series[:, j] * _DEG), color=c, alpha=_alpha(runs), lw=1.0)
                if against == "time":
                    _jam_lines(ax, run, c, tether=j)
    for j in range(m):
        axes[0, j].set_title(f"tether {j + 1}")
        xl = "deployed length (m)" if against == "length" else "time (s)"
        axes[1, j].set_xlabel(xl)
    axes[0, 0].set_ylabel("in-plane libration α (deg)")
    axes[1, 0].set_ylabel("out-of-plane libration β (deg)")
    for ax in axes.flat:
        ax.axhline(0.0, color="k", lw=0.6)
    what = "deployed length" if against == "length" else "time"
    fig.suptitle(f"Libration of every tether against {what} (α < 0: lagging the spin)")
    _legend(fig, runs)
    return _save(fig, path)


def plot_libration_vs_length(runs: Sequence[RunSeries], path: Path) -> Path:
    """(a) In-plane and out-of-plane libration of every tether vs deployed length."""
    return _libration(runs, path, "length")


def plot_libration_vs_time(runs: Sequence[RunSeries], path: Path) -> Path:
    """(a) In-plane and out-of-plane libration of every tether vs time (jams dotted)."""
    return _libration(runs, path, "time")


# --------------------------------------------------------------------------- (b) spin


def plot_spin_vs_length(runs: Sequence[RunSeries], path: Path) -> Path:
    """(b) Remote-unit spin velocity vs deployed length, hub spin rate dashed."""
    return _spin(runs, path, "length")


def plot_spin_vs_time(runs: Sequence[RunSeries], path: Path) -> Path:
    """(b) Remote-unit spin velocity vs time, hub spin rate dashed (jams dotted).

    The form of (b) for runs without deployment (Case A) or with a jam.
    """
    return _spin(runs, path, "time")


def _spin(runs: Sequence[RunSeries], path: Path, against: str) -> Path:
    """Spin velocity of every remote unit (solid) and of the hub (dashed), against
    deployed length or time."""
    m = _tether_count(runs)
    ncols = min(m, 2) if m > 2 else m
    nrows = int(math.ceil(m / ncols))
    fig, axes = _figure(nrows, ncols, 5.2 * ncols + 0.5, 3.6 * nrows + 0.8)
    for i, run in enumerate(runs):
        c = _colour(i)
        for j in range(run.tether_count):
            ax = axes.flat[j]
            x = run.deployed_length_m[:, j] if against == "length" else run.t_s
            ax.plot(*envelope(x, run.remote_unit_spin_rate_radps[:, j] * _DEG),
                    color=c, alpha=_alpha(runs), lw=1.1)
            ax.plot(*envelope(x, run.hub_omega_radps[:, 2] * _DEG),
                    color=c, alpha=_alpha(runs), lw=1.0, ls="--")
            if against == "time":
                _jam_lines(ax, run, c, tether=j)
    for j in range(m):
        ax = axes.flat[j]
        ax.set_title(f"remote unit {j + 1}")
        ax.set_xlabel("deployed length (m)" if against == "length" else "time (s)")
        ax.set_ylabel("spin velocity about Z_b (deg/s)")
        if against == "time":
            ax.ticklabel_format(axis="y", useOffset=False)
    for ax in list(axes.flat)[m:]:
        ax.set_visible(False)
    fig.suptitle("Spin velocity of the remote units (solid) and of the hub ω_z (dashed)")
    style = [
        Line2D([], [], color="k", lw=1.1, label="remote unit"),
        Line2D([], [], color="k", lw=1.0, ls="--", label="hub ω_z"),
    ]
    _legend(fig, runs, style)
    return _save(fig, path)


# --------------------------------------------------------------------------- (c) tension


def plot_tension(runs: Sequence[RunSeries], path: Path) -> Path:
    """(c) Tension at the hub and at the remote unit of every tether vs time."""
    m = _tether_count(runs)
    fig, axes = _figure(2, m, 3.6 * m + 1.0, 6.4)
    for i, run in enumerate(runs):
        c = _colour(i)
        for j in range(run.tether_count):
            axes[0, j].plot(
                *envelope(run.t_s, run.tension_hub_n[:, j]), color=c, alpha=_alpha(runs), lw=0.9
            )
            axes[1, j].plot(
                *envelope(run.t_s, run.tension_remote_unit_n[:, j]),
                color=c,
                alpha=_alpha(runs),
                lw=0.9,
            )
            for row in (0, 1):
                _jam_lines(axes[row, j], run, c, tether=j)
    for j in range(m):
        axes[0, j].set_title(f"tether {j + 1}")
        axes[1, j].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("tension at the hub (N)")
    axes[1, 0].set_ylabel("tension at the remote unit (N)")
    fig.suptitle("Tether tension (jams dotted)")
    _legend(fig, runs)
    return _save(fig, path)


# --------------------------------------------------------------------------- (d) hub


def plot_hub(runs: Sequence[RunSeries], path: Path) -> Path:
    """(d) Hub angular velocity components (body) and the PD control torque."""
    fig, axes = _figure(2, 3, 13.0, 6.4)
    names = ("x", "y", "z")
    for i, run in enumerate(runs):
        c = _colour(i)
        for k in range(3):
            axes[0, k].plot(
                *envelope(run.t_s, run.hub_omega_radps[:, k] * _DEG),
                color=c,
                alpha=_alpha(runs),
                lw=1,
            )
            if _has(run.control_torque_body_nm[:, k]):
                axes[1, k].plot(
                    *envelope(run.t_s, run.control_torque_body_nm[:, k]),
                    color=c,
                    alpha=_alpha(runs),
                    lw=0.9,
                )
    for k in range(3):
        axes[0, k].set_ylabel(f"ω_{names[k]} (deg/s)")
        axes[1, k].set_ylabel(f"control torque M_c,{names[k]} (N m)")
        axes[1, k].set_xlabel("time (s)")
        axes[0, k].set_title(f"body axis {names[k]}_b")
        if not axes[1, k].lines:
            _no_data(axes[1, k])
        axes[0, k].ticklabel_format(axis="y", useOffset=False)
    fig.suptitle("Hub angular velocity (body frame) and PD control torque")
    _legend(fig, runs)
    return _save(fig, path)


# --------------------------------------------------------------------------- (e) geometry


def snapshot_instants(run: RunSeries, count: int = SNAPSHOT_COUNT) -> list[int]:
    """Indices of ``count`` snapshots spread evenly over the run (first and last included)."""
    k = len(run.snapshots)
    if k == 0:
        return []
    targets = np.linspace(run.snapshots.t_s.min(), run.snapshots.t_s.max(), count)
    picks = []
    for t in targets:
        idx = run.snapshots.nearest(float(t))
        if idx not in picks:
            picks.append(idx)
    return picks


def _segments(xy: np.ndarray, tension: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    value = 0.5 * (tension[:-1] + tension[1:])
    return seg, value


def _tension_norm(runs: Sequence[RunSeries], picks: Sequence[Sequence[int]]) -> Normalize:
    values = []
    for run, ks in zip(runs, picks, strict=True):
        rows = np.isin(run.snapshots.row_snapshot, ks)
        values.append(run.snapshots.tension_n[rows])
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Normalize(0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        hi = lo + 1e-9
    return Normalize(lo, hi)


def _geometry_grid(
    runs: Sequence[RunSeries],
    path: Path,
    count: int,
    title: str,
    draw: Callable,
    xlabel: str,
    ylabel: str,
    equal: bool,
) -> Path:
    picks = [snapshot_instants(r, count) for r in runs]
    ncols = max([len(p) for p in picks] + [1])
    nrows = len(runs)
    fig, axes = _figure(nrows, ncols, 3.3 * ncols + 1.6, 3.2 * nrows + 0.9)
    norm = _tension_norm(runs, picks)
    mappable = None
    for r, (run, ks) in enumerate(zip(runs, picks, strict=True)):
        if not ks:
            _no_data(axes[r, 0], f"{run.label}: no node snapshot")
        for c in range(ncols):
            ax = axes[r, c]
            if c >= len(ks):
                ax.set_visible(bool(c == 0 and not ks))
                continue
            k = ks[c]
            for j in range(run.tether_count):
                pos, tension = run.snapshots.tether_nodes(k, j)
                if pos.shape[0] < 2:
                    continue
                mappable = draw(ax, pos, tension, j, norm)
            ax.set_title(f"{run.label}, t = {run.snapshots.t_s[k]:.1f} s", fontsize=10)
            if equal:
                ax.set_aspect("equal", adjustable="datalim")
                ax.autoscale_view()
            else:
                ax.autoscale_view()
                lo, hi = ax.dataLim.intervaly
                if hi - lo > 2 * MIN_DEFLECTION_RANGE_MM:
                    mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
                else:  # centred on the chord, at least +-MIN_DEFLECTION_RANGE_MM
                    mid, half = 0.0, max(abs(lo), abs(hi), MIN_DEFLECTION_RANGE_MM)
                ax.set_ylim(mid - 1.1 * half, mid + 1.1 * half)
            if r == nrows - 1:
                ax.set_xlabel(xlabel)
            if c == 0:
                ax.set_ylabel(ylabel)
    if mappable is not None:
        fig.colorbar(mappable, ax=axes, label="tension (N)", shrink=0.9)
    fig.suptitle(title)
    return _save(fig, path)


def _draw_spin_plane(ax, pos, tension, j, norm):
    seg, value = _segments(pos[:, :2], tension)
    lc = LineCollection(seg, cmap=_TENSION_CMAP, norm=norm, linewidths=2.0)
    lc.set_array(value)
    ax.add_collection(lc)
    ax.plot(pos[-1, 0], pos[-1, 1], "o", color="k", ms=3)
    ax.annotate(str(j + 1), pos[-1, :2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.plot(0.0, 0.0, "+", color="k", ms=6)
    return lc


def _draw_shape(ax, pos, tension, j, norm):
    xy = pos[:, :2]
    chord = xy[-1] - xy[0]  # the virtual straight tether AB of the libration angles
    u = chord / max(float(np.linalg.norm(chord)), 1e-12)
    v = np.array([-u[1], u[0]])  # in the spin plane, towards the spin (Z_b x u)
    s = (xy - xy[0]) @ u
    w = (xy - xy[0]) @ v * 1e3  # mm
    seg, value = _segments(np.column_stack([s, w]), tension)
    lc = LineCollection(seg, cmap=_TENSION_CMAP, norm=norm, linewidths=2.0)
    lc.set_array(value)
    ax.add_collection(lc)
    ax.plot(s, w, ".", color="0.3", ms=3)
    ax.annotate(
        str(j + 1), (s[-1], w[-1]), textcoords="offset points", xytext=(3, 3 + 7 * j), fontsize=8
    )
    ax.axhline(0.0, color="k", lw=0.6)
    return lc


def plot_geometry(runs: Sequence[RunSeries], path: Path, count: int = SNAPSHOT_COUNT) -> Path:
    """(e) Tether geometry in the spin plane (body frame) at several instants.

    One row per run, one column per instant; tethers coloured by tension, tip
    marked and numbered, ``+`` the hub's centre of mass.
    """
    return _geometry_grid(
        runs, path, count,
        "Tethers in the spin plane (body frame), coloured by tension",
        _draw_spin_plane, "x_b (m)", "y_b (m)", equal=True,
    )  # fmt: skip


def plot_tether_shape(runs: Sequence[RunSeries], path: Path, count: int = SNAPSHOT_COUNT) -> Path:
    """(e) Tether bending: offset from the straight line anchor-remote unit.

    In the spin plane, each node's distance from the chord AB (the virtual
    straight tether of the libration angles, docs/model.md §11) is drawn
    against the distance along it, at a scale that shows the flexural modes of
    a many-element tether, invisible at equal axes. Positive: towards the spin.
    """
    return _geometry_grid(
        runs, path, count,
        "Tether bending in the spin plane: offset from the chord anchor–remote unit",
        _draw_shape, "distance along the chord (m)", "offset towards the spin (mm)",
        equal=False,
    )  # fmt: skip


# --------------------------------------------------------------------------- (f) solver


def plot_solver(runs: Sequence[RunSeries], path: Path) -> Path:
    """(f) Newton iterations per step, final residual and C1 constraint violation."""
    fig, axes = _figure(1, 3, 14.0, 4.2)
    for i, run in enumerate(runs):
        c = _colour(i)
        if _has(run.newton_iterations):
            axes[0, 0].plot(
                *envelope(run.t_s, run.newton_iterations), color=c, alpha=_alpha(runs), lw=0.8
            )
        for k, series in ((1, run.residual), (2, np.abs(run.constraint_violation_m))):
            ok = np.isfinite(series) & (series > 0)
            if ok.any():
                x, y = envelope(run.t_s[ok], series[ok])
                axes[0, k].plot(x, y, color=c, alpha=_alpha(runs), lw=0.8)
    axes[0, 0].set_ylabel("Newton iterations per step")
    axes[0, 1].set_ylabel("final RMS residual")
    axes[0, 2].set_ylabel("anchor constraint violation (m)")
    for k in (1, 2):
        if axes[0, k].lines:
            axes[0, k].set_yscale("log")
    for ax in axes.flat:
        ax.set_xlabel("time (s)")
        if not ax.lines:
            _no_data(ax)
    fig.suptitle("Solver: Newton iterations, residual and constraint violation per step")
    _legend(fig, runs)
    return _save(fig, path)


# --------------------------------------------------------------------------- context


def plot_deployment(runs: Sequence[RunSeries], path: Path) -> Path:
    """Deployed length and element count of every tether vs time."""
    fig, axes = _figure(1, 2, 11.0, 4.2)
    styles = ["-", "--", "-.", ":"]
    for i, run in enumerate(runs):
        c = _colour(i)
        for j in range(run.tether_count):
            ls = styles[j % len(styles)]
            axes[0, 0].plot(
                *envelope(run.t_s, run.deployed_length_m[:, j]), color=c, alpha=_alpha(runs), ls=ls
            )
            if _has(run.element_count[:, j]):
                axes[0, 1].plot(
                    run.t_s,
                    run.element_count[:, j],
                    color=c,
                    alpha=_alpha(runs),
                    ls=ls,
                    drawstyle="steps-post",
                )
    axes[0, 0].set_ylabel("deployed length (m)")
    axes[0, 1].set_ylabel("elements per tether")
    for ax in axes.flat:
        ax.set_xlabel("time (s)")
        if not ax.lines:
            _no_data(ax)
    m = _tether_count(runs)
    style = [
        Line2D([], [], color="k", ls=styles[j % len(styles)], label=f"tether {j + 1}")
        for j in range(m)
    ]
    fig.suptitle("Deployment: deployed length and element count")
    _legend(fig, runs, style)
    return _save(fig, path)


#: File name and function of every figure written by :func:`plot_all`.
FIGURES: dict[str, Callable[[Sequence[RunSeries], Path], Path]] = {
    "libration_vs_length": plot_libration_vs_length,
    "libration_vs_time": plot_libration_vs_time,
    "spin_vs_length": plot_spin_vs_length,
    "spin_vs_time": plot_spin_vs_time,
    "tension": plot_tension,
    "hub": plot_hub,
    "geometry": plot_geometry,
    "tether_shape": plot_tether_shape,
    "solver": plot_solver,
    "deployment": plot_deployment,
}


def plot_all(
    runs: Sequence[RunSeries],
    out_dir: str | Path,
    prefix: str = "",
    names: Sequence[str] | None = None,
    snapshot_count: int = SNAPSHOT_COUNT,
) -> dict[str, Path]:
    """Write the figures of :data:`FIGURES` for the runs into ``out_dir``.

    Parameters
    ----------
    runs : sequence of RunSeries
        One run, or several to overlay.
    out_dir : str or Path
        Directory for the PNG files (created).
    prefix : str
        Prepended to every file name.
    names : sequence of str, optional
        Subset of :data:`FIGURES` keys; default all.
    snapshot_count : int
        Instants shown in the geometry figures.

    Returns
    -------
    dict
        Figure name -> PNG path.
    """
    if not runs:
        raise ValueError("plot_all needs at least one run")
    out = Path(out_dir)
    chosen = list(FIGURES) if names is None else list(names)
    unknown = [n for n in chosen if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure names {unknown}; known: {list(FIGURES)}")
    written = {}
    for name in chosen:
        path = out / f"{prefix}{name}.png"
        if name in ("geometry", "tether_shape"):
            written[name] = FIGURES[name](runs, path, count=snapshot_count)
        else:
            written[name] = FIGURES[name](runs, path)
    return written
