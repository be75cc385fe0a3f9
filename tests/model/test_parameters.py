"""Bad configurations are refused at load, with a message naming the parameter."""

import subprocess
import sys
import textwrap

import pytest

from esail_ros.model.parameters import (
    ModelParameters,
    ParameterError,
    load_node_parameters,
    load_parameter_file,
)


def _write(tmp_path, body: str):
    path = tmp_path / "case.yaml"
    path.write_text(textwrap.dedent(body))
    return path


@pytest.mark.parametrize("letter", list("ABCDEFGHIJ"))
def test_every_case_file_loads(letter):
    params = load_parameter_file(letter)
    assert params.case == letter


@pytest.mark.parametrize(
    "line,name",
    [
        ("    no_such_parameter: 1.0", "no_such_parameter"),
        ("    initial_length_m: -10.0", "initial_length_m"),
        ("    standard_element_length_m: -20.0", "standard_element_length_m"),
        ("    dt_s: 0.0", "dt_s"),
        ("    dt_s: -0.001", "dt_s"),
        ("    tether_count: 1", "tether_count"),
        ("    jam_tether: 5", "jam_tether"),
        ("    stages: 4", "stages"),
        ("    control: bang_bang", "control"),
        ("    thrust_n: fast", "thrust_n"),
        ("    initial_omega_deg_s: [0.0, 0.48]", "initial_omega_deg_s"),
    ],
)
def test_bad_values_are_refused_with_their_name(tmp_path, line, name):
    path = _write(tmp_path, "/**:\n  ros__parameters:\n    case: X\n" + line + "\n")
    with pytest.raises(ParameterError, match=f"'{name}'"):
        load_parameter_file(path)


def test_unknown_case_is_refused():
    with pytest.raises(ParameterError, match="'case'"):
        load_parameter_file("Q")


def test_not_yaml_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("/**: [unclosed\n")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_parameter_file(path)


def test_defaults_are_the_papers():
    p = ModelParameters()
    assert p.rho_a_kg_m == pytest.approx(6.16e-6, rel=1e-3)
    assert p.ea_n == pytest.approx(299.4, rel=1e-3)
    assert p.hub_inertia_kg_m2[0, 0] == pytest.approx(533.33, rel=1e-4)
    assert p.hub_inertia_kg_m2[2, 2] == pytest.approx(800.0)
    assert p.anchor_positions_body_m.tolist() == [
        [2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-2.0, 0.0, 0.0], [0.0, -2.0, 0.0]]
    assert p.division_lengths_m[0] == pytest.approx(33.0)
    assert p.standard_lengths_m[3] == pytest.approx(20.6)


def test_node_section_is_read(tmp_path):
    path = _write(tmp_path, """\
        /**:
          ros__parameters:
            case: E
        esail_simulator:
          ros__parameters:
            publish_rate_hz: 10.0
        """)
    assert load_node_parameters(path, "esail_simulator") == {"publish_rate_hz": 10.0}


def test_cli_run_refuses_bad_file_naming_the_parameter(tmp_path):
    path = _write(tmp_path, "/**:\n  ros__parameters:\n    dt_s: -1.0\n")
    proc = subprocess.run([sys.executable, "-m", "esail_ros.cli", "run", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "'dt_s'" in proc.stderr
