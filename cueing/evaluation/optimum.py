"""The non-causal, full-preview optimum of a rotation-only rig: "distance to the physical limit".

Offline only. Given a whole flight, find the pitch and roll histories that minimise the
threshold-normalised squared cue error at the head over the whole record, knowing the entire
future, within the platform's angle, rate and acceleration bounds. No causal algorithm can do
better on the same model, so every algorithm's error next to this one says how much fidelity is
still on the table.

Model: the same discrete double integrator as the platform limiter (:mod:`cueing.limits`),
``v[k] = v[k-1] + T a[k]``, ``x[k] = x[k-1] + T v[k]``, from home at rest; the cues are the exact
:func:`kinematics.head.head_cues` of the resulting pose, rates and accelerations (yaw taken from the
classical washout's run, the same for every algorithm). The problem is solved per axis as a sparse
QP (Clarabel, an interior-point solver: exact to its tolerances, no tuning) on the cues linearised
about the current iterate, in Gauss-Newton passes that alternate pitch and roll, each pass
relinearising ``g sin(x)``, the cross-axis factors and the centripetal terms; three passes converge
to well under 1 % of the score (tested).

Cost (per tick, summed): ``((f - f_ref)/0.17)^2 + ((rate - rate_ref)/3 deg/s)^2`` for (f_x, q) on
pitch and (f_y, p) on roll, plus ``regularisation * (l a / 0.17)^2`` (default 1e-6, only to make
the Hessian definite). That is the sum of squares of the scored axes, not their geometric mean:
the optimum of the metric's natural quadratic form.

Bounds: ``|x| <= angle_bound_fraction * B`` (default 1.0: the hardware bound: the true physical
limit), ``|v| <= V``, ``|a| <= A``.

:func:`causal_bound` is the same optimum held at rest at home until the reference leaves trim,
its rate terms weighted over a grid: a lower bound on what any causal controller, or any
controller with a latency budget scored against the undelayed aircraft, can reach.

Its joint form over a family of flights a causal controller cannot tell apart at first is
:mod:`cueing.evaluation.joint`.

:func:`compare_to_limit` runs the given algorithms and the optimum on the same samples and returns
table rows; :func:`manoeuvre_suite` is a synthetic suite (steps, pulses, turns, random flight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from kinematics import G_MPS2
from kinematics.head import head_cues

from . import metrics
from ..params import CueingParams
from ..pipeline import simulate
from ..types import MotionSample
from . import markdown as md
from ..thresholds import FORCE_UNIT_MPS2, RATE_UNIT_RADPS

SCORED_AXES = ("fx", "fy", "p", "q")


@dataclass(frozen=True)
class OptimumSolution:
    """The optimum's cab history (one row per tick) and its solver's account.

    ``angles_rad``, ``rates_radps``, ``accels_radps2``: (n, 3) arrays of (yaw, pitch, roll);
    ``cab_f_mps2``, ``cab_omega_radps``: the exact cues at the head; ``status``: the last
    Clarabel status per axis; ``passes``: Gauss-Newton passes done; ``cost_history``: the score
    (geometric-mean normalised RMS over fx, fy, p, q) after each pass.
    """

    t_s: np.ndarray
    angles_rad: np.ndarray
    rates_radps: np.ndarray
    accels_radps2: np.ndarray
    cab_f_mps2: np.ndarray
    cab_omega_radps: np.ndarray
    ref_f_mps2: np.ndarray
    ref_omega_radps: np.ndarray
    status: tuple[str, str]
    passes: int
    cost_history: tuple[float, ...]


def _cues(angles, rates, accels, l):
    n = angles.shape[0]
    f = np.empty((n, 3))
    w = np.empty((n, 3))
    for k in range(n):
        fk, wk = head_cues(tuple(angles[k]), tuple(rates[k]), tuple(accels[k]), l)
        f[k] = fk
        w[k] = wk
    return f, w


@dataclass(frozen=True)
class _AxisQP:
    """One axis's QP over a record in Clarabel's form: minimise ``1/2 z'Pz + q'z`` over ``z = [x,
    v, a]`` (each of the record's length), with ``A_eq z = b_eq`` and ``|z| <= ub``."""

    P: object
    q: np.ndarray
    A_eq: object
    b_eq: np.ndarray
    ub: np.ndarray


def _axis_qp(
    alpha: np.ndarray,
    beta: np.ndarray,
    gamma: np.ndarray,
    f_ref: np.ndarray,
    kappa: np.ndarray,
    delta: np.ndarray,
    rate_ref: np.ndarray,
    dt_s: float,
    angle_bound: float,
    rate_bound: float,
    accel_bound: float,
    accel_weight: float,
    *,
    rate_weight: float = 1.0,
    rest_until_tick: int = 0,
) -> _AxisQP:
    """The QP of :func:`solve_axis_qp` (same arguments), not solved."""
    from scipy import sparse

    N = f_ref.size
    T = dt_s
    sf, sr = 1.0 / FORCE_UNIT_MPS2**2, rate_weight / RATE_UNIT_RADPS**2
    ix, iv, ia = 0, N, 2 * N
    # P (upper triangle) and q of 1/2 z'Pz + q'z, z = [x, v, a]
    e_f = gamma - f_ref
    e_r = delta - rate_ref
    d_xx = 2 * sf * alpha**2
    d_aa = 2 * sf * beta**2 + 2 * accel_weight
    d_vv = 2 * sr * kappa**2
    o_xa = 2 * sf * alpha * beta
    rows = np.concatenate([np.arange(N) + ix, np.arange(N) + iv, np.arange(N) + ia, np.arange(N) + ix])
    cols = np.concatenate([np.arange(N) + ix, np.arange(N) + iv, np.arange(N) + ia, np.arange(N) + ia])
    vals = np.concatenate([d_xx, d_vv, d_aa, o_xa])
    P = sparse.csc_matrix((vals, (rows, cols)), shape=(3 * N, 3 * N))
    q = np.concatenate([2 * sf * alpha * e_f, 2 * sr * kappa * e_r, 2 * sf * beta * e_f])
    # equalities: v_k - v_{k-1} - T a_k = 0 ; x_k - x_{k-1} - T v_k = 0
    I = sparse.identity(N, format="csc")
    Sh = sparse.eye(N, k=-1, format="csc")
    Z = sparse.csc_matrix((N, N))
    # at rest before rest_until_tick: a_k = 0 there (the double integrator from rest keeps x = v = 0)
    k0 = min(max(0, int(rest_until_tick)), N)
    rest = sparse.csc_matrix((np.ones(k0), (np.arange(k0), ia + np.arange(k0))), shape=(k0, 3 * N))
    Aeq = sparse.vstack([sparse.hstack([Z, I - Sh, -T * I]), sparse.hstack([I - Sh, -T * I, Z]), rest])
    beq = np.zeros(2 * N + k0)
    ub = np.concatenate([np.full(N, angle_bound), np.full(N, rate_bound), np.full(N, accel_bound)])
    return _AxisQP(P=P, q=q, A_eq=Aeq, b_eq=beq, ub=ub)


def _solve_qp(qp: _AxisQP) -> tuple[np.ndarray, str]:
    """Solve a QP of the form of :class:`_AxisQP` (Clarabel, one thread): ``(z, status)``."""
    import clarabel
    from scipy import sparse

    n_eq, n = qp.A_eq.shape[0], qp.ub.size
    I3 = sparse.identity(n, format="csc")
    A = sparse.vstack([qp.A_eq, I3, -I3]).tocsc()
    b = np.concatenate([qp.b_eq, qp.ub, qp.ub])
    cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(2 * n)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_threads = 1
    solver = clarabel.DefaultSolver(qp.P, qp.q, A, b, cones, settings)
    sol = solver.solve()
    return np.asarray(sol.x), str(sol.status)


def solve_axis_qp(
    alpha: np.ndarray,
    beta: np.ndarray,
    gamma: np.ndarray,
    f_ref: np.ndarray,
    kappa: np.ndarray,
    delta: np.ndarray,
    rate_ref: np.ndarray,
    dt_s: float,
    angle_bound: float,
    rate_bound: float,
    accel_bound: float,
    accel_weight: float,
    *,
    rate_weight: float = 1.0,
    rest_until_tick: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """One axis over the whole record, per tick ``k``:

    minimise ``sum ((alpha x + beta a + gamma - f_ref)/0.17)^2 + rate_weight ((kappa v + delta -
    rate_ref)/3 deg/s)^2 + accel_weight a^2`` over the double integrator from rest at 0, within
    the bounds, and at rest at home (``x = v = a = 0``) on the ticks ``k < rest_until_tick``.
    Returns ``(x, v, a, status)``.
    """
    N = f_ref.size
    qp = _axis_qp(
        alpha, beta, gamma, f_ref, kappa, delta, rate_ref, dt_s, angle_bound, rate_bound, accel_bound, accel_weight,
        rate_weight=rate_weight, rest_until_tick=rest_until_tick,
    )
    z, status = _solve_qp(qp)
    return z[:N], z[N : 2 * N], z[2 * N : 3 * N], status


def _geomean_score(ref_f, ref_w, cab_f, cab_w) -> float:
    e = metrics.normalised_rms_error(ref_f, ref_w, cab_f, cab_w)
    return float(math.exp(np.mean([math.log(max(e[a], metrics.GEOMEAN_FLOOR)) for a in SCORED_AXES])))


def _yaw_derivatives(yaw_rad, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A yaw history (n,) and its rate and acceleration, differenced from rest."""
    yaw = np.asarray(yaw_rad, dtype=float)
    dyaw = np.diff(np.concatenate([[0.0], yaw])) / dt_s
    ddyaw = np.diff(np.concatenate([[0.0], dyaw])) / dt_s
    return yaw, dyaw, ddyaw


def _pose(yaw3, x, v, a):
    """The cab's (n, 3) angles, rates and accelerations (yaw, pitch, roll) from the yaw history
    ``yaw3`` (:func:`_yaw_derivatives`) and the pitch and roll iterates (dicts by axis name)."""
    yaw, dyaw, ddyaw = yaw3
    ang = np.column_stack([yaw, x["pitch"], x["roll"]])
    rat = np.column_stack([dyaw, v["pitch"], v["roll"]])
    acc = np.column_stack([ddyaw, a["pitch"], a["roll"]])
    return ang, rat, acc


def _linearised_axis(axis: str, yaw3, x, v, a, ref_f_mps2, ref_omega_radps, l: float) -> tuple[np.ndarray, ...]:
    """The cue pair of ``axis`` ("pitch": f_x, q; "roll": f_y, p) linearised about the iterate
    (dicts by axis name): ``(alpha, beta, gamma, f_ref, kappa, delta, rate_ref)`` of
    :func:`solve_axis_qp`, relinearising ``g sin(x)``, the cross-axis factors and the centripetal
    terms (in ``gamma``, ``delta``: the exact cues less their linear part)."""
    g = G_MPS2
    n = ref_f_mps2.shape[0]
    f, w = _cues(*_pose(yaw3, x, v, a), l)
    xh, vh, ah = x[axis], v[axis], a[axis]
    if axis == "pitch":
        c_other = np.cos(x["roll"])
        alpha = g * np.cos(xh)  # d f_x / d pitch (gravity term)
        beta = -l * c_other  # d f_x / d pitch''
        kappa = c_other  # d q / d pitch'
        f_now, w_now = f[:, 0], w[:, 1]
        f_ref, rate_ref = ref_f_mps2[:, 0], ref_omega_radps[:, 1]
    else:
        alpha = -g * np.cos(x["pitch"]) * np.cos(xh)  # d f_y / d roll
        beta = np.full(n, l)  # d f_y / d roll''
        kappa = np.ones(n)  # d p / d roll'
        f_now, w_now = f[:, 1], w[:, 0]
        f_ref, rate_ref = ref_f_mps2[:, 1], ref_omega_radps[:, 0]
    gamma = f_now - alpha * xh - beta * ah
    delta = w_now - kappa * vh
    return alpha, beta, gamma, f_ref, kappa, delta, rate_ref


#: the Gauss-Newton order of the axes: (index in (yaw, pitch, roll), name)
_GN_AXES = ((1, "pitch"), (2, "roll"))


def optimum_from_reference(
    params: CueingParams,
    t_s: np.ndarray,
    ref_f_mps2: np.ndarray,
    ref_omega_radps: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    angle_bound_fraction: float = 1.0,
    passes: int = 3,
    regularisation: float = 1e-6,
    rate_weight: float = 1.0,
    rest_until_tick: int = 0,
) -> OptimumSolution:
    """The optimum for references given per tick (arrays (n, 3)) and a yaw history (n,).

    ``rate_weight`` multiplies the rate terms of the cost (1: the metric's natural quadratic
    form); ``rest_until_tick`` holds pitch and roll at rest at home on the ticks before it (see
    :func:`causal_bound`)."""
    T, l = params.dt_s, params.head_offset_m
    n = t_s.size
    yaw3 = _yaw_derivatives(yaw_rad, T)
    x = {"pitch": np.zeros(n), "roll": np.zeros(n)}
    v = {"pitch": np.zeros(n), "roll": np.zeros(n)}
    a = {"pitch": np.zeros(n), "roll": np.zeros(n)}
    status = ["", ""]
    history = []
    aw = regularisation * (l / FORCE_UNIT_MPS2) ** 2

    for _ in range(passes):
        for i, axis in _GN_AXES:
            lin = _linearised_axis(axis, yaw3, x, v, a, ref_f_mps2, ref_omega_radps, l)
            xs, vs, as_, st = solve_axis_qp(
                *lin, T,
                angle_bound_fraction * params.angle_bounds_rad[i], params.rate_bounds_radps[i],
                params.accel_bounds_radps2[i], aw, rate_weight=rate_weight, rest_until_tick=rest_until_tick,
            )
            x[axis], v[axis], a[axis] = xs, vs, as_
            status[i - 1] = st
        f, w = _cues(*_pose(yaw3, x, v, a), l)
        history.append(_geomean_score(ref_f_mps2, ref_omega_radps, f, w))
    ang, rat, acc = _pose(yaw3, x, v, a)
    f, w = _cues(ang, rat, acc, l)
    return OptimumSolution(
        t_s=t_s, angles_rad=ang, rates_radps=rat, accels_radps2=acc, cab_f_mps2=f, cab_omega_radps=w,
        ref_f_mps2=ref_f_mps2, ref_omega_radps=ref_omega_radps, status=(status[0], status[1]),
        passes=passes, cost_history=tuple(history),
    )


def _reference(params: CueingParams, samples: Sequence[MotionSample]):
    """``(t_s, ref_f_mps2, ref_omega_radps, yaw_rad)``: the reference at the ticks (as the pipeline
    resamples it) and the yaw of the classical washout's run of the same samples."""
    _, frames = simulate(params.replace(algorithm="classical"), samples)
    cols = metrics.columns_from_frames(frames)
    rf = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
    rw = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
    return cols["t"], rf, rw, cols["yaw"]


def optimum(params: CueingParams, samples: Sequence[MotionSample], **kw) -> OptimumSolution:
    """The optimum for a flight: the reference at the ticks (as the pipeline resamples it) and
    the yaw from the classical washout's run of the same samples."""
    return optimum_from_reference(params, *_reference(params, samples), **kw)


def cue_cost(ref_f_mps2, ref_omega_radps, cab_f_mps2, cab_omega_radps, rate_weight: float = 1.0) -> float:
    """The optimum's objective without its regularisation: the sum over ticks of
    ``((f - f_ref)/0.17)^2 + rate_weight ((rate - rate_ref)/3 deg/s)^2`` over (f_x, q) and
    (f_y, p), for cues given per tick (arrays (n, 3))."""
    ef = (np.asarray(cab_f_mps2)[:, :2] - np.asarray(ref_f_mps2)[:, :2]) / FORCE_UNIT_MPS2
    ew = (np.asarray(cab_omega_radps)[:, :2] - np.asarray(ref_omega_radps)[:, :2]) / RATE_UNIT_RADPS
    return float(np.sum(ef**2) + rate_weight * np.sum(ew**2))


# --- the causal bound: the optimum a non-anticipating controller cannot beat ------------------------

#: the rate weights the causal bound traces the (force, rate) trade with: a log grid, 0.01 to 100
RATE_WEIGHTS: tuple[float, ...] = tuple(10.0 ** (k / 3) for k in range(-6, 7))


def onset_tick(ref_f_mps2, ref_omega_radps, rel_tol: float = 1e-9) -> int:
    """The first tick at which the reference (arrays (n, 3)) departs from its first value: any
    channel by more than ``rel_tol * max(1, |first value|)`` (SI units). ``n`` when it never
    does; 0 when the first value is not level trim (specific force ``(0, 0, -g)``, no rotation):
    the cab need not rest then."""
    ref = np.hstack([np.asarray(ref_f_mps2, dtype=float), np.asarray(ref_omega_radps, dtype=float)])
    first = ref[0]
    trim = np.array([0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0])
    tol = rel_tol * np.maximum(1.0, np.abs(first))
    if np.any(np.abs(first - trim) > tol):
        return 0
    moved = np.any(np.abs(ref - first) > tol, axis=1)
    return int(np.argmax(moved)) if moved.any() else int(ref.shape[0])


@dataclass(frozen=True)
class CausalBound:
    """The causal bound of a record: ``onset_tick`` (:func:`onset_tick`), and per rate weight
    (``rate_weights``) the optimum at rest before the onset (``solutions``) and its normalised RMS
    errors per cue axis (``errors``)."""

    onset_tick: int
    rate_weights: tuple[float, ...]
    solutions: tuple[OptimumSolution, ...]
    errors: tuple[dict[str, float], ...]

    def pair_errors(self, axes: Sequence[str]) -> dict[str, float]:
        """The errors at the rate weight whose geometric mean over ``axes`` (a cue pair, e.g.
        ``("fx", "q")``) is least."""
        return min(self.errors, key=lambda e: geomean(e[a] for a in axes))

    def pair_score(self, axes: Sequence[str]) -> float:
        """The bound on the geometric mean of ``axes``' threshold-normalised RMS errors."""
        e = self.pair_errors(axes)
        return geomean(e[a] for a in axes)


def causal_bound_from_reference(
    params: CueingParams,
    t_s: np.ndarray,
    ref_f_mps2: np.ndarray,
    ref_omega_radps: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    rate_weights: Sequence[float] = RATE_WEIGHTS,
    rel_tol: float = 1e-9,
    **kw,
) -> CausalBound:
    """:func:`causal_bound` for references given per tick (arrays (n, 3)) and a yaw history (n,);
    ``kw`` go to :func:`optimum_from_reference` (``passes``, ``angle_bound_fraction``, ...)."""
    k0 = onset_tick(ref_f_mps2, ref_omega_radps, rel_tol)
    sols = tuple(
        optimum_from_reference(params, t_s, ref_f_mps2, ref_omega_radps, yaw_rad, rate_weight=float(w), rest_until_tick=k0, **kw)
        for w in rate_weights
    )
    errs = tuple(metrics.normalised_rms_error(s.ref_f_mps2, s.ref_omega_radps, s.cab_f_mps2, s.cab_omega_radps) for s in sols)
    return CausalBound(onset_tick=k0, rate_weights=tuple(float(w) for w in rate_weights), solutions=sols, errors=errs)


def causal_bound(params: CueingParams, samples: Sequence[MotionSample], **kw) -> CausalBound:
    """A lower bound on the error of any causal controller of a flight, and of any controller
    with a latency budget scored against the undelayed aircraft, on the optimum's model.

    A controller is causal (non-anticipating) when its cab at a tick depends on the reference up
    to that tick only. A latency budget ``S`` does not change that: the cab shown at wall time
    ``t`` was computed at ``t - S`` handed the ``S`` of samples since, which are exactly the
    samples up to ``t``. Every controller here rests at home while the input holds level trim, so
    a causal one rests on every tick before the reference first departs from its first value
    (:func:`onset_tick`). The bound is the full-preview optimum with that rest added
    (``rest_until_tick``): no causal or budgeted controller can do better on the same model and
    bounds.

    It is a relaxation, so optimistic (the safe side for a bound): after the onset it knows the
    whole future, while a causal controller cannot tell a step from a pulse until the pulse ends.
    For a step or a pulse from trim it is the most any controller can hope for; for a record with
    no quiet start (random flight from its first tick) the onset is tick 0 and the bound is the
    plain full-preview optimum: loose there.

    A case's score is the geometric mean of its cue pair's errors, and the QP minimises their sum
    of squares; the least geometric mean lies on the trade between the two, which the bound traces
    by weighting the rate terms (``rate_weights``, a log grid from 0.01 to 100 including 1) and
    :meth:`CausalBound.pair_score` takes the least found per pair. The geometric mean has no
    floor set by physics: a cab that gives up one cue of the pair (the rate cue for the force
    cue, or the other way) drives it toward the metric's floor, so on most cases the least lies
    at an end of the grid and a wider grid lowers it further; the errors at weight 1 (the sum of
    squares the QP minimises) are in :attr:`CausalBound.errors` too. The reference and the yaw
    are :func:`optimum`'s.
    """
    return causal_bound_from_reference(params, *_reference(params, samples), **kw)


# --- comparison: every algorithm next to the limit ------------------------------------------------


def _errors_of_frames(frames) -> dict[str, float]:
    cols = metrics.columns_from_frames(frames)
    st = lambda names: np.column_stack([cols[c] for c in names])  # noqa: E731
    return metrics.normalised_rms_error(st(metrics.REF_F_COLUMNS), st(metrics.REF_OMEGA_COLUMNS), st(metrics.CAB_F_COLUMNS), st(metrics.CAB_OMEGA_COLUMNS))


def _bounds_held(params: CueingParams, frames) -> bool:
    # the commanded pose (the limiter's promise; the realised one is the drives', within the motor limits)
    ang = np.array([fr.cab_cmd_rad for fr in frames])
    rat = np.array([fr.cab_cmd_rate_radps for fr in frames])
    acc = np.array([fr.cab_cmd_accel_radps2 for fr in frames])
    tol = 1e-9
    return bool(
        np.all(np.abs(ang) <= np.array(params.angle_bounds_rad) + tol)
        and np.all(np.abs(rat) <= np.array(params.rate_bounds_radps) + tol)
        and np.all(np.abs(acc) <= np.array(params.accel_bounds_radps2) + 1e-6)
    )


def geomean(values) -> float:
    vals = [max(float(v), metrics.GEOMEAN_FLOOR) for v in values]
    return float(math.exp(sum(math.log(v) for v in vals) / len(vals)))


def compare_to_limit(
    samples_by_manoeuvre: Mapping[str, Sequence[MotionSample]],
    params_by_name: Mapping[str, CueingParams],
    *,
    optimum_params: CueingParams | None = None,
    axes: Sequence[str] = SCORED_AXES,
    angle_bound_fraction: float = 1.0,
    excited_only: bool = True,
) -> list[dict]:
    """Each algorithm and the optimum on each manoeuvre: threshold-normalised RMS error per axis,
    their geometric mean, and the ratio to the optimum's ("distance to the physical limit").

    ``params_by_name``: algorithm label -> parameters (e.g. ``{"classical": p.replace(algorithm=
    "classical"), "mpc": p.replace(algorithm="mpc")}``); the optimum uses ``optimum_params`` (default:
    the first entry's platform). Returns one row per (manoeuvre, algorithm) and, last, one
    ``manoeuvre="all"`` row per algorithm with the geometric mean over axes and manoeuvres. Keys:
    ``manoeuvre, algorithm, <axis> for axis in axes, geomean, x_limit, bounds_held, scored``.

    ``excited_only``: score a cue pair of a manoeuvre (longitudinal ``fx, q``; lateral ``fy, p``)
    only when the aircraft's reference exceeds a perception threshold on one of its two axes
    somewhere in the record (a lateral pair of a straight pull-up is left out: every algorithm's
    error there is ~0 and would only pull all ratios toward 1). Unscored axes show in the rows but
    not in the geometric means; ``scored`` lists the axes that count.
    """
    if not params_by_name:
        raise ValueError("need at least one algorithm")
    opt_params = optimum_params or next(iter(params_by_name.values()))
    rows: list[dict] = []
    per_alg: dict[str, list[float]] = {name: [] for name in [*params_by_name, "optimum"]}
    for man, samples in samples_by_manoeuvre.items():
        results: dict[str, tuple[dict, bool]] = {}
        for name, p in params_by_name.items():
            _, frames = simulate(p, samples)
            results[name] = (_errors_of_frames(frames), _bounds_held(p, frames))
        opt = optimum(opt_params, samples, angle_bound_fraction=angle_bound_fraction)
        e_opt = metrics.normalised_rms_error(opt.ref_f_mps2, opt.ref_omega_radps, opt.cab_f_mps2, opt.cab_omega_radps)
        results["optimum"] = (e_opt, True)
        scored = tuple(a for a in axes if not excited_only or _pair_excited(a, opt.ref_f_mps2, opt.ref_omega_radps))
        if not scored:
            continue
        g_opt = geomean(e_opt[a] for a in scored)
        for name, (e, held) in results.items():
            g = geomean(e[a] for a in scored)
            per_alg[name].extend(e[a] for a in scored)
            rows.append({"manoeuvre": man, "algorithm": name, **{a: e[a] for a in axes}, "geomean": g, "x_limit": g / g_opt, "bounds_held": held, "scored": scored})
    g_opt_all = geomean(per_alg["optimum"])
    for name, vals in per_alg.items():
        g = geomean(vals)
        held = all(r["bounds_held"] for r in rows if r["algorithm"] == name)
        rows.append({"manoeuvre": "all", "algorithm": name, **{a: float("nan") for a in axes}, "geomean": g, "x_limit": g / g_opt_all, "bounds_held": held, "scored": ()})
    return rows


#: cue pairs: an axis counts when its pair is excited
_PAIRS = {"fx": ("fx", "q"), "q": ("fx", "q"), "fy": ("fy", "p"), "p": ("fy", "p")}
_COL = {"fx": (0, 0), "fy": (0, 1), "p": (1, 0), "q": (1, 1), "r": (1, 2)}


def _pair_excited(axis: str, ref_f, ref_w) -> bool:
    for a in _PAIRS.get(axis, (axis,)):
        kind, i = _COL[a]
        sig = ref_f[:, i] if kind == 0 else ref_w[:, i]
        if np.max(np.abs(sig)) > metrics.PERCEPTION_THRESHOLDS[a]:
            return True
    return False


def limit_table_markdown(rows: Sequence[dict], axes: Sequence[str] = SCORED_AXES) -> str:
    """The rows of :func:`compare_to_limit` as a markdown table (unscored axes in parentheses)."""
    lines = md.header(["manoeuvre", "algorithm", *axes, "geomean", "x limit", "bounds held"])
    for r in rows:
        vals = ["" if math.isnan(r[a]) else (f"{r[a]:.2f}" if a in r.get("scored", axes) else f"({r[a]:.2f})") for a in axes]
        lines.append(md.row([r["manoeuvre"], r["algorithm"], *vals, f"{r['geomean']:.3f}", f"{r['x_limit']:.2f}", "yes" if r["bounds_held"] else "NO"]))
    return "\n".join(lines)


# --- a manoeuvre suite ---------------------------------------------------------------------------


def _edge(t: np.ndarray, t0: float, t1: float, edge_s: float) -> np.ndarray:
    """1 between t0 and t1 with raised-cosine edges of ``edge_s``, 0 outside."""
    up = np.clip((t - t0) / edge_s, 0.0, 1.0)
    down = np.clip((t1 - t) / edge_s, 0.0, 1.0)
    return 0.25 * (1 - np.cos(np.pi * up)) * (1 - np.cos(np.pi * down))


def _lowpassed_noise(rng, n: int, dt_s: float, tau_s: float) -> np.ndarray:
    """Unit-variance first-order Gauss-Markov noise with correlation time ``tau_s``."""
    a = math.exp(-dt_s / tau_s)
    w = rng.normal(size=n) * math.sqrt(1 - a * a)
    out = np.empty(n)
    x = rng.normal()
    for k in range(n):
        x = a * x + w[k]
        out[k] = x
    return out


def _to_samples(t, fx, fy, fz, p, q, r) -> list[MotionSample]:
    return [MotionSample(float(t[k]), (float(fx[k]), float(fy[k]), float(fz[k])), (float(p[k]), float(q[k]), float(r[k]))) for k in range(t.size)]


def manoeuvre_suite(rate_hz: float = 30.0, seed: int = 3, duration_scale: float = 1.0) -> dict[str, list[MotionSample]]:
    """Synthetic manoeuvres (FRD, specific force at the pilot, level flight reads ``(0, 0, -g)``),
    smooth onsets (raised-cosine edges), each exercising the longitudinal pair (f_x, q) and the
    lateral pair (f_y, p):

    - ``steps``: a take-off-like surge of +2.5 m/s^2 held 10 s, later a braking step of -3 m/s^2
      held 6 s; a sway step of 1.5 m/s^2 held 8 s in between (a ground turn).
    - ``pulses``: throttle and sway pulses of 0.5 s, 1 s and 2 s, both signs, 1.5-3 m/s^2.
    - ``turns``: roll into a bank at 0.35 rad/s for 1 s, a sustained skidding turn (f_y 1.2 m/s^2,
      yaw rate 0.15 rad/s) for 10 s with a slight climb (q 0.03 rad/s), roll out; then the other way.
    - ``random``: random flight: Gauss-Markov surge and sway (1 m/s^2, 1.5 s correlation), body
      rates (0.05 rad/s, 0.8 s) and light turbulence (0.2 m/s^2, 0.1 s).
    ``duration_scale`` shortens every record (for tests).
    """
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    out: dict[str, list[MotionSample]] = {}
    sc = duration_scale

    def base(T):
        t = np.arange(0.0, T * sc, dt)
        z = np.zeros_like(t)
        return t, z.copy(), z.copy(), np.full_like(t, -G_MPS2), z.copy(), z.copy(), z.copy()

    t, fx, fy, fz, p, q, r = base(40.0)
    fx += 2.5 * _edge(t, 1.0 * sc, 11.0 * sc, 0.3)
    fy += 1.5 * _edge(t, 14.0 * sc, 22.0 * sc, 0.4)
    p += 0.1 * (_edge(t, 14.0 * sc, 14.6 * sc, 0.2) - _edge(t, 21.6 * sc, 22.2 * sc, 0.2))
    r += 0.2 * _edge(t, 14.0 * sc, 22.0 * sc, 0.4)
    fx -= 3.0 * _edge(t, 26.0 * sc, 32.0 * sc, 0.3)
    q -= 0.05 * (_edge(t, 26.0 * sc, 26.5 * sc, 0.15) - _edge(t, 32.0 * sc, 32.5 * sc, 0.15))
    out["steps"] = _to_samples(t, fx, fy, fz, p, q, r)

    t, fx, fy, fz, p, q, r = base(30.0)
    for t0, dur, amp in ((1.0, 0.5, 3.0), (4.0, 1.0, -2.0), (8.0, 2.0, 1.5), (14.0, 1.0, 2.5)):
        fx += amp * _edge(t, t0 * sc, (t0 + dur) * sc, 0.15)
        q += 0.02 * np.sign(amp) * _edge(t, t0 * sc, (t0 + dur) * sc, 0.15)
    for t0, dur, amp in ((18.0, 0.5, -2.0), (21.0, 1.0, 1.8), (25.0, 2.0, -1.5)):
        fy += amp * _edge(t, t0 * sc, (t0 + dur) * sc, 0.15)
        p += 0.05 * np.sign(amp) * _edge(t, t0 * sc, (t0 + 0.4) * sc, 0.1)
    out["pulses"] = _to_samples(t, fx, fy, fz, p, q, r)

    t, fx, fy, fz, p, q, r = base(34.0)
    for t0, sgn in ((1.0, 1.0), (18.0, -1.0)):
        p += sgn * 0.35 * (_edge(t, t0 * sc, (t0 + 1.0) * sc, 0.25) - _edge(t, (t0 + 11.0) * sc, (t0 + 12.0) * sc, 0.25))
        turn = _edge(t, (t0 + 0.5) * sc, (t0 + 11.5) * sc, 0.8)
        fy += sgn * 1.2 * turn
        r += sgn * 0.15 * turn
        q += 0.03 * turn
        fx -= 0.4 * turn
        fz -= 1.2 * turn
    out["turns"] = _to_samples(t, fx, fy, fz, p, q, r)

    t, fx, fy, fz, p, q, r = base(60.0)
    n = t.size
    fx += 1.0 * _lowpassed_noise(rng, n, dt, 1.5) + 0.2 * _lowpassed_noise(rng, n, dt, 0.1)
    fy += 1.0 * _lowpassed_noise(rng, n, dt, 1.5) + 0.2 * _lowpassed_noise(rng, n, dt, 0.1)
    fz += 0.3 * _lowpassed_noise(rng, n, dt, 0.3)
    p += 0.05 * _lowpassed_noise(rng, n, dt, 0.8)
    q += 0.05 * _lowpassed_noise(rng, n, dt, 0.8)
    r += 0.03 * _lowpassed_noise(rng, n, dt, 1.5)
    # start from level flight at rest (the first second fades the noise in)
    ramp = np.clip(t / 1.0, 0.0, 1.0)
    fx *= ramp
    fy *= ramp
    p *= ramp
    q *= ramp
    r *= ramp
    out["random"] = _to_samples(t, fx, fy, fz, p, q, r)
    return out


# --- the value of preview (offline) --------------------------------------------------------------


def mpc_preview_run(params: CueingParams, samples: Sequence[MotionSample], preview_s: float) -> dict[str, float]:
    """The MPC with a known future of ``preview_s`` seconds (offline: a log replay or a scripted
    flight can run ahead), its normalised RMS errors per cue axis.

    The same :func:`cueing.mpc.mpc_step` and platform limiter as the pipeline, on the pipeline's
    resampled reference, with yaw as the classical washout moves it; the MPC is handed the next
    ``preview_s`` of the reference each tick (0 = none: the stated prediction alone). The AWF is
    not needed (the MPC keeps inside the software bound). Used to measure how much of the distance
    to the full-preview optimum is causality."""
    from .. import mpc as mpc_mod
    from ..limits import limit_axis
    from ..resample import MotionRow

    _, frames = simulate(params.replace(algorithm="classical"), samples)
    cols = metrics.columns_from_frames(frames)
    rf = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
    rw = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
    yaw = np.array([f.cab_rad[0] for f in frames])
    dyaw = np.array([f.cab_rate_radps[0] for f in frames])
    ddyaw = np.array([f.cab_accel_radps2[0] for f in frames])
    n = rf.shape[0]
    T, l = params.dt_s, params.head_offset_m
    L = max(1, int(round(preview_s / T)) + 1)
    p = params.replace(algorithm="mpc")
    lp = params.tilt_lowpass_radps
    st = None
    x = [0.0, 0.0]
    v = [0.0, 0.0]
    lpf = [rf[0, 0], rf[0, 1]]
    cab_f = np.empty((n, 3))
    cab_w = np.empty((n, 3))
    for k in range(n):
        ref = MotionRow(cols["t"][k], rf[k, 0], rf[k, 1], rf[k, 2], rw[k, 0], rw[k, 1], rw[k, 2])
        a_lp = T * lp / (1 + T * lp)
        lpf = [lpf[0] + a_lp * (rf[k, 0] - lpf[0]), lpf[1] + a_lp * (rf[k, 1] - lpf[1])]
        pv = None if preview_s <= 0 else (rf[k : k + L, 0], rf[k : k + L, 1], rw[k : k + L, 0], rw[k : k + L, 1])
        angles = (yaw[k - 1] if k else 0.0, x[0], x[1])
        rates = (dyaw[k - 1] if k else 0.0, v[0], v[1])
        st, (tp, tr), _ = mpc_mod.mpc_step(p, st, ref, angles, rates, (0.0, 0.0), (0.0, 0.0), tuple(lpf), preview=pv)
        acc = [0.0, 0.0]
        for i, (tgt, B, V, A) in enumerate(
            ((tp, p.pitch_bound_rad, p.pitch_rate_bound_radps, p.pitch_accel_bound_radps2), (tr, p.roll_bound_rad, p.roll_rate_bound_radps, p.roll_accel_bound_radps2))
        ):
            x[i], v[i], acc[i], _ = limit_axis(tgt, x[i], v[i], B, V, A, T)
        f, w = head_cues((yaw[k], x[0], x[1]), (dyaw[k], v[0], v[1]), (ddyaw[k], acc[0], acc[1]), l)
        cab_f[k], cab_w[k] = f, w
    return metrics.normalised_rms_error(rf, rw, cab_f, cab_w)
