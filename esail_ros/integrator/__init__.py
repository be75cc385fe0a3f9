"""Gauss–Legendre implicit Runge–Kutta integration of the tether–hub equations (no ROS)."""

from .tableaux import GAUSS_LEGENDRE, ButcherTableau, gauss_legendre

__all__ = ["GAUSS_LEGENDRE", "ButcherTableau", "gauss_legendre"]
