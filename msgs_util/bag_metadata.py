"""rosbag2's bag metadata text: the YAML layout of yaml-cpp's ``YAML::Dump``, no rclpy.

rosbag2 (Jazzy) writes the ``serialized_metadata`` of its ``rosbag2`` MCAP metadata
record and each channel's ``offered_qos_profiles`` with yaml-cpp; `rosbag2_yaml`
emits the same block layout, so that the recorder's files match rosbag2's byte for
byte (`msgs_util.qos.offered_qos_profiles_yaml`, `msgs_util.mcap_writer`).
"""

from __future__ import annotations

import json
import re

#: Bag metadata version of rosbag2 in Jazzy: policies as strings.
METADATA_VERSION = 9


# -- a small YAML emitter in the block layout of yaml-cpp's YAML::Dump ---------------

_PLAIN_RE = re.compile(r"[A-Za-z_/][A-Za-z0-9_/.\-]*\Z")
_RESERVED = frozenset({"true", "false", "yes", "no", "on", "off", "y", "n", "null", "~"})


def _scalar(value) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if text == "":
        return '""'
    if _PLAIN_RE.match(text) and text.lower() not in _RESERVED:
        return text
    return json.dumps(text)  # a YAML double-quoted scalar


def _yaml_lines(value, indent: int) -> list[str]:
    pad = " " * indent
    if isinstance(value, dict):
        if not value:
            return [pad + "{}"]
        out: list[str] = []
        for key, item in value.items():
            if isinstance(item, dict | list):
                out.append(f"{pad}{key}:")
                out.extend(_yaml_lines(item, indent + 2) if item else
                           [pad + "  " + ("{}" if isinstance(item, dict) else "[]")])
            else:
                out.append(f"{pad}{key}: {_scalar(item)}")
        return out
    if isinstance(value, list):
        if not value:
            return [pad + "[]"]
        out = []
        for item in value:
            if isinstance(item, dict | list) and item:
                sub = _yaml_lines(item, indent + 2)
                sub[0] = pad + "- " + sub[0][indent + 2:]
                out.extend(sub)
            else:
                out.append(pad + "- " + (_yaml_lines(item, 0)[0] if isinstance(item, dict | list)
                                         else _scalar(item)))
        return out
    return [pad + _scalar(value)]


def rosbag2_yaml(value) -> str:
    """``value`` (dicts, lists, str, int, bool, None) as yaml-cpp's ``YAML::Dump`` writes it.

    Block style with a two-space indent; a sequence under a key indented by two;
    a sequence item that is a map starts with ``- `` on its first key; an empty
    sequence is ``[]`` (on the next line under a key), None is ``~``, the empty
    string ``""``; strings that are not plain identifiers, paths or names are
    double-quoted. No final newline.
    """
    return "\n".join(_yaml_lines(value, 0))
