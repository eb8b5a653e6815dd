"""Platform limits for every algorithm: angle, rate and angular-acceleration bounds, with braking in time.

One axis, one tick. The commanded motion is a discrete double integrator on the XYZ angle:
``v1 = (x1 - x) / T`` and ``a = (v1 - v) / T``. Besides ``|x1| <= B``, ``|v1| <= V`` and
``|a| <= A``, the new state must be *stoppable*: braking at ``A`` from ``v1`` (speeds
``v1 - A T, v1 - 2 A T, ...``) must end inside the bound, i.e. ``v1 T + T sum_j (v1 - j A T)^+ <= B - x``;
:func:`stoppable_speed` (:func:`kinematics.drive_limits.stoppable_speed`, the drives' braking rule too) solves that exactly (about ``sqrt(2 A (B - |x|))`` far from the bound,
and exactly the step onto the bound next to it). Braking at ``A`` keeps it true on the next tick,
so it is recursively feasible. From a stoppable state this interval always meets the
acceleration interval, so the bounds stay feasible; if it does not (a bound was lowered under
the cab, or the state came from outside), the axis brakes toward the bound at ``A`` and the
status says ``"recover"``.
"""

from __future__ import annotations

import math

from kinematics.drive_limits import stoppable_speed  # the one braking rule (the drives brake toward their goals with it)

LIMIT_NONE = ""
LIMIT_ANGLE = "angle"
LIMIT_RATE = "rate"
LIMIT_ACCEL = "accel"
LIMIT_BRAKE = "brake"
LIMIT_RECOVER = "recover"

#: a limit is reported (the ``limit`` of :func:`limit_axis`) only where it moved the commanded speed
#: by more than this: a cab riding its rate bound asks for the bound give or take the last bits of
#: a float, and whether those count as "over" would differ from one CPU to the next. The motion is
#: the same either way; only the report is kept to what a limit really did.
LIMIT_REPORT_FLOOR_RADPS = 1e-6


def _braking(x: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float) -> tuple[float, float]:
    """The speeds ``(lo, hi)`` from which braking at the acceleration bound still stops on the
    angle bounds ``-angle_bound`` and ``+angle_bound`` (-inf, inf where that is out of reach)."""
    # braking can only bind within the stopping distance of the fastest allowed speed (cheap test
    # first: the square root is needed near a bound only)
    vmax = rate_bound + accel_bound * dt_s
    reach = vmax * vmax / (2.0 * accel_bound) + 2.0 * vmax * dt_s
    brake_hi = stoppable_speed(angle_bound - x, accel_bound, dt_s) if angle_bound - x < reach else math.inf
    brake_lo = -stoppable_speed(angle_bound + x, accel_bound, dt_s) if angle_bound + x < reach else -math.inf
    return brake_lo, brake_hi


def speed_interval(x: float, v: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float) -> tuple[float, str, float, str]:
    """The speeds ``v1`` the next tick may have from state ``(x, v)``: ``(lo, why_lo, hi, why_hi)``,
    each end set by the rate bound, the acceleration bound or braking in time onto the angle
    bound (``why_*`` names which). Empty (``lo > hi``) only from a state that is not stoppable."""
    acc_lo = v - accel_bound * dt_s
    acc_hi = v + accel_bound * dt_s
    brake_lo, brake_hi = _braking(x, angle_bound, rate_bound, accel_bound, dt_s)
    hi, why_hi = rate_bound, LIMIT_RATE
    if acc_hi < hi:
        hi, why_hi = acc_hi, LIMIT_ACCEL
    if brake_hi < hi:
        hi, why_hi = brake_hi, LIMIT_BRAKE
    lo, why_lo = -rate_bound, LIMIT_RATE
    if acc_lo > lo:
        lo, why_lo = acc_lo, LIMIT_ACCEL
    if brake_lo > lo:
        lo, why_lo = brake_lo, LIMIT_BRAKE
    return lo, why_lo, hi, why_hi


def limit_axis(target: float, x: float, v: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float) -> tuple[float, float, float, str]:
    """Next ``(x1, v1, a, limit)`` for a commanded ``target`` angle, from state ``(x, v)``."""
    want = (target - x) / dt_s
    lo, why_lo, hi, why_hi = speed_interval(x, v, angle_bound, rate_bound, accel_bound, dt_s)
    if lo <= hi + 1e-12:  # (equal up to rounding when braking exactly at A)
        if hi < lo:
            hi = lo
        if want > hi:
            v1, why = hi, why_hi if want - hi > LIMIT_REPORT_FLOOR_RADPS else LIMIT_NONE
        elif want < lo:
            v1, why = lo, why_lo if lo - want > LIMIT_REPORT_FLOOR_RADPS else LIMIT_NONE
        else:
            v1, why = want, LIMIT_NONE
    else:
        # Infeasible (only after a bound change or from an outside state): brake at A toward
        # the safe side, never faster than the rate bound; the same either way (an axis faster
        # than its rate bound slows down at A, whichever way it turns).
        why = LIMIT_RECOVER
        aT = accel_bound * dt_s
        brake_lo, brake_hi = _braking(x, angle_bound, rate_bound, accel_bound, dt_s)
        toward_hi, toward_lo = brake_hi < v - aT, brake_lo > v + aT
        if toward_hi and toward_lo:  # outside one bound and too fast for the other: slow down at A
            v1 = max(v - aT, -rate_bound) if v > 0.0 else min(v + aT, rate_bound)
        elif toward_hi:  # moving (or sitting) too far toward +B
            v1 = max(v - aT, -rate_bound)
        elif toward_lo:  # ... toward -B
            v1 = min(v + aT, rate_bound)
        else:  # faster than the rate bound only: toward it at A
            v1 = max(v - aT, min(v + aT, max(-rate_bound, min(rate_bound, v))))
    x1 = x + v1 * dt_s
    if abs(x) <= angle_bound < abs(x1):
        # a last guard that the braking above makes unreachable (property-tested): never step
        # out of the bound; an axis already outside (bound lowered under it) is left to recover.
        why = LIMIT_ANGLE
        x1 = math.copysign(angle_bound, x1)
        v1 = (x1 - x) / dt_s
    return x1, v1, (v1 - v) / dt_s, why


def track_axis(target: float, x: float, v: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float) -> tuple[float, float, float, str]:
    """Like :func:`limit_axis`, but arriving at ``target`` without overshoot: the speed toward it is
    at most the one that can still stop there (:func:`stoppable_speed`). For channels that must
    settle smoothly on a slowly moving target (tilt coordination, fading home)."""
    d = target - x
    v_stop = stoppable_speed(abs(d), accel_bound, dt_s)
    goal = x + math.copysign(min(v_stop, rate_bound), d) * dt_s if d != 0.0 else x
    return limit_axis(goal, x, v, angle_bound, rate_bound, accel_bound, dt_s)
