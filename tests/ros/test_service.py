"""The service end to end: simulator, controller and recorder as processes over DDS.

Each test runs on this test process's private domain, starts real node processes
and always stops them. These tests need the physics core (esail_ros.simulation).
"""

from __future__ import annotations

import functools
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from msgs_util import conversions as conv
from msgs_util import names, qos, tf

from .conftest import needs_core, rel, ros_env, short_params

pytestmark = needs_core

TC_S = 0.01


class Watch:
    """The test's subscriptions to the simulator's outputs."""

    def __init__(self, peer) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import UInt8MultiArray

        self.peer = peer
        self.reels: list = []
        self.thrust: list = []
        self.diag: list = []
        self.status: list = []
        n = peer.node
        n.create_subscription(JointState, names.TETHER_REELS, self.reels.append, qos.STATE)
        n.create_subscription(JointState, names.CMD_THRUST, self.thrust.append, qos.COMMAND)
        n.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                              lambda m: self.diag.append(conv.diagnostic_values(m)), qos.STATE)
        n.create_subscription(UInt8MultiArray, names.FAULT_STATUS,
                              lambda m: self.status.append(list(m.data)), qos.FAULT_STATUS)

    @property
    def t_s(self) -> float:
        return conv.stamp_s(self.reels[-1].header.stamp) if self.reels else -1.0

    def wait_t(self, t_s: float, seconds: float = 60.0) -> None:
        assert self.peer.spin(seconds, lambda: self.t_s >= t_s), f"sim time stuck at {self.t_s}"

    def diag_status(self, name: str) -> list[dict]:
        return [d[name] for d in self.diag if name in d]


def _wait_exit(proc: subprocess.Popen, seconds: float) -> int:
    try:
        return proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        return -999


def _esail_metadata(bag) -> dict[str, str]:
    """The recorder's ``esail_ros`` metadata record (wall-clock span, time base)."""
    with bag.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == "esail_ros":
                return dict(record.metadata)
    return {}


def _recording(bag):
    out: dict[str, list] = {}
    with bag.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, ch, msg, dec in reader.iter_decoded_messages():
            out.setdefault(rel(ch.topic), []).append((schema.name, msg.log_time, msg.publish_time,
                                                 dec))
    return summary, out


def _stamp_of(dec) -> int:
    return conv.stamp_ns(dec.header.stamp if hasattr(dec, "header") else dec.clock)


def _close(a, b, rtol=1e-9) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b))) / scale
    assert err <= rtol, f"normalised error {err:.3g} > {rtol}"


@pytest.mark.timeout(180)
@pytest.mark.parametrize("predict", [True, False], ids=["integrated_ahead", "plain"])
def test_lockstep_run_equals_sampled_batch_and_recording_is_complete(tmp_path, procs, predict):
    from esail_ros.model.parameters import load_parameter_file
    from esail_ros.simulation import Simulation

    duration_s, rate_hz = 0.3, 50.0
    # integrated ahead: adaptive steps (issue #13; the steps of each period chosen by
    # the error estimate, in the simulator node as in the batch run); plain: fixed
    # steps of 0.002 s (tests/model/test_step_control.py covers step-size changes)
    steps = ({"step_control": "adaptive"} if predict
             else {"step_control": "fixed", "dt_s": 0.002})
    params_file = short_params(tmp_path, shared={**steps, "end_time_s": duration_s})
    bag = tmp_path / "run.mcap"
    procs.node("recorder", "recorder", params_file, f"output:={bag}")
    procs.node("controller", "controller", params_file)
    sim = procs.node("simulator", "simulator", params_file, f"publish_rate_hz:={rate_hz}",
                     "wait_for_subscribers:=true", f"predict_commands:={str(predict).lower()}")
    assert _wait_exit(sim, 150) == 0, procs.log("simulator")
    time.sleep(1.0)
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")

    # the reference: the same case in-process with the sampled law (the batch path)
    params = load_parameter_file(params_file)
    ref_sim = Simulation(params, control="sampled")
    ref = {conv.ns_from_s(ref_sim.t_s): ref_sim.snapshot()}
    while not ref_sim.finished:
        ref_sim.advance()
        ref[conv.ns_from_s(ref_sim.t_s)] = ref_sim.snapshot()
    ticks = len(ref) - 1
    assert ticks == round(duration_s / TC_S)
    assert ref_sim.adaptive == predict

    summary, rec = _recording(bag)
    meta = _esail_metadata(bag)
    expected = {t for t in names.TOPIC_TYPES if t != names.FAULT_JAM}
    # /tf beside them, one per odometry (live, or synthesised: tests/ros/test_tf.py)
    tf_items = rec.pop(tf.TF_TOPIC)
    assert tf_items[0][0] == tf.TF_MESSAGE_TYPE
    assert len(tf_items) == len(rec[names.HUB_ODOM])
    assert set(rec) == expected
    for topic, items in rec.items():
        assert items[0][0] == names.TOPIC_TYPES[topic], topic  # schema name
        if topic in (names.MARKERS, names.FAULT_STATUS, names.DIAGNOSTICS):
            continue  # /diagnostics: two publishers (simulator, recorder), checked below
        stamps = [_stamp_of(d) for _, _, _, d in items]
        assert stamps == sorted(stamps), f"{topic}: stamps not monotonic"
        assert [p for _, _, p, _ in items] == stamps, f"{topic}: publish_time != stamp"
        logs = [lt for _, lt, _, _ in items]
        assert logs == sorted(logs)
    for topic in names.TICK_TOPICS + (names.CMD_TORQUE, names.CMD_THRUST):
        stamps = {_stamp_of(d) for _, _, _, d in rec[topic]}
        assert stamps == set(ref), topic  # every tick, once (duplicates only if re-sent)
    n_rate = round(duration_s * rate_hz) + 1
    for topic in names.RATE_TOPICS:
        if topic == names.MARKERS:
            assert len(rec[topic]) == n_rate
            continue
        stamps = sorted({_stamp_of(d) for _, _, _, d in rec[topic]})
        assert len(stamps) == n_rate, topic
        assert set(stamps) <= set(ref)

    # the values equal the batch run's (1e-9, normalised by the quantity's scale)
    reels = [d for _, _, _, d in rec[names.TETHER_REELS]]
    lib = [d for _, _, _, d in rec[names.TETHER_LIBRATION]]
    units = [d for _, _, _, d in rec[names.REMOTE_UNITS]]
    odom = [d for _, _, _, d in rec[names.HUB_ODOM]]
    clouds = [d for _, _, _, d in rec[names.TETHER_POINTS]]
    snaps = [ref[_stamp_of(d)] for d in reels]
    _close([d.position for d in reels], [s.deployed_length_m for s in snaps])
    _close([d.effort for d in reels], [s.tension_hub_n for s in snaps])
    _close([np.reshape(d.position, (-1, 2))[:, 0] for d in lib],
           [s.libration_in_plane_rad for s in snaps])
    _close([np.reshape(d.position, (-1, 2))[:, 1] for d in lib],
           [s.libration_out_of_plane_rad for s in snaps])
    _close([d.effort for d in units], [s.tension_remote_unit_n for s in snaps])
    _close([d.velocity for d in units], [s.remote_unit_spin_rate_radps for s in snaps])
    osnaps = [ref[_stamp_of(d)] for d in odom]
    w = [[d.twist.twist.angular.x, d.twist.twist.angular.y, d.twist.twist.angular.z]
         for d in odom]
    _close(w, [s.hub_omega_radps for s in osnaps])
    _close(w[-1][2], osnaps[-1].hub_omega_radps[2], rtol=1e-12)
    for cloud in clouds:
        s = ref[_stamp_of(cloud)]
        arr = conv.point_cloud_to_array(cloud)
        # positions are float32 on the wire (RViz's kind): 2^-24 relative
        _close(np.column_stack([arr["x"], arr["y"], arr["z"]]), s.node_position_body_m,
               rtol=2.0**-23)
        _close(arr["tension"], s.node_tension_n)
    assert (snaps[-1].deployed_length_m > snaps[0].deployed_length_m).all()  # deploying
    # /diagnostics: one status per task, once per array; about 1 Hz of wall time plus the
    # state changes (start, waiting for the controller, running, stop), not per tick
    arrays = [d for _, _, _, d in rec[names.DIAGNOSTICS]]
    for d in arrays:
        status_names = [st.name for st in d.status]
        assert len(status_names) == len(set(status_names)), status_names
    sim_diag = [conv.diagnostic_values(d) for d in arrays
                if names.DIAG_RUN in conv.diagnostic_values(d)]
    for v in sim_diag:
        assert {names.DIAG_COMMANDS, names.DIAG_FAULT} <= set(v), set(v)
        assert v[names.DIAG_FAULT]["jammed_count"] == "0"
    sim_stamps = [_stamp_of(d) for d in arrays if names.DIAG_RUN in conv.diagnostic_values(d)]
    assert sim_stamps == sorted(sim_stamps)
    wall_s = (int(meta["wall_last_message_ns"]) - int(meta["wall_first_message_ns"])) * 1e-9
    assert 2 <= len(sim_diag) <= wall_s / names.DIAGNOSTICS_PERIOD_S + 8, (len(sim_diag),
                                                                           wall_s)
    assert any(names.DIAG_RECORDER in conv.diagnostic_values(d) for d in arrays)
    stop = [v[names.DIAG_RUN] for v in sim_diag]
    assert stop[-1]["stop_reason"] == "end_time" and stop[-1]["run_state"] == "stopped"
    # every period was integrated ahead on the predicted commands and adopted (or none)
    assert int(stop[-1]["periods_integrated_ahead_adopted"]) == (ticks if predict else 0)
    assert int(stop[-1]["periods_integrated_ahead_redone"]) == 0
    assert summary.statistics.message_count == sum(len(v) for v in rec.values()) + len(
        tf_items)


def _tool(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], env=ros_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _spin_until_exit(peer, proc, seconds: float = 60.0) -> tuple[int, str]:
    peer.spin(seconds, lambda: proc.poll() is not None)
    if proc.poll() is None:
        proc.kill()
    out, _ = proc.communicate(timeout=10)
    return proc.returncode, out


def _simulator_clients(peer):
    """Clients of the simulator's ~/pause, ~/step and ~/reset."""
    from std_srvs.srv import SetBool, Trigger

    base = f"{names.DEFAULT_NAMESPACE}/{names.SIMULATOR_NODE}"
    return (peer.node.create_client(SetBool, f"{base}/pause"),
            peer.node.create_client(Trigger, f"{base}/step"),
            peer.node.create_client(Trigger, f"{base}/reset"))


def _call(peer, client, request):
    """Call a service and spin until its answer (bounded)."""
    assert peer.spin(20, client.service_is_ready), client.srv_name
    future = client.call_async(request)
    assert peer.spin(20, future.done)
    return future.result()


def _live_params(tmp_path, **node_values):
    return short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 500.0},
                        nodes={"esail_simulator": node_values} if node_values else None)


@pytest.mark.timeout(180)
def test_jam_over_the_topic_and_jam_of_tether_9_refused(tmp_path, procs, peer):
    params_file = _live_params(tmp_path)
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file)
    watch.wait_t(0.2)
    code, out = _spin_until_exit(peer, _tool("esail_ros.ros_tools.jam", "1"))
    assert code == 0 and "tether 1 jammed" in out, out
    t_jam = watch.t_s
    watch.wait_t(t_jam + 0.3)
    after = [r for r in watch.reels if conv.stamp_s(r.header.stamp) > t_jam + TC_S]
    length = np.array([list(r.position) for r in after])
    assert np.ptp(length[:, 0]) < 1e-12, "tether 1 still deploys"
    assert (np.diff(length[:, 1:], axis=0) > 0).all(), "the other tethers stopped"
    assert peer.spin(10, lambda: watch.thrust and list(watch.thrust[-1].effort)[0] == 0.0)
    assert list(watch.thrust[-1].effort)[1:] == [0.005, 0.005, 0.005]
    assert watch.status[-1] == [1, 0, 0, 0]
    accepted = [s for s in watch.diag_status(names.DIAG_FAULT) if s.get("accepted") == "true"]
    assert accepted and accepted[-1]["tether"] == "1"

    n_status = len(watch.status)
    code, out = _spin_until_exit(peer, _tool("esail_ros.ros_tools.jam", "9"))
    assert code == 1 and "refused" in out and "1..4" in out, out
    refused = [s for s in watch.diag_status(names.DIAG_FAULT) if s.get("accepted") == "false"]
    assert refused and refused[-1]["tether"] == "9" and refused[-1]["level"] == "1"
    t_ref = watch.t_s
    watch.wait_t(t_ref + 0.2)  # the run goes on
    assert len(watch.status) == n_status and watch.status[-1] == [1, 0, 0, 0]
    assert "jam of tether 9 refused" in procs.log("simulator")


@pytest.mark.timeout(120)
def test_scheduled_jam_reaches_the_status_topic_and_the_controller(tmp_path, procs, peer):
    """Case J's own schedule (tether 1 at 0.3 s here): the jam the simulator applies is
    published on /esail/fault/status and the controller cuts that thrust."""
    params_file = short_params(tmp_path, case="J",
                               shared={"dt_s": 0.005, "end_time_s": 500.0, "jam_time_s": 0.3})
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file)
    watch.wait_t(0.6)
    assert peer.spin(10, lambda: watch.status and watch.status[-1] == [1, 0, 0, 0])
    assert peer.spin(10, lambda: watch.thrust and list(watch.thrust[-1].effort)[0] == 0.0)
    late = [m for m in watch.thrust if conv.stamp_s(m.header.stamp) >= 0.3 + 2 * TC_S]
    assert late and all(list(m.effort) == [0.0, 0.005, 0.005, 0.005] for m in late)
    assert "tether 1 jammed (scheduled)" in procs.log("simulator")


@pytest.mark.timeout(180)
@pytest.mark.parametrize("on_timeout", ["pause", "hold"])
def test_killed_controller_is_reported_then_restart_resumes(tmp_path, procs, peer, on_timeout):
    params_file = _live_params(tmp_path, command_timeout_s=1.0, on_command_timeout=on_timeout)
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file)
    watch.wait_t(0.2)
    procs.stop("controller", signal.SIGKILL)

    def timeouts() -> list[dict]:
        # other warnings may come first (a controller discovered late at the start)
        return [s for s in watch.diag_status(names.DIAG_COMMANDS)
                if s["level"] == "1" and s["message"].startswith("no commands for")]

    assert peer.spin(20, lambda: bool(timeouts())), "no timeout reported on /diagnostics"
    peer.spin(1.0)
    t0 = watch.t_s
    peer.spin(1.5)
    run_state = watch.diag_status(names.DIAG_RUN)[-1]["run_state"]
    if on_timeout == "pause":
        assert watch.t_s == t0 and run_state == "paused_no_commands"
    else:
        assert watch.t_s > t0 + 0.1 and run_state == "holding"

    procs.node("controller2", "controller", params_file)

    def resumed() -> bool:
        return any("back" in s["message"] for s in watch.diag_status(names.DIAG_COMMANDS))

    assert peer.spin(30, resumed), "the run did not resume"
    t1 = watch.t_s
    watch.wait_t(t1 + 0.2)
    assert watch.diag_status(names.DIAG_RUN)[-1]["run_state"] == "running"


@pytest.mark.timeout(120)
def test_pause_step_reset_services(tmp_path, procs, peer):
    from std_srvs.srv import SetBool, Trigger

    params_file = _live_params(tmp_path)
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    # an integer for a float parameter is taken
    procs.node("simulator", "simulator", params_file, "publish_rate_hz:=100")
    watch.wait_t(0.1)
    n = peer.node
    base = f"{names.DEFAULT_NAMESPACE}/{names.SIMULATOR_NODE}"
    pause, step, reset = _simulator_clients(peer)
    call = functools.partial(_call, peer)

    assert call(pause, SetBool.Request(data=True)).success
    peer.spin(0.5)
    t0 = watch.t_s
    peer.spin(1.0)
    assert watch.t_s == t0
    # parameters are read at start: a later set is refused, with the reason
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    setter = n.create_client(SetParameters, f"{base}/set_parameters")
    change = ParameterMsg(name="publish_rate_hz", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=5.0))
    result = call(setter, SetParameters.Request(parameters=[change])).results[0]
    assert not result.successful and "restart" in result.reason, result.reason
    res = call(step, Trigger.Request())
    assert res.success, res.message
    assert peer.spin(5, lambda: watch.t_s >= t0 + TC_S - 1e-9) and abs(
        watch.t_s - (t0 + TC_S)) < 1e-9
    assert call(reset, Trigger.Request()).success
    assert peer.spin(5, lambda: watch.t_s == 0.0)
    assert call(pause, SetBool.Request(data=False)).success
    watch.wait_t(0.05)


@pytest.mark.timeout(150)
def test_a_viewer_sees_the_paused_state_and_every_step(tmp_path, procs, peer):
    """At 20 Hz the state topics go out every fifth 0.01-s tick, but while paused each
    ~/step publishes them, and a pause publishes the state it stopped at: the markers
    and the cloud (here the reels) stamped with the odometry's time, step after step."""
    from nav_msgs.msg import Odometry
    from std_srvs.srv import SetBool, Trigger

    params_file = _live_params(tmp_path)
    watch = Watch(peer)
    odom: list = []
    peer.node.create_subscription(Odometry, names.HUB_ODOM, odom.append, qos.STATE)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file, "publish_rate_hz:=20.0")
    watch.wait_t(0.1)
    pause, step, _ = _simulator_clients(peer)
    call = functools.partial(_call, peer)

    def odom_t_s() -> float:
        return conv.stamp_s(odom[-1].header.stamp)

    # pause until the last odometry falls between two 20-Hz instants (up to 20 tries):
    # before, the state topics stayed at the previous instant
    for _ in range(20):
        assert call(pause, SetBool.Request(data=True)).success
        peer.spin(0.5)
        if round(odom_t_s() / TC_S) % 5:
            break
        assert call(pause, SetBool.Request(data=False)).success
        peer.spin(0.05)
    t0 = odom_t_s()
    assert round(t0 / TC_S) % 5, "every pause landed on a 20-Hz instant"
    assert abs(watch.t_s - t0) < 1e-9, f"paused at {t0} s, state topics at {watch.t_s} s"
    for k in range(1, 4):
        n_reels = len(watch.reels)
        assert call(step, Trigger.Request()).success
        assert peer.spin(5, lambda n=n_reels: len(watch.reels) > n), f"step {k}: no state"
        peer.spin(0.3)
        assert len(watch.reels) == n_reels + 1, f"step {k}: state published twice"
        assert abs(watch.t_s - (t0 + k * TC_S)) < 1e-9 and abs(odom_t_s() - watch.t_s) < 1e-9


@pytest.mark.timeout(150)
def test_step_waits_for_the_commands_of_its_own_tick(tmp_path, procs, peer):
    """~/step never integrates on the last tick's commands: with no controller, the
    step is held until a controller answers the current state, then exactly one
    period runs."""
    from std_srvs.srv import SetBool, Trigger

    params_file = _live_params(tmp_path, command_timeout_s=60.0)
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file, "publish_rate_hz:=100.0")
    watch.wait_t(0.1)
    pause, step, _ = _simulator_clients(peer)
    call = functools.partial(_call, peer)

    # kill the controller, then pause: the current tick's commands never arrive. An
    # answer it wrote just before the kill can still land more than a second later (it
    # did once in a cold suite, 2026-12-17: the held step ran without a controller; a
    # likely path, not verified, is the shared-memory transport's recovery of a port
    # the killed writer held, see SharedMemTransportDescriptor.healthy_check_timeout_ms),
    # so the test waits 3 s before pausing
    procs.stop("controller", signal.SIGKILL)
    peer.spin(3.0)
    assert call(pause, SetBool.Request(data=True)).success
    peer.spin(0.5)
    t0 = watch.t_s
    res = call(step, Trigger.Request())
    assert res.success and "when its commands arrive" in res.message, res.message
    peer.spin(1.5)
    assert watch.t_s == t0, "stepped on stale commands"
    procs.node("controller2", "controller", params_file)
    # the republished state reaches the new controller; its answer releases the step
    assert peer.spin(30, lambda: watch.t_s > t0 + 1e-9), "the held step never ran"
    peer.spin(1.0)
    assert abs(watch.t_s - (t0 + TC_S)) < 1e-9, "more than one period ran while paused"


@pytest.mark.timeout(90)
@pytest.mark.parametrize(("where", "name", "value"), [
    ("shared", "dt_s", -0.001),
    ("shared", "tether_count", 1),
    ("node", "on_command_timeout", "maybe"),
    ("node", "publish_rate_hz", 0.0),
    ("node", "lockstep", "sometimes"),  # a string for a boolean
])
def test_bad_parameter_file_exits_non_zero_naming_the_parameter(tmp_path, procs, where, name,
                                                                value):
    params_file = short_params(
        tmp_path, shared={name: value} if where == "shared" else None,
        nodes={"esail_simulator": {name: value}} if where == "node" else None)
    sim = procs.node("simulator", "simulator", params_file)
    code = _wait_exit(sim, 60)
    log = procs.log("simulator")
    assert code == 2, log
    assert name in log and "Traceback" not in log, log


@pytest.mark.timeout(150)
def test_launch_runs_the_three_nodes_and_prints_the_recording(tmp_path):
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": 0.2})
    bag = tmp_path / "launched.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "esail_ros.ros_tools.launch", str(params_file), "--out", str(bag),
         "--quiet"], env=ros_env(), text=True, capture_output=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"recording: {bag}" in proc.stdout
    assert "end_time" in proc.stdout
    summary, rec = _recording(bag)
    assert len({_stamp_of(d) for _, _, _, d in rec[names.HUB_ODOM]}) == 21


@pytest.mark.timeout(120)
def test_free_run_is_paced_by_the_real_time_factor(tmp_path, procs, peer):
    params_file = _live_params(tmp_path, lockstep=False, real_time_factor=2.0)
    watch = Watch(peer)
    procs.node("controller", "controller", params_file)
    procs.node("simulator", "simulator", params_file)
    watch.wait_t(0.2)
    w0, t0 = time.monotonic(), watch.t_s
    peer.spin(3.0)
    rate = (watch.t_s - t0) / (time.monotonic() - w0)
    assert 1.0 < rate < 2.5, f"sim s per wall s = {rate:.2f} (real_time_factor 2)"
    assert watch.diag_status(names.DIAG_RUN)[-1]["mode"] == "free_run"
    assert watch.thrust, "the controller answers in free run too"


@pytest.mark.timeout(150)
def test_real_time_factor_paces_lockstep(tmp_path, procs, peer):
    """Lockstep with real_time_factor 2: simulated time runs at most twice the wall
    clock (it computes 1 s of this case in well under 0.1 s of wall unpaced), so a
    person watching live sees the run at the chosen speed."""
    from nav_msgs.msg import Odometry

    rtf, end_s = 2.0, 1.0
    params_file = short_params(tmp_path, shared={"dt_s": 0.005, "end_time_s": end_s})
    arrivals: list[tuple[float, float]] = []  # (wall s, sim s) of each odometry
    peer.node.create_subscription(
        Odometry, names.HUB_ODOM,
        lambda m: arrivals.append((time.monotonic(), conv.stamp_s(m.header.stamp))),
        qos.STATE)
    procs.node("controller", "controller", params_file)
    sim = procs.node("simulator", "simulator", params_file, f"real_time_factor:={rtf}")
    assert peer.spin(120, lambda: sim.poll() is not None), procs.log("simulator")
    assert sim.returncode == 0, procs.log("simulator")
    peer.spin(0.5)
    (wall0, t0), (wall1, t1) = arrivals[0], arrivals[-1]
    assert t1 == pytest.approx(end_s)
    # one tick of the pacer's own slack and 50 ms of delivery jitter at this end
    assert wall1 - wall0 >= (t1 - t0) / rtf - TC_S / rtf - 0.05, \
        f"{t1 - t0:.2f} s of sim time in {wall1 - wall0:.3f} s of wall"
