"""Domain id reservations (esail_ros.ros_tools.domain): distinct within a process and
across processes, freed when the holder dies (SIGKILL included), a clear error when
every id is taken; `esail launch` reserves one only when ROS_DOMAIN_ID is not set.

Every test uses its own lock directory (tmp_path), so none touches the reservations of
real runs (nor the one of this test process, tests/conftest.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from esail_ros.ros_tools import domain as dom
from esail_ros.ros_tools.domain import (
    DEFAULT_CANDIDATES,
    DomainsExhaustedError,
    reserve_domain_id,
)

ROOT = Path(__file__).resolve().parents[2]

HOLDER = textwrap.dedent("""
    import sys, time
    from esail_ros.ros_tools.domain import reserve_domain_id
    r = reserve_domain_id([int(c) for c in sys.argv[2].split(",")], directory=sys.argv[1],
                          start=0)
    print(r.domain_id, flush=True)
    time.sleep(120)
""")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


@pytest.fixture
def spawn():
    """Start processes; each is SIGKILLed (if alive) and reaped at the end."""
    started: list[subprocess.Popen] = []

    def start(args: list[str], **kw) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, *args], env=_env(), stdout=subprocess.PIPE,
                             text=True, **kw)
        started.append(p)
        return p

    yield start
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)
        if p.stdout:
            p.stdout.close()


def _holder(spawn, directory: Path, candidates: list[int]) -> tuple[subprocess.Popen, int]:
    """A child process holding a reservation; returns it with the id it holds."""
    p = spawn(["-c", HOLDER, str(directory), ",".join(map(str, candidates))])
    line = p.stdout.readline()
    assert line.strip(), f"the holder printed nothing (exit {p.poll()})"
    return p, int(line)


def _sigkill(p: subprocess.Popen) -> None:
    os.kill(p.pid, signal.SIGKILL)
    assert p.wait(timeout=10) == -signal.SIGKILL


# --- within one process ---------------------------------------------------------------

def test_two_reservations_in_one_process_get_different_ids(tmp_path):
    a = reserve_domain_id(range(1, 4), directory=tmp_path, start=0)
    b = reserve_domain_id(range(1, 4), directory=tmp_path, start=0)  # tries 1 first, too
    assert (a.domain_id, b.domain_id) == (1, 2)
    assert a.held and b.held
    a.release()
    b.release()


def test_released_id_is_free_again(tmp_path):
    with reserve_domain_id([5], directory=tmp_path) as r:
        assert r.domain_id == 5 and r.path == tmp_path / "domain_005.lock"
        with pytest.raises(DomainsExhaustedError):
            reserve_domain_id([5], directory=tmp_path)
    assert not r.held
    r.release()  # idempotent
    again = reserve_domain_id([5], directory=tmp_path)
    assert again.domain_id == 5
    again.release()


def test_start_index_and_wrap_around(tmp_path):
    held = [reserve_domain_id([1, 2, 3], directory=tmp_path, start=2) for _ in range(3)]
    assert [r.domain_id for r in held] == [3, 1, 2]
    for r in held:
        r.release()


def test_default_candidates_and_pid_offset(tmp_path):
    assert list(DEFAULT_CANDIDATES) == list(range(1, 102))  # 0 (the shared default) left out
    with reserve_domain_id(directory=tmp_path) as r:
        assert r.domain_id == 1 + os.getpid() % 101  # an empty directory: the pid's choice


def test_invalid_candidates_are_refused(tmp_path):
    for bad in ([], [233], [-1]):
        with pytest.raises(ValueError):
            reserve_domain_id(bad, directory=tmp_path)


def test_lock_dir_from_the_environment(tmp_path, monkeypatch):
    where = tmp_path / "locks"
    monkeypatch.setenv(dom.LOCK_DIR_ENV, str(where))
    assert dom.lock_dir() == where
    with reserve_domain_id([4]) as r:
        assert r.path == where / "domain_004.lock" and r.path.exists()
    monkeypatch.delenv(dom.LOCK_DIR_ENV)
    assert dom.lock_dir().name == "esail_ros_domains"


def test_exhaustion_names_the_directory(tmp_path):
    held = [reserve_domain_id(range(1, 4), directory=tmp_path) for _ in range(3)]
    assert sorted(r.domain_id for r in held) == [1, 2, 3]
    with pytest.raises(DomainsExhaustedError) as err:
        reserve_domain_id(range(1, 4), directory=tmp_path)
    msg = str(err.value)
    assert str(tmp_path) in msg and "1..3" in msg and "ROS_DOMAIN_ID" in msg
    for r in held:
        r.release()


# --- across processes -------------------------------------------------------------------

def test_id_of_a_child_is_skipped_and_free_after_its_sigkill(tmp_path, spawn):
    child, held = _holder(spawn, tmp_path, [7])
    assert held == 7
    with pytest.raises(DomainsExhaustedError):
        reserve_domain_id([7], directory=tmp_path)
    with reserve_domain_id([7, 8], directory=tmp_path, start=0) as r:  # 7 tried first
        assert r.domain_id == 8

    _sigkill(child)  # no cleanup code runs in the child: the kernel drops its lock
    with reserve_domain_id([7, 8], directory=tmp_path, start=0) as r:
        assert r.domain_id == 7


def test_parent_reservation_is_skipped_by_a_child(tmp_path, spawn):
    with reserve_domain_id([11, 12], directory=tmp_path, start=0) as r:
        assert r.domain_id == 11
        child, held = _holder(spawn, tmp_path, [11, 12])
        assert held == 12
        _sigkill(child)


def test_child_given_the_descriptor_keeps_the_id(tmp_path, spawn):
    r = reserve_domain_id([9], directory=tmp_path)
    child = spawn(["-c", "import time; print('up', flush=True); time.sleep(120)"],
                  pass_fds=(r.fd,))
    assert child.stdout.readline().strip() == "up"
    r.release()  # the child still has the locked file open
    with pytest.raises(DomainsExhaustedError):
        reserve_domain_id([9], directory=tmp_path)
    _sigkill(child)
    with reserve_domain_id([9], directory=tmp_path) as again:
        assert again.domain_id == 9


def test_a_child_not_given_the_descriptor_does_not_keep_it(tmp_path, spawn):
    r = reserve_domain_id([10], directory=tmp_path)
    child = spawn(["-c", "import time; print('up', flush=True); time.sleep(120)"])
    assert child.stdout.readline().strip() == "up"
    r.release()
    with reserve_domain_id([10], directory=tmp_path) as again:
        assert again.domain_id == 10


# --- esail launch -----------------------------------------------------------------------

@pytest.fixture
def fake_launch(monkeypatch):
    """launch._launch replaced by a probe: what main hands to the run, no nodes."""
    from esail_ros.ros_tools import launch

    seen: dict = {}

    def probe(args, params_file, params, reservation):
        seen["env_id"] = os.environ.get("ROS_DOMAIN_ID")
        seen["reservation"] = reservation
        seen["held"] = reservation is not None and reservation.held
        if reservation is not None:
            with pytest.raises(DomainsExhaustedError):  # really locked while the run lasts
                reserve_domain_id([reservation.domain_id], directory=reservation.path.parent)
        return 0

    monkeypatch.setattr(launch, "_launch", probe)
    return launch, seen


needs_case_e = pytest.mark.skipif(not (ROOT / "config" / "case_E.yaml").exists(),
                                  reason="no config/case_E.yaml")


@needs_case_e
def test_launch_reserves_a_domain_when_none_is_set(tmp_path, monkeypatch, fake_launch):
    launch, seen = fake_launch
    monkeypatch.setenv(dom.LOCK_DIR_ENV, str(tmp_path))
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert launch.main(["E", "--quiet"]) == 0
    r = seen["reservation"]
    assert r is not None and seen["held"] and r.path.parent == tmp_path
    assert seen["env_id"] == str(r.domain_id)
    assert not r.held and "ROS_DOMAIN_ID" not in os.environ  # released, env restored


@needs_case_e
def test_launch_keeps_the_users_domain(tmp_path, monkeypatch, fake_launch):
    launch, seen = fake_launch
    monkeypatch.setenv(dom.LOCK_DIR_ENV, str(tmp_path))
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert launch.main(["E", "--quiet"]) == 0
    assert seen["reservation"] is None and seen["env_id"] == "42"
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert launch.main(["E", "--quiet", "--domain-id", "43"]) == 0
    assert seen["reservation"] is None and seen["env_id"] == "43"
    assert not list(tmp_path.iterdir())  # no lock taken


@needs_case_e
def test_launch_reports_exhaustion(tmp_path, monkeypatch, fake_launch, capsys):
    launch, seen = fake_launch
    monkeypatch.setenv(dom.LOCK_DIR_ENV, str(tmp_path))
    monkeypatch.delenv("ROS_DOMAIN_ID")
    held = [reserve_domain_id(directory=tmp_path) for _ in DEFAULT_CANDIDATES]
    assert launch.main(["E", "--quiet"]) == 2
    assert not seen and str(tmp_path) in capsys.readouterr().err
    for r in held:
        r.release()


def test_child_env_needs_a_domain(monkeypatch):
    from esail_ros.ros_tools.launch import child_env

    monkeypatch.delenv("ROS_DOMAIN_ID")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
        child_env()
    assert child_env(17)["ROS_DOMAIN_ID"] == "17"
    monkeypatch.setenv("ROS_DOMAIN_ID", "5")
    assert child_env(17)["ROS_DOMAIN_ID"] == "5"  # the user's (or the reserver's) wins
