"""`esail study`: cases in parallel processes, one report organised as the paper."""

from __future__ import annotations

import io
import re
import warnings

import pytest
from analysis_helpers import SHORT_DT_S

from esail_ros.analysis import study_main
from esail_ros.analysis.reader import read_run
from esail_ros.analysis.study import (
    STUDY_SECTIONS,
    parse_cases,
    run_cases,
    run_study,
    write_report,
)
from esail_ros.sweep.engine import read_table


def test_parse_cases():
    assert parse_cases(None) == list("ABCDEFGHIJ")
    assert parse_cases("A-J") == list("ABCDEFGHIJ")
    assert parse_cases("e-i") == list("EFGHI")
    assert parse_cases("B,C,E") == ["B", "C", "E"]
    assert parse_cases(["BC", "E", "B"]) == ["B", "C", "E"]
    with pytest.raises(ValueError, match="K"):
        parse_cases("AK")
    with pytest.raises(ValueError, match="range"):
        parse_cases("J-A")


def test_study_main_refuses_bad_arguments(tmp_path):
    with pytest.raises(SystemExit):
        study_main(["AZ", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        study_main(["A", "--jobs", "0", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        study_main(["A", "--dt", "-1", "--out", str(tmp_path)])


@pytest.mark.timeout(120)
def test_report_has_every_section_and_its_figures(synthetic_result, tmp_path):
    # drawing is the cost (~1.5 s a figure): every section's text and tables without
    # figures, then the figures of one section (B vs C: four, the snapshot ones too)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = []
        for case in "ABE":  # enough to make every section: each has A, B or E in it
            run = read_run(synthetic_result, label=case)
            run.case = case
            runs.append(run)
    text = write_report(runs, tmp_path, figures=False).read_text()
    for sec in STUDY_SECTIONS:
        assert f"## {sec.title}" in text
    assert "*Not run: C.*" in text and "*Not run: F, G, H, I.*" in text
    assert "| A |" in text and "| E |" in text and "| J |" not in text and "![" not in text
    assert (tmp_path / "summary.csv").exists()
    # sections come in the paper's order
    order = [text.index(f"## {sec.title}") for sec in STUDY_SECTIONS]
    assert order == sorted(order)

    bc = next(sec for sec in STUDY_SECTIONS if sec.key == "BC")
    text = write_report(runs, tmp_path / "bc", sections=[bc]).read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(bc.figures) == 4
    for link in links:
        assert link.startswith("figures/BC_") and (tmp_path / "bc" / link).stat().st_size > 10_000


@pytest.mark.timeout(240)
def test_study_runs_cases_on_the_sweep_engine_and_writes_the_report(batch_result, tmp_path):
    """Two real short cases on a LocalCluster of two processes; the report's tables
    (its figures are the test above's)."""
    stream = io.StringIO()
    result = run_study(["A", "E"], out_dir=tmp_path, duration_s=0.5, dt_s=SHORT_DT_S,
                       jobs=2, stream=stream, figures=False)
    log = stream.getvalue()
    assert "running 2 case(s) on 2 process(es)" in log, log
    assert re.search(r"\[\d/2\] case A: end_time at t = 0\.5 s", log), log
    assert re.search(r"\[\d/2\] case E: end_time at t = 0\.5 s", log), log
    assert all(oc.ok and oc.stop_time_s == pytest.approx(0.5) for oc in result.outcomes)
    text = result.report_path.read_text()
    assert "## Case A: validation" in text
    assert "## Cases D and E" in text and "*Not run: D.*" in text
    assert "| A |" in text and "| E |" in text and "![" not in text
    # the engine's table and run files
    rows, meta = read_table(tmp_path)
    assert sorted(r["case"] for r in rows) == ["A", "E"] and meta["report"] == "study"
    for oc in result.outcomes:
        assert oc.result_path.parent == tmp_path / "runs" and oc.result_path.exists()
    # a second call reuses the result files instead of running again
    stream = io.StringIO()
    again = run_study(["A"], out_dir=tmp_path, duration_s=0.5, dt_s=SHORT_DT_S, reuse=True,
                      stream=stream, figures=False)
    assert "reusing" in stream.getvalue() and "running" not in stream.getvalue()
    assert again.outcomes[0].result_path == result.outcomes[0].result_path


@pytest.mark.timeout(120)
def test_a_failing_case_is_reported_not_raised(batch_result, tmp_path):
    stream = io.StringIO()
    outcomes = run_cases(
        [str(tmp_path / "no_such_case.yaml")], tmp_path, duration_s=0.1, jobs=1, stream=stream
    )
    assert not outcomes[0].ok
    assert "FAILED" in stream.getvalue()
