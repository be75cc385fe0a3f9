"""The summary table: libration at chosen lengths against an independent np.interp."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from esail_ros.analysis.reader import read_run
from esail_ros.analysis.summary import (
    NOT_REACHED,
    libration_at_length,
    summarize_run,
    summary_csv_rows,
    summary_markdown,
    write_summary,
)


def _interp_deg(npz_path, length_m: float) -> list[float]:
    """In-plane libration (deg) at a deployed length, straight from the raw arrays."""
    raw = np.load(npz_path)
    L, alpha = raw["deployed_length"], raw["libration_in_plane"]
    out = []
    for j in range(L.shape[1]):
        if L[:, j].max() < length_m:
            out.append(math.nan)
        else:
            out.append(math.degrees(np.interp(length_m, L[:, j], alpha[:, j])))
    return out


@pytest.mark.timeout(120)
def test_libration_at_a_chosen_length_matches_np_interp_real_run(batch_result):
    raw = np.load(batch_result)
    L = raw["deployed_length"]
    assert np.all(np.diff(L, axis=0) >= 0), "a deploying case: lengths never decrease"
    # a length every tether passes in the short run, off the sample grid
    chosen = float(L[0].max() + 0.37 * (L[-1].min() - L[0].max()))
    s = summarize_run(read_run(batch_result), lengths_m=[chosen, 110.0])
    np.testing.assert_allclose(
        s["libration_in_plane_deg"][chosen], _interp_deg(batch_result, chosen), rtol=1e-12
    )
    assert all(math.isnan(v) for v in s["libration_in_plane_deg"][110.0])


def test_libration_at_default_lengths_matches_np_interp(synthetic_result):
    run = read_run(synthetic_result)
    s = summarize_run(run)  # 110, 130, 160 m
    np.testing.assert_allclose(
        s["libration_in_plane_deg"][110.0],
        _interp_deg(synthetic_result, 110.0),
        rtol=1e-12,
        atol=1e-12,
    )
    assert all(math.isnan(v) for v in s["libration_in_plane_deg"][160.0])


def test_table_writes_not_reached_and_the_interpolated_value(synthetic_result, tmp_path):
    run = read_run(synthetic_result)
    md_path, csv_path = write_summary([run], tmp_path)
    md = md_path.read_text()
    assert NOT_REACHED in md and "end_time" in md
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1
    expected = _interp_deg(synthetic_result, 110.0)
    for j in range(4):
        value = float(rows[0][f"libration_in_plane_deg_tether_{j + 1}_at_110_m"])
        assert value == pytest.approx(expected[j], rel=1e-12)
        assert rows[0][f"libration_in_plane_deg_tether_{j + 1}_at_160_m"] == NOT_REACHED
    raw = np.load(synthetic_result)
    assert float(rows[0]["tension_hub_max_n"]) == pytest.approx(raw["tension_hub"].max())
    assert float(rows[0]["tension_remote_unit_min_n"]) == pytest.approx(
        raw["tension_remote_unit"].min()
    )
    assert float(rows[0]["newton_iterations_max"]) == raw["newton_iterations"].max()
    assert float(rows[0]["final_deployed_length_m_tether_2"]) == pytest.approx(
        raw["deployed_length"][-1, 1]
    )
    assert rows[0]["stop_reason"] == "end_time"


def test_libration_at_length_edges():
    L = np.array([10.0, 20.0, 30.0])
    a = np.array([0.0, 1.0, 3.0])
    assert libration_at_length(L, a, 25.0) == pytest.approx(2.0)
    assert libration_at_length(L, a, 30.0) == pytest.approx(3.0)
    assert math.isnan(libration_at_length(L, a, 30.5))
    # a tether that stops (jam) and stays short never reaches the length
    assert math.isnan(libration_at_length(np.array([10.0, 12.0, 12.0]), a, 20.0))


def test_markdown_and_csv_list_every_run(synthetic_result):
    runs = [read_run(synthetic_result, label="one"), read_run(synthetic_result, label="two")]
    md = summary_markdown(runs)
    assert "| one |" in md and "| two |" in md
    header, rows = summary_csv_rows(runs, lengths_m=[50.0])
    assert len(rows) == 2 and len(rows[0]) == len(header)
    assert "libration_in_plane_deg_tether_4_at_50_m" in header
