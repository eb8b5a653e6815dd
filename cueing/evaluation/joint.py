"""The joint causal bound: one causal controller over a family of flights it cannot tell apart.

Offline only. :func:`joint_causal_bound` is the full-preview optimum of
:mod:`cueing.evaluation.optimum` taken over several flights at once (a step and pulses that share
their onset: :func:`cueing.evaluation.scenarios.onset_family`), with one cab on every tick their
references share and each flight at rest before its onset: the best one causal controller can do
on that family, on the optimum's model and bounds. It is far tighter than the per-flight
:func:`cueing.evaluation.optimum.causal_bound`, which knows each flight's future from its onset.
:func:`joint_bound_least_geomean` weights it for the least geometric mean of the flights' errors
over given scales (e.g. their ratios to the classical washout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from . import metrics
from ..params import CueingParams
from ..thresholds import FORCE_UNIT_MPS2
from ..types import MotionSample
from .optimum import (
    _GN_AXES,
    OptimumSolution,
    _AxisQP,
    _axis_qp,
    _cues,
    _geomean_score,
    _linearised_axis,
    _pose,
    _reference,
    _solve_qp,
    _yaw_derivatives,
    cue_cost,
    onset_tick,
)



def shared_ticks(ref_f_a, ref_omega_a, ref_f_b, ref_omega_b, rel_tol: float = 1e-9) -> int:
    """How many leading ticks two references (arrays (n, 3) each) are equal on: the first tick at
    which any channel differs by more than ``rel_tol * max(1, |value|)`` (SI units), or the
    shorter record's length when they never do."""
    a = np.hstack([np.asarray(ref_f_a, dtype=float), np.asarray(ref_omega_a, dtype=float)])
    b = np.hstack([np.asarray(ref_f_b, dtype=float), np.asarray(ref_omega_b, dtype=float)])
    n = min(a.shape[0], b.shape[0])
    a, b = a[:n], b[:n]
    differ = np.any(np.abs(a - b) > rel_tol * np.maximum(1.0, np.maximum(np.abs(a), np.abs(b))), axis=1)
    return int(np.argmax(differ)) if differ.any() else n


def causal_ties(shared: np.ndarray, onset_ticks: Sequence[int]) -> tuple[tuple[int, int, int, int], ...]:
    """The equalities that make one causal cab of several flights, as ``(j, i, k0, k1)``: flight
    ``j``'s cab equals flight ``i``'s (``i < j``) on the ticks ``k0 <= k < k1``.

    ``shared[i, j]``: the ticks the references of flights ``i`` and ``j`` share
    (:func:`shared_ticks`). Each flight is tied to the earlier flight it shares the most ticks
    with, from its onset (before it, both rest) to where they part; sharing a prefix is
    transitive, so every pair's cabs are then equal on all the ticks the pair shares, and no
    equality is implied by the others (each ties a tick of ``j`` once)."""
    ties = []
    for j in range(1, len(onset_ticks)):
        i = max(range(j), key=lambda i: (shared[i, j], -i))
        k0, k1 = int(onset_ticks[j]), int(shared[i, j])
        if k1 > k0:
            ties.append((j, i, k0, k1))
    return tuple(ties)


@dataclass(frozen=True)
class JointBound:
    """The joint causal bound of a family of flights, per flight (in ``names``' order): its
    ``weights``, ``onset_ticks``, the optimum's cab (``solutions``), its normalised RMS errors
    per cue axis (``errors``, as :func:`cueing.evaluation.metrics.normalised_rms_error`) and its
    cue cost (``costs``, :func:`cueing.evaluation.optimum.cue_cost` at the rate weight);
    ``shared[i][j]``: the ticks flights ``i`` and ``j`` share."""

    names: tuple[str, ...]
    weights: tuple[float, ...]
    onset_ticks: tuple[int, ...]
    shared: tuple[tuple[int, ...], ...]
    solutions: tuple[OptimumSolution, ...]
    errors: tuple[dict[str, float], ...]
    costs: tuple[float, ...]

    @property
    def total_cost(self) -> float:
        """The weighted sum of the flights' cue costs: the objective the bound minimises."""
        return float(sum(w * c for w, c in zip(self.weights, self.costs)))

    def flight_errors(self, name: str) -> dict[str, float]:
        return self.errors[self.names.index(name)]


def _stack_qps(qps: Sequence[_AxisQP], weights: Sequence[float], ties) -> tuple[_AxisQP, list[int]]:
    """One QP of several flights' (variables stacked, cost block diagonal and weighted) with the
    ties of :func:`causal_ties` on their accelerations; returns it and each flight's offset."""
    from scipy import sparse

    offsets = np.cumsum([0] + [qp.ub.size for qp in qps]).tolist()
    n = offsets[-1]
    rows, cols, vals = [], [], []
    r = 0
    for j, i, k0, k1 in ties:
        ks = np.arange(k0, k1)
        a_j = offsets[j] + 2 * (qps[j].ub.size // 3) + ks
        a_i = offsets[i] + 2 * (qps[i].ub.size // 3) + ks
        rr = r + np.arange(ks.size)
        rows += [rr, rr]
        cols += [a_j, a_i]
        vals += [np.ones(ks.size), -np.ones(ks.size)]
        r += ks.size
    tie = sparse.csc_matrix(
        (np.concatenate(vals) if vals else np.zeros(0), (np.concatenate(rows) if rows else np.zeros(0, int), np.concatenate(cols) if cols else np.zeros(0, int))),
        shape=(r, n),
    )
    qp = _AxisQP(
        P=sparse.block_diag([w * qp.P for w, qp in zip(weights, qps)], format="csc"),
        q=np.concatenate([w * qp.q for w, qp in zip(weights, qps)]),
        A_eq=sparse.vstack([sparse.block_diag([qp.A_eq for qp in qps], format="csc"), tie]).tocsc(),
        b_eq=np.concatenate([qp.b_eq for qp in qps] + [np.zeros(r)]),
        ub=np.concatenate([qp.ub for qp in qps]),
    )
    return qp, offsets


def joint_causal_bound_from_reference(
    params: CueingParams,
    references: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    *,
    names: Sequence[str] | None = None,
    weights: Sequence[float] | None = None,
    angle_bound_fraction: float = 1.0,
    passes: int = 3,
    regularisation: float = 1e-6,
    rate_weight: float = 1.0,
    rel_tol: float = 1e-9,
) -> JointBound:
    """:func:`joint_causal_bound` for references given per flight as ``(t_s, ref_f_mps2,
    ref_omega_radps, yaw_rad)`` (arrays (n,), (n, 3), (n, 3), (n,)); the other arguments as
    :func:`cueing.evaluation.optimum.optimum_from_reference`'s."""
    m = len(references)
    if m == 0:
        raise ValueError("need at least one flight")
    names = tuple(names) if names is not None else tuple(str(k) for k in range(m))
    weights = tuple(float(w) for w in weights) if weights is not None else (1.0,) * m
    if len(names) != m or len(weights) != m or any(not w > 0 for w in weights):
        raise ValueError("need one name and one positive weight per flight")
    T, l = params.dt_s, params.head_offset_m
    onsets = tuple(onset_tick(rf, rw, rel_tol) for _, rf, rw, _ in references)
    shared = np.array([[shared_ticks(references[i][1], references[i][2], references[j][1], references[j][2], rel_tol) for j in range(m)] for i in range(m)])
    ties = causal_ties(shared, onsets)
    yaw3 = [_yaw_derivatives(yaw, T) for _, _, _, yaw in references]
    x = [{"pitch": np.zeros(t.size), "roll": np.zeros(t.size)} for t, *_ in references]
    v = [{k: z.copy() for k, z in xm.items()} for xm in x]
    a = [{k: z.copy() for k, z in xm.items()} for xm in x]
    status = [["", ""] for _ in range(m)]
    history: list[list[float]] = [[] for _ in range(m)]
    aw = regularisation * (l / FORCE_UNIT_MPS2) ** 2
    for _ in range(passes):
        for i, axis in _GN_AXES:
            qps = [
                _axis_qp(
                    *_linearised_axis(axis, yaw3[f], x[f], v[f], a[f], rf, rw, l), T,
                    angle_bound_fraction * params.angle_bounds_rad[i], params.rate_bounds_radps[i],
                    params.accel_bounds_radps2[i], aw, rate_weight=rate_weight, rest_until_tick=onsets[f],
                )
                for f, (_, rf, rw, _) in enumerate(references)
            ]
            qp, offsets = _stack_qps(qps, weights, ties)
            z, st = _solve_qp(qp)
            for f in range(m):
                zf = z[offsets[f] : offsets[f + 1]]
                N = zf.size // 3
                x[f][axis], v[f][axis], a[f][axis] = zf[:N], zf[N : 2 * N], zf[2 * N :]
                status[f][i - 1] = st
        for f, (_, rf, rw, _) in enumerate(references):
            cf, cw = _cues(*_pose(yaw3[f], x[f], v[f], a[f]), l)
            history[f].append(_geomean_score(rf, rw, cf, cw))
    sols = []
    for f, (t, rf, rw, _) in enumerate(references):
        ang, rat, acc = _pose(yaw3[f], x[f], v[f], a[f])
        cf, cw = _cues(ang, rat, acc, l)
        sols.append(OptimumSolution(
            t_s=t, angles_rad=ang, rates_radps=rat, accels_radps2=acc, cab_f_mps2=cf, cab_omega_radps=cw,
            ref_f_mps2=rf, ref_omega_radps=rw, status=(status[f][0], status[f][1]), passes=passes, cost_history=tuple(history[f]),
        ))
    return JointBound(
        names=names, weights=weights, onset_ticks=onsets, shared=tuple(tuple(int(d) for d in row) for row in shared),
        solutions=tuple(sols),
        errors=tuple(metrics.normalised_rms_error(s.ref_f_mps2, s.ref_omega_radps, s.cab_f_mps2, s.cab_omega_radps) for s in sols),
        costs=tuple(cue_cost(s.ref_f_mps2, s.ref_omega_radps, s.cab_f_mps2, s.cab_omega_radps, rate_weight) for s in sols),
    )


def joint_causal_bound(
    params: CueingParams, flights: Mapping[str, Sequence[MotionSample]], weights: Sequence[float] | None = None, **kw
) -> JointBound:
    """The least error one causal controller can reach over a family of flights it cannot tell
    apart at first (e.g. :func:`cueing.evaluation.scenarios.onset_family`: a step and pulses that
    share their onset), on the optimum's model and bounds.

    A causal controller's cab at a tick depends on the reference up to that tick only, so on
    every tick up to which two flights' references are equal (:func:`shared_ticks`) it shows
    the same cab on both. The bound is the full-preview optimum of all the flights at once (one
    QP per axis, the flights' variables stacked, the cost the ``weights``' sum of the flights'
    costs, default equal) with the cabs' accelerations equal on those ticks (hence their angles
    and rates, from the same rest; :func:`causal_ties`), and each flight at rest before its onset
    as in ``causal_bound``; the same Gauss-Newton passes, each flight relinearised about its own
    iterate. The flights' costs are :func:`cueing.evaluation.optimum.cue_cost` at ``rate_weight``
    (1: the metric's natural quadratic form).

    It is a relaxation still (the cab is tuned to this family only, and knows the future once
    the flights have parted), so optimistic, but far tighter than
    :func:`cueing.evaluation.optimum.causal_bound`, which knows each flight's future from its
    onset: at the onset of a surge a causal controller must move the same way whether it is a
    step or a pulse. A family of one flight gives ``causal_bound``'s optimum at rate weight 1.
    ``kw`` go to :func:`joint_causal_bound_from_reference` (``passes``, ``rate_weight``, ...); the
    references and yaws are :func:`cueing.evaluation.optimum.optimum`'s.
    """
    return joint_causal_bound_from_reference(params, [_reference(params, s) for s in flights.values()], names=tuple(flights), weights=weights, **kw)


def joint_bound_least_geomean(
    params: CueingParams,
    flights: Mapping[str, Sequence[MotionSample]],
    scales: Sequence[float],
    *,
    iterations: int = 6,
    **kw,
) -> JointBound:
    """The joint causal bound (:func:`joint_causal_bound`) weighted for the least geometric mean
    over the flights of ``r = sqrt(cost / n) / scale``: each flight's whole cue error (the root
    mean of its cue cost over its ``n`` ticks, in thresholds) over its ``scale`` (e.g. the
    classical washout's on that flight, to bound the ratios to it).

    The geometric mean's square is the least, over weights ``lam`` of product 1, of the mean of
    ``lam r^2`` (equal at ``lam ~ 1 / r^2``), and for fixed weights the joint bound is that mean's
    least over the family's causal cabs; so the least geometric mean is the joint bound at the
    weights it sets itself. Found by reweighting ``lam ~ 1 / r^2`` from equal ``lam`` (each pass a
    joint bound; a few passes settle it to well under 1 %), a stationary point of a non-convex
    problem. The returned bound's ``weights`` are those of its last pass."""
    names = tuple(flights)
    if len(scales) != len(names) or any(not s > 0 for s in scales):
        raise ValueError("need one positive scale per flight")
    refs = [_reference(params, s) for s in flights.values()]
    lam = np.ones(len(names))
    jb = None
    for _ in range(max(1, int(iterations))):
        w = lam / (np.array([t.size for t, *_ in refs]) * np.square(scales))
        jb = joint_causal_bound_from_reference(params, refs, names=names, weights=tuple(w), **kw)
        r = np.sqrt(np.array(jb.costs) / np.array([t.size for t, *_ in refs])) / np.array(scales)
        lam = 1.0 / np.maximum(r, 1e-12) ** 2
        lam /= math.exp(float(np.mean(np.log(lam))))
    return jb
