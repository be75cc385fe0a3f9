"""The simulator's state topics as CDR bytes, from the simulation's state (no rclpy).

`StateTopics` packs /esail/tethers/points, /esail/tethers/reels, /esail/tethers/libration,
/esail/remote_units and /esail/markers with the encoders of `msgs_util.wire`, from
`Simulation.tether_outputs()` and the state arrays: the messages that
`msgs_util.conversions` builds from a `Snapshot` (``point_cloud_from_snapshot``,
``reels``, ``libration``, ``remote_units``, ``markers``), byte for byte
(tests/ros/test_state_topics.py), without the snapshot's copies of every array, the
typed messages and rclpy's conversion of them. What depends on the node layout alone
(tether and node numbers, which elements a node's tension averages) is kept until an
element divides.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from esail_ros.model.outputs import TetherOutputs, node_positions_body
from esail_ros.model.tether import SystemState
from msgs_util import names, wire


class _NodeLayout(NamedTuple):
    node_count: tuple[int, ...]
    tether: np.ndarray  # (N,) 0-based tether of each node
    index: np.ndarray  # (N,) node along its tether, 0 at the anchor
    left: np.ndarray  # (N,) element on the hub side of each node (its own at the ends)
    right: np.ndarray  # (N,) element on the tip side
    points: np.ndarray  # (N,) of wire.CLOUD_DTYPE, refilled at every message
    rows: tuple[slice, ...]  # each tether's nodes


def _node_layout(state: SystemState) -> _NodeLayout:
    n = state.x.shape[0]
    tether = np.empty(n, dtype=np.int64)
    index = np.empty(n, dtype=np.int64)
    left = np.empty(n, dtype=np.int64)
    right = np.empty(n, dtype=np.int64)
    first_element = 0
    rows = tuple(state.nodes_of(j) for j in range(state.tether_count))
    for j, sl in enumerate(rows):
        count = sl.stop - sl.start
        local = np.arange(count)
        tether[sl], index[sl] = j, local
        # a node's tension: the mean of its two elements, its one element at the ends
        # (as Simulation.snapshot: 0.5 * (T + T) is T exactly)
        left[sl] = first_element + np.maximum(local - 1, 0)
        right[sl] = first_element + np.minimum(local, count - 2)
        first_element += count - 1
    return _NodeLayout(tuple(int(c) for c in state.node_count), tether, index, left, right,
                       np.empty(n, dtype=wire.CLOUD_DTYPE), rows)


class StateTopics:
    """CDR of the state topics published at ``publish_rate_hz`` (docs/service.md).

    Parameters
    ----------
    hub_radius_m, hub_height_m : the hub marker's size.
    frame_id : frame of the cloud and the markers (``esail_body``).
    """

    def __init__(self, hub_radius_m: float, hub_height_m: float,
                 frame_id: str = names.FRAME_BODY) -> None:
        self.hub_radius_m = float(hub_radius_m)
        self.hub_height_m = float(hub_height_m)
        self.frame_id = frame_id
        self._layout: _NodeLayout | None = None

    def layout(self, state: SystemState) -> _NodeLayout:
        """The node layout of ``state`` (kept while no element divides)."""
        lay = self._layout
        if lay is None or lay.node_count != tuple(int(c) for c in state.node_count):
            lay = self._layout = _node_layout(state)
        return lay

    def node_tension_n(self, state: SystemState, out: TetherOutputs) -> np.ndarray:
        """Tension at every node (N,), as `Simulation.snapshot`'s ``node_tension_n``."""
        lay = self.layout(state)
        tension = np.concatenate(out.element_tension_n)
        return 0.5 * (tension[lay.left] + tension[lay.right])

    def cloud_and_markers(self, stamp_ns: int, state: SystemState, out: TetherOutputs,
                          jammed: np.ndarray) -> tuple[bytes, bytes]:
        """CDR of /esail/tethers/points and /esail/markers of ``state``."""
        lay = self.layout(state)
        position = node_positions_body(state)
        points = wire.cloud_points(position, lay.tether, lay.index,
                                   self.node_tension_n(state, out), out=lay.points)
        cloud = wire.point_cloud_cdr(stamp_ns, self.frame_id, points)
        markers = wire.markers_cdr_of_rows(stamp_ns, position, lay.rows, jammed,
                                           self.hub_radius_m, self.hub_height_m,
                                           self.frame_id)
        return cloud, markers

    @staticmethod
    def reels(stamp_ns: int, state: SystemState, out: TetherOutputs) -> bytes:
        """CDR of /esail/tethers/reels (reel rate −ṗ₁, as the snapshot's)."""
        return wire.reels_cdr(stamp_ns, out.deployed_length_m, -state.pdot, out.tension_hub_n)

    @staticmethod
    def libration(stamp_ns: int, out: TetherOutputs) -> bytes:
        """CDR of /esail/tethers/libration."""
        return wire.libration_cdr(stamp_ns, out.libration_in_plane_rad,
                                  out.libration_out_of_plane_rad,
                                  out.libration_in_plane_rate_rad_s,
                                  out.libration_out_of_plane_rate_rad_s)

    @staticmethod
    def remote_units(stamp_ns: int, out: TetherOutputs) -> bytes:
        """CDR of /esail/remote_units."""
        return wire.remote_units_cdr(stamp_ns, out.remote_unit_spin_rate_rad_s,
                                     out.tension_remote_unit_n)
