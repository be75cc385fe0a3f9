"""The simulator node's bookkeeping without ROS (esail_ros.service_core): run state,
start gate, diagnostics values, jam diff."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from esail_ros import service_core as core
from esail_ros.command_check import REFUSAL_KINDS, CommandGate
from msgs_util import names

TYPES = {"/a": "pkg/msg/A", "/odom": "nav_msgs/msg/Odometry",
         "/cmd": "geometry_msgs/msg/WrenchStamped"}
REC, CTL = "esail_recorder", "esail_controller"


def ep(node: str, topic: str, ns: str = "/", compatible: bool = True,
       kind: str | None = None) -> core.Endpoint:
    return core.Endpoint(node, ns, kind or TYPES[topic], compatible)


def full_graph(ns: str = "/") -> dict[str, core.TopicGraph]:
    return {
        "/a": core.TopicGraph(subscribers=[ep(REC, "/a", ns)], matched=1),
        "/odom": core.TopicGraph(subscribers=[ep(REC, "/odom", ns), ep(CTL, "/odom", ns)],
                                 matched=2),
        "/cmd": core.TopicGraph(subscribers=[ep(REC, "/cmd", ns)],
                                publishers=[ep(CTL, "/cmd", ns)]),
    }


def missing(graph, lockstep: bool = True, ns: str = "/") -> list[str]:
    return core.missing_for_start(graph, published=("/a", "/odom"), commands=("/cmd",),
                                  topic_types=TYPES, controller_inputs=("/odom",),
                                  lockstep=lockstep, recorder=REC, controller=CTL,
                                  namespace=ns)


def test_start_gate_passes_a_complete_graph_only():
    assert missing(full_graph()) == []
    assert missing({}) == ["/a (subscriber esail_recorder)",
                           "/odom (subscriber esail_recorder)",
                           "/odom (subscriber esail_controller)",
                           "/cmd (subscriber esail_recorder)",
                           "/cmd (publisher esail_controller)"]
    # free run: the controller is not waited for
    assert missing({}, lockstep=False) == ["/a (subscriber esail_recorder)",
                                           "/odom (subscriber esail_recorder)",
                                           "/cmd (subscriber esail_recorder)"]


def test_start_gate_waits_for_an_unmatched_compatible_stranger_only():
    g = full_graph()
    g["/a"].subscribers.append(ep("stranger", "/a"))
    assert missing(g) == ["/a (1 of 2 subscribers matched)"]
    g["/a"].subscribers[-1] = ep("stranger", "/a", compatible=False)  # would never match
    assert missing(g) == []
    g["/a"].subscribers[-1] = ep("stranger", "/a", kind="other/msg/Type")  # another topic
    assert missing(g) == []


def test_start_gate_knows_the_service_nodes_by_name_in_its_namespace():
    g = full_graph()
    g["/odom"].subscribers[1] = ep("not_the_controller", "/odom")
    assert missing(g) == ["/odom (subscriber esail_controller)"]
    # another service's recorder and controller (another namespace) are not ours
    other = full_graph(ns="/other")
    assert len(missing(other, ns="/esail")) == 5
    assert missing(other, ns="/other") == []
    # a recorder of the right name but another type on the topic is no subscriber
    g = full_graph()
    g["/a"].subscribers[0] = ep(REC, "/a", kind="other/msg/Type")
    assert missing(g) == ["/a (subscriber esail_recorder)"]


def test_start_gate_reports_at_its_period():
    gate = core.StartGate(created_wall_s=100.0, report_period_s=60.0)
    assert not gate.report_due(130.0)
    assert gate.report_due(161.0)
    assert not gate.report_due(200.0)  # 39 s after the last report
    assert gate.report_due(222.0)
    assert gate.report(222.0, ["/x (subscriber r)"]).endswith("after 122 s still waiting "
                                                                "for /x (subscriber r)")
    gate.recorder_says = "not matched: /cmd"
    assert gate.report(222.0, []).endswith("waiting for the recorder: not matched: /cmd")


@pytest.mark.parametrize("kw, label", [
    (dict(), "starting"),
    (dict(started=True), "waiting_for_controller"),
    (dict(started=True, seen=True), "running"),
    (dict(started=True, lockstep=False), "running"),
    (dict(started=True, seen=True, paused=True), "paused"),
    (dict(started=True, seen=True, timed_out=True, on_timeout="hold"), "holding"),
    (dict(started=True, seen=True, timed_out=True), "paused_no_commands"),
    (dict(started=True, seen=True, paused=True, stop="wrap"), "stopped"),
])
def test_run_state_label(kw, label):
    run = core.RunState()
    run.started = kw.get("started", False)
    run.paused = kw.get("paused", False)
    run.stop_reason = kw.get("stop")
    assert run.label(lockstep=kw.get("lockstep", True), timed_out=kw.get("timed_out", False),
                     on_timeout=kw.get("on_timeout", "pause"),
                     commands_seen=kw.get("seen", False)) == label


def test_reset_clears_pause_and_stop_but_not_the_start():
    run = core.RunState()
    run.started, run.paused, run.stop_reason = True, True, "end_time"
    assert not run.can_run
    run.reset()
    assert (run.started, run.paused, run.stop_reason) == (True, False, None)
    assert run.can_run


@pytest.mark.parametrize("reason, level", [(None, core.OK), ("end_time", core.OK),
                                           ("wrap", core.WARN), ("interrupted", core.WARN),
                                           ("step_failed", core.ERROR)])
def test_stop_level(reason, level):
    assert core.stop_level(reason) == level


def test_newly_jammed_is_the_difference_only():
    before = np.array([False, True, False, False])
    after = np.array([True, True, False, True])
    assert core.newly_jammed(before, after) == [0, 3]
    assert core.newly_jammed(after, after) == []


def test_newly_jammed_equals_the_set_difference_for_every_pair_of_flags():
    import itertools

    flags = [np.array(bits, dtype=bool) for bits in itertools.product((False, True), repeat=3)]
    for before, after in itertools.product(flags, flags):
        want = sorted(set(np.flatnonzero(after)) - set(np.flatnonzero(before)))
        assert core.newly_jammed(before, after) == want, (before, after)
        # a copy of the same flags (what the node keeps between two ticks) is no change
        assert core.newly_jammed(after.copy(), after) == []


def test_real_time_factor_over_windows():
    rtf = core.RealTimeFactor(now_wall_s=10.0, t_s=0.0, window_s=0.2)
    assert np.isnan(rtf.update(10.1, 5.0))  # window too short: not yet
    assert rtf.update(10.5, 2.0) == pytest.approx(4.0)
    assert rtf.update(10.6, 100.0) == pytest.approx(4.0)  # kept until the next window
    assert rtf.update(11.0, 4.0) == pytest.approx(4.0)


def test_run_values_name_every_tether_and_the_wait():
    snap = SimpleNamespace(t_s=1.5, newton_iterations=2, residual=1e-12,
                           constraint_violation_m=3e-9, element_count=np.array([1, 2, 1]),
                           jammed=np.array([False, True, False]))
    counts = core.StepCounts(ticks=4, wait_total_s=0.002)
    v = core.run_values(case="E", snapshot=snap, run_state="running", stop_reason=None,
                        lockstep=True, real_time_factor=3.0, counts=counts,
                        ahead_adopted=3, ahead_redone=1, ahead_errors=0)
    assert v["lockstep_wait_us_per_tick"] == pytest.approx(500.0)
    assert (v["element_count_2"], v["element_count_3"]) == (2, 1)
    assert "element_count_4" not in v and v["stop_reason"] == "none"
    assert not any(k.startswith("jammed") for k in v)  # the fault status has them
    assert np.isnan(core.StepCounts().wait_us_per_tick)


def test_fault_status_names_the_jammed_tethers():
    level, message, values = core.fault_status(np.array([False, True, False, True]), 12.5)
    assert level == core.WARN and message == "jammed at t = 12.5 s: tether 2, 4"
    assert values == {"jammed_1": False, "jammed_2": True, "jammed_3": False,
                      "jammed_4": True, "jammed_count": 2}
    assert core.fault_status(np.zeros(2, bool), 0.0)[:2] == (core.OK, "no tether jammed")


def test_events_fold_into_one_status_per_name():
    periodic = [("sim/fault", core.WARN, "jammed", {"jammed_1": True}),
                ("sim/commands", core.OK, "commands ok", {"n": 1})]
    events = [("sim/fault", core.OK, "tether 1 jammed at t = 3 s", {"tether": 1}),
              ("sim/other", core.ERROR, "boom", {})]
    out = {st[0]: st for st in core.with_events(periodic, events)}
    assert len(out) == 3
    # the event's message and values, the worse level
    assert out["sim/fault"] == ("sim/fault", core.WARN, "tether 1 jammed at t = 3 s",
                                {"jammed_1": True, "tether": 1})
    assert out["sim/commands"] == periodic[1] and out["sim/other"][1] == core.ERROR


def test_diagnostics_are_due_each_period_and_on_a_change():
    due = core.DiagnosticsSchedule(period_s=1.0)
    assert due.due(0.0, "starting")  # nothing sent yet
    due.sent(0.0, "starting")
    assert not due.due(0.5, "starting")
    assert due.due(0.5, "running")  # a change: at once
    due.sent(0.5, "running")
    assert not due.due(1.4, "running") and due.due(1.5, "running")


def test_command_status_levels_and_refusal_counts():
    gate = CommandGate(["tether_1", "tether_2"], "esail_body", 10.0, 1.0, lockstep=True)
    refusal = gate.check_torque(5, "esail_body", (0.0, 0.0, 0.0), 0)  # stamped after t_k
    assert refusal.kind == "stamp_future"
    stall = core.refusal_stall(lockstep=True, running=True, complete=False,
                               refused_since_tick=1, last_refusal=refusal, t_s=0.0)
    assert "1 command(s) refused" in stall and "stamp_future" in stall
    assert core.refusal_stall(lockstep=True, running=True, complete=True,
                              refused_since_tick=1, last_refusal=refusal, t_s=0.0) == ""
    kw = dict(on_timeout="hold", timeout_s=2.0, last_command_age_s=3.0, gate=gate,
              refusal_kinds=REFUSAL_KINDS, max_torque_nm=10.0, max_thrust_n=1.0)
    level, message, values = core.command_status(timed_out=False, stall="", **kw)
    assert (level, message) == (core.OK, "commands ok")
    assert values["refused_stamp_future"] == 1 and values["commands_refused"] == 1
    level, message, _ = core.command_status(timed_out=True, stall=stall, **kw)
    assert level == core.WARN
    assert message.startswith("no commands for 3.00 s (timeout 2.0 s): holding the last")
    assert message.endswith(stall)


ODOM_T, WRENCH_T, JOINTS_T = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/WrenchStamped",
                              "sensor_msgs/msg/JointState")
COMMANDS = {"/esail/cmd/torque": ("cmd/torque", WRENCH_T),
            "/esail/cmd/thrust": ("cmd/thrust", JOINTS_T)}
STATE = ("/esail/hub/odom", "hub/odom", ODOM_T)


def wiring(topics) -> list[str]:
    return core.command_wiring_problems(topics, commands=COMMANDS, state=STATE,
                                        wanted_qos="reliable",
                                        ignore_nodes=["/esail/esail_recorder"])


def test_wiring_of_a_good_controller_has_no_problem():
    ctl = core.Endpoint("my_ctl", "/esail", ODOM_T)
    topics = [core.GraphTopic("/esail/hub/odom", subscribers=[ctl]),
              core.GraphTopic("/esail/cmd/torque", publishers=[
                  core.Endpoint("my_ctl", "/esail", WRENCH_T)], publisher_qos=["reliable"]),
              core.GraphTopic("/esail/cmd/thrust", publishers=[
                  core.Endpoint("my_ctl", "/esail", JOINTS_T)], publisher_qos=["reliable"])]
    assert wiring(topics) == []


def test_wiring_names_a_qos_mismatch_a_name_mismatch_and_another_namespace():
    odom_subs = [core.Endpoint("my_ctl", "/esail", ODOM_T),
                 core.Endpoint("esail_recorder", "/esail", ODOM_T)]
    topics = [core.GraphTopic("/esail/hub/odom", subscribers=odom_subs),
              core.GraphTopic("/esail/cmd/torque", publishers=[
                  core.Endpoint("my_ctl", "/esail", WRENCH_T, compatible=False)],
                  publisher_qos=["best_effort"]),
              core.GraphTopic("/esail/cmd/thrusts", publishers=[
                  core.Endpoint("my_ctl", "/esail", JOINTS_T)]),
              core.GraphTopic("/other/cmd/thrust", publishers=[
                  core.Endpoint("far_ctl", "/other", JOINTS_T)])]
    got = wiring(topics)
    assert got == [
        "/esail/cmd/torque: /esail/my_ctl offers best_effort, the simulator subscribes "
        "reliable (QoS mismatch: nothing is delivered)",
        "/esail/my_ctl answers /esail/hub/odom on /esail/cmd/thrusts, not /esail/cmd/thrust "
        "(name mismatch)",
        "/other/far_ctl publishes /other/cmd/thrust, not this service's /esail/cmd/thrust "
        "(another namespace?)"]


def test_wiring_says_when_only_another_namespace_listens():
    topics = [core.GraphTopic("/esail/hub/odom", subscribers=[
                  core.Endpoint("esail_recorder", "/esail", ODOM_T)]),
              core.GraphTopic("/sat/hub/odom", subscribers=[
                  core.Endpoint("my_ctl", "/sat", ODOM_T)])]
    assert wiring(topics) == ["no controller subscribes to /esail/hub/odom (subscribers "
                              "elsewhere: /sat/my_ctl on /sat/hub/odom)"]


def test_start_gate_with_a_controller_of_any_name_waits_for_the_commands():
    def gate(graph) -> list[str]:
        return core.missing_for_start(graph, published=("/a", "/odom"), commands=("/cmd",),
                                      topic_types=TYPES, controller_inputs=("/odom",),
                                      lockstep=True, recorder=REC, controller="")

    g = full_graph()
    g["/cmd"].publishers = [ep("my_own_controller", "/cmd")]
    g["/odom"].subscribers = [ep(REC, "/odom")]
    g["/odom"].matched = 1
    assert gate(g) == []
    g["/cmd"].publishers = [ep(REC, "/cmd")]  # the recorder is no controller
    assert gate(g) == ["/cmd (a publisher: the controller)"]


def test_a_stranger_on_the_commands_does_not_stand_in_for_the_controller_at_the_recorder():
    """The race of tests/ros/test_recording_complete.py[second_commander] (seen in a full
    suite run, 16 of 101 torque commands missing): the recorder had matched the stranger,
    its only publisher yet, and said ready while the simulator's graph showed the
    controller. The simulator now checks the recorder named its controller."""
    g = full_graph(ns="/esail")
    g["/cmd"].publishers.append(ep("esail_test_peer", "/cmd", "/esail"))

    def unseen(answer: str, controller: str = CTL) -> list[str]:
        return core.commanders_unseen_by_recorder(g, commands=("/cmd",), answer=answer,
                                                   recorder=REC, controller=controller,
                                                   namespace="/esail")

    stranger_only = names.recorder_ready_message({"/cmd": ["/esail/esail_test_peer"]})
    both = names.recorder_ready_message({"/cmd": ["/esail/esail_test_peer",
                                                  "/esail/esail_controller"]})
    assert unseen(stranger_only) == ["/cmd: the recorder has not matched "
                                     "/esail/esail_controller yet"]
    assert unseen(both) == []
    # the answer of a recorder that names nobody (an older one) is not taken as ready
    assert unseen(names.RECORDER_READY) == ["/cmd: the recorder has not matched "
                                            "/esail/esail_controller yet"]
    # a controller of any name (""): every publisher of the namespace but the recorder
    assert unseen(stranger_only, controller="") == ["/cmd: the recorder has not matched "
                                                    "/esail/esail_controller yet"]
    assert unseen(both, controller="") == []
    g["/cmd"].publishers.append(ep(REC, "/cmd", "/esail"))
    assert unseen(both, controller="") == []
    # publishers of another namespace are another service's
    g["/cmd"].publishers.append(ep("other_controller", "/cmd", "/other"))
    assert unseen(both, controller="") == []


def test_the_ready_message_round_trips_and_refuses_other_text():
    message = names.recorder_ready_message({"cmd/torque": ["/esail/b", "/esail/a", "/esail/a"]})
    assert message.startswith(names.RECORDER_READY)
    assert names.ready_message_publishers(message) == {"cmd/torque": ["/esail/a", "/esail/b"]}
    assert names.ready_message_publishers("cmd/torque: 1 of 2 publishers matched") == {}
    assert names.ready_message_publishers(names.RECORDER_READY + " {not json") == {}
    assert names.ready_message_publishers(names.RECORDER_READY + " [1, 2]") == {}
