"""A real ``pip install`` into a fresh prefix is an ament prefix: ament_index_python finds
the package, its share directory and its executables where ``ros2 run`` looks, and the
simulator runs from there.

The project is copied (sources only) and installed once per module with
``pip install --no-deps --ignore-installed --prefix P``: without ``--ignore-installed``
pip would first *uninstall* the esail_ros of the running environment (the editable
install of .venv). Nothing of the repository is written (the build happens in the copy).
"""

from __future__ import annotations

import configparser
import os
import queue
import shutil
import signal
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import pytest
from ament_index_python.packages import (
    get_package_prefix,
    get_package_share_directory,
    get_packages_with_prefixes,
)
from ament_index_python.resources import get_resource, has_resource

from tests.conftest import ROS_DOMAIN

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "esail_ros"
NODES = ("esail-simulator", "esail-controller", "esail-recorder")
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Not needed to build or install: kept out of the copy.
NOT_COPIED = (".git", ".venv", "bags", "build", "dist", "*.egg-info", "__pycache__",
              ".pytest_cache", ".ruff_cache", "results", "tests", "bench", "docs")


def _site_packages(prefix: Path) -> Path:
    return Path(sysconfig.get_path("purelib", vars={"base": str(prefix),
                                                    "platbase": str(prefix)}))


@pytest.fixture(scope="module")
def prefix(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("ament_prefix")
    src = work / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*NOT_COPIED))
    prefix = work / "install"
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--ignore-installed",
           "--no-warn-script-location", "--disable-pip-version-check", "--quiet",
           "--prefix", str(prefix), str(src)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}"
    return prefix


@pytest.fixture
def ament_path(prefix: Path, monkeypatch) -> Path:
    """AMENT_PREFIX_PATH = the fresh prefix only, as a sourced workspace would set it."""
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    return prefix


def prefix_env(prefix: Path) -> dict[str, str]:
    """The environment of a process started from the prefix: its site-packages first
    (not the repository's sources), its bin/ on PATH, it on AMENT_PREFIX_PATH; the
    test process's reserved ROS domain and localhost discovery (tests/conftest.py)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(_site_packages(prefix))
    env["PATH"] = os.pathsep.join((str(prefix / "bin"), env.get("PATH", "")))
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (str(prefix), env.get("AMENT_PREFIX_PATH", "")) if p)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def executables_in_package(package: str) -> dict[str, Path]:
    """What ``ros2 run PACKAGE NAME`` can run: the executable files under
    ``<get_package_prefix(PACKAGE)>/lib/PACKAGE`` (subdirectories included, hidden ones
    not), by file name."""
    base = Path(get_package_prefix(package)) / "lib" / package
    found: dict[str, Path] = {}
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            path = Path(dirpath) / name
            if os.access(path, os.X_OK):
                assert name not in found, f"two executables named {name}: ros2 run refuses"
                found[name] = path
    return found


def console_scripts(prefix: Path) -> set[str]:
    """The console scripts of the installed distribution (its entry_points.txt)."""
    (info,) = _site_packages(prefix).glob(f"{PACKAGE}-*.dist-info")
    entry_points = configparser.ConfigParser()
    entry_points.read(info / "entry_points.txt")
    return set(entry_points["console_scripts"])


def test_ament_index_finds_the_package(ament_path: Path) -> None:
    prefix = ament_path
    assert get_package_prefix(PACKAGE) == str(prefix)
    assert get_packages_with_prefixes()[PACKAGE] == str(prefix)
    assert has_resource("packages", PACKAGE)
    content, where = get_resource("packages", PACKAGE)
    assert (content, where) == ("", str(prefix))
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file()


def test_share_directory_has_manifest_launch_file_and_cases(ament_path: Path) -> None:
    share = Path(get_package_share_directory(PACKAGE))
    assert share == ament_path / "share" / PACKAGE
    for rel in ("package.xml", "launch/esail.launch.py"):
        assert (share / rel).read_bytes() == (ROOT / rel).read_bytes(), rel
    cases = sorted(p.name for p in (share / "config").glob("case_*.yaml"))
    assert cases == sorted(p.name for p in (ROOT / "config").glob("case_*.yaml"))
    assert "case_E.yaml" in cases


def test_executables_where_ros2_run_looks(ament_path: Path) -> None:
    found = executables_in_package(PACKAGE)
    assert set(NODES) <= set(found)
    # every lib/ executable is a console script of the same name, and vice versa
    assert set(found) == console_scripts(ament_path)
    for name, path in found.items():
        assert path.parent == ament_path / "lib" / PACKAGE
        assert (ament_path / "bin" / name).is_file(), name


def test_lib_launcher_runs_the_prefix_code(prefix: Path) -> None:
    env = prefix_env(prefix)
    proc = subprocess.run([str(prefix / "lib" / PACKAGE / "esail"), "--help"], env=env,
                          cwd=prefix, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "esail launch" in proc.stdout
    # the console scripts import the installed copy, not the repository's sources
    where = subprocess.run(
        [sys.executable, "-c", "import esail_ros, msgs_util; "
         "print(esail_ros.__file__); print(msgs_util.__file__)"],
        env=env, cwd=prefix, capture_output=True, text=True, timeout=60,
        check=True).stdout.split()  # cwd: not the repository (sys.path[0] of -c)
    assert all(Path(p).is_relative_to(_site_packages(prefix)) for p in where), where


def test_recorder_runs_through_ros2_run_path(ament_path: Path) -> None:
    """The recorder, found as ``ros2 run esail_ros esail-recorder`` finds it, with the
    installed case file: it starts, says where it records, and on SIGINT closes a valid
    MCAP file and exits 0. (The recorder, not the simulator: a fresh prefix has no numba
    cache, and compiling the kernels takes minutes on a loaded machine.)"""
    prefix = ament_path
    exe = executables_in_package(PACKAGE)["esail-recorder"]
    params = Path(get_package_share_directory(PACKAGE)) / "config" / "case_A.yaml"
    output = prefix.parent / "recording.mcap"
    cmd = [str(exe), "--ros-args", "--params-file", str(params),
           "-p", f"esail_recorder:output:={output}"]
    proc = subprocess.Popen(cmd, env=prefix_env(prefix), cwd=prefix, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            pass_fds=(ROS_DOMAIN.fd,))  # the domain stays reserved
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    seen: list[str] = []
    try:
        deadline = time.monotonic() + 120.0
        while not any("recording to" in line for line in seen):
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            assert line is not None, "".join(seen)
            seen.append(line)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    while (line := lines.get(timeout=10)) is not None:
        seen.append(line)
    out = "".join(seen)
    assert proc.returncode == 0, out
    assert f"recording to {output}" in out, out
    assert "esail-recorder: " in out, out
    data = output.read_bytes()
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC), out
