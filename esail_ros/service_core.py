"""The simulator node's service bookkeeping, without ROS.

What the node reports and decides apart from stepping: the run state (`RunState`), the
start gate of ``wait_for_subscribers`` (`missing_for_start` on a plain description of
the graph, `StartGate`), the values of its /diagnostics statuses (`run_values`,
`command_status`, `refusal_stall`), and which tethers a period jammed
(`newly_jammed`). The node (esail_ros.nodes.simulator) turns rclpy's graph queries into
`TopicGraph` and these values into messages; everything here is tested without ROS
(tests/model/test_service_core.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from msgs_util import names

#: Levels of diagnostic_msgs/DiagnosticStatus (OK, WARN, ERROR), as integers.
OK, WARN, ERROR = 0, 1, 2


class RunState:
    """Started, paused, stopped (and why): the run's own state, apart from commands.

    ``reset()`` (a ``~/reset``) clears the stop and the pause but not ``started``: the
    start gate is passed once per process.
    """

    def __init__(self) -> None:
        self.started = False
        self.paused = False
        self.stop_reason: str | None = None

    def reset(self) -> None:
        self.paused = False
        self.stop_reason = None

    @property
    def can_run(self) -> bool:
        """Started, not paused, not stopped."""
        return self.started and not self.paused and self.stop_reason is None

    def label(self, *, lockstep: bool, timed_out: bool, on_timeout: str,
              commands_seen: bool) -> str:
        """One word for /diagnostics: starting, running, paused, holding,
        paused_no_commands, waiting_for_controller or stopped."""
        if self.stop_reason is not None:
            return "stopped"
        if not self.started:
            return "starting"
        if self.paused:
            return "paused"
        if timed_out:
            return "holding" if on_timeout == "hold" else "paused_no_commands"
        if lockstep and not commands_seen:
            return "waiting_for_controller"
        return "running"


def stop_level(stop_reason: str | None) -> int:
    """Level of the run status: OK while running or at the end time, ERROR after a
    failed step, WARN for any other stop (a wrap is a result, but one to look at; an
    interruption)."""
    if stop_reason is None or stop_reason == "end_time":
        return OK
    return ERROR if stop_reason == "step_failed" else WARN


# ---------------------------------------------------------------- the start gate
@dataclass(frozen=True)
class Endpoint:
    """One publisher or subscriber of a topic, as the graph shows it."""

    node_name: str
    node_namespace: str
    topic_type: str
    #: its QoS accepts the simulator's offer (a subscriber), so it must be matched
    compatible: bool = True


@dataclass
class TopicGraph:
    """What the simulator's graph shows of one topic."""

    subscribers: list[Endpoint] = field(default_factory=list)
    publishers: list[Endpoint] = field(default_factory=list)
    #: subscriptions matched by the simulator's own publisher (None: it does not publish)
    matched: int | None = None


def _nodes(endpoints: Sequence[Endpoint], topic_type: str, namespace: str) -> set[str]:
    """Names of the nodes of ``namespace`` among ``endpoints`` of ``topic_type`` (an
    endpoint of another type is another DDS topic, and a node of another namespace
    belongs to another service)."""
    return {e.node_name for e in endpoints
            if e.topic_type == topic_type and e.node_namespace == namespace}


def missing_for_start(graph: Mapping[str, TopicGraph], *, published: Sequence[str],
                      commands: Sequence[str], topic_types: Mapping[str, str],
                      controller_inputs: Sequence[str], lockstep: bool, recorder: str,
                      controller: str | None, namespace: str = "/") -> list[str]:
    """What the start of ``wait_for_subscribers`` still waits for; empty: nothing.

    The service's own nodes are known by name in the simulator's namespace, so a
    stranger (any other node on the domain, subscribing or publishing on our topics) is
    never taken for them: the recorder must subscribe to every ``published`` topic and
    to the ``commands``; in lockstep the controller must subscribe to its
    ``controller_inputs`` and publish the ``commands`` (``controller`` "": any node of
    the namespace publishing the commands, a controller of any name; None: none). Every
    subscriber whose QoS accepts ours must be matched by our publisher (messages before
    the match would not reach it).
    """
    missing = []
    for topic in published:
        g = graph.get(topic, TopicGraph())
        kind = topic_types[topic]
        nodes = _nodes(g.subscribers, kind, namespace)
        if recorder not in nodes:
            missing.append(f"{topic} (subscriber {recorder})")
        if (lockstep and controller and topic in controller_inputs
                and controller not in nodes):
            missing.append(f"{topic} (subscriber {controller})")
        compatible = sum(e.compatible for e in g.subscribers if e.topic_type == kind)
        matched = g.matched or 0
        if matched < compatible:
            missing.append(f"{topic} ({matched} of {compatible} subscribers matched)")
    for topic in commands:
        g = graph.get(topic, TopicGraph())
        kind = topic_types[topic]
        if recorder not in _nodes(g.subscribers, kind, namespace):
            missing.append(f"{topic} (subscriber {recorder})")
        if lockstep and controller is not None:
            publishers = _nodes(g.publishers, kind, namespace) - {recorder}
            if controller == "" and not publishers:
                missing.append(f"{topic} (a publisher: the controller)")
            elif controller and controller not in publishers:
                missing.append(f"{topic} (publisher {controller})")
    return missing


def commanders_unseen_by_recorder(graph: Mapping[str, TopicGraph], *,
                                  commands: Sequence[str], answer: str, recorder: str,
                                  controller: str, namespace: str) -> list[str]:
    """The controller's command publishers that the simulator's graph shows and the
    recorder's ready ``answer`` does not name; empty: the recorder has them all.

    The recorder is ready once every publisher *it* sees is matched; a stranger on our
    command topics (any node of the namespace counts as a controller there) can make
    that true before it has discovered the controller that the simulator's start gate
    found, and the first ticks' commands would be lost. ``controller`` "": every node
    of ``namespace`` publishing the commands, except the recorder."""
    seen = names.ready_message_publishers(answer)
    missing = []
    for topic in commands:
        g = graph.get(topic, TopicGraph())
        if controller:
            wanted = {names.full_name(namespace, controller)}
        else:
            wanted = {names.full_name(e.node_namespace, e.node_name) for e in g.publishers
                      if e.node_namespace == namespace and e.node_name != recorder}
        for node in sorted(wanted - set(seen.get(topic, ()))):
            missing.append(f"{topic}: the recorder has not matched {node} yet")
    return missing


@dataclass
class GraphTopic:
    """One topic of the whole graph (absolute name), for the diagnosis of the commands."""

    name: str
    publishers: list[Endpoint] = field(default_factory=list)
    subscribers: list[Endpoint] = field(default_factory=list)
    #: per publisher (same order): its QoS in words, for the message
    publisher_qos: list[str] = field(default_factory=list)


def _fqn(e: Endpoint) -> str:
    return names.full_name(e.node_namespace, e.node_name)


def command_wiring_problems(topics: Sequence[GraphTopic], *,
                            commands: Mapping[str, tuple[str, str]],
                            state: tuple[str, str, str], wanted_qos: str,
                            ignore_nodes: Sequence[str] = ()) -> list[str]:
    """Why commands may not reach the simulator, read from the graph; one line each.

    ``commands``: our command topics, absolute name -> (relative name, type); ``state``:
    our odometry (absolute, relative, type). Found: a publisher on a command topic whose
    QoS our subscription does not accept (``Endpoint.compatible`` false: QoS mismatch) or
    of another type; a node that subscribes to our state and publishes a command type
    under another name (name mismatch); a command-typed topic of our command's relative
    name in another namespace; a state subscriber only in another namespace.
    ``ignore_nodes``: full names of the service's nodes that are no controller (the
    recorder, the simulator).
    """
    by_name = {t.name: t for t in topics}
    problems: list[str] = []
    for name, (_, kind) in commands.items():
        t = by_name.get(name, GraphTopic(name))
        qos_words = t.publisher_qos or [""] * len(t.publishers)
        for e, q in zip(t.publishers, qos_words, strict=True):
            if e.topic_type != kind:
                problems.append(f"{name}: {_fqn(e)} publishes {e.topic_type}, expected {kind} "
                                "(type mismatch)")
            elif not e.compatible:
                problems.append(f"{name}: {_fqn(e)} offers {q}, the simulator subscribes "
                                f"{wanted_qos} (QoS mismatch: nothing is delivered)")
    state_abs, state_rel, state_type = state
    st = by_name.get(state_abs, GraphTopic(state_abs))
    answering = {_fqn(e) for e in st.subscribers
                 if e.topic_type == state_type and _fqn(e) not in ignore_nodes}
    for t in topics:
        if t.name in commands:
            continue
        for e in t.publishers:
            ours = [(n, rel) for n, (rel, k) in commands.items() if k == e.topic_type]
            if not ours:
                continue
            if _fqn(e) in answering:
                problems.append(f"{_fqn(e)} answers {state_abs} on {t.name}, not "
                                f"{' or '.join(n for n, _ in ours)} (name mismatch)")
            else:
                for n, rel in ours:
                    if t.name.endswith("/" + rel):
                        problems.append(f"{_fqn(e)} publishes {t.name}, not this service's "
                                        f"{n} (another namespace?)")
    if not answering:
        elsewhere = sorted({f"{_fqn(e)} on {t.name}" for t in topics
                            if t.name != state_abs and t.name.endswith("/" + state_rel)
                            for e in t.subscribers if e.topic_type == state_type})
        problems.append(f"no controller subscribes to {state_abs}"
                        + (f" (subscribers elsewhere: {', '.join(elsewhere)})" if elsewhere
                           else ""))
    return problems


class StartGate:
    """Bookkeeping of the start's wait: when to say what it waits for (wall clock) and
    what the recorder answered last."""

    def __init__(self, created_wall_s: float, report_period_s: float) -> None:
        self.created_wall_s = created_wall_s
        self.report_period_s = report_period_s
        self.reported_wall_s = created_wall_s
        self.recorder_says = "not asked yet"

    def report_due(self, now_wall_s: float) -> bool:
        """Whether to log the wait now (every ``report_period_s``)."""
        if now_wall_s - self.reported_wall_s > self.report_period_s:
            self.reported_wall_s = now_wall_s
            return True
        return False

    def report(self, now_wall_s: float, missing: Sequence[str]) -> str:
        """The line logged while the start waits."""
        return (f"wait_for_subscribers: after {now_wall_s - self.created_wall_s:.0f} s still "
                "waiting for " + (", ".join(missing) if missing
                                  else f"the recorder: {self.recorder_says}"))


# ---------------------------------------------------------------- jams
def newly_jammed(before: np.ndarray, after: np.ndarray) -> list[int]:
    """0-based indices of the tethers jammed in ``after`` and not in ``before``.

    Asked at every control tick, where nothing changed but rarely: equal flags are told
    by their bytes first (~0.3 us, against ~3 us for the index arithmetic)."""
    before = np.asarray(before, bool)
    after = np.asarray(after, bool)
    if before.tobytes() == after.tobytes():
        return []
    return [int(j) for j in np.flatnonzero(after & ~before)]


# ---------------------------------------------------------------- diagnostics values
class RealTimeFactor:
    """Sim seconds per wall second, over windows of at least ``window_s`` wall seconds
    (shorter windows would report the jitter of one tick)."""

    def __init__(self, now_wall_s: float, t_s: float, window_s: float = 0.2) -> None:
        self.window_s = window_s
        self.mark = (now_wall_s, t_s)
        self.value = float("nan")

    def update(self, now_wall_s: float, t_s: float) -> float:
        w0, t0 = self.mark
        if now_wall_s - w0 > self.window_s:
            self.value = (t_s - t0) / (now_wall_s - w0)
            self.mark = (now_wall_s, t_s)
        return self.value


@dataclass
class StepCounts:
    """Ticks stepped and the wall time spent waiting for commands (lockstep)."""

    ticks: int = 0
    wait_total_s: float = 0.0

    @property
    def wait_us_per_tick(self) -> float:
        return 1e6 * self.wait_total_s / self.ticks if self.ticks else float("nan")


class DiagnosticsSchedule:
    """When to publish /diagnostics: every ``period_s`` of wall time, and at once when
    the state they report changes (``key``: anything comparable that names it)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.sent_wall_s = -float("inf")
        self.key: object = None

    def due(self, now_wall_s: float, key: object) -> bool:
        return key != self.key or now_wall_s - self.sent_wall_s >= self.period_s

    def sent(self, now_wall_s: float, key: object) -> None:
        self.sent_wall_s, self.key = now_wall_s, key


Status = tuple[str, int, str, dict]
"""(name, level, message, values) of one diagnostic status."""


def with_events(statuses: Sequence[Status], events: Sequence[Status]) -> list[Status]:
    """The statuses with the events folded in, one status per name: an event's message
    replaces its status's, its values are added, the level is the worse of the two; an
    event of a name with no status is a status of its own."""
    out: dict[str, Status] = {st[0]: st for st in statuses}
    for name, level, message, values in events:
        if name in out:
            _, base_level, _, base_values = out[name]
            out[name] = (name, max(base_level, level), message, {**base_values, **values})
        else:
            out[name] = (name, level, message, dict(values))
    return list(out.values())


def fault_status(jammed: np.ndarray, t_s: float) -> tuple[int, str, dict]:
    """(level, message, values) of the fault status: which tethers are jammed (WARN
    while any is), ``jammed_J`` per tether (1-based)."""
    jammed = np.asarray(jammed, dtype=bool)
    values: dict[str, object] = {f"jammed_{j + 1}": bool(v) for j, v in enumerate(jammed)}
    values["jammed_count"] = int(jammed.sum())
    if not jammed.any():
        return OK, "no tether jammed", values
    which = ", ".join(str(j + 1) for j in np.flatnonzero(jammed))
    return WARN, f"jammed at t = {t_s:.6g} s: tether {which}", values


def run_values(*, case: str, snapshot, run_state: str, stop_reason: str | None,
               lockstep: bool, real_time_factor: float, counts: StepCounts,
               ahead_adopted: int, ahead_redone: int, ahead_errors: int) -> dict[str, object]:
    """Values of the stepping status: time, state, the Newton figures of the last step,
    pace, periods integrated ahead, elements per tether (1-based keys)."""
    s = snapshot
    values: dict[str, object] = {
        "case": case,
        "t_s": s.t_s,
        "run_state": run_state,
        "stop_reason": stop_reason or "none",
        "mode": "lockstep" if lockstep else "free_run",
        "newton_iterations": s.newton_iterations,
        "residual": s.residual,
        "constraint_violation_m": s.constraint_violation_m,
        "real_time_factor": real_time_factor,
        "ticks": counts.ticks,
        "lockstep_wait_us_per_tick": counts.wait_us_per_tick,
        "periods_integrated_ahead_adopted": ahead_adopted,
        "periods_integrated_ahead_redone": ahead_redone,
        "periods_integrated_ahead_errors": ahead_errors,
    }
    for j in range(len(s.element_count)):
        values[f"element_count_{j + 1}"] = int(s.element_count[j])
    return values


def run_message(run_state: str, stop_reason: str | None) -> str:
    return run_state if stop_reason is None else f"stopped: {stop_reason}"


def refusal_stall(*, lockstep: bool, running: bool, complete: bool, refused_since_tick: int,
                  last_refusal, t_s: float) -> str:
    """Why the run waits, if only refused commands came since this tick's state went out
    (e.g. all stamped in the future); "" otherwise. ``running``: started, not stopped."""
    if not (lockstep and running and refused_since_tick > 0 and not complete):
        return ""
    return (f"waiting at t = {t_s:.6g} s: {refused_since_tick} command(s) refused since "
            f"this state went out, last {last_refusal.kind}: {last_refusal.reason}")


def command_status(*, timed_out: bool, on_timeout: str, timeout_s: float,
                   last_command_age_s: float, stall: str, gate, refusal_kinds: Sequence[str],
                   max_torque_nm: float, max_thrust_n: float) -> tuple[int, str, dict]:
    """(level, message, values) of the commands status: timeouts, stalls on refused
    commands, and the gate's counts by kind of refusal."""
    level = WARN if timed_out or stall else OK
    if timed_out:
        held = "holding the last commands" if on_timeout == "hold" else "paused"
        message = (f"no commands for {last_command_age_s:.2f} s (timeout {timeout_s} s): "
                   f"{held}")
    else:
        message = "commands ok"
    if stall:
        message = stall if message == "commands ok" else f"{message}; {stall}"
    values: dict[str, object] = {
        "command_timeout_s": timeout_s,
        "last_command_age_s": last_command_age_s,
        "on_command_timeout": on_timeout,
        "commands_accepted": gate.accepted,
        "commands_refused": gate.refused_total,
        "max_torque_nm": max_torque_nm,
        "max_thrust_n": max_thrust_n,
    }
    for kind in refusal_kinds:
        values[f"refused_{kind}"] = gate.refused[kind]
    return level, message, values
