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
        ("    strain_jump_max: -0.001", "strain_jump_max"),
        ("    predictor_distance_max: -1.0", "predictor_distance_max"),
        ("    predictor_distance_max: .inf", "predictor_distance_max"),
        ("    energy_jump_max: large", "energy_jump_max"),
        ("    energy_jump_max: -10.0", "energy_jump_max"),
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


@pytest.mark.parametrize("name", ["dt_s", "energy_jump_max"])
def test_cli_run_refuses_bad_file_naming_the_parameter(tmp_path, name):
    path = _write(tmp_path, f"/**:\n  ros__parameters:\n    {name}: -1.0\n")
    proc = subprocess.run([sys.executable, "-m", "esail_ros.cli", "run", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert f"'{name}'" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_guard_bounds_load_from_a_file_and_zero_turns_a_guard_off(tmp_path):
    path = _write(tmp_path, """\
        /**:
          ros__parameters:
            case: E
            strain_jump_max: 0.0
            predictor_distance_max: 500
            energy_jump_max: 2.5e+2
        """)
    params = load_parameter_file(path)
    assert (params.strain_jump_max, params.predictor_distance_max,
            params.energy_jump_max) == (0.0, 500.0, 250.0)
    assert isinstance(params.predictor_distance_max, float)


def test_base_of_a_case_letter_is_its_file_and_a_label_keeps_the_defaults():
    from esail_ros.model.parameters import base_parameters

    assert base_parameters("J").jam_tether == 1 and base_parameters("j").case == "J"
    assert base_parameters("") == load_parameter_file("E")
    mine = base_parameters("my_run")
    assert mine.case == "my_run" and mine.hub_mass_kg == ModelParameters().hub_mass_kg


def test_every_field_has_a_description_and_the_ranges_match_validation():
    import dataclasses
    import math

    from esail_ros.model.parameters import DESCRIPTIONS, field_names, parameter_range

    assert set(field_names()) == set(DESCRIPTIONS) and "extra" not in field_names()
    base = ModelParameters()
    for name in field_names():
        bounds = parameter_range(name, base.tether_count)
        if bounds is None:
            continue
        lower, upper, exclusive = bounds
        kind = type(getattr(base, name))
        below = lower - (1 if kind is int else max(1e-9, abs(lower) * 1e-9))
        # just outside the range: validation refuses it (the declared range says so too)
        try:
            dataclasses.replace(base, **{name: kind(below)}).replace()
        except ParameterError as exc:
            assert f"'{name}'" in str(exc)
        else:
            pytest.fail(f"{name} = {below} below the declared range was accepted")
        if exclusive:
            with pytest.raises(ParameterError):
                dataclasses.replace(base, **{name: kind(lower)}).replace()
        if math.isfinite(upper) and upper < 2**62:
            with pytest.raises(ParameterError, match=f"'{name}'"):
                dataclasses.replace(base, **{name: kind(upper + 1)}).replace()


def test_p_overrides_of_the_command_line_for_this_node():
    from esail_ros.nodes import p_overrides_from_argv

    argv = ["prog", "-p", "x:=1", "--ros-args", "-p", "hub_mass_kg:=500", "-p",
            "esail_controller:thrust_n:=0.1", "--param", "esail_simulator:dt_s:=1e-3",
            "-p", "/**:control:=sampled", "-p", "initial_euler_rad:=[0, 0.1, 0]",
            "-p", "sun_gravity:=false", "--", "-p", "y:=2"]
    got = p_overrides_from_argv(argv, "esail_simulator")
    assert got == {"hub_mass_kg": 500, "dt_s": 1e-3, "control": "sampled",
                   "initial_euler_rad": [0, 0.1, 0], "sun_gravity": False}
    assert type(got["hub_mass_kg"]) is int
    assert p_overrides_from_argv(argv, "esail_controller")["thrust_n"] == 0.1
