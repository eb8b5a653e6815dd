"""The whole cueing chain as one pure ``step``, and ``simulate`` as a plain loop over it.

Per 10 ms tick (the pipeline of docs/conventions.md):

1. resample the source samples at the tick (:mod:`cueing.resample`);
2. classical split (:mod:`cueing.filters`): specific force x/y into high-pass (onset) and
   low-pass (sustained) parts; the sustained part to tilt coordination
   (``pitch = asin(ks f_x,lp / g)``, ``roll = -asin(ks f_y,lp / g)``) rate-limited to the tilt-rate
   threshold; body rates high-passed and integrated (the rotational channel);
3. YWF (eq. 54) on yaw;
4. ROMA per axis (:mod:`cueing.roma`), ``b`` = rotational + tilt angle, ``c`` = onset angle,
   ``W = Kp |f_hp| exp(-Ke |x_k|)``; the classical washout is the same problem with ``W = 0``;
5. AWF (eqs. 55-58) against the software bounds;
6. platform limits (:mod:`cueing.limits`): angle, rate, acceleration, braking in time;
7. continuous inverse kinematics to motor angles, and the cues at the pilot's head (physics).

A source that delivers nothing for ``stale_timeout_s`` makes the cab fade home at the
indifference rates (tilt-rate limit for pitch/roll, yaw indifference rate for yaw), braking onto
home without overshoot; when samples return, the filters restart in steady state on the new
input, so the cueing re-engages without a jolt (the tilt channel brings the cab back at its rate
and acceleration limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Iterator, Sequence

from kinematics.head import G_MPS2, head_cues
from kinematics.polarstar import MotorState, continuous_inverse_step

from . import resample as rs
from .filters import Biquad, biquad_steady_state, design_highpass1, design_highpass2, design_lowpass2
from .limits import LIMIT_NONE, limit_axis, track_axis
from .params import CueingParams
from .roma import adaptive_weight, paper_onset_pitch, paper_onset_roll, solve_axis_scalar
from .types import CueFrame, MotionSample

Z0 = (0.0, 0.0)
#: bandwidth of the smoothing of ROMA's onset weight (damped onset), rad/s
ONSET_WEIGHT_RADPS = 8.0


@dataclass(frozen=True, slots=True)
class Coefficients:
    """Everything derived from the parameters once (design kept apart from running)."""

    hp_f: Biquad
    lp_f: Biquad
    hp_pr: Biquad
    hp_yaw: Biquad


def design(params: CueingParams) -> Coefficients:
    dt = params.dt_s
    return Coefficients(
        hp_f=design_highpass2(params.sf_highpass_radps, params.sf_highpass_damping, dt),
        lp_f=design_lowpass2(params.tilt_lowpass_radps, params.tilt_lowpass_damping, dt),
        hp_pr=design_highpass1(params.rot_highpass_pitch_roll_radps, dt),
        hp_yaw=design_highpass1(params.rot_highpass_yaw_radps, dt),
    )


@dataclass(frozen=True, slots=True)
class PipelineState:
    """The chain's whole memory. ``filters`` holds the (z1, z2) of hp_fx, hp_fy, lp_fx, lp_fy, hp_p, hp_q, hp_r."""

    resampler: rs.ResamplerState = rs.ResamplerState()
    filters: tuple = (Z0,) * 7
    filters_primed: bool = False
    tilt_rad: tuple[float, float] = (0.0, 0.0)  # pitch, roll
    tilt_rate_radps: tuple[float, float] = (0.0, 0.0)
    rot_rad: tuple[float, float] = (0.0, 0.0)  # pitch, roll rotational channel
    onset: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # e_pitch, de_pitch, e_roll, de_roll
    onset_envelope: tuple[float, float] = (0.0, 0.0)  # held |f_x,hp|, |f_y,hp| (damped onset)
    onset_weight_filter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # smoothed envelopes and their rates
    mpc: object = None  # the MPC's own state (cueing/mpc.py), None until first used
    angles: tuple[float, float, float] = (0.0, 0.0, 0.0)  # yaw, pitch, roll
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
    prev_angles: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motors: MotorState = MotorState()
    stale: bool = True
    latest: MotionSample | None = None
    ticks: int = 0


def initial_state(params: CueingParams | None = None) -> PipelineState:
    """Cab at home, no source yet (stale until the first sample)."""
    return PipelineState()


def _row(s: MotionSample) -> rs.Row:
    f = s.specific_force_body_mps2
    w = s.omega_body_radps
    return (s.t_s, f[0], f[1], f[2], w[0], w[1], w[2])


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def step(
    params: CueingParams,
    state: PipelineState,
    t_s: float,
    samples: Sequence[MotionSample],
    coefficients: Coefficients | None = None,
    preview: Sequence[MotionSample] = (),
) -> tuple[PipelineState, CueFrame]:
    """One tick at loop time ``t_s`` with the samples that arrived since the last tick.

    ``preview``: samples that have *not* arrived yet (an offline run knows them), used only by
    ``algorithm = "mpc"`` with ``mpc_preview_s > 0`` as the future of its reference."""
    c = coefficients or design(params)
    dt = params.dt_s
    l = params.head_offset_m
    rstate = state.resampler
    latest = state.latest
    for s in samples:
        before = rstate.rejected
        rstate = rs.push(rstate, t_s, _row(s))
        if rstate.rejected == before:
            latest = s
    rstate, ref = rs.read(rstate, t_s, params.resampler)
    last_arrival = rstate.last_arrival_tick_s
    stale = ref is None or last_arrival is None or (t_s - last_arrival) > params.stale_timeout_s

    yaw_k, pitch_k, roll_k = state.angles
    filters = state.filters
    primed = state.filters_primed
    tilt_p, tilt_r = state.tilt_rad
    vtilt_p, vtilt_r = state.tilt_rate_radps
    tilt_bound = params.software_bound_fraction * min(params.pitch_bound_rad, params.roll_bound_rad)
    rot_p, rot_r = state.rot_rad
    e_p, de_p, e_r, de_r = state.onset
    env_x, env_y = state.onset_envelope
    sx, dsx, sy, dsy = state.onset_weight_filter
    mpc = state.mpc
    cases = (1, 1, 1)

    if stale:
        # fade home at the indifference rates: pitch and roll through the tilt channel (rate- and
        # acceleration-limited, braking onto home), yaw likewise at the yaw indifference rate;
        # forget the filters (they restart in steady state on the first sample back)
        if ref is None:
            ref = (t_s, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
        tr, ta = params.tilt_rate_limit_radps, params.tilt_accel_limit_radps2
        if not state.stale:
            # the feed just stalled: the tilt channel takes over the cab as it is (angle and rate),
            # so the fade starts without a jump and then runs at the tilt-rate threshold
            tilt_p, vtilt_p = pitch_k, state.rates[1]
            tilt_r, vtilt_r = roll_k, state.rates[2]
            rot_p = rot_r = 0.0
        tilt_p, vtilt_p, _, _ = track_axis(0.0, tilt_p, vtilt_p, max(tilt_bound, abs(tilt_p)), tr, ta, dt)
        tilt_r, vtilt_r, _, _ = track_axis(0.0, tilt_r, vtilt_r, max(tilt_bound, abs(tilt_r)), tr, ta, dt)
        tgt_yaw, _, _, _ = track_axis(0.0, yaw_k, state.rates[0], max(params.yaw_bound_rad, abs(yaw_k)), params.yaw_indifference_radps, ta, dt)
        tgt_pitch = tilt_p
        tgt_roll = tilt_r
        e_p = de_p = e_r = de_r = env_x = env_y = sx = dsx = sy = dsy = 0.0
        mpc = None
        primed = False
    else:
        _, fx, fy, fz, p, q, r = ref
        if not primed:
            filters = (
                biquad_steady_state(c.hp_f, fx),
                biquad_steady_state(c.hp_f, fy),
                biquad_steady_state(c.lp_f, fx),
                biquad_steady_state(c.lp_f, fy),
                biquad_steady_state(c.hp_pr, p),
                biquad_steady_state(c.hp_pr, q),
                biquad_steady_state(c.hp_yaw, r),
            )
            primed = True
        z = filters
        # --- classical split (inlined biquads: the 10 ms path) ---
        hb = c.hp_f
        hp_fx = hb.b0 * fx + z[0][0]
        z_hfx = (hb.b1 * fx - hb.a1 * hp_fx + z[0][1], hb.b2 * fx - hb.a2 * hp_fx)
        hp_fy = hb.b0 * fy + z[1][0]
        z_hfy = (hb.b1 * fy - hb.a1 * hp_fy + z[1][1], hb.b2 * fy - hb.a2 * hp_fy)
        lb = c.lp_f
        lp_fx = lb.b0 * fx + z[2][0]
        z_lfx = (lb.b1 * fx - lb.a1 * lp_fx + z[2][1], lb.b2 * fx - lb.a2 * lp_fx)
        lp_fy = lb.b0 * fy + z[3][0]
        z_lfy = (lb.b1 * fy - lb.a1 * lp_fy + z[3][1], lb.b2 * fy - lb.a2 * lp_fy)
        pb = c.hp_pr
        hp_p = pb.b0 * p + z[4][0]
        z_hp = (pb.b1 * p - pb.a1 * hp_p + z[4][1], 0.0)
        hp_q = pb.b0 * q + z[5][0]
        z_hq = (pb.b1 * q - pb.a1 * hp_q + z[5][1], 0.0)
        yb = c.hp_yaw
        hp_r = yb.b0 * r + z[6][0]
        z_hr = (yb.b1 * r - yb.a1 * hp_r + z[6][1], 0.0)
        filters = (z_hfx, z_hfy, z_lfx, z_lfy, z_hp, z_hq, z_hr)

        # --- tilt coordination, limited to the tilt-rate threshold (and an acceleration that
        # keeps the tilt's own tangential cue below the specific-force threshold) ---
        ks = params.tilt_scale
        smax = math.sin(tilt_bound)
        sp = ks * lp_fx / G_MPS2
        sr = ks * lp_fy / G_MPS2
        want_tp = math.asin(smax if sp > smax else (-smax if sp < -smax else sp))
        want_tr = -math.asin(smax if sr > smax else (-smax if sr < -smax else sr))
        tr, ta = params.tilt_rate_limit_radps, params.tilt_accel_limit_radps2
        tilt_p, vtilt_p, _, _ = track_axis(want_tp, tilt_p, vtilt_p, tilt_bound, tr, ta, dt)
        tilt_r, vtilt_r, _, _ = track_axis(want_tr, tilt_r, vtilt_r, tilt_bound, tr, ta, dt)

        # --- rotational channel ---
        leak = 1.0 - params.rot_angle_washout_radps * dt
        rot_p = rot_p * leak + hp_q * dt
        rot_r = rot_r * leak + hp_p * dt
        b_pitch = rot_p + tilt_p
        b_roll = rot_r + tilt_r

        # --- YWF (eq. 54) ---
        ind = params.yaw_indifference_radps
        if abs(hp_r) <= ind:
            # home at the indifference rate, entered and left at the washout acceleration (the
            # paper's switch from following to washing out is otherwise a one-tick rate reversal)
            b_yaw, _, _, _ = track_axis(0.0, yaw_k, state.rates[0], params.yaw_bound_rad, ind, params.tilt_accel_limit_radps2, dt)
        else:
            b_yaw = yaw_k + hp_r * dt

        # --- ROMA (classical: W = 0) ---
        if params.algorithm == "roma":
            kp, ke = params.onset_gain_kp, params.onset_decay_ke
            if params.onset_mode == "paper":
                w_pitch = adaptive_weight(kp, ke, hp_fx, pitch_k)
                w_roll = adaptive_weight(kp, ke, hp_fy, roll_k)
                _, pitch_km1, roll_km1 = state.prev_angles
                c_pitch = paper_onset_pitch(pitch_k, pitch_km1, hp_fx, dt, l)
                c_roll = paper_onset_roll(roll_k, roll_km1, hp_fy, dt, l)
            else:
                # damped onset: e'' = -+f_hp / l - 2 zeta w e' - w^2 e (semi-implicit Euler); the
                # weight follows the held envelope of |f_hp|, so the excursion e returns through
                # its own damped dynamics instead of being dropped when f_hp crosses zero
                tau = params.onset_envelope_s
                decay = math.exp(-dt / tau) if tau > 0 else 0.0
                env_x = max(abs(hp_fx), env_x * decay)
                env_y = max(abs(hp_fy), env_y * decay)
                # ...and rises smoothly (critically damped at ONSET_WEIGHT_RADPS): a weight that
                # jumps while an excursion is out would step the blend b + W/(1+W) e, a jolt
                ws = ONSET_WEIGHT_RADPS
                dsx += dt * (ws * ws * (env_x - sx) - 2.0 * ws * dsx)
                sx += dt * dsx
                dsy += dt * (ws * ws * (env_y - sy) - 2.0 * ws * dsy)
                sy += dt * dsy
                w_pitch = adaptive_weight(kp, ke, max(sx, 0.0), pitch_k)
                w_roll = adaptive_weight(kp, ke, max(sy, 0.0), roll_k)
                wn = params.onset_washout_radps
                zt = params.onset_washout_damping
                de_p += dt * (-hp_fx / l - 2.0 * zt * wn * de_p - wn * wn * e_p)
                e_p += dt * de_p
                de_r += dt * (hp_fy / l - 2.0 * zt * wn * de_r - wn * wn * e_r)
                e_r += dt * de_r
                c_pitch = b_pitch + e_p
                c_roll = b_roll + e_r
        else:
            w_pitch = w_roll = 0.0
            c_pitch, c_roll = b_pitch, b_roll
        tgt_yaw, case_y, _ = solve_axis_scalar(b_yaw, b_yaw, 0.0, yaw_k, params.yaw_bound_rad, params.yaw_rate_bound_radps, dt)
        if params.algorithm == "mpc":
            # receding-horizon optimum on the head specific-force model (cueing/mpc.py; loaded
            # only when selected). Its state is opaque and immutable, like every other here.
            from .mpc import mpc_step

            known = None
            if preview and params.mpc_preview_s > 0.0:
                from .mpc import preview_from_rows

                # future samples on the loop clock, as the resampler will present them
                shift = rstate.offset_s + (rstate.period_s if params.resampler == "linear" else 0.0)
                known = preview_from_rows(params, ref, [(s.t_s + shift, *s.specific_force_body_mps2, *s.omega_body_radps) for s in preview])
            mpc, (tgt_pitch, tgt_roll), (case_p, case_r) = mpc_step(
                params, mpc, ref, state.angles, state.rates, (b_pitch, b_roll), (hp_fx, hp_fy), (lp_fx, lp_fy), preview=known
            )
        else:
            tgt_pitch, case_p, _ = solve_axis_scalar(b_pitch, c_pitch, w_pitch, pitch_k, params.pitch_bound_rad, params.pitch_rate_bound_radps, dt)
            tgt_roll, case_r, _ = solve_axis_scalar(b_roll, c_roll, w_roll, roll_k, params.roll_bound_rad, params.roll_rate_bound_radps, dt)
        cases = (case_y, case_p, case_r)

    # --- AWF (eqs. 55-58) against the software bounds ---
    frac = params.software_bound_fraction
    awf = [False, False, False]
    soft_y = frac * params.yaw_bound_rad
    if abs(yaw_k) > soft_y:
        tgt_yaw = yaw_k - _sign(yaw_k) * params.yaw_indifference_radps * dt  # (55)
        awf[0] = True
        if yaw_k * tgt_yaw < 0.0 or abs(tgt_yaw) <= params.awf_epsilon_rad:
            tgt_yaw = 0.0  # (56) no hunting about home
    # (the YWF and the stale fade track home with braking, so they neither overshoot nor hunt;
    # a cab following the aircraft's yaw through zero is not held there)
    if abs(pitch_k) > frac * params.pitch_bound_rad and abs(tgt_pitch) > abs(pitch_k):
        tgt_pitch, awf[1] = pitch_k, True  # (58): no further outward motion
    if abs(roll_k) > frac * params.roll_bound_rad and abs(tgt_roll) > abs(roll_k):
        tgt_roll, awf[2] = roll_k, True  # (57)

    # --- platform limits ---
    vy, vp, vr = state.rates
    y1, vy1, ay, why_y = limit_axis(tgt_yaw, yaw_k, vy, params.yaw_bound_rad, params.yaw_rate_bound_radps, params.yaw_accel_bound_radps2, dt)
    p1, vp1, ap, why_p = limit_axis(tgt_pitch, pitch_k, vp, params.pitch_bound_rad, params.pitch_rate_bound_radps, params.pitch_accel_bound_radps2, dt)
    r1, vr1, ar, why_r = limit_axis(tgt_roll, roll_k, vr, params.roll_bound_rad, params.roll_rate_bound_radps, params.roll_accel_bound_radps2, dt)
    limits = (
        why_y or ("awf" if awf[0] else LIMIT_NONE),
        why_p or ("awf" if awf[1] else LIMIT_NONE),
        why_r or ("awf" if awf[2] else LIMIT_NONE),
    )

    # --- kinematics and what the pilot feels ---
    m2_limit = params.motor2_speed_limit_radps
    ik = continuous_inverse_step(state.motors, y1, p1, r1, dt, m2_limit if m2_limit > 0.0 else None)
    motors = ik.state
    f_cab, w_cab = head_cues((y1, p1, r1), (vy1, vp1, vr1), (ay, ap, ar), l)

    new_state = PipelineState(
        resampler=rstate,
        filters=filters,
        filters_primed=primed,
        tilt_rad=(tilt_p, tilt_r),
        tilt_rate_radps=(vtilt_p, vtilt_r),
        rot_rad=(rot_p, rot_r),
        onset=(e_p, de_p, e_r, de_r),
        onset_envelope=(env_x, env_y),
        onset_weight_filter=(sx, dsx, sy, dsy),
        mpc=mpc,
        angles=(y1, p1, r1),
        rates=(vy1, vp1, vr1),
        prev_angles=state.angles,
        motors=motors,
        stale=stale,
        latest=latest,
        ticks=state.ticks + 1,
    )
    frame = CueFrame(
        t_s=t_s,
        ref_specific_force_mps2=(ref[1], ref[2], ref[3]),
        ref_omega_radps=(ref[4], ref[5], ref[6]),
        cab_rad=(y1, p1, r1),
        cab_rate_radps=(vy1, vp1, vr1),
        cab_accel_radps2=(ay, ap, ar),
        motors_rad=motors.m_rad,
        motor_speed_radps=motors.speed_radps,
        cab_specific_force_mps2=f_cab,
        cab_omega_radps=w_cab,
        kkt_case=cases,
        limit_active=limits,
        stale=stale,
        rejected_samples=rstate.rejected,
        aircraft=latest,
        motor_attitude_error_rad=ik.attitude_error_rad,
    )
    return new_state, frame


class Pipeline:
    """A thin object over :func:`step`: owns the state and the designed coefficients.

    Not thread-safe by design: one loop owns it; parameter changes go through :meth:`set_params`
    between ticks.
    """

    def __init__(self, params: CueingParams, state: PipelineState | None = None):
        self._params = params
        self._coefficients = design(params)
        self.state = state or initial_state(params)

    @property
    def params(self) -> CueingParams:
        return self._params

    def set_params(self, params: CueingParams) -> None:
        """Apply new parameters at a tick boundary. Filter states carry over (same structure)."""
        self._params = params
        self._coefficients = design(params)

    def reset(self) -> None:
        self.state = initial_state(self._params)

    def step(self, t_s: float, samples: Sequence[MotionSample] = ()) -> CueFrame:
        self.state, frame = step(self._params, self.state, t_s, samples, self._coefficients)
        return frame


def tick_times(t_start_s: float, t_end_s: float, dt_s: float) -> Iterator[float]:
    """Tick times from ``t_start_s`` to ``t_end_s`` inclusive, on an integer-nanosecond grid
    (so chunked runs tick at exactly the same floats as one run)."""
    n_ticks = int(math.floor((t_end_s - t_start_s) / dt_s + 1e-9)) + 1
    t0_ns, dt_ns = round(t_start_s * 1e9), round(dt_s * 1e9)
    for k in range(n_ticks):
        yield (t0_ns + k * dt_ns) / 1e9


def iter_ticks(
    params: CueingParams,
    samples: Sequence[MotionSample],
    state: PipelineState | None = None,
    t_start_s: float | None = None,
    t_end_s: float | None = None,
) -> Iterator[tuple[PipelineState, CueFrame]]:
    """The offline run as a stream of ``(state, frame)``: ticks every ``dt_s`` from ``t_start_s``
    (default: the first sample's time) to ``t_end_s`` (default: the last sample's time); each
    sample is delivered at the first tick at or after its timestamp."""
    coeffs = design(params)
    st = state or initial_state(params)
    if not samples and t_start_s is None:
        return
    t0 = samples[0].t_s if t_start_s is None else t_start_s
    t_end = t_end_s if t_end_s is not None else (samples[-1].t_s if samples else t0)
    i, n = 0, len(samples)
    look = params.mpc_preview_s + 2.0 / 30.0 if params.algorithm == "mpc" and params.mpc_preview_s > 0.0 else 0.0
    k_end = 0
    for t in tick_times(t0, t_end, params.dt_s):
        j = i
        while j < n and samples[j].t_s <= t + 1e-9:
            j += 1
        preview: Sequence[MotionSample] = ()
        if look:
            k_end = max(k_end, j)
            while k_end < n and samples[k_end].t_s <= t + look:
                k_end += 1
            preview = samples[j:k_end]
        st, frame = step(params, st, t, samples[i:j], coeffs, preview)
        i = j
        yield st, frame


def simulate(
    params: CueingParams,
    samples: Iterable[MotionSample],
    *,
    state: PipelineState | None = None,
    t_start_s: float | None = None,
    t_end_s: float | None = None,
) -> tuple[PipelineState, list[CueFrame]]:
    """Offline run (see :func:`iter_ticks`), collected. Samples must be in time order
    (out-of-order ones are rejected and counted).

    Chunking: ``simulate(p, a + b)`` equals ``simulate(p, b, state=s1, t_start_s=<next tick>)``
    after ``s1, _ = simulate(p, a, t_end_s=<last tick of a>)``, bit for bit.
    """
    st = state or initial_state(params)
    frames: list[CueFrame] = []
    for st, frame in iter_ticks(params, list(samples), st, t_start_s, t_end_s):
        frames.append(frame)
    return st, frames
