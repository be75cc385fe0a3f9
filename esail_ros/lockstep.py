"""The simulator node's lockstep logic, without ROS: which commands answer which tick,
and a period integrated ahead while the commands travel.

`TickCommands` holds the torque and thrust received for the current control tick
(matched by their stamp, in integer nanoseconds) and the latest of each whatever
their stamp. `CommandWatchdog` says when the commands are late (wall clock).

`SpeculativeStepper` hides the round trip to the controller. When the state of
tick k goes out, it starts integrating period k on a fork of the simulation in a
worker thread, holding the commands it *predicts* the controller will send (the
same pure law on the same message). When the real commands arrive it compares
them bit for bit with the prediction: equal, it adopts the fork; different (another
controller, a jam in between), it throws the fork away and integrates with the real
commands. Either way the state after the period is exactly that of a plain
``sim.advance(torque, thrust)`` with the commands received: only the wall time
changes. The integrator releases the GIL, so the worker runs beside the executor.

The worker is one thread of its own, handed each period through a queue and two locks
(a lock, not an Event, signals the entry into the kernel).
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Callable

import numpy as np

from .simulation import Simulation

#: GIL switch interval while a period is integrated ahead, s. The worker needs the GIL
#: for a moment to start a period and to leave the compiled kernel; while the main
#: thread runs Python (publishing), CPython lets it wait up to the switch interval
#: (5 ms by default). Measured at a 0.05 s control period (Case E, recorder on): the
#: ROS/batch ratio went from 2.26 to 1.88 with 50 µs.
GIL_SWITCH_INTERVAL_S = 5e-5
#: Longest wait for the worker to enter the kernel after a period is handed to it, s.
HANDSHAKE_TIMEOUT_S = 0.01
#: After this many wrong predictions in a row the stepper stops predicting ...
MISSES_BEFORE_BACKOFF = 8
#: ... for this many ticks, then tries again (a foreign controller costs no CPU).
BACKOFF_TICKS = 500


class TickCommands:
    """Torque and thrust commands of the current control tick, matched by stamp."""

    def __init__(self) -> None:
        self.tick_ns: int | None = None
        self.torque: np.ndarray | None = None  # stamped with tick_ns
        self.thrust: np.ndarray | None = None
        self.latest_torque = np.zeros(3)
        self.latest_thrust: np.ndarray | None = None

    def new_tick(self, tick_ns: int) -> None:
        """The state of tick `tick_ns` went out: forget the commands of the last tick."""
        if tick_ns != self.tick_ns:
            self.tick_ns = int(tick_ns)
            self.torque = self.thrust = None

    def offer(self, kind: str, stamp_ns: int, value: np.ndarray) -> bool:
        """A command arrived ("torque" or "thrust"). Returns True if it is for this tick."""
        current = self.tick_ns is not None and int(stamp_ns) == self.tick_ns
        if kind == "torque":
            self.latest_torque = value
            if current:
                self.torque = value
        elif kind == "thrust":
            self.latest_thrust = value
            if current:
                self.thrust = value
        else:
            raise ValueError(f"unknown command kind {kind!r}")
        return current

    @property
    def complete(self) -> bool:
        """Both commands of this tick are in."""
        return self.torque is not None and self.thrust is not None

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """The commands of this tick (both must be in); clears them."""
        if not self.complete:
            raise RuntimeError("the commands of this tick are not complete")
        out = (self.torque, self.thrust)
        self.torque = self.thrust = None
        return out

    def latest(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The last torque and thrust received, whatever tick they answered (hold)."""
        return self.latest_torque, self.latest_thrust


class RateSchedule:
    """The control ticks at which a topic of ``rate_hz`` (simulation time) is due.

    A tick within a quarter period of the next instant publishes it (so 20 Hz on a
    0.01 s tick publishes every fifth tick, without drift); ``rate_hz`` 0 means every
    tick.
    """

    def __init__(self, rate_hz: float, tick_s: float, start_s: float = 0.0) -> None:
        self.rate_hz = float(rate_hz)
        self.tolerance_s = 0.25 * float(tick_s)
        self.next_s = float(start_s)

    def due(self, t_s: float, force: bool = False) -> bool:
        """Whether to publish at tick `t_s` (always if `force`); moves past it if so."""
        if self.rate_hz == 0:
            return True
        if not (force or t_s >= self.next_s - self.tolerance_s):
            return False
        while self.next_s <= t_s + self.tolerance_s:
            self.next_s += 1.0 / self.rate_hz
        return True


class Pacer:
    """Lockstep at most ``real_time_factor`` times real time (0: as fast as it computes).

    A tick is due when the wall clock (s, any monotonic origin) has caught up with its
    simulated time (s) divided by the factor, counted from an anchor. A tick that comes
    later than one period behind its due time re-anchors the schedule there, so that
    after a pause, a hold or a slow stretch the run goes on at the factor instead of
    racing to catch up.
    """

    def __init__(self, real_time_factor: float, tick_s: float) -> None:
        self.real_time_factor = float(real_time_factor)
        self.tick_wall_s = (float(tick_s) / self.real_time_factor
                            if self.real_time_factor > 0 else 0.0)
        self.anchor: tuple[float, float] | None = None  # (wall s, sim s)

    def wait_s(self, now_s: float, t_s: float) -> float:
        """Wall seconds until the tick at simulated time ``t_s`` is due (0: now)."""
        if self.real_time_factor <= 0:
            return 0.0
        if self.anchor is None:
            self.anchor = (now_s, t_s)
            return 0.0
        wall0, t0 = self.anchor
        wait = wall0 + (t_s - t0) / self.real_time_factor - now_s
        if wait < -self.tick_wall_s:
            self.anchor = (now_s, t_s)  # behind: from here on, not catching up
            return 0.0
        return max(wait, 0.0)


class CommandWatchdog:
    """When commands are late, on the wall clock (s, any monotonic origin).

    In lockstep a timeout runs from the last state sent (the commands answer it); in
    free run from the last command received. Before any command a lockstep run only
    reports, once, that no controller has answered: it keeps waiting, holds nothing.
    """

    def __init__(self, timeout_s: float, lockstep: bool, now_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.lockstep = bool(lockstep)
        self.reset(now_s)

    def reset(self, now_s: float) -> None:
        """A new run: nothing received yet."""
        self.commands_seen = False
        self.timed_out = False
        self.no_controller_reported = False
        self.state_sent_s = now_s
        self.last_command_s = now_s

    def state_sent(self, now_s: float) -> None:
        self.state_sent_s = now_s

    def command_received(self, now_s: float) -> None:
        self.commands_seen = True
        self.last_command_s = now_s

    def rearm(self, now_s: float) -> None:
        """Start the clock again (after a pause: no timeout for the time paused)."""
        self.state_sent_s = self.last_command_s = now_s

    def resumed(self) -> None:
        """The commands are back after a timeout."""
        self.timed_out = False

    def last_command_age_s(self, now_s: float) -> float:
        return now_s - self.last_command_s

    def check(self, now_s: float) -> tuple[str, float] | None:
        """("no_controller" | "timed_out", seconds waited) when one starts, else None."""
        if not self.commands_seen:
            waited = now_s - self.state_sent_s
            if self.lockstep and not self.no_controller_reported and waited > self.timeout_s:
                self.no_controller_reported = True
                return "no_controller", waited
            return None
        if self.timed_out:
            return None
        waited = now_s - (self.state_sent_s if self.lockstep else self.last_command_s)
        if waited > self.timeout_s:
            self.timed_out = True
            return "timed_out", waited
        return None


class _Entered:
    """The worker's signal that it entered the compiled kernel (`Simulation.before_kernel`,
    called before each kernel call of a period: the first one counts): a lock released
    once per period."""

    __slots__ = ("_lock", "_armed")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._lock.acquire()
        self._armed = False

    def arm(self) -> None:
        """Before a period is handed over (the lock is held: at start, or taken by the
        last `wait`, or released late by a worker that the last wait gave up on)."""
        self._lock.acquire(blocking=False)
        self._armed = True

    def __call__(self) -> None:
        if self._armed:
            self._armed = False
            self._lock.release()

    def wait(self, timeout_s: float) -> bool:
        return self._lock.acquire(timeout=timeout_s)


class _Worker:
    """One thread integrating the periods handed to it, one at a time."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done = threading.Lock()
        self._done.acquire()
        self._result: tuple = (None, None)
        self._thread = threading.Thread(target=self._run, name="esail-ahead", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            fork, torque, thrust = job
            try:
                fork.advance(torque_body_nm=torque, thrust_n=thrust)
                self._result = (fork, None)
            except Exception as exc:  # noqa: BLE001 - reported by result(), never lost
                self._result = (fork, exc)
            del job, fork
            self._done.release()

    def submit(self, fork: Simulation, torque: np.ndarray, thrust: np.ndarray) -> None:
        self._jobs.put((fork, torque, thrust))

    def result(self) -> tuple[Simulation, Exception | None]:
        """Wait for the period handed over last: (its fork, the exception it raised)."""
        self._done.acquire()
        out, self._result = self._result, (None, None)
        return out

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join()


class SpeculativeStepper:
    """Advances `sim` one control period, integrating ahead on predicted commands.

    Parameters
    ----------
    sim : the simulation (advanced in place; a fork's state is adopted into it).
    predict : ``predict() -> (torque, thrust)``, the commands expected for the current
      state; None disables speculation.
    """

    def __init__(self, sim: Simulation,
                 predict: Callable[[], tuple[np.ndarray, np.ndarray]] | None) -> None:
        self.sim = sim
        self.predict = predict
        self._worker: _Worker | None = None
        self._switch_interval_s = sys.getswitchinterval()
        if predict is not None:
            self._worker = _Worker()
            sys.setswitchinterval(min(self._switch_interval_s, GIL_SWITCH_INTERVAL_S))
        self._entered = _Entered()
        self._ahead = False  # a period is with the worker
        self._predicted: tuple[np.ndarray, np.ndarray] | None = None
        self._valid = False
        self.reset_counters()

    def reset_counters(self) -> None:
        """Zero the figures (hits, misses, worker errors) and the back-off."""
        self.hits = 0
        self.misses = 0
        self.worker_errors = 0
        self.last_worker_error: str | None = None
        self._misses_in_row = 0
        self._backoff_left = 0

    # ------------------------------------------------------------ prediction
    def start_ahead(self) -> None:
        """The state of this tick went out: integrate the period ahead on a fork."""
        self.discard()
        if self._worker is None or self.sim.finished:
            return
        if self._backoff_left > 0:
            self._backoff_left -= 1
            return
        torque, thrust = self.predict()
        torque = np.array(torque, dtype=float)
        thrust = np.array(thrust, dtype=float)
        fork = self.sim.fork()
        self._entered.arm()
        fork.before_kernel = self._entered
        self._predicted = (torque, thrust)
        self._valid = True
        self._ahead = True
        self._worker.submit(fork, torque, thrust)
        # Hand the GIL over until the worker is in the compiled kernel: otherwise it
        # waits for the GIL while this thread publishes (measured: ~0.9 ms late; without
        # this wait, composed Case E 30 s: 7.5-9.9 s wall against 6.6-8.5 s with it).
        self._entered.wait(HANDSHAKE_TIMEOUT_S)

    def _collect(self) -> Simulation | None:
        """The fork integrated ahead, or None if the worker raised (counted, kept in
        `last_worker_error`; the period is then integrated in this thread)."""
        self._ahead = False
        fork, exc = self._worker.result()
        fork.before_kernel = None
        if exc is not None:
            self.worker_errors += 1
            self.last_worker_error = f"{type(exc).__name__}: {exc}"
            return None
        return fork

    def invalidate(self) -> None:
        """The simulation's state changed under the fork (a jam, a reset): don't adopt it."""
        self._valid = False

    def discard(self) -> None:
        """Drop the period integrated ahead, if any (waits for the worker)."""
        self._predicted = None
        self._valid = False
        if self._ahead:
            self._collect()

    # ------------------------------------------------------------ stepping
    def advance(self, torque: np.ndarray, thrust: np.ndarray | None) -> bool:
        """Advance one period holding (torque, thrust). Returns True if the period
        integrated ahead was adopted (its commands were these, bit for bit)."""
        ahead, predicted, valid = self._ahead, self._predicted, self._valid
        self._predicted, self._valid = None, False
        if ahead:
            fork = self._collect()
            if (fork is not None and valid and thrust is not None
                    and _same_bits(predicted[0], torque) and _same_bits(predicted[1], thrust)):
                self.sim.adopt(fork)
                self.hits += 1
                self._misses_in_row = 0
                return True
            self.misses += 1
            self._misses_in_row += 1
            if self._misses_in_row >= MISSES_BEFORE_BACKOFF:
                self._misses_in_row = 0
                self._backoff_left = BACKOFF_TICKS
        self.sim.advance(torque_body_nm=torque, thrust_n=thrust)
        return False

    def close(self) -> None:
        """Stop the worker thread and restore the GIL switch interval."""
        self.discard()
        if self._worker is not None:
            self._worker.close()
            self._worker = None
            sys.setswitchinterval(self._switch_interval_s)


def _same_bits(expected: np.ndarray, value: np.ndarray) -> bool:
    """Bit-identical float64 arrays (array_equal would take -0.0 for 0.0)."""
    got = np.asarray(value, dtype=float)
    return got.shape == expected.shape and got.tobytes() == expected.tobytes()
