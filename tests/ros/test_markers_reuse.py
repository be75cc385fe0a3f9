"""Markers reused in place by the simulator equal freshly built ones."""

import numpy as np

from msgs_util import conversions as conv


def _as_tuple(mk):
    return [(m.ns, m.id, m.type, m.header.stamp.sec, m.header.stamp.nanosec,
             (m.color.r, m.color.g, m.color.b),
             [(p.x, p.y, p.z) for p in m.points]) for m in mk.markers]


def test_markers_updated_in_place_equal_new_ones_and_rebuild_on_division():
    rng = np.random.default_rng(3)
    tether = np.array([0, 0, 0, 1, 1, 1])
    first = conv.markers(1.0, rng.normal(size=(6, 3)), tether, np.array([False, False]))
    pos = rng.normal(size=(6, 3))
    jammed = np.array([False, True])
    reused = conv.markers(2.5, pos, tether, jammed, out=first)
    assert reused is first  # same layout: updated in place
    assert _as_tuple(reused) == _as_tuple(conv.markers(2.5, pos, tether, jammed))
    # a division adds a node to tether 2: a new message with the new layout
    tether7 = np.array([0, 0, 0, 1, 1, 1, 1])
    pos7 = rng.normal(size=(7, 3))
    grown = conv.markers(3.0, pos7, tether7, jammed, out=first)
    assert grown is not first and len(grown.markers[2].points) == 4
    assert _as_tuple(grown) == _as_tuple(conv.markers(3.0, pos7, tether7, jammed))
