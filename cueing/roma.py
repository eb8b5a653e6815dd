"""ROMA: the paper's per-axis optimal cueing problem and its analytic KKT solution (sections 2, 4).

Per axis and per tick (eqs. 8, 16, 21 with constraints 22, 33, 43)::

    minimise  (x - b)^2 + W (x - c)^2
    s.t.      x^2 <= angle_bound^2,   (x - previous)^2 <= (rate_bound * dt)^2

The cost is convex; its unconstrained optimum is ``u = (b + W c) / (1 + W)`` (case 1, eqs. 39/49).
The KKT conditions (K1-K4) exclude both multipliers positive at once, so the optimum is ``u``
clipped to ``[max(-B, previous - V dt), min(B, previous + V dt)]``: case 2 when the angle bound
binds (eq. 40: mu1 > 0), case 3 when the rate bound binds (eq. 42: mu2 > 0). When that interval is
empty (the cab is outside its angle bound by more than one rate step, e.g. after a bound was
lowered) the solution moves back toward the bound at the rate limit (reported as case 3,
``feasible=False``).

FRD onset angles (docs/conventions.md; the paper's signs are flipped for pitch and roll):
pitch ``c = 2 theta_k - theta_{k-1} - (T^2 / l) f_x,hp`` (eq. 14), roll
``c = 2 phi_k - phi_{k-1} + (T^2 / l) f_y,hp`` (eq. 20).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CASE_INTERIOR = 1
CASE_ANGLE_BOUND = 2
CASE_RATE_BOUND = 3


@dataclass(frozen=True, slots=True)
class AxisSolution:
    """Optimal ``x`` with its KKT status: ``case`` 1/2/3, multipliers of eqs. 40/42 (paper's scaling:
    ``mu = (b + W c - (1 + W) x) / bound`` for the active constraint, else 0) and feasibility."""

    x: float | np.ndarray
    case: int | np.ndarray
    mu_angle: float | np.ndarray
    mu_rate: float | np.ndarray
    feasible: bool | np.ndarray


def solve_axis_scalar(b: float, c: float, weight: float, previous: float, angle_bound: float, rate_bound: float, dt: float) -> tuple[float, int, bool]:
    """Floats only: ``(x, case, feasible)``. The 10 ms path uses this one."""
    u = (b + weight * c) / (1.0 + weight)
    step = rate_bound * dt
    lo_rate = previous - step
    hi_rate = previous + step
    lo = lo_rate if lo_rate > -angle_bound else -angle_bound
    hi = hi_rate if hi_rate < angle_bound else angle_bound
    if lo > hi:  # outside the bound by more than a rate step: move back at the rate limit
        return (previous - step if previous > 0 else previous + step), CASE_RATE_BOUND, False
    if u > hi:
        return hi, (CASE_ANGLE_BOUND if hi == angle_bound else CASE_RATE_BOUND), True
    if u < lo:
        return lo, (CASE_ANGLE_BOUND if lo == -angle_bound else CASE_RATE_BOUND), True
    return u, CASE_INTERIOR, True


def solve_axis(b, c, weight, previous, angle_bound, rate_bound, dt, *, with_status: bool = False):
    """The paper's one-axis problem; floats or numpy arrays (broadcasting).

    Returns the optimal ``x`` (same shape as the broadcast inputs), or an :class:`AxisSolution`
    with the KKT case and multipliers when ``with_status`` is True.
    """
    b, c, w, prev, B, V, dt_a = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (b, c, weight, previous, angle_bound, rate_bound, dt)))
    if np.any(w < 0) or np.any(B <= 0) or np.any(V <= 0) or np.any(dt_a <= 0):
        raise ValueError("weight must be >= 0 and angle_bound, rate_bound, dt must be > 0")
    u = (b + w * c) / (1.0 + w)
    step = V * dt_a
    lo = np.maximum(-B, prev - step)
    hi = np.minimum(B, prev + step)
    feasible = lo <= hi
    x = np.clip(u, lo, np.maximum(lo, hi))
    x = np.where(feasible, x, prev - np.sign(prev) * step)
    at_hi = feasible & (u > hi)
    at_lo = feasible & (u < lo)
    angle_active = (at_hi & (hi == B)) | (at_lo & (lo == -B))
    rate_active = ((at_hi | at_lo) & ~angle_active) | ~feasible
    case = np.where(angle_active, CASE_ANGLE_BOUND, np.where(rate_active, CASE_RATE_BOUND, CASE_INTERIOR))
    resid = b + w * c - (1.0 + w) * x
    mu_angle = np.where(angle_active, np.abs(resid) / B, 0.0)
    mu_rate = np.where(rate_active & feasible, np.abs(resid) / step, 0.0)

    def out(a):
        return a[()] if a.ndim == 0 else a

    if not with_status:
        return out(x)
    return AxisSolution(out(x), out(case.astype(int)), out(mu_angle), out(mu_rate), out(feasible))


def adaptive_weight(kp: float, ke: float, f_highpass_mps2: float, angle_rad: float) -> float:
    """``W = Kp |a_hp| exp(-Ke |theta_k|)`` (section 2.2): large onset weight near home, small near the bound."""
    return kp * abs(f_highpass_mps2) * math.exp(-ke * abs(angle_rad))


def paper_onset_pitch(theta_k: float, theta_km1: float, fx_hp_mps2: float, dt_s: float, head_offset_m: float) -> float:
    """Eq. (14) in FRD: the pitch whose tangential acceleration ``-l alpha`` gives ``f_x,hp``."""
    return 2.0 * theta_k - theta_km1 - (dt_s * dt_s / head_offset_m) * fx_hp_mps2


def paper_onset_roll(phi_k: float, phi_km1: float, fy_hp_mps2: float, dt_s: float, head_offset_m: float) -> float:
    """Eq. (20) in FRD: the roll whose tangential acceleration ``+l alpha`` gives ``f_y,hp``."""
    return 2.0 * phi_k - phi_km1 + (dt_s * dt_s / head_offset_m) * fy_hp_mps2
