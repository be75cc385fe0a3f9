"""The one stepping loop shared by the batch runner and the simulator node.

`Simulation.advance()` integrates one control period: with the control law inside the
integrator ("continuous"), or holding a torque and thrust over the period ("sampled":
computed here from the sampled PD law; "external": given by the caller, e.g. the ROS
controller; "off": zero torque). Element division, jams, step-halving retries and the
stop conditions (end time, wrap, failed step) are handled here, once.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .control.laws import SampledPD, continuous_pd, jam_schedule, thrust_command_n
from .integrator.gauss import STAT_COUNT, STAT_ITER_MAX, STAT_RES_MAX, advance
from .integrator.tableaux import gauss_legendre
from .model import kernels
from .model.frames import rotation_b2g
from .model.outputs import (
    hub_inertia_kg_m2,
    hub_mass_kg,
    hub_quaternion_xyzw,
    node_positions_body,
    tether_outputs,
)
from .model.parameters import ModelParameters
from .model.tether import SystemState, anchor_frames, divide_first_element, initial_state

CONTROL_MODES = ("continuous", "sampled", "external", "off")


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
        A = self.tableau.A
        self._A, self._Ab = A, A @ A
        self._b, self._c, self._bA = self.tableau.b, self.tableau.c, self.tableau.b @ A
        self._prm = np.zeros(kernels.P_COUNT)
        self._prm[kernels.P_RHOA] = params.rho_a_kg_m
        self._prm[kernels.P_EA] = params.ea_n
        self._prm[kernels.P_MRU] = params.remote_unit_mass_kg
        self._prm[kernels.P_MU] = params.sun_mu_m3_s2 if params.sun_gravity else 0.0
        self._prm[kernels.P_MS0] = params.hub_mass_kg
        self._prm[kernels.P_WRAP] = math.radians(params.wrap_angle_deg)
        self._anchor = params.anchor_positions_body_m
        self._frames = anchor_frames(params)
        self._yprime = self._frames[:, 1, :].copy()
        self._Lmax = params.division_lengths_m.copy()
        self._Ls = params.standard_lengths_m
        self._H0 = params.hub_inertia_kg_m2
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
        self.divisions = 0
        self.last_torque_body_nm = np.zeros(3)
        self.last_thrust_n = thrust_command_n(self.params, self.jammed)
        self.stats = np.zeros(STAT_COUNT)
        self._period_stats = np.zeros(STAT_COUNT)
        self._period_index = 0
        self.halvings = 0

    #: The attributes that advance(), jam() and reset() change: fork() copies them,
    #: adopt() takes them over; everything else is set up once and only read.
    EVOLVING = ("state", "jammed", "_pending_jams", "stop_reason", "divisions",
                "last_torque_body_nm", "last_thrust_n", "stats", "_period_stats",
                "_period_index", "halvings")

    def fork(self) -> Simulation:
        """An independent copy of the evolving state that shares the immutable setup.

        Advancing the fork leaves this simulation untouched (and costs no set-up):
        the lockstep simulator integrates a period ahead on a fork while it waits
        for the commands, then `adopt`s it or throws it away.
        """
        other = copy.copy(self)
        other.before_kernel = None
        for name in self.EVOLVING:
            value = getattr(self, name)
            if isinstance(value, SystemState | np.ndarray):
                value = value.copy()
            elif isinstance(value, list):
                value = list(value)  # of immutable tuples
            setattr(other, name, value)
        return other

    def adopt(self, other: Simulation) -> None:
        """Take over the evolving state of `other`, a fork of this simulation."""
        if other.params is not self.params:
            raise ValueError("adopt() takes a fork of this simulation")
        for name in self.EVOLVING:
            setattr(self, name, getattr(other, name))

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
                        else thrust_command_n(self.params, self.jammed))
        if torque_body_nm is None:
            torque_body_nm = (self.last_torque_body_nm if self.control == "external"
                              else np.zeros(3))
        if self.control in ("continuous", "off"):
            torque_body_nm = np.zeros(3)
        thrust = np.where(self.jammed, 0.0, np.asarray(thrust_n, dtype=float))
        self.last_torque_body_nm = np.asarray(torque_body_nm, dtype=float).copy()
        self.last_thrust_n = thrust
        self._period_stats[:] = 0.0
        self._period_index += 1
        t_end_period = self._period_index * self.control_period_s
        steps_left = self.steps_per_period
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

    def _run_steps(self, n_steps: int, dt: float, thrust: np.ndarray,
                   torque: np.ndarray) -> int:
        """Run up to n_steps steps; handle division, wrap and failure. Returns steps done."""
        done_total = 0
        while done_total < n_steps and not self.finished:
            status, done = self._kernel(n_steps - done_total, dt, thrust, torque)
            done_total += done
            if status == kernels.STATUS_DIVIDE:
                self._divide_ready_tethers()
            elif status == kernels.STATUS_WRAP:
                self.stop_reason = "wrap"
            elif status == kernels.STATUS_FAILED:
                if not self._retry_halved(dt, thrust, torque, self.params.max_step_halvings):
                    self.stop_reason = "step_failed"
                else:
                    done_total += 1
        return done_total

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
        for j in range(self.state.tether_count):
            n1 = self.state.node_start[j]
            if self.state.p[n1 + 1] - self.state.p[n1] >= self._Lmax[j]:
                self.state = divide_first_element(self.state, j, self._Ls[j])
                self.divisions += 1

    def _kernel(self, n_steps: int, dt: float, thrust: np.ndarray, torque: np.ndarray):
        st = self.state
        p = self.params
        ctrl = kernels.CONTROL_CONTINUOUS if self.control == "continuous" else kernels.CONTROL_HELD
        law = self._continuous_law
        t_box = st.t_s
        stats = np.zeros(STAT_COUNT)
        if self.before_kernel is not None:
            self.before_kernel()  # e.g. a thread handshake: the kernel releases the GIL
        status, done = advance(
            n_steps, t_box, dt, self._A, self._Ab, self._b, self._c, self._bA,
            st.hub, st.x, st.v, st.p, st.pdot, st.node_start, st.node_count,
            self._anchor, self._yprime, thrust, st.p1_initial,
            self._prm, self._H0, ctrl, torque, law.kp, law.kd, law.inertia_kg_m2,
            law.initial_rotation, law.desired_omega_rad_s,
            p.newton_tolerance, p.newton_max_iterations, p.jacobian_reuse_steps, self._Lmax,
            self._frames,            self._prm[kernels.P_WRAP], st.Ua, st.Uh, stats)
        st.t_s = t_box + done * dt
        self.stats[:STAT_ITER_MAX] += stats[:STAT_ITER_MAX]
        self.stats[STAT_ITER_MAX] = max(self.stats[STAT_ITER_MAX], stats[STAT_ITER_MAX])
        self.stats[STAT_RES_MAX] = max(self.stats[STAT_RES_MAX], stats[STAT_RES_MAX])
        self.stats[STAT_RES_MAX + 1:] += stats[STAT_RES_MAX + 1:]
        ps = self._period_stats
        ps[:STAT_ITER_MAX] += stats[:STAT_ITER_MAX]
        ps[STAT_ITER_MAX] = max(ps[STAT_ITER_MAX], stats[STAT_ITER_MAX])
        ps[STAT_RES_MAX] = max(ps[STAT_RES_MAX], stats[STAT_RES_MAX])
        return status, done

    # ------------------------------------------------------------------ outputs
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
        R = rotation_b2g(st.hub[6:9])
        x1 = st.x[st.node_start]
        return float(np.max(np.linalg.norm(x1 - self._anchor @ R.T, axis=1)))

    def snapshot(self) -> Snapshot:
        """Outputs of the current state (see Snapshot)."""
        st = self.state
        p = self.params
        out = tether_outputs(p, st, self._frames)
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
        return Snapshot(
            t_s=st.t_s,
            hub_position_m=st.hub[0:3].copy(),
            hub_velocity_mps=st.hub[3:6].copy(),
            hub_euler_rad=st.hub[6:9].copy(),
            hub_quaternion_xyzw=hub_quaternion_xyzw(st),
            hub_omega_radps=st.hub[9:12].copy(),
            hub_mass_kg=hub_mass_kg(p, st),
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
            newton_iterations=int(ps[STAT_ITER_MAX]),
            residual=float(ps[STAT_RES_MAX]),
            constraint_violation_m=self.constraint_violation_m(),
            control_torque_body_nm=self.control_torque_now(),
            thrust_n=self.last_thrust_n.copy(),
            stop_reason=self.stop_reason,
            extra={"hub_inertia_kg_m2": hub_inertia_kg_m2(p, st, self._anchor)},
        )
