"""One tick of the cueing chain, defined once: its stages in order and how their outputs feed
each other. :func:`cueing.pipeline.step` (the live loop, ``simulate``, ``polarstar cue``) and the
batch evaluator (:mod:`cueing.evaluation.batch`, which numba-compiles these very functions) both
run :func:`tick`; nothing else wires the stages.

A tick with a live feed (:func:`tick`), each stage a function of :mod:`cueing.stages` unless named
otherwise:

1. the classical split (``washout_step``): specific force x/y into high-pass (onset) and low-pass
   (sustained) parts, body rates high-passed;
2. tilt coordination (``tilt_step``) and the rotational channel (``rotational_step``) make the
   classical pitch and roll targets ``b``; YWF (``ywf_step``, the paper's eq. 54) the yaw target;
3. the targets stage, handed in by the caller: :func:`kkt_targets` (ROMA per axis, ``kkt_step``,
   with the damped onset ``onset_step`` or the paper's ``paper_onset``; the classical washout is
   the same problem with ``W = 0``), or the MPC for pitch and roll
   (:func:`cueing.pipeline.mpc_targets`, :mod:`cueing.mpc`);
4. AWF (``awf``, eqs. 55-58) against the software bounds;
5. the azimuth gate (``azimuth_gate``): from rest at level, the cab tilts only once the azimuth
   is on the target tilt's line;
6. the feasible motion (:func:`cueing.feasible.feasible_step`): the platform limits (angle,
   rate, acceleration, braking in time) and the tilt on a line the azimuth reaches this tick;
7. the drives (:func:`kinematics.drive_limits.step`): motor angles within every motor's speed and
   acceleration limit, and the attitude they realise;
8. the cues at the pilot's head from the realised attitude (:func:`kinematics.head.head_cues`).

A stale feed (:func:`fade_tick`) replaces stages 1-3 by the fade home (``fade_step``); stages 4-8
(:func:`command_step`) are the same.

The state and the inputs are NamedTuples of floats, ints and tuples (no ``None`` in a state), so
the compiled copy types them; the targets stage is a function argument (numba takes a compiled
function as one).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from kinematics.drive_limits import DriveOutput, DriveState
from kinematics.drive_limits import step as drive_step
from kinematics.head import head_cues

from .feasible import feasible_step
from .stages import (
    LIMIT_AZIMUTH,
    OnsetState,
    RotationalState,
    TiltState,
    WashoutState,
    awf,
    azimuth_gate,
    reference_felt,
    fade_step,
    kkt_step,
    onset_step,
    paper_onset,
    rotational_step,
    tilt_from_cab,
    tilt_step,
    washout_step,
    ywf_step,
)

_new = tuple.__new__  # a NamedTuple from its fields, without the keyword-handling __new__

#: :func:`kkt_targets`' algorithm codes: the classical washout, ROMA's damped onset, the paper's
CLASSICAL, ROMA_DAMPED, ROMA_PAPER = 0, 1, 2

Triple = tuple[float, float, float]


class ChainState(NamedTuple):
    """The chain's memory between ticks (a tick's input and output): each stage's state, the
    commanded cab's angles and rates (yaw, pitch, roll), the angles a tick before, the drives'
    state and the azimuth gate's count of held ticks."""

    washout: WashoutState
    tilt: TiltState
    rotational: RotationalState
    onset: OnsetState
    angles: Triple
    rates: Triple
    prev_angles: Triple
    motors: DriveState
    gate_ticks: int
    want_line_rad: float
    targets_prev: Triple


class TickOutput(NamedTuple):
    """What a tick gives besides the state: ``command`` the commanded cab (the limiter's angles,
    rates and accelerations), ``drive`` the drives' output (the realised attitude, the motors),
    ``cues`` at the head from the realised attitude (specific force, angular velocity), the KKT
    cases and the limit that shaped each axis."""

    command: tuple[Triple, Triple, Triple]
    drive: DriveOutput
    cues: tuple[Triple, Triple]
    kkt_case: tuple[int, int, int]
    limit_active: tuple[str, str, str]


def at_home(washout: WashoutState) -> ChainState:
    """The chain at its start: the cab at home and at rest, the drives before their first tick,
    the washout filters ``washout``."""
    zero = (0.0, 0.0, 0.0)
    return ChainState(washout, TiltState(), RotationalState(), OnsetState(), zero, zero, zero, DriveState(), 0, math.inf, zero)


def algorithm_code(algorithm: str, onset_mode: str) -> int:
    """:func:`kkt_targets`' code for ``CueingParams.algorithm`` and ``onset_mode``."""
    if algorithm == "classical":
        return CLASSICAL
    return ROMA_PAPER if onset_mode == "paper" else ROMA_DAMPED


def kkt_targets(params, algorithm: int, state: ChainState, row, highpass_force, lowpass_force, classical):
    """The targets stage of the classical washout and ROMA: the onset targets ``c`` and weights
    ``W`` (none for the classical washout; the damped onset or the paper's), then the KKT
    solution per axis. The shape of every targets stage: ``(context, onset, targets, cases,
    ahead, goals)``; here the context is the algorithm code, ``ahead`` (the MPC's aim for the
    drives) None, and ``goals`` where the targets head (:func:`kkt_goals`): the cab closes on
    them without overshoot where it is behind (:func:`cueing.feasible.tracked_target`)."""
    onset = state.onset
    if algorithm == CLASSICAL:  # the classical washout: no onset term
        onset_rad, weights = (classical[1], classical[2]), (0.0, 0.0)
    elif algorithm == ROMA_PAPER:
        onset_rad, weights = paper_onset(params, state.angles, state.prev_angles, highpass_force)
    else:
        onset, onset_rad, weights = onset_step(params, onset, highpass_force, state.angles, classical)
    targets, cases = kkt_step(params, state.angles, classical, onset_rad, weights)
    return algorithm, onset, targets, cases, None, kkt_goals(params, classical, onset_rad, weights)


def kkt_goals(params, classical, onset_rad, weights) -> Triple:
    """Where the KKT solution heads per axis: its optimum without the one-tick rate bound,
    ``(b + W c) / (1 + W)`` within the angle bound (yaw: the classical target). On ticks the
    rate bound does not bind it is the KKT solution itself; where it binds (case 3, the solution
    only a rate step ahead of the cab) it is the goal the cab closes on."""
    p = params
    uy = classical[0]
    up = (classical[1] + weights[0] * onset_rad[0]) / (1.0 + weights[0])
    ur = (classical[2] + weights[1] * onset_rad[1]) / (1.0 + weights[1])
    return (
        min(max(uy, -p.yaw_bound_rad), p.yaw_bound_rad),
        min(max(up, -p.pitch_bound_rad), p.pitch_bound_rad),
        min(max(ur, -p.roll_bound_rad), p.roll_bound_rad),
    )


def tick(params, c, drive, state: ChainState, row, targets_stage, context):
    """One tick with a live feed: the reference ``row`` (a :class:`~cueing.resample.MotionRow`)
    through the whole chain. ``c``: the designed washout (:func:`cueing.pipeline.design`);
    ``drive``: the drives' parameters (:func:`cueing.pipeline.drive_params`); ``targets_stage``
    and its ``context``: :func:`kkt_targets` and an algorithm code, or the MPC's stage and its
    context. Returns ``(context, state, output)``."""
    angles, rates = state.angles, state.rates
    washout, (hp_fx, hp_fy, lp_fx, lp_fy, hp_p, hp_q, hp_r) = washout_step(c, state.washout, row)
    tilt, (tilt_pitch, tilt_roll) = tilt_step(params, state.tilt, (lp_fx, lp_fy))
    rotational, (rot_pitch, rot_roll) = rotational_step(params, state.rotational, (hp_p, hp_q))
    classical = (ywf_step(params, angles[0], rates[0], hp_r), rot_pitch + tilt_pitch, rot_roll + tilt_roll)
    context, onset, targets, cases, ahead, goals = targets_stage(params, context, state, row, (hp_fx, hp_fy), (lp_fx, lp_fy), classical)
    state, out = command_step(params, drive, state, washout, tilt, rotational, onset, targets, cases, ahead, goals, reference_felt(row))
    return context, state, out


def fade_tick(params, drive, state: ChainState, take_over: bool):
    """One tick with a stale feed: the cab fades home (``fade_step``), the onset and the
    rotational channel at rest; ``take_over``: the feed just stalled, so the tilt channel takes
    over the cab as it is. The washout filters are left as they are (the caller restarts them in
    steady state when samples return). Returns ``(state, output)``."""
    tilt = tilt_from_cab(state.angles, state.rates) if take_over else state.tilt
    tilt, targets = fade_step(params, tilt, state.angles, state.rates)
    return command_step(params, drive, state, state.washout, tilt, RotationalState(), OnsetState(), targets, (1, 1, 1), None, None)


def command_step(params, drive, state: ChainState, washout, tilt, rotational, onset, targets, cases, ahead, goals, felt: bool = True):
    """The chain from the targets on: AWF, the azimuth gate, the feasible motion, the drives and
    the cues at the head. ``state``: the chain before this tick; ``washout`` ... ``onset``: the
    stages' states after it; ``ahead``: the MPC's aim for the drives (None for others);
    ``goals``: where the targets head (:func:`kkt_goals`; None for the MPC and the fade, whose
    targets are next positions already): the cab closes on them without overshoot. While the gate holds the cab level the pitch and roll channels wait with it (their
    states stay as they were: resuming, they start from rest, with no catch-up jolt)."""
    angles, rates, motors = state.angles, state.rates, state.motors
    targets, awf_active = awf(params, angles, targets)
    targets, aim, gate_ticks, held = azimuth_gate(params, angles, rates, targets, motors.m_rad[1], motors.speed_radps[1], state.gate_ticks, ahead)
    track = goals is not None
    if goals is not None:  # the goals through the same AWF and gate as the targets (compiled: no branch for a stage with none)
        goals = awf(params, angles, goals)[0]
        if held:
            goals = (goals[0], 0.0, 0.0)
    else:
        goals = targets
    cab, cab_rates, cab_accels, limits, line, want = feasible_step(params, drive, angles, rates, targets, awf_active, motors, state.want_line_rad, held, state.targets_prev, track, goals)
    if held:
        limits = (limits[0], LIMIT_AZIMUTH, LIMIT_AZIMUTH)
        tilt, rotational, onset = state.tilt, state.rotational, state.onset
    # a held tilt the pilot would feel waits at the motors' limits; one too small to feel, at the
    # pre-positioning speed (the motors stay nearly still when the cab need not move)
    swing = math.inf if held and felt else drive.preposition_speed_radps
    motors, drive_out = drive_step(drive, motors, cab[0], cab[1], cab[2], cab_rates, cab_accels, aim if aim is not None else line, swing)
    f_cab, w_cab = head_cues(drive_out.attitude_rad, drive_out.attitude_rate_radps, drive_out.attitude_accel_radps2, params.head_offset_m)
    new = _new(ChainState, (washout, tilt, rotational, onset, cab, cab_rates, angles, motors, gate_ticks, want, goals))
    return new, _new(TickOutput, ((cab, cab_rates, cab_accels), drive_out, (f_cab, w_cab), cases, limits))
