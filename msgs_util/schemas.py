"""ros2msg schema text of installed message types, byte for byte as rosbag2 writes it.

rosbag2 (Jazzy: ``rosbag2_cpp/src/rosbag2_cpp/message_definitions/
local_message_definition_source.cpp``, the same algorithm as the older
``rosbag2_storage_mcap/src/message_definition_cache.cpp``) builds the MCAP
schema text of a type as follows, and `schema_text` does the same:

* the text of a type is its installed ``.msg`` file, verbatim (comments, blank
  lines and the final newline kept);
* its dependencies are the field types found by the regular expression
  `MSG_FIELD_TYPE_RE` at the start of each line, less the primitive types
  (`ROSBAG2_PRIMITIVE_TYPES`), a type without a package being of the file's
  package; they are visited in sorted (``std::set``) order;
* for each dependency not seen before anywhere in the text, a newline, a line of
  80 ``=``, a line ``MSG: pkg/Type`` and, recursively, the dependency's own text
  (depth first) are appended.

If some ``.msg`` file is missing, rosbag2 falls back to the ``.idl`` files
(encoding ``ros2idl``, ``IDL: pkg/msg/Type`` lines, the root included):
`schema_definition` does that too. The files are the installed ones under
``sys.prefix/share/<pkg>/msg/`` (or any directory given). No rclpy is imported here.
"""

from __future__ import annotations

import functools
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
SCHEMA_ENCODING_IDL = "ros2idl"
MESSAGE_ENCODING = "cdr"
SEPARATOR = "=" * 80

#: The primitive types rosbag2's definition search skips. It has no ``wstring``: a
#: type with a ``wstring`` field has no ros2msg text there (IDL fallback), nor here.
ROSBAG2_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
})
#: rosbag2's field-type pattern of .msg text (``foo_msgs/Bar`` in ``foo_msgs/Bar[] bar``):
#: a token at the start of a line (after any whitespace, blank lines included),
#: an optional ``[...]``, then whitespace. Comment lines never match (``#``).
MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
#: rosbag2's dependency pattern of .idl text (``#include "foo_msgs/msg/Bar.idl"``).
IDL_INCLUDE_RE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
#: rosbag2's limit on the nesting of dependencies.
MAX_RECURSION_DEPTH = 50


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


def msg_dependencies(msg_text: str, package: str) -> list[str]:
    """The dependencies rosbag2 finds in a ``.msg`` text, sorted as its ``std::set``.

    Every match of `MSG_FIELD_TYPE_RE` that is not a primitive type, as written
    (``pkg/Type``), or ``package/Type`` for a type without a package. Constants
    (``uint8 A=1``) have primitive types; bounded strings (``string<=5``) do not match.
    """
    deps = set()
    for match in MSG_FIELD_TYPE_RE.finditer(msg_text):
        name = match.group(1)
        if name in ROSBAG2_PRIMITIVE_TYPES:
            continue
        deps.add(name if "/" in name else f"{package}/{name}")
    return sorted(deps)


def idl_dependencies(idl_text: str) -> list[str]:
    """The ``pkg/msg/Type`` names an ``.idl`` text includes, sorted."""
    return sorted({m.group(1) for m in IDL_INCLUDE_RE.finditer(idl_text)})


def delimiter(name: str, encoding: str = SCHEMA_ENCODING) -> str:
    """The separator rosbag2 puts before a definition: 80 ``=``, then ``MSG: name``."""
    kind = "IDL" if encoding == SCHEMA_ENCODING_IDL else "MSG"
    return f"{SEPARATOR}\n{kind}: {name}\n"


def _definition(name: str, extension: str, search_dirs: Sequence[Path]) -> tuple[str, str]:
    """(text, package) of ``pkg/Type`` or ``pkg/ns/Type`` with ``extension``, verbatim."""
    parts = name.split("/")
    if len(parts) == 2:
        pkg, ns, typ = parts[0], "msg", parts[1]
    elif len(parts) == 3:
        pkg, ns, typ = parts
    else:
        raise SchemaError(f"message type {name!r}: expected 'pkg/msg/Type' or 'pkg/Type'")
    for d in search_dirs:
        path = Path(d) / pkg / ns / f"{typ}{extension}"
        if path.is_file():
            # bytes, not read_text(): no newline translation, as rosbag2's ifstream
            return path.read_bytes().decode("utf-8"), pkg
    raise SchemaError(f"message type {pkg}/{ns}/{typ}: no {typ}{extension} under "
                      f"share/{pkg}/{ns}")


def _full_text(root: str, encoding: str, search_dirs: Sequence[Path]) -> str:
    extension = ".idl" if encoding == SCHEMA_ENCODING_IDL else ".msg"
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise SchemaError(f"{root}: dependencies nested deeper than {MAX_RECURSION_DEPTH}")
        text, package = _definition(name, extension, search_dirs)
        deps = (idl_dependencies(text) if encoding == SCHEMA_ENCODING_IDL
                else msg_dependencies(text, package))
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append("\n" + delimiter(dep, encoding) + append(dep, depth - 1))
        return "".join(out)

    if encoding == SCHEMA_ENCODING_IDL:
        return delimiter(root, encoding) + append(root, MAX_RECURSION_DEPTH)
    return append(root, MAX_RECURSION_DEPTH)


@functools.lru_cache(maxsize=256)
def _schema_definition_cached(type_name: str, search_dirs: tuple[Path, ...],
                              idl_fallback: bool) -> tuple[str, str]:
    root = schema_name(type_name)
    try:
        return SCHEMA_ENCODING, _full_text(root, SCHEMA_ENCODING, search_dirs)
    except SchemaError as msg_error:
        if not idl_fallback:
            raise
        try:
            return SCHEMA_ENCODING_IDL, _full_text(root, SCHEMA_ENCODING_IDL, search_dirs)
        except SchemaError:
            raise msg_error from None


def _dirs(search_dirs: Sequence[Path] | None) -> tuple[Path, ...]:
    return tuple(Path(d) for d in search_dirs) if search_dirs is not None else share_directories()


def schema_definition(type_name: str,
                      search_dirs: Sequence[Path] | None = None) -> tuple[str, str]:
    """(encoding, text) of the MCAP schema of ``type_name``, as rosbag2 writes it.

    ``ros2msg`` text (see the module's docstring) when every ``.msg`` file is
    installed, else the ``ros2idl`` text of the ``.idl`` files, as rosbag2 falls back.

    Raises
    ------
    SchemaError
        If neither the .msg nor the .idl files of the type and its dependencies exist.
    """
    return _schema_definition_cached(type_name, _dirs(search_dirs), True)


def schema_text(type_name: str, search_dirs: Sequence[Path] | None = None) -> str:
    """The ros2msg schema text of ``type_name`` with its dependencies, as rosbag2 writes it.

    Parameters
    ----------
    type_name : ``pkg/msg/Type`` (as ROS reports it) or ``pkg/Type``.
    search_dirs : share directories to search; default `share_directories()`.

    Raises
    ------
    SchemaError
        If the type or a dependency has no installed .msg file.
    """
    return _schema_definition_cached(type_name, _dirs(search_dirs), False)[1]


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
