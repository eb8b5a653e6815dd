"""``polarstar tune``'s run (its parser is app/commands/tune.py, light to import): fit the algorithm's parameters to flights.

The numeric core (parameter table, objective, split, optimisers) is cueing/evaluation/tuning.py;
this shell loads the flights, runs the evaluations on local processes (default) or on a Dask
cluster (``--scheduler ADDRESS``), keeps every evaluated point in ``TUNED.toml.evals.jsonl`` (a
rerun with the same seed replays them, so an interrupted tune resumes where it stopped), writes
the TOML (the keys ``--config`` reads) and the report (``TUNED.toml.report.md``, also on stdout).
See docs/tune.md.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import math
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from app.commands.common import LATENCY_BUDGET_KEY, Progress, params_from_args, preview_note
from app.errors import UsageError
from app.output_files import AtomicOutput, check_not_input
from cueing.evaluation import tuning
from cueing.params import DEFAULT_PARAMS, CueingParams
from cueing.evaluation import markdown as md

log = logging.getLogger(__name__)

#: the suffixes of the files a flights folder contributes (logs and cue CSVs)
LOG_SUFFIXES = (".csv", ".tlog", ".bin", ".log", ".ulg")


# --- flights ---------------------------------------------------------------------------------------


def _read_log_samples(path: Path) -> tuple:
    from aircraft.logs import LogError, read_log

    try:
        return tuple(read_log(path).samples)
    except LogError as exc:
        raise UsageError(str(exc)) from None


def _fly_manoeuvre(name: str) -> tuple:
    from aircraft.jsbsim_source import JSBSimError
    from aircraft.manoeuvres import make_manoeuvre_source

    try:
        return tuple(make_manoeuvre_source(name))
    except (JSBSimError, ValueError) as exc:
        raise UsageError(f"{name}: {exc}") from None


def load_flights(items: Sequence[str] | None) -> list[tuning.Flight]:
    """The flights named on the command line: a folder gives each log / cue CSV in it (by
    name order), a file itself, a name a JSBSim manoeuvre (flown headless); none: the built-in
    suite. Names are the files' stems (made unique)."""
    if not items:
        return tuning.builtin_flights()
    from aircraft.manoeuvres import MANOEUVRES

    flights: list[tuning.Flight] = []
    seen: set[str] = set()

    def add(name: str, kind: str, samples: tuple) -> None:
        base, k = name, 2
        while name in seen:
            name, k = f"{base}-{k}", k + 1
        seen.add(name)
        if len(samples) < 2:
            raise UsageError(f"{base}: fewer than two motion samples")
        flights.append(tuning.Flight(name, kind, samples))

    for item in items:
        p = Path(item)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in LOG_SUFFIXES and not f.name.endswith(".run.json"))
            if not files:
                raise UsageError(f"{p}: no logs or cue CSVs in this folder ({', '.join(LOG_SUFFIXES)})")
            for f in files:
                add(f.stem, p.name or str(p), _read_log_samples(f))
        elif p.exists():
            add(p.stem, "file", _read_log_samples(p))
        elif item in MANOEUVRES:
            add(item, "jsbsim", _fly_manoeuvre(item))
        else:
            raise UsageError(f"{item}: no such folder or file, nor a JSBSim manoeuvre (known: {', '.join(MANOEUVRES)})")
    return flights


def quick_flights(duration_scale: float) -> list[tuning.Flight]:
    """``--quick``'s flights: the built-in suite without its 120 s aerobatic flight, the manoeuvres
    flown at ``duration_scale`` of their length (a trial run: the same kinds of flight, less of them)."""
    return [f for f in tuning.builtin_flights(duration_scale=duration_scale) if f.kind != "aerobatic"]


# --- where the evaluations run -------------------------------------------------------------------

_FLIGHTS: list = []  # this process's flights (a local worker's copy, set by its initializer)


def _init_worker(flights: list) -> None:
    global _FLIGHTS
    _FLIGHTS = flights


def _flight(ref):
    return _FLIGHTS[ref] if isinstance(ref, int) else ref


def _errors_task(params: CueingParams, flight, budget_s: float = 0.0) -> tuple[np.ndarray, bool]:
    return tuning.flight_errors(params, _flight(flight).samples, budget_s)


def _evaluate_task(params_list: list[CueingParams], flight, budget_s: float = 0.0) -> np.ndarray:
    """The candidates' errors on one flight, (candidates, 5): one call of the batch evaluator."""
    return tuning.evaluate_flights(params_list, [_flight(flight)], budget_s)[:, 0]


def _limit_task(params: CueingParams, flight, budget_s: float = 0.0) -> tuning.FlightLimit:
    return tuning.flight_limit(params, _flight(flight).samples, budget_s)


def _scored_task(params: CueingParams, flight) -> tuple[bool, ...]:
    return tuning.scored_axes(params, _flight(flight).samples)


class Evaluator:
    """Runs ``fn(params, flight)`` tasks in parallel: on local processes (``workers``, default one
    per core; 1 = in this process) or on the Dask cluster at ``scheduler``. The results come back
    in the order the tasks were given, whatever order they finish in."""

    def __init__(self, flights: Sequence[tuning.Flight], *, workers: int | None = None, scheduler: str | None = None) -> None:
        self.flights = list(flights)
        self._pool = None
        self._client = None
        self._scattered: list = []
        if workers is not None and workers < 1:
            raise UsageError(f"--workers must be at least 1, got {workers}")
        if scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError("--scheduler needs dask's distributed package: pip install 'polarstar[cluster]'") from None
            try:
                self._client = Client(scheduler, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            self._scattered = self._client.scatter(self.flights, broadcast=True)
            self.where = f"Dask cluster {scheduler} ({len(self._client.scheduler_info().get('workers', {}))} workers)"
        else:
            n = workers or os.cpu_count() or 1
            if n > 1:
                from concurrent.futures import ProcessPoolExecutor

                self._pool = ProcessPoolExecutor(max_workers=n, initializer=_init_worker, initargs=(self.flights,))
            else:
                _init_worker(self.flights)
            self.where = f"{n} local process{'es' if n > 1 else ''}" if n > 1 else "this process"

    def run(self, fn: Callable, tasks: Sequence[tuple[CueingParams, int]], on_done: Callable[[float], None] | None = None,
            weights: Sequence[float] | None = None) -> list:
        """``[fn(params, flights[i]) for params, i in tasks]``, in parallel. ``on_done(w)`` after each
        task with the summed ``weights`` of the tasks finished so far (default 1 each: their count),
        so a progress bar weighted by the tasks' work stays honest whatever order they finish in."""
        if not tasks:
            return []
        w = [1.0] * len(tasks) if weights is None else [float(x) for x in weights]
        done_w = 0.0
        if on_done is not None:
            user_done = on_done

            def on_done(k: int) -> None:  # noqa: F811  (k: the index of the task that finished)
                nonlocal done_w
                done_w += w[k]
                user_done(done_w)
        if self._client is not None:
            from distributed import as_completed

            futures = [self._client.submit(fn, p, self._scattered[i], pure=False) for p, i in tasks]
            index = {f.key: k for k, f in enumerate(futures)}
            out: list = [None] * len(futures)
            for fut in as_completed(futures, loop=self._client.loop):
                out[index[fut.key]] = fut.result()
                if on_done:
                    on_done(index[fut.key])
            return out
        if self._pool is not None:
            from concurrent.futures import as_completed as cf_completed

            futures = [self._pool.submit(fn, p, i) for p, i in tasks]
            index = {f: k for k, f in enumerate(futures)}
            out = [None] * len(futures)
            for fut in cf_completed(futures):
                out[index[fut]] = fut.result()
                if on_done:
                    on_done(index[fut])
            return out
        out = []
        for k, (p, i) in enumerate(tasks):
            out.append(fn(p, i))
            if on_done:
                on_done(k)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the evaluated points, kept beside the output ------------------------------------------------


def evals_path(output: str | Path) -> Path:
    p = Path(output)
    return p.with_name(p.name + ".evals.jsonl")


def report_path(output: str | Path) -> Path:
    p = Path(output)
    return p.with_name(p.name + ".report.md")


class EvalsFile:
    """``TUNED.toml.evals.jsonl``: a header line saying which tune it belongs to, then one line per
    flight limit and per evaluated point, each written and flushed as soon as it is known (an
    interrupted tune loses at most the points under way). A torn last line is ignored."""

    def __init__(self, path: Path, header: dict, *, restart: bool) -> None:
        self.path = path
        self.points: dict[str, np.ndarray] = {}
        self.limits: dict[str, tuning.FlightLimit] = {}
        if path.exists() and not restart:
            self._load(header)
        else:
            self._write_lines([{"header": header}], mode="w")

    def _load(self, header: dict) -> None:
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"{self.path}: cannot read ({exc})") from None
        rows, torn = [], False
        for line in lines:
            try:
                rows.append(json.loads(line))
            except ValueError:
                torn = True  # a line cut short by an interruption
        if not rows or "header" not in rows[0]:
            raise UsageError(f"{self.path}: not an evaluated-points file of polarstar tune (--restart discards it)")
        old = rows[0]["header"]
        for k in {**old, **header}:  # a key only one of them has (a latency budget) differs too
            if old.get(k) != header.get(k):
                raise UsageError(f"{self.path}: made by another tune ({k} differs); --restart discards it, or choose another -o")
        if torn:  # rewrite without it, so the points appended next start on a line of their own
            self._write_lines(rows, mode="w")
        for r in rows[1:]:
            if "point" in r:
                self.points[r["point"]] = np.array(r["errors"], dtype=float)
            elif "limit" in r:
                self.limits[r["limit"]] = tuning.FlightLimit(tuple(r["errors"]), tuple(r["scored"]))

    def _write_lines(self, rows: list[dict], mode: str = "a") -> None:
        try:
            with self.path.open(mode, encoding="utf-8") as fh:
                for r in rows:
                    fh.write(json.dumps(r) + "\n")
                fh.flush()
        except OSError as exc:
            raise UsageError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def add_point(self, key: str, errors: np.ndarray) -> None:
        if key not in self.points:
            self.points[key] = errors
            self._write_lines([{"point": key, "errors": np.asarray(errors).tolist()}])

    def add_limit(self, digest: str, limit: tuning.FlightLimit) -> None:
        self.limits[digest] = limit
        self._write_lines([{"limit": digest, "errors": list(limit.errors), "scored": list(limit.scored)}])


def flight_limits(evaluator: Evaluator, params: CueingParams, flights: Sequence[tuning.Flight], evals: EvalsFile | None = None, bar: Progress | None = None,
                  budget_s: float = 0.0) -> list[tuning.FlightLimit]:
    """Each flight's physical limit (late by the latency budget ``budget_s``) and scored axes,
    computed once (kept in ``evals``)."""
    idx = {id(f): i for i, f in enumerate(evaluator.flights)}
    late = f":late {budget_s!r}" if budget_s > 0.0 else ""
    key = lambda f: f"{f.digest}:{params.dt_s!r}:{params.head_offset_m!r}:{params.angle_bounds_rad!r}:{params.rate_bounds_radps!r}:{params.accel_bounds_radps2!r}{late}"  # noqa: E731
    todo = [f for f in flights if evals is None or key(f) not in evals.limits]
    got = evaluator.run(functools.partial(_limit_task, budget_s=budget_s), [(params, idx[id(f)]) for f in todo], on_done=bar.to if bar else None, weights=[f.duration_s for f in todo])
    out = {key(f): lim for f, lim in zip(todo, got)}
    if evals is not None:
        for f, lim in zip(todo, got):
            evals.add_limit(key(f), lim)
        out.update({k: v for k, v in evals.limits.items() if k not in out})
    return [out[key(f)] for f in flights]


# --- the TOML ------------------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def params_toml(params: CueingParams, tuned: Sequence[str], comment: Sequence[str] = (), latency_budget_s: float = 0.0) -> str:
    """The keys ``--config`` reads: the algorithm, the tuned parameters, and every other field that
    differs from the defaults (the rig the tune ran on), so the file stands on its own. The MPC
    preview is left out: it belongs to the command (a live link takes none), not to the rig."""
    lines = [f"# {c}" for c in comment]
    lines += [f"algorithm = {_toml_value(params.algorithm)}"]
    d, base = params.to_dict(), DEFAULT_PARAMS.to_dict()
    lines += ["", "# tuned"] + [f"{n} = {_toml_value(d[n])}" for n in tuned]
    rest = [n for n in d if n not in tuned and n not in ("algorithm", "mpc_preview_s") and d[n] != base[n]]
    if rest:
        lines += ["", "# from the starting config"] + [f"{n} = {_toml_value(d[n])}" for n in rest]
    if latency_budget_s > 0.0:  # tuned for a live link's budget: connect --config takes it
        lines += ["", "# the live links' latency budget the parameters were tuned for (s)", f"{LATENCY_BUDGET_KEY} = {_toml_value(latency_budget_s)}"]
    return "\n".join(lines) + "\n"


# --- the report ----------------------------------------------------------------------------------


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (b - a) / a:+.1f} %" if a > 0 else "n/a"


def _set_table(fig: dict, has_limit: bool) -> list[str]:
    """The report's first table: per set of flights, start, tuned, change (and the limit's columns)."""
    rows = md.header(["set", "start", "tuned", "change", *(("limit", "start x limit", "tuned x limit") if has_limit else ())])
    for name in ("held_out", "fitting", "all"):
        f = fig[name]
        if f:
            cells = f"| {name.replace('_', '-')} | {f['default']:.3f} | {f['tuned']:.3f} | {_pct(f['default'], f['tuned'])} |"
            if has_limit:
                cells += f" {f['limit']:.3f} | {f['default'] / f['limit']:.2f} | {f['tuned'] / f['limit']:.2f} |"
            rows.append(cells)
    return rows


def report_markdown(result: tuning.TuneResult, flights, held_flags, start_rows, tuned_rows, limits, where: str, budget: int,
                    tolerance: float | None = tuning.AXIS_TOLERANCE, latency_budget_s: float = 0.0) -> tuple[str, dict]:
    """The report: the held-out figure first, then per flight before / after / limit."""
    scored = np.array([lim.scored for lim in limits], dtype=bool)
    has_limit = all(lim.errors is not None for lim in limits)  # --quick computes none
    lim_err = np.array([lim.errors for lim in limits]) if has_limit else None
    e0 = np.array([r[0] for r in start_rows])
    e1 = np.array([r[0] for r in tuned_rows])

    def score(e, mask_rows):
        m = scored & mask_rows[:, None]
        return float(tuning.objective(e, m)) if m.any() else float("nan")

    held = np.array(held_flags, dtype=bool)
    fig = {}
    for name, rows in (("held_out", held), ("fitting", ~held), ("all", np.ones_like(held))):
        fig[name] = {"default": score(e0, rows), "tuned": score(e1, rows), "limit": score(lim_err, rows) if has_limit else None} if rows.any() else None
    head = fig["held_out"] or fig["fitting"]
    which = "held-out flights" if fig["held_out"] else "fitting flights (no flight is held out)"
    lines = [
        f"# polarstar tune: {result.algorithm}",
        "",
        f"**On the {which}: {head['default']:.3f} (start) -> {head['tuned']:.3f} (tuned), {_pct(head['default'], head['tuned'])}; "
        + (f"the physical limit {head['limit']:.3f} (x limit {head['default'] / head['limit']:.2f} -> {head['tuned'] / head['limit']:.2f}).**"
           if has_limit else "the physical limit not computed (--quick).**"),
        "",
        "Score: threshold-normalised RMS error at the head (f in 0.17 m/s^2, rates in 3 deg/s), geometric mean over the",
        "scored axes (fx, fy, p, q where the flight's cue pair is above a perception threshold) and flights, as `compare`;",
        "the limit is the non-causal full-preview optimum of the same rig (cueing/evaluation/optimum.py). Lower is better.",
        "(The optimum minimises the sum of squares of the scored axes, not their geometric mean: a tuned candidate that",
        "trades one axis for another can score below it, x limit < 1.)",
        "",
        f"- optimiser {result.optimiser}, seed {result.seed}, {len(result.evaluations)} points of {budget} "
        f"({result.replayed} replayed from the evaluated-points file), on {where}",
        ("- objective: the score above on the fitting set, a candidate penalised for every scored axis of a fitting flight "
         f"more than {100 * tolerance:g} % worse than at the start (--axis-tolerance)" if tolerance is not None else
         "- objective: the score above on the fitting set, unguarded (--axis-tolerance inf)"),
        f"- fitting set: {', '.join(f.name for f, h in zip(flights, held_flags) if not h)}",
        f"- held out: {', '.join(f.name for f, h in zip(flights, held_flags) if h) or '(none)'}",
        f"- {preview_note(result.best)}" if latency_budget_s <= 0.0 else
        f"- latency budget {latency_budget_s:g} s: every run held that long (a live link's budget, its preview the held samples) "
        "and scored with its cab that late against the undelayed aircraft, the limit too",
        "",
    ]
    set_rows = _set_table(fig, has_limit)
    lines += set_rows
    lines += ["", "## Per flight", "", *md.header(["flight", "set", "scored", "start", "tuned", "change", "limit", "tuned x limit", "bounds held"])]
    per_flight = []
    for j, fl in enumerate(flights):
        m = scored[j]
        if not m.any():
            lines.append(f"| {fl.name} | {'held-out' if held_flags[j] else 'fit'} | (none) | | | | | | |")
            continue
        s0, s1 = (float(tuning.objective(e[j][None], m[None])) for e in (e0, e1))
        sl = float(tuning.objective(lim_err[j][None], m[None])) if has_limit else None
        ok = start_rows[j][1] and tuned_rows[j][1]
        axes = ",".join(a for a, k in zip(tuning.AXES, m) if k)
        lim_cells = f"{sl:.3f} | {s1 / sl:.2f}" if has_limit else "not computed | "
        lines.append(f"| {fl.name} | {'held-out' if held_flags[j] else 'fit'} | {axes} | {s0:.3f} | {s1:.3f} | {_pct(s0, s1)} | {lim_cells} | {'yes' if ok else 'NO'} |")
        per_flight.append({"flight": fl.name, "held_out": bool(held_flags[j]), "start": s0, "tuned": s1, "limit": sl, "bounds_held": bool(ok)})
    lines += ["", "## Per axis", "",
              "Each scored axis alone: the geometric mean of its error over the flights that score it (a tune that shrinks one",
              "axis at the others' expense shows here).", "",
              *md.header(["axis", "set", "flights", "start", "tuned", "change"])]
    per_axis = []
    for k, a in enumerate(tuning.AXES):
        for name, rows in (("held-out", held), ("fitting", ~held)):
            m = scored[:, k] & rows
            if not m.any():
                continue
            g0, g1 = (tuning.metrics.geometric_mean(e[m, k]) for e in (e0, e1))
            lines.append(f"| {a} | {name} | {int(m.sum())} | {g0:.3f} | {g1:.3f} | {_pct(g0, g1)} |")
            per_axis.append({"axis": a, "set": name, "start": g0, "tuned": g1})
    table = tuning.TUNABLES[result.algorithm]
    lines += ["", "## Parameters", "", *md.header(["parameter", "start", "tuned", "range"])]
    for t in table:
        lines.append(f"| {t.name} | {getattr(result.start, t.name):.6g} | {getattr(result.best, t.name):.6g} | [{t.lo:.4g}, {t.hi:.4g}]{' log' if t.log else ''} |")
    summary = {"figures": fig, "flights": per_flight, "axes": per_axis, "tuned": {t.name: getattr(result.best, t.name) for t in table},
               "terminal": [lines[2], "", *set_rows]}
    return "\n".join(lines) + "\n", summary


# --- the command ---------------------------------------------------------------------------------


def _budget_and_tolerance(args: argparse.Namespace, base: CueingParams, quick=None) -> tuple[int, float | None]:
    """The evaluation budget and the per-axis guard (None: no guard) of the options; UsageError
    for a bad one (and for ``--optimiser tpe`` without Optuna, or ``--workers`` below 1)."""
    if args.evaluations is not None:
        budget = args.evaluations
    elif quick is not None:
        budget = quick.evaluations[base.algorithm]
    else:
        budget = tuning.budget_default(base.algorithm)
    if budget < 1:
        raise UsageError(f"--evaluations must be at least 1, got {budget}")
    if args.optimiser == "tpe":
        try:
            import optuna  # noqa: F401
        except ImportError:
            raise UsageError("--optimiser tpe needs Optuna: pip install 'polarstar[optuna]'") from None
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    tolerance = args.axis_tolerance
    if not tolerance >= 0.0:  # also refuses nan
        raise UsageError(f"--axis-tolerance must be a fraction >= 0 (inf: no guard), got {tolerance}")
    return budget, None if math.isinf(tolerance) else tolerance


def _latency_budget(args: argparse.Namespace, base: CueingParams) -> float:
    """``--latency-budget`` (0: none; UsageError, one line, outside 0..1 s)."""
    from app.live_options import latency_budget

    if getattr(args, "latency_budget", None) is None:
        return 0.0
    try:
        return latency_budget(args.latency_budget, None)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _write_results(args: argparse.Namespace, base: CueingParams, result: tuning.TuneResult, summary: dict, output: AtomicOutput, latency_budget_s: float = 0.0) -> None:
    """The tuned parameters' TOML, with a comment saying how they were tuned and what they score."""
    table = tuning.TUNABLES[base.algorithm]
    comment = [
        f"polarstar tune --algorithm {base.algorithm}: {args.optimiser}, seed {args.seed}, {len(result.evaluations)} points",
        f"score on the fitting flights {result.start_score:.4f} -> {result.best_compare_score:.4f}" + (
            f"; held out {summary['figures']['held_out']['default']:.4f} -> {summary['figures']['held_out']['tuned']:.4f}" if summary["figures"]["held_out"] else ""),
        f"tuned with {preview_note(result.best)}" if latency_budget_s <= 0.0 else
        f"tuned for a live link's latency budget of {latency_budget_s:g} s (scored with the cab that late, against the undelayed aircraft)",
    ]
    with output:
        output.path.write_text(params_toml(result.best, [t.name for t in table], comment, latency_budget_s), encoding="utf-8")


def run(args: argparse.Namespace, quick=None) -> int:
    """``polarstar tune``: the tune, its TOML and its report. ``quick``: ``app.commands.tune.QUICK``
    for ``--quick`` (fewer points, shorter flights, no physical-limit stage), else None."""
    base = params_from_args(args)
    late_s = _latency_budget(args, base)
    budget, tolerance = _budget_and_tolerance(args, base, quick)
    output = AtomicOutput(args.output, force=args.force, inputs=[args.config, *(args.flights or [])])
    report_out = AtomicOutput(report_path(args.output), force=True,  # the TOML's companion: written with it
                             inputs=[args.config, *(args.flights or [])])
    check_not_input(evals_path(args.output), [args.config, *(args.flights or [])])
    if quick is not None and not args.flights:
        flights = quick_flights(quick.duration_scale)
    else:
        flights = load_flights(args.flights)
    fit, held = tuning.split_flights(flights)
    ordered = fit + held
    header = {
        "algorithm": base.algorithm, "optimiser": args.optimiser, "seed": args.seed,
        "start": {k: v for k, v in base.to_dict().items()},
        "tunables": [[t.name, t.lo, t.hi, t.log] for t in tuning.TUNABLES[base.algorithm]],
        "fitting": [[f.name, f.digest] for f in fit],
        "axis_tolerance": tolerance,
        **({"latency_budget_s": late_s} if late_s > 0.0 else {}),
    }
    evals = EvalsFile(evals_path(args.output), header, restart=args.restart)
    log.info("tune: %s on %d fitting and %d held-out flights; %s", base.algorithm, len(fit), len(held),
             preview_note(base) if late_s <= 0.0 else f"latency budget {late_s:g} s (scored with the cab that late)")
    with Evaluator(ordered, workers=args.workers, scheduler=args.scheduler) as ev:
        # the bars count flight seconds (a task's work is about its flight's length), so the ETA
        # holds while a long flight's task is still running and the short ones are done
        if quick is not None:  # no physical limit: only which axes each flight scores (one classical run each)
            with Progress(args, total=len(ordered), desc="scored axes", unit="flights") as bar:
                scored_rows = ev.run(_scored_task, [(base, j) for j in range(len(ordered))], on_done=bar.to)
            limits = [tuning.FlightLimit(None, tuple(sc)) for sc in scored_rows]
        else:
            with Progress(args, total=sum(f.duration_s for f in ordered), desc="limits", unit="flight s") as bar:
                limits = flight_limits(ev, base, ordered, evals, bar, late_s)
        scored_fit = np.array([lim.scored for lim in limits[: len(fit)]], dtype=bool)
        if not scored_fit.any():
            raise UsageError("no fitting flight has a cue above a perception threshold: nothing to tune")
        fit_s = sum(f.duration_s for f in fit)
        # smoothing 0: the ETA from the mean rate since the start; every batch costs about the same
        # (a batch's tasks finish unevenly, so the recent rate swings by a third under an MPC tune)
        bar = Progress(args, total=budget, desc=f"tune {base.algorithm}", unit="evals", smoothing=0.0)
        done = 0

        def evaluate_batch(params_list: list[CueingParams]) -> np.ndarray:
            # one task per fitting flight with every candidate: the evaluator shares the flight's
            # presented reference among them
            got = ev.run(functools.partial(_evaluate_task, budget_s=late_s), [(list(params_list), j) for j in range(len(fit))],
                         on_done=lambda w: bar.to(done + len(params_list) * w / fit_s), weights=[f.duration_s for f in fit])
            return np.stack(got, axis=1)

        def on_evaluated(point: tuning.Evaluated, key: str) -> None:
            nonlocal done
            done += 1
            evals.add_point(key, point.errors)
            bar.to(done)

        try:
            result = tuning.tune(
                base, fit, scored_fit, evaluate_batch=evaluate_batch, optimiser=args.optimiser,
                budget=budget, seed=args.seed, cache=evals.points, on_evaluated=on_evaluated, tolerance=tolerance,
            )
        except KeyboardInterrupt:
            bar.close()
            raise KeyboardInterrupt(f"{done} evaluated points kept in {evals.path}; rerun the same command to resume") from None
        bar.close()
        log.info("tune: fitting score %.4f -> %.4f after %d points (%d replayed)", result.start_score, result.best_compare_score, len(result.evaluations), result.replayed)
        with Progress(args, total=2 * sum(f.duration_s for f in ordered), desc="report", unit="flight s") as bar:
            rows = ev.run(functools.partial(_errors_task, budget_s=late_s), [(p, j) for p in (result.start, result.best) for j in range(len(ordered))], on_done=bar.to,
                          weights=[f.duration_s for _ in range(2) for f in ordered])
    start_rows, tuned_rows = rows[: len(ordered)], rows[len(ordered) :]
    text, summary = report_markdown(result, ordered, [False] * len(fit) + [True] * len(held), start_rows, tuned_rows, limits, ev.where, budget, tolerance, late_s)
    _write_results(args, base, result, summary, output, late_s)
    with report_out:
        report_out.path.write_text(text, encoding="utf-8")
    print("\n".join(summary["terminal"]))  # the summary; the whole report is in the file
    log.info("tune: wrote %s and the report %s", args.output, report_path(args.output))
    return 0
