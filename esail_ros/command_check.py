"""The simulator node's door for commands, without ROS: what may reach the physics.

`CommandGate.check_torque` and `check_thrust` take the fields of one torque or thrust
command (plain Python values, as the node unpacks them from the message; anything else
is converted to Python floats once, and the same checks run on them) and either return
the values the simulation may hold or refuses the command with one of `REFUSAL_KINDS`. A refused
command never reaches `TickCommands` (nor the physics). Refusals are counted per kind;
`first_of_kind` tells the node to log a kind once, with its count thereafter on
/diagnostics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Default limit on the torque command's magnitude, N m: about 10x the largest sampled-PD
#: torque of the ten cases, 178 N m (case I just before it wraps; measured with
#: bench/measure_pd_torque.py --dt 0.01, whole runs; G 91, J 1.3, the others < 0.15).
DEFAULT_MAX_TORQUE_NM = 2.0e3
#: Default limit on each tether's thrust command, N (the cases use 5e-3 N).
DEFAULT_MAX_THRUST_N = 1.0

#: Why a command is refused (the keys of `CommandGate.refused`).
REFUSAL_KINDS: tuple[str, ...] = (
    "not_finite",      # NaN or inf among the values
    "torque_limit",    # |torque| > max_torque_nm
    "thrust_limit",    # |thrust| of a tether > max_thrust_n
    "frame_id",        # torque not in the body frame
    "joint_names",     # thrust names are not the tethers' joints, once each
    "length",          # thrust values and names of different length
    "stamp_future",    # stamped after the state it could answer
    "stamp_past",      # lockstep: stamped before the current tick
)


@dataclass(frozen=True)
class Refusal:
    """One refused command: its kind (one of `REFUSAL_KINDS`) and why, in words."""

    kind: str
    reason: str


class CommandGate:
    """Checks torque and thrust commands before they may reach the simulation.

    Parameters
    ----------
    joint_names : the tethers' joint names (``tether_1..tether_m``), in the simulation's
        order.
    body_frame : the frame_id a torque command must carry (``esail_body``).
    max_torque_nm : largest accepted Euclidean norm of the torque, N m.
    max_thrust_n : largest accepted magnitude of a tether's thrust, N.
    lockstep : whether a command must answer the current tick (else it is "past").
    """

    def __init__(self, joint_names: Sequence[str], body_frame: str,
                 max_torque_nm: float = DEFAULT_MAX_TORQUE_NM,
                 max_thrust_n: float = DEFAULT_MAX_THRUST_N, lockstep: bool = True) -> None:
        if not max_torque_nm > 0 or not np.isfinite(max_torque_nm):
            raise ValueError(f"max_torque_nm = {max_torque_nm!r}: must be finite and > 0")
        if not max_thrust_n > 0 or not np.isfinite(max_thrust_n):
            raise ValueError(f"max_thrust_n = {max_thrust_n!r}: must be finite and > 0")
        self.joint_names = tuple(joint_names)
        self._names_in_order = list(self.joint_names)
        self._index = {n: j for j, n in enumerate(self.joint_names)}
        self.body_frame = str(body_frame)
        self.max_torque_nm = float(max_torque_nm)
        self.max_thrust_n = float(max_thrust_n)
        self.lockstep = bool(lockstep)
        self.refused: dict[str, int] = dict.fromkeys(REFUSAL_KINDS, 0)
        self.accepted = 0
        self.last_refusal: Refusal | None = None

    @property
    def refused_total(self) -> int:
        """Commands refused so far, all kinds."""
        return sum(self.refused.values())

    def first_of_kind(self, refusal: Refusal) -> bool:
        """Whether `refusal` is the first of its kind (to be logged; later ones only counted)."""
        return self.refused[refusal.kind] == 1

    def _refuse(self, kind: str, reason: str) -> Refusal:
        self.refused[kind] += 1
        self.last_refusal = Refusal(kind, reason)
        return self.last_refusal

    def _check_stamp(self, what: str, stamp_ns: int, tick_ns: int | None) -> Refusal | None:
        if tick_ns is None:
            return None
        if stamp_ns > tick_ns:
            return self._refuse("stamp_future", (
                f"{what} stamped {stamp_ns * 1e-9:.9g} s, after the latest state "
                f"({tick_ns * 1e-9:.9g} s)"))
        if self.lockstep and stamp_ns < tick_ns:
            return self._refuse("stamp_past", (
                f"{what} stamped {stamp_ns * 1e-9:.9g} s, before the current tick "
                f"({tick_ns * 1e-9:.9g} s)"))
        return None

    def check_torque(self, stamp_ns: int, frame_id: str, torque_nm: Sequence[float],
                     tick_ns: int | None) -> np.ndarray | Refusal:
        """The torque (N m, body, shape (3,)) to hold, or the `Refusal`.

        Parameters
        ----------
        stamp_ns : the command's header stamp, ns of simulation time.
        frame_id : its header frame_id.
        torque_nm : its torque (x, y, z), N m.
        tick_ns : the simulation time of the latest state sent, ns (None: none yet).
        """
        x, y, z = _floats(torque_nm, 3)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return self._refuse("not_finite", f"torque {[x, y, z]} is not finite")
        if frame_id != self.body_frame:
            return self._refuse("frame_id", (
                f"torque in frame {frame_id!r}, not {self.body_frame!r}"))
        norm = math.hypot(x, y, z)
        if norm > self.max_torque_nm:
            return self._refuse("torque_limit", (
                f"|torque| = {norm:.6g} N m > max_torque_nm = {self.max_torque_nm:g}"))
        refusal = self._check_stamp("torque", int(stamp_ns), tick_ns)
        if refusal is not None:
            return refusal
        self.accepted += 1
        return np.array((x, y, z))

    def check_thrust(self, stamp_ns: int, joint_names: Sequence[str],
                     thrust_n: Sequence[float], tick_ns: int | None) -> np.ndarray | Refusal:
        """The thrust per tether (N, shape (m,), the simulation's order) or the `Refusal`.

        The names must be the tethers' joints, each once, in any order, with one value
        each.
        """
        names = joint_names if type(joint_names) is list else list(joint_names)
        values = _floats(thrust_n)
        m = len(self.joint_names)
        if len(values) != len(names) or len(values) != m:
            return self._refuse("length", (
                f"thrust has {len(values)} values for {len(names)} names; the case has "
                f"{m} tethers"))
        in_order = names == self._names_in_order
        if not in_order and sorted(names) != sorted(self.joint_names):
            return self._refuse("joint_names", (
                f"thrust names {names} are not {list(self.joint_names)}"))
        if not all(math.isfinite(v) for v in values):
            return self._refuse("not_finite", f"thrust {list(values)} is not finite")
        peak = max(abs(v) for v in values)
        if peak > self.max_thrust_n:
            return self._refuse("thrust_limit", (
                f"|thrust| = {peak:.6g} N > max_thrust_n = {self.max_thrust_n:g}"))
        refusal = self._check_stamp("thrust", int(stamp_ns), tick_ns)
        if refusal is not None:
            return refusal
        self.accepted += 1
        if in_order:
            return np.array(values)
        out = np.empty(m)
        out[[self._index[n] for n in names]] = values
        return out

    def reset_counts(self) -> None:
        """Zero the counts (a ~/reset starts a new run)."""
        self.refused = dict.fromkeys(REFUSAL_KINDS, 0)
        self.accepted = 0
        self.last_refusal = None


def _floats(values: Sequence[float], size: int | None = None) -> tuple[float, ...]:
    """The values as a tuple of Python floats, converted once (a tuple of floats, as
    `msgs_util.wire` reads a message, is taken as it is). ``size``: the number of values
    required (ValueError otherwise, as numpy's reshape)."""
    if type(values) is tuple and all(type(v) is float for v in values):
        out = values
    else:
        out = tuple(np.asarray(values, dtype=float).ravel().tolist())
    if size is not None and len(out) != size:
        raise ValueError(f"{len(out)} values, {size} expected")
    return out
