"""The 20 Hz state topics as raw CDR (`msgs_util.wire`, `esail_ros.nodes.state_topics`)
against rclpy's serialization of the typed messages `msgs_util.conversions` builds.

The reference is `tests.ros.cdr_reference.rclpy_bytes`: rclpy's ``serialize_message``
of the typed message, byte for byte wherever rclpy writes a value (it leaves the
alignment padding uninitialised and may add a few bytes of slack after the message; the
reference has zeros there and no slack). Every encoder's bytes must equal it, and
rclpy must read them back as the message it serialized.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from esail_ros.model.parameters import load_parameter_file
from esail_ros.model.tether import divide_first_element
from esail_ros.nodes.state_topics import StateTopics
from esail_ros.simulation import Simulation
from msgs_util import conversions as conv
from msgs_util import wire
from tests.ros.cdr_reference import rclpy_bytes

pytestmark = pytest.mark.timeout(120)

#: simulation times, among them the edges of the nanosecond split
TIMES = [0.0, 1e-9, 0.05, 12.34, 749.99]


def _same(data: bytes, msg) -> None:
    assert data == rclpy_bytes(msg)
    # (through rclpy both: a float32 field of a typed message holds a Python float until
    # it is serialized)
    assert deserialize_message(data, type(msg)) == deserialize_message(
        serialize_message(msg), type(msg))


@pytest.mark.parametrize("n", [0, 1, 2, 37, 400])
@pytest.mark.parametrize("t_s", [0.0, 12.34])
def test_point_cloud_is_rclpys_bytes(n, t_s):
    rng = np.random.default_rng(n)
    pos = rng.normal(scale=80.0, size=(n, 3))
    tether, node = rng.integers(0, 4, n), rng.integers(0, 60, n)
    tension = np.abs(rng.normal(scale=0.1, size=n))
    tension[: n // 3] = 0.0  # slack elements
    points = wire.cloud_points(pos, tether, node, tension)
    _same(wire.point_cloud_cdr(conv.ns_from_s(t_s), "esail_body", points),
          conv.point_cloud(t_s, pos, tether, node, tension))
    # another frame (another length of the frame id: another alignment after it)
    for frame in ("", "ab", "abc", "abcd"):
        _same(wire.point_cloud_cdr(conv.ns_from_s(t_s), frame, points),
              conv.point_cloud(t_s, pos, tether, node, tension, frame_id=frame))


@pytest.mark.parametrize("m", [0, 1, 3, 4, 12])
@pytest.mark.parametrize("t_s", TIMES)
def test_joint_states_are_rclpys_bytes(m, t_s):
    rng = np.random.default_rng(m)
    a, b, c, d = rng.normal(size=(4, m))
    c[: m // 2] = -0.0  # a jammed tether's reel rate
    ns = conv.ns_from_s(t_s)
    _same(wire.reels_cdr(ns, a, c, b), conv.reels(t_s, a, c, b))
    _same(wire.libration_cdr(ns, a, b, c, d), conv.libration(t_s, a, b, c, d))
    _same(wire.remote_units_cdr(ns, a, d), conv.remote_units(t_s, a, d))


@pytest.mark.parametrize("counts,jammed", [
    ((0, 0), (False, False)),  # no nodes at all
    ((1,), (False,)),
    ((3, 3), (False, True)),  # a jammed tether: red
    ((17, 0, 5), (True, False, True)),  # a tether without nodes has no remote unit
    ((41, 40, 41, 40), (False, False, False, False)),
])
@pytest.mark.parametrize("t_s", [0.0, 3.7])
def test_markers_are_rclpys_bytes(counts, jammed, t_s):
    tether = np.repeat(np.arange(len(counts)), counts)
    rng = np.random.default_rng(len(tether))
    pos = rng.normal(scale=50.0, size=(tether.size, 3))
    jammed = np.array(jammed)
    for size in ((2.0, 2.0), (1.5, 0.25)):
        _same(wire.markers_cdr(conv.ns_from_s(t_s), pos, tether, jammed, *size),
              conv.markers(t_s, pos, tether, jammed, *size))
    # nodes of the tethers interleaved: each line strip in the order of its rows
    order = rng.permutation(tether.size)
    _same(wire.markers_cdr(conv.ns_from_s(t_s), pos[order], tether[order], jammed),
          conv.markers(t_s, pos[order], tether[order], jammed))


def _expected(sim: Simulation) -> dict[str, object]:
    """The typed messages the simulator node published before: from a snapshot."""
    s = sim.snapshot()
    return {
        "points": conv.point_cloud_from_snapshot(s),
        "reels": conv.reels(s.t_s, s.deployed_length_m, s.reel_rate_mps, s.tension_hub_n),
        "libration": conv.libration(s.t_s, s.libration_in_plane_rad,
                                    s.libration_out_of_plane_rad,
                                    s.libration_in_plane_rate_radps,
                                    s.libration_out_of_plane_rate_radps),
        "remote_units": conv.remote_units(s.t_s, s.remote_unit_spin_rate_radps,
                                          s.tension_remote_unit_n),
        "markers": conv.markers(s.t_s, s.node_position_body_m, s.node_tether, s.jammed,
                                sim.params.hub_radius_m, sim.params.hub_height_m),
    }


def _encoded(topics: StateTopics, sim: Simulation) -> dict[str, bytes]:
    ns = conv.ns_from_s(sim.t_s)
    out = sim.tether_outputs()
    cloud, markers = topics.cloud_and_markers(ns, sim.state, out, sim.jammed)
    return {"points": cloud, "reels": topics.reels(ns, sim.state, out),
            "libration": topics.libration(ns, out),
            "remote_units": topics.remote_units(ns, out), "markers": markers}


@pytest.mark.parametrize("case", ["E", "J"])
def test_state_topics_of_a_simulation_are_the_snapshots_messages(case):
    """From the state arrays, no snapshot: the bytes of the messages built from the
    snapshot, through a jam (red line, reel rate -0.0) and an element division."""
    params = load_parameter_file(case)
    sim = Simulation(params, control="external")
    topics = StateTopics(params.hub_radius_m, params.hub_height_m)
    m = params.tether_count
    thrust = np.full(m, float(params.thrust_n))

    def check() -> None:
        got, want = _encoded(topics, sim), _expected(sim)
        for topic, msg in want.items():
            _same(got[topic], msg)

    check()  # t = 0
    for _ in range(3):
        sim.advance(np.zeros(3), thrust)
    check()
    sim.jam(1)
    sim.advance(np.array([0.0, 0.0, 1e-3]), thrust)
    check()
    before = topics.layout(sim.state)
    # an element division (the simulation inserts the node at L_max; here at once)
    sim.state = divide_first_element(sim.state, 2, float(params.standard_lengths_m[2]))
    assert topics.layout(sim.state) is not before
    check()
