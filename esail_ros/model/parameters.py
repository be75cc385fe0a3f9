"""Physical and numerical parameters of the model (docs/model.md §1), their defaults,
validation, and loading from a ROS 2 parameter file (`/**: ros__parameters:`).

Validation happens once, here, at the edge: the core then trusts its inputs. Every error
names the parameter and the value that is wrong.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ASTRONOMICAL_UNIT_M = 1.495978707e11
CASE_LETTERS = "ABCDEFGHIJ"
THRUST_LAWS = ("constant", "feedback")
def _config_dir() -> Path:
    """The case files: beside the package in a source checkout or an editable install,
    else where a regular install puts them (setup.py: <prefix>/share/esail_ros/config,
    <prefix> being four levels above the package: <prefix>/lib/pythonX.Y/site-packages)."""
    here = Path(__file__).resolve()
    source = here.parents[2] / "config"
    if source.is_dir() or len(here.parents) < 6:
        return source
    installed = here.parents[5] / "share" / "esail_ros" / "config"
    return installed if installed.is_dir() else source


CONFIG_DIR = _config_dir()


class ParameterError(ValueError):
    """A parameter value (or file) is invalid; the message names the parameter."""


@dataclass(frozen=True)
class ModelParameters:
    """Every physical and numerical parameter of the model, SI units.

    The defaults are the paper's (Li, Zhu & Du 2021, Table 1-3) and docs/model.md §1.
    """

    case: str = "E"
    # hub (central spacecraft): a cylinder
    hub_mass_kg: float = 400.0
    hub_radius_m: float = 2.0
    hub_height_m: float = 2.0
    # tethers
    tether_count: int = 4
    anchor_radius_m: float = 2.0
    tether_density_kg_m3: float = 1440.0
    tether_diameter_m: float = 7.38e-5
    youngs_modulus_pa: float = 70.0e9
    initial_length_m: float = 10.0
    remote_unit_mass_kg: float = 1.5
    # orbit and gravity
    sun_gravity: bool = True
    sun_mu_m3_s2: float = 1.3271244e20
    initial_distance_m: float = ASTRONOMICAL_UNIT_M
    # attitude
    initial_euler_rad: tuple = (0.0, 0.0, 0.0)
    initial_omega_deg_s: tuple = (1.141e-5, 0.0, 0.48)
    desired_omega_deg_s: tuple = (1.141e-5, 0.0, 0.48)
    # control: "continuous" (paper, PD at every stage), "sampled" (ZOH), "off"
    control: str = "continuous"
    continuous_kp: float = 1.0e6
    continuous_kd: float = 1.0e6
    control_period_s: float = 0.01
    sampled_natural_frequency_rad_s: float = 2.0
    sampled_damping_ratio: float = 1.0
    # deployment, thrust, element division
    deploy_speed_m_s: float = 0.2
    thrust_n: float = 0.005
    # thrust law: "constant" (thrust_n) or "feedback" (docs/model.md §17)
    thrust_law: str = "constant"
    max_feedback_thrust_n: float = 0.01
    feedback_natural_frequency_rad_s: float = 0.02
    feedback_damping_ratio: float = 1.0
    multiple_elements: bool = True
    standard_element_length_m: float = 20.0
    division_factor: float = 1.65
    element_length_step: float = 0.01
    # jam: tether index (1-based, 0 = no jam) and time
    jam_tether: int = 0
    jam_time_s: float = 100.0
    # integration
    dt_s: float = 0.0005
    end_time_s: float = 750.0
    stages: int = 2
    newton_tolerance: float = 1.0e-10
    newton_max_iterations: int = 100
    max_step_halvings: int = 4
    jacobian_reuse_steps: int = 20
    # step-size control (docs/model.md §18): "fixed" steps of dt_s, or "adaptive"
    step_control: str = "fixed"
    rtol: float = 1.0e-6
    atol_m: float = 1.0e-6
    atol_rad: float = 1.0e-9
    dt_min_s: float = 1.0e-7
    dt_max_s: float = 0.0  # 0: the control period
    step_guards: bool = True
    strain_jump_max: float = 1.0e-3  # guard (a); 0: off
    predictor_distance_max: float = 1.0e3  # guard (b), in error scales; 0: off
    energy_jump_max: float = 1.0e3  # guard (c), conservative only, in rtol · E; 0: off
    event_fraction_min: float = 0.02  # adaptive: event location of slack–taut transitions; 0: off
    wrap_angle_deg: float = 90.0
    # output sampling
    output_interval_s: float = 0.1
    snapshot_interval_s: float = 10.0
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    # ---- derived quantities -------------------------------------------------
    @property
    def tether_area_m2(self) -> float:
        return math.pi * self.tether_diameter_m**2 / 4.0

    @property
    def rho_a_kg_m(self) -> float:
        """Tether mass per unstretched length ρA (kg/m)."""
        return self.tether_density_kg_m3 * self.tether_area_m2

    @property
    def ea_n(self) -> float:
        """Axial stiffness EA (N)."""
        return self.youngs_modulus_pa * self.tether_area_m2

    @property
    def hub_inertia_kg_m2(self) -> np.ndarray:
        """Principal inertia diag(I_X, I_Y, I_Z) of the hub cylinder (kg m²)."""
        m, r, h = self.hub_mass_kg, self.hub_radius_m, self.hub_height_m
        ixy = m * (3.0 * r * r + h * h) / 12.0
        return np.diag([ixy, ixy, 0.5 * m * r * r])

    @property
    def anchor_positions_body_m(self) -> np.ndarray:
        """Anchor points in the body frame, shape (m, 3), equally spaced in the spin plane."""
        ang = 2.0 * np.pi * np.arange(self.tether_count) / self.tether_count
        r = self.anchor_radius_m
        pos = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1)
        pos[np.abs(pos) < 1e-12 * r] = 0.0
        return pos

    @property
    def standard_lengths_m(self) -> np.ndarray:
        """Per-tether standard element length L_s,j = [1 + 0.01 (j − 1)] L_s (m)."""
        j = np.arange(self.tether_count)
        return (1.0 + self.element_length_step * j) * self.standard_element_length_m

    @property
    def division_lengths_m(self) -> np.ndarray:
        """Per-tether division threshold L_max,j = factor · L_s,j (m); inf if one element."""
        if not self.multiple_elements:
            return np.full(self.tether_count, np.inf)
        return self.division_factor * self.standard_lengths_m

    @property
    def initial_omega_rad_s(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.initial_omega_deg_s, dtype=float))

    @property
    def desired_omega_rad_s(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.desired_omega_deg_s, dtype=float))

    @property
    def sampled_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K_P, K_D) of the sampled PD law: critically damped per axis at ω_n.

        K_P = I ω_n², K_D = 2 ζ I ω_n with I the hub's principal inertia; ω_n T_c = 0.02 at the
        defaults, so the zero-order hold costs under 1° of phase margin.
        """
        inertia = np.diag(self.hub_inertia_kg_m2)
        wn, zeta = self.sampled_natural_frequency_rad_s, self.sampled_damping_ratio
        return inertia * wn * wn, 2.0 * zeta * inertia * wn

    def replace(self, **changes: Any) -> ModelParameters:
        """A copy with some fields changed, validated. A step given (dt_s) without a
        step_control is a fixed step, as with `esail run --dt`."""
        if "dt_s" in changes and "step_control" not in changes:
            changes["step_control"] = "fixed"
        new = dataclasses.replace(self, **changes)
        validate(new)
        return new


_FIELDS = {f.name: f for f in dataclasses.fields(ModelParameters) if f.name != "extra"}
_VECTOR3 = {"initial_euler_rad", "initial_omega_deg_s", "desired_omega_deg_s"}
_POSITIVE = {
    "hub_mass_kg", "hub_radius_m", "hub_height_m", "anchor_radius_m", "tether_density_kg_m3",
    "tether_diameter_m", "youngs_modulus_pa", "initial_length_m", "remote_unit_mass_kg",
    "sun_mu_m3_s2", "initial_distance_m", "control_period_s", "standard_element_length_m",
    "dt_s", "end_time_s", "newton_tolerance", "output_interval_s", "snapshot_interval_s",
    "sampled_natural_frequency_rad_s", "sampled_damping_ratio", "wrap_angle_deg",
    "rtol", "atol_m", "atol_rad", "dt_min_s",
    "max_feedback_thrust_n", "feedback_natural_frequency_rad_s", "feedback_damping_ratio",
}
_NON_NEGATIVE = {"deploy_speed_m_s", "thrust_n", "continuous_kp", "continuous_kd",
                 "element_length_step", "jam_time_s", "max_step_halvings", "dt_max_s",
                 "strain_jump_max", "predictor_distance_max", "energy_jump_max",
                 "event_fraction_min"}


#: What each field is, for the ROS parameter descriptors (`ros2 param describe`).
DESCRIPTIONS: dict[str, str] = {
    "case": "case label; a letter A..J also selects config/case_X.yaml as the defaults",
    "hub_mass_kg": "hub (cylinder) mass",
    "hub_radius_m": "hub radius r_s",
    "hub_height_m": "hub height (I_X = I_Y = m(3r^2+h^2)/12, I_Z = m r^2/2)",
    "tether_count": "number of tethers m, equally spaced in the spin plane",
    "anchor_radius_m": "radius of the tether anchors on the hub",
    "tether_density_kg_m3": "tether material density",
    "tether_diameter_m": "tether diameter d (A = pi d^2/4)",
    "youngs_modulus_pa": "tether Young's modulus E",
    "initial_length_m": "deployed length of every tether at t = 0",
    "remote_unit_mass_kg": "mass of each remote unit at a tether tip",
    "sun_gravity": "solar gravity (and its gradient torque) on",
    "sun_mu_m3_s2": "solar gravitational parameter mu",
    "initial_distance_m": "hub distance from the Sun at t = 0 (on +X_g, circular velocity)",
    "initial_euler_rad": "hub Euler angles at t = 0 (3 values)",
    "initial_omega_deg_s": "hub angular velocity at t = 0, body frame (3 values)",
    "desired_omega_deg_s": "angular velocity the PD law holds, body frame (3 values)",
    "control": "attitude control of the batch run: continuous | sampled | off",
    "continuous_kp": "proportional gain of the continuous PD law",
    "continuous_kd": "derivative gain of the continuous PD law",
    "control_period_s": "zero-order-hold period of the commands (one lockstep tick)",
    "sampled_natural_frequency_rad_s": "sampled PD: natural frequency w_n (K_P = I w_n^2)",
    "sampled_damping_ratio": "sampled PD: damping ratio zeta (K_D = 2 zeta I w_n)",
    "deploy_speed_m_s": "reel-out speed of every tether",
    "thrust_n": "tangential thrust per remote unit (along +Y'), constant thrust law",
    "thrust_law": "thrust of the remote units: constant (thrust_n) | feedback "
                  "(Coriolis feed-forward + PD on the libration)",
    "max_feedback_thrust_n": "feedback thrust law: largest thrust per remote unit",
    "feedback_natural_frequency_rad_s": "feedback thrust law: natural frequency w_n of "
                                        "the controlled libration",
    "feedback_damping_ratio": "feedback thrust law: damping ratio zeta of the controlled "
                              "libration",
    "multiple_elements": "divide a tether into more elements as it grows",
    "standard_element_length_m": "standard element length L_s of tether 1",
    "division_factor": "an element divides at division_factor * L_s (> 1)",
    "element_length_step": "tether j uses [1 + step (j - 1)] L_s",
    "jam_tether": "tether jammed by the schedule (1-based; 0 = no jam)",
    "jam_time_s": "time of the scheduled jam",
    "dt_s": "fixed integration step (step_control: fixed; divides control_period_s)",
    "end_time_s": "simulated time at which the run ends",
    "stages": "Gauss-Legendre stages s (order 2s)",
    "newton_tolerance": "Newton convergence tolerance",
    "newton_max_iterations": "Newton iterations before a step is halved",
    "max_step_halvings": "step halvings before the run fails (step_failed)",
    "jacobian_reuse_steps": "steps one Jacobian factorization is reused (1: every step)",
    "step_control": "fixed (steps of dt_s) | adaptive (error-controlled, rtol/atol)",
    "rtol": "adaptive: relative tolerance of the local position error (of the deployed length)",
    "atol_m": "adaptive: absolute tolerance of the local position error",
    "atol_rad": "adaptive: absolute tolerance of the local hub attitude error",
    "dt_min_s": "adaptive: smallest step; a step needing less stops the run (step_failed)",
    "dt_max_s": "adaptive: largest step (0: the control period)",
    "step_guards": "reject and redo smaller a step that fails a guard (strain jump, "
                   "predictor distance, energy of a conservative configuration)",
    "strain_jump_max": "guard: largest change of an element's strain over one step "
                       "(0: off)",
    "predictor_distance_max": "guard: largest distance of the converged stage positions "
                              "from the predictor's, in units of atol_m + rtol * L "
                              "(0: off)",
    "energy_jump_max": "guard, conservative configurations only (no Sun, control, "
                       "thrust or reeling): largest energy change of one step, in units "
                       "of rtol * E (0: off)",
    "event_fraction_min": "adaptive: a step inside which an element goes taut or slack "
                          "is shortened to end there, unless that instant lies within "
                          "this fraction of the step from its start or end (0: off)",
    "wrap_angle_deg": "in-plane libration at which a tether counts as wrapped (stop)",
    "output_interval_s": "sampling interval of the batch result",
    "snapshot_interval_s": "interval of the full-state snapshots of the batch result",
}

#: Largest value of an unbounded integer range (a ROS IntegerRange is int64).
INT64_MAX = 2**63 - 1


def parameter_range(name: str, tether_count: int | None = None
                    ) -> tuple[float, float, bool] | None:
    """(lower, upper, lower_exclusive) of a numeric field, None if it has no range.

    ROS ranges are inclusive: an exclusive lower bound (> 0) is given as the bound
    itself and refused by `validate`; ``jam_tether``'s upper bound is the tether count
    when known.
    """
    kind = type(_FIELDS[name].default)
    if name in _POSITIVE:
        return (0.0, 180.0 if name == "wrap_angle_deg" else math.inf, True)
    if name in _NON_NEGATIVE:
        return (0, INT64_MAX, False) if kind is int else (0.0, math.inf, False)
    return {
        "tether_count": (2, INT64_MAX, False),
        "stages": (1, 3, False),
        "division_factor": (1.0, math.inf, True),
        "jacobian_reuse_steps": (1, INT64_MAX, False),
        "newton_max_iterations": (1, INT64_MAX, False),
        "jam_tether": (0, INT64_MAX if tether_count is None else int(tether_count), False),
    }.get(name)


def field_names() -> tuple[str, ...]:
    """Every ModelParameters field a parameter file may set, in declaration order."""
    return tuple(_FIELDS)


def _fail(name: str, value: Any, why: str) -> None:
    raise ParameterError(f"parameter '{name}' = {value!r}: {why}")


def validate(p: ModelParameters) -> None:
    """Raise ParameterError naming the first invalid parameter of p."""
    for name in _POSITIVE:
        v = getattr(p, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            _fail(name, v, "must be a finite number > 0")
    for name in _NON_NEGATIVE:
        v = getattr(p, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            _fail(name, v, "must be a finite number >= 0")
    for name in _VECTOR3:
        v = getattr(p, name)
        if len(v) != 3 or not all(math.isfinite(float(x)) for x in v):
            _fail(name, v, "must be a list of 3 finite numbers")
    if p.case and not isinstance(p.case, str):
        _fail("case", p.case, "must be a string")
    if p.tether_count < 2:
        _fail("tether_count", p.tether_count, "at least two tethers are needed")
    if p.stages not in (1, 2, 3):
        _fail("stages", p.stages, "Gauss-Legendre stages must be 1, 2 or 3")
    if p.control not in ("continuous", "sampled", "off"):
        _fail("control", p.control, "must be 'continuous', 'sampled' or 'off'")
    if p.step_control not in ("fixed", "adaptive"):
        _fail("step_control", p.step_control, "must be 'fixed' or 'adaptive'")
    if p.dt_max_s > p.control_period_s * (1.0 + 1e-12):
        _fail("dt_max_s", p.dt_max_s,
              f"must not exceed control_period_s = {p.control_period_s} (0: equal to it)")
    if p.dt_min_s >= (p.dt_max_s or p.control_period_s):
        _fail("dt_min_s", p.dt_min_s, "must be below dt_max_s (or the control period)")
    if p.event_fraction_min >= 0.5:
        _fail("event_fraction_min", p.event_fraction_min,
              "must be below 0.5 (a fraction of the step from either end; 0: off)")
    if p.thrust_law not in THRUST_LAWS:
        _fail("thrust_law", p.thrust_law, "must be 'constant' or 'feedback'")
    if p.division_factor <= 1.0:
        _fail("division_factor", p.division_factor, "must be > 1 (L_max > L_s)")
    if p.jacobian_reuse_steps < 1:
        _fail("jacobian_reuse_steps", p.jacobian_reuse_steps, "must be >= 1 (1: every step)")
    if p.newton_max_iterations < 1:
        _fail("newton_max_iterations", p.newton_max_iterations, "must be >= 1")
    if not 0 <= p.jam_tether <= p.tether_count:
        _fail("jam_tether", p.jam_tether,
              f"no such tether: must be 0 (no jam) or 1..{p.tether_count}")
    ratio = p.control_period_s / p.dt_s
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        _fail("dt_s", p.dt_s,
              f"must divide control_period_s = {p.control_period_s} a whole number of times")
    if abs(p.initial_euler_rad[1]) >= math.radians(80.0):
        _fail("initial_euler_rad", p.initial_euler_rad, "pitch must stay far from ±90°")
    if p.wrap_angle_deg > 180.0:
        _fail("wrap_angle_deg", p.wrap_angle_deg, "must be <= 180")


def _coerce(name: str, value: Any) -> Any:
    """Convert a YAML value to the field's type, refusing the wrong kind."""
    default = _FIELDS[name].default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            _fail(name, value, "must be true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(name, value, "must be an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(name, value, "must be a number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            _fail(name, value, "must be a string")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or any(
            isinstance(x, bool) or not isinstance(x, (int, float)) for x in value
        ):
            _fail(name, value, "must be a list of numbers")
        return tuple(float(x) for x in value)
    return value


def check_type(name: str, value: Any) -> None:
    """Raise ParameterError if ``value`` is not of the kind field ``name`` takes."""
    _coerce(name, value)


def parameters_from_dict(values: dict, source: str = "<dict>",
                         base: ModelParameters | None = None) -> ModelParameters:
    """ModelParameters from a flat dict of parameter names (the others from ``base``,
    default the dataclass defaults); unknown names are refused."""
    kwargs = {}
    for name, value in values.items():
        if name not in _FIELDS:
            raise ParameterError(f"parameter '{name}' in {source}: unknown parameter")
        kwargs[name] = _coerce(name, value)
    params = ModelParameters(**kwargs) if base is None else dataclasses.replace(base, **kwargs)
    validate(params)
    return params


def base_parameters(case: str) -> ModelParameters:
    """The defaults of a run labelled ``case``: config/case_X.yaml for a letter A..J,
    case E's file when empty, else the dataclass defaults labelled ``case``."""
    text = str(case).strip()
    if not text or (len(text) == 1 and text.upper() in CASE_LETTERS):
        return load_parameter_file(text or "E")
    return dataclasses.replace(ModelParameters(), case=text)


def resolve_parameter_file(case_or_path: str | Path) -> Path:
    """A case letter A..J (config/case_X.yaml) or a path to a parameter file."""
    text = str(case_or_path)
    if len(text) == 1 and text.upper() in CASE_LETTERS:
        return CONFIG_DIR / f"case_{text.upper()}.yaml"
    path = Path(text)
    if not path.exists():
        if len(text) <= 2 and text.isalpha():
            raise ParameterError(f"parameter 'case' = {text!r}: unknown case (use A..J)")
        raise ParameterError(f"parameter file {text!r} does not exist")
    return path


def _read_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ParameterError(f"parameter file {path}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ParameterError(f"parameter file {path}: expected a mapping of node names")
    return data


def _section(data: dict, key: str, path: Path) -> dict:
    section = data.get(key) or {}
    if not isinstance(section, dict):
        raise ParameterError(f"parameter file {path}: section '{key}' is not a mapping")
    values = section.get("ros__parameters", {}) or {}
    if not isinstance(values, dict):
        raise ParameterError(f"parameter file {path}: '{key}.ros__parameters' is not a mapping")
    return values


def load_parameter_file(case_or_path: str | Path) -> ModelParameters:
    """Load and validate the shared (`/**`) model parameters of a ROS parameter file.

    Parameters
    ----------
    case_or_path : a case letter A..J or a path to a YAML file in ROS parameter layout.
    """
    path = resolve_parameter_file(case_or_path)
    data = _read_yaml(path)
    return parameters_from_dict(_section(data, "/**", path), source=str(path))


def load_node_parameters(case_or_path: str | Path, node_name: str) -> dict:
    """The node's own section of a parameter file (plain dict, not validated here): the
    ``/**/node_name`` section (any namespace, the case files' key) updated by a bare
    ``node_name`` section."""
    path = resolve_parameter_file(case_or_path)
    data = _read_yaml(path)
    return {**_section(data, f"/**/{node_name}", path), **_section(data, node_name, path)}
