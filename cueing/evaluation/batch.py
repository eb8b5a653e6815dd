"""Fast offline evaluation: the cue error of many parameter sets over many flights.

:func:`evaluate` returns, for each parameter set and each flight, the threshold-normalised RMS
error at the head per cue axis (fx, fy, p, q, r), exactly what :mod:`cueing.evaluation.metrics`
computes from :func:`cueing.pipeline.simulate`'s frames (:func:`evaluate_by_simulation` is that
definition, and the fallback); :func:`evaluate_scores` adds whether each run kept within the
platform bounds (:func:`bounds_held` of the commanded pose, the limiter's promise; the cues are
those of the realised cab, the drives'). It is faster in two ways, neither of which is a second
copy of an equation:

1. **The reference is presented once per flight.** The resampler does not depend on the
   cueing parameters except its mode, the tick and the stale timeout, so every candidate that
   shares them shares one pass of :func:`cueing.resample.push` / :func:`cueing.resample.read`
   (:func:`presented_reference`, cached by the flight's content across calls).
2. **The stages are compiled.** With numba (a dependency of the package), the
   per-tick loop and the very stage functions of :mod:`cueing.stages` (and the functions they
   call in :mod:`cueing.limits`, :mod:`cueing.roma`, :mod:`cueing.filters`,
   :mod:`kinematics.drive_limits` and :func:`kinematics.head.head_cues`) are compiled from their
   own code (:mod:`cueing.compiled`: each function copied with its module globals, the functions it
   calls swapped for their compiled copies, ``math.hypot`` for ``hypot_rounded``, which
   rounds as CPython's does, and handed to ``numba.njit``). Without numba (not importable, or
   it fails to compile: a warning says so) the same loop runs as plain Python. Only the per-tick
   :class:`~cueing.types.CueFrame` is skipped; the motors are tracked (the azimuth gate and the
   drive stage need them).

The loop (:func:`_run_flight`) runs :func:`cueing.chain.tick`, the very tick
:func:`cueing.pipeline.step` runs, for a feed that is never stale (no second wiring of the
stages); everything it does not cover runs through ``simulate`` instead, so the
result is always the same: ``algorithm = "mpc"``, a flight whose feed goes stale at any tick
(a gap longer than ``stale_timeout_s``, or ticks before its first sample), and parameters with
fields this module was not written for (a stage added to the chain is not silently skipped: see
:data:`COVERED_FIELDS`). ``tests/test_batch_eval.py`` holds the two
paths equal on random parameters and signals, ``tests/test_chain.py`` tick by tick.

The caches (presented references by flight content, prepared candidates by their parameters)
are bounded and thread-safe; the compiled loop releases the GIL. numba compiles the loop on first
use (about 12 s of CPU with the drive stage) and keeps it on disk (:func:`cueing.compiled.cache_dir`, a folder
named by the source of every module compiled along, so that a change in any of them compiles
afresh): a later process loads it in well under a second.
"""

from __future__ import annotations

import hashlib
import math
import threading
import warnings
from collections import OrderedDict
from dataclasses import fields
from typing import Callable, NamedTuple, Sequence

import numpy as np

from .. import resample as rs
from ..chain import ChainState, algorithm_code, at_home, kkt_targets, tick
from ..compiled import _compiled, cache_dir, coefficients_tuple, compile_chain_function, hypot_rounded, params_tuple  # noqa: F401  (re-exported)
from ..params import CueingParams
from ..pipeline import design, drive_params, simulate
from ..resample import MotionRow
from ..stages import washout_steady_state
from ..types import MotionSample
from . import metrics

#: the order of the last axis of :func:`evaluate`'s result
AXES = metrics.CUE_AXES

#: the CueingParams fields the compiled loop was written against. A field outside this set (a
#: new stage's switch or limits) sends every run through ``simulate`` until the loop covers it.
COVERED_FIELDS = frozenset(
    {
        "algorithm", "onset_mode", "resampler", "dt_s", "head_offset_m",
        "yaw_bound_rad", "pitch_bound_rad", "roll_bound_rad",
        "yaw_rate_bound_radps", "pitch_rate_bound_radps", "roll_rate_bound_radps",
        "yaw_accel_bound_radps2", "pitch_accel_bound_radps2", "roll_accel_bound_radps2",
        "software_bound_fraction", "tilt_rate_limit_radps", "tilt_accel_limit_radps2",
        "yaw_indifference_radps", "sf_highpass_radps", "sf_highpass_damping",
        "tilt_lowpass_radps", "tilt_lowpass_damping", "rot_highpass_pitch_roll_radps",
        "rot_highpass_yaw_radps", "rot_angle_washout_radps", "tilt_scale", "onset_gain_kp",
        "onset_decay_ke", "onset_washout_radps", "onset_washout_damping", "onset_envelope_s",
        "stale_timeout_s", "awf_epsilon_rad",
        # the playout buffer (the resampler's own push/read take them: presented_reference)
        "playout_max_s", "playout_window_s", "playout_quantile", "playout_shrink_per_s",
        # the drive stage (kinematics.drive_limits, its limits from these two) and the azimuth gate
        "motor_speed_limit_radps", "motor_accel_limit_radps2", "azimuth_gate_max_s",
        "drive_azimuth_share", "drive_lookahead_s", "drive_line_window_s", "drive_line_ahead_s",
        "drive_entry_accel_radps2", "drive_tilt_accel_share", "drive_preposition_speed_radps",
        # the rig's name is shown, never used in the numerics
        "rig_name",
        # the MPC's own (algorithm = "mpc" always runs through simulate)
        "mpc_horizon_s", "mpc_preview_s", "mpc_moves", "mpc_weight_force", "mpc_weight_rate",
        "mpc_weight_angle", "mpc_weight_accel", "mpc_weight_jerk", "mpc_prediction_decay_s",
        "mpc_rate_prediction_decay_s", "mpc_terminal_s", "mpc_trend_s", "mpc_trend_filter_s",
        "mpc_false_cue_mps2", "mpc_false_cue_s", "mpc_bound_margin", "mpc_max_iterations",
        "mpc_preview_weight_rate", "mpc_guard_window_s", "mpc_guard_bias", "mpc_guard_margin",
        "mpc_guard_floor", "mpc_guard_track_radps", "mpc_guard_blend_s", "mpc_guard_least_blend",
        "mpc_guard_pull_max_radps2",
    }
)

#: algorithms the compiled loop runs
FAST_ALGORITHMS = ("classical", "roma")


# --- the definition (and the fallback) -------------------------------------------------------------


def evaluate_by_simulation(params: CueingParams, samples: Sequence[MotionSample], *, t_start_s: float | None = None, t_end_s: float | None = None) -> np.ndarray:
    """The threshold-normalised RMS error per cue axis (fx, fy, p, q, r) of one run, as ``polarstar
    compare`` scores it: :func:`cueing.pipeline.simulate`, its frames' cue columns, and
    :func:`cueing.evaluation.metrics.normalised_rms_error`."""
    return score_by_simulation(params, samples, t_start_s=t_start_s, t_end_s=t_end_s)[0]


def score_by_simulation(params: CueingParams, samples: Sequence[MotionSample], *, t_start_s: float | None = None, t_end_s: float | None = None) -> tuple[np.ndarray, bool]:
    """:func:`evaluate_by_simulation`, and whether the run kept within the platform bounds
    (:func:`bounds_held` of the frames' *commanded* cab angles, rates and accelerations, the
    platform limiter's promise, as :mod:`cueing.evaluation.optimum` checks it; the cues are those
    of the realised cab, the drives')."""
    _, frames = simulate(params, samples, t_start_s=t_start_s, t_end_s=t_end_s)
    cols = metrics.columns_from_frames(frames)
    e = metrics.normalised_rms_error(*(np.column_stack([cols[c] for c in names]) for names in (metrics.REF_F_COLUMNS, metrics.REF_OMEGA_COLUMNS, metrics.CAB_F_COLUMNS, metrics.CAB_OMEGA_COLUMNS)))
    held = bounds_held(params, *(np.array([getattr(fr, name) for fr in frames]).reshape(-1, 3) for name in ("cab_cmd_rad", "cab_cmd_rate_radps", "cab_cmd_accel_radps2")))
    return np.array([e[ax] for ax in AXES]), held


def bounds_held(params: CueingParams, angles_rad: np.ndarray, rates_radps: np.ndarray, accels_radps2: np.ndarray) -> bool:
    """Whether every tick's cab angle, rate and acceleration (n, 3 each: yaw, pitch, roll) is within
    the platform bounds, to 1e-9 (angles, rates) and 1e-6 (accelerations, a difference of rates)."""
    return bool(
        np.all(np.abs(angles_rad) <= np.array(params.angle_bounds_rad) + 1e-9)
        and np.all(np.abs(rates_radps) <= np.array(params.rate_bounds_radps) + 1e-9)
        and np.all(np.abs(accels_radps2) <= np.array(params.accel_bounds_radps2) + 1e-6)
    )


# --- the reference each tick presents (shared by every candidate) ----------------------------------


class Reference(NamedTuple):
    """What the resampler presents at each tick of a run: ``rows`` (n, 7) of ``MotionRow`` fields
    (t, fx, fy, fz, p, q, r) and whether the feed was stale at any tick (then ``rows`` is empty:
    that run goes through ``simulate``)."""

    rows: np.ndarray
    any_stale: bool


def presented_reference(params: CueingParams, samples: Sequence[MotionSample], t_start_s: float | None = None, t_end_s: float | None = None) -> Reference:
    """The resampler's reading at every tick of ``simulate(params, samples, ...)``: the same tick
    grid and delivery (each sample at the first tick at or after its time) as
    :func:`cueing.pipeline.iter_ticks`, the same :func:`cueing.resample.push` and
    :func:`~cueing.resample.read`, and the same staleness rule as :func:`cueing.pipeline.step`.
    Depends on ``params`` through ``resampler``, ``dt_s``, ``stale_timeout_s`` and the playout
    buffer's ``playout_*`` fields (:data:`REFERENCE_FIELDS`) only."""
    n_samples = len(samples)
    if n_samples == 0 and t_start_s is None:
        return Reference(np.empty((0, 7)), False)
    t0 = samples[0].t_s if t_start_s is None else t_start_s
    dt = params.dt_s
    t_end = t_end_s if t_end_s is not None else (samples[-1].t_s if n_samples else t0)
    n_ticks = int(math.floor((t_end - t0) / dt + 1e-9)) + 1
    t0_ns, dt_ns = round(t0 * 1e9), round(dt * 1e9)
    mode, timeout = params.resampler, params.stale_timeout_s
    rows = np.empty((max(n_ticks, 0), 7))
    resampler = rs.ResamplerState()
    push, read, of = rs.push, rs.read, MotionRow.of
    j = 0
    for k in range(n_ticks):
        t = (t0_ns + k * dt_ns) / 1e9
        while j < n_samples and samples[j].t_s <= t + 1e-9:
            resampler = push(resampler, t, of(samples[j]), params)
            j += 1
        resampler, ref = read(resampler, t, mode, params)
        last = resampler.last_arrival_tick_s
        if ref is None or last is None or (t - last) > timeout:
            return Reference(np.empty((0, 7)), True)
        rows[k] = ref
    return Reference(rows, False)


def _flight_digest(samples: Sequence[MotionSample]) -> bytes:
    a = np.array([(s.t_s, *s.specific_force_body_mps2, *s.omega_body_radps) for s in samples], dtype=float)
    return hashlib.blake2b(a.tobytes(), digest_size=16).digest() + len(samples).to_bytes(8, "little")


#: the fields of the parameters the presented reference depends on (the cache key)
REFERENCE_FIELDS = ("resampler", "dt_s", "stale_timeout_s", "playout_max_s", "playout_window_s", "playout_quantile", "playout_shrink_per_s")

_REFERENCE_CACHE: "OrderedDict[tuple, Reference]" = OrderedDict()
_REFERENCE_CACHE_SIZE = 256


def _reference(params: CueingParams, samples, digest: bytes, t_start_s, t_end_s) -> Reference:
    """:func:`presented_reference`, remembered by the flight's content (a tuning loop scores the
    same flights again and again)."""
    key = (digest, *(getattr(params, f) for f in REFERENCE_FIELDS), t_start_s, t_end_s)
    return _remember(_REFERENCE_CACHE, _REFERENCE_CACHE_SIZE, key, lambda: presented_reference(params, samples, t_start_s, t_end_s))


_CACHE_LOCK = threading.Lock()


def _remember(cache: OrderedDict, size: int, key, make: Callable):
    """``cache[key]``, made by ``make()`` when absent; the least recently used beyond ``size``
    are forgotten (thread-safe: a pool of threads may share the caches)."""
    with _CACHE_LOCK:
        hit = cache.get(key)
        if hit is not None:
            cache.move_to_end(key)
            return hit
    value = make()
    with _CACHE_LOCK:
        cache[key] = value
        while len(cache) > size:
            cache.popitem(last=False)
    return value


# --- the loop: cueing.chain.tick over a feed that is never stale -----------------------------------


def _run_flight(params, c, drive, algorithm, ref, state, cab):
    """Step the chain (:func:`cueing.chain.tick` with :func:`cueing.chain.kkt_targets`, the very
    composition :func:`cueing.pipeline.step` runs on a live feed) over the presented reference
    ``ref`` (n, 7) from ``state`` (a :class:`cueing.chain.ChainState`); write per tick into
    ``cab`` (n, 24): the cues at the head (fx, fy, fz, p, q, r), the realised cab's angles, rates
    and accelerations (what the motors give, each yaw, pitch, roll), then the commanded ones (the
    platform limiter's). ``params``: the parameters' fields as a NamedTuple (attribute access as
    on :class:`CueingParams`), ``c`` the designed washout (:func:`cueing.pipeline.design`,
    Biquads as NamedTuples), ``drive`` the drive stage's parameters
    (:func:`cueing.pipeline.drive_params`, as a NamedTuple when compiled), ``algorithm``
    :func:`cueing.chain.algorithm_code`'s. Only the frame is skipped."""
    for k in range(len(ref)):
        r = ref[k]
        row = MotionRow(r[0], r[1], r[2], r[3], r[4], r[5], r[6])
        algorithm, state, o = tick(params, c, drive, state, row, kkt_targets, algorithm)
        (f_cab, w_cab), (cmd, cmd_rates, cmd_accels), realised = o.cues, o.command, o.drive
        out = cab[k]
        out[0], out[1], out[2] = f_cab
        out[3], out[4], out[5] = w_cab
        out[6], out[7], out[8] = realised.attitude_rad
        out[9], out[10], out[11] = realised.attitude_rate_radps
        out[12], out[13], out[14] = realised.attitude_accel_radps2
        out[15], out[16], out[17] = cmd
        out[18], out[19], out[20] = cmd_rates
        out[21], out[22], out[23] = cmd_accels


def _start(c, ref: np.ndarray) -> ChainState:
    """The chain's state at a run's first tick: at home, the washout filters in steady state on
    the first reference row (as :func:`cueing.pipeline.step` primes them)."""
    return at_home(washout_steady_state(c, MotionRow(*ref[0].tolist())))


# --- the compiled loop -------------------------------------------------------------------------------

_FAST: dict = {}


def _compiled_loop() -> Callable | None:
    """The compiled :func:`_run_flight` (numba: compiled on first use, or loaded from the disk
    cache), or None when numba is not installed."""
    if "loop" not in _FAST:
        _FAST["loop"] = compile_chain_function(_run_flight)
    return _FAST["loop"]


def fast_path_covers(params: CueingParams) -> bool:
    """Whether :func:`evaluate` runs ``params`` through the loop here (else ``simulate``)."""
    return params.algorithm in FAST_ALGORITHMS and {f.name for f in fields(params)} <= COVERED_FIELDS


def cues_at_head(params: CueingParams, reference: Reference, *, compiled: bool | None = None) -> np.ndarray:
    """The cab's cues at the head and its motion per tick over a presented reference
    (:func:`presented_reference`, not stale), as ``simulate`` gives them in its frames: (n, 24),
    fx, fy, fz (m/s^2), p, q, r (rad/s), then the realised cab's angles, rates and accelerations
    (yaw, pitch, roll each: the frames' ``cab_*``), then the commanded ones (``cab_cmd_*``).
    ``compiled``: None = compiled when numba is installed; False = the plain-Python loop."""
    if not fast_path_covers(params):
        raise ValueError(f"the fast path does not cover these parameters (algorithm {params.algorithm!r})")
    if reference.any_stale:
        raise ValueError("the feed goes stale in this run: use simulate")
    return _candidate(params, compiled).cues(reference)


_COLUMNS = 24


class _Candidate:
    """One parameter set made ready for the loop once (the filter design, the tuples compiled
    code reads), then run over any number of flights."""

    def __init__(self, params: CueingParams, compiled: bool | None):
        if compiled and _compiled_loop() is None:
            raise RuntimeError("numba is not installed: the compiled loop is not available")
        self.compiled = compiled
        self.code = algorithm_code(params.algorithm, params.onset_mode)
        self.params, self.coefficients = params, design(params)
        self.drive = drive_params(params)
        self.compiled_args: tuple | None = None

    def cues(self, reference: Reference) -> np.ndarray:
        n = reference.rows.shape[0]
        cab = np.empty((n, _COLUMNS))
        if n == 0:
            return cab
        loop = _compiled_loop() if self.compiled is not False else None
        if loop is not None:
            if self.compiled_args is None:
                self.compiled_args = (params_tuple(self.params), coefficients_tuple(self.coefficients), params_tuple(self.drive))
            try:
                loop(*self.compiled_args, self.code, reference.rows, _start(self.coefficients, reference.rows), cab)
                return cab
            except Exception as exc:  # numba's compile errors (a numba release that cannot type a stage)
                if type(exc).__module__.split(".")[0] != "numba":
                    raise
                warnings.warn(f"the compiled evaluation loop failed to compile ({type(exc).__name__}); running it as plain Python", RuntimeWarning, stacklevel=2)
                _FAST["loop"] = None
        rows = [MotionRow(*r) for r in reference.rows.tolist()]
        out = [[0.0] * _COLUMNS for _ in range(n)]
        _run_flight(self.params, self.coefficients, self.drive, self.code, rows, _start(self.coefficients, reference.rows), out)
        cab[:] = out
        return cab


def _score(params: CueingParams, reference: Reference, cab: np.ndarray) -> tuple[np.ndarray, bool]:
    rows = reference.rows
    e = metrics.normalised_rms_error(rows[:, 1:4], rows[:, 4:7], cab[:, 0:3], cab[:, 3:6])
    # the cues are the realised cab's; the bounds are the commanded pose's (the limiter's promise)
    return np.array([e[ax] for ax in AXES]), bounds_held(params, cab[:, 15:18], cab[:, 18:21], cab[:, 21:24])


_CANDIDATES: "OrderedDict[tuple, _Candidate]" = OrderedDict()


def _candidate(params: CueingParams, compiled: bool | None) -> _Candidate:
    """A :class:`_Candidate`, remembered for a while (a caller scoring one flight per call, as a
    pool of workers does, designs each candidate's filters once, not once per flight)."""
    return _remember(_CANDIDATES, 64, (params, compiled), lambda: _Candidate(params, compiled))


# --- the interface ------------------------------------------------------------------------------------


def _per_flight(value, n: int, name: str) -> list:
    if value is None or isinstance(value, (int, float)):
        return [value] * n
    values = list(value)
    if len(values) != n:
        raise ValueError(f"{name}: {len(values)} values for {n} flights")
    return values


class Scores(NamedTuple):
    """:func:`evaluate_scores`: ``errors`` (candidates, flights, 5) as :func:`evaluate` returns
    them, and ``bounds_held`` (candidates, flights): whether each run kept within the platform
    bounds (:func:`bounds_held`)."""

    errors: np.ndarray
    bounds_held: np.ndarray


def evaluate(
    params_list: Sequence[CueingParams],
    flights: Sequence[Sequence[MotionSample]],
    *,
    t_start_s: float | Sequence[float | None] | None = None,
    t_end_s: float | Sequence[float | None] | None = None,
    compiled: bool | None = None,
) -> np.ndarray:
    """The threshold-normalised RMS error at the head per cue axis, shape
    ``(len(params_list), len(flights), 5)``, axes :data:`AXES` (fx, fy, p, q, r): equal to
    :func:`evaluate_by_simulation` of each pair. ``t_start_s`` / ``t_end_s``: one value for every
    flight or one per flight (None: the flight's first / last sample), as ``simulate`` takes them.
    ``compiled``: None = the compiled loop when numba is installed, False = never (plain Python).

    Runs the candidates the fast path covers (:func:`fast_path_covers`: classical and ROMA) on
    the compiled loop, sharing each flight's presented reference among them; the others (MPC),
    and any flight whose feed goes stale, through ``simulate``."""
    return evaluate_scores(params_list, flights, t_start_s=t_start_s, t_end_s=t_end_s, compiled=compiled).errors


def evaluate_scores(
    params_list: Sequence[CueingParams],
    flights: Sequence[Sequence[MotionSample]],
    *,
    t_start_s: float | Sequence[float | None] | None = None,
    t_end_s: float | Sequence[float | None] | None = None,
    compiled: bool | None = None,
) -> Scores:
    """:func:`evaluate`, with whether each run kept within the platform bounds (equal to
    :func:`score_by_simulation` of each pair)."""
    params_list = list(params_list)
    n_flights = len(flights)
    starts = _per_flight(t_start_s, n_flights, "t_start_s")
    ends = _per_flight(t_end_s, n_flights, "t_end_s")
    errors = np.empty((len(params_list), n_flights, len(AXES)))
    held = np.empty((len(params_list), n_flights), dtype=bool)
    digests: list[bytes | None] = [None] * n_flights
    for i, params in enumerate(params_list):
        candidate = _candidate(params, compiled) if fast_path_covers(params) else None
        for j, samples in enumerate(flights):
            if candidate is not None:
                if digests[j] is None:
                    digests[j] = _flight_digest(samples)
                reference = _reference(params, samples, digests[j], starts[j], ends[j])
                if not reference.any_stale and reference.rows.shape[0] > 0:
                    errors[i, j], held[i, j] = _score(params, reference, candidate.cues(reference))
                    continue
            errors[i, j], held[i, j] = score_by_simulation(params, samples, t_start_s=starts[j], t_end_s=ends[j])
    return Scores(errors, held)
