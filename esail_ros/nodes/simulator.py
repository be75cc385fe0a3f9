"""`esail-simulator`: the simulator node `esail_simulator`.

Owns time (publishes /clock), steps the shared `Simulation` one control period at
a time and publishes the state topics of docs/service.md. Lockstep (default): at
each control tick t_k it publishes /clock and /esail/hub/odom, waits for the torque
and thrust commands stamped t_k, then advances one period holding them, at most
``real_time_factor`` times real time (0 = as fast as it computes; `lockstep.Pacer`).
Free run (``lockstep:=false``): it advances on a wall-clock timer (paced by
``real_time_factor``; 0 = as fast as possible) with the latest commands.

Odometry and /clock go out at every control tick (they are the controller's input);
the other state topics at ``publish_rate_hz`` in simulation time, except that with
``thrust_law: feedback`` /esail/tethers/libration and /esail/tethers/reels go with the
odometry at every tick (the feedback thrust law's input, docs/model.md §17). In a full
ROS install (tf2_msgs importable) /tf goes out with each odometry, the frames of
docs/service.md stamped with its simulation time; without tf2_msgs the recorder writes
that /tf into the recording from the odometry instead (`esail_ros.nodes.recorder`).

The lockstep bookkeeping is ROS-free (`esail_ros.lockstep`): `TickCommands` matches
the commands to the tick, `SpeculativeStepper` integrates the period ahead on the
commands it predicts while they travel (``predict_commands``, off by default: the
result is the same bit for bit, and it saves wall time only where a period's physics
costs more than the fork, on a core of its own; docs/service.md). So are the run
state, the start gate and the values of /diagnostics (`esail_ros.service_core`).
`SimulatorNode` wires them to topics, timers and services.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import UInt8, UInt8MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from esail_ros import service_core as core
from esail_ros.command_check import (
    DEFAULT_MAX_THRUST_N,
    DEFAULT_MAX_TORQUE_NM,
    REFUSAL_KINDS,
    CommandGate,
    Refusal,
)
from esail_ros.control.laws import SampledPD, TetherReadings, sampled_commands
from esail_ros.lockstep import (
    CommandWatchdog,
    Pacer,
    RateSchedule,
    SpeculativeStepper,
    TickCommands,
)
from esail_ros.model.outputs import hub_quaternion_xyzw
from esail_ros.model.parameters import ParameterError
from esail_ros.service_core import OK, WARN
from esail_ros.simulation import Simulation
from msgs_util import conversions as conv
from msgs_util import names, qos, tf, wire

from . import (
    bare_name_overrides,
    case_label,
    declare_model_parameters,
    declare_node_parameters,
    log_bare_name_notes,
    params_files_from_argv,
    ros_parameters,
    run_node,
)
from .state_topics import StateTopics

#: Wall period of the watchdog (timeouts, start gate, republishing), s.
WATCHDOG_PERIOD_S = 0.05
#: While waiting for commands, the current odometry is sent again this often (wall s),
#: so that a controller that (re)joins late gets a state to answer.
REPUBLISH_PERIOD_S = 0.5
#: With wait_for_subscribers, what the start still waits for is logged this often, wall s.
SUBSCRIBER_WAIT_REPORT_S = 60.0
#: Wall period of the questions to the recorder's ~/ready while the start waits, s.
READY_ASK_PERIOD_S = 0.2
#: Longest wait for the last messages to be acknowledged at exit, s.
FLUSH_TIMEOUT_S = 3.0

NODE_PARAMETERS: dict[str, object] = {
    "publish_rate_hz": 20.0,
    "lockstep": True,
    "real_time_factor": 0.0,
    "command_timeout_s": 2.0,
    "on_command_timeout": "pause",
    "keep_alive_after_stop": False,
    "duration_s": 0.0,
    "wait_for_subscribers": False,
    "executor": "events",
    "predict_commands": False,
    "clock_rate_hz": 0.0,
    "max_torque_nm": DEFAULT_MAX_TORQUE_NM,
    "max_thrust_n": DEFAULT_MAX_THRUST_N,
    #: the controller the start gate waits for (by node name, in this namespace); "": any
    #: node publishing both commands (`esail launch --controller none|CMD`)
    "controller_node": names.CONTROLLER_NODE,
}


class SimulatorNode(Node):
    """The simulator node; all time bookkeeping in sim seconds / wall seconds.

    ``argv`` is the process's command line (its ``--params-file`` names the run).
    Raises `ParameterError` on a bad parameter.
    """

    def __init__(self, argv: Sequence[str], overrides: dict[str, object] | None = None) -> None:
        bare, notes = bare_name_overrides(argv, names.SIMULATOR_NODE, names.DEFAULT_NAMESPACE)
        # ``overrides``: values the process sets over the parameter files (composed mode)
        super().__init__(names.SIMULATOR_NODE, namespace=names.DEFAULT_NAMESPACE,
                         parameter_overrides=ros_parameters({**bare, **(overrides or {})}))
        log_bare_name_notes(self, notes)
        self._ignore_use_sim_time()
        self._values = declare_node_parameters(self, NODE_PARAMETERS)
        g = self._param
        self.publish_rate_hz = float(g("publish_rate_hz"))
        self.lockstep = bool(g("lockstep"))
        self.real_time_factor = float(g("real_time_factor"))
        self.command_timeout_s = float(g("command_timeout_s"))
        self.on_timeout = str(g("on_command_timeout"))
        self.keep_alive = bool(g("keep_alive_after_stop"))
        self.duration_s = float(g("duration_s"))
        self.wait_for_subscribers = bool(g("wait_for_subscribers"))
        self.predict_commands = bool(g("predict_commands"))
        self.clock_rate_hz = float(g("clock_rate_hz"))
        self.max_torque_nm = float(g("max_torque_nm"))
        self.max_thrust_n = float(g("max_thrust_n"))
        self.controller_node = str(g("controller_node"))
        self.created_wall = time.monotonic()
        self._check_node_parameters()
        # the model: every field a declared, read-only parameter (docs/service.md)
        self.params = declare_model_parameters(self, argv)
        files = params_files_from_argv(argv)
        self.params_path = files[-1] if files else None
        self.case = case_label(self.params_path, self.params.case)
        # compile / load the numba kernels now, not inside the first lockstep tick (nor
        # the first /diagnostics or state topics of the run)
        warm = Simulation(self.params, control="external")
        warm.advance()
        warm.snapshot()
        warm.tether_outputs()
        self.sim = Simulation(self.params, control="external")
        self.m = int(self.params.tether_count)
        self.tc_s = float(self.sim.control_period_s)
        self._law = SampledPD(self.params)
        #: feedback thrust law: libration and reels are tick topics, sent with the odometry
        self.feedback_thrust = self.params.thrust_law == "feedback"
        self._tethers_sent: TetherReadings | None = None
        self.gate = CommandGate(
            [names.tether_joint_name(j) for j in range(self.m)], names.FRAME_BODY,
            self.max_torque_nm, self.max_thrust_n, lockstep=self.lockstep)
        self.stepper = SpeculativeStepper(
            self.sim, self._predict_commands if self.lockstep and self.predict_commands
            else None)

        self.pub = {
            names.CLOCK: self.create_publisher(Clock, names.CLOCK, qos.CLOCK),
            names.HUB_ODOM: self.create_publisher(Odometry, names.HUB_ODOM, qos.STATE),
            names.TETHER_POINTS: self.create_publisher(
                PointCloud2, names.TETHER_POINTS, qos.STATE),
            names.TETHER_REELS: self.create_publisher(
                JointState, names.TETHER_REELS, qos.STATE),
            names.TETHER_LIBRATION: self.create_publisher(
                JointState, names.TETHER_LIBRATION, qos.STATE),
            names.REMOTE_UNITS: self.create_publisher(
                JointState, names.REMOTE_UNITS, qos.STATE),
            names.MARKERS: self.create_publisher(MarkerArray, names.MARKERS, qos.STATE),
            names.DIAGNOSTICS: self.create_publisher(
                DiagnosticArray, names.DIAGNOSTICS, qos.STATE),
            names.FAULT_STATUS: self.create_publisher(
                UInt8MultiArray, names.FAULT_STATUS, qos.FAULT_STATUS),
        }
        #: type of every published topic (the start gate's view of the graph)
        self.topic_types = dict(names.TOPIC_TYPES)
        tf_class = conv.tf_message_class()
        if tf_class is not None:  # a full ROS install: live /tf (the recorder waits for it)
            self.pub[tf.TF_TOPIC] = self.create_publisher(
                tf_class, tf.TF_TOPIC, qos.profile_for(tf.TF_TOPIC))
            self.topic_types[tf.TF_TOPIC] = tf.TF_MESSAGE_TYPE
        # commands taken serialized and read by msgs_util.wire (every tick, on the
        # lockstep's round trip), rclpy's deserialization for what is not plain CDR
        self.create_subscription(WrenchStamped, names.CMD_TORQUE, self._on_torque,
                                 qos.COMMAND, raw=True)
        self.create_subscription(JointState, names.CMD_THRUST, self._on_thrust,
                                 qos.COMMAND, raw=True)
        self.create_subscription(UInt8, names.FAULT_JAM, self._on_jam, qos.FAULT_JAM)
        self.create_service(SetBool, names.SRV_PAUSE, self._srv_pause)
        self.create_service(Trigger, names.SRV_STEP, self._srv_step)
        self.create_service(Trigger, names.SRV_RESET, self._srv_reset)
        self._ready_client = self.create_client(SetBool, names.RECORDER_READY_SERVICE)
        self._ready_call = None
        self._ready_asked_wall = 0.0
        self.start_gate = core.StartGate(self.created_wall, SUBSCRIBER_WAIT_REPORT_S)
        #: hardware_id of this node's diagnostic statuses: its namespace, which tells
        #: services sharing /diagnostics apart ('esail' by default)
        self.hardware_id = names.hardware_id(self.get_namespace())
        # every timer of this node counts wall time: it is the source of /clock, and its
        # watchdog and start gate must run before the first /clock (a ROS-time timer under
        # use_sim_time would never fire)
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCHDOG_PERIOD_S, self._watchdog, clock=wall)
        pace = self.real_time_factor if self.real_time_factor > 0 else 0.0
        self._ticker = self.create_timer(max(1e-4, self.tc_s / pace) if pace else 1e-4,
                                         self._on_ticker, clock=wall)
        self._ticker.cancel()
        self._hold_ticker = self.create_timer(
            self.tc_s / (pace if pace else 1.0), self._on_ticker, clock=wall)
        self._hold_ticker.cancel()
        # lockstep paced by real_time_factor: a one-shot wait for a tick that is early
        self._pace_timer = self.create_timer(1.0, self._on_pace_timer, clock=wall)
        self._pace_timer.cancel()
        #: the values of the odometry last sent (its prediction and its /tf read them)
        self._odom = wire.OdometryFields(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0),
                                         (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        #: the CDR of the state topics (`state_topics`), its node layout kept
        self.state_topics = StateTopics(self.params.hub_radius_m, self.params.hub_height_m)
        self.run = core.RunState()
        self._reset_run_state()
        self.done = False
        self.start_wall = time.monotonic()
        self.get_logger().info(
            f"{self.case}: {self.m} tethers, control period {self.tc_s} s, "
            f"{'lockstep' if self.lockstep else 'free run'}, publishing at "
            f"{self.publish_rate_hz} Hz sim time")

    # ------------------------------------------------------------ setup
    def _ignore_use_sim_time(self) -> None:
        """use_sim_time (typically from a file's '/**' meant for the other nodes) is
        turned off here, with a note: this node publishes /clock, and its own clock
        following /clock would wait for itself."""
        if self.get_parameter("use_sim_time").value:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
            self.get_logger().info(
                "use_sim_time ignored: esail_simulator is the source of /clock and keeps "
                "the system clock (its messages are stamped with the simulation time)")

    def _param(self, name: str):
        return self._values[name]

    def _check_node_parameters(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ParameterError(
                f"parameter '{name}' = {self._param(name)!r} of {names.SIMULATOR_NODE}: {why}")

        if not self.publish_rate_hz > 0:
            bad("publish_rate_hz", "must be > 0")
        if not self.command_timeout_s > 0:
            bad("command_timeout_s", "must be > 0")
        if self.on_timeout not in ("hold", "pause"):
            bad("on_command_timeout", "must be 'hold' or 'pause'")
        if self.real_time_factor < 0:
            bad("real_time_factor", "must be >= 0 (0 = as fast as possible)")
        if self.clock_rate_hz < 0:
            bad("clock_rate_hz", "must be >= 0 (0 = at every control tick)")
        if self.duration_s < 0:
            bad("duration_s", "must be >= 0 (0 = the case's end time)")
        for name in ("max_torque_nm", "max_thrust_n"):
            if not 0 < float(self._param(name)) < float("inf"):
                bad(name, "must be finite and > 0")

    def _reset_run_state(self) -> None:
        self.commands = TickCommands()
        self.pacer = Pacer(self.real_time_factor if self.lockstep else 0.0, self.tc_s)
        self.step_pending = False  # ~/step asked while the tick's commands travel
        self.watch = CommandWatchdog(self.command_timeout_s, self.lockstep, time.monotonic())
        self.last_odom_wall = 0.0
        self.run.reset()
        self.rate_topics_due = RateSchedule(self.publish_rate_hz, self.tc_s, self.sim.t_s)
        self.rate_topics_stamp_ns = -1  # stamp of the rate topics last published
        self.clock_due = RateSchedule(self.clock_rate_hz, self.tc_s, self.sim.t_s)
        self.counts = core.StepCounts()
        self.rtf = core.RealTimeFactor(time.monotonic(), float(self.sim.t_s))
        self.events: list[core.Status] = []
        #: refusals counted when the state of this tick went out (a stall on them)
        self.refused_at_tick = self.gate.refused_total
        self.diag_due = core.DiagnosticsSchedule(names.DIAGNOSTICS_PERIOD_S)

    # ------------------------------------------------------------ publishing
    @property
    def t_ns(self) -> int:
        return conv.ns_from_s(self.sim.t_s)

    def _publish_odom(self) -> None:
        """The odometry (frame heliocentric, child esail_body; twist in the body frame),
        published serialized from one precomputed layout (`msgs_util.wire.odometry_cdr`:
        what rclpy would serialize, without a typed fill and conversion every tick)."""
        st = self.sim.state
        hub = st.hub.tolist()  # Python floats, the same values
        quat = tuple(hub_quaternion_xyzw(st).tolist())
        self._odom = odom = wire.OdometryFields(
            self.t_ns, tuple(hub[0:3]), quat, wire.velocity_in_body(quat, hub[3:6]),
            tuple(hub[9:12]))
        # odometry first: the controller answers it while /clock goes out
        self.pub[names.HUB_ODOM].publish(wire.odometry_cdr(
            odom.stamp_ns, names.FRAME_HELIOCENTRIC, names.FRAME_BODY, *odom[1:]))
        if self.feedback_thrust:
            self._publish_tether_readings()
        self.last_odom_wall = time.monotonic()

    def _publish_tether_readings(self) -> None:
        """/esail/tethers/reels and /esail/tethers/libration of this tick (feedback
        thrust law), keeping what was sent for the prediction."""
        out = self.sim.tether_outputs()
        t_ns, st = self.t_ns, self.sim.state
        self.pub[names.TETHER_REELS].publish(self.state_topics.reels(t_ns, st, out))
        self.pub[names.TETHER_LIBRATION].publish(self.state_topics.libration(t_ns, out))
        self._tethers_sent = TetherReadings(
            out.libration_in_plane_rad, out.libration_in_plane_rate_rad_s,
            out.deployed_length_m, -st.pdot)  # the reel rate, as Snapshot.reel_rate_mps

    def _publish_tf(self) -> None:
        """/tf of the odometry just sent (same stamp, same pose), if published live: the
        CDR of `msgs_util.tf`, the one the recorder synthesises without tf2_msgs."""
        odom = self._odom
        self.pub[tf.TF_TOPIC].publish(tf.odometry_tf_cdr(odom.stamp_ns, odom.position_m,
                                                         odom.quaternion_xyzw))

    def _publish_clock(self) -> None:
        self.pub[names.CLOCK].publish(wire.clock_cdr(self.t_ns))

    def _predict_commands(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller answers to the odometry just sent (same laws, same
        messages, the jam status it was sent)."""
        odom = self._odom  # the float64s the controller reads (wire.odometry_from_cdr)
        return sampled_commands(self._law, self.params, odom.stamp_ns / wire.NS_PER_S,
                                np.array(odom.quaternion_xyzw), np.array(odom.omega_radps),
                                np.array(odom.position_m), self.sim.jammed,
                                self._tethers_sent)

    def _publish_tick(self, force_all: bool = False, clock_sent: bool = False) -> None:
        """State of tick t_k: odometry always, the rest when due (or forced); /clock
        unless ``clock_sent`` (a reset sends it first)."""
        self._publish_odom()
        self.commands.new_tick(self.t_ns)
        self.refused_at_tick = self.gate.refused_total
        self.watch.state_sent(time.monotonic())
        if self.lockstep and self.run.stop_reason is None and not self.watch.timed_out:
            self.stepper.start_ahead()  # integrates while the commands travel
        if self.clock_due.due(self.sim.t_s, force_all) and not clock_sent:
            self._publish_clock()  # after the odometry: off the round trip's path
        if tf.TF_TOPIC in self.pub:
            self._publish_tf()
        # while paused a tick is a requested ~/step: a viewer shows every stepped state
        if self.rate_topics_due.due(self.sim.t_s, force_all or self.run.paused):
            self._publish_rate_topics()
        if force_all:
            self._publish_diagnostics()  # a start, a reset, a stop
        else:
            self._maybe_publish_diagnostics()

    def _publish_rate_topics(self) -> None:
        """The state topics at publish_rate_hz, as CDR from the state arrays and
        `Simulation.tether_outputs` (`StateTopics`: the messages conversions builds from a
        snapshot, without the snapshot and the typed messages)."""
        st, t_ns = self.sim.state, self.t_ns
        self.rate_topics_stamp_ns = t_ns
        out = self.sim.tether_outputs()
        cloud, markers = self.state_topics.cloud_and_markers(t_ns, st, out, self.sim.jammed)
        self.pub[names.TETHER_POINTS].publish(cloud)
        if not self.feedback_thrust:  # else sent with the odometry, every tick
            self.pub[names.TETHER_REELS].publish(self.state_topics.reels(t_ns, st, out))
            self.pub[names.TETHER_LIBRATION].publish(self.state_topics.libration(t_ns, out))
        self.pub[names.REMOTE_UNITS].publish(self.state_topics.remote_units(t_ns, out))
        self.pub[names.MARKERS].publish(markers)

    def _run_state(self) -> str:
        return self.run.label(lockstep=self.lockstep, timed_out=self.watch.timed_out,
                              on_timeout=self.on_timeout,
                              commands_seen=self.watch.commands_seen)

    def _diag_key(self) -> tuple:
        """What a change of publishes /diagnostics at once: the run state, the commands'
        trouble (timeout, a stall on refusals), the jams."""
        return (self._run_state(), self.run.stop_reason, self.watch.timed_out,
                bool(self._refusal_stall()), self.sim.jammed.tobytes())

    def _maybe_publish_diagnostics(self) -> None:
        """/diagnostics if the state changed or a period (wall) went by."""
        key = self._diag_key()
        if self.diag_due.due(time.monotonic(), key):
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """One status per task: stepping, commands, fault (events folded in)."""
        s = self.sim.snapshot()
        now = time.monotonic()
        reason = self.run.stop_reason
        state = self._run_state()
        values = core.run_values(
            case=getattr(self.params, "case", ""), snapshot=s, run_state=state,
            stop_reason=reason, lockstep=self.lockstep,
            real_time_factor=self.rtf.update(now, s.t_s), counts=self.counts,
            ahead_adopted=self.stepper.hits, ahead_redone=self.stepper.misses,
            ahead_errors=self.stepper.worker_errors)
        statuses = [(names.DIAG_RUN, core.stop_level(reason), core.run_message(state, reason),
                     values)]
        level, message, cmd_values = core.command_status(
            timed_out=self.watch.timed_out, on_timeout=self.on_timeout,
            timeout_s=self.command_timeout_s,
            last_command_age_s=self.watch.last_command_age_s(now),
            stall=self._refusal_stall(), gate=self.gate, refusal_kinds=REFUSAL_KINDS,
            max_torque_nm=self.max_torque_nm, max_thrust_n=self.max_thrust_n)
        if self._commands_late():
            # while commands are late, the status says what in the graph may be the cause
            problems = self._wiring_problems()
            if problems:
                cmd_values["wiring"] = "; ".join(problems)
                message = f"{message}; {cmd_values['wiring']}"
                level = max(level, WARN)
        statuses.append((names.DIAG_COMMANDS, level, message, cmd_values))
        statuses.append((names.DIAG_FAULT, *core.fault_status(s.jammed, s.t_s)))
        statuses = core.with_events(statuses, self.events)
        self.events = []
        self.pub[names.DIAGNOSTICS].publish(conv.diagnostic_array(s.t_s, [
            conv.diagnostic_status(*st, hardware_id=self.hardware_id) for st in statuses]))
        self.diag_due.sent(now, self._diag_key())

    def _commands_late(self) -> bool:
        """Lockstep, running, and commands late past the timeout (none yet, or stopped)."""
        w = self.watch
        return (self.lockstep and self.run.started and self.run.stop_reason is None
                and (w.timed_out or (w.no_controller_reported and not w.commands_seen)))

    def _stall_suffix(self) -> str:
        stall = self._refusal_stall()
        return f" ({stall})" if stall else ""

    def _refusal_stall(self) -> str:
        if self.gate.refused_total == self.refused_at_tick:
            return ""  # nothing refused since this tick's state went out (every tick)
        return core.refusal_stall(
            lockstep=self.lockstep,
            running=self.run.started and self.run.stop_reason is None,
            complete=self.commands.complete,
            refused_since_tick=self.gate.refused_total - self.refused_at_tick,
            last_refusal=self.gate.last_refusal, t_s=self.sim.t_s)

    def _event(self, name: str, level: int, message: str, **values) -> None:
        """Report an event on /diagnostics now (and log it)."""
        log = self.get_logger()  # one call site per severity (rclpy requires it)
        if level == OK:
            log.info(message)
        elif level == WARN:
            log.warning(message)
        else:
            log.error(message)
        self.events.append((name, level, message, values))
        self._publish_diagnostics()

    def _publish_fault_status(self) -> None:
        self.pub[names.FAULT_STATUS].publish(conv.fault_status(self.sim.jammed))

    # ------------------------------------------------------------ stepping
    def _start(self) -> None:
        self.run.started = True
        self.start_wall = time.monotonic()
        self._publish_fault_status()
        self._publish_tick(force_all=True)
        if not self.lockstep:
            self._ticker.reset()

    def _tick(self, torque: np.ndarray, thrust: np.ndarray | None) -> None:
        """Advance one control period holding (torque, thrust), then publish."""
        self.counts.wait_total_s += time.monotonic() - self.watch.state_sent_s
        jammed_before = self.sim.jammed.copy()  # jam() changes it in place
        errors = self.stepper.worker_errors
        self.stepper.advance(torque, thrust)
        if self.stepper.worker_errors > errors:
            self._event(names.DIAG_RUN, WARN,
                        f"integrating ahead failed at t = {self.sim.t_s:.6g} s "
                        f"({self.stepper.last_worker_error}); the period was integrated "
                        "again in the main thread")
        self.counts.ticks += 1
        for j in core.newly_jammed(jammed_before, self.sim.jammed):
            # a jam of the case's schedule: tell the controller before the next state
            self._publish_fault_status()
            self._event(names.DIAG_FAULT, WARN,
                        f"tether {j + 1} jammed (scheduled) at t = {self.sim.t_s:.6g} s",
                        tether=j + 1, accepted=True, t_s=self.sim.t_s)
        if self.sim.finished:
            self.run.stop_reason = self.sim.stop_reason
        elif self.duration_s > 0 and self.sim.t_s >= self.duration_s - 0.5 * self.tc_s:
            self.run.stop_reason = "end_time"
        if self.run.stop_reason is not None:
            self._stop()
        else:
            self._publish_tick()

    def _stop(self) -> None:
        self._ticker.cancel()
        self._hold_ticker.cancel()
        self.stepper.discard()
        self._publish_tick(force_all=True)
        self._publish_fault_status()
        wall_s = time.monotonic() - self.start_wall
        wait_us = 1e6 * self.counts.wait_total_s / max(1, self.counts.ticks)
        self.get_logger().info(
            f"stopped at t = {self.sim.t_s:.6g} s: {self.run.stop_reason} after "
            f"{wall_s:.3f} s wall, {self.counts.ticks} ticks, lockstep wait "
            f"{wait_us:.1f} us/tick, "
            f"periods integrated ahead: {self.stepper.hits} adopted, "
            f"{self.stepper.misses} redone"
            + ("" if not self.keep_alive else " (kept alive: keep_alive_after_stop)"))
        if not self.keep_alive:
            self.done = True

    def _can_run(self) -> bool:
        return self.run.can_run

    def _maybe_advance(self) -> None:
        """Lockstep: advance once both commands of this tick are in (and not paused,
        unless a ~/step waits for them)."""
        if not (self.lockstep and self.run.started and self.run.stop_reason is None
                and self.commands.complete):
            return
        if self.run.paused and not self.step_pending:
            return
        if self.pacer.real_time_factor > 0 and not self.step_pending:  # a ~/step: at once
            wait = self.pacer.wait_s(time.monotonic(), float(self.sim.t_s))
            if wait > 0.0:
                self._pace_timer.timer_period_ns = max(1, int(wait * 1e9))
                self._pace_timer.reset()
                return
        self.step_pending = False
        if self.watch.timed_out:
            self._resume_after_timeout()
        self._tick(*self.commands.take())

    def _on_pace_timer(self) -> None:
        """The paced lockstep tick is due (`lockstep.Pacer`)."""
        self._pace_timer.cancel()
        self._maybe_advance()

    def _resume_after_timeout(self) -> None:
        self.watch.resumed()
        self._hold_ticker.cancel()
        self._event(names.DIAG_COMMANDS, OK,
                    f"commands are back at t = {self.sim.t_s:.6g} s: resuming")

    def _on_ticker(self) -> None:
        """Free run, or holding after a command timeout: advance with the latest commands."""
        if not self._can_run():
            return
        if not self.lockstep and self.watch.timed_out and self.on_timeout == "pause":
            return
        self._tick(*self.commands.latest())

    # ------------------------------------------------------------ callbacks
    def _command_arrived(self) -> None:
        self.watch.command_received(time.monotonic())
        if not self.lockstep and self.watch.timed_out:
            self._resume_after_timeout()

    def _on_torque(self, data: bytes) -> None:
        cmd = wire.wrench_stamped_from_cdr(data)
        if cmd is None:
            msg = deserialize_message(data, WrenchStamped)
            t = msg.wrench.torque
            cmd = (conv.stamp_ns(msg.header.stamp), msg.header.frame_id, (), (t.x, t.y, t.z))
        stamp_ns, frame_id, _force, torque = cmd
        self._on_command("torque", stamp_ns, self.gate.check_torque(
            stamp_ns, frame_id, torque, self.commands.tick_ns))

    def _on_thrust(self, data: bytes) -> None:
        cmd = wire.joint_state_from_cdr(data)
        if cmd is None:
            msg = deserialize_message(data, JointState)
            cmd = (conv.stamp_ns(msg.header.stamp), "", list(msg.name), (), (), msg.effort)
        stamp_ns, _frame, joint_names, _position, _velocity, effort = cmd
        self._on_command("thrust", stamp_ns, self.gate.check_thrust(
            stamp_ns, joint_names, effort, self.commands.tick_ns))

    def _on_command(self, kind: str, stamp_ns: int, value) -> None:
        """A command checked by the gate: a refused one never reaches the simulation;
        the first of each kind of refusal is logged and reported, all are counted."""
        if isinstance(value, Refusal):
            self._refused(kind, value)
            return
        self.commands.offer(kind, stamp_ns, value)
        self._command_arrived()
        self._maybe_advance()

    def _refused(self, kind: str, refusal: Refusal) -> None:
        topic = names.CMD_TORQUE if kind == "torque" else names.CMD_THRUST
        if self.gate.first_of_kind(refusal):
            # a late copy of an answer to a re-sent state is stamped in the past too:
            # expected after a re-send or a hold, so not a warning
            level = OK if refusal.kind == "stamp_past" else WARN
            self._event(names.DIAG_COMMANDS, level,
                        f"{topic} refused ({refusal.kind}): {refusal.reason}; further "
                        f"{refusal.kind} refusals are counted on {names.DIAGNOSTICS}",
                        refusal=refusal.kind, topic=topic, t_s=self.sim.t_s)

    def _on_jam(self, msg) -> None:
        j = int(msg.data)
        if not 1 <= j <= self.m:
            self._event(names.DIAG_FAULT, WARN,
                        f"jam of tether {j} refused: the case has tethers 1..{self.m}; "
                        "ignored", tether=j, accepted=False, t_s=self.sim.t_s)
            return
        try:
            if not self.sim.jammed[j - 1]:
                self.stepper.invalidate()  # the period integrated ahead had no jam
            self.sim.jam(j - 1)
        except ValueError as exc:
            self._event(names.DIAG_FAULT, WARN, f"jam of tether {j} refused: {exc}",
                        tether=j, accepted=False, t_s=self.sim.t_s)
            return
        self._publish_fault_status()
        self._event(names.DIAG_FAULT, OK, f"tether {j} jammed at t = {self.sim.t_s:.6g} s",
                    tether=j, accepted=True, t_s=self.sim.t_s)

    def _subscribers_ready(self) -> bool:
        """The start gate of wait_for_subscribers: nothing of the run can be missed
        by the recorder, and in lockstep the controller is there."""
        if self._missing_subscribers():
            return False
        return self._recorder_ready()

    def _graph(self) -> dict[str, core.TopicGraph]:
        """This node's view of the service's topics, for the start gate."""
        def endpoint(info, offered=None) -> core.Endpoint:
            return core.Endpoint(info.node_name, info.node_namespace, info.topic_type,
                                 offered is None or qos.accepts(info.qos_profile, offered))

        graph = {}
        for topic, pub in self.pub.items():
            offered = [qos.profile_for(topic)]
            graph[topic] = core.TopicGraph(
                subscribers=[endpoint(i, offered)
                             for i in self.get_subscriptions_info_by_topic(topic)],
                matched=pub.get_subscription_count())
        for topic in names.CONTROLLER_TOPICS:
            graph[topic] = core.TopicGraph(
                subscribers=[endpoint(i) for i in self.get_subscriptions_info_by_topic(topic)],
                publishers=[endpoint(i) for i in self.get_publishers_info_by_topic(topic)])
        return graph

    def _missing_subscribers(self) -> list[str]:
        """What the start still waits for, as seen in this node's graph
        (`service_core.missing_for_start`)."""
        return core.missing_for_start(
            self._graph(), published=tuple(self.pub), commands=names.CONTROLLER_TOPICS,
            topic_types=self.topic_types, controller_inputs=(names.HUB_ODOM,
                                                              names.FAULT_STATUS),
            lockstep=self.lockstep, recorder=names.RECORDER_NODE,
            controller=self.controller_node, namespace=self.get_namespace())

    def _wiring_problems(self) -> list[str]:
        """Why the commands may not arrive, from the whole graph (a QoS, a name, a
        namespace that does not fit; `service_core.command_wiring_problems`)."""
        wanted = qos.COMMAND
        kinds = {names.TOPIC_TYPES[t] for t in (names.HUB_ODOM,) + names.CONTROLLER_TOPICS}
        commands = {self.resolve_topic_name(t): (t, names.TOPIC_TYPES[t])
                    for t in names.CONTROLLER_TOPICS}
        topics = []
        for name, types in self.get_topic_names_and_types():
            if not kinds.intersection(types):
                continue
            pubs = self.get_publishers_info_by_topic(name)
            topics.append(core.GraphTopic(
                name,
                publishers=[core.Endpoint(i.node_name, i.node_namespace, i.topic_type,
                                          qos.accepts(wanted, [i.qos_profile])) for i in pubs],
                subscribers=[core.Endpoint(i.node_name, i.node_namespace, i.topic_type)
                             for i in self.get_subscriptions_info_by_topic(name)],
                publisher_qos=[_qos_words(i.qos_profile) for i in pubs]))
        ns = self.get_namespace().rstrip("/")
        return core.command_wiring_problems(
            topics, commands=commands,
            state=(self.resolve_topic_name(names.HUB_ODOM), names.HUB_ODOM,
                   names.TOPIC_TYPES[names.HUB_ODOM]),
            wanted_qos=_qos_words(wanted),
            ignore_nodes=[f"{ns}/{names.RECORDER_NODE}", self.get_fully_qualified_name()])

    def _wiring_suffix(self) -> str:
        problems = self._wiring_problems()
        return ("; " + "; ".join(problems)) if problems else ""

    def _recorder_ready(self) -> bool:
        """Ask the recorder (~/ready, asynchronously) whether its subscriptions
        matched every publisher, the controller's included in lockstep: only it
        knows. True once it said so."""
        call = self._ready_call
        if call is not None and call.done():
            self._ready_call = None
            answer = call.result()
            if answer is not None and answer.success:
                # its publishers all matched, but are ours among them? (a stranger on the
                # commands can be all it has discovered yet)
                unseen = core.commanders_unseen_by_recorder(
                    self._graph(), commands=names.CONTROLLER_TOPICS, answer=answer.message,
                    recorder=names.RECORDER_NODE, controller=self.controller_node,
                    namespace=self.get_namespace()) if self.lockstep else []
                if not unseen:
                    return True
                self.start_gate.recorder_says = "; ".join(unseen)
            else:
                self.start_gate.recorder_says = (answer.message if answer is not None
                                                 else "no answer")
        now = time.monotonic()
        if (self._ready_call is None and now - self._ready_asked_wall > READY_ASK_PERIOD_S
                and self._ready_client.service_is_ready()):
            self._ready_asked_wall = now
            self._ready_call = self._ready_client.call_async(
                SetBool.Request(data=self.lockstep))
        return False

    def _watchdog(self) -> None:
        now = time.monotonic()
        self._maybe_publish_diagnostics()  # about 1 Hz of wall time, starting or not
        if not self.run.started:
            if not self.wait_for_subscribers or self._subscribers_ready():
                self._start()
            elif self.start_gate.report_due(now):
                # never start with a recording that would miss messages: keep waiting
                self.get_logger().warning(
                    self.start_gate.report(now, self._missing_subscribers()))
            return
        if self.run.stop_reason is not None:
            return
        # a (re)joining controller gets a state to answer (also for a held ~/step)
        awaiting = (self.lockstep and not self.commands.complete
                    and (not self.run.paused or self.step_pending)
                    and (not self.watch.timed_out or self.on_timeout == "pause"))
        if awaiting and now - self.last_odom_wall > REPUBLISH_PERIOD_S:
            self._publish_odom()
        if not self._can_run():
            return
        late = self.watch.check(now)
        if late is None:
            return
        kind, waited = late
        if kind == "no_controller":
            # lockstep keeps waiting for a first controller; nothing is held
            self._event(names.DIAG_COMMANDS, WARN,
                        f"no command received {waited:.2f} s after the first state "
                        f"(command_timeout_s = {self.command_timeout_s}): waiting for "
                        "a controller" + self._stall_suffix() + self._wiring_suffix())
            return
        self.stepper.discard()  # its commands will not come
        action = ("holding the last commands" if self.on_timeout == "hold"
                  else "paused until commands return")
        self._event(names.DIAG_COMMANDS, WARN,
                    f"no commands for {waited:.2f} s at t = {self.sim.t_s:.6g} s "
                    f"(command_timeout_s = {self.command_timeout_s}): {action}"
                    + self._stall_suffix() + self._wiring_suffix())
        if self.lockstep and self.on_timeout == "hold":
            self._hold_ticker.reset()

    # ------------------------------------------------------------ services
    def _srv_pause(self, request, response):
        self.run.paused = bool(request.data)
        self.step_pending = False  # a step belongs to the pause it was asked in
        self.watch.rearm(time.monotonic())  # no timeout for the time paused
        response.success = True
        response.message = f"{'paused' if self.run.paused else 'running'} at t = {self.sim.t_s} s"
        if (self.run.paused and self.run.started and self.run.stop_reason is None
                and self.rate_topics_stamp_ns != self.t_ns):
            self._publish_rate_topics()  # a viewer shows the state the run stopped at
        self._publish_diagnostics()
        if not self.run.paused:
            self._maybe_advance()
        return response

    def _srv_step(self, request, response):
        if not self.run.paused or self.run.stop_reason is not None or not self.run.started:
            response.success = False
            response.message = ("step needs a paused, running simulation (call ~/pause "
                                "true first)")
            return response
        if self.step_pending:
            response.success = False
            response.message = (f"a step from t = {self.sim.t_s} s is already waiting "
                                "for its commands")
            return response
        if self.watch.timed_out and self.lockstep and self.commands.complete:
            self._resume_after_timeout()
        if not self.lockstep:
            self._tick(*self.commands.latest())
        elif self.commands.complete:
            self._tick(*self.commands.take())
        else:
            # never step on the last tick's commands: step when this tick's arrive
            t_from = self.sim.t_s
            self.step_pending = True
            response.success = True
            response.message = (f"stepping from t = {t_from} s when its commands "
                                "arrive")
            return response
        response.success = True
        response.message = f"stepped to t = {self.sim.t_s} s"
        return response

    def _srv_reset(self, request, response):
        self._hold_ticker.cancel()
        self._pace_timer.cancel()
        self.stepper.discard()
        self.stepper.reset_counters()
        self.gate.reset_counts()
        self.sim.reset()
        paused = self.run.paused
        self._reset_run_state()
        self.run.paused = paused
        self.done = False
        # /clock first: the recorder starts a new file at the first /clock that goes back
        # in time, and the state of the new run should land in it
        self._publish_clock()
        self._publish_fault_status()
        self._publish_tick(force_all=True, clock_sent=True)
        if not self.lockstep:
            self._ticker.reset()
        response.success = True
        response.message = f"reset to t = {self.sim.t_s} s"
        return response

    def interrupted(self) -> None:
        """A signal stopped the process: report it as the stop reason (unless the run
        had already stopped)."""
        if self.run.stop_reason is None:
            self.get_logger().info(f"interrupted at t = {self.sim.t_s:.6g} s")
            self.run.stop_reason = "interrupted"
            self._publish_diagnostics()

    def flush(self, timeout_s: float = FLUSH_TIMEOUT_S) -> None:
        """Wait (bounded) until subscribers acknowledged what was published."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s
        for p in self.pub.values():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                p.wait_for_all_acked(Duration(seconds=left))
            except Exception:  # noqa: BLE001 - best effort at exit
                pass



def _qos_words(profile) -> str:
    """'reliable, volatile' of a QoS profile (for the messages)."""
    return f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}"


def make_node(argv: Sequence[str], overrides: dict[str, object] | None = None
              ) -> SimulatorNode:
    """Build the simulator node (rclpy must be initialised). Raises ParameterError.
    ``overrides``: parameter values set over the files' (`SimulatorNode`)."""
    return SimulatorNode(argv, overrides)


def _after_stop(node: SimulatorNode, stop) -> int:
    node.stepper.close()
    if stop.requested:
        node.interrupted()
    node.flush()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `esail-simulator` (exit 0 after a stop, 2 on a bad parameter)."""
    return run_node("esail-simulator", argv, make_node, (ParameterError,),
                    done=lambda node: node.done, on_stopped=_after_stop,
                    on_exit=lambda node: node.stepper.close())


if __name__ == "__main__":
    sys.exit(main())
