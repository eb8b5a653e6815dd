"""Motor commands a real drive can follow: per-motor speed and acceleration limits, near level too.

The polar-star motors realise ``R_world_cab = Rz(alpha') Ry(beta') Rz(gamma')`` with
``m1 = alpha' + gamma'``, ``m2 = alpha'`` (the tilt azimuth), ``m3 = alpha' + beta'``
(:mod:`kinematics.polarstar`). Near level the azimuth of a smoothly moving tilt turns as
``1 / tilt``: leaving or passing home, an exact inverse asks motor 2 (and motor 3 with it) for a
quarter turn in one tick. This stage takes the commanded cab attitude each tick and returns motor
angles that keep every motor within its speed AND acceleration limit, and the attitude they
realise (which is what the pilot feels).

One tick, in order:

0. **Exact when it is safe.** The continuous inverse (the Z-Y-Z branch whose azimuth is nearest
   motor 2 modulo pi, every angle unwrapped nearest the last motors), taken when every motor can
   follow it within its limits *and* the tilt vector ``t = (r13, r23)``, extrapolated with its
   present velocity over the look-ahead (``horizon_s`` + the largest lead), stays far enough from
   level that the azimuth rate it will ask for, ``|t x tdot| / d^2`` at the closest approach
   ``d``, is below ``EXACT_AZIMUTH_SHARE`` of the azimuth's speed. Closed form, a few
   microseconds; away from level this is every tick, and the commanded rates pass through.
   Leaving the exact inverse *before* the drives cannot follow it is what keeps the azimuth ahead
   of a level pass (measured: it matters more than how the azimuth is then planned).
1. **Azimuth (motor 2).** The tilt must lie on the line the azimuth points along; only the line
   matters (``beta'`` may change sign: the mirrored branch). Strategy ``"aim"`` (default, closed
   form) heads for the line that captures most of the commanded tilt around now: the principal
   axis of its second moment, the last ``line_window_s`` (exponentially weighted) plus the next
   ``line_ahead_s`` extrapolated with the present velocity. A tilt crossing near level along a
   line keeps its line while its direction turns half a turn (chasing the direction, as before,
   swung the small tilt sideways: a tilt ``b`` swung at azimuth rate ``w`` is a false rotation
   ``b w`` and, accelerating, a tangential cue at the head); a small tilt wandering about level
   weighs little in the moment. (``line_window_s = line_ahead_s = 0``: the direction the tilt will
   have ``aim_ahead_s`` later, the earlier rule.) Strategy ``"search"`` (the earlier look-ahead,
   about 1 ms per tick in CPython: out of the 10 ms loop's budget) rolls the azimuth tracker out
   over ``horizon_s`` for each lead in ``lead_candidates_s`` and keeps the lead whose rollout
   leaves the least squared tilt error ``sum |t x u_azimuth|^2``. The azimuth may use
   ``azimuth_share`` of motor 2's speed and acceleration, leaving the rest to motor 3, which must
   turn with it *plus* the tilt's change.
2. **Tilt and spin (motors 3, 1)** are fitted to the azimuth reached: with ``M = Rz(-m2) R``,
   ``beta' = atan2(M13, M33)`` (the commanded tilt projected on the reached line: it only grows
   along the azimuth the drive has reached) and ``gamma' = atan2(M21, M22)``. The tilt
   ``beta' = m3 - m2`` is tracked relative to the azimuth, with ``tilt_accel_share`` of motor 3's
   acceleration (it does not jolt onto its goal) and within what motor 3 has left beside the
   azimuth *whichever way* it turns (``m3 = m2 + beta'`` on one mirror branch, ``-m2 + beta'`` on
   the other): mirrored commands give mirrored motions. Motor 1 tracks ``m2 + gamma'``.
3. Every motor **tracks** its goal with :func:`track_moving`: the goal's own speed plus, toward
   it, at most the speed from which braking at the limit still stops on it (the exact discrete
   :func:`stoppable_speed` rule (the platform limiter's too), here relative to the moving goal), then clipped to
   the acceleration interval ``v +- A T`` and the speed bound. From any state within the limits
   the next one is too, for any input; a goal that moves within the limits is followed exactly.

The exact inverse (0.) is re-entered from the tracked path only when motor 2's speed changes by
at most ``entry_accel_radps2 / |t|`` there (no sideways kick of the tilt), and only when motor 3
would be within its limits on both mirror branches.

The realised attitude is the forward kinematics of the motors; :class:`DriveOutput` gives it as
XYZ angles with their backward-difference rates and accelerations (the form
:func:`kinematics.head.head_cues` takes) and the angle between it and the command.

Pure numerics (floats, one tick at a time); no clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

TWO_PI = 2.0 * math.pi
Vec3 = tuple[float, float, float]

STRATEGIES = ("aim", "search")

#: Below this tilt (``|t| = sin beta'``) the azimuth is not steered (it has nothing to point at).
AZIMUTH_HOLD_TILT = 1e-9

#: The exact inverse is taken only while the azimuth rate the extrapolated tilt would ask for stays
#: below this share of the azimuth's speed (beyond it the look-ahead search plans the azimuth).
EXACT_AZIMUTH_SHARE = 0.5


@dataclass(frozen=True, slots=True)
class DriveParams:
    """Limits of the three drives and how the stage meets them (SI: rad/s, rad/s^2, s).

    Defaults: every motor at most 360 deg/s and 3600 deg/s^2; the tick is the pipeline's 10 ms.
    A limit of ``math.inf`` is no limit (the stage is then the exact continuous inverse).
    Invalid values raise ``ValueError`` naming the field.
    """

    dt_s: float = 0.01
    speed_limit_radps: Vec3 = (TWO_PI, TWO_PI, TWO_PI)
    accel_limit_radps2: Vec3 = (math.radians(3600.0),) * 3
    strategy: str = "aim"
    #: share of motor 2's speed and acceleration the azimuth may use (motor 3 turns with it)
    azimuth_share: float = 0.9
    #: lead times the azimuth may aim ahead by (the first is used on ties; keep 0 first)
    lead_candidates_s: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.4)
    #: how far each lead is rolled out to be scored
    horizon_s: float = 0.25
    #: off the exact inverse, the tilt given along the reached azimuth line is the commanded one
    #: projected on it times cos^align_power of the misalignment (0: the plain projection)
    align_power: float = 0.0
    #: strategy "aim": the azimuth aims at the tilt direction this far ahead (no search)
    aim_ahead_s: float = 0.0
    #: the tilt is extrapolated with its present velocity, fading with this time constant
    prediction_decay_s: float = 0.2
    #: while the tilt (now and as predicted) stays below this (rad), the azimuth parks on the
    #: nearest diagonal (45 deg off pitch and roll: half the swing to either); 0 = never park
    #: (the default: measured, parking helps sway onsets and hurts surge ones more)
    park_below_rad: float = 0.0
    #: strategy "aim" off the exact path: the azimuth heads for the line that captures most of the
    #: commanded tilt ``t`` around now, the principal axis of the second moment ``S + M``: ``S`` the
    #: recent ``t t^T`` (exponentially weighted with this time constant; 0: none) ...
    line_window_s: float = 0.1
    #: ... and ``M`` the mean of ``p p^T`` over the tilt extrapolated with its present velocity,
    #: ``p(s) = t + s tdot`` for ``s`` in ``[0, line_ahead_s]`` (closed form). Both 0: the tilt's
    #: instantaneous direction (and ``aim_ahead_s``), as before
    line_ahead_s: float = 0.2
    #: the exact inverse is re-entered only when motor 2's speed changes by at most
    #: ``entry_accel_radps2 / |t|`` per second there: a tilt ``|t|`` on an azimuth jerking at ``a``
    #: moves sideways at ``|t| a``, a false tangential cue (inf: whenever the motors can follow)
    entry_accel_radps2: float = 0.25
    #: off the exact path the tilt ``beta' = m3 - m2`` tracks its goal with at most this share of
    #: motor 3's acceleration relative to the azimuth (the tilt does not jolt onto its goal), motor 3
    #: kept within its own limits; 0: motor 3 tracks its own goal ``m2 + beta'`` at its limits
    tilt_accel_share: float = 0.3

    def __post_init__(self) -> None:
        if not (isinstance(self.dt_s, (int, float)) and math.isfinite(self.dt_s) and 0.0 < self.dt_s <= 1.0):
            raise ValueError(f"dt_s: must be in (0, 1] s, got {self.dt_s!r}")
        for name in ("speed_limit_radps", "accel_limit_radps2"):
            v = getattr(self, name)
            try:
                v = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: must be three positive numbers, got {v!r}") from None
            if len(v) != 3 or not all(x > 0.0 for x in v):  # nan fails; inf = no limit
                raise ValueError(f"{name}: must be three positive numbers, got {v!r}")
            object.__setattr__(self, name, v)
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy: must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}")
        if not (0.0 < self.azimuth_share <= 1.0):
            raise ValueError(f"azimuth_share: must be in (0, 1], got {self.azimuth_share!r}")
        leads = tuple(float(x) for x in self.lead_candidates_s)
        if not leads or not all(math.isfinite(x) and x >= 0.0 for x in leads):
            raise ValueError(f"lead_candidates_s: must be non-negative times, got {self.lead_candidates_s!r}")
        object.__setattr__(self, "lead_candidates_s", leads)
        for name in ("park_below_rad", "line_window_s", "line_ahead_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be >= 0, got {v!r}")
        if not (self.entry_accel_radps2 > 0.0):  # inf allowed, nan refused
            raise ValueError(f"entry_accel_radps2: must be > 0, got {self.entry_accel_radps2!r}")
        if not (0.0 <= self.tilt_accel_share <= 1.0):
            raise ValueError(f"tilt_accel_share: must be in [0, 1], got {self.tilt_accel_share!r}")
        for name in ("horizon_s", "prediction_decay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be > 0 s, got {v!r}")


DEFAULT_DRIVE_PARAMS = DriveParams()


_NAN = math.nan


class DriveState(NamedTuple):
    """The stage's memory: motor angles and speeds (continuous, rad and rad/s), the last motor
    goals (their speeds are what the trackers follow), the last commanded tilt vector, the
    realised XYZ attitude with its rate (for backward differences), and whether the last tick
    realised the command exactly.

    ``goal_rad`` and ``tilt_cmd`` are NaN before the first tick (none yet: every field keeps one
    type, so that the stage compiles, e.g. with numba in :mod:`cueing.evaluation.batch`)."""

    m_rad: Vec3 = (0.0, 0.0, 0.0)
    speed_radps: Vec3 = (0.0, 0.0, 0.0)
    goal_rad: Vec3 = (_NAN, _NAN, _NAN)
    tilt_cmd: tuple[float, float] = (_NAN, _NAN)
    attitude_rad: Vec3 = (0.0, 0.0, 0.0)
    attitude_rate_radps: Vec3 = (0.0, 0.0, 0.0)
    exact: bool = False
    #: the commanded tilt's recent second moment (Sxx, Sxy, Syy), see ``DriveParams.line_window_s``
    tilt_moment: Vec3 = (0.0, 0.0, 0.0)


class DriveOutput(NamedTuple):
    """What one tick realised: motors (rad, rad/s, rad/s^2), the cab attitude they give as XYZ
    angles (yaw, pitch, roll) with rates and accelerations, ``attitude_error_rad`` (the rotation
    angle between it and the commanded attitude) and ``exact`` (the command itself was realised)."""

    motors_rad: Vec3
    motor_speed_radps: Vec3
    motor_accel_radps2: Vec3
    attitude_rad: Vec3
    attitude_rate_radps: Vec3
    attitude_accel_radps2: Vec3
    attitude_error_rad: float
    exact: bool = False


_new = tuple.__new__  # a NamedTuple from its fields, without the keyword-handling __new__


def initial_state(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> DriveState:
    """Motors at rest on the paper's branch of a pose (home by default)."""
    from .polarstar import inverse

    m = tuple(float(x) for x in inverse(yaw, pitch, roll))
    return DriveState(m_rad=m, goal_rad=m, attitude_rad=(float(yaw), float(pitch), float(roll)))


# --- one motor ---------------------------------------------------------------------------------


def stoppable_speed(distance: float, accel: float, dt_s: float) -> float:
    """Largest speed ``v1`` toward a point ``distance`` away after which braking at ``accel``
    (``v1 - A T, v1 - 2 A T, ...``) stops on it: the exact discrete solution of
    ``v1 T + T sum_j (v1 - j A T)^+ = distance`` (negative when already beyond it). The one
    implementation: the platform limiter (:mod:`cueing.limits`) brakes toward its bounds with it,
    the drives toward their goals."""
    if distance <= 0.0:
        return distance / dt_s
    aT2 = accel * dt_s * dt_s
    if aT2 <= 0.0:  # an acceleration limit so small that a tick's worth underflows: the continuous rule
        return math.sqrt(2.0 * accel * distance)
    y = (math.sqrt(1.0 + 8.0 * distance / aT2) - 1.0) / 2.0
    if y < 1.0:  # within one tick's reach (always so with no acceleration limit, where inf * 0 is NaN)
        return distance / dt_s
    if y < 4503599627370496.0:  # 2^52
        n = math.floor(y)
    elif y == math.inf:  # braking at an acceleration next to nothing (a subnormal limit): the continuous rule
        return math.sqrt(2.0 * accel * distance)
    else:  # a float this large is a whole number (and numba's floor would overflow its int64)
        n = y
    return distance / (dt_s * (n + 1)) + 0.5 * accel * dt_s * n


def track_moving(x: float, v: float, goal_prev: float, goal: float, speed_limit: float, accel_limit: float, dt_s: float) -> float:
    """Next speed of a motor at ``x`` moving at ``v`` that follows a goal which was at
    ``goal_prev`` and is now at ``goal``: the goal's speed plus the braking-limited closing speed
    (relative to the goal), clipped to ``[v - A T, v + A T]`` and ``[-V, V]``. On the goal with
    the goal's speed, a goal moving within the limits is followed exactly."""
    w = (goal - goal_prev) / dt_s
    r = goal_prev - x
    closing = stoppable_speed(abs(r), accel_limit, dt_s)
    want = w + (closing if r > 0.0 else -closing)
    lo = max(v - accel_limit * dt_s, -speed_limit)
    hi = min(v + accel_limit * dt_s, speed_limit)
    if lo > hi:  # only from a state already beyond the speed limit: brake at the limit
        return v - accel_limit * dt_s if v > 0.0 else v + accel_limit * dt_s
    return lo if want < lo else (hi if want > hi else want)


# --- geometry (scalars) ------------------------------------------------------------------------


def _xyz_matrix(yaw: float, pitch: float, roll: float):
    ca, sa = math.cos(yaw), math.sin(yaw)
    cb, sb = math.cos(pitch), math.sin(pitch)
    cg, sg = math.cos(roll), math.sin(roll)
    return (
        (ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg),
        (sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg),
        (-sb, cb * sg, cb * cg),
    )


def _zyz_matrix(a: float, b: float, g: float):
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cg, sg = math.cos(g), math.sin(g)
    return (
        (ca * cb * cg - sa * sg, -ca * cb * sg - sa * cg, ca * sb),
        (sa * cb * cg + ca * sg, -sa * cb * sg + ca * cg, sa * sb),
        (-sb * cg, sb * sg, cb),
    )


def _angle_between(A, B) -> float:
    """Rotation angle of ``A^T B`` (rad), accurate for small angles: ``2 asin(|A - B|_F / sqrt 8)``."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            d = A[i][j] - B[i][j]
            s += d * d
    return 2.0 * math.asin(min(1.0, math.sqrt(s / 8.0)))


def _nearest(angle: float, ref: float, period: float = TWO_PI) -> float:
    return angle + period * round((ref - angle) / period)


def _wrap(a: float) -> float:
    return a - TWO_PI * round(a / TWO_PI)


# --- the azimuth -------------------------------------------------------------------------------


def _predict(t, tdot, s: float, decay_s: float):
    k = decay_s * (1.0 - math.exp(-s / decay_s)) if s > 0.0 else s
    return (t[0] + tdot[0] * k, t[1] + tdot[1] * k)


def _rollout(params: DriveParams, x: float, v: float, t, tdot, lead_s: float, steps: int, V: float, A: float):
    """Azimuth tracker aiming ``lead_s`` ahead, over ``steps`` ticks: ``(first speed, cost)``,
    the cost being the summed squared tilt left off the reached line, ``(t x u)^2``."""
    T = params.dt_s
    decay = params.prediction_decay_s
    ref = x
    goals = []
    for i in range(-1, steps):
        p = _predict(t, tdot, i * T + lead_s, decay)
        if p[0] * p[0] + p[1] * p[1] <= AZIMUTH_HOLD_TILT * AZIMUTH_HOLD_TILT:
            g = ref
        else:
            g = _nearest(math.atan2(p[1], p[0]), ref, math.pi)
        goals.append(g)
        ref = g
    cost = 0.0
    first = v
    for i in range(steps):
        v = track_moving(x, v, goals[i], goals[i + 1], V, A, T)
        x = x + v * T
        if i == 0:
            first = v
        tx, ty = _predict(t, tdot, i * T, decay)
        e = tx * math.sin(x) - ty * math.cos(x)
        cost += e * e
    return first, cost


def _line(S, ref: float) -> float:
    """The principal axis of the tilt's second moment ``S`` (the line capturing most of it), modulo
    pi nearest ``ref``; ``ref`` itself when ``S`` has no preferred line."""
    a, b = S[0] - S[2], 2.0 * S[1]
    if a * a + b * b <= AZIMUTH_HOLD_TILT ** 4:
        return ref
    return _nearest(0.5 * math.atan2(b, a), ref, math.pi)


def _moment(params: DriveParams, t, tdot, S):
    """The second moment the azimuth's line is the principal axis of: the recent tilt's ``S``
    plus the mean of ``p p^T`` over ``p(s) = t + s tdot``, ``s`` in ``[0, line_ahead_s]``."""
    H = params.line_ahead_s
    w1, w2 = 0.5 * H, H * H / 3.0
    xx = t[0] * t[0] + 2.0 * w1 * t[0] * tdot[0] + w2 * tdot[0] * tdot[0]
    xy = t[0] * t[1] + w1 * (t[0] * tdot[1] + t[1] * tdot[0]) + w2 * tdot[0] * tdot[1]
    yy = t[1] * t[1] + 2.0 * w1 * t[1] * tdot[1] + w2 * tdot[1] * tdot[1]
    if params.line_window_s > 0.0:
        if H <= 0.0:
            return S
        return (xx + S[0], xy + S[1], yy + S[2])
    return (xx, xy, yy)


def _azimuth_speed(params: DriveParams, state: DriveState, t, tdot, S) -> float:
    x, v = state.m_rad[1], state.speed_radps[1]
    V = params.azimuth_share * params.speed_limit_radps[1]
    A = params.azimuth_share * params.accel_limit_radps2[1]
    naive = params.strategy == "aim"
    if naive and (params.line_window_s > 0.0 or params.line_ahead_s > 0.0):
        # the line capturing most of the tilt around now; its speed from the same line a tick ago
        # (the tilt then, with the same velocity, and the window then)
        T = params.dt_s
        g0 = _line(_moment(params, (t[0] - tdot[0] * T, t[1] - tdot[1] * T), tdot, state.tilt_moment), x)
        return track_moving(x, v, g0, _line(_moment(params, t, tdot, S), g0), V, A, T)
    leads = params.lead_candidates_s  # (strategy "aim" uses none of them: its one lead is aim_ahead_s)
    steps = max(1, round(params.horizon_s / params.dt_s))
    if params.park_below_rad > 0.0 and not naive:
        ahead = _predict(t, tdot, steps * params.dt_s + max(leads), params.prediction_decay_s)
        lim2 = params.park_below_rad * params.park_below_rad
        if t[0] * t[0] + t[1] * t[1] < lim2 and ahead[0] * ahead[0] + ahead[1] * ahead[1] < lim2:
            park = _nearest(math.pi / 4.0, x, math.pi / 2.0)
            return track_moving(x, v, park, park, V, A, params.dt_s)
    if naive:
        return _rollout(params, x, v, t, tdot, params.aim_ahead_s, 1, V, A)[0]
    best_v, best_cost, first = 0.0, math.inf, True
    for lead in leads:
        v1, cost = _rollout(params, x, v, t, tdot, lead, steps, V, A)
        # a later lead must do clearly better (ties and rounding keep the earlier one)
        if first or cost < best_cost * (1.0 - 1e-9) - 1e-18:
            best_v, best_cost, first = v1, cost, False
    return best_v


def planned_line_speed(params: DriveParams, x: float, v: float, tilt_prev, line_rad: float) -> float:
    """Motor 2's speed toward a planner's tilt line ``line_rad`` (modulo pi, nearest the azimuth
    ``x``), the previous command's line as the goal's last position, within ``azimuth_share`` of
    the smaller of motors 2 and 3's limits (``tilt_prev``: the previous command's tilt vector, not
    zero). One tracker for both sides: :func:`cueing.mpc.on_reachable_line` moves the command onto
    the line it reaches, the stage moves motor 2 by it."""
    goal = _nearest(line_rad, x, _PI)
    prev = _nearest(math.atan2(tilt_prev[1], tilt_prev[0]), goal, _PI)
    Vs, As = params.speed_limit_radps, params.accel_limit_radps2
    share = params.azimuth_share
    return track_moving(x, v, prev, goal, share * min(Vs[1], Vs[2]), share * min(As[1], As[2]), params.dt_s)


# --- the stage ---------------------------------------------------------------------------------


_atan2, _cos, _sin, _hypot = math.atan2, math.cos, math.sin, math.hypot
_PI = math.pi


def step(
    params: DriveParams,
    state: DriveState,
    yaw: float,
    pitch: float,
    roll: float,
    rate_radps: Vec3 | None = None,
    accel_radps2: Vec3 | None = None,
    aim_rad: float | None = None,
) -> tuple[DriveState, DriveOutput]:
    """One tick: motor angles for the commanded attitude ``(yaw, pitch, roll)`` (XYZ angles, rad)
    within every motor's speed and acceleration limit, and the attitude they realise.

    ``rate_radps``/``accel_radps2``: the command's own XYZ rates and accelerations (the platform
    limiter's), passed through while the command is realised exactly (and was the tick before);
    otherwise the realised attitude's backward differences are given.

    ``aim_rad``: while the commanded tilt is zero, the world direction of the tilt that is coming
    (the cueing holds the cab level until the azimuth is on that line: :func:`cueing.stages.azimuth_gate`);
    the azimuth swings to it (modulo pi) at the limits of motors 2 and 3, motor 3 turning with it
    so the cab stays exactly level. None: the azimuth holds while the tilt is zero. While the
    commanded tilt is not zero, ``aim_rad`` is the line a planner moved the command onto (the
    MPC: :func:`cueing.mpc.on_reachable_line`): off the exact path the azimuth then heads for it
    with that planner's own tracker (the previous command's line as the goal's last position),
    not for the tilt's principal line, so both reach the same line."""
    if not (math.isfinite(yaw) and math.isfinite(pitch) and math.isfinite(roll)):
        raise ValueError("attitude (yaw, pitch, roll) must be finite")  # a constant message: numba compiles it
    T = params.dt_s
    Vs, As = params.speed_limit_radps, params.accel_limit_radps2
    cy, sy = _cos(yaw), _sin(yaw)
    cp, sp = _cos(pitch), _sin(pitch)
    cr, sr = _cos(roll), _sin(roll)
    r13 = cy * sp * cr + sy * sr
    r23 = sy * sp * cr - cy * sr
    t = (r13, r23)
    tp = state.tilt_cmd
    first = tp is None or tp[0] != tp[0]  # NaN (or None): no tilt yet
    if first:
        tp = t
    tdot = ((r13 - tp[0]) / T, (r23 - tp[1]) / T)
    S0 = state.tilt_moment
    if params.line_window_s > 0.0:
        k = 1.0 - math.exp(-T / params.line_window_s)
        S = (S0[0] + k * (r13 * r13 - S0[0]), S0[1] + k * (r13 * r23 - S0[1]), S0[2] + k * (r23 * r23 - S0[2]))
    else:
        S = S0
    p1, p2, p3 = state.m_rad
    v1o, v2o, v3o = state.speed_radps

    # 0. the exact continuous inverse (the branch whose azimuth is nearest motor 2, mod pi), taken
    # when every motor can follow it and the tilt, extrapolated over the look-ahead, stays far
    # enough from level that the azimuth will not need to run ahead of it (closed form: the
    # azimuth rate |t x tdot| / d^2 at the closest approach d of the extrapolated tilt)
    swing = None
    if aim_rad is not None and r13 * r13 + r23 * r23 <= AZIMUTH_HOLD_TILT * AZIMUTH_HOLD_TILT:
        goal = _nearest(aim_rad, p2, _PI)
        if goal != p2 or v2o != 0.0:
            swing = goal
    far = _far_from_level(params, t, tdot)
    if swing is None:
        fast = _exact(params, state, t, tdot, S, far, first, cy, sy, cp, sp, cr, sr, yaw, pitch, roll, rate_radps, accel_radps2)
        if fast is not None:
            return fast
    R = _xyz_matrix(yaw, pitch, roll)

    # 1. the azimuth (swinging at level: the limits motor 3 can follow too, so the tilt stays zero)
    if swing is not None:
        v2 = track_moving(p2, v2o, swing, swing, min(Vs[1], Vs[2]), min(As[1], As[2]), T)
    elif aim_rad is not None and not first and tp[0] * tp[0] + tp[1] * tp[1] > 1e-18:
        v2 = planned_line_speed(params, p2, v2o, tp, aim_rad)
    else:
        v2 = _azimuth_speed(params, state, t, tdot, S)
    a = p2 + v2 * T

    # 2. tilt and spin fitted to it: M = Rz(-a) R ~ Ry(beta) Rz(gamma)
    ca, sa = math.cos(a), math.sin(a)
    m13 = ca * R[0][2] + sa * R[1][2]
    m33 = R[2][2]
    if params.align_power > 0.0:
        # withhold the tilt the azimuth has not reached: cos^k of the line's misalignment
        m23 = -sa * R[0][2] + ca * R[1][2]
        h = m13 * m13 + m23 * m23
        if h > 0.0:
            m13 *= (m13 * m13 / h) ** (0.5 * params.align_power)
    m21 = -sa * R[0][0] + ca * R[1][0]
    m22 = -sa * R[0][1] + ca * R[1][1]
    beta = math.atan2(m13, m33)
    gamma = math.atan2(m21, m22)
    g3 = _nearest(a + beta, p3)
    g1 = _nearest(a + gamma, p1)
    if state.goal_rad is None or state.goal_rad[0] != state.goal_rad[0]:  # NaN (or None): no goal yet
        q1, q3, qb = g1, g3, g3 - a
    else:
        q1, q3 = _nearest(state.goal_rad[0], g1), _nearest(state.goal_rad[2], g3)
        qb = q3 - state.goal_rad[1]  # the tilt's goal a tick ago

    # 3. motors 1 and 3 follow their goals within their limits
    v1 = track_moving(p1, v1o, q1, g1, Vs[0], As[0], T)
    if params.tilt_accel_share > 0.0:
        # the tilt tracked relative to the azimuth (no jolt of the tilt closing on its goal), then
        # motor 3 kept within its own limits
        # (within what motor 3 has left beside the azimuth, either way it turns: mirrored commands
        # give mirrored motions)
        Vb = max(Vs[2] - abs(v2), 0.0)
        Ab = max(As[2] - abs(v2 - v2o) / T, 0.0)
        vbo = v3o - v2o
        vb = track_moving(p3 - p2, vbo, qb, g3 - a, Vb, min(params.tilt_accel_share * As[2], Ab), T)
        lo = max(vbo - Ab * T, -Vb)
        hi = min(vbo + Ab * T, Vb)
        if lo <= hi:  # (braking from beyond Vb: the speed bound first)
            vb = lo if vb < lo else (hi if vb > hi else vb)
        v3 = v2 + vb
        lo = max(v3o - As[2] * T, -Vs[2])
        hi = min(v3o + As[2] * T, Vs[2])
        if lo > hi:
            v3 = v3o - As[2] * T if v3o > 0.0 else v3o + As[2] * T
        else:
            v3 = lo if v3 < lo else (hi if v3 > hi else v3)
    else:
        v3 = track_moving(p3, v3o, q3, g3, Vs[2], As[2], T)
    m = (p1 + v1 * T, a, p3 + v3 * T)
    speed = (v1, v2, v3)
    accel = ((v1 - v1o) / T, (v2 - v2o) / T, (v3 - v3o) / T)

    # what the motors realise
    Rr = _zyz_matrix(m[1], m[2] - m[1], m[0] - m[1])
    err = _angle_between(Rr, R)
    ry = math.atan2(Rr[1][0], Rr[0][0])
    rp = math.atan2(-Rr[2][0], math.hypot(Rr[0][0], Rr[1][0]))
    rr = math.atan2(Rr[2][1], Rr[2][2])
    y0, pp0, r0 = state.attitude_rad
    ry = _nearest(ry, y0)  # yaw continuous with the last tick
    rate = ((ry - y0) / T, (rp - pp0) / T, (_wrap(rr - r0)) / T)
    w0 = state.attitude_rate_radps
    att_accel = ((rate[0] - w0[0]) / T, (rate[1] - w0[1]) / T, (rate[2] - w0[2]) / T)

    att = (ry, rp, r0 + _wrap(rr - r0))
    new_state = _new(DriveState, (m, speed, (g1, a, g3), t, att, rate, False, S))
    return new_state, _new(DriveOutput, (m, speed, accel, att, rate, att_accel, err, False))


def _far_from_level(params: DriveParams, t, tdot) -> bool:
    """Whether the tilt, extrapolated with its present velocity over the look-ahead, stays far
    enough from level that the azimuth rate it asks for, ``|t x tdot| / d^2`` at its closest
    approach ``d``, is below ``EXACT_AZIMUTH_SHARE`` of the azimuth's speed."""
    tx, ty = t
    dx, dy = tdot
    dd = dx * dx + dy * dy
    if dd > 0.0:
        cross = abs(tx * dy - ty * dx)
        if cross > 0.0:
            horizon = params.horizon_s + max(params.lead_candidates_s)
            s = -(tx * dx + ty * dy) / dd
            s = 0.0 if s < 0.0 else (horizon if s > horizon else s)
            cx, cyy = tx + dx * s, ty + dy * s
            d2 = cx * cx + cyy * cyy
            if cross >= EXACT_AZIMUTH_SHARE * params.azimuth_share * params.speed_limit_radps[1] * d2:
                return False
    return True


def _exact(params, state, t, tdot, S, far, first, cy, sy, cp, sp, cr, sr, yaw, pitch, roll, rate_radps, accel_radps2):
    """The exact tick, or None when the drives cannot follow it (or soon will not)."""
    T = params.dt_s
    V1, V2, V3 = params.speed_limit_radps
    A1, A2, A3 = params.accel_limit_radps2
    tx, ty = t
    if not far:
        return None
    p1, p2, p3 = state.m_rad
    o1, o2, o3 = state.speed_radps
    r31, r32, r33 = -sp, cp * sr, cp * cr
    s = _hypot(r31, r32)
    if s <= AZIMUTH_HOLD_TILT:
        e2 = e3 = p2
        e1 = _nearest(_atan2(sy * cp, cy * cp), p1)
    else:
        alpha = _atan2(ty, tx)
        k = round((p2 - alpha) / _PI)
        e2 = alpha + k * _PI
        if k & 1:
            e3 = _nearest(e2 - _atan2(s, r33), p3)
            e1 = _nearest(e2 + _atan2(r32, -r31) + _PI, p1)
        else:
            e3 = _nearest(e2 + _atan2(s, r33), p3)
            e1 = _nearest(e2 + _atan2(r32, -r31), p1)
    v1, v2, v3 = (e1 - p1) / T, (e2 - p2) / T, (e3 - p3) / T
    if not (state.exact or first) and abs(v2 - o2) * math.hypot(tx, ty) > params.entry_accel_radps2 * T:
        # re-entering from the tracked path: not with a jerk of the azimuth (a sideways kick of the tilt)
        return None
    if not (
        -V1 <= v1 <= V1 and -V2 <= v2 <= V2 and -V3 <= v3 <= V3
        and -A1 * T <= v1 - o1 <= A1 * T and -A2 * T <= v2 - o2 <= A2 * T and -A3 * T <= v3 - o3 <= A3 * T
    ):
        return None
    # motor 3 turns with the azimuth plus the tilt (m3 = m2 + beta'); on the mirrored command it
    # turns against it (-m2 + beta'): taken only when both would be within motor 3's limits, so
    # that mirrored commands leave the exact inverse on the same ticks
    wb, wa = (v3 - v2) - (o3 - o2), v2 - o2
    if not (abs(v3 - 2.0 * v2) <= V3 and abs(wb - wa) <= A3 * T):
        return None
    m = (e1, e2, e3)
    speed = (v1, v2, v3)
    accel = ((v1 - o1) / T, (v2 - o2) / T, (v3 - o3) / T)
    y0, p0, r0 = state.attitude_rad
    w0 = state.attitude_rate_radps
    if rate_radps is not None and accel_radps2 is not None and state.exact:
        att, rate, att_accel = (yaw, pitch, roll), rate_radps, accel_radps2
    else:
        att = (_nearest(yaw, y0), pitch, r0 + _wrap(roll - r0))
        rate = ((att[0] - y0) / T, (pitch - p0) / T, (att[2] - r0) / T)
        att_accel = ((rate[0] - w0[0]) / T, (rate[1] - w0[1]) / T, (rate[2] - w0[2]) / T)
    return (
        _new(DriveState, (m, speed, m, t, att, rate, True, S)),
        _new(DriveOutput, (m, speed, accel, att, rate, att_accel, 0.0, True)),
    )


def run(params: DriveParams, yaw, pitch, roll, state: DriveState | None = None):
    """The stage over a whole commanded history (sequences of floats): returns
    ``(motors (n, 3), speeds (n, 3), accels (n, 3), attitude (n, 3), error (n,))`` as numpy arrays."""
    import numpy as np

    st = state or DriveState()
    n = len(yaw)
    motors = np.empty((n, 3))
    speeds = np.empty((n, 3))
    accels = np.empty((n, 3))
    att = np.empty((n, 3))
    err = np.empty(n)
    for i in range(n):
        st, out = step(params, st, float(yaw[i]), float(pitch[i]), float(roll[i]))
        motors[i] = out.motors_rad
        speeds[i] = out.motor_speed_radps
        accels[i] = out.motor_accel_radps2
        att[i] = out.attitude_rad
        err[i] = out.attitude_error_rad
    return motors, speeds, accels, att, err
