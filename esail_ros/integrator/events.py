"""Event location of the slack–taut transitions (docs/model.md §18, issue #13 item 4).

The tension law T = EA max(ε, 0) has a kink at ε = 0: where an element goes taut or
slack inside a step, the acceleration's slope jumps there, and the Gauss step, exact for
a smooth polynomial, is only O(h³) in position over it (the quadrature of a kink at the
fraction τ of the step errs by about τ²/2 of the slope jump times h², at most ~2 % of it
near a Gauss node). An adaptive step is therefore shortened to end at the first
transition inside it (`gauss.advance_interval`), the next step begins on it, and both
halves are smooth.

The transition is located on the step just solved: node positions over the step are
the cubic Hermite interpolant of the start and end states (positions, velocities),
which for two stages is the collocation polynomial itself; the material coordinates
are linear in time. A transition within `fraction_min` of either end of the step is not
worth a step of its own (its error is ≤ fraction_min²/2 of the slope jump, h²).
"""

from __future__ import annotations

from numba import njit

from ..model.kernels import element_strain

#: bisection of the transition's fraction of the step down to this width
FRACTION_TOLERANCE = 1e-4
#: what a kink adds to the step's error estimate (h²/2 times the acceleration defect at
#: the step's start, which a kink makes of the order of the acceleration's change over
#: the step), in units of h² · EA ε⁺ / m. (The step's true error is smaller, ~2 % of
#: that; but the estimate is what rejects and halves steps, measured: Case J.)
KINK_ERROR = 0.5
#: a transition is located only when its kink's share of the error estimate, so
#: estimated, is at least this many error scales atol_m + rtol · L: slack tethers
#: hovering at ε ≈ 0 (tensions of 1e-5 N, Case G) cross it at every step, harmlessly
KINK_ERROR_MIN = 0.125


@njit(cache=True, inline="always")
def _hermite(a0, va, a1, vb, h, tau):
    """Cubic Hermite interpolant at the fraction tau of a step of size h."""
    t2 = tau * tau
    t3 = t2 * tau
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * a0 + (t3 - 2.0 * t2 + tau) * h * va
            + (3.0 * t2 - 2.0 * t3) * a1 + (t3 - t2) * h * vb)


@njit(cache=True, inline="always")
def _strain_at(x0, v0, p0, x1, v1, p1, n, h, tau):
    """Strain of the element from node n to n + 1 at the fraction tau of the step (the
    model's `element_strain` of the interpolated nodes)."""
    a = (_hermite(x0[n, 0], v0[n, 0], x1[n, 0], v1[n, 0], h, tau),
         _hermite(x0[n, 1], v0[n, 1], x1[n, 1], v1[n, 1], h, tau),
         _hermite(x0[n, 2], v0[n, 2], x1[n, 2], v1[n, 2], h, tau))
    b = (_hermite(x0[n + 1, 0], v0[n + 1, 0], x1[n + 1, 0], v1[n + 1, 0], h, tau),
         _hermite(x0[n + 1, 1], v0[n + 1, 1], x1[n + 1, 1], v1[n + 1, 1], h, tau),
         _hermite(x0[n + 1, 2], v0[n + 1, 2], x1[n + 1, 2], v1[n + 1, 2], h, tau))
    Lp = (1.0 - tau) * (p0[n + 1] - p0[n]) + tau * (p1[n + 1] - p1[n])
    return element_strain(a[0], a[1], a[2], b[0], b[1], b[2], Lp)[0]


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def first_transition(x0, v0, p0, x1, v1, p1, node_start, node_count, h, fraction_min,
                     ea_n, rho_a_kg_m, atol_m, rtol):
    """The fraction τ of the step (start state x0, v0, p0; end x1, v1, p1; size h) at
    which the first element changes between taut (ε > 0) and slack, if it lies in
    (fraction_min, 1 − fraction_min) and matters; else 1.0. The strain is sampled at
    τ = 0, ½, 1 (a transition there and back within half a step is not seen) and the
    first sign change bisected. It matters when KINK_ERROR · h² · EA ε⁺ / m (ε⁺ the
    largest strain sampled, m = ρA L_p / 2 the lighter bound of the element's node
    masses) is at least KINK_ERROR_MIN error scales atol_m + rtol · L of the tether."""
    return transition_and_strain_jump(x0, v0, p0, x1, v1, p1, node_start, node_count, h,
                                      fraction_min, ea_n, rho_a_kg_m, atol_m, rtol)[0]


@njit(cache=True, error_model="numpy")  # IEEE division, no zero test (kernels.assemble)
def transition_and_strain_jump(x0, v0, p0, x1, v1, p1, node_start, node_count, h,
                               fraction_min, ea_n, rho_a_kg_m, atol_m, rtol):
    """(first_transition's τ, the largest change of an element's strain over the step).
    The interpolant is the start and end state at τ = 0 and 1 exactly, so the second is
    what guard (a) computes from them (`gauss._strain_jump_exceeded`), bit for bit: an
    adaptive step's guard takes it from here instead of evaluating both strains again."""
    best = 1.0
    jump = 0.0
    hi_limit = 1.0 - fraction_min
    for jt in range(node_start.shape[0]):
        n1 = node_start[jt]
        last = n1 + node_count[jt] - 1
        significant = KINK_ERROR_MIN * (atol_m + rtol * (p0[last] - p0[n1]))
        for n in range(n1, last):
            e0 = _strain_at(x0, v0, p0, x1, v1, p1, n, h, 0.0)
            em = _strain_at(x0, v0, p0, x1, v1, p1, n, h, 0.5)
            e1 = _strain_at(x0, v0, p0, x1, v1, p1, n, h, 1.0)
            jump = max(jump, abs(e1 - e0))
            if (e0 > 0.0) == (e1 > 0.0) == (em > 0.0):
                continue
            eps_plus = max(e0, em, e1)
            mass = 0.5 * rho_a_kg_m * (p0[n + 1] - p0[n])
            if KINK_ERROR * h * h * ea_n * eps_plus < significant * mass:
                continue
            if (e0 > 0.0) != (em > 0.0):
                lo, hi, taut_lo = 0.0, 0.5, e0 > 0.0
            elif (em > 0.0) != (e1 > 0.0):
                lo, hi, taut_lo = 0.5, 1.0, em > 0.0
            else:
                continue
            if lo >= best:
                continue
            while hi - lo > FRACTION_TOLERANCE:
                mid = 0.5 * (lo + hi)
                if (_strain_at(x0, v0, p0, x1, v1, p1, n, h, mid) > 0.0) == taut_lo:
                    lo = mid
                else:
                    hi = mid
            tau = 0.5 * (lo + hi)
            if fraction_min < tau < hi_limit and tau < best:
                best = tau
    return best, jump
