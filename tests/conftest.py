import os
from pathlib import Path

from esail_ros.ros_tools import loopback_env
from esail_ros.ros_tools.domain import reserve_domain_id

# Every test process talks DDS on its own domain, on loopback only (ROS tests): a free
# ROS_DOMAIN_ID reserved (a lock file, see esail_ros.ros_tools.domain) for the life of
# this process, before any rclpy.init here or in a child, so that a concurrent test run,
# `esail launch` or benchmark never shares it. Children given ROS_DOMAIN.fd (pass_fds)
# keep it reserved while they live.
ROS_DOMAIN = reserve_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN.domain_id)
# DDS on the loopback interface only, as `esail launch` runs the service (the Fast DDS
# profile shipped with the package, docs/network.md); children inherit it.
loopback_env(os.environ)
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]


def child_env() -> dict[str, str]:
    """This process's environment for a child process (a node, a tool, `esail`): this
    checkout first on PYTHONPATH, unbuffered output."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    return env


#: The warm-up's half in a child process: adaptive steps, a period at a time from Python
#: (as the ROS node runs): it compiles `gauss.advance_interval` and what it calls.
_WARM_UP_ADAPTIVE = """
import numpy as np
from esail_ros.model.parameters import load_parameter_file
from esail_ros.simulation import Simulation
sim = Simulation(load_parameter_file("A"), control="external")
sim.advance(np.zeros(3), np.zeros(sim.params.tether_count))
sim.snapshot()
"""


def pytest_sessionstart(session) -> None:
    """Compile the numba kernels (or load them from the on-disk cache) once, before any
    test runs: a cold compile takes minutes on a loaded 2-core machine and would count
    against the first test's timeout (it did: 120 s fixture timeouts). Every entry point
    is called once, a few control periods of Case A. Each entry has one compiled
    overload for every caller (`integrator.held`), so the work splits on two cores:
    adaptive steps in a child, fixed steps and the sampler here; then the period loop
    here, which calls both and loads the child's from the on-disk cache. A second child,
    at a lower priority, compiles the inner kernels that tests call from Python
    (tests/warm_kernels.py), on the core the other two leave idle."""
    import subprocess
    import sys

    import numpy as np

    from esail_ros.batch import run_case
    from esail_ros.integrator.sampling import allocate_output_series
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    child = subprocess.Popen([sys.executable, "-c", _WARM_UP_ADAPTIVE], env=child_env())
    # The tests' inner kernels at their Python-side types, which the entries above do
    # not compile (else each compiles in a test worker). Started now, not after
    # `child`: its compiling is one chain (`_solve_stages`, 83 s alone cold) longer than
    # the period loop's phase (28 s). Niced (tests/warm_kernels.py), it takes the
    # leftovers of the two processes above, then the core the period loop leaves idle
    # (measured cold: it ended 2.5 s after the period loop, the warm-up 170 -> 201 s).
    # In an xdist worker (after the main process's warm-up) it would only load them into
    # a process that exits (measured: the two workers' warm-up 2.1 s without it, 3.6 with).
    inner = None if os.environ.get("PYTEST_XDIST_WORKER") else subprocess.Popen(
        [sys.executable, "-m", "tests.warm_kernels"], env=child_env())
    try:
        sim = Simulation(load_parameter_file("A").replace(dt_s=0.01), control="external")
        sim.advance(np.zeros(3), np.zeros(sim.params.tether_count))
        sim.sample_outputs(allocate_output_series(1, sim.params.tether_count, every=1))
        if child.wait() != 0:
            raise RuntimeError("the warm-up of adaptive steps (a child process) failed")
        for control in ("sampled", "continuous"):
            run_case("A", duration_s=0.03, dt_s=0.01, control=control, progress=False)
        # the feedback thrust law's entries from Python (the compiled loop is the same)
        run_case("A", duration_s=0.03, dt_s=0.01, control="sampled", progress=False,
                 thrust_law="feedback")
        if inner is not None and inner.wait() != 0:
            raise RuntimeError("the warm-up of the tests' inner kernels (a child process) "
                               "failed")
    finally:
        if inner is not None:
            inner.kill()  # (a no-op once it has ended)
            inner.wait()
