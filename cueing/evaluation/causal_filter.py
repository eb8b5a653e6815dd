"""The best causal linear time-invariant tilt filter: a feasibility measure for live cueing.

Offline only. Per cue pair (pitch: f_x, q; roll: f_y, p) a causal FIR filter maps the aircraft's
reference of that pair, as the chain sees it (the resampled specific force and body rate at the
ticks), to the cab's tilt angle::

    x[k] = sum_j h_force[j] f_ref[k - j] + sum_j h_rate[j] rate_ref[k - j]

and is fitted by least squares of the head-cue error on the optimum's model linearised about
level (:mod:`cueing.evaluation.optimum`: the double integrator from rest, ``v = D x``, ``a = D v``
with ``D`` the backward difference at the tick; pitch ``f_x = g x - l a``, ``q = v``; roll
``f_y = -g x + l a``, ``p = v``), in the same threshold units (0.17 m/s^2, 3 deg/s) and with the
same per-tick cost as the optimum: ``((f - f_ref)/0.17)^2 + ((v - rate_ref)/3 deg/s)^2``.

The filter commutes with ``D`` (both are causal and start from rest), so its angle, rate and
acceleration are the taps applied to the reference, once and twice differenced: the cost is a
quadratic in the taps (:func:`fit_causal_filter`). Each training case (a flight's excited pair) is
weighted, by default, by one over its ticks times its scale squared (the classical washout's
error on it), so the fit minimises the mean squared ratio to classical; ``reweight`` passes then
move the weights to ``1 / r^2`` for the least geometric mean of the ratios, as
:func:`cueing.evaluation.joint.joint_bound_least_geomean` does. The platform's angle, rate and
acceleration bounds are hard constraints on the training flights (added where the unconstrained
fit crosses them, until none does: a QP, Clarabel).

:func:`run_filter` scores a fitted pair of filters on a flight causally: the filter's angle as the
target of the platform limiter (:func:`cueing.limits.limit_axis`, hardware bounds: on the
training flights it is the identity), and the exact :func:`kinematics.head.head_cues` of the
resulting pose with the classical run's yaw, as the optimum and the causal bound are scored.

:func:`simulate_through_chain` runs the filters as the targets stage of the whole chain
(:func:`filter_targets`, in place of the classical washout's or the MPC's): the same resampled
reference, the AWF, the azimuth gate, the feasible motion and the drives after it, and frames as
:func:`cueing.pipeline.simulate` gives them, so the filter is scored as every algorithm is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from kinematics import G_MPS2

from . import metrics
from .. import pipeline
from ..chain import fade_tick, tick
from ..limits import limit_axis
from ..params import CueingParams
from ..resample import MotionRow
from ..stages import kkt_yaw, washout_steady_state
from ..thresholds import FORCE_UNIT_MPS2, RATE_UNIT_RADPS
from .optimum import _cues, _pose, _yaw_derivatives


@dataclass(frozen=True)
class TiltAxis:
    """A tilt axis and its cue pair: ``f_col`` and ``rate_col`` index the reference's (n, 3)
    specific force and body rate; ``sign`` is the gravity tilt's sign (``f = sign (g x - l a)``);
    ``bound_index`` the axis in the params' (yaw, pitch, roll) bounds; ``pair`` the cue axes."""

    name: str
    f_col: int
    rate_col: int
    sign: float
    bound_index: int
    pair: tuple[str, str]


PITCH = TiltAxis("pitch", 0, 1, 1.0, 1, ("fx", "q"))
ROLL = TiltAxis("roll", 1, 0, -1.0, 2, ("fy", "p"))
TILT_AXES = (PITCH, ROLL)


def _diff(u: np.ndarray, dt_s: float) -> np.ndarray:
    """The backward difference from rest (``u[-1] = 0``) along the first axis, over ``dt_s``."""
    return np.diff(u, axis=0, prepend=np.zeros((1,) + u.shape[1:])) / dt_s


def _toeplitz(u: np.ndarray, taps: int) -> np.ndarray:
    """(n, taps) matrix of ``u[k - j]`` (0 before the record)."""
    n = u.size
    padded = np.concatenate([np.zeros(taps - 1), u])
    return np.lib.stride_tricks.sliding_window_view(padded, taps)[:, ::-1][:n]


def _regressors(f_ref: np.ndarray, rate_ref: np.ndarray, taps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (n, 2 taps) maps from the stacked taps ``[h_force, h_rate]`` to the angle, its rate and
    its acceleration."""
    u = np.column_stack([f_ref, rate_ref])
    du = _diff(u, dt_s)
    ddu = _diff(du, dt_s)
    return tuple(np.hstack([_toeplitz(w[:, 0], taps), _toeplitz(w[:, 1], taps)]) for w in (u, du, ddu))


@dataclass(frozen=True)
class CausalFilter:
    """A fitted causal FIR tilt filter of one axis: ``h_force_radpmps2`` (rad per m/s^2) and
    ``h_rate_rad`` (rad per rad/s) taps at ``dt_s``; ``cost`` the weighted training cost,
    ``constraint_rows`` how many bound rows the fit needed, ``weights`` the cases' last weights."""

    axis: TiltAxis
    dt_s: float
    h_force_radpmps2: np.ndarray
    h_rate_rad: np.ndarray
    cost: float = float("nan")
    constraint_rows: int = 0
    weights: tuple[float, ...] = field(default=())

    def angle(self, f_ref: np.ndarray, rate_ref: np.ndarray) -> np.ndarray:
        """The filter's tilt angle per tick for a reference of the pair (arrays (n,))."""
        from scipy.signal import lfilter

        return lfilter(self.h_force_radpmps2, [1.0], f_ref) + lfilter(self.h_rate_rad, [1.0], rate_ref)

    def step_response(self, duration_s: float, force_mps2: float = 1.0) -> np.ndarray:
        """The angle for a specific-force step of ``force_mps2`` from tick 0 (no rate)."""
        n = int(round(duration_s / self.dt_s))
        return self.angle(np.full(n, force_mps2), np.zeros(n))


def linear_cues(axis: TiltAxis, x: np.ndarray, dt_s: float, head_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The cue pair of a tilt history from rest on the model linearised about level: ``(f, rate)``."""
    v = _diff(np.asarray(x, dtype=float), dt_s)
    a = _diff(v, dt_s)
    return axis.sign * (G_MPS2 * x - head_offset_m * a), v


def pair_cost(axis: TiltAxis, x: np.ndarray, f_ref: np.ndarray, rate_ref: np.ndarray, dt_s: float, head_offset_m: float) -> float:
    """The optimum's cue cost of the pair on the linear model: ``sum ((f - f_ref)/0.17)^2 +
    ((v - rate_ref)/3 deg/s)^2``."""
    f, v = linear_cues(axis, x, dt_s, head_offset_m)
    return float(np.sum(((f - f_ref) / FORCE_UNIT_MPS2) ** 2) + np.sum(((v - rate_ref) / RATE_UNIT_RADPS) ** 2))


def _normal_equations(axis, f_ref, rate_ref, taps, dt_s, l):
    """``(H, g, c)`` of the case's cost ``h'Hh - 2g'h + c``, and its regressors."""
    X, X1, X2 = _regressors(f_ref, rate_ref, taps, dt_s)
    Af = axis.sign * (G_MPS2 * X - l * X2) / FORCE_UNIT_MPS2
    Ar = X1 / RATE_UNIT_RADPS
    bf, br = f_ref / FORCE_UNIT_MPS2, rate_ref / RATE_UNIT_RADPS
    return Af.T @ Af + Ar.T @ Ar, Af.T @ bf + Ar.T @ br, float(bf @ bf + br @ br), (X, X1, X2)


def _soc_factor(Hk, gk, ck, budget):
    """``(R, d, t)`` with ``||R h - d|| <= t`` the same as ``h'Hk h - 2 gk'h + ck <= budget``."""
    lam, Q = np.linalg.eigh(Hk)
    keep = lam > lam.max() * 1e-12
    R = np.sqrt(lam[keep])[:, None] * Q[:, keep].T
    d = (Q[:, keep].T @ gk) / np.sqrt(lam[keep])
    return R, d, math.sqrt(max(budget - ck + float(d @ d), 0.0))


def _solve(H, g, rows, ub, socs=()):
    """Least ``h'Hh - 2g'h`` subject to ``rows h <= ub`` and ``||R h - d|| <= t`` for each
    ``(R, d, t)`` of ``socs`` (Clarabel on the problem scaled to a unit Hessian diagonal; a plain
    solve when there are no constraints)."""
    if (rows is None or rows.shape[0] == 0) and not socs:
        return np.linalg.solve(H, g)
    import clarabel
    from scipy import sparse

    n = H.shape[0]
    D = 1.0 / np.sqrt(np.diag(H))  # h = D z
    A, b, cones = [], [], []
    if rows is not None and rows.shape[0]:
        Rs = rows * D
        norm = np.linalg.norm(Rs, axis=1)
        A.append(Rs / norm[:, None])
        b.append(ub / norm)
        cones.append(clarabel.NonnegativeConeT(rows.shape[0]))
    for R, d, t in socs:
        A.append(np.vstack([np.zeros((1, n)), R * D]))
        b.append(np.concatenate([[t], d]))
        cones.append(clarabel.SecondOrderConeT(R.shape[0] + 1))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_threads = 1
    Hs = D[:, None] * H * D[None, :]
    s = clarabel.DefaultSolver(sparse.csc_matrix(2 * np.triu(Hs)), -2 * D * g, sparse.csc_matrix(np.vstack(A)), np.concatenate(b), cones, settings)
    sol = s.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"the constrained fit did not solve: {sol.status}")
    return D * np.asarray(sol.x)


def fit_causal_filter(
    params: CueingParams,
    axis: TiltAxis,
    references: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    taps: int = 300,
    scales: Sequence[float] | None = None,
    reweight: int = 0,
    bounds: bool = True,
    ridge: float = 1e-9,
    max_rounds: int = 20,
    worst_ratio: float | None = None,
) -> CausalFilter:
    """The causal FIR filter of ``taps`` ticks per input (``[h_force, h_rate]``) of least weighted
    head-cue cost over the training ``references``, each ``(f_ref, rate_ref)`` (arrays (n,)) of the
    axis's pair.

    Each case's weight is ``1 / (n scale^2)`` (``scales``: e.g. the classical washout's error on
    the case, the root sum of squares of the pair in thresholds; default 1); ``reweight`` passes
    then reweight by ``1 / r^2`` (``r`` the case's ratio of its error to its scale) for the least
    geometric mean of the ratios. ``bounds``: the angle, rate and acceleration bounds (hardware)
    hold on every training tick (hard constraints, added where crossed, at most ``max_rounds``
    rounds). ``worst_ratio``: also no case's ratio above it (second-order cones: the case's cost
    at most ``n (worst_ratio scale)^2``; infeasible raises). ``ridge`` (relative to the Hessian's
    mean diagonal) only makes it definite."""
    T, l = params.dt_s, params.head_offset_m
    m = len(references)
    scales = np.ones(m) if scales is None else np.asarray(scales, dtype=float)
    parts = [_normal_equations(axis, np.asarray(f, float), np.asarray(r, float), taps, T, l) for f, r in references]
    n_ticks = np.array([np.asarray(f).size for f, _ in references], dtype=float)
    lam = np.ones(m)
    i = axis.bound_index
    B, V, A = params.angle_bounds_rad[i], params.rate_bounds_radps[i], params.accel_bounds_radps2[i]
    rows = np.zeros((0, 2 * taps))
    ub = np.zeros(0)
    socs = () if worst_ratio is None else tuple(
        _soc_factor(Hk, gk, ck, nk * (worst_ratio * sk) ** 2) for (Hk, gk, ck, _), nk, sk in zip(parts, n_ticks, scales)
    )
    for _ in range(max(0, int(reweight)) + 1):
        w = lam / (n_ticks * scales**2)
        H = sum(wk * Hk for wk, (Hk, _, _, _) in zip(w, parts))
        g = sum(wk * gk for wk, (_, gk, _, _) in zip(w, parts))
        H = H + ridge * np.trace(H) / H.shape[0] * np.eye(H.shape[0])
        for _round in range(max_rounds if bounds else 1):
            h = _solve(H, g, rows, ub, socs)
            if not bounds:
                break
            new_rows, new_ub = [], []
            for _, _, _, regs in parts:
                for R, b in zip(regs, (B, V, A)):
                    y = R @ h
                    over = np.flatnonzero(np.abs(y) > b * (1 + 1e-6))
                    if over.size:
                        new_rows.append(np.sign(y[over])[:, None] * R[over])
                        new_ub.append(np.full(over.size, b))
            if not new_rows:
                break
            rows = np.vstack([rows, *new_rows])
            ub = np.concatenate([ub, *new_ub])
        costs = np.array([h @ Hk @ h - 2 * gk @ h + ck for Hk, gk, ck, _ in parts])
        r = np.sqrt(np.maximum(costs, 0.0) / n_ticks) / scales
        lam = 1.0 / np.maximum(r, 1e-12) ** 2
        lam /= math.exp(float(np.mean(np.log(lam))))
    return CausalFilter(
        axis=axis, dt_s=T, h_force_radpmps2=h[:taps].copy(), h_rate_rad=h[taps:].copy(),
        cost=float(np.sum(w * costs)), constraint_rows=int(rows.shape[0]), weights=tuple(float(x) for x in w),
    )


def pair_reference(axis: TiltAxis, ref_f_mps2: np.ndarray, ref_omega_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The axis's pair ``(f_ref, rate_ref)`` of a reference given per tick (arrays (n, 3))."""
    return np.asarray(ref_f_mps2)[:, axis.f_col], np.asarray(ref_omega_radps)[:, axis.rate_col]


@dataclass(frozen=True)
class FilterRun:
    """A causal run of the filters: the cab history (``angles_rad``, ``rates_radps``,
    ``accels_radps2``, (n, 3) as (yaw, pitch, roll)), the exact cues at the head, their
    ``errors`` (normalised RMS per cue axis) and per tilt axis the ticks the limiter changed
    the filter's angle (``limited_ticks``)."""

    angles_rad: np.ndarray
    rates_radps: np.ndarray
    accels_radps2: np.ndarray
    cab_f_mps2: np.ndarray
    cab_omega_radps: np.ndarray
    errors: dict[str, float]
    limited_ticks: dict[str, int]


def run_filter(params: CueingParams, filters: Sequence[CausalFilter], ref_f_mps2, ref_omega_radps, yaw_rad, *, limiter: bool = True) -> FilterRun:
    """The filters' cab on a reference (per tick, arrays (n, 3)) with the yaw history ``yaw_rad``
    (n,): each filter's angle through the platform limiter (hardware bounds; ``limiter=False``:
    the raw angle, differenced from rest), scored by the exact head cues. Causal: the cab at a
    tick depends on the reference up to it."""
    T, l = params.dt_s, params.head_offset_m
    n = np.asarray(ref_f_mps2).shape[0]
    x, v, a, limited = {}, {}, {}, {}
    for ax in (PITCH, ROLL):
        flt = next((f for f in filters if f.axis.name == ax.name), None)
        target = np.zeros(n) if flt is None else flt.angle(*pair_reference(ax, ref_f_mps2, ref_omega_radps))
        if limiter:
            i = ax.bound_index
            B, V, A = params.angle_bounds_rad[i], params.rate_bounds_radps[i], params.accel_bounds_radps2[i]
            xs, vs, as_ = np.empty(n), np.empty(n), np.empty(n)
            xk = vk = 0.0
            for k in range(n):
                xk, vk, ak, _ = limit_axis(float(target[k]), xk, vk, B, V, A, T)
                xs[k], vs[k], as_[k] = xk, vk, ak
            limited[ax.name] = int(np.sum(np.abs(xs - target) > 1e-9))
        else:
            xs = target
            vs = _diff(xs, T)
            as_ = _diff(vs, T)
            limited[ax.name] = 0
        x[ax.name], v[ax.name], a[ax.name] = xs, vs, as_
    ang, rat, acc = _pose(_yaw_derivatives(yaw_rad, T), x, v, a)
    f, w = _cues(ang, rat, acc, l)
    return FilterRun(ang, rat, acc, f, w, metrics.normalised_rms_error(ref_f_mps2, ref_omega_radps, f, w), limited)


class FilterContext(NamedTuple):
    """:func:`filter_targets`' context: per tilt axis the filter's taps ``(h_force, h_rate)``, and
    the reference's last ``taps`` ticks, newest first, as columns ``(f_x, f_y, p, q)``."""

    pitch: tuple[np.ndarray, np.ndarray]
    roll: tuple[np.ndarray, np.ndarray]
    history: np.ndarray


def filter_context(filters: Sequence[CausalFilter]) -> FilterContext:
    """The context of :func:`filter_targets` for a fitted pair of filters, the history at rest."""
    taps = {f.axis.name: (f.h_force_radpmps2, f.h_rate_rad) for f in filters}
    n = max(h.size for pair in taps.values() for h in pair)
    padded = {k: tuple(np.pad(h, (0, n - h.size)) for h in pair) for k, pair in taps.items()}
    zero = (np.zeros(n), np.zeros(n))
    return FilterContext(padded.get("pitch", zero), padded.get("roll", zero), np.zeros((n, 4)))


def filter_targets(params: CueingParams, context: FilterContext, state, ref: MotionRow, highpass_force, lowpass_force, classical):
    """The filters as a targets stage of :func:`cueing.chain.tick` (the shape of
    :func:`cueing.chain.kkt_targets`): yaw by the KKT solution of its washout, pitch and roll the
    filters' angles of the reference up to this tick; the targets are also the goals the cab
    closes on where it is behind. Returns ``(context, onset, targets, cases, ahead, goals)``."""
    history = np.roll(context.history, 1, axis=0)
    history[0] = (ref.fx_mps2, ref.fy_mps2, ref.p_radps, ref.q_radps)
    (hf_p, hr_p), (hf_r, hr_r) = context.pitch, context.roll
    pitch = float(hf_p @ history[:, 0] + hr_p @ history[:, 3])
    roll = float(hf_r @ history[:, 1] + hr_r @ history[:, 2])
    yaw, case_yaw = kkt_yaw(params, state.angles, classical[0])
    targets = (yaw, pitch, roll)
    return context._replace(history=history), state.onset, targets, (case_yaw, 1, 1), None, targets


def simulate_through_chain(params: CueingParams, filters: Sequence[CausalFilter], samples: Sequence) -> list:
    """The filters' causal run through the whole chain on ``samples`` (:class:`~cueing.types.MotionSample`,
    in time order): the offline run's ticks (:func:`cueing.pipeline.deliveries`, no preview), each
    through the feed and :func:`cueing.chain.tick` with :func:`filter_targets`, or the fade home
    while the feed is stale, as :func:`cueing.pipeline.step` runs an algorithm. Returns the frames."""
    params = params.replace(mpc_preview_s=0.0)
    coefficients, drive = pipeline.design(params), pipeline.drive_params(params)
    st, context = pipeline.initial_state(params), filter_context(filters)
    frames = []
    for t_s, delivered, _ in pipeline.deliveries(params, samples):
        resampler, latest, ref, stale = pipeline.feed_step(params, st.resampler, st.latest, t_s, delivered)
        chain, primed = st.chain, st.washout_primed
        if stale:
            ref = ref if ref is not None else MotionRow(t_s, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
            chain, out = fade_tick(params, drive, chain, not st.stale)
            context, primed = filter_context(filters), False
        else:
            if not primed:
                chain, primed = chain._replace(washout=washout_steady_state(coefficients, ref)), True
            context, chain, out = tick(params, coefficients, drive, chain, ref, filter_targets, context)
        st = st._replace(resampler=resampler, washout_primed=primed, chain=chain, stale=stale, latest=latest, ticks=st.ticks + 1)
        frames.append(pipeline._frame(params, t_s, ref, resampler, out, stale, latest))
    return frames
