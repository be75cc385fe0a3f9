"""`esail study deployment` (issue #12 item 5) on a reduced plan: its report's structure,
and physical facts of its runs, done through the sweep engine on a LocalCluster.

The reduced plan keeps the run short (about 4,000 steps of 0.2 s in all): Case D capped
at 100 m, a map of two thrusts at 0.2 m/s capped at 100 m, the feedback law to 300 m.
"""

from __future__ import annotations

import re

import pytest

from esail_ros.analysis.deployment import DeploymentSettings, deployment_main
from esail_ros.sweep.engine import read_table

CAP_M = 100.0
SETTINGS = DeploymentSettings(dt_s=0.2, wrap_cap_m=CAP_M, constant_cases=("D",),
                              map_speeds_m_s=(0.2,), map_thrusts_n=(0.0, 0.005),
                              map_cap_m=CAP_M, feedback_lengths_m=(300.0,),
                              multi_feedback_length_m=None)


def _table_rows(text: str, heading: str) -> list[list[str]]:
    """The body rows of the first Markdown table after a heading."""
    part = text.split(heading, 1)[1]
    lines = [ln for ln in part.splitlines() if ln.startswith("|")]
    rows = []
    for ln in lines[2:]:  # header and the |---| line
        rows.append([c.strip() for c in ln.strip("|").split("|")])
        if part.split(ln, 1)[1].startswith("\n\n"):
            break
    return rows


@pytest.mark.timeout(240)
def test_deployment_report_on_a_reduced_plan(tmp_path):
    code = deployment_main([
        "--out", str(tmp_path), "--dt", "0.2", "--wrap-cap", f"{CAP_M:g}", "--cases", "D",
        "--speeds", "0.2", "--thrusts", "0,0.005", "--map-cap", f"{CAP_M:g}",
        "--feedback-length", "300", "--multi-feedback-length", "0", "--workers", "2",
        "--no-progress"])
    assert code == 0
    text = (tmp_path / "report.md").read_text()
    assert "step dt = 0.2 s" in text  # the settings are stated
    for heading in ("## Constant thrust", "## Deployment speed × constant thrust",
                    "## Feedback thrust law"):
        assert heading in text
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (tmp_path / link).stat().st_size > 5_000
    rows, _ = read_table(tmp_path)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)

    # Case D capped at 100 m: no wrap before the cap; the paper's 7,515 m is quoted
    (d,) = _table_rows(text, "## Constant thrust")
    assert d[0] == "D" and d[2] == "end_time" and d[5] == "7,515"
    assert float(d[4].replace(",", "")) == pytest.approx(CAP_M, abs=0.5)

    # the map: without thrust the Coriolis force of reel-out wraps the tether well
    # before 100 m (Case C, the same without thrust, wraps at 231.6 s, 56 m); 0.005 N
    # (about the remote unit's 2 m ω v = 5.03 mN) reaches the cap at a small lag (the
    # paper's Case D: 1.14 deg at 110 m)
    grid = {float(r[1]): r for r in _table_rows(text, "## Deployment speed")}
    assert grid[0.0][2] == "wrap" and 10.0 < float(grid[0.0][4]) < 0.9 * CAP_M
    assert grid[0.005][2] == "end_time" and float(grid[0.005][5]) < 2.0
    assert (tmp_path / "map" / "sweep.parquet").exists()

    # the feedback law reaches its target with |alpha| <= 2 deg, thrust in [0, 10 mN]
    (fb,) = _table_rows(text, "## Feedback thrust law")
    assert fb[3] == "end_time" and float(fb[4].replace(",", "")) >= 300.0 - 1e-6
    assert float(fb[5]) <= 2.0
    f_min, f_max = (float(v) for v in fb[6].split(" – "))
    assert 0.0 <= f_min <= f_max <= float(fb[7]) == 10.0


def test_settings_paragraph_names_the_step_and_caps():
    text = SETTINGS.describe()
    assert "dt = 0.2 s" in text and "capped at 100 m" in text and "not run" in text
