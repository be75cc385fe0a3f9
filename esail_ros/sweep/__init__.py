"""Parameter sweeps of batch runs on a Dask distributed cluster (no ROS).

* :mod:`~esail_ros.sweep.spec`: grid / Latin-hypercube parameter sets, stop rule, run ids;
* :mod:`~esail_ros.sweep.engine`: runs them with :func:`esail_ros.batch.run_case` on Dask
  workers, resumable, one table (Parquet + CSV);
* :mod:`~esail_ros.sweep.cli`: ``esail sweep``.
"""

from esail_ros.sweep.cli import sweep_main
from esail_ros.sweep.engine import SweepResult, execute_run, make_row, read_table, run_sweep
from esail_ros.sweep.spec import RunSpec, StopRule, SweepInputError, build_runs

__all__ = [
    "RunSpec",
    "StopRule",
    "SweepInputError",
    "SweepResult",
    "build_runs",
    "execute_run",
    "make_row",
    "read_table",
    "run_sweep",
    "sweep_main",
]
