"""A free ROS domain id for this run, reserved against every other run on the machine.

DDS participants on one ``ROS_DOMAIN_ID`` discover each other, so two concurrent runs
(two ``esail launch``, a test run beside a launch or a benchmark) must not share an id.
`reserve_domain_id` takes the first id of the candidates, from a pid-derived offset,
whose lock file it can lock, and holds that lock for as long as the reservation lives::

    with reserve_domain_id() as domain:
        env["ROS_DOMAIN_ID"] = str(domain.domain_id)
        subprocess.Popen(cmd, env=env, pass_fds=(domain.fd,))  # children keep it too

Why ``flock`` locks on files, not marker files or pid files: the kernel drops a lock
when the last descriptor of its open file is closed, which happens when the process
ends however it ends, SIGKILL and crashes included. So a reservation can never go
stale and there is nothing to clean up. ``flock`` (not ``fcntl``/``lockf`` record
locks, which belong to the process) also keeps two reservations apart within one
process, and a child given the descriptor (``pass_fds``) keeps the id reserved until
it exits as well, even if its parent is killed first.

The candidates are 1..101: Fast DDS takes its UDP ports from 7400 + 250 * id, and on
Linux ids above 101 reach the ephemeral port range; 0 is the default that every other
ROS user on the machine shares. The lock files are in ``$ESAIL_ROS_DOMAIN_LOCK_DIR``
if that is set, else in ``<system temp dir>/esail_ros_domains``, one directory for
all users (sticky and world-writable, as /tmp) because a DDS domain is shared by every
user of the machine. Lock files are never deleted (deleting a locked file would let a
second process lock a new file of the same name). Only esail processes take these
locks: a ROS process started by hand on one of the ids is not seen.

Pure Python, no ROS import.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

#: Usable ids: ports valid for Fast DDS on Linux (0..101) without the shared default 0.
DEFAULT_CANDIDATES = range(1, 102)
#: Environment variable naming the lock directory (default: see `lock_dir`).
LOCK_DIR_ENV = "ESAIL_ROS_DOMAIN_LOCK_DIR"
#: Highest id whose Fast DDS ports fit in 16 bits.
MAX_DOMAIN_ID = 232


class DomainsExhaustedError(RuntimeError):
    """Every candidate domain id is reserved by another run (or its lock is unusable)."""


def lock_dir() -> Path:
    """The directory of the lock files: ``$ESAIL_ROS_DOMAIN_LOCK_DIR`` or
    ``<system temp dir>/esail_ros_domains``."""
    override = os.environ.get(LOCK_DIR_ENV, "").strip()
    if override:
        return Path(override)
    return Path(tempfile.gettempdir()) / "esail_ros_domains"


def _ensure_dir(path: Path) -> None:
    """Create the lock directory; the default one is made sticky and world-writable."""
    try:
        path.mkdir(parents=True)
    except FileExistsError:
        return
    if path == Path(tempfile.gettempdir()) / "esail_ros_domains":
        try:
            os.chmod(path, 0o1777)  # mkdir's mode is cut by the umask
        except OSError:
            pass


class DomainReservation:
    """An id held by an exclusive ``flock`` on its lock file until `release`, the end of
    the ``with`` block, or the end of the process (keep a reference: a reservation that
    is garbage-collected is released).

    ``fd`` is the locked descriptor: pass it to child processes
    (``subprocess.Popen(..., pass_fds=(reservation.fd,))``) that use the domain, so the
    id stays reserved while any of them lives.
    """

    def __init__(self, domain_id: int, path: Path, fd: int) -> None:
        self.domain_id = domain_id
        self.path = path
        self.fd: int | None = fd

    @property
    def held(self) -> bool:
        """Whether this process still holds the reservation (`release` not yet called)."""
        return self.fd is not None

    def release(self) -> None:
        """Close the locked descriptor (idempotent). The lock goes with the last process
        holding the descriptor, so children given it keep the id until they exit."""
        fd, self.fd = self.fd, None
        if fd is not None:
            os.close(fd)  # not LOCK_UN: that would also unlock the children's copies

    def __enter__(self) -> DomainReservation:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __repr__(self) -> str:
        state = "held" if self.held else "released"
        return f"DomainReservation(domain_id={self.domain_id}, {state}, path={str(self.path)!r})"


def _try_lock(path: Path) -> int | None:
    """The descriptor of ``path`` locked exclusively, or None if another holds it or the
    file cannot be used (another user's unreadable file, a symlink)."""
    flags = os.O_RDONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if exc.errno in (errno.EACCES, errno.EPERM, errno.ELOOP):
            return None
        raise
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        # The file we locked must still be the one at the path (not unlinked meanwhile).
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or (st.st_dev, st.st_ino) != _dev_ino(path):
            os.close(fd)
            return None
    except BlockingIOError:
        os.close(fd)
        return None
    except BaseException:
        os.close(fd)
        raise
    try:
        if st.st_uid == os.getuid():
            os.fchmod(fd, 0o644)  # readable by other users, so that they can lock it too
    except OSError:
        pass
    return fd


def _dev_ino(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino


def reserve_domain_id(candidates: Iterable[int] = DEFAULT_CANDIDATES, *,
                      directory: str | os.PathLike | None = None,
                      start: int | None = None) -> DomainReservation:
    """Reserve a domain id no other esail run holds; release it with ``release()`` or by
    using the result as a context manager (or by exiting).

    candidates: ids to choose from (default 1..101). directory: lock directory (default
    `lock_dir()`). start: index into the candidates to try first (default: derived from
    the pid, so concurrent processes spread over the range); the others follow in turn.
    Raises `DomainsExhaustedError`, naming the directory, if every candidate is taken.
    """
    ids = list(dict.fromkeys(int(c) for c in candidates))
    if not ids:
        raise ValueError("no candidate domain ids")
    bad = [i for i in ids if not 0 <= i <= MAX_DOMAIN_ID]
    if bad:
        raise ValueError(f"invalid ROS domain ids {bad} (valid: 0..{MAX_DOMAIN_ID})")
    where = Path(directory) if directory is not None else lock_dir()
    _ensure_dir(where)
    first = (os.getpid() if start is None else start) % len(ids)
    for k in range(len(ids)):
        domain_id = ids[(first + k) % len(ids)]
        path = where / f"domain_{domain_id:03d}.lock"
        fd = _try_lock(path)
        if fd is not None:
            return DomainReservation(domain_id, path, fd)
    shown = f"{ids[0]}..{ids[-1]}" if ids == list(range(ids[0], ids[-1] + 1)) else str(ids)
    raise DomainsExhaustedError(
        f"no free ROS domain id: all {len(ids)} candidates ({shown}) are reserved by other "
        f"runs, by lock files in {where}. Stop a run, set ROS_DOMAIN_ID yourself, or point "
        f"{LOCK_DIR_ENV} at another directory.")
