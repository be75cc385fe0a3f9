"""What a command checks before a run and how it is stopped, without importing the
physics (numba): the result path and the SIGINT/SIGTERM flag of a batch run."""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path


class OutputPathError(ValueError):
    """The result path cannot be written (the message names the path and why)."""


def result_path(out: str | Path, case_label: str) -> Path:
    """The NPZ file a run with ``--out out`` writes, checked writable before the run.

    An existing directory means ``<out>/case_<case_label>.npz``; a path without the
    ``.npz`` suffix gets it (as numpy does); an existing path that is neither a file nor
    a directory (``/dev/null``) is refused. Missing parent directories are created.

    Parameters
    ----------
    out : the ``--out`` value.
    case_label : the case letter or the parameter file's stem (names the file in a
        directory).

    Returns
    -------
    Path
        The result file; its summary is the same path with ``.json``.

    Raises
    ------
    OutputPathError
        If the file or its summary cannot be created or replaced.
    """
    path = Path(out)
    if path.exists() and not (path.is_dir() or path.is_file()):  # /dev/null, a fifo, ...
        raise OutputPathError(f"--out {out}: not a regular file or a directory")
    if path.is_dir():
        path = path / f"case_{case_label}.npz"
    elif path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    for target in (path, path.with_suffix(".json")):
        if target.exists() and not target.is_file():
            raise OutputPathError(f"--out {out}: {target} exists and is not a regular file")
        if target.exists() and not os.access(target, os.W_OK):
            raise OutputPathError(f"--out {out}: {target} is not writable")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # the one sure test of a directory is to create a file in it (access() is not,
        # e.g. for root in /proc)
        with tempfile_in(path.parent):
            pass
    except OSError as exc:
        raise OutputPathError(
            f"--out {out}: cannot write in {path.parent} ({exc.strerror or exc})") from exc
    return path


@contextlib.contextmanager
def tempfile_in(directory: Path) -> Iterator[Path]:
    """A new empty file in ``directory``, removed at the end of the block."""
    fd, name = tempfile.mkstemp(dir=directory, prefix=".esail_probe_")
    os.close(fd)
    try:
        yield Path(name)
    finally:
        os.unlink(name)


class InterruptionFlag:
    """Set by SIGINT or SIGTERM while `interruption_flag` is active; true once set.

    ``signum`` is the first signal received (None: none yet).
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None

    def __call__(self) -> bool:
        """Whether a signal arrived (the flag is a ``stop`` callable of the run loop)."""
        return self.signum is not None

    def set(self, signum: int) -> None:
        if self.signum is None:
            self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 SIGINT, 143 SIGTERM), as a shell reports it."""
        return 128 + int(self.signum or 0)


@contextlib.contextmanager
def interruption_flag() -> Iterator[InterruptionFlag]:
    """Catch SIGINT and SIGTERM in a flag instead of raising or dying, for the block.

    The batch loop checks the flag whenever it returns from compiled code at an output
    sample (about every `batch.CHUNK_WALL_S` of wall time: the handler itself runs only
    then) and stops cleanly; the previous handlers are restored at the end. Outside the
    main thread (signals can only be handled there) the flag is never set.
    """
    flag = InterruptionFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = {s: signal.signal(s, lambda signum, _frame: flag.set(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
