"""Helpers of the tool tests: what a process has bound, its children, waits on conditions."""

from __future__ import annotations

import os
import re
import socket
import time
from collections.abc import Callable
from pathlib import Path

_SOCKET_LINK = re.compile(r"socket:\[(\d+)\]")


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir() if fd_dir.exists() else ():
        try:
            m = _SOCKET_LINK.match(os.readlink(fd))
        except OSError:  # closed meanwhile
            continue
        if m:
            inodes.add(m.group(1))
    return inodes


def _address(hex_address: str) -> str:
    """The local address of a /proc/net/udp{,6} line (kernel order: 32-bit words, host
    endianness, x86 little endian)."""
    raw = bytes.fromhex(hex_address)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, words)


def udp_local_addresses(pid: int) -> list[str]:
    """Local addresses of every UDP socket of process ``pid`` (its /proc/<pid>/fd socket
    inodes matched against /proc/net/udp and /proc/net/udp6)."""
    inodes = _socket_inodes(pid)
    found = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            if len(fields) > 9 and fields[9] in inodes:
                found.append(_address(fields[1].split(":")[0]))
    return found


def is_loopback(address: str) -> bool:
    return address.startswith("127.") or address == "::1"


def children_running(parent_pid: int, module: str) -> list[int]:
    """Pids of the processes whose parent is ``parent_pid`` and whose command line runs
    ``python -m module``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        if ppid == parent_pid and module.encode() in cmdline:
            pids.append(int(entry.name))
    return pids


def wait_for(condition: Callable[[], object], timeout_s: float, what: str,
             poll_s: float = 0.1):
    """``condition()``'s first true value within ``timeout_s`` (wall), else AssertionError."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
