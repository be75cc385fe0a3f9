"""The model as ROS parameters: every field a declared, read-only parameter of the
simulator (the controller: the fields it uses), resolved by rcl from --params-file and
-p in rcl's order, and the physics built from the declared values."""

from __future__ import annotations

import pytest
import yaml

from msgs_util import conversions as conv
from msgs_util import names, qos

from .conftest import needs_core, short_params

pytestmark = needs_core


def _call(peer, client, request):
    assert peer.spin(30, client.service_is_ready), client.srv_name
    future = client.call_async(request)
    assert peer.spin(20, future.done)
    return future.result()


def _values(peer, node: str, param_names: list[str]) -> dict:
    """Every named parameter of ``node`` through its get_parameters service."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = peer.node.create_client(GetParameters, names.node_service(node, "get_parameters"))
    answer = _call(peer, client, GetParameters.Request(names=param_names))
    return {n: parameter_value_to_python(v) for n, v in zip(param_names, answer.values,
                                                            strict=True)}


@pytest.mark.timeout(150)
def test_declared_model_follows_rcl_order_node_only_files_and_p(tmp_path, procs, peer):
    """Case E's file, then a node-only file (launch_ros style) and a '/**'-only file,
    then plain -p overrides: the simulator's parameters are the file values with the
    later sources winning, a parameter client reads each one, and the physics uses
    them (the reel speed and initial length seen on /esail/tethers/reels)."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, ListParameters
    from sensor_msgs.msg import JointState

    case_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0})
    node_only = tmp_path / "node_only.yaml"
    node_only.write_text(yaml.safe_dump({names.SIMULATOR_NODE: {"ros__parameters": {
        "initial_length_m": 12.5, "lockstep": False, "real_time_factor": 1.0}}}))
    shared_only = tmp_path / "shared_only.yaml"
    shared_only.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "thrust_n": 0.007, "deploy_speed_m_s": 0.3}}}))
    reels: list = []
    peer.node.create_subscription(JointState, names.TETHER_REELS, reels.append, qos.STATE)
    procs.start("simulator", "esail_ros.nodes.simulator", "--ros-args",
                "--params-file", str(case_file), "--params-file", str(node_only),
                "--params-file", str(shared_only),
                # an integer for a float; -p after the file that set it wins
                "-p", "hub_mass_kg:=500", "-p", "deploy_speed_m_s:=0.5")
    procs.node("controller", "controller", case_file, "hub_mass_kg:=500")
    assert peer.spin(90, lambda: len(reels) >= 3), procs.log("simulator")

    file_values = yaml.safe_load(case_file.read_text())["/**"]["ros__parameters"]
    expected = dict(file_values, hub_mass_kg=500.0, initial_length_m=12.5, thrust_n=0.007,
                    deploy_speed_m_s=0.5)
    got = _values(peer, names.SIMULATOR_NODE, sorted(file_values))
    for name, value in expected.items():
        want = [float(x) for x in value] if isinstance(value, list) else value
        assert (list(got[name]) if isinstance(value, list) else got[name]) == want, name
    assert type(got["hub_mass_kg"]) is float and type(got["stages"]) is int
    listed = _call(peer, peer.node.create_client(
        ListParameters, names.node_service(names.SIMULATOR_NODE, "list_parameters")),
        ListParameters.Request()).result.names
    assert set(file_values) <= set(listed)

    described = _call(peer, peer.node.create_client(
        DescribeParameters, names.node_service(names.SIMULATOR_NODE, "describe_parameters")),
        DescribeParameters.Request(names=["hub_mass_kg", "stages", "initial_omega_deg_s",
                                          "jam_tether"])).descriptors
    mass, stages, omega, jam = described
    assert mass.read_only and mass.type == ParameterType.PARAMETER_DOUBLE
    assert "mass" in mass.description and mass.floating_point_range[0].from_value == 0.0
    assert mass.additional_constraints == "> 0"
    assert (stages.integer_range[0].from_value, stages.integer_range[0].to_value) == (1, 3)
    assert omega.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert jam.integer_range[0].to_value == 4  # tethers 1..4 of case E

    # the physics runs on the declared values: reel speed and initial length
    r = reels[-1]
    t_s = conv.stamp_s(r.header.stamp)
    assert list(r.velocity) == pytest.approx([0.5] * 4, rel=1e-6)
    assert list(r.position) == pytest.approx([12.5 + 0.5 * t_s] * 4, rel=1e-6)

    # the controller declares what it uses, with the same resolution
    ctl = _values(peer, names.CONTROLLER_NODE, ["hub_mass_kg", "thrust_n", "tether_count"])
    assert ctl == {"hub_mass_kg": 500.0, "thrust_n": 0.005, "tether_count": 4}
    listed = _call(peer, peer.node.create_client(
        ListParameters, names.node_service(names.CONTROLLER_NODE, "list_parameters")),
        ListParameters.Request()).result.names
    assert "hub_mass_kg" in listed and "dt_s" not in listed and "youngs_modulus_pa" not in listed

    # read-only: a set is refused
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import SetParameters

    setter = peer.node.create_client(
        SetParameters, names.node_service(names.SIMULATOR_NODE, "set_parameters"))
    change = ParameterMsg(name="hub_mass_kg", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=300.0))
    result = _call(peer, setter, SetParameters.Request(parameters=[change])).results[0]
    assert not result.successful and "read-only" in result.reason, result.reason


@pytest.mark.timeout(90)
@pytest.mark.parametrize(("override", "name"), [
    ("hub_mass_kg:=heavy", "hub_mass_kg"),  # a string for a number
    ("stages:=7", "stages"),                # out of range
    ("tether_count:=1", "tether_count"),
])
def test_bad_p_override_exits_2_naming_the_parameter(tmp_path, procs, override, name):
    case_file = short_params(tmp_path)
    sim = procs.start("simulator", "esail_ros.nodes.simulator", "--ros-args",
                      "--params-file", str(case_file), "-p", override)
    code = sim.wait(timeout=60)
    log = procs.log("simulator").strip()
    assert code == 2, log
    assert f"'{name}'" in log and "Traceback" not in log and len(log.splitlines()) == 1, log

