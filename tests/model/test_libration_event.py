"""The wrap test of every step (`gauss.libration_exceeds`) answers inside a cone about
the anchor's X' axis without arctangents (`gauss.LIBRATION_CONE_RAD`): its answers must
be those of the libration angles themselves, inside, at and outside the cone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from esail_ros.integrator.gauss import libration_exceeds
from esail_ros.model.frames import rotation_b2g
from esail_ros.model.kernels import model_constants
from esail_ros.model.parameters import load_parameter_file


def _exceeds_by_angles(model, hub, x):
    """The in-plane and out-of-plane angles of the one tether (nodes 0 and 1), as
    outputs.py defines them, against the wrap angle."""
    R = np.asarray(rotation_b2g(hub[6:9]))
    Ra = model.anchor_frames[0] @ (R.T @ (x[1] - x[0]))
    alpha = math.atan2(Ra[1], Ra[0])
    beta = math.atan2(Ra[2], math.hypot(Ra[0], Ra[1]))
    return abs(alpha) > model.wrap_rad or abs(beta) > model.wrap_rad


@pytest.mark.parametrize("wrap_deg", [10.0, 27.0, 45.0, 90.0])
def test_the_wrap_test_agrees_with_the_libration_angles(wrap_deg):
    model = model_constants(load_parameter_file("E").replace(wrap_angle_deg=wrap_deg))
    rng = np.random.default_rng(int(wrap_deg))
    node_start = np.array([0], dtype=np.int64)
    node_count = np.array([2], dtype=np.int64)
    checked = 0
    for _ in range(3000):
        hub = np.zeros(12)
        hub[6:9] = rng.uniform(-0.5, 0.5, 3)
        R = np.asarray(rotation_b2g(hub[6:9]))
        # a tether direction in anchor-frame angles, many near the cone's edge
        # (atan(1/2) = 26.57°) and near the wrap angle
        alpha = math.radians(rng.choice([rng.uniform(-100, 100), 26.565 * rng.choice([-1, 1]),
                                         wrap_deg * rng.choice([-1, 1])]))
        beta = math.radians(rng.uniform(-60, 60))
        Ra = np.array([math.cos(beta) * math.cos(alpha), math.cos(beta) * math.sin(alpha),
                       math.sin(beta)]) * rng.uniform(1.0, 200.0)
        x = np.zeros((2, 3))
        x[0] = R @ model.anchor_body_m[0]
        x[1] = x[0] + R @ (model.anchor_frames[0].T @ Ra)
        want = _exceeds_by_angles(model, hub, x)
        got = libration_exceeds(model, hub, x, node_start, node_count)
        # away from the wrap angle itself (rounding of the two formulas may differ there)
        if abs(abs(math.degrees(alpha)) - wrap_deg) > 1e-6:
            assert got == want, (wrap_deg, math.degrees(alpha), math.degrees(beta))
            checked += 1
    assert checked > 1500
