"""Helpers of the command-line tests: the `esail` command as a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from ..conftest import child_env

ROOT = Path(__file__).resolve().parents[2]


cli_env = child_env


def esail(*args: str, cwd: Path | None = None, timeout_s: float = 240.0,
          pass_fds: tuple[int, ...] = ()) -> subprocess.CompletedProcess:
    """Run ``esail ARGS`` to completion; stdout and stderr are captured as text."""
    return subprocess.run([sys.executable, "-m", "esail_ros.cli", *args], cwd=cwd,
                          env=cli_env(), capture_output=True, text=True, timeout=timeout_s,
                          pass_fds=pass_fds)
