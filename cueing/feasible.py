"""The feasible-motion stage: the one place that owns the cab's bounds.

Every algorithm proposes a cab attitude (its targets); this stage turns it into the commanded
motion of the next tick, which

0. heads for the pitch and roll targets as a tracker: where the cab is behind them (held back by
   a bound or by the azimuth) it closes in with the braking rule, without overshoot
   (:func:`tracked_target`); yaw, which no line holds back and whose return home (the AWF's) is
   a rate rule, goes to the limiter as it is;
1. keeps the platform's bounds on every axis: angle, XYZ rate, angular acceleration and braking
   in time (:func:`cueing.limits.limit_axis`, per axis), and
2. lies on a tilt line the azimuth (motor 2) reaches this tick within its speed and acceleration
   limits, so that the drives (:func:`kinematics.drive_limits.step`) realise it exactly and the
   motion the rig makes is the commanded one.

A polar-star cab tilts only along the line its azimuth points (modulo pi). Far from level the
line of a tilt path turns slowly and point 2 holds of itself. Near level it turns as
``1 / tilt``: a tilt path passing close to level asks the azimuth for more than it can give.
There the stage keeps the next tilt on the line the azimuth reaches (the reachable azimuth
nearest the wanted one) and, on that line, as close to the platform limiter's choice as the
per-axis box of next positions the cab's bounds allow. The tilt then turns no faster than the
azimuth, with the cab's own rate and acceleration: it departs from the proposal smoothly, and
returns to it the same way, with no catch-up.

The azimuth's share: while the cab tilts, the azimuth may turn at most ``AZIMUTH_SPEED_SHARE``
of motor 2's speed (motor 3 turns with it plus the tilt's own change, ``m3 = m2 + beta'``) and
``AZIMUTH_ACCEL_SHARE`` of its acceleration. From rest at level the
azimuth gate (:func:`cueing.stages.azimuth_gate`) holds the cab level until the azimuth is on the
target's line.

The stage's memory is the chain's (:class:`cueing.chain.ChainState`): the last targets and the
line the azimuth tracked.

Pure numerics, floats, one tick at a time.
"""

from __future__ import annotations

import math

from kinematics.drive_limits import DriveParams, DriveState, stoppable_speed, track_moving

from .limits import speed_interval
from .stages import LIMIT_AZIMUTH, limits_step

Triple = tuple[float, float, float]

#: the azimuth's share of motor 2's speed while the cab tilts (motor 3 turns with the azimuth
#: plus the tilt's own change)
AZIMUTH_SPEED_SHARE = 0.2
#: ... and of its acceleration
AZIMUTH_ACCEL_SHARE = 0.8
#: where no reachable line meets the box the cab's bounds allow, the acceleration bound gives up
#: to this factor (the rate bound and braking onto the angle bounds hold)
GAP_ACCEL_FACTOR = 2.0
#: the share of the cab's acceleration bound with which it closes on a target it is behind (the
#: catch-up is felt at the head: gently, and the target's own motion is followed in full)
CLOSING_SHARE = 0.05
#: near the target the closing speed is the distance over this (a linear, smooth approach: no
#: deadbeat step that the next tick's constraints undo, which would chatter at the head)
CLOSING_TIME_S = 0.2
#: a limiter's tilt within this of the line the azimuth reaches is on it (rad)
LINE_TOLERANCE_RAD = 1e-9
#: a tilt (``|t| = sin beta'``) at most this is level: no line to keep
LEVEL_TILT = 1e-9

_HALF_PI = 0.5 * math.pi


def body_tilt(pitch: float, roll: float) -> tuple[float, float]:
    """The cab's tilt in the yawed frame, ``b = (sin p cos r, -sin r)``: the world tilt
    (:func:`kinematics.polarstar.tilt_vector`) is ``Rz(yaw) b``."""
    return math.sin(pitch) * math.cos(roll), -math.sin(roll)


def _along_line(s: float, c: float, q: float) -> tuple[float, float]:
    """Pitch and roll of the tilt ``s (c, q)`` in the yawed frame (``c, q`` the line's cosine and
    sine, ``|s| < 1``)."""
    sr = -s * q
    roll = math.asin(max(-1.0, min(1.0, sr)))
    pitch = math.asin(max(-1.0, min(1.0, s * c / math.cos(roll))))
    return pitch, roll


def _roll_span(q: float, sin_lo: float, sin_hi: float) -> tuple[float, float]:
    """The ``s`` for which the roll of ``s (c, q)`` lies in ``[asin sin_lo, asin sin_hi]``
    (``sin r = -s q``)."""
    if q == 0.0:
        return (-math.inf, math.inf) if sin_lo <= 0.0 <= sin_hi else (math.inf, -math.inf)
    a, b = -sin_hi / q, -sin_lo / q
    return (a, b) if a <= b else (b, a)


def _pitch_span(c: float, q: float, sin_lo: float, sin_hi: float) -> tuple[float, float]:
    """The ``s`` for which the pitch of ``s (c, q)`` lies in ``[asin sin_lo, asin sin_hi]``:
    ``sin p = s c / sqrt(1 - s^2 q^2)``, monotone in ``s``, inverted in closed form."""
    if c == 0.0:
        return (-math.inf, math.inf) if sin_lo <= 0.0 <= sin_hi else (math.inf, -math.inf)
    a = sin_lo / math.sqrt(c * c + sin_lo * sin_lo * q * q)
    b = sin_hi / math.sqrt(c * c + sin_hi * sin_hi * q * q)
    return (a, b) if c > 0.0 else (-b, -a)


def _least_excess(p_lo: float, p_hi: float, r_lo: float, r_hi: float, wp: float, wr: float) -> float:
    """Where the pitch span ``[p_lo, p_hi]`` and the roll span ``[r_lo, r_hi]`` of ``s`` do not
    meet: the ``s`` between them at which pitch and roll leave their spans by the same angle
    (an ``s`` step moves pitch by about ``wp`` and roll by ``wr`` of it)."""
    if p_hi < r_lo:
        a, b, wa, wb = p_hi, r_lo, wp, wr
    else:
        a, b, wa, wb = r_hi, p_lo, wr, wp
    if not (math.isfinite(a) and math.isfinite(b)) or wa + wb <= 0.0:
        return a if math.isfinite(a) else b
    return (wa * a + wb * b) / (wa + wb)


def reachable_azimuth(want_rad: float, want_prev_rad: float, azimuth_rad: float, azimuth_speed_radps: float, drive: DriveParams) -> float:
    """The azimuth next tick, tracking the wanted line ``want_rad`` (already the line angle nearest
    the azimuth; ``want_prev_rad`` where it was a tick ago, inf: nowhere) within the azimuth's
    shares of motors 2 and 3's speed and acceleration limits: the line's own speed plus, toward
    it, at most the speed from which braking still stops on it
    (:func:`kinematics.drive_limits.track_moving`), so a line the azimuth follows is followed
    exactly and one it lags behind is caught up with no overshoot."""
    V = AZIMUTH_SPEED_SHARE * min(drive.speed_limit_radps[1], drive.speed_limit_radps[2])
    A = AZIMUTH_ACCEL_SHARE * min(drive.accel_limit_radps2[1], drive.accel_limit_radps2[2])
    prev = want_rad if not math.isfinite(want_prev_rad) else want_rad + wrap_half(want_prev_rad - want_rad)
    return azimuth_rad + track_moving(azimuth_rad, azimuth_speed_radps, prev, want_rad, V, A, drive.dt_s) * drive.dt_s


def azimuth_span(azimuth_rad: float, azimuth_speed_radps: float, drive: DriveParams) -> tuple[float, float]:
    """The azimuths reachable next tick within the azimuth's shares of motors 2 and 3's limits."""
    T = drive.dt_s
    V = AZIMUTH_SPEED_SHARE * min(drive.speed_limit_radps[1], drive.speed_limit_radps[2])
    A = AZIMUTH_ACCEL_SHARE * min(drive.accel_limit_radps2[1], drive.accel_limit_radps2[2]) * T
    lo, hi = max(azimuth_speed_radps - A, -V), min(azimuth_speed_radps + A, V)
    if lo > hi:  # faster than the share (a swing at level just ended): braking
        lo = hi = azimuth_speed_radps - A if azimuth_speed_radps > 0.0 else azimuth_speed_radps + A
    return azimuth_rad + lo * T, azimuth_rad + hi * T


def _box_lines(yaw: float, line_rad: float, p_lo: float, p_hi: float, r_lo: float, r_hi: float) -> tuple[float, float]:
    """The world tilt lines through the box of pitch ``[p_lo, p_hi]`` and roll ``[r_lo, r_hi]``
    (at ``yaw``), as an interval of line angles next to ``line_rad``; everything when the box holds
    level."""
    if p_lo <= 0.0 <= p_hi and r_lo <= 0.0 <= r_hi:
        return -math.inf, math.inf
    lo, hi = math.inf, -math.inf
    for pc in (p_lo, p_hi):
        for rc in (r_lo, r_hi):
            bx, by = body_tilt(pc, rc)
            d = wrap_half(yaw + math.atan2(by, bx) - line_rad)
            lo, hi = min(lo, d), max(hi, d)
    return line_rad + lo, line_rad + hi


def wrap_half(angle_rad: float) -> float:
    """``angle_rad`` modulo pi, in ``[-pi/2, pi/2)``: the difference of two lines."""
    return angle_rad - math.pi * math.floor((angle_rad + _HALF_PI) / math.pi)


def tracked_target(target: float, target_prev: float, x: float, v: float, accel_bound: float, dt_s: float) -> float:
    """Where the cab heads this tick on one axis for a ``target`` that was at ``target_prev`` a
    tick ago, from ``x`` moving at ``v``: the target's own step plus, toward it, at most the
    speed from which braking at ``CLOSING_SHARE`` of the acceleration bound still stops on it
    (:func:`kinematics.drive_limits.track_moving`'s rule), that closing speed changing by at
    most as much a tick (the platform limiter then clips to the bounds). On the target it is the target; behind it (held back by a bound or by the
    azimuth) the cab closes in without overshoot instead of accelerating at the bound and
    passing it."""
    r = target_prev - x
    if r == 0.0:
        return target
    a = CLOSING_SHARE * accel_bound
    w = (target - target_prev) / dt_s  # the target's own speed
    closing = min(stoppable_speed(abs(r), a, dt_s), abs(r) / CLOSING_TIME_S)
    want = w + (closing if r > 0.0 else -closing)
    # the closing part grows by at most a T a tick, and turns round through zero no faster (the
    # target's own motion is followed in full): allowed to reverse at once, it chattered against
    # a constraint that pushes the cab the other way (the reachable line), tick by tick
    c = v - w
    lo, hi = w + min(c, 0.0) - a * dt_s, w + max(c, 0.0) + a * dt_s
    want = lo if want < lo else (hi if want > hi else want)
    return x + want * dt_s


def feasible_step(params, drive: DriveParams, angles_rad: Triple, rates_radps: Triple, targets_rad: Triple, awf_active, motors: DriveState, want_prev_rad: float, held: bool, targets_prev: Triple = (0.0, 0.0, 0.0), track: bool = False, goals: Triple = (0.0, 0.0, 0.0)):
    """The next commanded cab motion for ``targets_rad`` from the cab at ``angles_rad`` moving at
    ``rates_radps``, the drives at ``motors`` (the azimuth is motor 2), ``want_prev_rad`` the line
    the azimuth tracked a tick ago (inf: none); ``held``: the azimuth gate holds the cab level
    this tick; ``goals`` where the targets head and
    ``targets_prev`` the goals a tick ago; ``track``: close on the goals as on a path (else the
    platform limiter alone, on the targets). Returns ``(angles, rates, accels,
    limit_active, line_rad, want_rad)``: ``line_rad`` the tilt line the command lies on (None
    while level), the drives' aim off their exact path; ``want_rad`` the line the limiter's tilt
    wanted (inf while level: the next tick's ``want_prev_rad``; not NaN, so that states compare equal)."""
    if track:  # the cab closes on the goals as on a path: no overshoot where it is behind
        p, dt = params, params.dt_s
        targets_rad = (
            targets_rad[0],  # yaw: the limiter alone (the AWF's return home is a rate rule; no line holds yaw back)
            tracked_target(goals[1], targets_prev[1], angles_rad[1], rates_radps[1], p.pitch_accel_bound_radps2, dt),
            tracked_target(goals[2], targets_prev[2], angles_rad[2], rates_radps[2], p.roll_accel_bound_radps2, dt),
        )
    cab, cab_rates, cab_accels, why = limits_step(params, angles_rad, rates_radps, targets_rad, awf_active)
    if held or not drive.speed_limit_radps[1] < math.inf:
        return cab, cab_rates, cab_accels, why, None, math.inf
    yaw1, p1, r1 = cab
    bx, by = body_tilt(p1, r1)
    if bx * bx + by * by <= LEVEL_TILT * LEVEL_TILT:
        return cab, cab_rates, cab_accels, why, None, math.inf
    # the world direction of the limiter's tilt, as the line nearest the azimuth
    azimuth_rad, azimuth_speed_radps = motors.m_rad[1], motors.speed_radps[1]
    want = azimuth_rad + wrap_half(yaw1 + math.atan2(by, bx) - azimuth_rad)
    a1 = reachable_azimuth(want, want_prev_rad, azimuth_rad, azimuth_speed_radps, drive)
    if abs(a1 - want) <= LINE_TOLERANCE_RAD:
        return cab, cab_rates, cab_accels, why, want, want
    angles, rates, accels, why, a1 = _on_line(params, drive, motors, angles_rad, rates_radps, cab, cab_rates, cab_accels, why, a1)
    # the line's next step is measured from the line the command is on: the tilt moved onto it
    # is not the wanted line moving (counted as its speed, the azimuth would chase its own wake)
    return angles, rates, accels, why, a1, a1


def _on_line(params, drive: DriveParams, motors: DriveState, angles_rad: Triple, rates_radps: Triple, cab: Triple, cab_rates: Triple, cab_accels: Triple, why, line_rad: float):
    """The command moved onto the world tilt line ``line_rad``: of its points within the box of
    next positions the cab's bounds allow, the one nearest the limiter's choice ``cab``. Where
    the line misses the box, the reachable line nearest it; where every reachable line misses
    it, the point of the line where pitch and roll leave their spans by the same angle, within
    the angle bounds: the drives follow it, and the rate or acceleration bound gives a little on
    that tick.
    Returns ``(angles, rates, accels, limit_active, line_rad)``."""
    p, dt = params, params.dt_s
    yaw1, p1, r1 = cab
    lo_p, _, hi_p, _ = speed_interval(angles_rad[1], rates_radps[1], p.pitch_bound_rad, p.pitch_rate_bound_radps, p.pitch_accel_bound_radps2, dt)
    lo_r, _, hi_r, _ = speed_interval(angles_rad[2], rates_radps[2], p.roll_bound_rad, p.roll_rate_bound_radps, p.roll_accel_bound_radps2, dt)
    if lo_p > hi_p:  # not stoppable (a bound lowered under the cab): the limiter's recovery
        lo_p = hi_p = cab_rates[1]
    if lo_r > hi_r:
        lo_r = hi_r = cab_rates[2]
    lo_p, hi_p = _no_further_out(angles_rad[1], rates_radps[1], lo_p, hi_p, p.software_bound_fraction * p.pitch_bound_rad)
    lo_r, hi_r = _no_further_out(angles_rad[2], rates_radps[2], lo_r, hi_r, p.software_bound_fraction * p.roll_bound_rad)
    box = (angles_rad[1] + lo_p * dt, angles_rad[1] + hi_p * dt, angles_rad[2] + lo_r * dt, angles_rad[2] + hi_r * dt)
    c, q, sp_lo, sp_hi, sr_lo, sr_hi = _spans(yaw1, line_rad, box)
    if max(sp_lo, sr_lo) > min(sp_hi, sr_hi):  # the line misses the box: the reachable line nearest it
        b_lo, b_hi = _box_lines(yaw1, line_rad, *box)
        a_lo, a_hi = azimuth_span(motors.m_rad[1], motors.speed_radps[1], drive)
        lo, hi = max(a_lo, b_lo), min(a_hi, b_hi)
        aim = 0.5 * (b_lo + b_hi)
        line_rad = (a_lo if aim < a_lo else a_hi) if lo > hi else (lo if aim < lo else (hi if aim > hi else aim))
        c, q, sp_lo, sp_hi, sr_lo, sr_hi = _spans(yaw1, line_rad, box)
    lo, hi = max(sp_lo, sr_lo), min(sp_hi, sr_hi)
    bx, by = body_tilt(p1, r1)
    s = bx * c + by * q  # the limiter's tilt projected on the line
    if lo <= hi:
        s = lo if s < lo else (hi if s > hi else s)
        pitch, roll = _along_line(s, c, q)
    else:  # every reachable line misses the box: on the line (the drives follow it exactly; off
        # it they could not, and a drive thrown off its exact path is the jolt this stage is for),
        # in the box with the acceleration bound widened GAP_ACCEL_FACTOR times (the rate bound and
        # braking onto the angle bounds kept), else where pitch and roll leave it by the same angle
        wide = (
            _wide_span(angles_rad[1], rates_radps[1], p.pitch_bound_rad, p.pitch_rate_bound_radps, p.pitch_accel_bound_radps2, dt, cab_rates[1], p.software_bound_fraction * p.pitch_bound_rad)
            + _wide_span(angles_rad[2], rates_radps[2], p.roll_bound_rad, p.roll_rate_bound_radps, p.roll_accel_bound_radps2, dt, cab_rates[2], p.software_bound_fraction * p.roll_bound_rad)
        )
        c, q, sp_lo, sp_hi, sr_lo, sr_hi = _spans(yaw1, line_rad, wide)
        lo, hi = max(sp_lo, sr_lo), min(sp_hi, sr_hi)
        if lo <= hi:
            s = lo if s < lo else (hi if s > hi else s)
        else:
            s = _least_excess(sp_lo, sp_hi, sr_lo, sr_hi, abs(c), abs(q))
        bp_lo, bp_hi = _pitch_span(c, q, -math.sin(p.pitch_bound_rad), math.sin(p.pitch_bound_rad))
        br_lo, br_hi = _roll_span(q, -math.sin(p.roll_bound_rad), math.sin(p.roll_bound_rad))
        lo, hi = max(bp_lo, br_lo), min(bp_hi, br_hi)
        s = lo if s < lo else (hi if s > hi else s)
        pitch, roll = _along_line(s, c, q)
    v_p, v_r = (pitch - angles_rad[1]) / dt, (roll - angles_rad[2]) / dt
    angles = (yaw1, pitch, roll)
    rates = (cab_rates[0], v_p, v_r)
    accels = (cab_accels[0], (v_p - rates_radps[1]) / dt, (v_r - rates_radps[2]) / dt)
    return angles, rates, accels, (why[0], LIMIT_AZIMUTH, LIMIT_AZIMUTH), line_rad


def _no_further_out(x: float, v: float, lo: float, hi: float, soft_bound: float) -> tuple[float, float]:
    """The speed interval ``[lo, hi]`` of an axis beyond its software bound (the AWF's) with no
    outward acceleration left in it: moving the command along a line must not push an axis
    further out faster than it already goes (the AWF allows braking only)."""
    if x > soft_bound:
        hi = max(lo, min(hi, v if v > 0.0 else 0.0))
    elif x < -soft_bound:
        lo = min(hi, max(lo, v if v < 0.0 else 0.0))
    return lo, hi


def _wide_span(x: float, v: float, angle_bound: float, rate_bound: float, accel_bound: float, dt_s: float, fallback: float, soft_bound: float) -> tuple[float, float]:
    """The next angles of one axis with its acceleration bound widened ``GAP_ACCEL_FACTOR`` times,
    its rate bound and braking in time onto its angle bound kept (``fallback`` the limiter's speed
    where even that is empty)."""
    a = GAP_ACCEL_FACTOR * accel_bound * dt_s
    lo, hi = max(v - a, -rate_bound), min(v + a, rate_bound)
    if angle_bound - x < math.inf:
        lo = max(lo, -stoppable_speed(angle_bound + x, accel_bound, dt_s))
        hi = min(hi, stoppable_speed(angle_bound - x, accel_bound, dt_s))
    if lo > hi:
        lo = hi = fallback
    lo, hi = _no_further_out(x, v, lo, hi, soft_bound)
    return x + lo * dt_s, x + hi * dt_s


def _spans(yaw: float, line_rad: float, box):
    """The line's cosine and sine in the yawed frame and the spans of ``s`` (the tilt along it)
    over which its pitch and its roll stay within the box ``(p_lo, p_hi, r_lo, r_hi)``."""
    beta = line_rad - yaw
    c, q = math.cos(beta), math.sin(beta)
    sp_lo, sp_hi = _pitch_span(c, q, math.sin(box[0]), math.sin(box[1]))
    sr_lo, sr_hi = _roll_span(q, math.sin(box[2]), math.sin(box[3]))
    return c, q, sp_lo, sp_hi, sr_lo, sr_hi
