"""The MPC's causal tick on arrays: the targets stage the live loop's compiled chain runs for
``algorithm = "mpc"`` (:mod:`cueing.live`).

:func:`mpc_array_targets` is :func:`cueing.pipeline.mpc_targets` for a tick handed no preview (every
live tick): the same QPs (:mod:`cueing.mpc_design`), solved by the same DAQP routine, the same
guard (:func:`cueing.mpc.guard_step`), the same move onto the reachable line
(:func:`cueing.mpc.on_reachable_line`), with its designs, memory and solver data in three flat
arrays (:class:`MpcArrays`) that numba-compiled code reads and writes: the MPC's state as a
:class:`~cueing.mpc.MpcState` and its designs as NamedTuples of arrays cost more to hand across
numba's boundary than the tick itself.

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
from .mpc import AXES, GuardMemory, MpcState, axis_parameter_vectors, guard_step, on_reachable_line, trend_step
from .mpc_design import AxisDesign, axis_design
from .params import CueingParams
from .stages import kkt_yaw
from .thresholds import FORCE_UNIT_MPS2

#: the DAQP release whose C structures :func:`_structures` lays out
DAQP_VERSION = "0.11.0"

#: ``MpcState.last_status`` codes in the arrays (0: no tick yet)
STATUSES = ("", "solved", "fallback-plan", "fallback-brake")

_NP = 10  # entries of an axis's parameter vector (cueing.mpc_design)
_SCALARS = 8  # an axis's scalars: accel, angle and rate bounds, dt, false-cue accel and blocks, first rows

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
    ``r`` constraint rows): H, F, G, C, bu0, expand, scalars, f, bu, bl, bu (false cue), bl (false
    cue), x, lam, plan, and the block's end."""
    m = n + r
    H = base
    F = H + n * n
    G = F + n * _NP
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
    return H, F, G, C, bu0, E, sc, f, bu, bl, buf, blf, x, lam, plan, plan + N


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


# --- the arrays of a parameter set ----------------------------------------------------------------------------


def arrays_for(params: CueingParams, state: MpcState | None = None) -> MpcArrays:
    """The arrays of ``params``' causal designs (both axes), holding ``state`` (None: the MPC's
    first tick). LookupError when the DAQP release is not :data:`DAQP_VERSION`, or its C routine
    does not give ``daqp.solve``'s result."""
    lib = _daqp_library()
    designs = [axis_design(params, axis, 0.0) for axis in AXES]
    d0 = designs[0]
    n, N, r = d0.H.shape[0], d0.n_ticks, d0.n_rows
    if any((d.H.shape[0], d.n_ticks, d.n_rows) != (n, N, r) for d in designs):
        raise LookupError("the axes' QPs differ in shape")
    m = n + r
    size = _offsets(n, N, r)[-1]
    floats = np.zeros(4 + 2 * size + _MEMORY)
    floats[:4] = (n, N, r, m)
    ints = np.zeros(4 * m, dtype=np.int32)
    words = np.zeros(_LIVE + _AXIS_STRUCTS, dtype=np.int64)
    words[0] = ctypes.cast(lib.daqp_quadprog, ctypes.c_void_p).value
    settings = _Settings()
    lib.daqp_default_settings(ctypes.byref(settings))
    settings.iter_limit = int(params.mpc_max_iterations)
    for ax, d in enumerate(designs):
        off = _offsets(n, N, r, 4 + ax * size)
        _put_design(floats, off, d)
        H, _F, G, _C, _bu0, _E, _sc, f, bu, bl, buf, blf, x, lam, _plan, _ = off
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
    _check(arrays, designs[0], int(params.mpc_max_iterations))
    put_state(arrays, state)
    return arrays


def _put_design(floats: np.ndarray, off, d: AxisDesign) -> None:
    H, F, G, C, bu0, E, sc = off[:7]
    n, N, r = d.H.shape[0], d.n_ticks, d.n_rows
    floats[H : H + n * n] = np.ascontiguousarray(d.H).ravel()
    floats[F : F + n * _NP] = np.ascontiguousarray(d.F).ravel()
    floats[G : G + r * n] = np.ascontiguousarray(d.G).ravel()
    floats[C : C + 2 * r] = np.ascontiguousarray(d.C).ravel()
    floats[bu0 : bu0 + n + r] = np.concatenate([np.full(n, d.accel_bound), d.hi0])
    floats[E : E + N * n] = np.ascontiguousarray(d.expand).ravel()
    floats[sc : sc + _SCALARS] = (d.accel_bound, d.angle_bound, d.rate_bound, d.dt_s, d.false_cue_accel, d.false_cue_blocks, d.row_angle_first, d.row_rate_first)


def _check(arrays: MpcArrays, d: AxisDesign, iter_limit: int) -> None:
    """One solve through the C routine against ``daqp.solve`` (LookupError when they differ)."""
    import daqp

    floats, ints, words = arrays
    n, N, r = _dims(floats)
    m = n + r
    H, _F, G, _C, bu0, _E, _sc, f, bu, bl, _buf, _blf, x, lam = _offsets(n, N, r, 4)[:14]
    rng = np.random.default_rng(1)
    floats[f : f + n] = rng.normal(size=n) * 10.0
    floats[bu : bu + m] = floats[bu0 : bu0 + m]
    floats[bl : bl + m] = -floats[bu0 : bu0 + m]
    ints[m : 2 * m] = 0
    exitflag, iters = _daqp(floats, ints, words, 0, False)
    want_x, _fval, want_flag, info = daqp.solve(floats[H : H + n * n].reshape(n, n), floats[f : f + n].copy(), floats[G : G + r * n].reshape(r, n),
                                                floats[bu : bu + m].copy(), floats[bl : bl + m].copy(), np.zeros(m, dtype=np.int32), iter_limit=iter_limit)
    same = exitflag == want_flag and iters == info["iterations"] and np.array_equal(floats[x : x + n], want_x) and np.array_equal(floats[lam : lam + m], info["lam"])
    floats[f : lam + m] = 0.0
    if not same:
        raise LookupError("daqp's C routine does not give daqp.solve's result: its structures are not the ones laid out here")


def _daqp(floats, ints, words, ax: int, false_cue: bool):
    """One DAQP solve of axis ``ax`` on its work buffers (the false-cue bounds with ``false_cue``):
    the structures' images copied to where the call is made, then ``daqp_quadprog``. Returns
    ``(exitflag, iterations)``; x and lam are in the axis's buffers."""
    w = 1 + ax * _AXIS_STRUCTS
    src = w + _PROBLEM if false_cue else w
    for k in range(_PROBLEM):
        words[_LIVE + k] = words[src + k]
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
    """:func:`cueing.pipeline.mpc_targets` for a tick handed no preview, on the arrays: the
    targets stage of :func:`cueing.chain.tick` (``context``: the :class:`MpcArrays`' three arrays
    and the drives' parameters). Returns ``(context, onset, targets, cases, ahead, goals)``."""
    floats, ints, words, drive = context
    angles, rates, motors = state.angles, state.rates, state.motors
    yaw, case_y = kkt_yaw(params, angles, classical[0])
    pitch, roll, case_p, case_r = _mpc_tick(params, floats, ints, words, ref, angles, rates, (classical[1], classical[2]), lowpass_force)
    targets = (yaw, pitch, roll)
    if params.motor_speed_limit_radps > 0.0 and params.motor_accel_limit_radps2 > 0.0:
        targets = on_reachable_line(targets, angles, motors.m_rad[1], motors.speed_radps[1], drive)[0]
    return context, state.onset, targets, (case_y, case_p, case_r), None, None


def _mpc_tick(params, floats, ints, words, ref, angles, rates, b, lp_f):
    """:func:`cueing.mpc.mpc_step` with no preview on the arrays (the memory updated in place):
    ``(target_pitch, target_roll, case_pitch, case_roll)``."""
    n, N, r = _dims(floats)
    size = _offsets(n, N, r)[-1]
    mem = 4 + 2 * size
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
    ok_p, status_p, acc_p, case_p, it_p = _solve_axis(floats, ints, words, 0, s_pitch, iters)
    ok_r, status_r, acc_r, case_r, it_r = _solve_axis(floats, ints, words, 1, s_roll, iters)
    _, pitch, roll = angles
    running = floats[mem + _HAS_SHADOW] != 0.0
    if params.mpc_guard_window_s > 0.0:
        memory = GuardMemory(
            (floats[mem + _SHADOW], floats[mem + _SHADOW + 1], floats[mem + _SHADOW + 2], floats[mem + _SHADOW + 3], floats[mem + _SHADOW + 4], floats[mem + _SHADOW + 5]),
            (floats[mem + _TARGETS], floats[mem + _TARGETS + 1]),
            floats[mem + _YAW_RATE],
            ref_prev,
            (floats[mem + _ERR_CAB], floats[mem + _ERR_CAB + 1], floats[mem + _ERR_CAB + 2], floats[mem + _ERR_CAB + 3]),
            (floats[mem + _ERR_CL], floats[mem + _ERR_CL + 1], floats[mem + _ERR_CL + 2], floats[mem + _ERR_CL + 3]),
            (floats[mem + _BLEND], floats[mem + _BLEND + 1]),
        )
        shadow, yaw_rate, e_cab, e_cl, blend, track, aimed = guard_step(params, memory, running, have_ref, floats[mem + _HAS_TARGETS] != 0.0, angles, rates, a_prev, b)
        least = params.mpc_guard_least_blend  # at least this much of the MPC's own (cueing.mpc.mpc_step)
        w_p, w_r = blend
        if least > 0.0:
            w_p, w_r = 1.0 - (1.0 - w_p) * (1.0 - least), 1.0 - (1.0 - w_r) * (1.0 - least)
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


def _solve_axis(floats, ints, words, ax: int, s, iter_limit: int):
    """:func:`cueing.mpc.solve_axis` with no preview on axis ``ax``'s arrays (its plan and active
    set updated in place): ``(ok, status code, acceleration, case, iterations)``."""
    n, N, r = _dims(floats)
    m = n + r
    size = _offsets(n, N, r)[-1]
    _H, F, _G, C, bu0, E, sc, f, bu, bl, buf, blf, x, lam, plan, _ = _offsets(n, N, r, 4 + ax * size)
    accel_bound, angle_bound, rate_bound, dt = floats[sc], floats[sc + 1], floats[sc + 2], floats[sc + 3]
    false_cue_accel, false_cue_blocks = floats[sc + 4], int(floats[sc + 5])
    row_angle_first, row_rate_first = int(floats[sc + 6]), int(floats[sc + 7])
    mem = 4 + 2 * size
    for i in range(n):
        acc = 0.0
        for j in range(_NP):
            acc += floats[F + i * _NP + j] * s[j]
        floats[f + i] = acc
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
            exitflag, iters = _daqp(floats, ints, words, ax, True)
            limited = exitflag >= 1 and _finite(floats, x, n)
    ok = limited
    if not limited:  # no limit, or it cannot be met with the bounds: the plain problem
        exitflag, iters = _daqp(floats, ints, words, ax, False)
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


def put_state(arrays: MpcArrays, st: MpcState | None) -> None:
    """``st`` (None: the MPC's first tick) into the arrays' memory, plans and active sets."""
    floats, ints, _ = arrays
    n, N, r = _dims(floats)
    m = n + r
    off = _offsets(n, N, r)
    mem = 4 + 2 * off[-1]
    floats[mem : mem + _MEMORY] = 0.0
    ints[:] = 0
    st = st if st is not None else MpcState()
    for ax, (plan, sense) in enumerate(((st.plan_pitch, st.sense_pitch), (st.plan_roll, st.sense_roll))):
        p = 4 + ax * off[-1] + off[14]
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
    off = _offsets(n, N, r)
    mem = 4 + 2 * off[-1]
    v = floats[mem : mem + _MEMORY].tolist()
    if v[_SOLVES] == 0.0 and v[_HAS_RATES] == 0.0:
        return None
    plans, senses = [], []
    for ax in range(2):
        p = 4 + ax * off[-1] + off[14]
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
