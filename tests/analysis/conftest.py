"""Fixtures of the analysis tests: short real batch results and recordings."""

from __future__ import annotations

import importlib.util
import inspect
from pathlib import Path

import pytest
from analysis_helpers import (
    SHORT_CASE,
    SHORT_DT_S,
    SHORT_DURATION_S,
    SHORT_OUTPUT_INTERVAL_S,
    SHORT_SNAPSHOT_INTERVAL_S,
    write_recording_from_result,
    write_synthetic_result,
)


def batch_available() -> bool:
    """Whether the physics core's batch runner is importable."""
    return importlib.util.find_spec("esail_ros.batch") is not None


def run_short_case(out_path: Path, case: str = SHORT_CASE, control: str = "sampled") -> Path:
    """Run a short real batch case and return its result file.

    Samples every control period (as the service publishes) and takes node
    snapshots every 0.5 s, so that a short run has enough of both.
    """
    from esail_ros.batch import run_case

    kwargs = {
        "duration_s": SHORT_DURATION_S,
        "dt_s": SHORT_DT_S,
        "control": control,
        "out_path": out_path,
        "progress": False,
        "output_interval_s": SHORT_OUTPUT_INTERVAL_S,
        "snapshot_interval_s": SHORT_SNAPSHOT_INTERVAL_S,
    }
    params = inspect.signature(run_case).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        kwargs = {k: v for k, v in kwargs.items() if k in params}
    run_case(case, **kwargs)
    assert out_path.exists(), f"run_case wrote no result at {out_path}"
    return out_path


@pytest.fixture(scope="session")
def synthetic_result(tmp_path_factory) -> Path:
    """A kinematic result file that passes 110 m (format tests only)."""
    return write_synthetic_result(tmp_path_factory.mktemp("syn") / "synthetic.npz")


@pytest.fixture(scope="session")
def synthetic_recording(synthetic_result, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synrec") / "synthetic.mcap"
    write_recording_from_result(synthetic_result, out, stride=1, chunk_size=16 * 1024)
    return out


@pytest.fixture(scope="session")
def batch_result(tmp_path_factory) -> Path:
    """A short real batch result of Case E (sampled control, as the ROS run)."""
    if not batch_available():
        pytest.skip("esail_ros.batch (the physics core's batch runner) is not there yet")
    return run_short_case(tmp_path_factory.mktemp("batch") / "case_E_short.npz")


@pytest.fixture(scope="session")
def batch_recording(batch_result, tmp_path_factory) -> Path:
    """A recording of the service's topics filled from the real batch result."""
    out = tmp_path_factory.mktemp("rec") / "case_E_short.mcap"
    write_recording_from_result(batch_result, out, stride=1, chunk_size=32 * 1024)
    return out
