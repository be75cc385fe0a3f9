"""Peer benchmark: Case C to its wrap, esail_ros against MoorDyn 2.7 (pip ``moordyn``).

The project side is ``run_case("C", dt_s=0.01)``: hub 6-DOF under the continuous PD law,
four tethers, ALE elements divided as they grow, Gauss–Legendre s = 2.

The MoorDyn side is MoorDyn's own model of the same tether, built here: one line of
``--segments`` (8) lumped-mass segments between a *coupled* point, driven on the anchor's
spin circle (anchor radius, the case's spin rate about Z, the hub assumed to hold its spin
as the PD law does), and a *free* point carrying the remote-unit mass. MoorDyn has no
reel: its line keeps its segment count and its unstretched length is grown at the
deployment speed through the line-length-rate API (``SetLineUnstretchedLengthVel``),
i.e. every segment's rest length is scaled; new material appears along the whole line,
not at the anchor. That is the peer's line model, not ours. Environment: no gravity
(g = 0), water density 0 (no buoyancy, drag or added mass), drag and added-mass
coefficients 0, the seabed 1e6 m away; internal damping BA = 0 (MoorDyn accepts none).
Start: the case's initial state: straight radial line, co-rotating, the remote unit
moving out at the deployment speed, pre-strained to the centrifugal tension of the tip;
interior nodes interpolated linearly between anchor and tip (MoorDyn's nodes sit at
fixed fractions of the line). Written into MoorDyn's state file and loaded, because
MoorDyn's own initial-condition solver seeks a static equilibrium.

Wrap: the in-plane libration of the anchor-to-tip chord in the rotating anchor frame
exceeds the case's wrap angle (90°), checked every ``--coupling-dt`` (0.01 s, the
project's control period). One line is timed; four tethers cost four lines (MoorDyn's
lines are independent here because the hub is driven).

Run: ``python bench/bench_moordyn.py`` (``pip install -e .[bench]`` for moordyn);
``--stability`` first tries each ``--try-dt`` over the first seconds (the shortest
segments, hence the stiffest, are at the start) and reports which stay finite with a
tension below twice the tip's centrifugal tension. Measured here: 2.5e-4 s is the
largest clean step; 3e-4 s stays finite but rings up to 30× the tension; 3.2e-4 s and
above diverge within 0.2 s.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from esail_ros.batch import run_case
from esail_ros.model.parameters import ModelParameters, load_parameter_file

#: MoorDyn's header of a state file: b"MoorDyn", major, minor (2.7).
STATE_MAGIC = b"MoorDyn"


@dataclass
class PeerRun:
    """Outcome of one MoorDyn line run."""

    dt_s: float
    wrap_time_s: float | None  # None: no wrap before the end time
    stop_time_s: float
    wall_s: float
    finite: bool
    max_tension_n: float


def centrifugal_tension_n(params: ModelParameters, t_s: float) -> float:
    """m_RU ω² r_tip at time t of steady reel-out (N): the tension the line should show.

    A trial step whose tension exceeds twice this has an instability that rings up even
    if the state stays finite.
    """
    omega = float(params.initial_omega_rad_s[2])
    r_tip = params.anchor_radius_m + params.initial_length_m + params.deploy_speed_m_s * t_s
    return params.remote_unit_mass_kg * omega**2 * r_tip


def moordyn_input(params: ModelParameters, segments: int, dt_s: float) -> str:
    """MoorDyn v2 input file of one tether: coupled anchor point, free remote unit."""
    ea = params.ea_n
    rho_a = params.rho_a_kg_m
    r_anchor = params.anchor_radius_m
    r_tip = r_anchor + params.initial_length_m
    return f"""--------------------- MoorDyn Input File ---------------------
E-sail tether of esail_ros Case {params.case}: free space, no gravity, no water
---------------------- LINE TYPES ----------------------
TypeName Diam Mass/m EA BA/-zeta EI Cd Ca CdAx CaAx
(name) (m) (kg/m) (N) (N-s/-) (N-m^2) (-) (-) (-) (-)
tether {params.tether_diameter_m:.6e} {rho_a:.6e} {ea:.6e} 0 0 0 0 0 0
---------------------- POINTS ----------------------
ID Attachment X Y Z Mass Volume CdA Ca
(#) (word/ID) (m) (m) (m) (kg) (m^3) (m^2) (-)
1 Coupled {r_anchor:.6f} 0 0 0 0 0 0
2 Free {r_tip:.6f} 0 0 {params.remote_unit_mass_kg:.6f} 0 0 0
---------------------- LINES ----------------------
ID LineType AttachA AttachB UnstrLen NumSegs LineOutputs
(#) (name) (ID) (ID) (m) (-) (-)
1 tether 1 2 {params.initial_length_m:.6f} {segments} -
---------------------- OPTIONS ----------------------
{dt_s:.6e} dtM
RK4 tScheme
0 g
0 rho
1e6 WtrDpth
0 writeLog
1 disableOutput
1 disableOutTime
---------------------- OUTPUTS ----------------------
---------------------- END ----------------------
"""


def anchor_kinematics(params: ModelParameters, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Anchor 1 on its spin circle at t (m, m/s): radius r_a, rate ω_z about +Z."""
    omega = float(params.initial_omega_rad_s[2])
    r = params.anchor_radius_m
    c, s = math.cos(omega * t_s), math.sin(omega * t_s)
    return np.array([r * c, r * s, 0.0]), np.array([-r * omega * s, r * omega * c, 0.0])


def initial_line_state(params: ModelParameters, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the line's nodes 0..N at t = 0 (N = segments), global.

    Straight radial line from the anchor, co-rotating, stretched to the centrifugal tension
    of the remote unit, T = m_RU ω² r_tip (the tether's own load is ~1e-5 of it); the tip
    moves outward at the deployment speed, interior nodes by linear interpolation.
    """
    omega = float(params.initial_omega_rad_s[2])
    r_a = params.anchor_radius_m
    L0 = params.initial_length_m
    tension = params.remote_unit_mass_kg * omega**2 * (r_a + L0)
    stretched = L0 * (1.0 + tension / params.ea_n)
    frac = np.linspace(0.0, 1.0, segments + 1)
    radius = r_a + frac * stretched
    pos = np.column_stack([radius, np.zeros_like(radius), np.zeros_like(radius)])
    vel = np.column_stack([frac * params.deploy_speed_m_s, omega * radius,
                           np.zeros_like(radius)])
    return pos, vel


def write_state_file(template: bytes, pos: np.ndarray, vel: np.ndarray) -> bytes:
    """MoorDyn's state file with the free point and the line's interior nodes replaced.

    Layout of MoorDyn 2.7's file (read from one it wrote for this system, checked
    here): magic, 2 version bytes, then uint64 words: word count, instance count, and per
    instance rows, columns and rows × columns float64 (position, velocity per row);
    instances in the order coupled point, free point, line interior nodes.
    """
    head = len(STATE_MAGIC) + 2
    if template[:len(STATE_MAGIC)] != STATE_MAGIC:
        raise RuntimeError("not a MoorDyn state file")
    words = np.frombuffer(template[head:], dtype="<u8").copy()
    values = words.view("<f8")
    n_interior = pos.shape[0] - 2
    expected = [(1, 6), (1, 6), (n_interior, 6)]
    if int(words[1]) != len(expected):
        raise RuntimeError(f"unexpected MoorDyn state layout: {int(words[1])} instances")
    k = 2
    blocks = []
    for rows, cols in expected:
        if (int(words[k]), int(words[k + 1])) != (rows, cols):
            raise RuntimeError("unexpected MoorDyn state layout")
        blocks.append(k + 2)
        k += 2 + rows * cols
    values[blocks[1]:blocks[1] + 6] = np.concatenate([pos[-1], vel[-1]])
    interior = np.hstack([pos[1:-1], vel[1:-1]]).ravel()
    values[blocks[2]:blocks[2] + interior.size] = interior
    return template[:head] + words.tobytes()


def in_plane_libration_rad(params: ModelParameters, t_s: float, anchor_m: np.ndarray,
                           tip_m: np.ndarray) -> float:
    """In-plane angle of the anchor-to-tip chord from the anchor's radial direction, rad.

    Negative: the tether lags the spin (docs/model.md §11).
    """
    omega = float(params.initial_omega_rad_s[2])
    c, s = math.cos(omega * t_s), math.sin(omega * t_s)
    chord = tip_m - anchor_m
    radial = chord[0] * c + chord[1] * s
    tangential = -chord[0] * s + chord[1] * c
    return math.atan2(tangential, radial)


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptor 1 (where MoorDyn's C++ code prints) to /dev/null."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)


def run_moordyn(params: ModelParameters, dt_s: float, segments: int, coupling_dt_s: float,
                end_time_s: float, workdir: Path) -> PeerRun:
    """One MoorDyn line from t = 0 until the wrap, a non-finite state, or end_time_s."""
    import moordyn

    path = workdir / f"tether_{dt_s:.3e}.dat"
    path.write_text(moordyn_input(params, segments, dt_s))
    x0, v0 = anchor_kinematics(params, 0.0)
    state_path = workdir / "state.bin"
    with _quiet_stdout():  # MoorDyn reports its set-up on the C++ stdout
        system = moordyn.Create(str(path))
        moordyn.SetVerbosity(system, moordyn.LEVEL_ERR)
        moordyn.Init_NoIC(system, x0.tolist(), v0.tolist())
        moordyn.SaveState(system, str(state_path))
        pos, vel = initial_line_state(params, segments)
        state_path.write_bytes(write_state_file(state_path.read_bytes(), pos, vel))
        moordyn.LoadState(system, str(state_path))
    line = moordyn.GetLine(system, 1)
    tip = moordyn.GetPoint(system, 2)
    moordyn.SetLineUnstretchedLengthVel(line, params.deploy_speed_m_s)
    wrap_rad = math.radians(params.wrap_angle_deg)
    n_steps = int(round(end_time_s / coupling_dt_s))
    wrap_time = None
    finite = True
    max_tension = 0.0
    t = 0.0
    wall0 = time.perf_counter()
    for k in range(n_steps):
        t = k * coupling_dt_s
        x, _ = anchor_kinematics(params, t)
        x_next, _ = anchor_kinematics(params, t + coupling_dt_s)
        # MoorDyn moves a coupled point linearly over the step from x at the given velocity:
        # the chord's velocity lands it on the circle at the step's end
        moordyn.Step(system, x.tolist(), ((x_next - x) / coupling_dt_s).tolist(), t,
                     coupling_dt_s)
        t = (k + 1) * coupling_dt_s
        tip_pos = np.asarray(moordyn.GetPointPos(tip))
        if not np.all(np.isfinite(tip_pos)) or np.abs(tip_pos).max() > 1e6:
            finite = False
            break
        max_tension = max(max_tension, float(moordyn.GetLineFairTen(line)))
        if abs(in_plane_libration_rad(params, t, x_next, tip_pos)) > wrap_rad:
            wrap_time = t
            break
    wall = time.perf_counter() - wall0
    moordyn.Close(system)
    return PeerRun(dt_s, wrap_time, t, wall, finite, max_tension)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="C")
    ap.add_argument("--dt", type=float, default=0.01, help="project step, s")
    ap.add_argument("--moordyn-dt", type=float, default=2.5e-4, help="MoorDyn RK4 step, s")
    ap.add_argument("--segments", type=int, default=8)
    ap.add_argument("--coupling-dt", type=float, default=0.01,
                    help="MoorDyn coupling step and wrap check interval, s")
    ap.add_argument("--tethers", type=int, default=None,
                    help="lines MoorDyn is charged for (default: the case's tether count)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="timed pairs of runs (project, then MoorDyn), alternated")
    ap.add_argument("--stability", action="store_true",
                    help="first try each --try-dt over --stability-time seconds")
    ap.add_argument("--try-dt", type=float, nargs="+", default=[2.5e-4, 3e-4, 5e-4])
    ap.add_argument("--stability-time", type=float, default=20.0)
    args = ap.parse_args()

    params = load_parameter_file(args.case)
    tethers = args.tethers or params.tether_count
    print(f"Case {params.case}: EA {params.ea_n:.1f} N, ρA {params.rho_a_kg_m:.3e} kg/m, "
          f"d {params.tether_diameter_m:.3e} m, remote unit {params.remote_unit_mass_kg} kg, "
          f"L0 {params.initial_length_m} m, reel-out {params.deploy_speed_m_s} m/s, "
          f"spin {math.degrees(params.initial_omega_rad_s[2]):.3f} deg/s, "
          f"anchor radius {params.anchor_radius_m} m")
    print(f"MoorDyn: one line, {args.segments} segments (fixed count, rest length scaled: "
          f"MoorDyn's line model, the peer's choice), RK4, BA = 0, g = 0, water density 0, "
          f"coupling step {args.coupling_dt} s")

    with tempfile.TemporaryDirectory(prefix="esail_moordyn_") as tmp:
        workdir = Path(tmp)
        if args.stability:
            for dt in args.try_dt:
                r = run_moordyn(params, dt, args.segments, args.coupling_dt,
                                args.stability_time, workdir)
                bound = 2.0 * centrifugal_tension_n(params, args.stability_time)
                clean = r.finite and r.max_tension_n < bound
                verdict = ("stable" if clean else "diverged" if not r.finite
                           else "unstable (tension rings up)")
                print(f"  MoorDyn dt {dt:.2e} s over {r.stop_time_s:.2f} s: {verdict}; max "
                      f"tension {r.max_tension_n:.3g} N (bound {bound:.2g} N), "
                      f"wall {r.wall_s:.2f} s")

        # project: compile and load once outside the timing (numba caches the kernels)
        run_case(params.case, duration_s=1.0, dt_s=args.dt, progress=False)
        ratios = []
        for rep in range(args.repeat):
            # alternate the two sides so that a change of machine load hits both
            load = os.getloadavg()[0]
            wall0 = time.perf_counter()
            ours = run_case(params.case, dt_s=args.dt, progress=False)
            ours_wall = time.perf_counter() - wall0
            ours_stop = ours.summary["stop_reason"]
            ours_t = float(ours.summary["stop_time_s"])
            peer = run_moordyn(params, args.moordyn_dt, args.segments, args.coupling_dt,
                               params.end_time_s, workdir)
            print(f"run {rep + 1}/{args.repeat} (load at start {load:.1f} on "
                  f"{os.cpu_count()} cores)")
            print(f"  esail_ros  dt {args.dt:g} s: {ours_stop} at {ours_t:.2f} s, "
                  f"{ours_wall:.2f} s wall for {params.tether_count} tethers "
                  f"(steps {ours.summary['steps']}, Newton mean "
                  f"{ours.summary['newton_iterations_mean']:.2f})")
            if not peer.finite:
                print(f"  MoorDyn    dt {peer.dt_s:.2e} s: diverged at {peer.stop_time_s:.2f} s")
                return
            peer_label = (f"wrap at {peer.wrap_time_s:.2f} s" if peer.wrap_time_s is not None
                          else f"no wrap by {peer.stop_time_s:.2f} s")
            print(f"  MoorDyn    dt {peer.dt_s:.2e} s: {peer_label}, {peer.wall_s:.2f} s wall "
                  f"per line, {tethers} lines {tethers * peer.wall_s:.2f} s")
            ratios.append(tethers * peer.wall_s / ours_wall)
            print(f"  wall-time ratio MoorDyn ({tethers} lines) / esail_ros: {ratios[-1]:.2f}")
            if peer.wrap_time_s is not None and ours_stop == "wrap":
                print(f"  wrap-time difference esail_ros − MoorDyn: "
                      f"{ours_t - peer.wrap_time_s:+.3f} s")
    if len(ratios) > 1:
        print(f"ratio over {len(ratios)} runs: median {np.median(ratios):.2f}, "
              f"range {min(ratios):.2f}–{max(ratios):.2f}")


if __name__ == "__main__":
    main()
