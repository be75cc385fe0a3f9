"""CommandGate (esail_ros.command_check), ROS-free: each kind of bad command is refused,
counted once per command, and a good one passes unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from esail_ros.command_check import REFUSAL_KINDS, CommandGate, Refusal

JOINTS = ("tether_1", "tether_2", "tether_3", "tether_4")
TICK_NS = 1_230_000_000


def _gate(**kw) -> CommandGate:
    return CommandGate(JOINTS, "esail_body", max_torque_nm=100.0, max_thrust_n=1.0, **kw)


@pytest.mark.parametrize("kind, torque, frame, stamp", [
    ("not_finite", [np.nan, 0, 0], "esail_body", TICK_NS),
    ("not_finite", [0, np.inf, 0], "esail_body", TICK_NS),
    ("torque_limit", [1e12, 0, 0], "esail_body", TICK_NS),
    ("torque_limit", [60.0, 60.0, 60.0], "esail_body", TICK_NS),  # each < 100, norm 104
    ("frame_id", [1, 2, 3], "heliocentric", TICK_NS),
    ("frame_id", [1, 2, 3], "", TICK_NS),
    ("stamp_future", [1, 2, 3], "esail_body", TICK_NS + 1),
    ("stamp_past", [1, 2, 3], "esail_body", TICK_NS - 10_000_000),
])
def test_bad_torque_is_refused_and_counted_by_kind(kind, torque, frame, stamp):
    gate = _gate()
    out = gate.check_torque(stamp, frame, torque, TICK_NS)
    assert isinstance(out, Refusal) and out.kind == kind, out
    assert gate.refused[kind] == 1 and gate.refused_total == 1 and gate.accepted == 0
    assert gate.first_of_kind(out)
    again = gate.check_torque(stamp, frame, torque, TICK_NS)
    assert gate.refused[kind] == 2 and not gate.first_of_kind(again)


@pytest.mark.parametrize("kind, joint_names, thrust, stamp", [
    ("length", JOINTS, [0.005] * 6, TICK_NS),          # 6 values for 4 tethers
    ("length", JOINTS + ("tether_5", "tether_6"), [0.005] * 6, TICK_NS),
    ("length", JOINTS[:3], [0.005] * 3, TICK_NS),
    ("joint_names", ("tether_1", "tether_2", "tether_3", "tether_3"), [0.005] * 4, TICK_NS),
    ("joint_names", ("a", "b", "c", "d"), [0.005] * 4, TICK_NS),
    ("not_finite", JOINTS, [0.005, np.nan, 0.005, 0.005], TICK_NS),
    ("thrust_limit", JOINTS, [0.005, 1e12, 0.005, 0.005], TICK_NS),
    ("thrust_limit", JOINTS, [0.005, -1.5, 0.005, 0.005], TICK_NS),
    ("stamp_future", JOINTS, [0.005] * 4, TICK_NS + 10_000_000),
    ("stamp_past", JOINTS, [0.005] * 4, TICK_NS - 1),
])
def test_bad_thrust_is_refused_and_counted_by_kind(kind, joint_names, thrust, stamp):
    gate = _gate()
    out = gate.check_thrust(stamp, joint_names, thrust, TICK_NS)
    assert isinstance(out, Refusal) and out.kind == kind, out
    assert gate.refused == {k: int(k == kind) for k in REFUSAL_KINDS}


def test_good_commands_pass_unchanged_and_thrust_is_put_in_tether_order():
    gate = _gate()
    torque = gate.check_torque(TICK_NS, "esail_body", [1.5, -2.0, 99.0], TICK_NS)
    assert torque.tobytes() == np.array([1.5, -2.0, 99.0]).tobytes()
    thrust = gate.check_thrust(TICK_NS, ("tether_3", "tether_1", "tether_4", "tether_2"),
                               [0.3, 0.1, 0.4, 0.2], TICK_NS)
    assert thrust.tolist() == [0.1, 0.2, 0.3, 0.4]
    assert gate.accepted == 2 and gate.refused_total == 0 and gate.last_refusal is None


def test_free_run_accepts_a_command_answering_an_earlier_state_but_not_a_later_one():
    gate = _gate(lockstep=False)
    assert not isinstance(gate.check_torque(TICK_NS - 50_000_000, "esail_body", [0, 0, 1],
                                            TICK_NS), Refusal)
    out = gate.check_torque(TICK_NS + 1, "esail_body", [0, 0, 1], TICK_NS)
    assert isinstance(out, Refusal) and out.kind == "stamp_future"


def test_limits_must_be_positive_and_finite():
    with pytest.raises(ValueError, match="max_torque_nm"):
        CommandGate(JOINTS, "esail_body", max_torque_nm=0.0)
    with pytest.raises(ValueError, match="max_thrust_n"):
        CommandGate(JOINTS, "esail_body", max_thrust_n=float("inf"))


TORQUES = [([1.5, -2.0, 99.0], "esail_body", TICK_NS), ([57.7, 57.7, 57.7], "esail_body", TICK_NS),
           ([100.0, 0.0, 0.0], "esail_body", TICK_NS), ([-0.0, 0.0, 1e-300], "esail_body", TICK_NS),
           ([np.nan, 0, 0], "esail_body", TICK_NS), ([0, -np.inf, 0], "esail_body", TICK_NS),
           ([60.0, 60.0, 60.0], "esail_body", TICK_NS), ([1, 2, 3], "heliocentric", TICK_NS),
           ([1, 2, 3], "esail_body", TICK_NS + 1), ([1, 2, 3], "esail_body", TICK_NS - 1)]
THRUSTS = [(JOINTS, [0.005] * 4, TICK_NS), (JOINTS, [1.0, -1.0, 0.0, -0.0], TICK_NS),
           (JOINTS[::-1], [0.1, 0.2, 0.3, 0.4], TICK_NS), (JOINTS, [0.005] * 3, TICK_NS),
           (JOINTS[:3], [0.005] * 3, TICK_NS), (JOINTS, [0.005, np.nan, 0.0, 0.0], TICK_NS),
           (JOINTS, [0.005, 1.0 + 1e-16 * 3, 0.0, 0.0], TICK_NS),
           (JOINTS, [0.0, 0.0, 0.0, -1.5], TICK_NS), (JOINTS, [0.0] * 4, TICK_NS + 1),
           (JOINTS, [0.0] * 4, TICK_NS - 1)]


def _outcome(out):
    return (out.kind, out.reason) if isinstance(out, Refusal) else out.tobytes()


@pytest.mark.parametrize("torque, frame, stamp", TORQUES)
def test_torque_read_off_the_wire_is_checked_as_any_other(torque, frame, stamp):
    """msgs_util.wire gives the torque as a tuple of floats (the gate's fast path): the
    outcome, value and counts are those of the same torque as an array."""
    wire_gate, array_gate = _gate(), _gate()
    fast = wire_gate.check_torque(stamp, frame, tuple(float(v) for v in torque), TICK_NS)
    slow = array_gate.check_torque(stamp, frame, np.array(torque, dtype=float), TICK_NS)
    assert _outcome(fast) == _outcome(slow)
    assert (wire_gate.refused, wire_gate.accepted) == (array_gate.refused, array_gate.accepted)


@pytest.mark.parametrize("joint_names, thrust, stamp", THRUSTS)
def test_thrust_read_off_the_wire_is_checked_as_any_other(joint_names, thrust, stamp):
    """msgs_util.wire gives the thrust as a list of names and a tuple of floats (the
    gate's fast path in the tethers' order): the same outcome as names and an array."""
    wire_gate, array_gate = _gate(), _gate()
    fast = wire_gate.check_thrust(stamp, list(joint_names), tuple(float(v) for v in thrust),
                                  TICK_NS)
    slow = array_gate.check_thrust(stamp, tuple(joint_names), np.array(thrust, dtype=float),
                                   TICK_NS)
    assert _outcome(fast) == _outcome(slow)
    assert (wire_gate.refused, wire_gate.accepted) == (array_gate.refused, array_gate.accepted)
