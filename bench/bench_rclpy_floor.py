"""The floor of a lockstep tick in rclpy: the service's per-tick graph with nothing else.

    python bench/bench_rclpy_floor.py [--ticks 10000] [--composed [--intra]]
                                      [--no-recorder] [--controller-clock]

Three minimal nodes with the service's per-tick topics, types, QoS, DDS profile
(loopback, SHM) and executor (EventsExecutor, spun as the nodes spin it): a "simulator"
publishes a raw odometry (732 B) then a raw /clock; a "controller" takes the odometry
raw and answers with a raw thrust (JointState) and torque (WrenchStamped) of the same
stamp; the simulator takes both raw and starts the next tick when both are in. A
"recorder" takes the four topics raw and only counts them. No physics, no encoding
beyond patching the stamp: what remains is rclpy, rmw and Fast DDS. Prints the wall time
per tick and the CPU per tick of each process (``--composed``: the three nodes in one
process, one executor; with ``--intra`` the messages between them delivered in-process
as the composed service delivers them, `esail_ros.nodes.intra`). ``--controller-clock``:
the controller also subscribes to /clock as rclpy's TimeSource does under use_sim_time
(typed, best effort, depth 1).
"""

from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NS = "/floor"


def _payloads():
    from msgs_util import names, wire

    odom = wire.odometry_cdr(0, names.FRAME_HELIOCENTRIC, names.FRAME_BODY, (1e11, 2.0, 3.0),
                             (0.0, 0.0, 0.1, 0.99), (1.0, 2.0, 3.0), (0.0, 0.0, 0.008))
    thrust = wire.joint_state_cdr(0, "", [names.tether_joint_name(j) for j in range(4)],
                                  effort=[0.005] * 4)
    torque = wire.wrench_stamped_cdr(0, names.FRAME_BODY, (0.0, 0.0, 0.0), (1e-3, 2e-3, 3e-3))
    return bytearray(odom), bytearray(thrust), bytearray(torque)


def _stamped(template: bytearray, stamp: bytes) -> bytes:
    template[4:12] = stamp
    return bytes(template)


def make_nodes(roles: list[str], ticks: int, controller_clock: bool):
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from msgs_util import names, qos, wire

    odom_t, thrust_t, torque_t = _payloads()
    nodes = {}
    if "simulator" in roles:
        class Sim(Node):
            def __init__(self):
                super().__init__("floor_simulator", namespace=NS)
                self.p_odom = self.create_publisher(Odometry, names.HUB_ODOM, qos.STATE)
                self.p_clock = self.create_publisher(Clock, names.CLOCK, qos.CLOCK)
                self.create_subscription(WrenchStamped, names.CMD_TORQUE,
                                         lambda d: self._got(0, d), qos.COMMAND, raw=True)
                self.create_subscription(JointState, names.CMD_THRUST,
                                         lambda d: self._got(1, d), qos.COMMAND, raw=True)
                self.tick = -1
                self.stamp = b""
                self.have = [False, False]
                self.done = False
                self.t0 = self.c0 = 0.0
                self.timer = self.create_timer(0.05, self._maybe_start)

            def _maybe_start(self):
                wanted = 2 if ("recorder" in roles or os.environ.get("FLOOR_RECORDER")) else 1
                if (self.p_odom.get_subscription_count() >= wanted
                        and self.p_clock.get_subscription_count() >= wanted - 1
                        + (1 if controller_clock else 0)
                        and self.count_publishers(f"{NS}/{names.CMD_TORQUE}") >= 1
                        and self.count_publishers(f"{NS}/{names.CMD_THRUST}") >= 1):
                    self.timer.cancel()
                    time.sleep(1.0)  # let every match settle
                    self._next()

            def _next(self):
                self.tick += 1
                if self.tick == 1:
                    self.t0, self.c0 = time.monotonic(), time.process_time()
                if self.tick > ticks:
                    wall, cpu = time.monotonic() - self.t0, time.process_time() - self.c0
                    print(f"floor simulator: {ticks} ticks, {1e6 * wall / ticks:.0f} us wall "
                          f"per tick, process CPU {1e6 * cpu / ticks:.0f} us per tick",
                          flush=True)
                    self.done = True
                    return
                t_ns = self.tick * 10_000_000
                self.stamp = struct.pack("<iI", *divmod(t_ns, wire.NS_PER_S))
                self.have = [False, False]
                self.p_odom.publish(_stamped(odom_t, self.stamp))
                self.p_clock.publish(wire.clock_cdr(t_ns))

            def _got(self, k, data):
                if data[4:12] == self.stamp:
                    self.have[k] = True
                    if self.have[0] and self.have[1]:
                        self._next()

        nodes["simulator"] = Sim()
    if "controller" in roles:
        class Ctl(Node):
            def __init__(self):
                super().__init__("floor_controller", namespace=NS)
                self.p_thrust = self.create_publisher(JointState, names.CMD_THRUST, qos.COMMAND)
                self.p_torque = self.create_publisher(WrenchStamped, names.CMD_TORQUE,
                                                      qos.COMMAND)
                self.create_subscription(Odometry, names.HUB_ODOM, self._on_odom, qos.STATE,
                                         raw=True)
                if controller_clock:
                    from rclpy.qos import QoSProfile, ReliabilityPolicy

                    self.create_subscription(Clock, names.CLOCK, lambda m: None, QoSProfile(
                        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
                self.n = 0
                self.c0 = 0.0

            def _on_odom(self, data):
                self.n += 1
                if self.n == 2:
                    self.c0 = time.process_time()
                stamp = data[4:12]
                self.p_thrust.publish(_stamped(thrust_t, stamp))
                self.p_torque.publish(_stamped(torque_t, stamp))
                if self.n == ticks + 1:
                    print(f"floor controller: process CPU "
                          f"{1e6 * (time.process_time() - self.c0) / ticks:.0f} us per tick",
                          flush=True)

        nodes["controller"] = Ctl()
    if "recorder" in roles:
        class Rec(Node):
            def __init__(self):
                super().__init__("floor_recorder", namespace=NS)
                self.count = 0
                self.c0 = None
                for kind, topic in ((Odometry, names.HUB_ODOM), (Clock, names.CLOCK),
                                    (JointState, names.CMD_THRUST),
                                    (WrenchStamped, names.CMD_TORQUE)):
                    self.create_subscription(kind, topic, self._on, qos.recorder_profile(topic),
                                             raw=True)

            def _on(self, data):
                self.count += 1
                if self.count == 8:  # the messages of ticks 0 and 1 are in
                    self.c0 = time.process_time()
                elif self.count == 4 * ticks + 4:  # and those of the last tick
                    print(f"floor recorder: process CPU "
                          f"{1e6 * (time.process_time() - self.c0) / (ticks - 1):.0f} us "
                          "per tick", flush=True)

        nodes["recorder"] = Rec()
    return nodes


def run_roles(roles: list[str], ticks: int, controller_clock: bool, intra: bool) -> int:
    from esail_ros.nodes import init_ros, make_executor, spin_until
    from esail_ros.nodes.intra import IntraProcess

    _, stop = init_ros([sys.argv[0]])
    nodes = make_nodes(roles, ticks, controller_clock)
    ex = make_executor("events")
    delivery = IntraProcess() if intra else None
    for n in nodes.values():
        if delivery is not None:
            delivery.adopt(n)
        ex.add_node(n)
    sim = nodes.get("simulator")
    done = (lambda: sim.done) if sim is not None else None
    if delivery is None:
        spin_until(ex, stop, done=done)
    else:
        delivery.spin(ex, stop, done=done)
    if sim is not None:
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=10000)
    ap.add_argument("--composed", action="store_true")
    ap.add_argument("--no-recorder", action="store_true")
    ap.add_argument("--controller-clock", action="store_true")
    ap.add_argument("--intra", action="store_true",
                    help="composed: in-process delivery (esail_ros.nodes.intra)")
    ap.add_argument("--role", action="append", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role:
        return run_roles(args.role, args.ticks, args.controller_clock, args.intra)
    from esail_ros.ros_tools import loopback_env
    from esail_ros.ros_tools.domain import reserve_domain_id

    env = dict(os.environ)
    loopback_env(env)
    domain = reserve_domain_id()
    env["ROS_DOMAIN_ID"] = str(domain.domain_id)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    roles = ["recorder", "controller", "simulator"]
    if args.no_recorder:
        roles.remove("recorder")
    else:
        env["FLOOR_RECORDER"] = "1"
    extra = (["--ticks", str(args.ticks)] + (["--controller-clock"] if args.controller_clock
                                             else [])
             + (["--intra"] if args.intra and args.composed else []))
    groups = [roles] if args.composed else [[r] for r in roles]
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"{'composed' if args.composed else 'separate processes'}"
          f"{', in-process delivery' if args.intra and args.composed else ''}: "
          f"{', '.join(roles)}")
    procs = []
    try:
        for group in groups:
            cmd = [sys.executable, __file__, *extra]
            for r in group:
                cmd += ["--role", r]
            procs.append(subprocess.Popen(cmd, env=env, pass_fds=(domain.fd,)))
            time.sleep(0.3)
        procs[-1].wait(timeout=600)
        time.sleep(1.5)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        domain.release()
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
