"""The integrator's held records bound in one numba structref: what its entries take.

A compiled function called from Python unboxes every array of its arguments at every
call. The setup, the Newton memory and the step work hold some 150 arrays, and they
are replaced only now and then: a new node layout, a fork. `bind` puts the three in
one `HeldRecords` (a structref: one pointer to unbox), which `gauss.advance_steps`,
`advance_interval` and `advance_periods` take in their place. The arrays are shared,
not copied: what the integrator writes into the memory or the work is there for the
next call (tests/model/test_held.py).

One record for every caller also means one compiled overload of each entry: the
period loop (`advance_periods`) and a period integrated from Python (the ROS node)
call the same machine code, compiled once.

Measured (Case E, an empty interval, 3,000 calls, load 3-4): 79-112 us a call through
`ResolvedCall` with the three records, 21-31 us through the bound one.
"""

from __future__ import annotations

import numba
from numba import njit, types
from numba.experimental import structref

from ..resolved_call import KeptByIdentity


@structref.register
class HeldRecordsType(types.StructRef):
    """Numba type of `HeldRecords`: fields setup, memory, work (their record types)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class HeldRecords(structref.StructRefProxy):
    """Python handle of a setup, Newton memory and step work bound together (`bind`).

    Built by the compiled `_bind`, never by this class's constructor: the proxy's
    constructor is compiled in every process and cannot be cached."""


structref.define_boxing(HeldRecordsType, HeldRecords)


@njit(cache=True)
def _bind(records_type, setup, memory, work):
    held = structref.new(records_type)
    held.setup = setup
    held.memory = memory
    held.work = work
    return held


def bind(setup, memory, work) -> HeldRecords:
    """The three records bound in one `HeldRecords` (their arrays shared)."""
    records_type = HeldRecordsType([("setup", numba.typeof(setup)),
                                    ("memory", numba.typeof(memory)),
                                    ("work", numba.typeof(work))])
    return _bind(records_type, setup, memory, work)


class HeldBinder:
    """The `HeldRecords` of the last `KEPT` (setup, memory, work) triples, by identity
    (`resolved_call.KeptByIdentity`); a fork alternates between two memories and two
    works."""

    KEPT = 8

    def __init__(self) -> None:
        self._bound = KeptByIdentity(self.KEPT)

    def __call__(self, setup, memory, work) -> HeldRecords:
        return self._bound.get((setup, memory, work), bind)
