"""The MPC's tick on arrays: the targets stage the live loop's compiled chain runs for
``algorithm = "mpc"`` (:mod:`cueing.live`).

:func:`mpc_array_targets` is :func:`cueing.pipeline.mpc_targets` on arrays: the same QPs
(:mod:`cueing.mpc_design`), solved by the same DAQP routine, the same guard
(:func:`cueing.mpc.guard_step`, loosened on ticks handed a short preview), the same move onto the
reachable line (:func:`cueing.mpc.on_reachable_line`) and the same aim for the azimuth gate
(:func:`cueing.mpc.plan_tilt_direction`), with its designs, memory and solver data in three flat
arrays (:class:`MpcArrays`) that numba-compiled code reads and writes: the MPC's state as a
:class:`~cueing.mpc.MpcState` and its designs as NamedTuples of arrays cost more to hand across
numba's boundary than the tick itself.

A tick's preview (the reference the resampler will present at the coming ticks,
:func:`cueing.pipeline.mpc_preview`) is written into the arrays before the tick
(:func:`put_preview`; :func:`preview_step` and :func:`put_presented` from compiled code,
:mod:`cueing.live` and :mod:`cueing.offline_mpc`); the arrays
hold the designs of every preview fraction the parameters can hand a tick
(:func:`cueing.mpc.preview_fraction`: up to :data:`~cueing.mpc.PREVIEW_FRACTION_STEPS` + 1 per
axis), laid out once per parameter set.

The QPs are solved by DAQP's own C routine ``daqp_quadprog``, called at its address (the
``daqp`` extension exports it; :func:`cueing.compiled.call_c3`, compiled to a direct call), with the problem
laid out as ``daqp.solve`` lays it out: the same solver, the same iterations and the same
results as :func:`cueing.mpc.solve_axis`. The structures' layout is that of the DAQP release named
in :data:`DAQP_VERSION`; with any other, :func:`arrays_for` raises LookupError (the live loop then
runs the MPC in Python), and :func:`arrays_for` checks one solve against ``daqp.solve`` before
handing the arrays out.
"""

from __future__ import annotations

import ctypes
import math
from typing import NamedTuple

import numpy as np

from kinematics import G_MPS2

from .compiled import call_c3
from .limits import limit_axis
from .mpc import AXES, PREVIEW_FRACTION_STEPS, GuardMemory, MpcState, axis_parameter_vectors, guard_step, on_reachable_line, plan_tilt_direction, preview_fraction, preview_ticks, trend_step
from .mpc_design import AxisDesign, axis_design
from .params import CueingParams
from .resample_arrays import presented_ahead_step, push
from .stages import at_level, kkt_yaw
from .thresholds import FORCE_UNIT_MPS2

#: the DAQP release whose C structures :func:`_structures` lays out
DAQP_VERSION = "0.11.0"

#: ``MpcState.last_status`` codes in the arrays (0: no tick yet)
STATUSES = ("", "solved", "fallback-plan", "fallback-brake")

_NP = 10  # entries of an axis's parameter vector (cueing.mpc_design)
_SCALARS = 8  # an axis's scalars: accel, angle and rate bounds, dt, false-cue accel and blocks, first rows
_HEADER = 8  # n, N, r, m, the last preview step laid out (K), then unused

# the memory's entries (after both axes' blocks)
_HAS_PLAN, _HAS_SENSE, _HAS_RATES, _RATES, _HAS_REF, _REF, _TRENDS, _SOLVES = 0, 2, 4, 5, 7, 8, 12, 16
_FALLBACKS, _MAX_ITER, _STATUS, _HAS_SHADOW, _SHADOW, _HAS_TARGETS, _TARGETS = 17, 19, 20, 22, 23, 29, 30
_YAW_RATE, _ERR_CAB, _ERR_CL, _BLEND = 32, 33, 37, 41
_MEMORY = 43

# the int64 array: the C routine's address, then per axis the problem (plain bounds, false-cue
# bounds), settings and result structures' images, then the structures the call is made on
_PROBLEM, _SETTINGS, _RESULT = 10, 17, 8  # their sizes in int64 words (80, 136, 64 bytes)
_AXIS_STRUCTS = 2 * _PROBLEM + _SETTINGS + _RESULT
_LIVE = 1 + 2 * _AXIS_STRUCTS


class MpcArrays(NamedTuple):
    """The MPC's designs, memory and solver data: ``floats`` (both axes' design, work buffers and
    plans, then the memory), ``ints`` (per axis the kept active set and the solver's), ``words``
    (the C structures, :func:`_structures`)."""

    floats: np.ndarray
    ints: np.ndarray
    words: np.ndarray


def _offsets(n: int, N: int, r: int, base: int = 0):
    """Offsets in ``floats`` of an axis's block starting at ``base`` (``n`` moves, ``N`` ticks,
    ``r`` constraint rows): G, C, bu0, expand, scalars, f, bu, bl, bu (false cue), bl (false
    cue), x, lam, plan, and the block's end."""
    m = n + r
    G = base
    C = G + r * n
    bu0 = C + 2 * r
    E = bu0 + m
    sc = E + N * n
    f = sc + _SCALARS
    bu = f + n
    bl = bu + m
    buf = bl + m
    blf = buf + m
    x = blf + m
    lam = x + n
    plan = lam + m
    return G, C, bu0, E, sc, f, bu, bl, buf, blf, x, lam, plan, plan + N


def _layout(n: int, N: int, r: int):
    """Offsets in ``floats`` after the header: the axes' blocks (each ``size`` long), the memory,
    the preview (its count of ticks known, 0: none, its step of :func:`~cueing.mpc.preview_fraction`,
    then fx, fy, p and q over the horizon) and the designs (:func:`_design_offsets`, each
    ``design_size`` long). Returns ``(size, memory, preview, designs, design_size)``."""
    size = _offsets(n, N, r)[-1]
    mem = _HEADER + 2 * size
    pv = mem + _MEMORY
    designs = pv + 2 + 4 * N
    return size, mem, pv, designs, n * n + n * _NP + 2 * n * N


def _design_offsets(n: int, N: int, designs: int, design_size: int, step: int, ax: int):
    """Offsets of the design of preview step ``step`` (its fraction ``step /
    PREVIEW_FRACTION_STEPS``) of axis ``ax``: H, F, and the gradient maps of the previewed force
    and rate (:class:`~cueing.mpc_design.AxisDesign`'s ``G_force``, ``G_rate``)."""
    H = designs + (2 * step + ax) * design_size
    F = H + n * n
    Gf = F + n * _NP
    return H, F, Gf, Gf + n * N


def _dims(floats):
    return int(floats[0]), int(floats[1]), int(floats[2])


# --- the C call ------------------------------------------------------------------------------------------

class _Problem(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("m", ctypes.c_int), ("ms", ctypes.c_int), ("H", ctypes.c_void_p), ("f", ctypes.c_void_p),
                ("A", ctypes.c_void_p), ("bupper", ctypes.c_void_p), ("blower", ctypes.c_void_p), ("sense", ctypes.c_void_p),
                ("break_points", ctypes.c_void_p), ("nh", ctypes.c_int), ("problem_type", ctypes.c_int)]


class _Settings(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol")] + [
        ("cycle_tol", ctypes.c_int), ("iter_limit", ctypes.c_int)] + [
        (name, ctypes.c_double) for name in ("fval_bound", "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt",
                                             "sing_tol", "refactor_tol", "time_limit", "w_soft")] + [
        ("eq_reduction", ctypes.c_int), ("presolve", ctypes.c_int)]


class _Result(ctypes.Structure):
    _fields_ = [("x", ctypes.c_void_p), ("lam", ctypes.c_void_p), ("fval", ctypes.c_double), ("soft_slack", ctypes.c_double),
                ("exitflag", ctypes.c_int), ("iter", ctypes.c_int), ("nodes", ctypes.c_int), ("solve_time", ctypes.c_double),
                ("setup_time", ctypes.c_double)]


def _daqp_library():
    """DAQP's C routines (``daqp_quadprog``, ``daqp_default_settings``) from its extension module;
    LookupError for a release other than :data:`DAQP_VERSION` (its structures may differ)."""
    from importlib import metadata

    import daqp

    try:
        version = metadata.version("daqp")
    except metadata.PackageNotFoundError as e:
        raise LookupError("daqp's release is unknown") from e
    if version != DAQP_VERSION:
        raise LookupError(f"daqp {version}: the MPC's compiled tick knows the structures of daqp {DAQP_VERSION} only")
    return ctypes.CDLL(daqp.__file__)


def _words(struct) -> np.ndarray:
    return np.frombuffer(bytes(struct), dtype=np.int64).copy()


def _address(a: np.ndarray, offset: int) -> int:
    return a.ctypes.data + offset * a.itemsize


#: the word of the problem structure that holds the Hessian's address
_H_WORD = _Problem.H.offset // 8


# --- the arrays of a parameter set ----------------------------------------------------------------------------


def preview_steps(params: CueingParams) -> int:
    """The highest preview step (:func:`~cueing.mpc.preview_fraction` times
    :data:`~cueing.mpc.PREVIEW_FRACTION_STEPS`) a tick of ``params`` can be handed: the designs
    the arrays hold are steps 0 (causal) to this."""
    if params.mpc_preview_s <= 0.0:
        return 0
    return int(round(preview_fraction(params, preview_ticks(params)) * PREVIEW_FRACTION_STEPS))


def arrays_for(params: CueingParams, state: MpcState | None = None) -> MpcArrays:
    """The arrays of ``params``' designs (both axes, every preview step of :func:`preview_steps`),
    holding ``state`` (None: the MPC's first tick). LookupError when the DAQP release is not
    :data:`DAQP_VERSION`, or its C routine does not give ``daqp.solve``'s result."""
    lib = _daqp_library()
    K = preview_steps(params)
    designs = [[axis_design(params, axis, k / PREVIEW_FRACTION_STEPS) for axis in AXES] for k in range(K + 1)]
    d0 = designs[0][0]
    n, N, r = d0.H.shape[0], d0.n_ticks, d0.n_rows
    if any((d.H.shape[0], d.n_ticks, d.n_rows) != (n, N, r) for ds in designs for d in ds):
        raise LookupError("the axes' QPs differ in shape")
    if any(not _same_constraints(d, designs[0][ax]) for ds in designs[1:] for ax, d in enumerate(ds)):
        raise LookupError("the preview's designs differ in more than their costs")
    m = n + r
    size, _mem, _pv, at, dsize = _layout(n, N, r)
    floats = np.zeros(at + 2 * (K + 1) * dsize)
    floats[:5] = (n, N, r, m, K)
    ints = np.zeros(4 * m, dtype=np.int32)
    words = np.zeros(_LIVE + _AXIS_STRUCTS, dtype=np.int64)
    words[0] = ctypes.cast(lib.daqp_quadprog, ctypes.c_void_p).value
    settings = _Settings()
    lib.daqp_default_settings(ctypes.byref(settings))
    settings.iter_limit = int(params.mpc_max_iterations)
    for k, ds in enumerate(designs):
        for ax, d in enumerate(ds):
            _put_cost(floats, _design_offsets(n, N, at, dsize, k, ax), d)
    for ax, d in enumerate(designs[0]):
        off = _offsets(n, N, r, _HEADER + ax * size)
        _put_design(floats, off, d)
        G, _C, _bu0, _E, _sc, f, bu, bl, buf, blf, x, lam, _plan, _ = off
        H = _design_offsets(n, N, at, dsize, 0, ax)[0]  # each solve sets its design's (_daqp)
        sense = _address(ints, ax * 2 * m + m)  # the solver's copy of the active set
        plain = _Problem(n, m, m - r, _address(floats, H), _address(floats, f), _address(floats, G), _address(floats, bu), _address(floats, bl), sense, None, 0, 0)
        false_cue = _Problem(n, m, m - r, _address(floats, H), _address(floats, f), _address(floats, G), _address(floats, buf), _address(floats, blf), sense, None, 0, 0)
        result = _Result(_address(floats, x), _address(floats, lam))
        w = 1 + ax * _AXIS_STRUCTS
        words[w : w + _PROBLEM] = _words(plain)
        words[w + _PROBLEM : w + 2 * _PROBLEM] = _words(false_cue)
        words[w + 2 * _PROBLEM : w + 2 * _PROBLEM + _SETTINGS] = _words(settings)
        words[w + 2 * _PROBLEM + _SETTINGS : w + _AXIS_STRUCTS] = _words(result)
    arrays = MpcArrays(floats, ints, words)
    _check(arrays, int(params.mpc_max_iterations))
    put_state(arrays, state)
    return arrays


def _same_constraints(a: AxisDesign, b: AxisDesign) -> bool:
    """Whether two designs differ in their costs only (the preview's designs differ in the rate weight)."""
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("G", "C", "hi0", "expand"))
    keys = ("accel_bound", "angle_bound", "rate_bound", "dt_s", "false_cue_accel", "false_cue_blocks", "row_angle_first", "row_rate_first")
    return same and all(getattr(a, k) == getattr(b, k) for k in keys)


def _put_cost(floats: np.ndarray, off, d: AxisDesign) -> None:
    H, F, Gf, Gr = off
    n, N = d.H.shape[0], d.n_ticks
    floats[H : H + n * n] = np.ascontiguousarray(d.H).ravel()
    floats[F : F + n * _NP] = np.ascontiguousarray(d.F).ravel()
    floats[Gf : Gf + n * N] = np.ascontiguousarray(d.G_force).ravel()
    floats[Gr : Gr + n * N] = np.ascontiguousarray(d.G_rate).ravel()


def _put_design(floats: np.ndarray, off, d: AxisDesign) -> None:
    G, C, bu0, E, sc = off[:5]
    n, N, r = d.H.shape[0], d.n_ticks, d.n_rows
    floats[G : G + r * n] = np.ascontiguousarray(d.G).ravel()
    floats[C : C + 2 * r] = np.ascontiguousarray(d.C).ravel()
    floats[bu0 : bu0 + n + r] = np.concatenate([np.full(n, d.accel_bound), d.hi0])
    floats[E : E + N * n] = np.ascontiguousarray(d.expand).ravel()
    floats[sc : sc + _SCALARS] = (d.accel_bound, d.angle_bound, d.rate_bound, d.dt_s, d.false_cue_accel, d.false_cue_blocks, d.row_angle_first, d.row_rate_first)


def _check(arrays: MpcArrays, iter_limit: int) -> None:
    """One solve through the C routine against ``daqp.solve`` (LookupError when they differ)."""
    import daqp

    floats, ints, words = arrays
    n, N, r = _dims(floats)
    m = n + r
    _size, _mem, _pv, at, dsize = _layout(n, N, r)
    H = _design_offsets(n, N, at, dsize, 0, 0)[0]
    G, _C, bu0, _E, _sc, f, bu, bl, _buf, _blf, x, lam = _offsets(n, N, r, _HEADER)[:12]
    rng = np.random.default_rng(1)
    floats[f : f + n] = rng.normal(size=n) * 10.0
    floats[bu : bu + m] = floats[bu0 : bu0 + m]
    floats[bl : bl + m] = -floats[bu0 : bu0 + m]
    ints[m : 2 * m] = 0
    exitflag, iters = _daqp(floats, ints, words, 0, False, H)
    want_x, _fval, want_flag, info = daqp.solve(floats[H : H + n * n].reshape(n, n), floats[f : f + n].copy(), floats[G : G + r * n].reshape(r, n),
                                                floats[bu : bu + m].copy(), floats[bl : bl + m].copy(), np.zeros(m, dtype=np.int32), iter_limit=iter_limit)
    same = exitflag == want_flag and iters == info["iterations"] and np.array_equal(floats[x : x + n], want_x) and np.array_equal(floats[lam : lam + m], info["lam"])
    floats[f : lam + m] = 0.0
    if not same:
        raise LookupError("daqp's C routine does not give daqp.solve's result: its structures are not the ones laid out here")


def _daqp(floats, ints, words, ax: int, false_cue: bool, H: int):
    """One DAQP solve of axis ``ax`` on its work buffers (the false-cue bounds with ``false_cue``)
    with the Hessian at ``H`` in ``floats`` (the tick's design): the structures' images copied to
    where the call is made, then ``daqp_quadprog``. Returns ``(exitflag, iterations)``; x and lam
    are in the axis's buffers."""
    w = 1 + ax * _AXIS_STRUCTS
    src = w + _PROBLEM if false_cue else w
    for k in range(_PROBLEM):
        words[_LIVE + k] = words[src + k]
    words[_LIVE + _H_WORD] = np.int64(floats.ctypes.data) + 8 * H
    for k in range(_SETTINGS + _RESULT):
        words[_LIVE + _PROBLEM + k] = words[w + 2 * _PROBLEM + k]
    base = np.int64(words.ctypes.data)
    call_c3(int(words[0]), int(base + 8 * (_LIVE + _PROBLEM + _SETTINGS)), int(base + 8 * _LIVE), int(base + 8 * (_LIVE + _PROBLEM)))
    word = words[_LIVE + _PROBLEM + _SETTINGS + 4]  # exitflag (low half), iterations (high half)
    low = word & 0xFFFFFFFF
    exitflag = low - (1 << 32) if low >= (1 << 31) else low
    return int(exitflag), int(word >> 32)


# --- the tick ------------------------------------------------------------------------------------------


def mpc_array_targets(params, context, state, ref, highpass_force, lowpass_force, classical):
    """:func:`cueing.pipeline.mpc_targets` on the arrays, the tick's preview the one
    :func:`put_preview` wrote into them: the targets stage of :func:`cueing.chain.tick`
    (``context``: the :class:`MpcArrays`' three arrays and the drives' parameters). Returns
    ``(context, onset, targets, cases, ahead, goals)``."""
    floats, ints, words, drive = context
    angles, rates, motors = state.angles, state.rates, state.motors
    yaw, case_y = kkt_yaw(params, angles, classical[0])
    pitch, roll, case_p, case_r = _mpc_tick(params, floats, ints, words, ref, angles, rates, (classical[1], classical[2]), lowpass_force)
    targets = (yaw, pitch, roll)
    if params.motor_speed_limit_radps > 0.0 and params.motor_accel_limit_radps2 > 0.0:
        targets = on_reachable_line(targets, angles, motors.m_rad[1], motors.speed_radps[1], drive)[0]
    ahead = None
    n, N, r = _dims(floats)
    size, mem, pv, _at, _dsize = _layout(n, N, r)
    if floats[pv] > 0.0 and at_level(angles, rates):  # as cueing.pipeline.mpc_targets
        if floats[mem + _HAS_PLAN] != 0.0 and floats[mem + _HAS_PLAN + 1] != 0.0:  # cueing.mpc.planned_tilt_direction
            p_pitch = _offsets(n, N, r, _HEADER)[12]
            p_roll = _offsets(n, N, r, _HEADER + size)[12]
            ahead = plan_tilt_direction(params.dt_s, yaw, angles, rates, floats[p_pitch : p_pitch + N], floats[p_roll : p_roll + N])
    return context, state.onset, targets, (case_y, case_p, case_r), ahead, None


def _mpc_tick(params, floats, ints, words, ref, angles, rates, b, lp_f):
    """:func:`cueing.mpc.mpc_step` on the arrays (the memory updated in place):
    ``(target_pitch, target_roll, case_pitch, case_roll)``."""
    n, N, r = _dims(floats)
    _size, mem, pv, _at, _dsize = _layout(n, N, r)
    T = params.dt_s
    vp, vr = rates[1], rates[2]
    if floats[mem + _HAS_RATES] != 0.0:
        a_prev = ((vp - floats[mem + _RATES]) / T, (vr - floats[mem + _RATES + 1]) / T)
    else:
        a_prev = (0.0, 0.0)
    ref_now = (ref.fx_mps2, ref.fy_mps2, ref.p_radps, ref.q_radps)
    have_ref = floats[mem + _HAS_REF] != 0.0
    ref_prev = (floats[mem + _REF], floats[mem + _REF + 1], floats[mem + _REF + 2], floats[mem + _REF + 3])
    trends = (0.0, 0.0, 0.0, 0.0)
    if have_ref and params.mpc_trend_s > 0.0:
        trends = trend_step(params, ref_now, ref_prev, (floats[mem + _TRENDS], floats[mem + _TRENDS + 1], floats[mem + _TRENDS + 2], floats[mem + _TRENDS + 3]))
    s_pitch, s_roll = axis_parameter_vectors(params, ref, angles, rates, a_prev, lp_f, trends)
    iters = int(params.mpc_max_iterations)
    ticks = int(floats[pv])
    step = int(floats[pv + 1]) if ticks > 0 else 0
    seen = step / PREVIEW_FRACTION_STEPS if ticks > 0 else 0.0  # cueing.mpc.preview_fraction
    fx, fy, p, q = pv + 2, pv + 2 + N, pv + 2 + 2 * N, pv + 2 + 3 * N
    ok_p, status_p, acc_p, case_p, it_p = _solve_axis(floats, ints, words, 0, s_pitch, iters, step, ticks, fx, 1.0, q)
    ok_r, status_r, acc_r, case_r, it_r = _solve_axis(floats, ints, words, 1, s_roll, iters, step, ticks, fy, -1.0, p)
    _, pitch, roll = angles
    if params.mpc_guard_window_s > 0.0 and seen < 1.0:  # causal and short-preview ticks
        memory = GuardMemory(
            (floats[mem + _SHADOW], floats[mem + _SHADOW + 1], floats[mem + _SHADOW + 2], floats[mem + _SHADOW + 3], floats[mem + _SHADOW + 4], floats[mem + _SHADOW + 5]),
            (floats[mem + _TARGETS], floats[mem + _TARGETS + 1]),
            floats[mem + _YAW_RATE],
            ref_prev,
            (floats[mem + _ERR_CAB], floats[mem + _ERR_CAB + 1], floats[mem + _ERR_CAB + 2], floats[mem + _ERR_CAB + 3]),
            (floats[mem + _ERR_CL], floats[mem + _ERR_CL + 1], floats[mem + _ERR_CL + 2], floats[mem + _ERR_CL + 3]),
            (floats[mem + _BLEND], floats[mem + _BLEND + 1]),
        )
        running = floats[mem + _HAS_SHADOW] != 0.0
        shadow, yaw_rate, e_cab, e_cl, blend, track, aimed = guard_step(params, memory, running, have_ref, floats[mem + _HAS_TARGETS] != 0.0, angles, rates, a_prev, b, seen)
        loose = max(seen, params.mpc_guard_least_blend)  # a short preview loosens the hold in proportion (cueing.mpc.mpc_step)
        w_p, w_r = blend
        if loose > 0.0:
            w_p, w_r = 1.0 - (1.0 - w_p) * (1.0 - loose), 1.0 - (1.0 - w_r) * (1.0 - loose)
        acc_p = track[0] + w_p * (acc_p - track[0])
        acc_r = track[1] + w_r * (acc_r - track[1])
        floats[mem + _HAS_SHADOW] = 1.0
        for k in range(6):
            floats[mem + _SHADOW + k] = shadow[k]
        floats[mem + _HAS_TARGETS] = 1.0
        floats[mem + _TARGETS], floats[mem + _TARGETS + 1] = aimed
        floats[mem + _YAW_RATE] = yaw_rate
        for k in range(4):
            floats[mem + _ERR_CAB + k] = e_cab[k]
            floats[mem + _ERR_CL + k] = e_cl[k]
        floats[mem + _BLEND], floats[mem + _BLEND + 1] = blend
    else:  # no guard: it restarts from the cab when it runs (MpcState's defaults)
        for k in range(_HAS_SHADOW, _BLEND):
            floats[mem + k] = 0.0
        floats[mem + _BLEND], floats[mem + _BLEND + 1] = 1.0, 1.0
    tgt_p = pitch + T * (vp + T * acc_p)
    tgt_r = roll + T * (vr + T * acc_r)
    floats[mem + _HAS_RATES] = 1.0
    floats[mem + _RATES], floats[mem + _RATES + 1] = vp, vr
    floats[mem + _HAS_REF] = 1.0
    for k in range(4):
        floats[mem + _REF + k] = ref_now[k]
        floats[mem + _TRENDS + k] = trends[k]
    floats[mem + _SOLVES] += 1.0
    floats[mem + _FALLBACKS] += 0.0 if ok_p else 1.0
    floats[mem + _FALLBACKS + 1] += 0.0 if ok_r else 1.0
    floats[mem + _MAX_ITER] = max(floats[mem + _MAX_ITER], float(it_p), float(it_r))
    floats[mem + _STATUS], floats[mem + _STATUS + 1] = float(status_p), float(status_r)
    return tgt_p, tgt_r, case_p, case_r


def _linear_term(floats, f: int, n: int, N: int, F: int, s, ticks: int, Gf: int, Gr: int, force: int, sign: float, rate: int) -> None:
    """The QP's linear term into ``floats[f:f+n]`` (:func:`cueing.mpc.solve_axis`): ``F s``, or
    with a preview of ``ticks`` ticks (0: none) ``F s`` without the stated prediction plus the
    gradient maps (at ``Gf``, ``Gr``) on the previewed force (at ``force``, times ``sign``: roll's
    is negated) and rate (at ``rate``)."""
    previewed = ticks > 0
    last = min(ticks, N) - 1  # the preview's last tick, held beyond (cueing.mpc._fill)
    for i in range(n):
        acc = 0.0
        for j in range(_NP):
            if not (previewed and (j == 4 or j == 5 or j == 6 or j == 8 or j == 9)):  # cueing.mpc._without_reference
                acc += floats[F + i * _NP + j] * s[j]
        if previewed:
            for k in range(N):
                t = min(k, last)
                acc += floats[Gf + i * N + k] * (sign * floats[force + t]) + floats[Gr + i * N + k] * floats[rate + t]
        floats[f + i] = acc


def _solve_axis(floats, ints, words, ax: int, s, iter_limit: int, step: int, ticks: int, force: int, sign: float, rate: int):
    """:func:`cueing.mpc.solve_axis` on axis ``ax``'s arrays with the design of preview step
    ``step`` (its plan and active set updated in place), the preview of ``ticks`` ticks (0: none)
    at ``force`` (times ``sign``) and ``rate``: ``(ok, status code, acceleration, case, iterations)``."""
    n, N, r = _dims(floats)
    m = n + r
    size, mem, _pv, at, dsize = _layout(n, N, r)
    _G, C, bu0, E, sc, f, bu, bl, buf, blf, x, lam, plan, _ = _offsets(n, N, r, _HEADER + ax * size)
    H, F, Gf, Gr = _design_offsets(n, N, at, dsize, step, ax)
    accel_bound, angle_bound, rate_bound, dt = floats[sc], floats[sc + 1], floats[sc + 2], floats[sc + 3]
    false_cue_accel, false_cue_blocks = floats[sc + 4], int(floats[sc + 5])
    row_angle_first, row_rate_first = int(floats[sc + 6]), int(floats[sc + 7])
    _linear_term(floats, f, n, N, F, s, ticks, Gf, Gr, force, sign, rate)
    for i in range(n):
        floats[bu + i] = floats[bu0 + i]
        floats[bl + i] = -floats[bu0 + i]
    for k in range(r):
        shift = floats[C + 2 * k] * s[0] + floats[C + 2 * k + 1] * s[1]
        floats[bu + n + k] = floats[bu0 + n + k] - shift
        floats[bl + n + k] = -floats[bu0 + n + k] - shift
    kept, work = ax * 2 * m, ax * 2 * m + m  # the kept active set, the solver's copy
    have_sense = floats[mem + _HAS_SENSE + ax] != 0.0
    for i in range(m):
        ints[work + i] = ints[kept + i] if have_sense else 0
    limited = False
    iters = iter_limit
    if false_cue_blocks > 0:
        # the force error this tick if the cab coasts: the tangential cue may not oppose it
        e0 = s[4] - (G_MPS2 * (s[0] + dt * s[1]) + s[2])
        if abs(e0) > FORCE_UNIT_MPS2:
            for i in range(m):
                floats[buf + i] = floats[bu + i]
                floats[blf + i] = floats[bl + i]
            for i in range(false_cue_blocks):
                if e0 > 0:
                    floats[buf + i] = min(floats[buf + i], false_cue_accel)
                else:
                    floats[blf + i] = max(floats[blf + i], -false_cue_accel)
            exitflag, iters = _daqp(floats, ints, words, ax, True, H)
            limited = exitflag >= 1 and _finite(floats, x, n)
    ok = limited
    if not limited:  # no limit, or it cannot be met with the bounds: the plain problem
        exitflag, iters = _daqp(floats, ints, words, ax, False, H)
        ok = exitflag >= 1 and _finite(floats, x, n)
    floats[mem + _HAS_SENSE + ax] = 1.0
    if ok:
        for k in range(N):
            acc = 0.0
            for j in range(n):
                acc += floats[E + k * n + j] * floats[x + j]
            floats[plan + k] = acc
        floats[mem + _HAS_PLAN + ax] = 1.0
        for i in range(m):
            v = floats[lam + i]
            ints[kept + i] = 1 if v > 0.0 else (3 if v < 0.0 else 0)
        if floats[lam + n + row_angle_first] != 0.0:
            case = 2
        elif floats[lam + n + row_rate_first] != 0.0 or floats[lam] != 0.0:
            case = 3
        else:
            case = 1
        return True, 1, floats[plan], case, iters
    for i in range(m):
        ints[kept + i] = 0
    status, a = _fallback(floats, mem + _HAS_PLAN + ax, plan, N, s[0], s[1], angle_bound, rate_bound, accel_bound, dt)
    return False, status, a, 1, iters


def _fallback(floats, has_plan: int, plan: int, N: int, x0: float, v0: float, angle_bound: float, rate_bound: float, accel_bound: float, T: float):
    """:func:`cueing.mpc.solve_axis`'s fallback on the arrays: the tail of the last good plan (at
    ``plan``, kept when ``floats[has_plan]``), else the limiter's brake. Returns ``(status code,
    acceleration)``."""
    if abs(x0) <= angle_bound and floats[has_plan] != 0.0 and N > 1:
        a = floats[plan + 1]
        if a == a and abs(v0 + T * a) <= rate_bound and abs(x0 + T * (v0 + T * a)) <= angle_bound:
            for k in range(N - 1):
                floats[plan + k] = floats[plan + k + 1]
            floats[plan + N - 1] = math.nan
            return 2, a
    target = min(max(x0, -angle_bound), angle_bound)
    x1, v1, _a, _why = limit_axis(target, x0, v0, angle_bound, rate_bound, accel_bound, T)
    floats[has_plan] = 0.0
    return 3, (v1 - v0) / T


def _finite(floats, start: int, n: int) -> bool:
    for i in range(n):
        v = floats[start + i]
        if v != v or v == math.inf or v == -math.inf:
            return False
    return True


# --- the state in and out of the arrays ---------------------------------------------------------------------


def put_preview(arrays: MpcArrays, params: CueingParams, preview) -> None:
    """The tick's preview into the arrays: ``preview`` as :func:`cueing.mpc.mpc_step` takes it
    (``(fx, fy, p, q)``, one value per tick from this one on, e.g.
    :func:`cueing.pipeline.mpc_preview`'s), or None (a causal tick); the tick holds it at its
    last value beyond its end (:func:`_linear_term`), as :func:`cueing.mpc.solve_axis` does.
    ValueError for a preview longer than the arrays' designs reach (:func:`preview_steps`)."""
    floats = arrays.floats
    n, N, r = _dims(floats)
    pv = _layout(n, N, r)[2]
    if preview is None:
        floats[pv] = 0.0
        return
    ticks = len(preview[0])
    if ticks == 0:
        raise ValueError("a preview needs at least the current tick's value")
    step = int(round(preview_fraction(params, ticks - 1) * PREVIEW_FRACTION_STEPS))
    if step > int(floats[4]):
        raise ValueError(f"a preview of {ticks} ticks needs the design of preview step {step}; the arrays hold steps up to {int(floats[4])}")
    floats[pv], floats[pv + 1] = ticks, step
    k = min(ticks, N)
    at = pv + 2
    for column in preview:
        floats[at : at + k] = column if k == ticks else column[:k]
        at += N


def put_presented(floats: np.ndarray, presented: np.ndarray, ticks: int, step: int) -> None:
    """:func:`put_preview` for compiled code (:mod:`cueing.live`): the preview from the reference
    the chain will see (``presented``: rows of :class:`~cueing.resample.MotionRow`'s fields, this
    tick's first, ``ticks`` of them; 0: a causal tick) into the arrays' ``floats``, of preview step
    ``step`` (:func:`~cueing.mpc.preview_fraction` of ``ticks - 1``, in steps, which the caller
    checks the arrays hold)."""
    n, N, r = _dims(floats)
    pv = _layout(n, N, r)[2]
    if ticks == 0:
        floats[pv] = 0.0
        return
    floats[pv], floats[pv + 1] = ticks, step
    k = min(ticks, N)
    at = pv + 2
    for column in (1, 2, 4, 5):  # fx, fy, p, q
        for j in range(k):
            floats[at + j] = presented[j, column]
        at += N


def preview_step(read, resampler, t_s, arrived, followed, scratch, memo, t_ns, dt_ns, n_ticks, future, ref, presented, steps, floats) -> int:
    """:func:`cueing.pipeline.mpc_preview` on arrays, for compiled code (:mod:`cueing.live`,
    :mod:`cueing.offline_mpc`): the rows that ``arrived`` at the tick ``t_s`` pushed into the
    resampler's state (``resampler``, as the feed pushed them), then the reference it will present
    at the coming ticks, from the rows known ahead (``future``)
    (:func:`cueing.resample_arrays.presented_ahead_step`, on a copy in ``scratch``, reusing the
    last tick's prediction, ``memo`` and ``presented[1:]``), after this tick's ``ref`` in
    ``presented``, into the MPC's ``floats`` (:func:`put_presented`, of preview step
    ``steps[ticks known]``). Returns how many ticks after this one are known."""
    for i in range(arrived.shape[0]):
        push(read, resampler, t_s, arrived[i])
    for i in range(7):
        presented[0, i] = ref[i]
    k = presented_ahead_step(read, resampler, scratch, memo, t_s, t_ns, dt_ns, n_ticks, arrived, followed, future, presented[1:])
    put_presented(floats, presented, k + 1 if k else 0, steps[k])
    return k


def put_state(arrays: MpcArrays, st: MpcState | None) -> None:
    """``st`` (None: the MPC's first tick) into the arrays' memory, plans and active sets."""
    floats, ints, _ = arrays
    n, N, r = _dims(floats)
    m = n + r
    size, mem = _layout(n, N, r)[:2]
    floats[mem : mem + _MEMORY] = 0.0
    ints[:] = 0
    st = st if st is not None else MpcState()
    for ax, (plan, sense) in enumerate(((st.plan_pitch, st.sense_pitch), (st.plan_roll, st.sense_roll))):
        p = _offsets(n, N, r, _HEADER + ax * size)[12]
        if plan is not None:
            floats[mem + _HAS_PLAN + ax] = 1.0
            floats[p : p + N] = plan
        if sense is not None:
            floats[mem + _HAS_SENSE + ax] = 1.0
            ints[ax * 2 * m : ax * 2 * m + m] = sense
    if st.rates_radps is not None:
        floats[mem + _HAS_RATES] = 1.0
        floats[mem + _RATES : mem + _RATES + 2] = st.rates_radps
    if st.ref_prev is not None:
        floats[mem + _HAS_REF] = 1.0
        floats[mem + _REF : mem + _REF + 4] = st.ref_prev
    floats[mem + _TRENDS : mem + _TRENDS + 4] = st.trends
    floats[mem + _SOLVES] = st.solves
    floats[mem + _FALLBACKS : mem + _FALLBACKS + 2] = st.fallbacks_by_axis
    floats[mem + _MAX_ITER] = st.max_iterations
    floats[mem + _STATUS : mem + _STATUS + 2] = [STATUSES.index(s) for s in st.last_status]
    if st.shadow is not None:
        floats[mem + _HAS_SHADOW] = 1.0
        floats[mem + _SHADOW : mem + _SHADOW + 6] = st.shadow
    if st.shadow_targets is not None:
        floats[mem + _HAS_TARGETS] = 1.0
        floats[mem + _TARGETS : mem + _TARGETS + 2] = st.shadow_targets
    floats[mem + _YAW_RATE] = st.yaw_rate_prev_radps
    floats[mem + _ERR_CAB : mem + _ERR_CAB + 4] = st.error_cab
    floats[mem + _ERR_CL : mem + _ERR_CL + 4] = st.error_classical
    floats[mem + _BLEND : mem + _BLEND + 2] = st.blend


def get_state(arrays: MpcArrays) -> MpcState | None:
    """The MPC's state the arrays hold (None before its first tick)."""
    floats, ints, _ = arrays
    n, N, r = _dims(floats)
    m = n + r
    size, mem = _layout(n, N, r)[:2]
    v = floats[mem : mem + _MEMORY].tolist()
    if v[_SOLVES] == 0.0 and v[_HAS_RATES] == 0.0:
        return None
    plans, senses = [], []
    for ax in range(2):
        p = _offsets(n, N, r, _HEADER + ax * size)[12]
        plans.append(tuple(floats[p : p + N].tolist()) if v[_HAS_PLAN + ax] else None)
        senses.append(tuple(ints[ax * 2 * m : ax * 2 * m + m].tolist()) if v[_HAS_SENSE + ax] else None)
    fb = (int(v[_FALLBACKS]), int(v[_FALLBACKS + 1]))
    return MpcState(
        plan_pitch=plans[0],
        plan_roll=plans[1],
        sense_pitch=senses[0],
        sense_roll=senses[1],
        rates_radps=(v[_RATES], v[_RATES + 1]) if v[_HAS_RATES] else None,
        ref_prev=tuple(v[_REF : _REF + 4]) if v[_HAS_REF] else None,
        trends=tuple(v[_TRENDS : _TRENDS + 4]),
        solves=int(v[_SOLVES]),
        fallbacks=fb[0] + fb[1],
        fallbacks_by_axis=fb,
        max_iterations=int(v[_MAX_ITER]),
        last_status=(STATUSES[int(v[_STATUS])], STATUSES[int(v[_STATUS + 1])]),
        shadow=tuple(v[_SHADOW : _SHADOW + 6]) if v[_HAS_SHADOW] else None,
        shadow_targets=tuple(v[_TARGETS : _TARGETS + 2]) if v[_HAS_TARGETS] else None,
        yaw_rate_prev_radps=v[_YAW_RATE],
        error_cab=tuple(v[_ERR_CAB : _ERR_CAB + 4]),
        error_classical=tuple(v[_ERR_CL : _ERR_CL + 4]),
        blend=tuple(v[_BLEND : _BLEND + 2]),
    )
