"""Platform limits for every algorithm: angle, rate and angular-acceleration bounds, with braking in time.

One axis, one tick. The commanded motion is a discrete double integrator on the XYZ angle:
``v1 = (x1 - x) / T`` and ``a = (v1 - v) / T``. Besides ``|x1| <= B``, ``|v1| <= V`` and
``|a| <= A``, the new state must be *stoppable*: braking at ``A`` from ``v1`` must end inside the
bound. The discrete braking distance from ``v1`` is at most ``v1^2 / (2A) - v1 T / 2 + A T^2 / 8``
beyond ``x1 = x + v1 T``, so the allowed velocity toward ``+B`` is

    v1 <= A ( -T/2 + sqrt(T^2/4 + 2 (B - x - A T^2 / 8) / A) )

(and symmetrically toward ``-B``). From a stoppable state this interval always meets the
acceleration interval, so the bounds stay feasible; if it does not (a bound was lowered under
the cab, or the state came from outside), the axis brakes toward the bound at ``A`` and the
status says ``"recover"``.
"""

from __future__ import annotations

import math

LIMIT_NONE = ""
LIMIT_ANGLE = "angle"
LIMIT_RATE = "rate"
LIMIT_ACCEL = "accel"
LIMIT_BRAKE = "brake"
LIMIT_RECOVER = "recover"


def stoppable_speed(distance_rad: float, accel_bound: float, dt_s: float) -> float:
    """Largest speed toward a bound ``distance_rad`` away that can still stop in time (may be < 0)."""
    margin = distance_rad - accel_bound * dt_s * dt_s / 8.0
    half = 0.5 * dt_s
    rad = half * half + 2.0 * margin / accel_bound
    if rad < 0.0:
        return -math.sqrt(-rad) * accel_bound - accel_bound * half
    return accel_bound * (math.sqrt(rad) - half)


def limit_axis(target: float, x: float, v: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float) -> tuple[float, float, float, str]:
    """Next ``(x1, v1, a, limit)`` for a commanded ``target`` angle, from state ``(x, v)``."""
    want = (target - x) / dt_s
    acc_lo = v - accel_bound * dt_s
    acc_hi = v + accel_bound * dt_s
    brake_hi = stoppable_speed(angle_bound - x, accel_bound, dt_s)
    brake_lo = -stoppable_speed(angle_bound + x, accel_bound, dt_s)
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
    if lo <= hi:
        if want > hi:
            v1, why = hi, why_hi
        elif want < lo:
            v1, why = lo, why_lo
        else:
            v1, why = want, LIMIT_NONE
    else:
        # Infeasible (only after a bound change or from an outside state): brake at A toward
        # the safe side, never faster than the rate bound.
        why = LIMIT_RECOVER
        if brake_hi < acc_lo:  # moving (or sitting) too far toward +B
            v1 = max(acc_lo, -rate_bound)
        else:
            v1 = min(acc_hi, rate_bound)
    x1 = x + v1 * dt_s
    if abs(x) <= angle_bound < abs(x1):
        # a last guard that the braking above makes unreachable (property-tested): never step
        # out of the bound; an axis already outside (bound lowered under it) is left to recover.
        why = LIMIT_ANGLE
        x1 = math.copysign(angle_bound, x1)
        v1 = (x1 - x) / dt_s
    return x1, v1, (v1 - v) / dt_s, why
