"""The stepping core against the golden results (tests/golden/, written by
tests/golden/make_golden.py from commit 0c48ee5, before any restructuring): every case
A–J (G, I, J at dt 0.002 s, where 0.01 s is wrong, issue #13), Case E at the paper's
step and Case E under the sampled law.

The suite checks the first PREFIX_S seconds of each run against the golden samples of
that span (every per-sample series); `ESAIL_GOLDEN_FULL=1` runs the whole 750 s and
also compares the snapshots and the summary, as a restructuring of the core must.

Agreement: for a float array, |a − g| ≤ 1e-8 · max|g| + 1e-12 (relative to the array's
own scale, so that a quantity crossing zero is not judged by its zeros; the floor, in SI
units, for arrays that are zero but for rounding, as Case A's libration); integer and
boolean arrays and shapes exactly; Newton's final residual, rounding noise below the
tolerance, to the tolerance.

Why 1e-8 and not rounding: the compiled core (issue #9) keeps the factored Jacobian and
the predictor across control periods, so Newton stops at other iterates than the golden
run's, anywhere inside its tolerance e_max = 1e-10 N on the RMS stage residual. Against
row forces of order m_RU · |a| ≈ 1e-2 N that is 1e-8 relative per step; the 20 s
prefixes measured 5e-10 (tensions, librations of Cases B–J). A change of the physics
moves them by far more (a 1e-6 relative change of EA moves the tensions by 1e-6).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from esail_ros.batch import SERIES, run_case
from tests.golden.make_golden import (
    GOLDEN_RUNS,
    OUTPUT_INTERVAL_S,
    SNAPSHOT_INTERVAL_S,
    WALL_CLOCK_KEYS,
    run_golden,
)

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
RELATIVE = 1e-8
FLOOR = 1e-12  # SI units
# absolute bounds: Newton's final residual is rounding noise below its tolerance; the
# continuous PD law's gains (1e6 N m/rad) turn the attitude's Newton-level differences
# (1e-15 rad) into 1e-9 N m of control torque
NOISE_KEYS = {"residual": 1e-10, "control_torque": 1e-9}
PREFIX_S = 20.0
FULL = os.environ.get("ESAIL_GOLDEN_FULL") == "1"


def _agree(name: str, key: str, got, want) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{name}/{key}: shape {got.shape} != {want.shape}"
    if key in NOISE_KEYS:
        assert np.max(np.abs(got - want), initial=0.0) <= NOISE_KEYS[key], f"{name}/{key}"
        return
    if want.dtype.kind in "biu":
        assert np.array_equal(got, want), f"{name}/{key} differs"
        return
    scale = float(np.max(np.abs(want))) if want.size else 0.0
    err = float(np.max(np.abs(got - want))) if want.size else 0.0
    assert err <= RELATIVE * scale + FLOOR, (
        f"{name}/{key}: max |diff| {err:.3e} > 1e-8 x {scale:.3e} + 1e-12")


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", list(GOLDEN_RUNS))
def test_golden(name: str) -> None:
    golden = np.load(GOLDEN_DIR / f"golden_{name}.npz")
    if FULL:
        arrays, summary, _ = run_golden(name)
        assert sorted(arrays) == sorted(golden.files)
        for key in golden.files:
            _agree(name, key, arrays[key], golden[key])
        want = json.loads((GOLDEN_DIR / f"golden_{name}.json").read_text())
        assert {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS} == want
        return
    case, dt_s, duration_s, control = GOLDEN_RUNS[name]
    span_s = min(PREFIX_S, duration_s)
    arrays = run_case(case, duration_s=span_s, dt_s=dt_s, control=control, progress=False,
                      output_interval_s=OUTPUT_INTERVAL_S,
                      snapshot_interval_s=SNAPSHOT_INTERVAL_S).arrays
    rows = int(np.count_nonzero(golden["t"] <= span_s + 1e-9))
    assert arrays["t"].shape[0] == rows, f"{name}: {arrays['t'].shape[0]} samples != {rows}"
    for key in ("t", *SERIES):
        _agree(name, key, arrays[key], golden[key][:rows])
