"""The stages of the 10 ms chain, one function per stage of the paper, on floats.

Each stage with memory is ``stage_step(params, state, x) -> (state, y)`` (the shape of
python-control's ``updfcn(t, x, u, params)``): ``state`` an immutable NamedTuple (named fields at
the cost of a tuple), ``x`` this tick's input, ``y`` its output. Stages without memory of their
own read the cab's state and return a value. :func:`cueing.chain.tick` wires them, in this
order (then the drives, :func:`kinematics.drive_limits.step`, and the cues at the head):

    washout_step      classical split: specific force x/y high- and low-passed, body rates high-passed
    tilt_step         tilt coordination: asin(ks f_lp / g), at the tilt-rate threshold
    rotational_step   the rotational channel: high-passed rate, leaky integral
    ywf_step          the yawing washout, the paper's eq. (54)
    onset_step        the damped onset (ROMA's c) and ROMA's weight W = Kp |f_hp| exp(-Ke |theta|)
                      on the held, smoothed |f_hp|; paper_onset: the paper's eqs. (14)/(20)
    kkt_step          ROMA per axis, the analytic KKT solution (classical: W = 0; kkt_yaw: yaw
                      alone, for the MPC)
    awf               the adaptive washout, the paper's eqs. (55)-(58), against the software bounds
    azimuth_gate      from rest at level, pitch and roll wait until the azimuth is on the tilt's line
    limits_step       platform limits (angle, rate, acceleration, braking in time)
    fade_step         a stale feed, in place of the stages before awf: the cab fades home at the
                      indifference rates

Axis order in every triple is (yaw, pitch, roll); pairs are (pitch, roll), or (x, y) for forces.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from kinematics import G_MPS2
from kinematics.polarstar import tilt_vector

from .filters import Biquad, biquad_steady_state, biquad_step
from .limits import LIMIT_NONE, limit_axis, track_axis
from .params import CueingParams
from .thresholds import PITCH_RATE_THRESHOLD_RADPS, ROLL_RATE_THRESHOLD_RADPS, SPECIFIC_FORCE_THRESHOLD_MPS2
from .resample import MotionRow
from .roma import adaptive_weight, paper_onset_pitch, paper_onset_roll, solve_axis_scalar

#: bandwidth of the smoothing of ROMA's onset weight (damped onset), rad/s
ONSET_WEIGHT_RADPS = 8.0
LIMIT_AWF = "awf"
_AWF_IDLE = (False, False, False)

#: a state's NamedTuple built from its fields without the keyword-handling ``__new__`` (a third
#: of the cost, on the 10 ms path): ``_new(TiltState, (pitch, roll, pitch_rate, roll_rate))``
_new = tuple.__new__

Pair = tuple[float, float]
Triple = tuple[float, float, float]


# --- the classical split ------------------------------------------------------------------------


class WashoutCoefficients(NamedTuple):
    """The designed washout filters (:mod:`cueing.filters`)."""

    highpass_force: Biquad  # specific force x, y: onset
    lowpass_force: Biquad  # specific force x, y: sustained, to tilt coordination
    highpass_pitch_roll: Biquad  # body rates p, q: the rotational channel
    highpass_yaw: Biquad  # body rate r: YWF


class WashoutState(NamedTuple):
    """The ``(z1, z2)`` memory of each washout filter (``zi -> zf``, :func:`filters.biquad_step`)."""

    highpass_fx: Pair = (0.0, 0.0)
    highpass_fy: Pair = (0.0, 0.0)
    lowpass_fx: Pair = (0.0, 0.0)
    lowpass_fy: Pair = (0.0, 0.0)
    highpass_p: Pair = (0.0, 0.0)
    highpass_q: Pair = (0.0, 0.0)
    highpass_r: Pair = (0.0, 0.0)


def washout_steady_state(c: WashoutCoefficients, row: MotionRow) -> WashoutState:
    """The filters as if ``row`` had been the input forever (a restart without a transient)."""
    return WashoutState(
        biquad_steady_state(c.highpass_force, row.fx_mps2),
        biquad_steady_state(c.highpass_force, row.fy_mps2),
        biquad_steady_state(c.lowpass_force, row.fx_mps2),
        biquad_steady_state(c.lowpass_force, row.fy_mps2),
        biquad_steady_state(c.highpass_pitch_roll, row.p_radps),
        biquad_steady_state(c.highpass_pitch_roll, row.q_radps),
        biquad_steady_state(c.highpass_yaw, row.r_radps),
    )


def washout_step(c: WashoutCoefficients, state: WashoutState, row: MotionRow):
    """All seven filters one sample on: ``(state, (hp_fx, hp_fy, lp_fx, lp_fy, hp_p, hp_q, hp_r))``
    (m/s^2 and rad/s). Each channel is :func:`cueing.filters.biquad_step` (transposed direct
    form II, ``y = b0 x + z1``, ``z1' = b1 x - a1 y + z2``, ``z2' = b2 x - a2 y``), tested against
    ``scipy.signal.lfilter`` channel by channel."""
    z_hfx, z_hfy, z_lfx, z_lfy, z_hp, z_hq, z_hr = state
    fx, fy = row.fx_mps2, row.fy_mps2
    hp_fx, z_hfx = biquad_step(c.highpass_force, z_hfx, fx)
    hp_fy, z_hfy = biquad_step(c.highpass_force, z_hfy, fy)
    lp_fx, z_lfx = biquad_step(c.lowpass_force, z_lfx, fx)
    lp_fy, z_lfy = biquad_step(c.lowpass_force, z_lfy, fy)
    hp_p, z_hp = biquad_step(c.highpass_pitch_roll, z_hp, row.p_radps)
    hp_q, z_hq = biquad_step(c.highpass_pitch_roll, z_hq, row.q_radps)
    hp_r, z_hr = biquad_step(c.highpass_yaw, z_hr, row.r_radps)
    new = _new(WashoutState, (z_hfx, z_hfy, z_lfx, z_lfy, z_hp, z_hq, z_hr))
    return new, (hp_fx, hp_fy, lp_fx, lp_fy, hp_p, hp_q, hp_r)


# --- tilt coordination and the rotational channel -------------------------------------------------


class TiltState(NamedTuple):
    """The tilt-coordination angles and their rates (the channel moves at its own rate limits)."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    pitch_rate_radps: float = 0.0
    roll_rate_radps: float = 0.0


def tilt_bound_rad(params: CueingParams) -> float:
    """The largest tilt: the software bound of the smaller of the pitch and roll bounds."""
    return params.software_bound_fraction * min(params.pitch_bound_rad, params.roll_bound_rad)


def tilt_step(params: CueingParams, state: TiltState, lowpass_force_mps2: Pair) -> tuple[TiltState, Pair]:
    """Tilt coordination: the sustained specific force as gravity, ``pitch = asin(ks f_x,lp / g)``,
    ``roll = -asin(ks f_y,lp / g)`` (FRD), within the tilt bound, reached at no more than the
    tilt-rate threshold and an acceleration whose own tangential cue stays below the
    specific-force threshold, without overshoot. Returns the tilt angles ``(pitch, roll)``."""
    lp_fx, lp_fy = lowpass_force_mps2
    bound = params.software_bound_fraction * min(params.pitch_bound_rad, params.roll_bound_rad)  # tilt_bound_rad
    ks = params.tilt_scale
    sin_max = math.sin(bound)
    sin_pitch = ks * lp_fx / G_MPS2
    sin_roll = ks * lp_fy / G_MPS2
    want_pitch = math.asin(sin_max if sin_pitch > sin_max else (-sin_max if sin_pitch < -sin_max else sin_pitch))
    want_roll = -math.asin(sin_max if sin_roll > sin_max else (-sin_max if sin_roll < -sin_max else sin_roll))
    rate, accel, dt = params.tilt_rate_limit_radps, params.tilt_accel_limit_radps2, params.dt_s
    # the axis with less way to go moves in proportion (both arrive together): the tilt heads
    # straight for its goal and keeps its direction, so the azimuth need not chase a direction
    # the limits alone made up
    dp, dr = abs(want_pitch - state.pitch_rad), abs(want_roll - state.roll_rad)
    far = max(dp, dr)
    kp, kr = (dp / far, dr / far) if far > 0.0 else (1.0, 1.0)
    pitch, pitch_rate, _, _ = track_axis(want_pitch, state.pitch_rad, state.pitch_rate_radps, bound, max(kp, 1e-3) * rate, max(kp, 1e-3) * accel, dt)
    roll, roll_rate, _, _ = track_axis(want_roll, state.roll_rad, state.roll_rate_radps, bound, max(kr, 1e-3) * rate, max(kr, 1e-3) * accel, dt)
    return _new(TiltState, (pitch, roll, pitch_rate, roll_rate)), (pitch, roll)


class RotationalState(NamedTuple):
    """The integrated high-passed body rates (pitch from q, roll from p)."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0


def rotational_step(params: CueingParams, state: RotationalState, highpass_rates_radps: Pair) -> tuple[RotationalState, Pair]:
    """The rotational channel: the high-passed rates ``(p_hp, q_hp)`` integrated with a leak of
    ``rot_angle_washout_radps`` (``x_k+1 = x_k (1 - w T) + rate T``): returns ``(pitch, roll)``."""
    hp_p, hp_q = highpass_rates_radps
    dt = params.dt_s
    leak = 1.0 - params.rot_angle_washout_radps * dt
    pitch = state.pitch_rad * leak + hp_q * dt
    roll = state.roll_rad * leak + hp_p * dt
    return _new(RotationalState, (pitch, roll)), (pitch, roll)


def ywf_step(params: CueingParams, yaw_rad: float, yaw_rate_radps: float, highpass_r_radps: float) -> float:
    """The yawing washout (the paper, eq. 54): the yaw target. Above the indifference threshold
    the cab follows the high-passed yaw rate; at or below it the cab goes home at the
    indifference rate, entered and left at the tilt acceleration limit and braking onto home
    (the paper's switch is otherwise a one-tick rate reversal, and would hunt about home)."""
    ind = params.yaw_indifference_radps
    dt = params.dt_s
    if abs(highpass_r_radps) <= ind:
        target, _, _, _ = track_axis(0.0, yaw_rad, yaw_rate_radps, params.yaw_bound_rad, ind, params.tilt_accel_limit_radps2, dt)
        return target
    return yaw_rad + highpass_r_radps * dt


# --- ROMA: onset angle, weight, the KKT solution --------------------------------------------------


class OnsetState(NamedTuple):
    """The damped onset: the excursions ``e`` and their rates (pitch, roll), and for ROMA's weight
    the held envelope of ``|f_hp|`` (x, y) with its critically damped smoothing (value, rate)."""

    pitch_rad: float = 0.0
    pitch_rate_radps: float = 0.0
    roll_rad: float = 0.0
    roll_rate_radps: float = 0.0
    envelope_x_mps2: float = 0.0
    envelope_y_mps2: float = 0.0
    smooth_x_mps2: float = 0.0
    smooth_x_rate_mps3: float = 0.0
    smooth_y_mps2: float = 0.0
    smooth_y_rate_mps3: float = 0.0


def onset_step(params: CueingParams, state: OnsetState, highpass_force_mps2: Pair, angles_rad: Triple, classical_rad: Triple) -> tuple[OnsetState, Pair, Pair]:
    """The damped onset and ROMA's weight for it: ROMA's onset targets ``c = b + e`` (``b`` the
    classical pitch and roll targets in ``classical_rad``) and weights. Returns
    ``(state, (c_pitch, c_roll), (w_pitch, w_roll))``.

    - The excursion: ``e'' = -+f_hp / l - 2 zeta w e' - w^2 e`` (semi-implicit Euler; minus for
      pitch, plus for roll in FRD), whose tangential acceleration at the head gives the
      high-passed specific force; added to the classical target it makes ROMA's ``c``.
    - The weight, :func:`cueing.roma.adaptive_weight` ``W = Kp |f_hp| exp(-Ke |theta_k|)``, on
      ``|f_hp|`` held (decaying over ``onset_envelope_s``), so the excursion returns through its
      own dynamics instead of being dropped when ``f_hp`` crosses zero, and risen smoothly
      (critically damped at :data:`ONSET_WEIGHT_RADPS`), since a weight that jumps while an
      excursion is out would step the blend ``(b + W c) / (1 + W)``.
    """
    hp_fx, hp_fy = highpass_force_mps2
    e_p, de_p, e_r, de_r, env_x, env_y, sx, dsx, sy, dsy = state
    dt = params.dt_s
    tau = params.onset_envelope_s
    decay = math.exp(-dt / tau) if tau > 0 else 0.0
    env_x = max(abs(hp_fx), env_x * decay)
    env_y = max(abs(hp_fy), env_y * decay)
    ws = ONSET_WEIGHT_RADPS
    dsx += dt * (ws * ws * (env_x - sx) - 2.0 * ws * dsx)
    sx += dt * dsx
    dsy += dt * (ws * ws * (env_y - sy) - 2.0 * ws * dsy)
    sy += dt * dsy
    kp, ke = params.onset_gain_kp, params.onset_decay_ke
    weights = (adaptive_weight(kp, ke, max(sx, 0.0), angles_rad[1]), adaptive_weight(kp, ke, max(sy, 0.0), angles_rad[2]))
    l, wn, zt = params.head_offset_m, params.onset_washout_radps, params.onset_washout_damping
    de_p += dt * (-hp_fx / l - 2.0 * zt * wn * de_p - wn * wn * e_p)
    e_p += dt * de_p
    de_r += dt * (hp_fy / l - 2.0 * zt * wn * de_r - wn * wn * e_r)
    e_r += dt * de_r
    return _new(OnsetState, (e_p, de_p, e_r, de_r, env_x, env_y, sx, dsx, sy, dsy)), (classical_rad[1] + e_p, classical_rad[2] + e_r), weights


def paper_onset(params: CueingParams, angles_rad: Triple, previous_angles_rad: Triple, highpass_force_mps2: Pair) -> tuple[Pair, Pair]:
    """The paper's onset: ``c`` from the cab's last two angles (eqs. 14 and 20 in FRD) and ``W``
    on the instantaneous ``|f_hp|``. Returns ``((c_pitch, c_roll), (w_pitch, w_roll))``."""
    hp_fx, hp_fy = highpass_force_mps2
    dt, l = params.dt_s, params.head_offset_m
    kp, ke = params.onset_gain_kp, params.onset_decay_ke
    _, pitch, roll = angles_rad
    weights = (adaptive_weight(kp, ke, hp_fx, pitch), adaptive_weight(kp, ke, hp_fy, roll))
    onset = (paper_onset_pitch(pitch, previous_angles_rad[1], hp_fx, dt, l), paper_onset_roll(roll, previous_angles_rad[2], hp_fy, dt, l))
    return onset, weights


def kkt_yaw(params: CueingParams, angles_rad: Triple, classical_yaw_rad: float) -> tuple[float, int]:
    """Yaw's one-axis problem (no onset term: ``W = 0``): ``(target, KKT case)``."""
    target, case, _ = solve_axis_scalar(classical_yaw_rad, classical_yaw_rad, 0.0, angles_rad[0], params.yaw_bound_rad, params.yaw_rate_bound_radps, params.dt_s)
    return target, case


def kkt_step(params: CueingParams, angles_rad: Triple, classical_rad: Triple, onset_rad: Pair, weights: Pair) -> tuple[Triple, tuple[int, int, int]]:
    """ROMA per axis (the paper's eqs. 8-43): ``min (x - b)^2 + W (x - c)^2`` within the angle
    and one-tick rate bounds, solved in closed form (:func:`cueing.roma.solve_axis_scalar`);
    ``b`` the classical targets, ``c`` the onset targets (pitch, roll), ``W`` their weights (the
    classical washout: ``W = 0``). Returns the targets and the KKT cases."""
    dt = params.dt_s
    yaw, case_y, _ = solve_axis_scalar(classical_rad[0], classical_rad[0], 0.0, angles_rad[0], params.yaw_bound_rad, params.yaw_rate_bound_radps, dt)
    pitch, case_p, _ = solve_axis_scalar(classical_rad[1], onset_rad[0], weights[0], angles_rad[1], params.pitch_bound_rad, params.pitch_rate_bound_radps, dt)
    roll, case_r, _ = solve_axis_scalar(classical_rad[2], onset_rad[1], weights[1], angles_rad[2], params.roll_bound_rad, params.roll_rate_bound_radps, dt)
    return (yaw, pitch, roll), (case_y, case_p, case_r)


# --- washout against the bounds, the stale fade, the platform limits ----------------------------------


def awf(params: CueingParams, angles_rad: Triple, targets_rad: Triple) -> tuple[Triple, tuple[bool, bool, bool]]:
    """The adaptive washout (the paper, eqs. 55-58) against the software bounds
    (``software_bound_fraction`` of each bound). Yaw beyond its software bound steps home at the
    indifference rate (55), and is set to home rather than cross it or hunt within ``awf_epsilon``
    of it (56); pitch and roll beyond theirs may not move further out (58, 57). Returns the
    targets and, per axis, whether the AWF acted."""
    yaw, pitch, roll = angles_rad
    frac = params.software_bound_fraction
    if abs(yaw) <= frac * params.yaw_bound_rad and abs(pitch) <= frac * params.pitch_bound_rad and abs(roll) <= frac * params.roll_bound_rad:
        return targets_rad, _AWF_IDLE  # inside every software bound (most ticks)
    tgt_yaw, tgt_pitch, tgt_roll = targets_rad
    act_y = act_p = act_r = False
    if abs(yaw) > frac * params.yaw_bound_rad:
        sign = 1.0 if yaw > 0.0 else (-1.0 if yaw < 0.0 else 0.0)
        tgt_yaw = yaw - sign * params.yaw_indifference_radps * params.dt_s  # (55)
        act_y = True
        if yaw * tgt_yaw < 0.0 or abs(tgt_yaw) <= params.awf_epsilon_rad:
            tgt_yaw = 0.0  # (56)
    if abs(pitch) > frac * params.pitch_bound_rad and abs(tgt_pitch) > abs(pitch):
        tgt_pitch, act_p = pitch, True  # (58)
    if abs(roll) > frac * params.roll_bound_rad and abs(tgt_roll) > abs(roll):
        tgt_roll, act_r = roll, True  # (57)
    return (tgt_yaw, tgt_pitch, tgt_roll), (act_y, act_p, act_r)


#: the azimuth gate's label for pitch and roll while it holds the cab level
LIMIT_AZIMUTH = "azimuth"
#: the commanded cab counts as at rest at level while |pitch|, |roll| and their rates are below this
_LEVEL_EPS = 1e-12
#: the azimuth counts as on the target tilt's line within this angle (rad)
_AZIMUTH_ON_LINE_RAD = 1e-6
#: ... or where the target tilt's part off that line is at most this (``sin``, rad; 0.1 deg: a
#: gravity cue of a tenth of the specific force threshold): the tilt leaves along the azimuth's
#: line, that part left out (the feasible stage then turns the line), and the azimuth does not
#: chase the direction of a tilt that is mostly on its line already (a runway's jitter in roll)
_GATE_FREE_TILT = math.sin(math.radians(0.1))
#: ... and its direction within atan(0.5), 27 deg, of the line: a tilt that asks for another
#: axis (a sway from level on the pitch line) still waits for the azimuth's swing
_GATE_FREE_SLOPE = 0.5


def azimuth_gate(params: CueingParams, angles_rad: Triple, rates_radps: Triple, targets_rad: Triple, azimuth_rad: float, azimuth_speed_radps: float, held_ticks: int, ahead_rad: float | None = None):
    """The azimuth gate: from rest at level, tilt only along the azimuth (motor 2) line.

    A polar-star cab can only tilt along the line its azimuth motor points (modulo pi). Leaving
    level toward a direction off that line, the azimuth must first swing there (a quarter turn
    takes about 0.35 s at 360 deg/s and 3600 deg/s^2); a tilt given meanwhile would be realised
    along the swinging line, a false cue on the other axis. So while the commanded cab rests
    exactly at level and the target tilt's world direction is off the azimuth line, the pitch and
    roll targets are held at level and that direction is returned as the drives' aim
    (:func:`kinematics.drive_limits.step`); the gate opens when the azimuth is on the line and at rest (the
    commanded tilt then grows from rest along it, within the platform limits, and the drives
    realise it exactly), or after ``azimuth_gate_max_s`` whatever the azimuth (a target
    direction wandering faster than the azimuth can follow).

    Returns ``(targets, aim_rad or None, held_ticks, held)``; a no-op (None aim) when the drive
    limits are off or ``azimuth_gate_max_s`` is 0.

    ``ahead_rad`` (optional): the world direction of a tilt known to be coming (the previewing
    MPC's plan); while the cab rests at level with a level target it is the drives' aim, so the
    azimuth is on that line before the tilt starts."""
    if not (params.azimuth_gate_max_s > 0.0 and params.motor_speed_limit_radps > 0.0 and params.motor_accel_limit_radps2 > 0.0):
        return targets_rad, None, 0, False
    if not at_level(angles_rad, rates_radps):
        return targets_rad, None, 0, False
    yaw, pitch, roll = targets_rad
    tx, ty = tilt_vector(yaw, pitch, roll)  # the target tilt's world direction (r13, r23)
    size = math.hypot(tx, ty)
    if size <= 1e-9:
        return targets_rad, ahead_rad, 0, False  # level target: aim at the coming tilt, if one is known
    off = abs(tx * math.sin(azimuth_rad) - ty * math.cos(azimuth_rad))  # the tilt off the line
    along = abs(tx * math.cos(azimuth_rad) + ty * math.sin(azimuth_rad))
    near = off <= _GATE_FREE_TILT and off <= _GATE_FREE_SLOPE * along  # mostly on the line
    on_line = (off <= size * math.sin(_AZIMUTH_ON_LINE_RAD) or near) and abs(azimuth_speed_radps) <= _AZIMUTH_ON_LINE_RAD
    if on_line or held_ticks * params.dt_s >= params.azimuth_gate_max_s:
        return targets_rad, None, 0, False
    return (yaw, 0.0, 0.0), math.atan2(ty, tx), held_ticks + 1, True


def at_level(angles_rad: Triple, rates_radps: Triple) -> bool:
    """Whether the commanded cab rests at level: pitch, roll and their rates all within
    ``_LEVEL_EPS`` of zero (a tilt left over as rounding, 1e-19 rad, is level too)."""
    return abs(angles_rad[1]) <= _LEVEL_EPS and abs(angles_rad[2]) <= _LEVEL_EPS and abs(rates_radps[1]) <= _LEVEL_EPS and abs(rates_radps[2]) <= _LEVEL_EPS


def reference_felt(row) -> bool:
    """Whether the aircraft's cue that a tilt of the cab would carry is one the pilot feels: a
    specific force in surge or sway, or a roll or pitch rate, at or above its perception
    threshold (:mod:`cueing.thresholds`). Below them all the cab need not hurry: the azimuth
    gate swings the azimuth at the pre-positioning speed, not at the motors' limits."""
    return (
        abs(row.fx_mps2) >= SPECIFIC_FORCE_THRESHOLD_MPS2
        or abs(row.fy_mps2) >= SPECIFIC_FORCE_THRESHOLD_MPS2
        or abs(row.p_radps) >= ROLL_RATE_THRESHOLD_RADPS
        or abs(row.q_radps) >= PITCH_RATE_THRESHOLD_RADPS
    )


def tilt_from_cab(angles_rad: Triple, rates_radps: Triple) -> TiltState:
    """The tilt channel taking over the cab as it is (a fade starts without a jump)."""
    return TiltState(angles_rad[1], angles_rad[2], rates_radps[1], rates_radps[2])


def fade_step(params: CueingParams, state: TiltState, angles_rad: Triple, rates_radps: Triple) -> tuple[TiltState, Triple]:
    """A stale feed: the cab fades home at the indifference rates, pitch and roll through the
    tilt channel (its rate and acceleration limits, braking onto home without overshoot), yaw
    likewise at the yaw indifference rate. Returns the tilt state and the targets."""
    rate, accel, dt = params.tilt_rate_limit_radps, params.tilt_accel_limit_radps2, params.dt_s
    bound = tilt_bound_rad(params)
    pitch, pitch_rate, _, _ = track_axis(0.0, state.pitch_rad, state.pitch_rate_radps, max(bound, abs(state.pitch_rad)), rate, accel, dt)
    roll, roll_rate, _, _ = track_axis(0.0, state.roll_rad, state.roll_rate_radps, max(bound, abs(state.roll_rad)), rate, accel, dt)
    yaw = angles_rad[0]
    tgt_yaw, _, _, _ = track_axis(0.0, yaw, rates_radps[0], max(params.yaw_bound_rad, abs(yaw)), params.yaw_indifference_radps, accel, dt)
    return _new(TiltState, (pitch, roll, pitch_rate, roll_rate)), (tgt_yaw, pitch, roll)


def limits_step(params: CueingParams, angles_rad: Triple, rates_radps: Triple, targets_rad: Triple, awf_active: tuple[bool, bool, bool]):
    """The platform limits on each axis (:func:`cueing.limits.limit_axis`): the next angles,
    rates and accelerations, and per axis the limit that shaped the command (the AWF's when it
    acted and no platform limit did). Returns ``(angles, rates, accels, limit_active)``."""
    p, dt = params, params.dt_s
    y1, vy1, ay, why_y = limit_axis(targets_rad[0], angles_rad[0], rates_radps[0], p.yaw_bound_rad, p.yaw_rate_bound_radps, p.yaw_accel_bound_radps2, dt)
    p1, vp1, ap, why_p = limit_axis(targets_rad[1], angles_rad[1], rates_radps[1], p.pitch_bound_rad, p.pitch_rate_bound_radps, p.pitch_accel_bound_radps2, dt)
    r1, vr1, ar, why_r = limit_axis(targets_rad[2], angles_rad[2], rates_radps[2], p.roll_bound_rad, p.roll_rate_bound_radps, p.roll_accel_bound_radps2, dt)
    limits = (
        why_y or (LIMIT_AWF if awf_active[0] else LIMIT_NONE),
        why_p or (LIMIT_AWF if awf_active[1] else LIMIT_NONE),
        why_r or (LIMIT_AWF if awf_active[2] else LIMIT_NONE),
    )
    return (y1, p1, r1), (vy1, vp1, vr1), (ay, ap, ar), limits
