"""Motor commands a real drive can follow: per-motor speed and acceleration limits, near level too.

The polar-star motors realise ``R_world_cab = Rz(alpha') Ry(beta') Rz(gamma')`` with
``m1 = alpha' + gamma'``, ``m2 = alpha'`` (the tilt azimuth), ``m3 = alpha' + beta'``
(:mod:`kinematics.polarstar`, which owns the geometry this stage uses). Near level the azimuth of
a smoothly moving tilt turns as ``1 / tilt``: leaving or passing home, an exact inverse asks
motor 2 (and motor 3 with it) for a quarter turn in one tick. This stage takes the commanded cab
attitude each tick and returns motor angles that keep every motor within its speed AND
acceleration limit, and the attitude they realise (which is what the pilot feels).

One tick, in order:

0. **Exact when it is safe.** The continuous inverse (:func:`kinematics.polarstar.nearest_motors`:
   the Z-Y-Z branch whose azimuth is nearest motor 2 modulo pi, every angle unwrapped nearest the
   last motors), taken when every motor can follow it within its limits *and* the tilt vector
   ``t = (r13, r23)``, extrapolated with its present velocity over ``lookahead_s``, stays far
   enough from level that the azimuth rate it will ask for, ``|t x tdot| / d^2`` at the closest
   approach ``d`` (:func:`kinematics.polarstar.closest_azimuth_rate`), is below
   ``EXACT_AZIMUTH_SHARE`` of the azimuth's speed. Closed form, a few microseconds; away from
   level this is every tick, and the commanded rates pass through. Leaving the exact inverse
   *before* the drives cannot follow it is what keeps the azimuth ahead of a level pass.
1. **Azimuth (motor 2).** The tilt must lie on the line the azimuth points along; only the line
   matters (``beta'`` may change sign: the mirrored branch). The azimuth heads for the line that
   captures most of the commanded tilt around now: the principal axis of its second moment, the
   last ``line_window_s`` (exponentially weighted) plus the next ``line_ahead_s`` extrapolated
   with the present velocity (both 0: the tilt's own direction). A tilt crossing near level along
   a line keeps its line while its direction turns half a turn (chasing the direction swings the
   small tilt sideways: a tilt ``b`` swung at azimuth rate ``w`` is a false rotation ``b w`` and,
   accelerating, a tangential cue at the head); a small tilt wandering about level weighs little
   in the moment. The azimuth may use ``azimuth_share`` of motor 2's speed and acceleration,
   leaving the rest to motor 3, which must turn with it *plus* the tilt's change. (At level with
   an aim, or given a planner's line, the azimuth heads there instead: see :func:`step`.)
2. **Tilt and spin (motors 3, 1)** are fitted to the azimuth reached: with ``M = Rz(-m2) R``,
   ``beta' = atan2(M13, M33)`` (the commanded tilt projected on the reached line: it only grows
   along the azimuth the drive has reached) and ``gamma' = atan2(M21, M22)``. The tilt
   ``beta' = m3 - m2`` is tracked relative to the azimuth, with ``tilt_accel_share`` of motor 3's
   acceleration (it does not jolt onto its goal) and within what motor 3 has left beside the
   azimuth *whichever way* it turns (``m3 = m2 + beta'`` on one mirror branch, ``-m2 + beta'`` on
   the other): mirrored commands give mirrored motions. Motor 1 tracks ``m2 + gamma'``.
3. Every motor **tracks** its goal with :func:`track_moving`: the goal's own speed plus, toward
   it, at most the speed from which braking at the limit still stops on it (the exact discrete
   :func:`stoppable_speed` rule (the platform limiter's too), here relative to the moving goal),
   then clipped to the acceleration interval ``v +- A T`` and the speed bound. From any state
   within the limits the next one is too, for any input; a goal that moves within the limits is
   followed exactly.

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

from .polarstar import (
    AZIMUTH_HOLD_TILT_RAD,
    TWO_PI,
    Matrix,
    Vec3,
    angle_between,
    cab_matrix,
    closest_azimuth_rate,
    inverse,
    motor_matrix,
    nearest_angle,
    nearest_motors,
    wrap_angle,
    xyz_of_matrix,
)

#: The exact inverse is taken only while the azimuth rate the extrapolated tilt would ask for stays
#: below this share of the azimuth's speed (beyond it the azimuth is planned).
EXACT_AZIMUTH_SHARE = 0.5

_PI = math.pi
_NAN = math.nan


@dataclass(frozen=True, slots=True)
class DriveParams:
    """Limits of the three drives and how the stage meets them (SI: rad/s, rad/s^2, s).

    Defaults: every motor at most 360 deg/s and 3600 deg/s^2; the tick is the pipeline's 10 ms.
    A limit of ``math.inf`` is no limit (the stage is then the exact continuous inverse). The
    chain builds it from :class:`cueing.params.CueingParams` (:func:`cueing.pipeline.drive_params`:
    ``dt_s``, ``motor_speed_limit_radps``, ``motor_accel_limit_radps2`` and the ``drive_*``
    fields, all settable in the config's ``[rig]`` table). Invalid values raise ``ValueError``
    naming the field.
    """

    dt_s: float = 0.01
    speed_limit_radps: Vec3 = (TWO_PI, TWO_PI, TWO_PI)
    accel_limit_radps2: Vec3 = (math.radians(3600.0),) * 3
    #: share of motor 2's speed and acceleration the azimuth may use (motor 3 turns with it)
    azimuth_share: float = 0.9
    #: how far ahead the tilt is extrapolated to decide whether the exact inverse is safe
    lookahead_s: float = 0.65
    #: the azimuth heads for the line that captures most of the commanded tilt ``t`` around now,
    #: the principal axis of the second moment ``S + M``: ``S`` the recent ``t t^T``
    #: (exponentially weighted with this time constant; 0: none) ...
    line_window_s: float = 0.1
    #: ... and ``M`` the mean of ``p p^T`` over the tilt extrapolated with its present velocity,
    #: ``p(s) = t + s tdot`` for ``s`` in ``[0, line_ahead_s]`` (closed form). Both 0: the tilt's
    #: instantaneous direction
    line_ahead_s: float = 0.2
    #: the exact inverse is re-entered only when motor 2's speed changes by at most
    #: ``entry_accel_radps2 / |t|`` per second there: a tilt ``|t|`` on an azimuth jerking at ``a``
    #: moves sideways at ``|t| a``, a false tangential cue (inf: whenever the motors can follow)
    entry_accel_radps2: float = 0.25
    #: off the exact path the tilt ``beta' = m3 - m2`` tracks its goal with at most this share of
    #: motor 3's acceleration relative to the azimuth (the tilt does not jolt onto its goal), motor 3
    #: kept within its own limits; 0: motor 3 tracks its own goal ``m2 + beta'`` at its limits
    tilt_accel_share: float = 0.3
    #: the azimuth's speed turning at level toward a tilt known to be coming (pre-positioning: the
    #: cab level and asked for nothing yet), and at least while the azimuth gate holds a tilt
    preposition_speed_radps: float = math.radians(45.0)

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
        if not (0.0 < self.azimuth_share <= 1.0):
            raise ValueError(f"azimuth_share: must be in (0, 1], got {self.azimuth_share!r}")
        for name in ("lookahead_s", "line_window_s", "line_ahead_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be >= 0 s, got {v!r}")
        if not (self.entry_accel_radps2 > 0.0):  # inf allowed, nan refused
            raise ValueError(f"entry_accel_radps2: must be > 0, got {self.entry_accel_radps2!r}")
        if not (0.0 <= self.tilt_accel_share <= 1.0):
            raise ValueError(f"tilt_accel_share: must be in [0, 1], got {self.tilt_accel_share!r}")
        if not (self.preposition_speed_radps > 0.0):  # inf allowed (the motors' limits), nan refused
            raise ValueError(f"preposition_speed_radps: must be > 0, got {self.preposition_speed_radps!r}")


DEFAULT_DRIVE_PARAMS = DriveParams()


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


class Command(NamedTuple):
    """One tick's command as the stage's phases read it: the attitude (XYZ angles, rad) and its
    ``R_world_cab``, the tilt vector ``t = (r13, r23)`` and its backward difference ``tdot``
    (1/s), the tilt's second moment with this tick in it, and whether this is the first tick."""

    attitude_rad: Vec3
    R: Matrix
    tilt: tuple[float, float]
    tilt_rate: tuple[float, float]
    moment: Vec3
    first: bool


class Goals(NamedTuple):
    """Motors 1 and 3's goals fitted to the azimuth reached (``g1``, ``g3``; ``gb = g3 - m2`` the
    tilt's) and where they were a tick ago (``q1``, ``q3``, ``qb``), unwrapped next to them."""

    g1: float
    g3: float
    gb: float
    q1: float
    q3: float
    qb: float


_new = tuple.__new__  # a NamedTuple from its fields, without the keyword-handling __new__


def initial_state(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> DriveState:
    """Motors at rest on the paper's branch of a pose (home by default)."""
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


# --- the azimuth -------------------------------------------------------------------------------


def _line(S, ref: float) -> float:
    """The principal axis of the tilt's second moment ``S`` (the line capturing most of it), modulo
    pi nearest ``ref``; ``ref`` itself when ``S`` has no preferred line."""
    a, b = S[0] - S[2], 2.0 * S[1]
    if a * a + b * b <= AZIMUTH_HOLD_TILT_RAD ** 4:
        return ref
    return nearest_angle(0.5 * math.atan2(b, a), ref, _PI)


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


def _principal_line_speed(params: DriveParams, state: DriveState, cmd: Command) -> float:
    """Motor 2's speed toward the line capturing most of the tilt around now, within
    ``azimuth_share`` of its limits; the goal's speed from the same line a tick ago (the tilt
    then, with the same velocity, and the window then)."""
    x, v = state.m_rad[1], state.speed_radps[1]
    V = params.azimuth_share * params.speed_limit_radps[1]
    A = params.azimuth_share * params.accel_limit_radps2[1]
    T = params.dt_s
    t, tdot = cmd.tilt, cmd.tilt_rate
    g0 = _line(_moment(params, (t[0] - tdot[0] * T, t[1] - tdot[1] * T), tdot, state.tilt_moment), x)
    return track_moving(x, v, g0, _line(_moment(params, t, tdot, cmd.moment), g0), V, A, T)


def planned_line_speed(params: DriveParams, x: float, v: float, tilt_prev, line_rad: float) -> float:
    """Motor 2's speed toward a planner's tilt line ``line_rad`` (modulo pi, nearest the azimuth
    ``x``), the previous command's line as the goal's last position, within ``azimuth_share`` of
    the smaller of motors 2 and 3's limits (``tilt_prev``: the previous command's tilt vector, not
    zero). Used off the exact path only: the command is put on a reachable line upstream
    (:func:`cueing.feasible.feasible_step`, with its own, slower tracker), so the stage reaches
    here only where the motors could not follow that command."""
    goal = nearest_angle(line_rad, x, _PI)
    prev = nearest_angle(math.atan2(tilt_prev[1], tilt_prev[0]), goal, _PI)
    Vs, As = params.speed_limit_radps, params.accel_limit_radps2
    share = params.azimuth_share
    return track_moving(x, v, prev, goal, share * min(Vs[1], Vs[2]), share * min(As[1], As[2]), params.dt_s)


def _azimuth_speed(params: DriveParams, state: DriveState, cmd: Command, swing, aim_rad, swing_speed_radps: float) -> float:
    """Motor 2's speed off the exact path: swinging at level to ``swing`` (at the limits motor 3
    can follow too, so the tilt stays zero), toward a planner's line ``aim_rad``, or toward the
    tilt's principal line."""
    p2, v2o = state.m_rad[1], state.speed_radps[1]
    Vs, As = params.speed_limit_radps, params.accel_limit_radps2
    tp = state.tilt_cmd
    if swing is not None:
        return track_moving(p2, v2o, swing, swing, min(Vs[1], Vs[2], swing_speed_radps), min(As[1], As[2]), params.dt_s)
    if aim_rad is not None and not cmd.first and tp[0] * tp[0] + tp[1] * tp[1] > 1e-18:
        return planned_line_speed(params, p2, v2o, tp, aim_rad)
    return _principal_line_speed(params, state, cmd)


# --- the stage ---------------------------------------------------------------------------------


def step(
    params: DriveParams,
    state: DriveState,
    yaw: float,
    pitch: float,
    roll: float,
    rate_radps: Vec3 | None = None,
    accel_radps2: Vec3 | None = None,
    aim_rad: float | None = None,
    swing_speed_radps: float = math.inf,
) -> tuple[DriveState, DriveOutput]:
    """One tick: motor angles for the commanded attitude ``(yaw, pitch, roll)`` (XYZ angles, rad)
    within every motor's speed and acceleration limit, and the attitude they realise.

    ``rate_radps``/``accel_radps2``: the command's own XYZ rates and accelerations (the platform
    limiter's), passed through while the command is realised exactly (and was the tick before);
    otherwise the realised attitude's backward differences are given.

    ``aim_rad``: while the commanded tilt is zero, the world direction of the tilt that is coming
    (the cueing holds the cab level until the azimuth is on that line: :func:`cueing.stages.azimuth_gate`);
    the azimuth swings to it (modulo pi) at the limits of motors 2 and 3, motor 3 turning with it
    so the cab stays exactly level, at most at ``swing_speed_radps``. None: the azimuth holds while
    the tilt is zero. While the
    commanded tilt is not zero, ``aim_rad`` is the line a planner moved the command onto (the
    feasible-motion stage: :func:`cueing.feasible.feasible_step`): off the exact path the azimuth then heads for it
    with that planner's own tracker (the previous command's line as the goal's last position),
    not for the tilt's principal line, so both reach the same line."""
    if not (math.isfinite(yaw) and math.isfinite(pitch) and math.isfinite(roll)):
        raise ValueError("attitude (yaw, pitch, roll) must be finite")  # a constant message: numba compiles it
    cmd = _command(params, state, yaw, pitch, roll)
    p1, p2, p3 = state.m_rad
    v1o, v2o, v3o = state.speed_radps
    T = params.dt_s
    swing = None  # at level with an aim: the azimuth's goal
    t = cmd.tilt
    if aim_rad is not None and t[0] * t[0] + t[1] * t[1] <= AZIMUTH_HOLD_TILT_RAD * AZIMUTH_HOLD_TILT_RAD:
        goal = nearest_angle(aim_rad, p2, _PI)
        if goal != p2 or v2o != 0.0:
            swing = goal
    if swing is None and (aim_rad is not None or _far_from_level(params, cmd)):  # a planner's line: the command is feasible
        fast = _exact(params, state, cmd, rate_radps, accel_radps2)
        if fast is not None:
            return fast
    v2 = _azimuth_speed(params, state, cmd, swing, aim_rad, swing_speed_radps)
    a = p2 + v2 * T
    goals = _fitted_goals(state, cmd.R, a)
    v1 = track_moving(p1, v1o, goals.q1, goals.g1, params.speed_limit_radps[0], params.accel_limit_radps2[0], T)
    v3 = _motor3_speed(params, state, v2, goals)
    m = (p1 + v1 * T, a, p3 + v3 * T)
    speed = (v1, v2, v3)
    accel = ((v1 - v1o) / T, (v2 - v2o) / T, (v3 - v3o) / T)
    att, rate, att_accel, err = _realised(params, state, cmd.R, m)
    new_state = _new(DriveState, (m, speed, (goals.g1, a, goals.g3), t, att, rate, False, cmd.moment))
    return new_state, _new(DriveOutput, (m, speed, accel, att, rate, att_accel, err, False))


def _command(params: DriveParams, state: DriveState, yaw: float, pitch: float, roll: float) -> Command:
    """The tick's :class:`Command`: the attitude's matrix, tilt vector and its velocity (zero on
    the first tick) and the tilt's second moment with this tick in it."""
    T = params.dt_s
    R = cab_matrix(yaw, pitch, roll)
    r13, r23 = R[0][2], R[1][2]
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
    return _new(Command, ((yaw, pitch, roll), R, t, tdot, S, first))


def _far_from_level(params: DriveParams, cmd: Command) -> bool:
    """Whether the tilt, extrapolated with its present velocity over ``lookahead_s``, stays far
    enough from level that the azimuth rate it asks for, ``|t x tdot| / d^2`` at its closest
    approach ``d``, is below ``EXACT_AZIMUTH_SHARE`` of the azimuth's speed."""
    cross, d2 = closest_azimuth_rate(cmd.tilt, cmd.tilt_rate, params.lookahead_s)
    return not (cross > 0.0 and cross >= EXACT_AZIMUTH_SHARE * params.azimuth_share * params.speed_limit_radps[1] * d2)


def _within_limits(params: DriveParams, speed: Vec3, prev_speed: Vec3) -> bool:
    """Whether every motor's speed is within its limit and changed by at most its acceleration
    limit over the tick."""
    T = params.dt_s
    V1, V2, V3 = params.speed_limit_radps
    A1, A2, A3 = params.accel_limit_radps2
    v1, v2, v3 = speed
    o1, o2, o3 = prev_speed
    return (
        -V1 <= v1 <= V1 and -V2 <= v2 <= V2 and -V3 <= v3 <= V3
        and -A1 * T <= v1 - o1 <= A1 * T and -A2 * T <= v2 - o2 <= A2 * T and -A3 * T <= v3 - o3 <= A3 * T
    )


def _exact(params: DriveParams, state: DriveState, cmd: Command, rate_radps, accel_radps2):
    """The exact tick, or None when the drives cannot follow it."""
    T = params.dt_s
    p1, p2, p3 = state.m_rad
    o1, o2, o3 = state.speed_radps
    m = nearest_motors(cmd.R, state.m_rad)[0]
    e1, e2, e3 = m
    v1, v2, v3 = (e1 - p1) / T, (e2 - p2) / T, (e3 - p3) / T
    tx, ty = cmd.tilt
    if not (state.exact or cmd.first) and abs(v2 - o2) * math.hypot(tx, ty) > params.entry_accel_radps2 * T:
        # re-entering from the tracked path: not with a jerk of the azimuth (a sideways kick of the tilt)
        return None
    speed = (v1, v2, v3)
    if not _within_limits(params, speed, state.speed_radps):
        return None
    # motor 3 turns with the azimuth plus the tilt (m3 = m2 + beta'); on the mirrored command it
    # turns against it (-m2 + beta'): taken only when both would be within motor 3's limits, so
    # that mirrored commands leave the exact inverse on the same ticks
    wb, wa = (v3 - v2) - (o3 - o2), v2 - o2
    if not (abs(v3 - 2.0 * v2) <= params.speed_limit_radps[2] and abs(wb - wa) <= params.accel_limit_radps2[2] * T):
        return None
    accel = ((v1 - o1) / T, (v2 - o2) / T, (v3 - o3) / T)
    yaw, pitch, roll = cmd.attitude_rad
    y0, p0, r0 = state.attitude_rad
    w0 = state.attitude_rate_radps
    if rate_radps is not None and accel_radps2 is not None and state.exact:
        att, rate, att_accel = cmd.attitude_rad, rate_radps, accel_radps2
    else:
        att = (nearest_angle(yaw, y0), pitch, r0 + wrap_angle(roll - r0))
        rate = ((att[0] - y0) / T, (pitch - p0) / T, (att[2] - r0) / T)
        att_accel = ((rate[0] - w0[0]) / T, (rate[1] - w0[1]) / T, (rate[2] - w0[2]) / T)
    return (
        _new(DriveState, (m, speed, m, cmd.tilt, att, rate, True, cmd.moment)),
        _new(DriveOutput, (m, speed, accel, att, rate, att_accel, 0.0, True)),
    )


def _fitted_goals(state: DriveState, R: Matrix, a: float) -> Goals:
    """Tilt and spin fitted to the azimuth ``a`` reached, ``M = Rz(-a) R ~ Ry(beta') Rz(gamma')``:
    motors 1 and 3's goals ``a + gamma'``, ``a + beta'`` and where they were a tick ago."""
    p1, _, p3 = state.m_rad
    ca, sa = math.cos(a), math.sin(a)
    m13 = ca * R[0][2] + sa * R[1][2]
    m33 = R[2][2]
    m21 = -sa * R[0][0] + ca * R[1][0]
    m22 = -sa * R[0][1] + ca * R[1][1]
    beta = math.atan2(m13, m33)
    gamma = math.atan2(m21, m22)
    g3 = nearest_angle(a + beta, p3)
    g1 = nearest_angle(a + gamma, p1)
    q = state.goal_rad
    if q is None or q[0] != q[0]:  # NaN (or None): no goal yet
        return _new(Goals, (g1, g3, g3 - a, g1, g3, g3 - a))
    q1, q3 = nearest_angle(q[0], g1), nearest_angle(q[2], g3)
    return _new(Goals, (g1, g3, g3 - a, q1, q3, q3 - q[1]))  # qb: the tilt's goal a tick ago


def _clip_speed(v: float, v_prev: float, speed_limit: float, accel_limit: float, dt_s: float) -> float:
    """``v`` clipped to ``[v_prev - A T, v_prev + A T]`` and ``[-V, V]`` (from beyond the speed
    limit: braking at the limit)."""
    lo = max(v_prev - accel_limit * dt_s, -speed_limit)
    hi = min(v_prev + accel_limit * dt_s, speed_limit)
    if lo > hi:
        return v_prev - accel_limit * dt_s if v_prev > 0.0 else v_prev + accel_limit * dt_s
    return lo if v < lo else (hi if v > hi else v)


def _motor3_speed(params: DriveParams, state: DriveState, v2: float, goals: Goals) -> float:
    """Motor 3's speed: the tilt ``m3 - m2`` tracked relative to the azimuth (no jolt closing on
    its goal) within what motor 3 has left beside the azimuth either way it turns (mirrored
    commands give mirrored motions), then motor 3 kept within its own limits; with
    ``tilt_accel_share`` 0 motor 3 tracks its own goal at its limits."""
    T = params.dt_s
    V3, A3 = params.speed_limit_radps[2], params.accel_limit_radps2[2]
    p2, p3 = state.m_rad[1], state.m_rad[2]
    v2o, v3o = state.speed_radps[1], state.speed_radps[2]
    if not params.tilt_accel_share > 0.0:
        return track_moving(p3, v3o, goals.q3, goals.g3, V3, A3, T)
    Vb = max(V3 - abs(v2), 0.0)
    Ab = max(A3 - abs(v2 - v2o) / T, 0.0)
    vbo = v3o - v2o
    vb = track_moving(p3 - p2, vbo, goals.qb, goals.gb, Vb, min(params.tilt_accel_share * A3, Ab), T)
    lo = max(vbo - Ab * T, -Vb)
    hi = min(vbo + Ab * T, Vb)
    if lo <= hi:  # (braking from beyond Vb: the speed bound first)
        vb = lo if vb < lo else (hi if vb > hi else vb)
    return _clip_speed(v2 + vb, v3o, V3, A3, T)


def _realised(params: DriveParams, state: DriveState, R: Matrix, m: Vec3):
    """What the motors ``m`` realise: the XYZ attitude (yaw continuous with the last tick), its
    backward-difference rate and acceleration, and the rotation angle to the command ``R``."""
    T = params.dt_s
    Rr = motor_matrix(m)
    err = angle_between(Rr, R)
    ry, rp, rr = xyz_of_matrix(Rr)
    y0, pp0, r0 = state.attitude_rad
    ry = nearest_angle(ry, y0)  # yaw continuous with the last tick
    rate = ((ry - y0) / T, (rp - pp0) / T, (wrap_angle(rr - r0)) / T)
    w0 = state.attitude_rate_radps
    att_accel = ((rate[0] - w0[0]) / T, (rate[1] - w0[1]) / T, (rate[2] - w0[2]) / T)
    att = (ry, rp, r0 + wrap_angle(rr - r0))
    return att, rate, att_accel, err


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
