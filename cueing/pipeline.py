"""The whole cueing chain as one pure ``step``, and ``simulate`` as a plain loop over it.

Per 10 ms tick (the pipeline of docs/conventions.md): the resampler (:mod:`cueing.resample`)
presents the reference at the tick, then :func:`cueing.chain.tick` runs the chain, whose stages
(:mod:`cueing.stages` and the drives) are, in order:

1. the classical split (``washout_step``): specific force x/y into high-pass (onset) and low-pass
   (sustained) parts, body rates high-passed;
2. tilt coordination (``tilt_step``) and the rotational channel (``rotational_step``) make the
   classical pitch and roll targets ``b``; YWF (``ywf_step``, the paper's eq. 54) the yaw target;
3. the targets: ROMA per axis (``kkt_step``): ``c`` = the classical target plus the damped onset
   (``onset_step``), ``W`` (:func:`cueing.roma.adaptive_weight`) on its smoothed envelope; the
   classical washout is the same problem with ``W = 0``; or the MPC (:mod:`cueing.mpc`,
   :func:`mpc_targets`) for pitch and roll;
4. AWF (``awf``, eqs. 55-58) against the software bounds;
5. the azimuth gate (``azimuth_gate``): from rest at level, the pitch and roll targets are held
   level until the azimuth is on the target tilt's line;
6. the feasible motion (:func:`cueing.feasible.feasible_step`): platform limits and a reachable tilt line;
7. the drives (:func:`kinematics.drive_limits.step`): motor angles within every motor's speed and
   acceleration limit (the exact continuous inverse whenever the drives can follow it) and the
   attitude they realise;
8. the cues at the pilot's head from the realised attitude (:func:`kinematics.head.head_cues`).
   The frame's cab columns are the realised attitude and ``motor_attitude_error_rad`` its angle
   from the command; the chain's own state (the limiter, ROMA, the MPC) keeps the commanded one.

A source that delivers nothing for ``stale_timeout_s`` makes the cab fade home
(:func:`cueing.chain.fade_tick`, ``fade_step`` in place of stages 1-3) at the indifference
rates, braking onto home without overshoot; when samples return, the filters restart in steady
state on the new input, so the cueing re-engages without a jolt (the tilt channel brings the cab
back at its rate and acceleration limits).
"""

from __future__ import annotations

import functools
import math
from typing import Iterable, Iterator, NamedTuple, Sequence

from kinematics import G_MPS2
from kinematics.drive_limits import DriveParams

from . import resample as rs
from .chain import ChainState, TickOutput, algorithm_code, at_home, fade_tick, kkt_targets, tick
from .filters import design_highpass1, design_highpass2, design_lowpass2
from .params import CueingParams
from .resample import MotionRow
from .stages import WashoutCoefficients, WashoutState, at_level, kkt_yaw, washout_steady_state
from .types import CueFrame, MotionSample

_new = tuple.__new__  # a NamedTuple from its fields, without the keyword-handling __new__

#: everything derived from the parameters once (design kept apart from running)
Coefficients = WashoutCoefficients


def design(params: CueingParams) -> Coefficients:
    dt = params.dt_s
    return Coefficients(
        highpass_force=design_highpass2(params.sf_highpass_radps, params.sf_highpass_damping, dt),
        lowpass_force=design_lowpass2(params.tilt_lowpass_radps, params.tilt_lowpass_damping, dt),
        highpass_pitch_roll=design_highpass1(params.rot_highpass_pitch_roll_radps, dt),
        highpass_yaw=design_highpass1(params.rot_highpass_yaw_radps, dt),
    )


class PipelineState(NamedTuple):
    """The whole memory of the pipeline: the resampler's, the chain's (:class:`cueing.chain.ChainState`:
    each stage's state, the cab's (yaw, pitch, roll) and the drives'), the MPC's, and the feed's."""

    resampler: rs.ResamplerState = rs.ResamplerState()
    washout_primed: bool = False  # False: restart the filters in steady state on the next sample
    chain: ChainState = at_home(WashoutState())
    mpc: object = None  # the MPC's own state (cueing/mpc.py), None until first used
    stale: bool = True
    latest: MotionSample | None = None
    ticks: int = 0


def initial_state(params: CueingParams | None = None) -> PipelineState:
    """Cab at home, no source yet (stale until the first sample)."""
    return PipelineState()


def feed_step(params: CueingParams, resampler, latest, t_s: float, samples):
    """The feed's part of a tick at loop time ``t_s``: the samples that arrived pushed into the
    resampler (``latest`` the last one it took), then its reference for this tick, and whether the
    feed is stale (no reference, or none arrived within ``stale_timeout_s``). Returns
    ``(resampler, latest, ref, stale)``; :func:`step` and :mod:`cueing.offline` both run it."""
    for s in samples:
        before = resampler.rejected
        resampler = rs.push(resampler, t_s, MotionRow.of(s), params)
        if resampler.rejected == before:
            latest = s
    resampler, ref = rs.read(resampler, t_s, params.resampler, params)
    last_arrival = resampler.last_arrival_tick_s
    stale = ref is None or last_arrival is None or (t_s - last_arrival) > params.stale_timeout_s
    return resampler, latest, ref, stale


def step(
    params: CueingParams,
    state: PipelineState,
    t_s: float,
    samples: Sequence[MotionSample],
    coefficients: Coefficients | None = None,
    preview: Sequence[MotionSample] = (),
) -> tuple[PipelineState, CueFrame]:
    """One tick at loop time ``t_s`` with the samples that arrived since the last tick: the
    resampler, then :func:`cueing.chain.tick` (or :func:`cueing.chain.fade_tick` while the feed
    is stale).

    ``preview``: samples that have *not* arrived yet (an offline run knows them), used only by
    ``algorithm = "mpc"`` with ``mpc_preview_s > 0`` as the future of its reference."""
    resampler, latest, ref, stale = feed_step(params, state.resampler, state.latest, t_s, samples)
    chain = state.chain
    drive = drive_params(params)
    mpc, primed = state.mpc, state.washout_primed
    if stale:  # fade home; forget the filters (they restart in steady state on the first sample back)
        if ref is None:
            ref = MotionRow(t_s, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
        chain, out = fade_tick(params, drive, chain, not state.stale)
        mpc, primed = None, False
    else:
        c = coefficients or design(params)
        if not primed:
            chain, primed = chain._replace(washout=washout_steady_state(c, ref)), True
        if params.algorithm == "mpc":
            context, chain, out = tick(params, c, drive, chain, ref, mpc_targets, MpcContext(t_s, mpc, resampler, preview))
            mpc = context.mpc
        else:
            _, chain, out = tick(params, c, drive, chain, ref, kkt_targets, algorithm_code(params.algorithm, params.onset_mode))
    new_state = _new(PipelineState, (resampler, primed, chain, mpc, stale, latest, state.ticks + 1))
    return new_state, _frame(params, t_s, ref, resampler, out, stale, latest)


def _frame(params: CueingParams, t_s: float, ref: MotionRow, resampler, out: TickOutput, stale: bool, latest) -> CueFrame:
    """The tick's :class:`CueFrame`: the cab columns are the realised attitude (the drives'),
    ``cab_cmd_*`` the commanded one."""
    drive, (cab, cab_rates, cab_accels), (f_cab, w_cab) = out.drive, out.command, out.cues
    return CueFrame(
        t_s=t_s,
        ref_specific_force_mps2=(ref.fx_mps2, ref.fy_mps2, ref.fz_mps2),
        ref_omega_radps=(ref.p_radps, ref.q_radps, ref.r_radps),
        cab_rad=drive.attitude_rad,
        cab_rate_radps=drive.attitude_rate_radps,
        cab_accel_radps2=drive.attitude_accel_radps2,
        motors_rad=drive.motors_rad,
        motor_speed_radps=drive.motor_speed_radps,
        cab_specific_force_mps2=f_cab,
        cab_omega_radps=w_cab,
        kkt_case=out.kkt_case,
        limit_active=out.limit_active,
        stale=stale,
        rejected_samples=resampler.rejected,
        aircraft=latest,
        motor_attitude_error_rad=drive.attitude_error_rad,
        cab_cmd_rad=cab,
        cab_cmd_rate_radps=cab_rates,
        cab_cmd_accel_radps2=cab_accels,
        playout_delay_s=rs.playout_delay(resampler, t_s, params),
    )


def drive_params(params: CueingParams) -> DriveParams:
    """The drive stage's parameters from the chain's: the tick, every motor's limits (0 = no
    limit) and the ``drive_*`` fields (DriveParams' without the prefix), built once per value."""
    p = params
    return _drive_params(
        p.dt_s, p.motor_speed_limit_radps, p.motor_accel_limit_radps2, p.drive_azimuth_share, p.drive_lookahead_s,
        p.drive_line_window_s, p.drive_line_ahead_s, p.drive_entry_accel_radps2, p.drive_tilt_accel_share,
        p.drive_preposition_speed_radps,
    )


@functools.lru_cache(maxsize=16)
def _drive_params(dt_s, speed_limit_radps, accel_limit_radps2, azimuth_share, lookahead_s, line_window_s, line_ahead_s, entry_accel_radps2, tilt_accel_share, preposition_speed_radps) -> DriveParams:
    v = speed_limit_radps if speed_limit_radps > 0.0 else math.inf
    a = accel_limit_radps2 if accel_limit_radps2 > 0.0 else math.inf
    return DriveParams(
        dt_s=dt_s, speed_limit_radps=(v, v, v), accel_limit_radps2=(a, a, a), azimuth_share=azimuth_share,
        lookahead_s=lookahead_s, line_window_s=line_window_s, line_ahead_s=line_ahead_s,
        entry_accel_radps2=entry_accel_radps2, tilt_accel_share=tilt_accel_share,
        preposition_speed_radps=preposition_speed_radps,
    )


class MpcContext(NamedTuple):
    """:func:`mpc_targets`' context: the tick's time, the MPC's state (None until first used),
    the resampler (for the preview) and the samples not yet arrived."""

    t_s: float
    mpc: object
    resampler: rs.ResamplerState
    preview: Sequence[MotionSample]


def mpc_targets(params: CueingParams, context: MpcContext, state: ChainState, ref: MotionRow, highpass_force, lowpass_force, classical):
    """The MPC's targets stage (the shape of :func:`cueing.chain.kkt_targets`): yaw by the KKT
    solution of its washout, pitch and roll by the receding-horizon optimum on the head's
    specific-force model (cueing/mpc.py, loaded only when selected; its state is opaque and
    immutable like every other here). The
    context's ``preview`` (samples not yet arrived) becomes the reference the resampler will
    present at the coming ticks. Returns ``(context, onset, targets, cases, ahead, goals)``:
    ``ahead`` the world direction of the tilt the MPC plans next while the cab rests level (the
    azimuth gate's aim, so the azimuth swings onto it before the tilt starts), else None;
    ``goals`` None (the MPC's targets are its next positions, not a path to close on)."""
    from . import mpc as mpc_module

    t_s, mpc, resampler, preview = context
    angles, rates, motors = state.angles, state.rates, state.motors
    yaw, case_y = kkt_yaw(params, angles, classical[0])
    memo, known = mpc_preview(params, mpc.ahead if mpc is not None else None, resampler, t_s, ref, preview)
    mpc, (pitch, roll), (case_p, case_r) = mpc_module.mpc_step(params, mpc, ref, angles, rates, classical[1:], highpass_force, lowpass_force, preview=known, ahead=memo)
    targets = (yaw, pitch, roll)
    if params.motor_speed_limit_radps > 0.0 and params.motor_accel_limit_radps2 > 0.0:
        targets, _ = mpc_module.on_reachable_line(targets, angles, motors.m_rad[1], motors.speed_radps[1], drive_params(params))
    ahead = None
    if known is not None and at_level(angles, rates):
        ahead = mpc_module.planned_tilt_direction(params, yaw, angles, rates, mpc)
    return _new(MpcContext, (t_s, mpc, resampler, preview)), state.onset, targets, (case_y, case_p, case_r), ahead, None


def mpc_preview(params: CueingParams, memo, resampler: rs.ResamplerState, t_s: float, ref: MotionRow, preview: Sequence[MotionSample]):
    """The MPC's preview at the tick ``t_s``: the reference the resampler will present at the
    coming ticks (:func:`cueing.resample.presented_ahead_step`, ``memo`` the last tick's
    prediction, :attr:`cueing.mpc.MpcState.ahead`), from the samples not yet arrived
    (``preview``), as :func:`cueing.mpc.mpc_step` takes it (:func:`cueing.mpc.preview_of_presented`).
    Returns ``(memo, known)``: this tick's prediction and the preview, both None when the tick
    knows nothing ahead (no samples, or ``mpc_preview_s`` 0)."""
    if not (preview and params.mpc_preview_s > 0.0):
        return None, None
    from . import mpc as mpc_module

    n = mpc_module.preview_ticks(params)
    memo, future = rs.presented_ahead_step(memo, resampler, t_s, params.dt_s, n, [MotionRow.of(s) for s in preview], params.resampler, params)
    return memo, mpc_module.preview_of_presented(ref, future)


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

    def step(self, t_s: float, samples: Sequence[MotionSample] = (), preview: Sequence[MotionSample] = ()) -> CueFrame:
        self.state, frame = step(self._params, self.state, t_s, samples, self._coefficients, preview)
        return frame


def preview_window_s(params: CueingParams) -> float:
    """How far past a tick its ``preview`` samples must reach (0: the run uses none): the MPC's
    ``mpc_preview_s`` plus two 30 Hz source periods, so the interpolation has a row beyond it."""
    return params.mpc_preview_s + 2.0 / 30.0 if params.algorithm == "mpc" and params.mpc_preview_s > 0.0 else 0.0


def tick_times(t_start_s: float, t_end_s: float, dt_s: float) -> Iterator[float]:
    """Tick times from ``t_start_s`` to ``t_end_s`` inclusive, on an integer-nanosecond grid
    (so chunked runs tick at exactly the same floats as one run)."""
    n_ticks = int(math.floor((t_end_s - t_start_s) / dt_s + 1e-9)) + 1
    t0_ns, dt_ns = round(t_start_s * 1e9), round(dt_s * 1e9)
    for k in range(n_ticks):
        yield (t0_ns + k * dt_ns) / 1e9


def deliveries(
    params: CueingParams,
    samples: Iterable[MotionSample],
    t_start_s: float | None = None,
    t_end_s: float | None = None,
) -> Iterator[tuple[float, Sequence[MotionSample], Sequence[MotionSample]]]:
    """The offline run's ticks as :func:`iter_ticks` runs them, before the chain: per tick ``(t_s,
    samples, preview)``, what :func:`step` (or a :class:`Pipeline`'s ``step``) takes. Ticks every
    ``dt_s`` from ``t_start_s`` (default: the first sample's time) to ``t_end_s`` (default: the
    last sample's time); each sample is delivered at the first tick at or after its timestamp;
    ``preview``: the samples not yet delivered within :func:`preview_window_s` of the tick.

    ``samples`` may be any iterable (a reader streaming a file): it is read lazily, only as far
    as a tick needs (its own samples, the MPC preview, whether another tick follows), and the
    samples already delivered are dropped, so memory stays bounded whatever the input's length.
    A lazy input must be in time order for the end to be found (the last sample's time)."""
    it = iter(samples)
    buf: list[MotionSample] = []
    base = 0  # index (in the whole input) of buf[0]
    done = False
    last_t: float | None = None

    def have(idx: int) -> bool:
        """Read up to sample ``idx``; False when the input ends before it."""
        nonlocal done, last_t
        while not done and base + len(buf) <= idx:
            try:
                s = next(it)
            except StopIteration:
                done = True
                break
            buf.append(s)
            last_t = s.t_s
        return idx < base + len(buf)

    if not have(0) and t_start_s is None:
        return
    t0 = buf[0].t_s if t_start_s is None else t_start_s
    dt = params.dt_s

    def n_ticks(t_end: float) -> int:  # as tick_times counts them
        return int(math.floor((t_end - t0) / dt + 1e-9)) + 1

    if t_end_s is not None:
        n_fixed: int | None = n_ticks(t_end_s)
    elif isinstance(samples, Sequence):
        n_fixed = n_ticks(samples[-1].t_s if len(samples) else t0)
    else:
        n_fixed = None
    t0_ns, dt_ns = round(t0 * 1e9), round(dt * 1e9)
    look = preview_window_s(params)
    reach = max(look, 1e-9)
    i = k_end = k = 0
    while True:
        t = (t0_ns + k * dt_ns) / 1e9
        if n_fixed is None:
            # read past this tick's reach; the tick is run iff the last sample read is not before it
            while not done and (last_t is None or last_t <= t + reach or k >= n_ticks(last_t)):
                have(base + len(buf))
            if k >= n_ticks(last_t if last_t is not None else t0):
                return
        elif k >= n_fixed:
            return
        j = i
        while have(j) and buf[j - base].t_s <= t + 1e-9:
            j += 1
        preview: Sequence[MotionSample] = ()
        if look:
            k_end = max(k_end, j)
            while have(k_end) and buf[k_end - base].t_s <= t + look:
                k_end += 1
            preview = buf[j - base:k_end - base]
        delivered = buf[i - base:j - base]
        i = j
        k += 1
        if i - base >= 4096:  # drop what was delivered
            del buf[:i - base]
            base = i
        yield t, delivered, preview


def iter_ticks(
    params: CueingParams,
    samples: Iterable[MotionSample],
    state: PipelineState | None = None,
    t_start_s: float | None = None,
    t_end_s: float | None = None,
) -> Iterator[tuple[PipelineState, CueFrame]]:
    """The offline run as a stream of ``(state, frame)``: :func:`step` on each of the run's
    :func:`deliveries` (ticks every ``dt_s`` from ``t_start_s``, default the first sample's time,
    to ``t_end_s``, default the last sample's time; each sample delivered at the first tick at or
    after its timestamp; the input read lazily, memory bounded whatever its length)."""
    coeffs = design(params)
    st = state or initial_state(params)
    for t, delivered, preview in deliveries(params, samples, t_start_s, t_end_s):
        st, frame = step(params, st, t, delivered, coeffs, preview)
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
