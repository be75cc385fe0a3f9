"""The one stepping loop shared by the batch runner and the simulator node.

`Simulation.advance()` integrates one control period: with the control law inside the
integrator ("continuous"), or holding a torque and thrust over the period ("sampled":
computed here from the sampled PD law; "external": given by the caller, e.g. the ROS
controller; "off": zero torque). Element division, jams, step-halving retries and the
stop conditions (end time, wrap, failed step) are handled here, once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .control.laws import (
    SampledPD,
    continuous_pd,
    feedback_thrust_law,
    jam_schedule,
    thrust_command_n,
)
from .control.thrust import feedback_thrust_from_state
from .integrator.gauss import (
    CONTROL_HELD,
    CONTROL_SAMPLED,
    DIVISION_TOLERANCE_M,
    FAIL_REASONS,
    STATUS_END,
    PeriodPlan,
    _zero_stats,
    add_stats,
    advance_interval,
    advance_periods,
    advance_steps,
    allocate_memory,
    allocate_step_work,
    copy_memory,
    kernel_state,
    new_stats,
)
from .integrator.held import HeldBinder
from .integrator.sampling import NO_OUTPUTS, OutputSeries, sample_outputs
from .integrator.tableaux import gauss_legendre
from .model import kernels
from .model.kernels import (
    Controls,
    KernelSetup,
    NewtonSettings,
    StageTableau,
    StepControl,
    hub_mass_and_inertia,
    model_constants,
)
from .model.outputs import (
    TetherOutputs,
    constraint_violation,
    hub_quaternion_xyzw,
    node_positions_body,
    tether_outputs,
)
from .model.parameters import ModelParameters
from .model.tether import SystemState, anchor_frames, divide_first_element, initial_state

CONTROL_MODES = ("continuous", "sampled", "external", "off")


#: the setup, Newton memory and step work that the integrator's entries take, bound in
#: one record (`integrator.held`): a call from Python, once a period in the ROS node,
#: unboxes one pointer instead of ~150 arrays
_held = HeldBinder()


def conservative(params: ModelParameters, control: str) -> bool:
    """True when nothing in the configuration does work on the system, so that its
    energy (`outputs.energy_j`) is conserved and the energy guard applies (docs/model.md
    §18): no Sun (`sun_gravity: false`: the energy has no gravitational potential), no
    attitude control (`control` off: continuous, sampled and external control apply a
    torque), no thrust (the constant law with `thrust_n` 0; the feedback law thrusts),
    no reeling (`deploy_speed_m_s` 0, hence no deployment and no element division). The
    model has no damping and no other external force. The kernels also check, per step,
    that the commands and reel rates are zero (a caller may pass commands in any mode)."""
    return (not params.sun_gravity and control == "off" and params.thrust_law == "constant"
            and params.thrust_n == 0.0 and params.deploy_speed_m_s == 0.0)


def _step_control(params: ModelParameters, nodes: np.ndarray, control: str) -> StepControl:
    """The kernels' step-control record: tolerances, guards and the start extrapolation
    (the Lagrange basis of the stage nodes c at τ = 0)."""
    s = nodes.shape[0]
    basis = np.array([np.prod([(0.0 - nodes[j]) / (nodes[i] - nodes[j])
                               for j in range(s) if j != i]) for i in range(s)])
    zero = np.zeros((1, 1))
    return StepControl(
        adaptive=params.step_control == "adaptive", rtol=float(params.rtol),
        atol_m=float(params.atol_m), atol_rad=float(params.atol_rad),
        dt_min_s=float(params.dt_min_s),
        dt_max_s=float(params.dt_max_s or params.control_period_s),
        guards=bool(params.step_guards), strain_jump_max=float(params.strain_jump_max),
        predictor_distance_max=float(params.predictor_distance_max),
        conservative=conservative(params, control),
        energy_jump_max=float(params.energy_jump_max),
        event_fraction_min=float(params.event_fraction_min),
        extrapolate_to_start=basis,
        start_tableau=StageTableau(A=zero, A2=zero.copy(), b=np.ones(1), c=np.zeros(1),
                                   bA=np.zeros(1)))


@dataclass
class Snapshot:
    """What the outside sees of the state at one instant (SI units, body frame
    `esail_body` for node positions and ω). See docs/ARCHITECTURE.md."""

    t_s: float
    hub_position_m: np.ndarray
    hub_velocity_mps: np.ndarray
    hub_euler_rad: np.ndarray
    hub_quaternion_xyzw: np.ndarray
    hub_omega_radps: np.ndarray
    hub_mass_kg: float
    node_position_body_m: np.ndarray
    node_position_m: np.ndarray
    node_velocity_mps: np.ndarray
    node_p_m: np.ndarray
    node_tether: np.ndarray
    node_index: np.ndarray
    node_tension_n: np.ndarray
    deployed_length_m: np.ndarray
    reel_rate_mps: np.ndarray
    tension_hub_n: np.ndarray
    tension_remote_unit_n: np.ndarray
    libration_in_plane_rad: np.ndarray
    libration_out_of_plane_rad: np.ndarray
    libration_in_plane_rate_radps: np.ndarray
    libration_out_of_plane_rate_radps: np.ndarray
    remote_unit_spin_rate_radps: np.ndarray
    element_count: np.ndarray
    jammed: np.ndarray
    newton_iterations: int
    residual: float
    constraint_violation_m: float
    control_torque_body_nm: np.ndarray
    thrust_n: np.ndarray
    stop_reason: str | None = None
    extra: dict = field(default_factory=dict)


class Simulation:
    """The E-sail deployment simulation, advanced one control period at a time.

    Parameters
    ----------
    params : validated model parameters.
    control : "continuous" | "sampled" | "external" | "off"; default params.control.
    """

    def __init__(self, params: ModelParameters, control: str | None = None) -> None:
        control = control or params.control
        if control not in CONTROL_MODES:
            raise ValueError(f"control must be one of {CONTROL_MODES}, got {control!r}")
        self.params = params
        self.control = control
        self.tableau = gauss_legendre(params.stages)
        self.control_period_s = params.control_period_s
        self.steps_per_period = max(1, int(round(params.control_period_s / params.dt_s)))
        self.dt_s = params.control_period_s / self.steps_per_period
        self._continuous_law = continuous_pd(params)
        self._sampled_law = SampledPD(params)
        self._thrust_law = feedback_thrust_law(params)
        self._frames = anchor_frames(params)
        self._anchor = params.anchor_positions_body_m
        A = self.tableau.A
        self.adaptive = params.step_control == "adaptive"
        #: the kernels' record of everything that no step changes (see model/kernels.py)
        self.setup = KernelSetup(
            tableau=StageTableau(A=A, A2=A @ A, b=self.tableau.b, c=self.tableau.c,
                                 bA=self.tableau.b @ A),
            model=model_constants(params),
            law=self._continuous_law,
            continuous_control=control == "continuous",
            newton=NewtonSettings(tolerance=float(params.newton_tolerance),
                                  max_iterations=int(params.newton_max_iterations),
                                  jacobian_reuse_steps=int(params.jacobian_reuse_steps)),
            step_control=_step_control(params, self.tableau.c, control),
        )
        self._plan = PeriodPlan(
            control_mode=CONTROL_SAMPLED if control == "sampled" else CONTROL_HELD,
            sampled_law=self._sampled_law, thrust_law=self._thrust_law,
            steps_per_period=self.steps_per_period,
            dt_s=self.dt_s, control_period_s=self.control_period_s,
            end_time_s=float(params.end_time_s))
        self._Ls = params.standard_lengths_m
        #: called (no arguments) right before each compiled integrator call, or None
        self.before_kernel: Callable[[], None] | None = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial state of the case."""
        self.state: SystemState = initial_state(self.params)
        self.jammed = np.zeros(self.params.tether_count, dtype=bool)
        self._pending_jams = sorted(jam_schedule(self.params), key=lambda jt: jt[1])
        self.stop_reason: str | None = None
        #: why a step failed (with stop_reason step_failed), else ""
        self.stop_detail = ""
        self.divisions = 0
        self.last_torque_body_nm = np.zeros(3)
        self.last_thrust_n = self.case_thrust_n()
        #: Newton statistics of the run and of the last control period (STEP_STATS)
        self.stats = new_stats()
        self._period_stats = new_stats()
        self._period_index = 0
        self.halvings = 0
        self._new_layout()

    def _new_layout(self) -> None:
        """Memory and scratch for the current node layout (at reset and on division):
        the next step evaluates a fresh Jacobian and predicts without extrapolation."""
        s, nodes = self.params.stages, self.state.x.shape[0]
        self._memory = allocate_memory(s, nodes, self.params.tether_count,
                                       self.params.jacobian_reuse_steps)
        self._work = allocate_step_work(s, nodes, self.params.tether_count)
        #: a StepWork no one uses, for the next fork (`adopt` leaves the one it replaces)
        self._spare_work = None
        #: the NewtonMemory `adopt` replaced, whose arrays the next fork copies into
        self._spare_memory = None

    #: The attributes that advance(), jam() and reset() change: fork() copies them,
    #: adopt() takes them over; everything else is set up once and only read.
    EVOLVING = ("state", "jammed", "_pending_jams", "stop_reason", "stop_detail", "divisions",
                "last_torque_body_nm", "last_thrust_n", "stats", "_period_stats",
                "_period_index", "halvings", "_memory")

    def fork(self) -> Simulation:
        """An independent copy of the evolving state that shares the immutable setup.

        Advancing the fork leaves this simulation untouched (it has its own scratch
        arrays): the lockstep simulator integrates a period ahead on a fork while it
        waits for the commands, then `adopt`s it or throws it away.
        """
        other = object.__new__(type(self))  # copy.copy's result, in a fraction of its time
        mine, theirs = self.__dict__, other.__dict__
        theirs.update(mine)
        theirs["before_kernel"] = None
        spare_memory, self._spare_memory = self._spare_memory, None
        theirs["_spare_memory"] = None
        for name in self.EVOLVING:
            value = mine[name]
            kind = type(value)
            if kind is np.ndarray or kind is SystemState:
                value = value.copy()
            elif kind is list:
                value = list(value)  # of immutable tuples
            elif name == "_memory":
                value = copy_memory(value, into=spare_memory)
            theirs[name] = value
        # scratch of its own: the spare one if it fits this layout (StepWork keeps nothing
        # between calls), else new; a fork per control period would otherwise allocate
        # ~50 arrays each time
        spare, self._spare_work = self._spare_work, None
        other._spare_work = None
        if spare is None or spare.du_a.shape != self._work.du_a.shape:
            spare = allocate_step_work(self.params.stages, self.state.x.shape[0],
                                       self.params.tether_count)
        other._work = spare
        return other

    def adopt(self, other: Simulation) -> None:
        """Take over the evolving state of `other`, a fork of this simulation."""
        if other.params is not self.params:
            raise ValueError("adopt() takes a fork of this simulation")
        replaced = self._memory
        for name in self.EVOLVING:
            setattr(self, name, getattr(other, name))
        self._spare_work, self._work = self._work, other._work
        self._spare_memory = replaced if replaced is not self._memory else None

    @property
    def t_s(self) -> float:
        return self.state.t_s

    @property
    def finished(self) -> bool:
        return self.stop_reason is not None

    def jam(self, tether_index: int) -> None:
        """Jam tether `tether_index` (0-based) now: its reel stops, its thrust goes off."""
        m = self.params.tether_count
        if not 0 <= int(tether_index) < m:
            raise ValueError(f"tether index {tether_index} out of range 0..{m - 1}")
        self.jammed[int(tether_index)] = True
        self.state.pdot[int(tether_index)] = 0.0
        # the transport terms changed: a fresh Jacobian for the next step
        self._memory.jacobian_age[0] = self.params.jacobian_reuse_steps

    # ------------------------------------------------------------------ stepping
    def advance(self, torque_body_nm: np.ndarray | None = None,
                thrust_n: np.ndarray | None = None) -> None:
        """Integrate one control period, holding the commands (zero-order hold).

        In "continuous" mode the torque comes from the PD law at every stage and the
        torque argument is ignored. In "sampled" mode missing commands are computed
        from the sampled law at the period's start; in "external" mode missing
        commands keep their last value; in "off" mode the torque is zero.
        """
        if self.finished:
            return
        st = self.state
        if self.control == "sampled" and torque_body_nm is None:
            torque_body_nm = self._sampled_law.torque_body_nm(
                st.t_s, st.hub[6:9], st.hub[9:12], st.hub[0:3])
        if thrust_n is None:
            thrust_n = (self.last_thrust_n if self.control == "external"
                        else self.case_thrust_n())
        if torque_body_nm is None:
            torque_body_nm = (self.last_torque_body_nm if self.control == "external"
                              else np.zeros(3))
        if self.control in ("continuous", "off"):
            torque_body_nm = np.zeros(3)
        thrust = np.where(self.jammed, 0.0, np.asarray(thrust_n, dtype=float))
        self.last_torque_body_nm = np.asarray(torque_body_nm, dtype=float).copy()
        self.last_thrust_n = thrust
        _zero_stats(self._period_stats)  # compiled: ~1 us, `[:] = 0` costs ~20
        self._period_index += 1
        self._finish_period(self.steps_per_period)

    def advance_periods(self, n_periods: int, outputs: OutputSeries | None = None) -> int:
        """Integrate up to n_periods control periods with the case's own commands, in
        compiled code: the same result, bit for bit, as n_periods calls of advance()
        without arguments (continuous, sampled and off control; external control and
        jam times fall back to advance()). Returns the periods integrated (fewer at a
        stop, or when the rows of `outputs` are full).

        outputs : an `OutputSeries` (integrator/sampling.py): at the end of every period
            it samples, whether the compiled loop or Python finished that period, the
            outputs are written into its next row (the values of `snapshot()`).
        """
        done_total = 0
        while done_total < n_periods and not self.finished and not (
                outputs is not None and outputs.rows[0] >= outputs.t.shape[0]):
            periods = n_periods - done_total
            if self.control == "external" or self._pending_jams:
                if self._pending_jams:
                    t_jam = self._pending_jams[0][1]
                    periods = min(periods, int((t_jam - self.state.t_s)
                                               // self.control_period_s))
                if self.control == "external" or periods <= 0:
                    self.advance()  # the period with the jam, or external commands
                    done_total += 1
                    self._sample_if_due(outputs)
                    continue
            done_total += self._compiled_periods(periods, outputs)
        return done_total

    @property
    def period_index(self) -> int:
        """Control periods begun since the reset (the current one counts once begun)."""
        return self._period_index

    def sample_outputs(self, outputs: OutputSeries) -> None:
        """Write the outputs of the current state into the next row of `outputs` (the
        compiled sampler the period loop calls; the values of `snapshot()`)."""
        st = self.state
        sample_outputs(self.setup, kernel_state(st), self.last_thrust_n,
                       self.last_torque_body_nm, self.jammed, self._period_stats,
                       float(st.t_s), outputs)

    def _sample_if_due(self, outputs: OutputSeries | None) -> None:
        """After a period that Python finished: sample it if `outputs` samples its end
        (not a run that stopped inside it)."""
        if (outputs is not None and outputs.every > 0
                and self.stop_reason in (None, "end_time")
                and self._period_index % outputs.every == outputs.phase
                and self.state.t_s == self._period_index * self.control_period_s):
            self.sample_outputs(outputs)

    def _held_records(self):
        """The setup, Newton memory and step work bound for the integrator's entries."""
        return _held(self.setup, self._memory, self._work)

    def _compiled_periods(self, n_periods: int, outputs: OutputSeries | None = None) -> int:
        thrust = thrust_command_n(self.params, self.jammed)  # zero for a jammed tether
        st = self.state
        if self.before_kernel is not None:
            self.before_kernel()
        status, periods, steps_in, t, torque = advance_periods(
            self._held_records(), self._plan, kernel_state(st),
            thrust, self.jammed, st.t_s, self._period_index, n_periods, self.stats,
            self._period_stats, NO_OUTPUTS if outputs is None else outputs)
        st.t_s = t
        self.last_thrust_n = thrust
        self.last_torque_body_nm = torque.copy() if self.control == "sampled" else np.zeros(3)
        if status == STATUS_END:
            self._period_index += periods
            self.stop_reason = "end_time"
            return periods
        if status == kernels.STATUS_OK:
            self._period_index += periods
            return periods
        # an event inside period periods + 1: handle it and finish that period here
        self._period_index += periods + 1
        self._handle(status, self.dt_s, thrust, self.last_torque_body_nm)
        if not self.finished:
            self._finish_period(self.steps_per_period - steps_in - (
                1 if status == kernels.STATUS_FAILED and not self.adaptive else 0))
            self._sample_if_due(outputs)
        return periods + 1

    def _finish_period(self, steps_left: int) -> None:
        """Run the remaining steps of the current period (jams inside it included) and
        land on its end."""
        thrust = self.last_thrust_n
        t_end_period = self._period_index * self.control_period_s
        if self.adaptive:
            self._finish_period_adaptive(t_end_period)
            steps_left = 0
        while steps_left > 0 and not self.finished:
            n = steps_left
            jam_now = None
            if self._pending_jams:
                j, t_jam = self._pending_jams[0]
                k_jam = int(round((t_jam - self.state.t_s) / self.dt_s))
                if k_jam <= 0:
                    self._pending_jams.pop(0)
                    self.jam(j)
                    thrust = np.where(self.jammed, 0.0, thrust)
                    self.last_thrust_n = thrust
                    continue
                if k_jam < n:
                    n, jam_now = k_jam, j
            done = self._run_steps(n, self.dt_s, thrust, self.last_torque_body_nm)
            steps_left -= done
            if jam_now is not None and done == n and not self.finished:
                continue
        if not self.finished:
            # land exactly on the period boundary (no accumulation of dt round-off)
            self.state.t_s = t_end_period
            if self.state.t_s >= self.params.end_time_s - 0.5 * self.dt_s:
                self.stop_reason = "end_time"

    def _finish_period_adaptive(self, t_end_period: float) -> None:
        """Adaptive steps to the period's end, landing on the jam times inside it."""
        while not self.finished and self.state.t_s < t_end_period:
            t_stop = t_end_period
            if self._pending_jams:
                j, t_jam = self._pending_jams[0]
                if t_jam <= self.state.t_s + 1e-12 * max(1.0, abs(t_jam)):
                    self._pending_jams.pop(0)
                    self.jam(j)
                    self.last_thrust_n = np.where(self.jammed, 0.0, self.last_thrust_n)
                    continue
                t_stop = min(t_stop, t_jam)
            st = self.state
            if self.before_kernel is not None:
                self.before_kernel()
            stats = new_stats()
            status, t = advance_interval(
                self._held_records(), kernel_state(st),
                Controls(self.last_thrust_n, self.last_torque_body_nm), st.t_s, t_stop,
                stats)
            st.t_s = t
            add_stats(self.stats, stats)
            add_stats(self._period_stats, stats)
            self._handle(status, 0.0, self.last_thrust_n, self.last_torque_body_nm)

    def _run_steps(self, n_steps: int, dt: float, thrust: np.ndarray,
                   torque: np.ndarray) -> int:
        """Run up to n_steps steps; handle division, wrap and failure. Returns steps done."""
        done_total = 0
        while done_total < n_steps and not self.finished:
            status, done = self._kernel(n_steps - done_total, dt, thrust, torque)
            done_total += done
            if self._handle(status, dt, thrust, torque):
                done_total += 1
        return done_total

    def _handle(self, status: int, dt: float, thrust: np.ndarray,
                torque: np.ndarray) -> bool:
        """React to a kernel status; True if a failed step was redone by halving."""
        if status == kernels.STATUS_DIVIDE:
            self._divide_ready_tethers()
        elif status == kernels.STATUS_WRAP:
            self.stop_reason = "wrap"
        elif status == kernels.STATUS_FAILED:
            if self.adaptive or not self._retry_halved(dt, thrust, torque,
                                                       self.params.max_step_halvings):
                self.stop_reason = "step_failed"
                reason = FAIL_REASONS[int(self._memory.fail_reason[0])]
                self.stop_detail = f"{reason} at t = {self.state.t_s:.6f} s" + (
                    f" with steps down to dt_min_s = {self.params.dt_min_s:g} s"
                    if self.adaptive else
                    f" (dt {dt:g} s halved {self.params.max_step_halvings} times)")
                return False
            return True
        return False

    def _retry_halved(self, dt: float, thrust: np.ndarray, torque: np.ndarray,
                      levels: int) -> bool:
        """Redo one step of size dt as two of dt/2, recursively up to `levels` times."""
        if levels <= 0:
            return False
        self.halvings += 1
        for _ in range(2):
            status, done = self._kernel(1, 0.5 * dt, thrust, torque)
            if status == kernels.STATUS_FAILED:
                if not self._retry_halved(0.5 * dt, thrust, torque, levels - 1):
                    return False
            elif status == kernels.STATUS_WRAP:
                self.stop_reason = "wrap"
                return True
            elif status == kernels.STATUS_DIVIDE:
                self._divide_ready_tethers()
        return True

    def _divide_ready_tethers(self) -> None:
        """Insert a node in every tether whose variable-length element reached L_max."""
        divided = False
        for j in range(self.state.tether_count):
            n1 = self.state.node_start[j]
            if (self.state.p[n1 + 1] - self.state.p[n1]
                    >= self.setup.model.division_length_m[j] - DIVISION_TOLERANCE_M):
                self.state = divide_first_element(self.state, j, self._Ls[j])
                self.divisions += 1
                divided = True
        if divided:
            self._new_layout()

    def _kernel(self, n_steps: int, dt: float, thrust: np.ndarray, torque: np.ndarray):
        st = self.state
        if self.before_kernel is not None:
            self.before_kernel()  # e.g. a thread handshake: the kernel releases the GIL
        stats = new_stats()
        status, done = advance_steps(
            self._held_records(), kernel_state(st),
            Controls(thrust, torque), st.t_s, dt, n_steps, stats)
        st.t_s = st.t_s + done * dt
        add_stats(self.stats, stats)
        add_stats(self._period_stats, stats)
        return status, done

    def case_thrust_n(self) -> np.ndarray:
        """Thrust per tether (N) the case's own law commands now: `thrust_n` (constant
        law) or the feedback law on the current state (docs/model.md §17); zero for a
        jammed tether."""
        if not self._thrust_law.feedback:
            return thrust_command_n(self.params, self.jammed)
        st = self.state
        return feedback_thrust_from_state(self._thrust_law, self.setup.model, st.hub, st.x,
                                          st.v, st.p, st.pdot, st.node_start,
                                          st.node_count, self.jammed)

    # ------------------------------------------------------------------ outputs
    def tether_outputs(self) -> TetherOutputs:
        """Libration, lengths and tensions of the current state (what the state topics
        carry; `snapshot` holds the same values)."""
        return tether_outputs(self.params, self.state, self._frames)

    def control_torque_now(self) -> np.ndarray:
        """The control torque acting now (body, N m): the PD law in continuous mode."""
        st = self.state
        if self.control == "continuous":
            return self._continuous_law.torque_body_nm(st.t_s, st.hub[6:9], st.hub[9:12],
                                                       st.hub[0:3])
        return self.last_torque_body_nm.copy()

    def constraint_violation_m(self) -> float:
        """max_j |x₁,j − T_b2g(Θ) X_anc,j| (m): C1 on the stored moving nodes."""
        st = self.state
        return float(constraint_violation(self.setup.model.anchor_body_m, st.hub, st.x,
                                          st.node_start))

    def snapshot(self) -> Snapshot:
        """Outputs of the current state (see Snapshot)."""
        st = self.state
        out = self.tether_outputs()
        node_tether = np.repeat(np.arange(st.tether_count), st.node_count)
        node_index = np.concatenate([np.arange(c) for c in st.node_count])
        node_tension = np.empty(st.x.shape[0])
        for j, T in enumerate(out.element_tension_n):
            sl = st.nodes_of(j)
            nt = np.empty(T.size + 1)
            nt[0], nt[-1] = T[0], T[-1]
            nt[1:-1] = 0.5 * (T[:-1] + T[1:])
            node_tension[sl] = nt
        ps = self._period_stats
        # the integrator's own hub mass and inertia (kernels.hub_mass_and_inertia)
        mass, inertia = hub_mass_and_inertia(self.setup.model, st.p[st.node_start],
                                             st.p1_initial)
        return Snapshot(
            t_s=st.t_s,
            hub_position_m=st.hub[0:3].copy(),
            hub_velocity_mps=st.hub[3:6].copy(),
            hub_euler_rad=st.hub[6:9].copy(),
            hub_quaternion_xyzw=hub_quaternion_xyzw(st),
            hub_omega_radps=st.hub[9:12].copy(),
            hub_mass_kg=float(mass),
            node_position_body_m=node_positions_body(st),
            node_position_m=st.x.copy(),
            node_velocity_mps=st.v.copy(),
            node_p_m=st.p.copy(),
            node_tether=node_tether,
            node_index=node_index,
            node_tension_n=node_tension,
            deployed_length_m=out.deployed_length_m,
            reel_rate_mps=-st.pdot.copy(),
            tension_hub_n=out.tension_hub_n,
            tension_remote_unit_n=out.tension_remote_unit_n,
            libration_in_plane_rad=out.libration_in_plane_rad,
            libration_out_of_plane_rad=out.libration_out_of_plane_rad,
            libration_in_plane_rate_radps=out.libration_in_plane_rate_rad_s,
            libration_out_of_plane_rate_radps=out.libration_out_of_plane_rate_rad_s,
            remote_unit_spin_rate_radps=out.remote_unit_spin_rate_rad_s,
            element_count=out.element_count,
            jammed=self.jammed.copy(),
            newton_iterations=int(ps[0]["newton_iterations_max"]),
            residual=float(ps[0]["residual_max"]),
            constraint_violation_m=self.constraint_violation_m(),
            control_torque_body_nm=self.control_torque_now(),
            thrust_n=self.last_thrust_n.copy(),
            stop_reason=self.stop_reason,
            extra={"hub_inertia_kg_m2": inertia},
        )
