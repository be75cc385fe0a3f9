"""Test helpers: result files and MCAP recordings built from real data.

``write_recording_from_result`` turns a batch result (read with plain
``np.load``, not with the reader under test) into a recording of the service's
topics as the recorder writes it: the real ROS message classes, serialized by
rclpy, written by the recorder's own `msgs_util.mcap_writer.Ros2McapWriter` with
``log_time`` and ``publish_time`` on the simulation clock. It is independent of the
reader: quaternions come from the T_b2g of docs/model.md §2 matrix, not from the
reader's conversion.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np

#: Short runs keep the suite fast: a few seconds of sim time.
SHORT_DURATION_S = 2.0
SHORT_DT_S = 0.002
SHORT_CASE = "E"
SHORT_OUTPUT_INTERVAL_S = 0.01  # every control period, as the service publishes
SHORT_SNAPSHOT_INTERVAL_S = 0.5

def rotation_b2g(euler: np.ndarray) -> np.ndarray:
    """T_b2g of docs/model.md §2 for one (phi, theta, psi)."""
    f, t, s = euler
    cf, sf, ct, st, cp, sp = np.cos(f), np.sin(f), np.cos(t), np.sin(t), np.cos(s), np.sin(s)
    return np.array(
        [
            [cp * ct, cp * st * sf - cf * sp, cf * cp * st + sf * sp],
            [ct * sp, cf * cp + st * sf * sp, -cp * sf + cf * st * sp],
            [-st, ct * sf, ct * cf],
        ]
    )


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x, y, z = (
            0.25 * s,
            (R[2, 1] - R[1, 2]) / s,
            (R[0, 2] - R[2, 0]) / s,
            (R[1, 0] - R[0, 1]) / s,
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (
            (R[2, 1] - R[1, 2]) / s,
            0.25 * s,
            (R[0, 1] + R[1, 0]) / s,
            (R[0, 2] + R[2, 0]) / s,
        )
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (
            (R[0, 2] - R[2, 0]) / s,
            (R[0, 1] + R[1, 0]) / s,
            0.25 * s,
            (R[1, 2] + R[2, 1]) / s,
        )
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (
            (R[1, 0] - R[0, 1]) / s,
            (R[0, 2] + R[2, 0]) / s,
            (R[1, 2] + R[2, 1]) / s,
            0.25 * s,
        )
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def _stamp(t_s: float):
    Time = importlib.import_module("builtin_interfaces.msg").Time
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def write_recording_from_result(
    npz_path: Path,
    mcap_path: Path,
    stride: int = 1,
    chunk_size: int = 1024 * 1024,
    rate_stride: int = 1,
    diagnostics_jams: bool = False,
) -> dict[str, int]:
    """Write an MCAP recording of the service's topics from a batch result.

    Parameters
    ----------
    npz_path : Path
        Batch result (arrays named as in docs/results.md).
    mcap_path : Path
        Output recording.
    stride : int
        Publish every ``stride``-th sample (a control period of several steps).
    rate_stride : int
        Publish the simulator's rate topics (reels, libration, remote units,
        diagnostics) only every ``rate_stride``-th published sample, the tick
        topics (clock, odometry) and the commands at every one, as the
        service does with ``publish_rate_hz`` below the control rate.
    diagnostics_jams : bool
        Also report ``jammed_J`` in /diagnostics (as the simulator does); without
        them the jams are only on /esail/fault/status.
    chunk_size : int
        MCAP chunk size, bytes (small values make many chunks).

    Returns
    -------
    dict
        Messages written per topic.
    """
    from rclpy.serialization import serialize_message

    from msgs_util.mcap_writer import Ros2McapWriter

    sensor = importlib.import_module("sensor_msgs.msg")
    nav = importlib.import_module("nav_msgs.msg")
    geo = importlib.import_module("geometry_msgs.msg")
    diag = importlib.import_module("diagnostic_msgs.msg")
    std = importlib.import_module("std_msgs.msg")
    rosgraph = importlib.import_module("rosgraph_msgs.msg")

    a = dict(np.load(npz_path, allow_pickle=False))
    t = a["t"]
    m = a["deployed_length"].shape[1]
    rates_a = np.gradient(a["libration_in_plane"], t, axis=0)
    rates_b = np.gradient(a["libration_out_of_plane"], t, axis=0)
    reel = a["reel_rate"]
    jammed = a.get("jammed", np.zeros((t.size, m), dtype=bool))
    counts: dict[str, int] = {}
    snap_t = a.get("snapshot_t", np.zeros(0))
    snap_at = {int(round(ts * 1e9)): k for k, ts in enumerate(snap_t)}

    with Ros2McapWriter(mcap_path, chunk_size_bytes=chunk_size) as w:

        def write(topic: str, type_name: str, msg, t_s: float) -> None:
            if w.channel_id(topic) is None:
                w.add_channel(topic, type_name)
            sim_ns = int(round(t_s * 1e9))  # the recorder logs on the simulation clock
            w.write(topic, serialize_message(msg), log_time_ns=sim_ns, publish_time_ns=sim_ns)
            counts[topic] = counts.get(topic, 0) + 1

        last_jam = None
        for i in range(0, t.size, stride):
            ts = float(t[i])
            stamp = _stamp(ts)
            write("/clock", "rosgraph_msgs/msg/Clock", rosgraph.Clock(clock=stamp), ts)

            odom = nav.Odometry()
            odom.header.stamp = stamp
            odom.header.frame_id = "heliocentric"
            odom.child_frame_id = "esail_body"
            q = quaternion_from_matrix(rotation_b2g(a["hub_euler"][i]))
            odom.pose.pose.orientation = geo.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
            wx, wy, wz = (float(v) for v in a["hub_omega"][i])
            odom.twist.twist.angular = geo.Vector3(x=wx, y=wy, z=wz)
            write("/esail/hub/odom", "nav_msgs/msg/Odometry", odom, ts)

            reels = sensor.JointState()
            reels.header.stamp = stamp
            reels.name = [f"tether_{j + 1}" for j in range(m)]
            reels.position = [float(v) for v in a["deployed_length"][i]]
            reels.velocity = [float(v) for v in reel[i]]
            reels.effort = [float(v) for v in a["tension_hub"][i]]
            rate = (i // stride) % rate_stride == 0
            if rate:
                write("/esail/tethers/reels", "sensor_msgs/msg/JointState", reels, ts)

            lib = sensor.JointState()
            lib.header.stamp = stamp
            # out-of-plane first: the reader must go by name, not by position
            lib.name = [f"tether_{j + 1}/out_of_plane" for j in range(m)] + [
                f"tether_{j + 1}/in_plane" for j in range(m)
            ]
            lib.position = [float(v) for v in a["libration_out_of_plane"][i]] + [
                float(v) for v in a["libration_in_plane"][i]
            ]
            lib.velocity = [float(v) for v in rates_b[i]] + [float(v) for v in rates_a[i]]
            if rate:
                write("/esail/tethers/libration", "sensor_msgs/msg/JointState", lib, ts)

            ru = sensor.JointState()
            ru.header.stamp = stamp
            ru.name = [f"remote_unit_{j + 1}" for j in range(m)]
            ru.position = [0.0] * m
            ru.velocity = [float(v) for v in a["remote_unit_spin_rate"][i]]
            ru.effort = [float(v) for v in a["tension_remote_unit"][i]]
            if rate:
                write("/esail/remote_units", "sensor_msgs/msg/JointState", ru, ts)

            # the command stamped t_i acts until the next tick: the batch holds it
            # in the row of the next sample (the period it acted over ends there)
            nxt = i + stride
            if "control_torque" in a and nxt < t.size:
                wr = geo.WrenchStamped()
                wr.header.stamp = stamp
                wr.header.frame_id = "esail_body"
                tx, ty, tz = (float(v) for v in a["control_torque"][nxt])
                wr.wrench.torque = geo.Vector3(x=tx, y=ty, z=tz)
                write("/esail/cmd/torque", "geometry_msgs/msg/WrenchStamped", wr, ts)
            if "thrust" in a and nxt < t.size:
                th = sensor.JointState()
                th.header.stamp = stamp
                th.name = [f"tether_{j + 1}" for j in range(m)]
                th.effort = [float(v) for v in a["thrust"][nxt]]
                write("/esail/cmd/thrust", "sensor_msgs/msg/JointState", th, ts)

            arr = diag.DiagnosticArray()
            arr.header.stamp = stamp
            status = diag.DiagnosticStatus(name="esail_simulator: run", hardware_id="esail")
            status.values = [
                diag.KeyValue(key="newton_iterations", value=str(int(a["newton_iterations"][i]))),
                diag.KeyValue(key="residual", value=repr(float(a["residual"][i]))),
                diag.KeyValue(
                    key="constraint_violation_m", value=repr(float(a["constraint_violation"][i]))
                ),
                diag.KeyValue(key="real_time_factor", value="1.5"),
                diag.KeyValue(key="stop_reason", value="none"),
            ] + [
                diag.KeyValue(key=f"element_count_{j + 1}",
                              value=str(int(a["element_count"][i, j])))
                for j in range(m)
            ]
            if diagnostics_jams:
                status.values += [
                    diag.KeyValue(key=f"jammed_{j + 1}", value=str(bool(jammed[i, j])).lower())
                    for j in range(m)
                ]
            arr.status = [status]
            if rate:
                write("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", arr, ts)

            jam_now = tuple(int(v) for v in jammed[i])
            if jam_now != last_jam:
                fs = std.UInt8MultiArray()
                fs.data = list(jam_now)
                write("/esail/fault/status", "std_msgs/msg/UInt8MultiArray", fs, ts)
                last_jam = jam_now

            k = snap_at.get(int(round(ts * 1e9)))
            if k is not None:
                write(
                    "/esail/tethers/points", "sensor_msgs/msg/PointCloud2", _cloud(a, k, stamp), ts
                )
    return counts


def _cloud(a: dict, k: int, stamp):
    sensor = importlib.import_module("sensor_msgs.msg")
    rows = np.flatnonzero(a["snapshot_row_index"] == k)
    pf = sensor.PointField
    fields = [
        pf(name="x", offset=0, datatype=pf.FLOAT32, count=1),
        pf(name="y", offset=4, datatype=pf.FLOAT32, count=1),
        pf(name="z", offset=8, datatype=pf.FLOAT32, count=1),
        pf(name="tension", offset=12, datatype=pf.FLOAT32, count=1),
        pf(name="tether", offset=16, datatype=pf.UINT32, count=1),
        pf(name="node", offset=20, datatype=pf.UINT32, count=1),
    ]
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "tension", "tether", "node"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u4"],
            "offsets": [0, 4, 8, 12, 16, 20],
            "itemsize": 24,
        }
    )
    pts = np.zeros(rows.size, dtype=dtype)
    pos = a["node_position_body"][rows]
    pts["x"], pts["y"], pts["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
    pts["tension"] = a["node_tension"][rows] if "node_tension" in a else 0.0
    pts["tether"] = a["node_tether"][rows] + 1  # 1-based, like the topic names
    pts["node"] = a["node_index"][rows]
    msg = sensor.PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = "esail_body"
    msg.height = 1
    msg.width = int(rows.size)
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = 24
    msg.row_step = 24 * int(rows.size)
    msg.data = pts.tobytes()
    msg.is_dense = True
    return msg


def write_synthetic_result(
    path: Path,
    duration_s: float = 20.0,
    dt_s: float = 0.01,
    m: int = 4,
    case: str = "S",
    snapshot_every: int | None = None,
    jam_at_s: float | None = None,
) -> Path:
    """A small kinematic result file (tethers reeling out and lagging).

    Only for format tests that must not depend on the physics core (a file
    missing an array, a damaged file); its numbers are not physics.
    """
    import json

    t = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    n = t.size
    speed = 5.0  # m/s, fast so that a short file passes 110-160 m
    L = 10.0 + speed * t[:, None] * (1.0 + 0.01 * np.arange(m))[None, :]
    alpha = -0.02 * (L - 10.0) / 150.0 + 0.002 * np.sin(0.7 * t)[:, None]
    beta = 1e-4 * np.cos(0.3 * t)[:, None] * np.ones((1, m))
    omega = np.column_stack([np.full(n, 2e-7), np.zeros(n), np.full(n, np.radians(0.48))])
    euler = np.column_stack([np.zeros(n), np.zeros(n), omega[:, 2] * t])
    snap_t = t[:: snapshot_every or max(1, n // 5)]
    rows, tether, node, pos, tension = [], [], [], [], []
    for k, ts in enumerate(snap_t):
        i = int(round(ts / dt_s))
        for j in range(m):
            az = j * 2 * np.pi / m
            nodes = np.linspace(0.0, L[i, j], 6)
            for q, s in enumerate(nodes):
                r = 2.0 + s
                lag = alpha[i, j] * (s / max(L[i, j], 1e-9)) + 0.001 * np.sin(0.2 * s)
                rows.append(k)
                tether.append(j)
                node.append(q)
                pos.append([r * np.cos(az + lag), r * np.sin(az + lag), 0.0])
                tension.append(0.1 + 0.001 * s)
    arrays = {
        "t": t,
        "hub_euler": euler,
        "hub_omega": omega,
        "hub_mass": 400.0 - 6.16e-6 * (L - 10.0).sum(axis=1),
        "libration_in_plane": alpha,
        "libration_out_of_plane": beta,
        "remote_unit_spin_rate": omega[:, 2:3] * (1 + alpha),
        "deployed_length": L,
        "reel_rate": np.tile(speed * (1.0 + 0.01 * np.arange(m)), (n, 1)),
        "tension_hub": 0.2 + 0.001 * L,
        "tension_remote_unit": 0.1 + 0.001 * L,
        "element_count": np.floor(L / 20.0) + 1,
        "newton_iterations": 3 + (np.arange(n) % 4),
        "residual": np.full(n, 1e-12),
        "constraint_violation": np.full(n, 1e-13),
        "control_torque": np.column_stack([np.sin(t), np.cos(t), 0.1 * t]),
        "thrust": np.full((n, m), 0.005),
        "jammed": np.zeros((n, m), dtype=bool)
        if jam_at_s is None
        else np.column_stack([t >= jam_at_s] + [np.zeros(n, dtype=bool)] * (m - 1)),
        "snapshot_t": snap_t,
        "snapshot_row_index": np.asarray(rows),
        "node_tether": np.asarray(tether),
        "node_index": np.asarray(node),
        "node_position": np.asarray(pos, dtype=float),
        "node_position_body": np.asarray(pos, dtype=float),
        "node_velocity": np.zeros((len(rows), 3)),
        "node_p": np.zeros(len(rows)),
        "node_p_rate": np.zeros(len(rows)),
        "node_tension": np.asarray(tension),
        "an_extra_array": np.arange(3),
    }
    np.savez(path, **arrays)
    Path(path).with_suffix(".json").write_text(
        json.dumps(
            {
                "case": case,
                "stop_reason": "end_time",
                "stop_time_s": float(t[-1]),
                "wall_time_s": 1.0,
                "real_time_factor": float(t[-1]),
            }
        )
    )
    return Path(path)


def truncate_copy(src: Path, dst: Path, keep_fraction: float) -> Path:
    """Copy the first ``keep_fraction`` of a file's bytes (a crashed writer)."""
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[: int(len(data) * keep_fraction)])
    return Path(dst)


# Series compared between the two sources, with their tolerance. The
# recording carries float64 JointState values, so they agree to rounding;
# Euler angles go through a quaternion and back.
SERIES_ATOL = {
    "deployed_length_m": 1e-12,
    "reel_rate_mps": 1e-15,
    "element_count": 0.0,
    "libration_in_plane_rad": 1e-15,
    "libration_out_of_plane_rad": 1e-15,
    "remote_unit_spin_rate_radps": 1e-15,
    "tension_hub_n": 1e-12,
    "tension_remote_unit_n": 1e-12,
    "hub_omega_radps": 1e-15,
    "hub_euler_rad": 1e-12,
    "control_torque_body_nm": 1e-9,
    "thrust_n": 1e-15,
    "newton_iterations": 0.0,
    "residual": 1e-20,
    "constraint_violation_m": 1e-20,
}


#: Series that come from the commands (absent in a recording's first sample).
COMMAND_SERIES = ("control_torque_body_nm", "thrust_n")
#: Series a recording reads from /diagnostics
DIAGNOSTIC_SERIES = ("newton_iterations", "residual", "constraint_violation_m", "element_count")


def _common(t_a_s: np.ndarray, t_b_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the samples of two time axes with the same stamp (to 1 µs)."""
    a = np.round(np.asarray(t_a_s) * 1e6).astype(np.int64)
    b = np.round(np.asarray(t_b_s) * 1e6).astype(np.int64)
    _, i_a, i_b = np.intersect1d(a, b, return_indices=True)
    return i_a, i_b


def assert_same_series(
    rec, bat, series_atol=SERIES_ATOL, position_rtol=2e-7, command_fraction=0.99,
    diagnostics_every_sample=True,
) -> None:
    """Every series of the recording equals the batch's on common stamps.

    The recording may hold more samples (every control period) than the
    batch result (every output interval): only common stamps are compared.
    ``diagnostics_every_sample`` false: the `DIAGNOSTIC_SERIES` are compared where the
    recording has them (the live service sends /diagnostics about once a second of wall
    time, and at its start and stop).
    """
    i_rec, i_bat = _common(rec.t_s, bat.t_s)
    assert i_rec.size >= 0.9 * min(rec.sample_count, bat.sample_count) and i_rec.size >= 10
    assert rec.tether_count == bat.tether_count
    for name, atol in series_atol.items():
        a = getattr(rec, name)[i_rec]
        b = getattr(bat, name)[i_bat]
        if not np.isfinite(b).any():
            continue  # the batch result has no such array
        if name in COMMAND_SERIES:
            # no command acted before the first state (and a live recorder may
            # miss the first ones): compare the commands that were recorded
            have = np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)
            assert have.sum() >= command_fraction * (a.shape[0] - 1), (
                f"{name}: {have.sum()} of {a.shape[0]}"
            )
            a, b = a[have], b[have]
        if name in DIAGNOSTIC_SERIES and not diagnostics_every_sample:
            have = np.isfinite(a)
            assert have.sum() >= 2, f"{name}: {have.sum()} samples"
            a, b = a[have], b[have]
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=atol, err_msg=name)
    assert rec.jammed[i_rec].tolist() == bat.jammed[i_bat].tolist()
    # node snapshots at common instants: the cloud carries float32 positions
    k_rec, k_bat = _common(rec.snapshots.t_s, bat.snapshots.t_s)
    assert k_bat.size >= 1
    for kr, kb in zip(k_rec, k_bat, strict=True):
        for j in range(bat.tether_count):
            pr, tr = rec.snapshots.tether_nodes(kr, j)
            pb, tb = bat.snapshots.tether_nodes(kb, j)
            scale = max(1.0, float(np.abs(pb).max(initial=0.0)))
            np.testing.assert_allclose(pr, pb, atol=position_rtol * scale)
            np.testing.assert_allclose(tr, tb, rtol=1e-6, atol=1e-9)
