"""`esail run --set NAME=VALUE`: a model parameter for one run, e.g. the feedback thrust
law (docs/model.md §17); a bad value exits 2 with one line naming the parameter."""

from __future__ import annotations

import numpy as np
import pytest

from .helpers import esail


@pytest.mark.parametrize("option, named", [
    ("thrust_law=bang-bang", "'thrust_law' = 'bang-bang'"),
    ("max_feedback_thrust_n=-0.01", "'max_feedback_thrust_n' = -0.01"),
    ("thrust_law=constant,feedback", "one value per parameter"),
])
def test_a_bad_set_exits_2_naming_it(tmp_path, option, named):
    done = esail("run", "D", "--set", option, "--no-progress", "--out",
                 str(tmp_path / "x.npz"), cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("esail run: ") and named in lines[0], lines
    assert done.stdout == "" and not (tmp_path / "x.npz").exists()


def test_set_thrust_law_feedback_commands_the_coriolis_feedforward(tmp_path):
    out = tmp_path / "d.npz"
    done = esail("run", "D", "--duration", "0.5", "--dt", "0.01", "--set",
                 "thrust_law=feedback", "--no-progress", "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    thrust = np.load(out)["thrust"]
    # 10 m deployed at 0.2 m/s, spin 0.48 deg/s, no libration yet: 2 ω v (m_RU + ρA L/2)
    # = 2 · 8.37758e-3 · 0.2 · (1.5 + 3.08e-5) = 5.02665e-3 N, not the case's 0.005 N
    assert thrust[1:] == pytest.approx(np.full_like(thrust[1:], 5.0267e-3), rel=1e-4)
