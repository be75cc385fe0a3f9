"""Libration at a deployed length: one function for the batch summary and the analysis table.

The reference values come from synthetic series whose crossing is known in closed
form, not from the function under test.
"""

import math

import numpy as np
import pytest

from esail_ros import batch
from esail_ros.analysis import summary
from esail_ros.analysis.metrics import (
    LENGTH_TOLERANCE_M,
    finite_extreme,
    libration_at_length,
    libration_at_lengths,
    libration_table_deg,
)


def test_crossing_of_a_linear_reel_out_is_the_angle_at_that_time():
    # reel-out L(t) = 10 + 0.2 t sampled every 0.1 s, angle α(t) = −1e-3 t rad, both linear
    # in t, so the crossing of 110 m is at t = 500 s exactly and α there is −0.5 rad
    t = np.arange(0.0, 800.0, 0.1)
    deployed = 10.0 + 0.2 * t
    angle = -1e-3 * t
    for length, t_cross in ((110.0, 500.0), (130.0, 600.0), (160.0, 750.0)):
        assert libration_at_length(deployed, angle, length) == pytest.approx(
            -1e-3 * t_cross, abs=1e-12)


def test_crossing_between_coarse_samples_interpolates_in_length():
    # samples at t = 0, 7, 14 s of L = 10 + 0.2 t: 110 m is never sampled; the angle is
    # linear in L (α = 0.01 (L − 10) rad), so linear interpolation is exact at any length
    t = np.array([0.0, 7.0, 14.0, 700.0, 707.0])
    deployed = 10.0 + 0.2 * t
    angle = 0.01 * (deployed - 10.0)
    assert libration_at_length(deployed, angle, 110.0) == pytest.approx(1.0, abs=1e-12)
    assert libration_at_length(deployed, angle, 11.0) == pytest.approx(0.01, abs=1e-12)


def test_first_crossing_counts_and_unreached_lengths_are_reported_as_such():
    # the tether reaches 50 m, is reeled back (not physical, but a crossing must be the
    # first), and reaches 50 m again with another angle
    deployed = np.array([40.0, 50.0, 45.0, 50.0, 55.0])
    angle = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    assert libration_at_length(deployed, angle, 50.0) == pytest.approx(0.2)
    assert math.isnan(libration_at_length(deployed, angle, 56.0))
    assert libration_at_lengths(deployed, angle, (50.0, 56.0)) == [
        pytest.approx(math.degrees(0.2)), None]


def test_a_length_reached_up_to_rounding_counts_as_reached():
    # a 750 s run at 0.2 m/s from 10 m stores 159.99999999… after ~1e6 rounded increments
    deployed = np.array([150.0, 155.0, 160.0 - 0.1 * LENGTH_TOLERANCE_M])
    angle = np.array([0.0, -0.5, -1.0])
    assert libration_at_length(deployed, angle, 160.0) == pytest.approx(-1.0)
    assert math.isnan(libration_at_length(deployed - 10 * LENGTH_TOLERANCE_M, angle, 160.0))


def test_gaps_of_a_recording_are_skipped():
    deployed = np.array([100.0, np.nan, 120.0])
    angle = np.array([0.0, 5.0, 2.0])
    assert libration_at_length(deployed, angle, 110.0) == pytest.approx(1.0)


def test_table_per_tether_and_the_batch_and_analysis_use_the_same_function():
    t = np.arange(0.0, 100.0, 1.0)
    # tether 2 deploys at half the speed: it reaches 20 m at t = 50 s, never 40 m
    deployed = np.column_stack([10.0 + 0.4 * t, 10.0 + 0.2 * t])
    angle = np.column_stack([np.radians(t / 10.0), np.radians(-t / 10.0)])
    table = libration_table_deg(deployed, angle, (20.0, 40.0))
    assert table[20.0] == [pytest.approx(2.5), pytest.approx(-5.0)]
    assert table[40.0][0] == pytest.approx(7.5) and math.isnan(table[40.0][1])
    assert batch.libration_at_lengths is libration_at_lengths
    assert summary.libration_at_length is libration_at_length


def test_finite_extreme_ignores_missing_samples():
    assert finite_extreme(np.array([np.nan, 3.0, -1.0]), np.min) == -1.0
    assert math.isnan(finite_extreme(np.array([np.nan]), np.max))
