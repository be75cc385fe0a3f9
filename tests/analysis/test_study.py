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
def test_report_has_every_section_with_its_figures(synthetic_result, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = []
        for case in "ABCDEFGHIJ":
            run = read_run(synthetic_result, label=case)
            run.case = case
            runs.append(run)
    report = write_report(runs, tmp_path)
    text = report.read_text()
    for sec in STUDY_SECTIONS:
        assert f"## {sec.title}" in text
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == sum(len(sec.figures) for sec in STUDY_SECTIONS)
    for link in links:
        assert (tmp_path / link).stat().st_size > 10_000
    assert "| A |" in text and "| J |" in text
    assert (tmp_path / "summary.csv").exists()
    # sections come in the paper's order
    order = [text.index(f"## {sec.title}") for sec in STUDY_SECTIONS]
    assert order == sorted(order)


@pytest.mark.timeout(240)
def test_study_runs_cases_in_parallel_and_writes_the_report(batch_result, tmp_path):
    """Two real short cases on two processes (batch_result: the runner exists)."""
    stream = io.StringIO()
    result = run_study(
        ["A", "E"], out_dir=tmp_path, duration_s=0.5, dt_s=SHORT_DT_S, jobs=2, stream=stream
    )
    log = stream.getvalue()
    assert re.search(r"\[\d/2\] case A: end_time", log), log
    assert re.search(r"\[\d/2\] case E: end_time", log), log
    assert all(oc.ok for oc in result.outcomes)
    text = result.report_path.read_text()
    assert "## Case A: validation" in text
    assert "## Cases D and E" in text and "*Not run: D.*" in text
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (tmp_path / link).stat().st_size > 0
    assert (tmp_path / "runs" / "case_A.npz").exists()
    # a second call reuses the result files instead of running again
    stream = io.StringIO()
    run_study(["A"], out_dir=tmp_path, duration_s=0.5, dt_s=SHORT_DT_S, reuse=True, stream=stream)
    assert "reusing" in stream.getvalue()


@pytest.mark.timeout(120)
def test_a_failing_case_is_reported_not_raised(batch_result, tmp_path):
    stream = io.StringIO()
    outcomes = run_cases(
        [str(tmp_path / "no_such_case.yaml")], tmp_path, duration_s=0.1, jobs=1, stream=stream
    )
    assert not outcomes[0].ok
    assert "FAILED" in stream.getvalue()
