"""Butcher tableaux of the s-stage Gauss–Legendre collocation methods (order 2s,
symplectic, A-stable). Methods that differ only by coefficients are data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ButcherTableau:
    """Coefficients (A, b, c) of an implicit Runge–Kutta method and its order."""

    name: str
    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int

    @property
    def stages(self) -> int:
        return self.b.shape[0]


_R3 = np.sqrt(3.0)
_R15 = np.sqrt(15.0)

GAUSS_1 = ButcherTableau(
    "Gauss-Legendre 1 (implicit midpoint)",
    A=np.array([[0.5]]), b=np.array([1.0]), c=np.array([0.5]), order=2,
)
GAUSS_2 = ButcherTableau(
    "Gauss-Legendre 2",
    A=np.array([[0.25, 0.25 - _R3 / 6.0], [0.25 + _R3 / 6.0, 0.25]]),
    b=np.array([0.5, 0.5]),
    c=np.array([0.5 - _R3 / 6.0, 0.5 + _R3 / 6.0]),
    order=4,
)
GAUSS_3 = ButcherTableau(
    "Gauss-Legendre 3",
    A=np.array([
        [5.0 / 36.0, 2.0 / 9.0 - _R15 / 15.0, 5.0 / 36.0 - _R15 / 30.0],
        [5.0 / 36.0 + _R15 / 24.0, 2.0 / 9.0, 5.0 / 36.0 - _R15 / 24.0],
        [5.0 / 36.0 + _R15 / 30.0, 2.0 / 9.0 + _R15 / 15.0, 5.0 / 36.0],
    ]),
    b=np.array([5.0 / 18.0, 4.0 / 9.0, 5.0 / 18.0]),
    c=np.array([0.5 - _R15 / 10.0, 0.5, 0.5 + _R15 / 10.0]),
    order=6,
)

GAUSS_LEGENDRE = {1: GAUSS_1, 2: GAUSS_2, 3: GAUSS_3}


def gauss_legendre(stages: int) -> ButcherTableau:
    """The s-stage Gauss–Legendre tableau, s in {1, 2, 3}."""
    try:
        return GAUSS_LEGENDRE[stages]
    except KeyError:
        raise ValueError(f"Gauss-Legendre stages must be 1, 2 or 3, got {stages}") from None
