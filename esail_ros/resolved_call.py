"""Compiled functions called without numba's per-call type resolution.

`ResolvedCall` wraps a numba dispatcher: the first call with new argument types goes
through the dispatcher, later calls with the same types go straight to the machine code
(the overload's ``entry_point``). Used where a compiled function is called from Python at
every control period with nested records (`esail_ros.control.laws`, the sampled PD law
of every tick). The integrator's entries went further: their held records are bound in
one structref (`esail_ros.integrator.held`), whose typing by the dispatcher is cheap.
"""

from __future__ import annotations

from collections.abc import Callable

from numba._dispatcher import compute_fingerprint


class KeptByIdentity:
    """What ``make(*objects)`` gave for the last ``kept`` tuples of objects, by identity.

    The objects are kept with their value, so that an id is not reused while it is
    here; the oldest entry makes room. For records replaced only now and then (a node
    layout, a fork), whose derived value (a type fingerprint, a binding) costs more to
    make than to look up."""

    def __init__(self, kept: int) -> None:
        self._kept = kept
        self._values: dict[tuple[int, ...], tuple[tuple, object]] = {}

    def __len__(self) -> int:
        return len(self._values)

    def get(self, objects: tuple, make: Callable):
        key = tuple(map(id, objects))
        found = self._values.get(key)
        if found is not None and all(a is b for a, b in zip(found[0], objects, strict=True)):
            return found[1]
        if len(self._values) >= self._kept:
            self._values.pop(next(iter(self._values)))
        value = make(*objects)
        self._values[key] = (objects, value)
        return value


class ResolvedCall:
    """A compiled function called straight through the machine code its arguments'
    types resolved to (the ``entry_point`` of numba's overload), without the
    dispatcher's resolution at every call.

    The dispatcher types every argument at every call; for the integrator's nested
    records (setup, Newton memory, step work: some 70 arrays) that cost more than an
    early Case E period's own work when a period is integrated from Python (the node's
    path): Simulation.advance 388 -> 203-244 us a period, measured. Here the types are
    named by numba's own fingerprint of each argument (what its dispatcher maps to a
    type: the same fingerprint, the same overload), taken at every call, except for the
    arguments at ``held`` positions (records replaced only now and then: the setup, the
    Newton memory and step work of a simulation between forks and node layouts, a
    control law), whose fingerprint is kept per object (the object kept with it, so
    that its id is not reused; the last `HELD_KEPT`). A new combination goes through the
    dispatcher once and its overload is kept; what cannot be fingerprinted always goes
    through the dispatcher. The machine code is the dispatcher's own (``nogil`` holds).
    """

    HELD_KEPT = 8

    def __init__(self, dispatcher, held: tuple[int, ...]) -> None:
        self._dispatcher = dispatcher
        self._held = held
        self._entries: dict[tuple, Callable] = {}
        self._held_fingerprints = KeptByIdentity(self.HELD_KEPT)

    def _held_fingerprint(self, value: object) -> bytes:
        return self._held_fingerprints.get((value,), compute_fingerprint)

    def __call__(self, *args):
        held = self._held
        try:
            key = tuple(self._held_fingerprint(a) if i in held else compute_fingerprint(a)
                        for i, a in enumerate(args))
        except (TypeError, ValueError, NotImplementedError):
            return self._dispatcher(*args)
        entry = self._entries.get(key)
        if entry is not None:
            return entry(*args)
        out = self._dispatcher(*args)
        overload = self._dispatcher.overloads.get(
            tuple(self._dispatcher.typeof_pyval(a) for a in args))
        if overload is not None:
            self._entries[key] = overload.entry_point
        return out
