"""Headline figures of a run, computed once for the batch summary and the analysis table.

Only numpy: the batch runner imports this module, and the analysis package must
stay importable without rclpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "LENGTH_TOLERANCE_M",
    "LIBRATION_REPORT_LENGTHS_M",
    "finite_extreme",
    "libration_at_length",
    "libration_at_lengths",
    "libration_table_deg",
]

#: Deployed lengths at which the in-plane libration is reported, m (the paper's Table 4).
LIBRATION_REPORT_LENGTHS_M: tuple[float, ...] = (110.0, 130.0, 160.0)

#: A tether counts as having reached a length within this much, m: its reel coordinate
#: p₁ accumulates rounding over ~1e6 steps, so 160 m may be stored as 159.99999999.
LENGTH_TOLERANCE_M = 1e-6


def libration_at_length(deployed_length_m: np.ndarray, angle_rad: np.ndarray,
                        length_m: float) -> float:
    """Angle at the first sample time a tether reaches a deployed length.

    Linear interpolation in deployed length between the last sample below
    ``length_m`` and the first at or above ``length_m − LENGTH_TOLERANCE_M``; a
    tether already that long at the first sample gives the first sample's angle.
    Non-finite samples (a recording's gaps) are skipped.

    Parameters
    ----------
    deployed_length_m : ndarray, shape (N,)
        Unstretched deployed length of one tether over time, m.
    angle_rad : ndarray, shape (N,)
        The angle on the same samples, rad.
    length_m : float
        Deployed length of interest, m.

    Returns
    -------
    float
        The angle, rad; NaN if the tether never reached ``length_m``.
    """
    L = np.asarray(deployed_length_m, dtype=float)
    a = np.asarray(angle_rad, dtype=float)
    ok = np.isfinite(L) & np.isfinite(a)
    L, a = L[ok], a[ok]
    hits = np.flatnonzero(L >= length_m - LENGTH_TOLERANCE_M)
    if hits.size == 0:
        return math.nan
    k = int(hits[0])
    if k == 0 or L[k] <= length_m:
        # at the first sample, or reached within the tolerance: no bracket to interpolate
        return float(a[k])
    w = (length_m - L[k - 1]) / (L[k] - L[k - 1])
    return float(a[k - 1] + w * (a[k] - a[k - 1]))


def libration_at_lengths(deployed_length_m: np.ndarray, angle_rad: np.ndarray,
                         lengths_m: Sequence[float] = LIBRATION_REPORT_LENGTHS_M,
                         ) -> list[float | None]:
    """:func:`libration_at_length` at several lengths, in degrees, None where not reached.

    The form of the batch summary (JSON has no NaN).

    Parameters
    ----------
    deployed_length_m : ndarray, shape (N,)
        Deployed length of one tether, m.
    angle_rad : ndarray, shape (N,)
        The angle on the same samples, rad.
    lengths_m : sequence of float
        Deployed lengths of interest, m.

    Returns
    -------
    list of float or None
        One angle per length, deg.
    """
    out: list[float | None] = []
    for length in lengths_m:
        angle = libration_at_length(deployed_length_m, angle_rad, float(length))
        out.append(None if math.isnan(angle) else math.degrees(angle))
    return out


def libration_table_deg(deployed_length_m: np.ndarray, angle_rad: np.ndarray,
                        lengths_m: Sequence[float] = LIBRATION_REPORT_LENGTHS_M,
                        ) -> dict[float, list[float]]:
    """Angle of every tether at each length, deg, NaN where a tether did not reach it.

    Parameters
    ----------
    deployed_length_m : ndarray, shape (N, m)
        Deployed length of each tether, m.
    angle_rad : ndarray, shape (N, m)
        The angle of each tether on the same samples, rad.
    lengths_m : sequence of float
        Deployed lengths of interest, m.

    Returns
    -------
    dict
        length (m) -> list of m angles, deg.
    """
    L = np.asarray(deployed_length_m, dtype=float)
    a = np.asarray(angle_rad, dtype=float)
    return {float(length): [math.degrees(libration_at_length(L[:, j], a[:, j], float(length)))
                            for j in range(L.shape[1])]
            for length in lengths_m}


def finite_extreme(values: np.ndarray, reduce: Callable[[np.ndarray], float]) -> float:
    """``reduce`` (e.g. np.min) over the finite entries of ``values``; NaN if there are none.

    Parameters
    ----------
    values : ndarray
        Any shape; NaN marks a missing sample.
    reduce : callable
        A reduction of a 1-D array to a scalar.

    Returns
    -------
    float
    """
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(reduce(a)) if a.size else math.nan
