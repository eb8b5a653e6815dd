"""Tuning a cueing algorithm's parameters to flights: the numeric core of ``polarstar tune``.

Pure (no executor, no clock, no files): the command (app/commands/tune.py) hands in how a batch
of candidates is evaluated (local processes or a Dask cluster) and keeps the evaluated points.

- :data:`TUNABLES`: per algorithm, the parameters the tune moves and their ranges (each inside
  :class:`~cueing.params.CueingParams`' validated range; tested). The optimiser works on the unit
  cube; a ``log`` parameter is spread evenly in its logarithm.
- :func:`flight_errors`: the threshold-normalised RMS error per cue axis (fx, fy, p, q, r) at the
  head of one run, exactly as ``compare``'s limit table computes it.
- :func:`scored_axes`: the axes a flight scores (``compare``'s rule: fx, fy, p, q, each only when
  its cue pair, longitudinal fx/q or lateral fy/p, is above a perception threshold somewhere in the
  flight's reference).
- :func:`objective`: the geometric mean of the scored errors over axes and flights (each raised to
  the metrics' floor first): ``compare``'s "all" geomean.
- :func:`split_flights`: the fitting set and the held-out set (deterministic; see its docstring).
- :func:`tune`: seeded ask/evaluate/tell with a maintained optimiser (:data:`OPTIMISERS`); points
  already evaluated (``cache``, as a resumed run reloads them) are replayed, not re-evaluated. The
  result is the best evaluated point, the start point included, so a tune never scores worse than
  its start on the fitting set.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from . import metrics
from .optimum import SCORED_AXES, _errors_of_frames, _bounds_held, _pair_excited, optimum
from ..params import CueingParams
from ..pipeline import simulate
from ..types import MotionSample

#: the five cue axes of an error row, in order
AXES = metrics.CUE_AXES


# --- the parameter table ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Tunable:
    """One tuned parameter: its CueingParams field, range and spacing (``log``: even in log)."""

    name: str
    lo: float
    hi: float
    log: bool = False

    def value(self, u: float) -> float:
        """The parameter's value at ``u`` in [0, 1] (clipped)."""
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            return float(math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))))
        return float(self.lo + u * (self.hi - self.lo))

    def unit(self, v: float) -> float:
        """Where ``v`` sits in [0, 1] (clipped to the range)."""
        v = min(self.hi, max(self.lo, float(v)))
        if self.log:
            return (math.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)


_D = math.radians
_CLASSICAL = (
    Tunable("sf_highpass_radps", 0.5, 10.0, log=True),
    Tunable("sf_highpass_damping", 0.4, 2.0),
    Tunable("tilt_lowpass_radps", 0.5, 15.0, log=True),
    Tunable("tilt_lowpass_damping", 0.4, 2.0),
    Tunable("tilt_scale", 0.2, 1.0),
    Tunable("tilt_rate_limit_radps", _D(1.0), _D(10.0), log=True),
    Tunable("rot_highpass_pitch_roll_radps", 0.05, 5.0, log=True),
    Tunable("rot_angle_washout_radps", 0.0, 3.0),
)

#: algorithm -> the parameters its tune moves (yaw is not scored, so no yaw parameter is tuned)
TUNABLES: dict[str, tuple[Tunable, ...]] = {
    "classical": _CLASSICAL,
    "roma": _CLASSICAL
    + (
        Tunable("onset_gain_kp", 1.0, 100.0, log=True),
        Tunable("onset_decay_ke", 0.5, 20.0, log=True),
        Tunable("onset_washout_radps", 0.5, 10.0, log=True),
        Tunable("onset_envelope_s", 0.0, 3.0),
    ),
    "mpc": (
        Tunable("mpc_weight_rate", 0.1, 10.0, log=True),
        Tunable("mpc_weight_angle", 0.0, 2.0),
        Tunable("mpc_weight_accel", 0.0, 1.0),
        Tunable("mpc_weight_jerk", 1e-4, 1.0, log=True),
        Tunable("mpc_false_cue_mps2", 0.05, 1.0, log=True),
        Tunable("mpc_terminal_s", 0.0, 2.0),
    ),
}


def params_at(base: CueingParams, table: Sequence[Tunable], u: Sequence[float]) -> CueingParams:
    """``base`` with the table's parameters at unit coordinates ``u``."""
    return base.replace(**{t.name: t.value(x) for t, x in zip(table, u)})


def unit_of(params: CueingParams, table: Sequence[Tunable]) -> np.ndarray:
    """The unit coordinates of ``params`` (values outside a range are clipped to it)."""
    return np.array([t.unit(getattr(params, t.name)) for t in table])


def values_of(params: CueingParams, table: Sequence[Tunable]) -> dict[str, float]:
    return {t.name: getattr(params, t.name) for t in table}


def point_key(values: Mapping[str, float]) -> str:
    """The identity of an evaluated point: its exact values (JSON floats round-trip exactly)."""
    return json.dumps({k: float(v) for k, v in sorted(values.items())})


# --- flights, scoring, split ---------------------------------------------------------------------


@dataclass(frozen=True)
class Flight:
    """A flight to tune on: a name, its kind (which suite or folder it came from), its samples,
    and whether it is held out (``None``: decided by :func:`split_flights`' rule)."""

    name: str
    kind: str
    samples: tuple[MotionSample, ...]
    held_out: bool | None = None

    @property
    def duration_s(self) -> float:
        """The flight's length (what a run of it costs, roughly)."""
        return float(self.samples[-1].t_s - self.samples[0].t_s) if self.samples else 0.0

    @property
    def digest(self) -> str:
        """A hash of the samples (the evaluated-points file names the flights it was made on)."""
        h = hashlib.sha256()
        for s in self.samples:
            h.update(np.array([s.t_s, *s.specific_force_body_mps2, *s.omega_body_radps], dtype=float).tobytes())
        return h.hexdigest()[:16]


#: the built-in suite's held-out flights: the two long ones that mix every kind of cue (the 120 s
#: aerobatic flight, random flight); the fitting set holds every kind on its own (the onset
#: suite, the manoeuvre suite's steps, pulses and sustained coordinated turns): docs/tune.md
BUILTIN_HELD_OUT = ("aerobatic", "random")


def builtin_flights(*, duration_scale: float = 1.0) -> list[Flight]:
    """The built-in suite: the aerobatic flight, the onset suite and the manoeuvre suite, split
    as :data:`BUILTIN_HELD_OUT` says."""
    from .optimum import manoeuvre_suite
    from .scenarios import aerobatic, onset_suite

    out = [Flight("aerobatic", "aerobatic", tuple(aerobatic()), True)]
    out += [Flight(n, "onset", tuple(s), False) for n, s in onset_suite().items()]
    out += [Flight(n, "manoeuvre", tuple(s), n in BUILTIN_HELD_OUT) for n, s in manoeuvre_suite(duration_scale=duration_scale).items()]
    return out


def split_flights(flights: Sequence[Flight]) -> tuple[list[Flight], list[Flight]]:
    """``(fitting, held_out)``. A flight that says (``held_out`` True/False) goes where it says
    (the built-in suite). The others, in name order, hold out every third one (the 3rd, 6th, ...),
    and the second when there are only two; a single flight is fitted and nothing is held out."""
    fixed_fit = [f for f in flights if f.held_out is False]
    fixed_held = [f for f in flights if f.held_out is True]
    free = sorted((f for f in flights if f.held_out is None), key=lambda f: f.name)
    if len(free) == 2:
        held_idx = {1}
    else:
        held_idx = {i for i in range(len(free)) if i % 3 == 2}
    fit = fixed_fit + [f for i, f in enumerate(free) if i not in held_idx]
    held = fixed_held + [f for i, f in enumerate(free) if i in held_idx]
    if not fit and held:  # everything marked held out: fit on them (nothing is held out)
        fit, held = held, []
    return fit, held


def flight_errors(params: CueingParams, samples: Sequence[MotionSample], budget_s: float = 0.0) -> tuple[np.ndarray, bool]:
    """One run: threshold-normalised RMS error per axis (fx, fy, p, q, r) and whether every
    platform bound (angle, rate, acceleration) held on every tick. ``budget_s`` > 0: the run of a
    live link with that latency budget, scored honestly (:func:`cueing.evaluation.latency.budget_frames`,
    the cab late by the budget against the undelayed aircraft)."""
    if budget_s > 0.0:
        from .latency import budget_frames, delayed_errors

        frames = budget_frames(params, samples, budget_s)
        e = delayed_errors(params, frames, budget_s)
        return np.array([e[a] for a in AXES]), _bounds_held(params, frames)
    _, frames = simulate(params, samples)
    e = _errors_of_frames(frames)
    return np.array([e[a] for a in AXES]), _bounds_held(params, frames)


def _evaluate_fallback(params_list: Sequence[CueingParams], flights: Sequence, **_: object) -> np.ndarray:
    """(candidates, flights, 5) threshold-normalised RMS per axis at the head: ``simulate`` and
    the metrics, one run at a time. The fallback until the fast batch evaluator is there."""
    out = np.empty((len(params_list), len(flights), len(AXES)))
    for i, p in enumerate(params_list):
        for j, fl in enumerate(flights):
            out[i, j] = flight_errors(p, fl.samples if isinstance(fl, Flight) else fl)[0]
    return out


try:  # the fast evaluator (cueing/evaluation/batch.py) when it is there: the same numbers, sooner
    from .batch import evaluate  # type: ignore[attr-defined]
except ImportError:
    evaluate = _evaluate_fallback


def evaluate_flights(params_list: Sequence[CueingParams], flights: Sequence[Flight], budget_s: float = 0.0) -> np.ndarray:
    """:func:`evaluate` on :class:`Flight` objects: (candidates, flights, 5); with a latency
    budget, :func:`flight_errors`' honest score of each run."""
    if budget_s > 0.0:
        return np.array([[flight_errors(p, f.samples, budget_s)[0] for f in flights] for p in params_list], dtype=float).reshape(len(params_list), len(flights), len(AXES))
    return np.asarray(evaluate(list(params_list), [f.samples for f in flights]), dtype=float)


@dataclass(frozen=True)
class FlightLimit:
    """A flight's physical limit (the full-preview optimum's error per axis) and the axes it scores."""

    errors: tuple[float, ...]
    scored: tuple[bool, ...]


def _scored_of_reference(ref_f_mps2: np.ndarray, ref_omega_radps: np.ndarray) -> tuple[bool, ...]:
    return tuple(a in SCORED_AXES and _pair_excited(a, ref_f_mps2, ref_omega_radps) for a in AXES)


def scored_axes(params: CueingParams, samples: Sequence[MotionSample]) -> tuple[bool, ...]:
    """Which of the five axes a flight scores, from its reference as the pipeline resamples it
    (``compare``'s rule; the same as :func:`flight_limit`'s, without the optimum)."""
    _, frames = simulate(params.replace(algorithm="classical"), samples)
    cols = metrics.columns_from_frames(frames)
    rf = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
    rw = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
    return _scored_of_reference(rf, rw)


def flight_limit(params: CueingParams, samples: Sequence[MotionSample], budget_s: float = 0.0) -> FlightLimit:
    """A flight's limit on the rig of ``params`` and, from the same resampled reference, which
    axes the flight scores (``compare``'s rule). Without a latency budget (``budget_s`` 0) the
    limit is the full-preview optimum (cueing/evaluation/optimum.py). With one, it is the causal
    bound (:func:`~cueing.evaluation.optimum.causal_bound`, at rate weight 1: the sum of squares
    the optimum minimises): a cab ``budget_s`` late, scored against the undelayed aircraft,
    depends on the aircraft up to the present only, so it cannot reach the optimum delayed."""
    if budget_s > 0.0:
        from .optimum import causal_bound

        bound = causal_bound(params, samples, rate_weights=(1.0,))
        e = bound.errors[0]
        ref = bound.solutions[0]
        return FlightLimit(tuple(float(e[a]) for a in AXES), _scored_of_reference(ref.ref_f_mps2, ref.ref_omega_radps))
    from .latency import delayed_optimum_errors

    opt = optimum(params, samples)
    e = delayed_optimum_errors(params, opt, 0.0)
    return FlightLimit(tuple(float(e[a]) for a in AXES), _scored_of_reference(opt.ref_f_mps2, opt.ref_omega_radps))


def objective(errors: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """Geometric mean over the scored (flight, axis) entries, each raised to the metrics' floor.

    ``errors``: (candidates, flights, 5) or (flights, 5); ``scored``: (flights, 5) booleans.
    Returns one score per candidate (a scalar array for a single candidate)."""
    e = np.asarray(errors, dtype=float)
    m = np.asarray(scored, dtype=bool)
    if not m.any():
        raise ValueError("no flight scores any axis (no cue above a perception threshold)")
    logs = np.log(np.maximum(e, metrics.GEOMEAN_FLOOR))
    return np.exp((logs * m).sum(axis=(-2, -1)) / m.sum())


#: how much worse than the start a scored axis of a fitting flight may get before the tune's
#: objective penalises the candidate (relative; see :func:`guarded_objective`)
AXIS_TOLERANCE = 0.2
#: the penalty's steepness: the score is multiplied by exp(GUARD_WEIGHT x the summed excess, in log)
GUARD_WEIGHT = 10.0


def guarded_objective(errors: np.ndarray, scored: np.ndarray, start_errors: np.ndarray, *, tolerance: float = AXIS_TOLERANCE) -> np.ndarray:
    """What a tune minimises: :func:`objective` (``compare``'s score), multiplied by a penalty for
    every scored (flight, axis) entry worse than the start's by more than ``tolerance``.

    The geometric mean over axes pays as much for shrinking one axis of a cue pair tenfold as for
    halving both, so without the guard a tune buys a small rate error (a cab that barely tilts)
    with a doubled specific-force error (docs/tune.md, "Score"). With it, a candidate scores only
    what it gains without making any cue of any fitting flight worse: the penalty is
    ``exp(GUARD_WEIGHT * sum(max(0, log(e / e_start) - log(1 + tolerance))))`` over the scored
    entries (each raised to the metrics' floor first), 1 wherever no entry got worse."""
    e = np.maximum(np.asarray(errors, dtype=float), metrics.GEOMEAN_FLOOR)
    e0 = np.maximum(np.asarray(start_errors, dtype=float), metrics.GEOMEAN_FLOOR)
    m = np.asarray(scored, dtype=bool)
    excess = np.maximum(np.log(e) - np.log(e0) - math.log1p(tolerance), 0.0) * m
    return objective(e, m) * np.exp(GUARD_WEIGHT * excess.sum(axis=(-2, -1)))


# --- the optimisers ------------------------------------------------------------------------------

#: the optimisers ``--optimiser`` takes (docs/tune.md compares them on this problem)
OPTIMISERS = ("cma", "tpe", "de", "random")


@dataclass(frozen=True)
class Evaluated:
    """One evaluated point: its parameter values, its errors on the fitting flights, the score the
    tune minimises (:func:`guarded_objective`) and ``compare``'s score (:func:`objective`)."""

    values: dict
    errors: np.ndarray
    score: float
    replayed: bool = False
    compare_score: float = float("nan")


@dataclass(frozen=True)
class TuneResult:
    algorithm: str
    optimiser: str
    seed: int
    start: CueingParams
    best: CueingParams
    start_score: float
    best_score: float
    evaluations: tuple[Evaluated, ...] = field(repr=False)

    @property
    def best_compare_score(self) -> float:
        """``compare``'s score (:func:`objective`) of the best point on the fitting flights."""
        return min(self.evaluations, key=lambda e: e.score).compare_score

    @property
    def replayed(self) -> int:
        return sum(1 for e in self.evaluations if e.replayed)


def _batch_size(optimiser: str, dim: int) -> int:
    if optimiser == "cma":
        return 4 + int(3 * math.log(dim))  # CMA-ES's default population
    return max(4, min(12, 2 * dim))


def tune(
    base: CueingParams,
    fit_flights: Sequence[Flight],
    scored: np.ndarray,
    *,
    evaluate_batch: Callable[[list[CueingParams]], np.ndarray],
    optimiser: str = "cma",
    budget: int = 200,
    seed: int = 0,
    cache: Mapping[str, np.ndarray] | None = None,
    on_evaluated: Callable[[Evaluated, str], None] | None = None,
    tolerance: float | None = AXIS_TOLERANCE,
) -> TuneResult:
    """Fit ``base.algorithm``'s :data:`TUNABLES` to ``fit_flights``.

    ``evaluate_batch(params_list) -> (candidates, len(fit_flights), 5)`` errors; ``scored``: the
    flights' scored axes (flights, 5). ``budget``: points to evaluate (the start included; the
    optimiser's last batch may be cut short). ``cache``: point key -> errors of points already
    evaluated (replayed, not re-evaluated); ``on_evaluated(point, key)`` is called for every point
    in order, replayed ones included. Seeded: the same arguments give the same points and result.
    ``tolerance``: the axis guard of :func:`guarded_objective` (relative to the start's errors);
    ``None`` minimises the plain :func:`objective`.
    """
    if optimiser not in OPTIMISERS:
        raise ValueError(f"optimiser must be one of {', '.join(OPTIMISERS)}, got {optimiser!r}")
    if budget < 1:
        raise ValueError(f"budget must be at least 1, got {budget}")
    table = TUNABLES[base.algorithm]
    cache = dict(cache or {})
    done: list[Evaluated] = []
    scored = np.asarray(scored, dtype=bool)

    def run_points(params_list: list[CueingParams]) -> np.ndarray:
        """Scores of the points (at most what the budget has left; the rest score +inf)."""
        room = budget - len(done)
        params_list = params_list[: max(room, 0)]
        keys = [point_key(values_of(p, table)) for p in params_list]
        missing = {k: p for k, p in zip(keys, params_list) if k not in cache}
        if missing:
            errs = evaluate_batch(list(missing.values()))
            for k, e in zip(missing, errs):
                cache[k] = np.asarray(e, dtype=float)
        scores = []
        for k, p in zip(keys, params_list):
            e = cache[k]
            plain = float(objective(e, scored))
            start_e = done[0].errors if done else e  # the start is the first point
            score = plain if tolerance is None else float(guarded_objective(e, scored, start_e, tolerance=tolerance))
            ev = Evaluated(values_of(p, table), e, score, replayed=k not in missing, compare_score=plain)
            done.append(ev)
            if on_evaluated is not None:
                on_evaluated(ev, k)
            scores.append(ev.score)
        return np.array(scores)

    def ask_tell_scores(U: np.ndarray) -> np.ndarray:
        s = run_points([params_at(base, table, u) for u in U])
        return np.concatenate([s, np.full(len(U) - s.size, np.inf)])

    run_points([base])  # the start, exactly as given (its unit point may be clipped)
    _search(optimiser, ask_tell_scores, unit_of(base, table), budget, seed, lambda: len(done))
    best = min(done, key=lambda e: e.score)
    return TuneResult(
        algorithm=base.algorithm, optimiser=optimiser, seed=seed, start=base, best=base.replace(**best.values),
        start_score=done[0].score, best_score=best.score, evaluations=tuple(done),
    )


def _search(optimiser: str, ask_tell_scores: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, budget: int, seed: int, evaluated: Callable[[], int]) -> None:
    """Run ``optimiser`` on the unit cube from ``x0`` until ``evaluated()`` reaches ``budget``;
    ``ask_tell_scores(U)`` scores a batch of unit points (+inf beyond the budget)."""
    dim = len(x0)
    batch = _batch_size(optimiser, dim)
    rng = np.random.default_rng(seed)
    if optimiser == "random":
        while evaluated() < budget:
            ask_tell_scores(rng.random((batch, dim)))
    elif optimiser == "cma":
        import cma

        es = cma.CMAEvolutionStrategy(list(np.clip(x0, 0.05, 0.95)), 0.25, {"seed": seed + 1, "bounds": [0.0, 1.0], "popsize": batch, "verbose": -9})
        while evaluated() < budget:
            U = np.array(es.ask())
            es.tell(list(U), list(np.minimum(ask_tell_scores(U), 1e300)))
    elif optimiser == "tpe":
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, budget // 3 + 1))
        study = optuna.create_study(sampler=sampler, direction="minimize")
        dists = {f"u{i}": optuna.distributions.FloatDistribution(0.0, 1.0) for i in range(dim)}
        study.enqueue_trial({f"u{i}": float(x0[i]) for i in range(dim)})
        while evaluated() < budget:
            trials = [study.ask(dists) for _ in range(min(batch, budget - evaluated()))]
            U = np.array([[t.params[f"u{i}"] for i in range(dim)] for t in trials])
            for t, s in zip(trials, ask_tell_scores(U)):
                study.tell(t, float(s))
    else:  # "de"
        from scipy.optimize import differential_evolution

        popsize = max(1, batch // dim)

        def mapper(func, population):
            return list(ask_tell_scores(np.array(list(population))))

        maxiter = max(1, (budget - 1) // (popsize * dim) - 1)
        differential_evolution(
            lambda u: 0.0, [(0.0, 1.0)] * dim, seed=seed, popsize=popsize, maxiter=maxiter, x0=x0,
            workers=mapper, updating="deferred", polish=False, init="latinhypercube", tol=0.0, atol=0.0,
        )


def budget_default(algorithm: str) -> int:
    """Points a tune evaluates by default: what fits in minutes on two cores (docs/tune.md)."""
    return {"classical": 300, "roma": 300, "mpc": 60}[algorithm]
