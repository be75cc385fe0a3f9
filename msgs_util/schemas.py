"""ros2msg schema text of installed message types, as rosbag2 writes it into MCAP.

The text of a type is its own ``.msg`` file followed by the ``.msg`` file of every
type it depends on (recursively, each once, in order of first use), each after a
separator line of 80 ``=`` and a ``MSG: pkg/Type`` line. The ``.msg`` files are the
installed ones under ``sys.prefix/share/<pkg>/msg/`` (or any directory given).
No rclpy is imported here.
"""

from __future__ import annotations

import functools
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
SEPARATOR = "=" * 80

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

_ARRAY_RE = re.compile(r"\[[^\]]*\]$")
_BOUND_RE = re.compile(r"<=\d+$")


class SchemaError(LookupError):
    """A message type or one of its dependencies has no installed .msg file."""


def share_directories() -> tuple[Path, ...]:
    """Directories searched for ``<pkg>/msg/<Type>.msg``: ``sys.prefix/share`` first."""
    dirs = [Path(sys.prefix) / "share"]
    for entry in sys.path:
        # a ROS install or a venv site-packages: <prefix>/lib/pythonX.Y/site-packages
        p = Path(entry)
        if p.name == "site-packages" and len(p.parents) >= 3:
            dirs.append(p.parents[2] / "share")
    seen: list[Path] = []
    for d in dirs:
        if d not in seen and d.is_dir():
            seen.append(d)
    return tuple(seen)


def split_type_name(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (``pkg``, ``Type``)."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise SchemaError(f"message type {type_name!r}: expected 'pkg/msg/Type' or 'pkg/Type'")


def msg_file(type_name: str, search_dirs: Sequence[Path] | None = None) -> Path:
    """Path of the installed ``.msg`` file of ``type_name``."""
    pkg, name = split_type_name(type_name)
    for d in search_dirs if search_dirs is not None else share_directories():
        path = Path(d) / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise SchemaError(f"message type {pkg}/msg/{name}: no {name}.msg under share/{pkg}/msg")


def field_types(msg_text: str, package: str) -> list[str]:
    """Complex (non-primitive) field types of a ``.msg`` text, as ``pkg/Type``, in order.

    Constants (``TYPE NAME=VALUE``) and comments are skipped; array and string bounds
    are removed; a type without a package is of ``package``.
    """
    out: list[str] = []
    for raw in msg_text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2:
            continue
        if "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
            continue  # a constant
        base = _BOUND_RE.sub("", _ARRAY_RE.sub("", tokens[0]))
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            pkg, name = split_type_name(base)
        else:
            pkg, name = package, base
        out.append(f"{pkg}/{name}")
    return out


@functools.lru_cache(maxsize=256)
def _schema_text_cached(type_name: str, search_dirs: tuple[Path, ...]) -> str:
    pkg, name = split_type_name(type_name)
    main_text = msg_file(f"{pkg}/{name}", search_dirs).read_text()
    parts = [main_text.rstrip("\n")]
    seen = {f"{pkg}/{name}"}
    pending = field_types(main_text, pkg)
    order: list[str] = []
    texts: dict[str, str] = {}
    while pending:
        dep = pending.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_file(dep, search_dirs).read_text()
        texts[dep] = text
        order.append(dep)
        dep_pkg = dep.split("/")[0]
        # depth first: the dependency's own dependencies come right after it
        pending[0:0] = [t for t in field_types(text, dep_pkg) if t not in seen]
    for dep in order:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{texts[dep].rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def schema_text(type_name: str, search_dirs: Sequence[Path] | None = None) -> str:
    """The ros2msg schema text of ``type_name`` with its dependencies concatenated.

    Parameters
    ----------
    type_name : ``pkg/msg/Type`` (as ROS reports it) or ``pkg/Type``.
    search_dirs : share directories to search; default `share_directories()`.

    Raises
    ------
    SchemaError
        If the type or a dependency has no installed .msg file.
    """
    dirs = tuple(Path(d) for d in search_dirs) if search_dirs is not None else share_directories()
    return _schema_text_cached(type_name, dirs)


def schema_name(type_name: str) -> str:
    """The MCAP schema name rosbag2 uses: ``pkg/msg/Type``."""
    pkg, name = split_type_name(type_name)
    return f"{pkg}/msg/{name}"


def type_hash(type_name: str, search_dirs: Sequence[Path] | None = None) -> str:
    """The type's ``RIHS01_...`` hash from its installed ``.json`` description, or ''."""
    pkg, name = split_type_name(type_name)
    for d in search_dirs if search_dirs is not None else share_directories():
        path = Path(d) / pkg / "msg" / f"{name}.json"
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                return ""
            for entry in data.get("type_hashes", []):
                if entry.get("type_name") == f"{pkg}/msg/{name}":
                    return str(entry.get("hash_string", ""))
    return ""


def header_stamp_offset(type_name: str, search_dirs: Sequence[Path] | None = None) -> int | None:
    """Whether the type's first field is a time stamp: 0 (stamp at the start) or None.

    True for types whose first field is ``std_msgs/Header`` or
    ``builtin_interfaces/Time``: their CDR payload then begins (after the 4-byte
    encapsulation header) with ``int32 sec, uint32 nanosec``.
    """
    pkg, name = split_type_name(type_name)
    try:
        text = msg_file(type_name, search_dirs).read_text()
    except SchemaError:
        return None
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        first = line.split()[0]
        if first in ("std_msgs/Header", "Header" if pkg == "std_msgs" else "",
                     "builtin_interfaces/Time", "Time" if pkg == "builtin_interfaces" else ""):
            return 0
        return None
    return None
