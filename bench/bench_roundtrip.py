"""The floor of a lockstep tick on this machine: a bare cross-process round trip with
the service's message types and no physics.

    python bench/bench_roundtrip.py [--ticks 3000] [--executor events|single]

Process A publishes nav_msgs/Odometry and waits for a geometry_msgs/WrenchStamped *and*
a sensor_msgs/JointState stamped with it (what the simulator does each tick); process B
answers each odometry with both (what the controller does, without the control law).
Prints the mean and percentiles of the round trip in µs. Compare with the simulator's
"lockstep wait" (bench/bench_ros.py) and the batch cost of one control period.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _executor(kind: str):
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def answerer(kind: str) -> None:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bench_answerer")
    pub_t = node.create_publisher(WrenchStamped, "/bench/torque", 10)
    pub_f = node.create_publisher(JointState, "/bench/thrust", 10)
    torque, thrust = WrenchStamped(), JointState()
    thrust.name = [f"tether_{j}" for j in range(1, 5)]
    thrust.effort = [0.005] * 4

    def on_odom(msg: Odometry) -> None:
        torque.header.stamp = thrust.header.stamp = msg.header.stamp
        pub_f.publish(thrust)
        pub_t.publish(torque)

    node.create_subscription(Odometry, "/bench/odom", on_odom, 10)
    ex = _executor(kind)
    ex.add_node(node)
    deadline = time.monotonic() + 120
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
    except Exception:  # noqa: BLE001 - terminated by the caller (rclpy shut down)
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--executor", choices=["events", "single"], default="events")
    ap.add_argument("--answerer", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.answerer:
        answerer(args.executor)
        return
    from esail_ros.ros_tools import loopback_env
    from esail_ros.ros_tools.domain import reserve_domain_id

    domain = reserve_domain_id()  # a private domain, held until this process ends
    # as esail launch runs the nodes: DDS on loopback only (the package's Fast DDS profile)
    os.environ["ROS_DOMAIN_ID"] = str(domain.domain_id)
    loopback_env(os.environ)
    env = dict(os.environ)
    child = subprocess.Popen([sys.executable, __file__, "--answerer", "--executor",
                              args.executor], env=env, pass_fds=(domain.fd,))
    try:
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState

        rclpy.init()
        node = rclpy.create_node("bench_caller")
        pub = node.create_publisher(Odometry, "/bench/odom", 10)
        got = {"t": 0, "f": 0}
        node.create_subscription(WrenchStamped, "/bench/torque",
                                 lambda m: got.__setitem__("t", m.header.stamp.nanosec), 10)
        node.create_subscription(JointState, "/bench/thrust",
                                 lambda m: got.__setitem__("f", m.header.stamp.nanosec), 10)
        ex = _executor(args.executor)
        ex.add_node(node)
        while pub.get_subscription_count() == 0 or node.count_publishers("/bench/torque") == 0:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        msg = Odometry()
        times = []
        for k in range(1, args.ticks + 1):
            msg.header.stamp.nanosec = k
            t0 = time.perf_counter()
            pub.publish(msg)
            while not (got["t"] == k and got["f"] == k):
                ex.spin_once(timeout_sec=1.0)
            times.append(time.perf_counter() - t0)
        us = 1e6 * np.array(times[100:])
        print(f"round trip ({args.executor} executor, {us.size} ticks): mean {us.mean():.0f} us, "
              f"median {np.median(us):.0f} us, p90 {np.percentile(us, 90):.0f} us, "
              f"p99 {np.percentile(us, 99):.0f} us")
    finally:
        child.terminate()
        child.wait(timeout=10)


if __name__ == "__main__":
    main()
