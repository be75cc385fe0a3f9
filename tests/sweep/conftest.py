"""A real Dask cluster for the sweep tests: `dask scheduler` and `dask worker` processes
on 127.0.0.1, each in its own session so that it (and its nanny's child) can be stopped
or killed as a group; every process is stopped at the end, also on failure."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DASK = str(Path(sys.executable).with_name("dask"))


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen] = field(default_factory=list)

    def kill_worker(self, k: int) -> None:
        """SIGKILL worker k and its nanny (its whole process group)."""
        os.killpg(self.workers[k].pid, signal.SIGKILL)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=15)
    except ProcessLookupError:
        pass


@contextmanager
def dask_cluster(work: Path, n_workers: int = 2, timeout_s: float = 90.0) -> Iterator[Cluster]:
    """Scheduler + n_workers single-threaded worker processes; yields the Cluster."""
    from distributed import Client

    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    sched_file = work / "scheduler.json"
    logs = []

    def start(args: list[str], name: str) -> subprocess.Popen:
        log = open(work / f"{name}.log", "wb")  # noqa: SIM115 - closed below
        logs.append(log)
        return subprocess.Popen([DASK, *args], env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, cwd=work)

    scheduler = start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                       "--scheduler-file", str(sched_file)], "scheduler")
    cluster = Cluster("", scheduler)
    try:
        deadline = time.monotonic() + timeout_s
        while not sched_file.exists():
            if scheduler.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError((work / "scheduler.log").read_text()[-2000:])
            time.sleep(0.2)
        time.sleep(0.2)  # the file is written in one go, but let it land
        cluster.address = json.loads(sched_file.read_text())["address"]
        for k in range(n_workers):
            cluster.workers.append(start(
                ["worker", cluster.address, "--nworkers", "1", "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard", "--local-directory",
                 str(work / f"w{k}"), "--name", f"w{k}"], f"worker{k}"))
        with Client(cluster.address, timeout="30s") as client:
            client.wait_for_workers(n_workers, timeout=timeout_s)
        yield cluster
    finally:
        for proc in [*cluster.workers, scheduler]:
            _stop(proc)
        for log in logs:
            log.close()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    with dask_cluster(tmp_path_factory.mktemp("dask")) as c:
        yield c
