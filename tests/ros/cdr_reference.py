"""A reference XCDR1 serializer of rclpy messages, for the tests of `msgs_util.wire`.

rclpy's ``serialize_message`` leaves the alignment padding uninitialised (heap bytes)
and its length is its serialized-size estimate, which can be a few bytes longer than
the message (a JointState with empty sequences: 8 bytes of slack after the last
field), so its output cannot be compared with ``==``. This walker serializes a typed message by
rosidl's own introspection (``get_fields_and_field_types``), independently of
`msgs_util.wire`, writes zeros as padding and says where the padding is. `rclpy_bytes`
checks it against ``serialize_message`` on every byte that is not padding, so that an
encoder's bytes can then be compared with ``==`` to a reference tied to rclpy.
"""

from __future__ import annotations

import re
import struct

from rclpy.serialization import serialize_message

_PRIMITIVES = {
    "boolean": "?", "octet": "B", "byte": "B", "char": "B", "uint8": "B", "int8": "b",
    "uint16": "H", "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
    "float": "f", "double": "d",
}
_ARRAY = re.compile(r"^(.+)\[(\d+)\]$")
_SEQUENCE = re.compile(r"^sequence<([^,>]+)(?:, *\d+)?>$")


#: Most bytes rclpy's serialized length may exceed the message's (seen: 8).
MAX_SLACK = 16


class _Out:
    def __init__(self) -> None:
        self.buf = bytearray()
        self.padding: set[int] = set()

    def align(self, size: int) -> None:
        pad = -len(self.buf) % size
        self.padding.update(range(len(self.buf) + 4, len(self.buf) + 4 + pad))
        self.buf += bytes(pad)

    def primitive(self, code: str, value) -> None:
        size = struct.calcsize(code)
        self.align(size)
        if isinstance(value, bytes | bytearray):
            value = value[0]
        self.buf += struct.pack("<" + code, value)


def _value(out: _Out, type_name: str, value) -> None:
    if type_name in _PRIMITIVES:
        out.primitive(_PRIMITIVES[type_name], value)
    elif type_name.startswith("string") or type_name.startswith("bounded_string"):
        data = value.encode("utf-8") + b"\x00"
        out.primitive("I", len(data))
        out.buf += data
    elif (m := _SEQUENCE.match(type_name)) is not None:
        items = list(value)
        out.primitive("I", len(items))
        for item in items:
            _value(out, m.group(1), item)
    elif (m := _ARRAY.match(type_name)) is not None:
        items = list(value)
        assert len(items) == int(m.group(2)), type_name
        for item in items:
            _value(out, m.group(1), item)
    else:  # a nested message
        _message(out, value)


def _message(out: _Out, msg) -> None:
    for field, type_name in msg.get_fields_and_field_types().items():
        _value(out, type_name, getattr(msg, field))


def reference(msg) -> tuple[bytes, set[int]]:
    """(the CDR of ``msg`` with zero padding, encapsulation header included; the offsets
    of the padding bytes)."""
    out = _Out()
    _message(out, msg)
    return b"\x00\x01\x00\x00" + bytes(out.buf), out.padding


def rclpy_bytes(msg) -> bytes:
    """The reference bytes of ``msg``, checked against rclpy's ``serialize_message``: the
    same bytes wherever the reference has no padding, rclpy's no shorter and at most
    `MAX_SLACK` bytes longer (its size estimate)."""
    ref, padding = reference(msg)
    got = serialize_message(msg)
    assert len(ref) <= len(got) <= len(ref) + MAX_SLACK, (len(got), len(ref))
    wrong = [i for i in range(len(ref)) if i not in padding and got[i] != ref[i]]
    assert not wrong, f"reference differs from rclpy at bytes {wrong[:10]}"
    return ref
