"""The MPC's condensed QP per tilt axis (:mod:`cueing.mpc`), built once per parameter set.

Model (docs/conventions.md, FRD), per axis, on the XYZ angle ``x`` (pitch or roll) as the limiter's discrete
double integrator with the angular acceleration ``a`` as input (:mod:`cueing.limits`)::

    v[k+1] = v[k] + T a[k]          x[k+1] = x[k] + T v[k+1]

The cues this produces at the head on the tick after ``a[k]`` (:func:`kinematics.head.head_cues`)::

    pitch:  f_x = g sin(x) - l a   (+ centripetal terms)        q = v (+ yaw coupling)
    roll:   f_y = -(g sin(x) - l a) (+ centripetal terms)       p = v (+ yaw coupling)

so both axes are the same problem, roll with ``f_y`` negated. The model is linearised about the
current pose: ``g sin(x)`` becomes ``g x`` plus an offset that makes it exact at the current angle,
and the centripetal and yaw-coupling terms are held at their current values (the offsets come from
``head_cues`` at the current pose and rates with zero acceleration, so the model is exact at
``a = 0`` on the first tick).

Cost over the horizon of ``N = mpc_horizon_s / dt_s`` ticks, per tick, in perception-threshold units
(0.17 m/s^2 of specific force, 3 deg/s of rate), averaged over the horizon::

    w_f ((f - f_ref) / 0.17)^2 + w_r ((v - rate_ref) / 3 deg/s)^2      the cue errors
    + w_x (x / x_max)^2                                                 washout toward home
    + w_a (l a / 0.17)^2 + w_j (l (a[k] - a[k-1]) / 0.17)^2             tangential effort and jolt

    + (mpc_terminal_s / T) (steady errors at the horizon's end)          optional cost-to-go

Reference prediction over the horizon (stated, not learned): the specific force decays from its
current value toward its low-passed (sustained) value with time constant ``mpc_prediction_decay_s``,
the rate toward zero with ``mpc_rate_prediction_decay_s`` (a large constant is "hold", the
default), plus an optional saturating trend (``mpc_trend_s``). A source that knows the future
(log replay, a scripted flight running ahead) may pass ``preview=`` instead (see
:func:`cueing.mpc.preview_from_rows`).

False-cue limit: tilting nose-up takes nose-up acceleration, felt as an opposite tangential cue
(``g - l s^2`` has a zero at ``s = +sqrt(g/l)``). While this tick's force error exceeds the
threshold, the moves of the first ``mpc_false_cue_s`` may oppose it by at most
``mpc_false_cue_mps2`` of tangential cue (simple bounds on those moves; dropped for the tick if
they cannot be met together with the platform bounds).

Constraints (hard): ``|a| <= A``; at the end of every move block ``|v| <= V`` and
``|x| <= x_max = mpc_bound_margin * software_bound_fraction * B`` (inside the AWF's software bound,
so the AWF never holds an MPC command); stoppability at the end of the horizon in the linear
(conservative) form ``|x_N + (V / 2A + T) v_N| <= x_max``, which implies that braking at ``A`` from
the last state stops inside ``x_max``.

Move blocking: the accelerations are constant over ``mpc_moves`` blocks whose lengths grow from one
tick (the first move is exactly the tick's command) to the horizon's end. Condensed, the QP has
``mpc_moves`` variables and a Hessian that depends on the parameters only: it is built once per
parameter set (cached) and every tick only the linear term and the constraint bounds change, as
affine functions of ``(x0, v0, offsets, references, previous acceleration)``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from kinematics import G_MPS2

from .params import CueingParams
from .thresholds import FORCE_UNIT_MPS2, RATE_UNIT_RADPS

#: perception-threshold units of the cost (docs/conventions.md): specific force and rate

#: number of entries of the affine parameter vector (see :func:`_param_vector`)
_NP = 10


@dataclass(frozen=True, eq=False)
class AxisDesign:
    """One axis's condensed QP, built once per parameter set (arrays are never written after).

    Variables ``u`` (``n`` block accelerations, rad/s^2). Cost ``1/2 u'Hu + (F s)'u``; constraints
    ``-A <= u <= A`` and ``lo0 - C s[:2] <= G u <= hi0 - C s[:2]``, with the parameter vector
    ``s = (x0, v0, d_f, d_r, f_now, f_sustained, rate_now, a_prev, f_trend, rate_trend)``.
    """

    dt_s: float
    n_ticks: int
    block_lengths: tuple[int, ...]
    expand: np.ndarray  # (N, n): tick accelerations from block accelerations
    H: np.ndarray  # (n, n)
    F: np.ndarray  # (n, _NP)
    G: np.ndarray  # (m, n)
    C: np.ndarray  # (m, 2)
    lo0: np.ndarray  # (m,)
    hi0: np.ndarray
    accel_bound: float
    angle_bound: float
    rate_bound: float
    row_angle_first: int  # constraint row of x_1 (the first tick's angle)
    row_rate_first: int
    n_rows: int
    # residual map r = M u + P s of the cost (kept for tests and the optimum's cross-checks)
    M: np.ndarray
    P: np.ndarray
    # with a preview: gradient maps of the future reference over the horizon (force, rate)
    G_force: np.ndarray  # (n, N)
    G_rate: np.ndarray  # (n, N)
    # false-cue limit: on the first ``false_cue_blocks`` moves, the tangential cue ``-l a`` may
    # oppose the current force error by at most ``false_cue_accel * l`` (0: no limit)
    false_cue_accel: float = 0.0
    false_cue_blocks: int = 0


def block_lengths(n_ticks: int, n_moves: int) -> tuple[int, ...]:
    """Move-block lengths in ticks: the first is one tick, lengths grow roughly linearly, sum ``n_ticks``."""
    n = max(1, min(n_moves, n_ticks))
    # boundaries k_j = round(N (j/n)^2) kept strictly increasing, first boundary at tick 1
    bounds = [0]
    for j in range(1, n + 1):
        k = int(round(n_ticks * (j / n) ** 2))
        k = max(k, bounds[-1] + 1)
        k = min(k, n_ticks - (n - j))
        bounds.append(k)
    bounds[-1] = n_ticks
    lengths = tuple(b - a for a, b in zip(bounds[:-1], bounds[1:]))
    assert lengths[0] == 1 and sum(lengths) == n_ticks and min(lengths) >= 1
    return lengths


def _prediction_shapes(n_ticks: int, dt_s: float, decay_s: float, rate_decay_s: float, trend_s: float):
    """Per-tick shapes of the reference prediction: the decay of the current value and the
    saturating extrapolation of the trend, ``trend_s (1 - exp(-t / trend_s))`` (0 when no trend)."""
    # row k (k = 0..N-1) is the cue of the tick the k-th move ends on; row 0 is this tick, whose
    # reference is known: the prediction starts there
    t = np.arange(0, n_ticks, dtype=float) * dt_s
    ramp = trend_s * (1.0 - np.exp(-t / trend_s)) if trend_s > 0 else np.zeros_like(t)
    return np.exp(-t / decay_s), np.exp(-t / rate_decay_s), ramp


@functools.lru_cache(maxsize=32)
def _design_axis(
    dt_s: float,
    head_offset_m: float,
    angle_bound: float,
    rate_bound: float,
    accel_bound: float,
    horizon_s: float,
    n_moves: int,
    w_force: float,
    w_rate: float,
    w_angle: float,
    w_accel: float,
    w_jerk: float,
    decay_s: float,
    rate_decay_s: float,
    terminal_s: float,
    trend_s: float,
    false_cue_mps2: float = 0.0,
    false_cue_s: float = 0.0,
) -> AxisDesign:
    T, l = dt_s, head_offset_m
    N = max(2, int(round(horizon_s / dt_s)))
    lengths = block_lengths(N, n_moves)
    n = len(lengths)
    E = np.zeros((N, n))
    k0 = 0
    for j, L in enumerate(lengths):
        E[k0 : k0 + L, j] = 1.0
        k0 += L
    Lo = np.tril(np.ones((N, N)))
    Sv = T * Lo @ E  # v_k - v0, k = 1..N
    Sx = T * Lo @ Sv  # x_k - x0 - k T v0
    shapes = _prediction_shapes(N, dt_s, decay_s, rate_decay_s, trend_s)
    M, P, G_force, G_rate = _residual_maps(T, l, E, Sv, Sx, shapes, angle_bound, (w_force, w_rate, w_angle, w_accel, w_jerk), terminal_s)
    H = M.T @ M
    H = 0.5 * (H + H.T)
    F = M.T @ P
    G, C, hi0 = _constraint_rows(T, lengths, Sv, Sx, angle_bound, rate_bound, accel_bound)
    return AxisDesign(
        dt_s=T,
        n_ticks=N,
        block_lengths=lengths,
        expand=E,
        H=H,
        F=F,
        G=G,
        C=C,
        lo0=-hi0,
        hi0=hi0,
        accel_bound=accel_bound,
        angle_bound=angle_bound,
        rate_bound=rate_bound,
        row_angle_first=n,
        row_rate_first=0,
        n_rows=G.shape[0],
        M=M,
        P=P,
        G_force=G_force,
        G_rate=G_rate,
        false_cue_accel=false_cue_mps2 / l,
        false_cue_blocks=int(np.searchsorted(np.cumsum(lengths) - np.array(lengths), round(false_cue_s / T), side="left")) if false_cue_mps2 > 0 else 0,
    )


def _residual_maps(T: float, l: float, E: np.ndarray, Sv: np.ndarray, Sx: np.ndarray, shapes, angle_bound: float, weights, terminal_s: float):
    """The cost as a residual ``r = M u + P s`` (the cue errors, washout, effort, jolt and the
    terminal cost, each block scaled by the root of its weight over its unit, averaged over the
    horizon), and the gradient maps of a known future reference (force, rate) over the horizon.
    ``E``: tick accelerations from block accelerations; ``Sv``, ``Sx``: rates and angles from them.
    Returns ``(M, P, G_force, G_rate)``."""
    g = G_MPS2
    N = E.shape[0]
    w_force, w_rate, w_angle, w_accel, w_jerk = weights
    kk = np.arange(1, N + 1, dtype=float)
    pf, pr, ramp = shapes
    # residual blocks r = M u + P s, s = (x0, v0, d_f, d_r, f_now, f_sus, rate_now, a_prev)
    sf, sr = math.sqrt(w_force) / FORCE_UNIT_MPS2, math.sqrt(w_rate) / RATE_UNIT_RADPS
    sx, sa = math.sqrt(w_angle) / angle_bound, math.sqrt(w_accel) * l / FORCE_UNIT_MPS2
    sj = math.sqrt(w_jerk) * l / FORCE_UNIT_MPS2
    Mf = sf * (g * Sx - l * E)
    Pf = np.zeros((N, _NP))
    Pf[:, 0] = sf * g
    Pf[:, 1] = sf * g * T * kk
    Pf[:, 2] = sf
    Pf[:, 4] = -sf * pf
    Pf[:, 5] = -sf * (1.0 - pf)
    Pf[:, 8] = -sf * ramp
    Mr = sr * Sv
    Pr = np.zeros((N, _NP))
    Pr[:, 1] = sr
    Pr[:, 3] = sr
    Pr[:, 6] = -sr * pr
    Pr[:, 9] = -sr * ramp
    Mx = sx * Sx
    Px = np.zeros((N, _NP))
    Px[:, 0] = sx
    Px[:, 1] = sx * T * kk
    Ma = sa * E
    Pa = np.zeros((N, _NP))
    D = np.eye(N) - np.eye(N, k=-1)  # a_k - a_{k-1}, a_{-1} = a_prev
    Mj = sj * D @ E
    Pj = np.zeros((N, _NP))
    Pj[0, 7] = -sj
    # terminal cost: the last tick's steady errors (no tangential term) as if they lasted
    # ``terminal_s`` beyond the horizon (a cheap cost-to-go against a myopic short horizon)
    st = math.sqrt(terminal_s / T)
    Mt = st * np.vstack([sf * g * Sx[-1:], Mr[-1:]])
    Pt = st * np.vstack([Pf[-1:], Pr[-1:]])
    M = np.vstack([Mf, Mr, Mx, Ma, Mj, Mt]) / math.sqrt(N)
    P = np.vstack([Pf, Pr, Px, Pa, Pj, Pt]) / math.sqrt(N)
    # the future reference (one value per tick of the horizon) enters the residual linearly
    rows = M.shape[0]
    Rf = np.zeros((rows, N))
    Rr = np.zeros((rows, N))
    Rf[:N] = -sf * np.eye(N)
    Rr[N : 2 * N] = -sr * np.eye(N)
    Rf[rows - 2, N - 1] = -st * sf
    Rr[rows - 1, N - 1] = -st * sr
    G_force = M.T @ (Rf / math.sqrt(N))
    G_rate = M.T @ (Rr / math.sqrt(N))
    return M, P, G_force, G_rate


def _constraint_rows(T: float, lengths: tuple[int, ...], Sv: np.ndarray, Sx: np.ndarray, angle_bound: float, rate_bound: float, accel_bound: float):
    """The constraints ``lo0 - C s[:2] <= G u <= hi0 - C s[:2]``: the rate and the angle at the
    end of every move block (the rate is monotone within a block) and the terminal stoppability
    row. Returns ``(G, C, hi0)`` (``lo0 = -hi0``)."""
    n, N = len(lengths), Sv.shape[0]
    ends = np.cumsum(lengths) - 1
    c_stop = rate_bound / (2.0 * accel_bound) + T
    G = np.vstack([Sv[ends], Sx[ends], Sx[-1:] + c_stop * Sv[-1:]])
    C = np.vstack(
        [
            np.column_stack([np.zeros(n), np.ones(n)]),
            np.column_stack([np.ones(n), T * (ends + 1.0)]),
            np.array([[1.0, T * N + c_stop]]),
        ]
    )
    hi0 = np.concatenate([np.full(n, rate_bound), np.full(n, angle_bound), [angle_bound]])
    return G, C, hi0


def preview_rate_weight(params: CueingParams, fraction: float) -> float:
    """The rate weight of a tick handed ``fraction`` (0..1) of a full preview: geometric between
    the causal ``mpc_weight_rate`` (0) and ``mpc_preview_weight_rate`` (1) (linear when either is 0)."""
    f = min(1.0, max(0.0, fraction))
    w0, w1 = params.mpc_weight_rate, params.mpc_preview_weight_rate
    if f <= 0.0:
        return w0
    if f >= 1.0:
        return w1
    if w0 > 0.0 and w1 > 0.0:
        return w0 * (w1 / w0) ** f
    return w0 + f * (w1 - w0)


def axis_design(params: CueingParams, axis: str, preview: bool | float = False) -> AxisDesign:
    """The (cached) QP design of ``axis`` ("pitch" or "roll") for ``params``; ``preview``: how much
    of the known future the tick is handed, as a fraction 0..1 of a full preview (False = 0: a
    causal tick, rate weight ``mpc_weight_rate``; True = 1: rate weight ``mpc_preview_weight_rate``;
    between, :func:`preview_rate_weight`)."""
    if axis == "pitch":
        B, V, A = params.pitch_bound_rad, params.pitch_rate_bound_radps, params.pitch_accel_bound_radps2
    elif axis == "roll":
        B, V, A = params.roll_bound_rad, params.roll_rate_bound_radps, params.roll_accel_bound_radps2
    else:
        raise ValueError(f"axis must be 'pitch' or 'roll', got {axis!r}")
    x_max = params.mpc_bound_margin * params.software_bound_fraction * B
    # a hair inside the rate and acceleration bounds so the limiter never clips a plan by rounding
    return _design_axis(
        params.dt_s,
        params.head_offset_m,
        x_max,
        V * (1.0 - 1e-9),
        A * (1.0 - 1e-9),
        params.mpc_horizon_s,
        int(params.mpc_moves),
        params.mpc_weight_force,
        preview_rate_weight(params, float(preview)),
        params.mpc_weight_angle,
        params.mpc_weight_accel,
        params.mpc_weight_jerk,
        params.mpc_prediction_decay_s,
        params.mpc_rate_prediction_decay_s,
        params.mpc_terminal_s,
        params.mpc_trend_s,
        params.mpc_false_cue_mps2,
        params.mpc_false_cue_s,
    )
