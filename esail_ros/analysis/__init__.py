"""Post-analysis of batch results and MCAP recordings (no rclpy needed).

* :mod:`~esail_ros.analysis.reader`: both sources into one :class:`RunSeries`
  (:mod:`~esail_ros.analysis.series` the data classes, :mod:`~esail_ros.analysis.read_npz`
  the batch result, :mod:`~esail_ros.analysis.read_mcap` the recording,
  :mod:`~esail_ros.analysis.align` its time alignment);
* :mod:`~esail_ros.analysis.plots`: the PNG figures (overlaying several runs);
* :mod:`~esail_ros.analysis.summary`: the summary table (Markdown, CSV);
* :mod:`~esail_ros.analysis.study`: the paper's case study, run in parallel;
* :mod:`~esail_ros.analysis.cli`: ``esail analyze`` and ``esail study``.

``analyze_main(argv)`` and ``study_main(argv)`` are the entry points that
``esail_ros.cli`` dispatches to.
"""

from esail_ros.analysis.cli import analyze_main, study_main
from esail_ros.analysis.reader import (
    InputFormatError,
    RecordingTruncatedWarning,
    RunSeries,
    read_batch_result,
    read_recording,
    read_run,
    read_runs,
)

__all__ = [
    "InputFormatError",
    "RecordingTruncatedWarning",
    "RunSeries",
    "analyze_main",
    "read_batch_result",
    "read_recording",
    "read_run",
    "read_runs",
    "study_main",
]
