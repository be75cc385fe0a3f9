"""Read batch results (NPZ + JSON) and MCAP recordings into one time series.

The public entry point of the readers. Two sources describe the same deployment:

* a batch result written by ``esail run`` (:mod:`esail_ros.batch`), read by
  :mod:`esail_ros.analysis.read_npz`;
* an MCAP recording of the ROS service written by the recorder
  (:mod:`esail_ros.nodes.recorder`), read by :mod:`esail_ros.analysis.read_mcap`
  with the time alignment of :mod:`esail_ros.analysis.align`.

:func:`read_run` turns either into a :class:`~esail_ros.analysis.series.RunSeries`,
whose arrays have the same names, shapes and SI units whatever the source. A file
that is neither raises :class:`InputFormatError` naming the file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from esail_ros.analysis.read_mcap import MCAP_MAGIC, euler_zyx_from_quaternion, read_recording
from esail_ros.analysis.read_npz import REQUIRED_BATCH_ARRAYS, read_batch_result
from esail_ros.analysis.series import (
    InputFormatError,
    JamEvent,
    RecordingCorruptedWarning,
    RecordingTruncatedWarning,
    RunSeries,
    Snapshots,
)

__all__ = [
    "InputFormatError",
    "JamEvent",
    "RecordingCorruptedWarning",
    "RecordingTruncatedWarning",
    "REQUIRED_BATCH_ARRAYS",
    "RunSeries",
    "Snapshots",
    "detect_format",
    "euler_zyx_from_quaternion",
    "read_batch_result",
    "read_recording",
    "read_run",
    "read_runs",
]

ZIP_MAGIC = b"PK\x03\x04"


def detect_format(path: str | Path) -> str:
    """Say whether a file is an MCAP recording or an NPZ batch result.

    Parameters
    ----------
    path : str or Path
        File to inspect (its first 8 bytes are read). A directory holding
        exactly one ``.mcap`` file (a rosbag2 folder) is accepted as that file.

    Returns
    -------
    str
        ``"recording"`` or ``"batch"``.

    Raises
    ------
    InputFormatError
        If the file does not exist, is empty, or is neither format.
    """
    p = _resolve_input(Path(path))
    with p.open("rb") as f:
        head = f.read(8)
    if head.startswith(MCAP_MAGIC[:5]):
        return "recording"
    if head.startswith(ZIP_MAGIC):
        return "batch"
    if p.suffix == ".json" and p.with_suffix(".npz").exists():
        raise InputFormatError(
            f"{p}: this is a run summary; pass the result file {p.with_suffix('.npz')} instead"
        )
    raise InputFormatError(
        f"{p}: not an esail recording (MCAP) or batch result (NPZ); its first bytes are {head!r}"
    )


def _resolve_input(p: Path) -> Path:
    if p.is_dir():
        found = sorted(p.glob("*.mcap"))
        if len(found) != 1:
            raise InputFormatError(
                f"{p}: a directory is accepted only if it holds exactly one .mcap file "
                f"(found {len(found)})"
            )
        return found[0]
    if not p.exists():
        raise InputFormatError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise InputFormatError(f"{p}: the file is empty")
    return p


def read_run(path: str | Path, label: str | None = None) -> RunSeries:
    """Read a batch result or a recording, whichever ``path`` is.

    Parameters
    ----------
    path : str or Path
        NPZ batch result, MCAP recording, or a folder holding one MCAP file.
    label : str, optional
        Legend label; default: the case name, else the file stem.

    The `RunSeries` comes from `read_batch_result` or `read_recording`; an
    `InputFormatError` says, naming the file, that it is neither or lacks what the
    analysis needs.
    """
    p = _resolve_input(Path(path))
    if detect_format(p) == "batch":
        return read_batch_result(p, label=label)
    return read_recording(p, label=label)


def read_runs(paths: Sequence[str | Path]) -> list[RunSeries]:
    """Read several inputs and give them distinct legend labels.

    Runs whose default labels collide (e.g. the batch result and the
    recording of the same case) are labelled by their file names instead.
    """
    runs = [read_run(p) for p in paths]
    labels = [r.label for r in runs]
    for r in runs:
        if labels.count(r.label) > 1:
            r.label = f"{r.label} ({r.source.name})"
    return runs
