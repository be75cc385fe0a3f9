"""`esail analyze`: every figure written, non-empty and a readable PNG."""

from __future__ import annotations

import pytest
from matplotlib.image import imread

from esail_ros.analysis import analyze_main
from esail_ros.analysis.plots import FIGURES, envelope

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_outputs(out, capsys) -> None:
    for name in FIGURES:
        path = out / f"{name}.png"
        assert path.exists(), f"{name}.png not written"
        assert path.stat().st_size > 10_000, f"{name}.png is nearly empty"
        assert path.read_bytes()[:8] == PNG_MAGIC
        image = imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 600
        assert image[..., :3].std() > 0.01, f"{name}.png is blank"
    assert (out / "summary.md").stat().st_size > 0
    assert (out / "summary.csv").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| run |" in printed


@pytest.mark.timeout(120)
def test_analyze_real_batch_and_recording_overlaid(batch_result, batch_recording, tmp_path, capsys):
    out = tmp_path / "figs"
    assert analyze_main([str(batch_result), str(batch_recording), "--out", str(out)]) == 0
    _check_outputs(out, capsys)


@pytest.mark.timeout(120)
def test_analyze_one_recording(synthetic_recording, tmp_path, capsys):
    out = tmp_path / "figs"
    assert analyze_main([str(synthetic_recording), "--out", str(out), "--lengths", "50,110"]) == 0
    _check_outputs(out, capsys)
    assert "at 50 m" in (out / "summary.md").read_text()


def test_analyze_bad_arguments(synthetic_result, tmp_path):
    with pytest.raises(SystemExit):
        analyze_main([str(synthetic_result), "--figures", "nope", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        analyze_main([str(synthetic_result), "--lengths", "-3", "--out", str(tmp_path)])


def test_envelope_keeps_extremes():
    import numpy as np

    t = np.linspace(0.0, 1.0, 100_001)
    y = np.sin(2 * np.pi * 300 * t)
    y[53_210] = 5.0
    x2, y2 = envelope(t, y, max_points=2000)
    assert y2.size <= 2000
    assert y2.max() == 5.0 and y2.min() == pytest.approx(-1.0, abs=1e-3)
    assert np.all(np.diff(x2) >= 0)
