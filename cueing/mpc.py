"""Receding-horizon optimal cueing (``--algorithm mpc``): per tick, one small QP per tilt axis.

The QP (the model, its cost, the reference prediction, the false-cue limit, the constraints and
the move blocking) is built once per parameter set in :mod:`cueing.mpc_design`; here it is
solved each tick, and the first move applied.

Solver: DAQP (a dual active-set method for small dense QPs, ``daqp.solve``, stateless),
warm-started from the previous tick's active set, which the state carries explicitly (so a run
depends on its inputs only: chunked and unchunked runs agree bit for bit, and interleaved or
concurrent pipelines do not disturb each other). Measured against OSQP and Clarabel on this
problem in ``benchmarks/bench_mpc.py``; see ``docs/mpc.md``.

Causal ticks (no preview) run a guard (``mpc_guard_window_s``, :func:`_guard_step`): the classical
washout's own cab runs alongside, and per tilt axis the command blends from the MPC's toward a pull
onto that cab where the MPC's recent cue errors come near the classical washout's; at blend 0 the
cab moves exactly as the classical washout's, and the command keeps at least
``mpc_guard_least_blend`` of the MPC's own. Ticks handed the future use ``mpc_preview_weight_rate``;
ticks handed less than :data:`PREVIEW_FULL_S` of it (a live link's latency budget) are partly
causal (:func:`preview_fraction`): their rate weight lies between the two, and the guard runs
with its hold on the command loosened in proportion, so a few ticks of preview never switch the
MPC onto the full-preview tuning, which a short look ahead cannot support.

If a solve fails (infeasible start, e.g. the cab was left outside ``x_max`` by another algorithm,
or the iteration budget ``mpc_max_iterations`` runs out), the tick follows the tail of the last good
plan, or else the limiter's safe command toward rest inside ``x_max``, and counts the fallback in
:class:`MpcState`. The
pipeline's AWF and platform limiter apply after this in any case, so the cab never leaves its
bounds whatever the solver does.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from kinematics import G_MPS2
from kinematics.drive_limits import DriveParams
from kinematics.head import head_cues
from kinematics.polarstar import tilt_vector

from .limits import limit_axis
from .mpc_design import FORCE_UNIT_MPS2, RATE_UNIT_RADPS, AxisDesign, axis_design, block_lengths  # noqa: F401 (the MPC's API)
from .params import CueingParams
from .feasible import LINE_TOLERANCE_RAD, reachable_azimuth, tracked_target
from .stages import awf, kkt_step, limits_step

#: daqp sense flags: active inequality, at its lower bound
_ACTIVE = 1
_LOWER = 2

AXES = ("pitch", "roll")


# --- the solver back-end ------------------------------------------------------------------------


class _DaqpAxis:
    """DAQP on one design: the constant data once (contiguous arrays), a stateless solve per call.

    ``daqp.solve`` sets up its workspace on every call (about 6 us more than a kept ``daqp.Model``
    here): nothing is shared between calls, so runs on any number of pipelines or threads cannot
    disturb each other, and the warm start is exactly the active set passed in."""

    def __init__(self, d: AxisDesign):
        import daqp

        self._solve = daqp.solve
        self.n = d.H.shape[0]
        self.m = self.n + d.n_rows
        self.H = np.ascontiguousarray(d.H)
        self.A = np.ascontiguousarray(d.G)
        self.bu0 = np.concatenate([np.full(self.n, d.accel_bound), d.hi0])

    def solve(self, f, bu, bl, sense, iter_limit: int):
        x, _fval, exitflag, info = self._solve(self.H, f, self.A, bu, bl, sense, iter_limit=int(iter_limit))
        return x, exitflag, info["iterations"], info["lam"]


@functools.lru_cache(maxsize=32)
def _backend(d: AxisDesign) -> _DaqpAxis:
    """The solver data of design ``d`` (immutable after construction; cached with the design)."""
    return _DaqpAxis(d)


@dataclass(frozen=True, slots=True)
class AxisSolution:
    """One axis's solve: the first move and the plan, with the solver's account of itself.

    - ``ok``: the QP was solved (else ``accel_radps2`` is the fallback's).
    - ``status``: "solved", "fallback-plan" (tail of the last plan) or "fallback-brake".
    - ``case``: 1 interior, 2 the angle bound is active on the first tick, 3 the rate (or
      acceleration) bound is active on the first tick.
    - ``plan_radps2``: planned acceleration per tick over the horizon (the warm start of the next
      tick and the fallback's source).
    - ``sense``: the active set at the solution (DAQP flags), the next tick's warm start.
    """

    ok: bool
    status: str
    accel_radps2: float
    case: int
    iterations: int
    plan_radps2: tuple[float, ...]
    sense: tuple[int, ...]


def _param_vector(x0, v0, d_f, d_r, f_now, f_sus, rate_now, a_prev, f_trend, rate_trend) -> np.ndarray:
    return np.array((x0, v0, d_f, d_r, f_now, f_sus, rate_now, a_prev, f_trend, rate_trend))


def solve_axis(
    d: AxisDesign,
    s: np.ndarray,
    sense: tuple[int, ...] | None,
    prev_plan: tuple[float, ...] | None,
    iter_limit: int,
    preview: tuple[np.ndarray, np.ndarray] | None = None,
) -> AxisSolution:
    """Solve one axis's QP for the parameter vector ``s`` (see :class:`AxisDesign`).

    ``preview``: optionally the known future reference, ``(force, rate)`` arrays of one value per
    tick from this tick on (the axis's frame: roll's force negated), replacing the stated
    prediction where they reach and held at their last value beyond.
    """
    be = _backend(d)
    if preview is None:
        f = d.F @ s
    else:
        f = d.F @ _without_reference(s) + d.G_force @ _fill(preview[0], d.n_ticks) + d.G_rate @ _fill(preview[1], d.n_ticks)
    shift = d.C @ s[:2]
    bu = be.bu0.copy()
    bl = -be.bu0
    bu[be.n :] -= shift
    bl[be.n :] -= shift
    sn = np.zeros(be.m, dtype=np.int32) if sense is None else np.array(sense, dtype=np.int32)
    ok = False
    try:
        limited = False
        if d.false_cue_blocks > 0:
            # the force error this tick if the cab coasts: the tangential cue may not oppose it
            e0 = s[4] - (G_MPS2 * (s[0] + d.dt_s * s[1]) + s[2])
            if abs(e0) > FORCE_UNIT_MPS2:
                k = d.false_cue_blocks
                bu_f, bl_f = bu.copy(), bl.copy()
                if e0 > 0:
                    bu_f[:k] = np.minimum(bu_f[:k], d.false_cue_accel)
                else:
                    bl_f[:k] = np.maximum(bl_f[:k], -d.false_cue_accel)
                x, exitflag, iters, lam = be.solve(f, bu_f, bl_f, sn, iter_limit)
                limited = exitflag >= 1 and bool(np.all(np.isfinite(x)))
        if limited:
            ok = True
        else:  # no limit, or it cannot be met with the bounds: the plain problem
            x, exitflag, iters, lam = be.solve(f, bu, bl, sn, iter_limit)
            ok = exitflag >= 1 and bool(np.all(np.isfinite(x)))
    except Exception:  # a solver error is a failed tick, never a crashed loop
        ok, iters = False, iter_limit
    if ok:
        plan = d.expand @ x
        lam = np.asarray(lam)
        new_sense = np.where(lam > 0.0, _ACTIVE, np.where(lam < 0.0, _ACTIVE | _LOWER, 0)).astype(np.int32)
        if lam[be.n + d.row_angle_first] != 0.0:
            case = 2
        elif lam[be.n + d.row_rate_first] != 0.0 or lam[0] != 0.0:
            case = 3
        else:
            case = 1
        return AxisSolution(True, "solved", float(plan[0]), case, int(iters), tuple(plan.tolist()), tuple(new_sense.tolist()))
    # fallback: the tail of the last good plan (re-checked against the rate bound), else the
    # limiter's own safe command toward rest inside x_max (it brakes at A, and recovers a state
    # that starts outside x_max, e.g. left there by another algorithm)
    x0, v0 = float(s[0]), float(s[1])
    A, T = d.accel_bound, d.dt_s
    blank = tuple([0] * be.m)
    inside = abs(x0) <= d.angle_bound
    if inside and prev_plan is not None and len(prev_plan) > 1:
        a = prev_plan[1]
        # (the tail runs out into NaN: an acceleration worked out now for a tick far ahead would
        # be stale when its tick came, so past the plan the limiter brakes from the state then)
        if a == a and abs(v0 + T * a) <= d.rate_bound and abs(x0 + T * (v0 + T * a)) <= d.angle_bound:
            tail = tuple(prev_plan[1:]) + (math.nan,)
            return AxisSolution(False, "fallback-plan", float(a), 1, int(iters), tail, blank)
    target = min(max(x0, -d.angle_bound), d.angle_bound)
    x1, v1, _a, _why = limit_axis(target, x0, v0, d.angle_bound, d.rate_bound, A, T)
    a = (v1 - v0) / T
    return AxisSolution(False, "fallback-brake", float(a), 1, int(iters), None, blank)


def _without_reference(s: np.ndarray) -> np.ndarray:
    s = s.copy()
    s[[4, 5, 6, 8, 9]] = 0.0
    return s


def _fill(x, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)[:n]
    if x.size == 0:
        raise ValueError("a preview needs at least the current tick's value")
    return x if x.size == n else np.concatenate([x, np.full(n - x.size, x[-1])])


# --- the pipeline stage -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MpcState:
    """The MPC's memory between ticks (immutable; a new one each tick).

    - ``plan_*``: last plan of accelerations per tick (None until a solve succeeds).
    - ``sense_*``: warm-start active sets.
    - ``rates_radps``: the cab's (pitch, roll) rates at the last tick (for the applied acceleration).
    - ``ref_prev``, ``trends``: the last reference (f_x, f_y, p, q) and its filtered rates of change.
    - ``solves``: ticks solved; ``fallbacks``: axis-solves that failed and fell back (counted);
      ``fallbacks_by_axis``: the same per axis (pitch, roll); ``max_iterations``: the largest
      iteration count seen; ``last_status``: per axis, the last tick's status.
    """

    plan_pitch: tuple[float, ...] | None = None
    plan_roll: tuple[float, ...] | None = None
    sense_pitch: tuple[int, ...] | None = None
    sense_roll: tuple[int, ...] | None = None
    rates_radps: tuple[float, float] | None = None
    ref_prev: tuple[float, float, float, float] | None = None
    trends: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    solves: int = 0
    fallbacks: int = 0
    fallbacks_by_axis: tuple[int, int] = (0, 0)
    max_iterations: int = 0
    last_status: tuple[str, str] = ("", "")
    # the guard (mpc_guard_window_s > 0): the classical washout's cab, run alongside ("shadow":
    # pitch, roll, their rates and last accelerations), the last yaw rate, the windowed squared
    # cue errors (fx, fy, p, q) of the real cab and of the shadow, and the blend weights (pitch, roll)
    shadow: tuple[float, float, float, float, float, float] | None = None
    shadow_targets: tuple[float, float] | None = None  # the shadow's last (pitch, roll) targets
    yaw_rate_prev_radps: float = 0.0
    error_cab: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    error_classical: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    blend: tuple[float, float] = (1.0, 1.0)
    # the preview's reference as this tick predicted it for the coming ones
    # (cueing.resample.presented_ahead_step: the next tick reuses what still holds), else None
    ahead: object = None


def initial_mpc_state() -> MpcState:
    return MpcState()


def axis_parameter_vectors(params: CueingParams, ref, angles, rates, accel_prev, lp_f, trends=(0.0, 0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis parameter vectors ``s`` of the QPs for one tick (pitch, roll).

    ``trends``: the filtered rates of change of (f_x, f_y, p, q) of the reference."""
    fx, fy, p_ref, q_ref = ref.fx_mps2, ref.fy_mps2, ref.p_radps, ref.q_radps
    yaw, pitch, roll = angles
    dyaw, dpitch, droll = rates
    (fx0, fy0, _), (p0, q0, _) = head_cues(angles, rates, (0.0, 0.0, 0.0), params.head_offset_m)
    g = G_MPS2
    dfx, dfy, dp, dq = trends
    s_pitch = _param_vector(pitch, dpitch, fx0 - g * pitch, q0 - dpitch, fx, lp_f[0], q_ref, accel_prev[0], dfx, dq)
    # roll in the negated frame: -f_y = g sin(roll) cos(pitch) - l roll'' (+ ...)
    s_roll = _param_vector(roll, droll, -fy0 - g * roll, p0 - droll, -fy, -lp_f[1], p_ref, accel_prev[1], -dfy, dp)
    return s_pitch, s_roll


def _update_trends(params: CueingParams, st: "MpcState", ref) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Filtered rates of change of the reference (f_x, f_y, p, q): a first-order low-pass of
    ``mpc_trend_filter_s`` on the tick-to-tick differences (zero on the first tick)."""
    now = (ref.fx_mps2, ref.fy_mps2, ref.p_radps, ref.q_radps)
    if st.ref_prev is None or params.mpc_trend_s <= 0.0:
        return now, (0.0, 0.0, 0.0, 0.0)
    return now, trend_step(params, now, st.ref_prev, st.trends)


def trend_step(params: CueingParams, now, ref_prev, trends) -> tuple[float, float, float, float]:
    """The trends (:func:`_update_trends`) after a tick whose reference is ``now`` (f_x, f_y, p,
    q), ``ref_prev`` the last tick's."""
    T = params.dt_s
    k = T / (params.mpc_trend_filter_s + T)
    return (
        trends[0] + k * ((now[0] - ref_prev[0]) / T - trends[0]),
        trends[1] + k * ((now[1] - ref_prev[1]) / T - trends[1]),
        trends[2] + k * ((now[2] - ref_prev[2]) / T - trends[2]),
        trends[3] + k * ((now[3] - ref_prev[3]) / T - trends[3]),
    )


def mpc_step(params: CueingParams, mpc: MpcState | None, ref, angles, rates, b, hp_f, lp_f, preview=None, ahead=None):
    """One tick: next pitch and roll target angles (rad) and their cases (1..3).

    ``ref``: the resampled aircraft reference, a :class:`~cueing.resample.MotionRow`; ``angles``, ``rates`` the
    cab's (yaw, pitch, roll) and their rates; ``b`` the classical targets (unused by the optimiser:
    kept for the interface); ``hp_f``, ``lp_f`` the high- and low-passed specific force (x, y); the
    low-passed part is where the prediction decays to.
    ``preview``: optionally the known future reference ``(fx, fy, p, q)``, four sequences of one
    value per tick starting with this tick's (from a log replay or a scripted flight that runs
    ahead); it replaces the stated prediction as far as it reaches. ``ahead``: kept in the new
    state as it is (the preview's memo, :attr:`MpcState.ahead`).
    Returns ``(state, (target_pitch, target_roll), (case_pitch, case_roll))``.
    """
    st = mpc if mpc is not None else MpcState()
    T = params.dt_s
    _, vp, vr = rates
    if st.rates_radps is None:
        a_prev = (0.0, 0.0)
    else:
        a_prev = ((vp - st.rates_radps[0]) / T, (vr - st.rates_radps[1]) / T)
    ref_now, trends = _update_trends(params, st, ref)
    s_pitch, s_roll = axis_parameter_vectors(params, ref, angles, rates, a_prev, lp_f, trends)
    iters = int(params.mpc_max_iterations)
    pv_p = pv_r = None
    if preview is not None:
        pfx, pfy, pp, pq = (np.asarray(v, dtype=float) for v in preview)
        pv_p, pv_r = (pfx, pq), (-pfy, pp)
    seen = preview_fraction(params, None if preview is None else len(preview[0]) - 1)
    sol_p = solve_axis(axis_design(params, "pitch", seen), s_pitch, st.sense_pitch, st.plan_pitch, iters, pv_p)
    sol_r = solve_axis(axis_design(params, "roll", seen), s_roll, st.sense_roll, st.plan_roll, iters, pv_r)
    _, pitch, roll = angles
    acc_p, acc_r = sol_p.accel_radps2, sol_r.accel_radps2
    guard = None
    if params.mpc_guard_window_s > 0.0 and seen < 1.0:  # causal and short-preview ticks
        guard = _guard_step(params, st, ref_now, angles, rates, a_prev, b, seen)
        (w_p, w_r), (cl_p, cl_r) = guard[4], guard[5]
        loose = max(seen, params.mpc_guard_least_blend)  # a short preview loosens the hold in proportion
        if loose > 0.0:
            w_p, w_r = 1.0 - (1.0 - w_p) * (1.0 - loose), 1.0 - (1.0 - w_r) * (1.0 - loose)
        acc_p = cl_p + w_p * (acc_p - cl_p)
        acc_r = cl_r + w_r * (acc_r - cl_r)
    tgt_p = pitch + T * (vp + T * acc_p)
    tgt_r = roll + T * (vr + T * acc_r)
    fb = (st.fallbacks_by_axis[0] + (not sol_p.ok), st.fallbacks_by_axis[1] + (not sol_r.ok))
    new = MpcState(
        plan_pitch=sol_p.plan_radps2,
        plan_roll=sol_r.plan_radps2,
        sense_pitch=sol_p.sense,
        sense_roll=sol_r.sense,
        rates_radps=(vp, vr),
        ref_prev=ref_now,
        trends=trends,
        solves=st.solves + 1,
        fallbacks=fb[0] + fb[1],
        fallbacks_by_axis=fb,
        max_iterations=max(st.max_iterations, sol_p.iterations, sol_r.iterations),
        last_status=(sol_p.status, sol_r.status),
        ahead=ahead,
        **({} if guard is None else dict(shadow=guard[0], yaw_rate_prev_radps=guard[1], error_cab=guard[2], error_classical=guard[3], blend=guard[4], shadow_targets=guard[6])),  # else it restarts from the cab
    )
    return new, (tgt_p, tgt_r), (sol_p.case, sol_r.case)


#: the preview fraction is rounded to this many steps (so a run uses a few QP designs, not one per length)
PREVIEW_FRACTION_STEPS = 8

#: a tick handed less than this much of the future (s) is treated as partly causal: its rate weight
#: lies between the causal and the preview one, and the guard runs, its hold on the command
#: loosened in proportion (docs/mpc.md)
PREVIEW_FULL_S = 0.5


def preview_ticks(params: CueingParams) -> int:
    """How many ticks after the current one a tick's preview reaches at most: ``mpc_preview_s``,
    within the horizon (0: none)."""
    return int(round(min(params.mpc_preview_s, params.mpc_horizon_s) / params.dt_s))


def preview_fraction(params: CueingParams, ticks_known: int | None) -> float:
    """How much of a full preview (:data:`PREVIEW_FULL_S`) a tick handed ``ticks_known`` ticks of
    the future has, 0..1, rounded to :data:`PREVIEW_FRACTION_STEPS` steps (0 for None: a causal tick)."""
    if ticks_known is None:
        return 0.0
    full = PREVIEW_FULL_S
    if full <= 0.0:
        return 1.0
    f = min(1.0, max(0.0, ticks_known * params.dt_s / full))
    return round(f * PREVIEW_FRACTION_STEPS) / PREVIEW_FRACTION_STEPS


def planned_tilt_direction(params: CueingParams, yaw_rad: float, angles, rates, mpc: MpcState | None) -> float | None:
    """The world direction (rad, as :func:`cueing.stages.azimuth_gate` measures it) of the first
    tilt the last plan leaves level with, or None (no plan, or it stays level over the horizon):
    :func:`plan_tilt_direction` of ``mpc``'s plans. Used while the cab rests at level, so the
    azimuth swings onto the coming tilt's line before the tilt starts."""
    if mpc is None or mpc.plan_pitch is None or mpc.plan_roll is None:
        return None
    return plan_tilt_direction(params.dt_s, yaw_rad, angles, rates, mpc.plan_pitch, mpc.plan_roll)


def plan_tilt_direction(dt_s: float, yaw_rad: float, angles, rates, plan_pitch, plan_roll) -> float | None:
    """The world direction of the first tilt the plans (accelerations per tick, pitch and roll)
    leave level with, or None (they stay level over the horizon, or run out into NaN first).

    Integrates both plans from the cab's pitch and roll and their rates (the limiter's double
    integrator); the direction is taken on the first planned tick whose tilt exceeds
    ``PLAN_AIM_TILT_RAD``, at yaw ``yaw_rad``."""
    T = dt_s
    _, x_p, x_r = angles
    _, v_p, v_r = rates
    for k in range(min(len(plan_pitch), len(plan_roll))):
        a_p, a_r = plan_pitch[k], plan_roll[k]
        if a_p != a_p or a_r != a_r:  # past a fallen-back plan's end
            return None
        v_p += T * a_p
        v_r += T * a_r
        x_p += T * v_p
        x_r += T * v_r
        if math.hypot(x_p, x_r) > PLAN_AIM_TILT_RAD:
            tx, ty = tilt_vector(yaw_rad, x_p, x_r)
            return math.atan2(ty, tx)
    return None


def on_reachable_line(targets_rad, angles_rad, azimuth_rad: float, azimuth_speed_radps: float, drive: DriveParams):
    """The MPC's targets moved onto a tilt line the azimuth (motor 2) can reach this tick.

    The MPC plans its next position; the feasible-motion stage (:mod:`cueing.feasible`) then keeps
    every command on a line the azimuth reaches. Moving the MPC's own target there first, with the
    same tracker (:func:`cueing.feasible.reachable_azimuth`, the previous command's line as the
    line's last position), keeps its plan and its command together: the MPC replans from the
    command and knows what the cab does. When the azimuth cannot reach the target's line this
    tick, the target tilt is projected (signed: the tilt may pass through level) onto the line it
    does reach. Far from level the targets are returned unchanged; yaw is kept.

    Returns ``(targets, line_rad)``: ``line_rad`` the target tilt's line (None while the cab or
    the target is level)."""
    yaw, pitch, roll = targets_rad
    tx, ty = tilt_vector(yaw, pitch, roll)
    if tx * tx + ty * ty <= 1e-18:
        return targets_rad, None
    goal = math.atan2(ty, tx)
    goal += math.pi * round((azimuth_rad - goal) / math.pi)  # the line nearest the azimuth
    px, py = tilt_vector(*angles_rad)
    if px * px + py * py <= 1e-18:  # leaving level: the azimuth gate holds the cab until the line is reached
        return targets_rad, None
    a = reachable_azimuth(goal, math.atan2(py, px), azimuth_rad, azimuth_speed_radps, drive)  # the feasible stage's own tracker
    if abs(a - goal) <= LINE_TOLERANCE_RAD:
        return targets_rad, goal
    ca, sa = math.cos(a), math.sin(a)
    s = tx * ca + ty * sa  # the tilt along the reached line
    tx, ty = s * ca, s * sa
    cy, sy = math.cos(yaw), math.sin(yaw)
    sr = sy * tx - cy * ty
    roll = math.asin(max(-1.0, min(1.0, sr)))
    pitch = math.asin(max(-1.0, min(1.0, (cy * tx + sy * ty) / math.cos(roll))))
    return (yaw, pitch, roll), goal



#: the planned tilt (rad) whose direction the azimuth is aimed at while the cab rests level
PLAN_AIM_TILT_RAD = 1e-9


_UNITS = (FORCE_UNIT_MPS2, FORCE_UNIT_MPS2, RATE_UNIT_RADPS, RATE_UNIT_RADPS)


def _guard_step(params: CueingParams, st: MpcState, ref_now, angles, rates, a_prev, b, seen: float):
    """The guard: toward never worse than the classical washout, pair by pair, over the last
    ``mpc_guard_window_s`` (measured in docs/mpc.md; not a guarantee).

    The classical washout's own cab (its targets ``b`` through the KKT step with no onset weight,
    the AWF and the platform limiter, exactly as ``algorithm = "classical"`` moves it; yaw is the
    same in both) runs alongside as a shadow. Both cabs' cue errors at the head against the
    reference (the last tick's, whose cab is now known) are summed, squared in threshold units,
    with exponential forgetting over the window. Per tilt axis the blend weight is
    ``clip(bias + ((E_classical + floor) / (E_cab + floor) - 1) / margin, 0, 1)``, ``E`` the sum
    over the axis's two cues (pitch: f_x, q; roll: f_y, p),
    moving at most ``T / mpc_guard_blend_s`` per tick;
    the applied acceleration is ``a_track + w (a_mpc - a_track)``, where ``a_track`` is the shadow's
    acceleration plus a critically damped pull (``mpc_guard_track_radps``) of the cab onto the
    shadow: at ``w = 0`` a cab on the shadow moves exactly as the classical washout's.

    Returns ``(shadow, yaw_rate, error_cab, error_classical, blend, (a_track_pitch, a_track_roll),
    shadow_targets)``."""
    zero4 = (0.0, 0.0, 0.0, 0.0)
    memory = GuardMemory(
        (0.0,) * 6 if st.shadow is None else st.shadow,
        (0.0, 0.0) if st.shadow_targets is None else st.shadow_targets,
        st.yaw_rate_prev_radps,
        zero4 if st.ref_prev is None else st.ref_prev,
        st.error_cab,
        st.error_classical,
        st.blend,
    )
    return guard_step(params, memory, st.shadow is not None, st.ref_prev is not None, st.shadow_targets is not None, angles, rates, a_prev, b, seen)


class GuardMemory(NamedTuple):
    """What the guard (:func:`guard_step`) keeps between ticks, as :class:`MpcState` holds it:
    the shadow cab (pitch, roll, their rates and last accelerations), its last targets, the last
    yaw rate, the last reference (f_x, f_y, p, q), the windowed squared cue errors of the cab and
    of the shadow, and the blend weights (pitch, roll)."""

    shadow: tuple[float, float, float, float, float, float]
    shadow_targets: tuple[float, float]
    yaw_rate_prev_radps: float
    ref_prev: tuple[float, float, float, float]
    error_cab: tuple[float, float, float, float]
    error_classical: tuple[float, float, float, float]
    blend: tuple[float, float]


def _windowed(keep: float, T: float, e, cue, ref):
    """The windowed squared cue errors ``e`` (f_x, f_y, p, q) after a tick of cues ``cue``
    against the reference ``ref``, in threshold units."""
    u = _UNITS
    return (
        keep * e[0] + T * ((cue[0] - ref[0]) / u[0]) ** 2,
        keep * e[1] + T * ((cue[1] - ref[1]) / u[1]) ** 2,
        keep * e[2] + T * ((cue[2] - ref[2]) / u[2]) ** 2,
        keep * e[3] + T * ((cue[3] - ref[3]) / u[3]) ** 2,
    )


def _blend_wanted(params: CueingParams, e_cab, e_cl, i: int, j: int) -> float:
    """The guard's wanted blend weight of the tilt axis whose cues are ``i`` and ``j``: by the
    ratio of the pair's summed errors, the whole cue of the pair (what the MPC minimises, and how
    a case is scored), so a cab that trades a little rate cue for much force cue is not pulled
    back."""
    floor = params.mpc_guard_floor
    ratio = (e_cl[i] + e_cl[j] + floor) / (e_cab[i] + e_cab[j] + floor)
    return min(1.0, max(0.0, params.mpc_guard_bias + (ratio - 1.0) / params.mpc_guard_margin))


def guard_step(params: CueingParams, memory: GuardMemory, running: bool, have_ref: bool, have_targets: bool, angles, rates, a_prev, b, seen: float):
    """:func:`_guard_step` on the guard's memory: ``running`` the guard ran last tick (else it
    starts from the cab, and ``memory`` is not read), ``have_ref`` its ``ref_prev`` is a tick's
    reference, ``have_targets`` its ``shadow_targets`` are the shadow's last targets, ``seen``
    the tick's preview fraction (:func:`preview_fraction`; 0: causal)."""
    T, l = params.dt_s, params.head_offset_m
    yaw, pitch, roll = angles
    dyaw, dpitch, droll = rates
    zero4 = (0.0, 0.0, 0.0, 0.0)
    if not running:
        shadow = (pitch, roll, dpitch, droll, 0.0, 0.0)
        e_cab, e_cl = zero4, zero4
        yaw_acc = 0.0
    else:
        shadow, e_cab, e_cl = memory.shadow, memory.error_cab, memory.error_classical
        yaw_acc = (dyaw - memory.yaw_rate_prev_radps) / T
        if have_ref:  # the last tick's cues of both cabs against its reference
            keep = math.exp(-T / params.mpc_guard_window_s)
            (fx, fy, _), (p, q, _) = head_cues(angles, rates, (yaw_acc, a_prev[0], a_prev[1]), l)
            (sfx, sfy, _), (sp, sq, _) = head_cues((yaw, shadow[0], shadow[1]), (dyaw, shadow[2], shadow[3]), (yaw_acc, shadow[4], shadow[5]), l)
            e_cab = _windowed(keep, T, e_cab, (fx, fy, p, q), memory.ref_prev)
            e_cl = _windowed(keep, T, e_cl, (sfx, sfy, sp, sq), memory.ref_prev)
    want_p, want_r = _blend_wanted(params, e_cab, e_cl, 0, 3), _blend_wanted(params, e_cab, e_cl, 1, 2)  # pitch: (fx, q); roll: (fy, p)
    # the weights move at most T / mpc_guard_blend_s per tick (no jolt when they change), from 1
    # (the MPC's own command) when the guard starts, e.g. where a known future runs out
    step = T / params.mpc_guard_blend_s
    prev = memory.blend if running else (1.0, 1.0)
    blend = (prev[0] + min(step, max(-step, want_p - prev[0])), prev[1] + min(step, max(-step, want_r - prev[1])))
    # the shadow's next tick: the classical chain's own stages on its cab (the KKT step with W = 0,
    # the AWF, the platform limits; yaw is the real cab's)
    P = params
    at = (yaw, shadow[0], shadow[1])
    targets, _ = kkt_step(P, at, (yaw, b[0], b[1]), (b[0], b[1]), (0.0, 0.0))
    targets, awf_active = awf(P, at, targets)
    aimed = (targets[1], targets[2])
    if running and have_targets:  # closing on them as the chain does
        targets = (
            targets[0],
            tracked_target(targets[1], memory.shadow_targets[0], shadow[0], shadow[2], P.pitch_accel_bound_radps2, T),
            tracked_target(targets[2], memory.shadow_targets[1], shadow[1], shadow[3], P.roll_accel_bound_radps2, T),
        )
    (_, x_p, x_r), (_, v_p, v_r), (_, a_p, a_r), _ = limits_step(P, at, (dyaw, shadow[2], shadow[3]), targets, awf_active)
    # the pull onto the shadow, at most the cap: a cab far from the shadow is not swung onto it;
    # a tick handed a short preview (its fraction ``seen``) loosens the cap as it loosens the blend
    wn = P.mpc_guard_track_radps
    cap = P.mpc_guard_pull_max_radps2 / (1.0 - seen) if seen < 1.0 else math.inf
    pull_p = wn * wn * (shadow[0] - pitch) + 2.0 * wn * (shadow[2] - dpitch)
    pull_r = wn * wn * (shadow[1] - roll) + 2.0 * wn * (shadow[3] - droll)
    track = (a_p + min(cap, max(-cap, pull_p)), a_r + min(cap, max(-cap, pull_r)))
    shadow = (x_p, x_r, v_p, v_r, a_p, a_r)
    return shadow, dyaw, e_cab, e_cl, blend, track, aimed


def prepare(params: CueingParams) -> None:
    """Build (and cache) both axes' QP designs and solver workspaces for ``params`` now.

    The first tick after a parameter change otherwise pays for it (about 10 ms here, a missed
    deadline or two in the live loop): call this where new parameters are accepted, off the 10 ms
    path (e.g. before handing them to the loop). Idempotent and cheap when already cached."""
    top = preview_fraction(params, preview_ticks(params)) if params.mpc_preview_s > 0.0 else 0.0
    fractions = sorted({k / PREVIEW_FRACTION_STEPS for k in range(PREVIEW_FRACTION_STEPS + 1) if k / PREVIEW_FRACTION_STEPS <= top} | {top})
    for axis in AXES:
        for seen in fractions:
            _backend(axis_design(params, axis, seen))


def preview_from_rows(params: CueingParams, ref, future_rows) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The ``preview`` argument of :func:`mpc_step` from known future reference rows.

    ``ref``: this tick's resampled reference (a :class:`~cueing.resample.MotionRow`); ``future_rows``:
    rows of the same type with later times **on the loop's clock** (e.g. samples a scripted flight or a log
    replay delivered ahead of their time, mapped the way the resampler maps them). Returns
    ``(fx, fy, p, q)`` at this tick and the following ticks up to the horizon or the last row,
    linearly interpolated, or None when no row lies ahead."""
    t0 = ref.t_s
    rows = [r for r in future_rows if r.t_s > t0]
    if not rows:
        return None
    rows.sort(key=lambda r: r.t_s)
    T = params.dt_s
    t_last = min(rows[-1].t_s, t0 + params.mpc_horizon_s)
    n = int(math.floor((t_last - t0) / T + 1e-9)) + 1
    t = t0 + T * np.arange(n)
    tt = np.array([t0] + [r.t_s for r in rows])
    cols = []
    for field in ("fx_mps2", "fy_mps2", "p_radps", "q_radps"):
        cols.append(np.interp(t, tt, np.array([getattr(ref, field)] + [getattr(r, field) for r in rows])))
    return cols[0], cols[1], cols[2], cols[3]


def preview_of_presented(ref, presented) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The ``preview`` argument of :func:`mpc_step` from the reference the chain will see at the
    coming ticks (``presented``: one :class:`~cueing.resample.MotionRow` per tick after this one,
    e.g. :func:`cueing.resample.presented_ahead`); ``ref`` is this tick's. None when nothing is
    known ahead."""
    if not presented:
        return None
    n, width = len(presented) + 1, len(ref)
    a = np.fromiter(itertools.chain(ref, *presented), dtype=float, count=width * n).reshape(n, width)  # rows of (t, fx, fy, fz, p, q, r)
    return a[:, 1], a[:, 2], a[:, 4], a[:, 5]
