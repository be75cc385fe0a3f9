"""The ROS side of the sources, checked without ROS's tools: package.xml against what
the code imports and pyproject.toml, the lib/ launchers against the console scripts,
and launch/esail.launch.py (launch_ros is not installed here) by parsing it."""

from __future__ import annotations

import ast
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "esail_ros"
NODES = {"esail-simulator": "esail_simulator", "esail-controller": "esail_controller",
         "esail-recorder": "esail_recorder"}
#: rosdep key of every requirement in pyproject's dependencies (mcap comes with
#: mcap-ros2-support, which requires it). A new dependency needs its key here and in
#: package.xml.
ROSDEP_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "numba": "python3-numba",
    "pyyaml": "python3-yaml", "tqdm": "python3-tqdm", "matplotlib": "python3-matplotlib",
    "mcap": "mcap-ros2-support", "mcap-ros2-support": "mcap-ros2-support",
    # esail sweep; Debian's package names (not checked against rosdistro)
    "dask": "python3-dask", "distributed": "python3-distributed", "pyarrow": "python3-pyarrow",
}
#: ROS packages that are imported but are neither *_msgs nor *_srvs.
ROS_PYTHON_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "launch", "launch_ros"}


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _manifest() -> ET.Element:
    return ET.parse(ROOT / "package.xml").getroot()


def _imported_top_level(paths) -> set[str]:
    names: set[str] = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_manifest_is_format_3_ament_python_named_and_versioned_as_pyproject() -> None:
    root = _manifest()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.findtext("version") == _pyproject()["project"]["version"]
    assert root.findtext("export/build_type") == "ament_python"
    for required in ("description", "maintainer", "license"):
        assert (root.findtext(required) or "").strip(), required
    assert root.find("maintainer").get("email")


def test_manifest_declares_every_ros_package_the_code_imports() -> None:
    sources = [*(ROOT / "esail_ros").rglob("*.py"), *(ROOT / "msgs_util").rglob("*.py"),
               ROOT / "launch" / "esail.launch.py"]
    imported = {n for n in _imported_top_level(sources)
                if re.fullmatch(r"[a-z0-9_]+_(msgs|srvs)", n) or n in ROS_PYTHON_PACKAGES}
    assert {"rclpy", "std_msgs", "sensor_msgs", "launch_ros"} <= imported  # the scan works
    exec_depends = {e.text for e in _manifest().iter("exec_depend")}
    assert imported - exec_depends == set(), "add <exec_depend> to package.xml"


def test_manifest_declares_the_python_dependencies_as_rosdep_keys() -> None:
    exec_depends = {e.text for e in _manifest().iter("exec_depend")}
    for requirement in _pyproject()["project"]["dependencies"]:
        name = re.match(r"[A-Za-z0-9._-]+", requirement).group(0).lower().replace("_", "-")
        assert not name.startswith("ros-"), f"{requirement}: ROS wheels go in the [ros] extra"
        assert name in ROSDEP_KEYS, f"{requirement}: no rosdep key known (ROSDEP_KEYS)"
        assert ROSDEP_KEYS[name] in exec_depends, f"{requirement}: not in package.xml"


def test_ros_wheels_are_an_extra_and_make_installs_it() -> None:
    project = _pyproject()["project"]
    ros = project["optional-dependencies"]["ros"]
    assert any(r.startswith("ros-jazzy-rclpy") for r in ros)
    assert not [r for r in project["dependencies"] if r.startswith("ros-")]
    assert "pip install -e '.[ros,dev]'" in (ROOT / "Makefile").read_text()


def _setup_executables() -> tuple[str, ...]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets] == ["EXECUTABLES"]:
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py: no EXECUTABLES")


def test_lib_launchers_hand_over_to_the_console_script_of_their_name() -> None:
    scripts = _pyproject()["project"]["scripts"]
    executables = _setup_executables()
    assert set(executables) == set(scripts) and set(NODES) <= set(executables)
    for name in executables:
        launcher = ROOT / "resource" / "lib" / name
        text = launcher.read_text()
        assert os.access(launcher, os.X_OK), f"{launcher}: not executable (git: mode 755)"
        assert text.startswith("#!/bin/sh\n")
        assert f'"$(dirname -- "$0")/../../bin/{name}"' in text
        module, func = scripts[name].split(":")
        assert f"from {module} import {func};" in text, name


def _launch_tree() -> ast.Module:
    return ast.parse((ROOT / "launch" / "esail.launch.py").read_text())


def _calls(tree: ast.AST, func: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == func]


def _kw(call: ast.Call) -> dict[str, ast.expr]:
    return {k.arg: k.value for k in call.keywords}


def test_launch_file_starts_the_three_nodes_with_the_parameter_file() -> None:
    tree = _launch_tree()
    assert [f.name for f in tree.body if isinstance(f, ast.FunctionDef)] == [
        "generate_launch_description"]
    nodes = _calls(tree, "Node")
    assert len(nodes) == 3
    started = {}
    for call in nodes:
        kw = _kw(call)
        assert ast.literal_eval(kw["package"]) == PACKAGE
        started[ast.literal_eval(kw["executable"])] = ast.literal_eval(kw["name"])
        first = kw["parameters"].elts[0]
        assert isinstance(first, ast.Name) and first.id == "params_file"
    assert started == NODES
    # params_file is the launch argument of that name
    (assign,) = [n for n in ast.walk(tree) if isinstance(n, ast.Assign)
                 and [t.id for t in n.targets] == ["params_file"]]
    assert ast.unparse(assign.value) == "LaunchConfiguration('params_file')"


def test_launch_arguments_case_and_params_file_default_to_an_installed_case() -> None:
    declared = {ast.literal_eval(c.args[0]): _kw(c) for c in
                _calls(_launch_tree(), "DeclareLaunchArgument")}
    assert set(declared) == {"case", "params_file"}
    case = ast.literal_eval(declared["case"]["default_value"])
    default = ast.unparse(declared["params_file"]["default_value"])
    assert default == ("[FindPackageShare('esail_ros'), '/config/case_', "
                       "LaunchConfiguration('case'), '.yaml']")
    assert (ROOT / "config" / f"case_{case}.yaml").is_file()
    # setup.py installs config/case_*.yaml to share/esail_ros/config
    assert 'f"share/{PACKAGE}/config", sorted(glob("config/case_*.yaml"))' in (
        ROOT / "setup.py").read_text()
