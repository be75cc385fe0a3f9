"""Time alignment of a recording's topics on one time axis (integer nanoseconds).

A recording's topics are published at different rates (odometry and commands at
every control tick, the state topics at the publish rate) and a live recorder may
miss a message. The reader takes the header stamps of ``/esail/tethers/reels`` as
the time axis and matches every other topic to it by stamp: `match_nearest` pairs a
sample only with the source sample at (nearly) the same stamp, never a neighbour;
`latest_at_or_before` carries a value that is published on change (a jam) forward.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "axis_tolerance_ns",
    "latest_at_or_before",
    "match_nearest",
    "stamp_period_ns",
    "unwrap_finite_rows",
]


def axis_tolerance_ns(t_axis_ns: np.ndarray) -> int:
    """Largest stamp difference that still counts as the same sample: a quarter of the
    axis' median spacing (1 ns for a single sample)."""
    if t_axis_ns.size < 2:
        return 1
    return int(max(1, 0.25 * np.median(np.diff(t_axis_ns))))


def stamp_period_ns(stamps_ns: np.ndarray) -> int:
    """Median spacing of the distinct stamps, ns; 0 if there are fewer than two."""
    u = np.unique(np.asarray(stamps_ns, dtype=np.int64))
    return int(np.median(np.diff(u))) if u.size > 1 else 0


def match_nearest(t_main_ns: np.ndarray, t_src_ns: np.ndarray,
                  tol_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Match every main sample with the source sample closest in stamp.

    A main sample gets a source sample only if their stamps differ by at most
    ``tol_ns`` and by at most a quarter of the source's own spacing; a source
    published faster than the main axis (odometry at every control tick) thus gives
    the sample at the same stamp, never a neighbour.

    Parameters
    ----------
    t_main_ns : ndarray of int64, shape (N,)
        The time axis, sorted, ns.
    t_src_ns : ndarray of int64, shape (S,)
        Stamps of the source, in any order, ns.
    tol_ns : int
        Largest accepted difference, ns.

    Returns
    -------
    main_index, source_index : ndarray of int64
        Matched pairs: indices into ``t_main_ns`` and into ``t_src_ns`` as given.
    """
    empty = np.zeros(0, dtype=np.int64)
    if t_src_ns.size == 0 or t_main_ns.size == 0:
        return empty, empty
    order = np.argsort(t_src_ns, kind="stable")
    src = t_src_ns[order]
    steps = np.diff(src)
    steps = steps[steps > 0]
    if steps.size:
        tol_ns = min(tol_ns, max(1, int(0.25 * np.median(steps))))
    pos = np.searchsorted(src, t_main_ns)
    lo = np.clip(pos - 1, 0, src.size - 1)
    hi = np.clip(pos, 0, src.size - 1)
    pick = np.where(np.abs(src[hi] - t_main_ns) < np.abs(src[lo] - t_main_ns), hi, lo)
    ok = np.abs(src[pick] - t_main_ns) <= tol_ns
    return np.flatnonzero(ok), order[pick[ok]]


def latest_at_or_before(t_known_ns: np.ndarray, t_query_ns: np.ndarray) -> np.ndarray:
    """Index of the latest known sample at or before each query time; -1 before the first.

    ``t_known_ns`` must be sorted (ties: the last one wins).
    """
    return np.searchsorted(t_known_ns, t_query_ns, side="right") - 1


def unwrap_finite_rows(a: np.ndarray) -> np.ndarray:
    """``np.unwrap`` of angles (N, k) along time, over the rows without NaN only."""
    out = a.copy()
    ok = np.all(np.isfinite(a), axis=1)
    if ok.any():
        out[ok] = np.unwrap(a[ok], axis=0)
    return out
