"""polarstar tune: the parameter table, the TOML for --config, a seeded tune that replays its
evaluated points, never scores worse than its start, and gives the same result on a Dask cluster."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from app.cli import main
from app.commands.common import params_from_args
from app.commands.tune import Evaluator, evals_path, load_flights, params_toml
from cueing.evaluation import tuning
from cueing.evaluation.scenarios import onset_suite
from cueing.params import _RANGES, CueingParams, ParamsError


def _tiny_flights() -> list[tuning.Flight]:
    """Two 3 s flights (a surge pulse, a sway pulse), split one fitted, one held out."""
    suite = onset_suite()
    return [
        tuning.Flight("surge", "tiny", tuple(suite["surge-pulse-0.3s"][:90]), False),
        tuning.Flight("sway", "tiny", tuple(suite["sway-pulse-0.3s"][:90]), True),
    ]


def _write_csv(path, samples) -> None:
    lines = ["t,p,q,r,fx,fy,fz"]
    for s in samples:
        lines.append(",".join(repr(v) for v in (s.t_s, *s.omega_body_radps, *s.specific_force_body_mps2)))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture()
def flights_dir(tmp_path):
    d = tmp_path / "flights"
    d.mkdir()
    for f in _tiny_flights():
        _write_csv(d / f"{f.name}.csv", f.samples)
    return d


def _scored(flights):
    return np.array([tuning.flight_limit(CueingParams(), f.samples).scored for f in flights], dtype=bool)


def _counting_evaluator(flights, calls: list):
    def evaluate_batch(params_list):
        calls.extend(params_list)
        return tuning.evaluate_flights(params_list, flights)

    return evaluate_batch


# --- the parameter table -------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", sorted(tuning.TUNABLES))
def test_every_tunable_range_lies_inside_the_validated_range(algorithm):
    base = CueingParams(algorithm=algorithm)
    for t in tuning.TUNABLES[algorithm]:
        lo, hi = _RANGES[t.name]
        assert lo <= t.lo < t.hi <= hi, t.name
        for u in (0.0, 0.5, 1.0):  # every corner is a valid parameter set
            base.replace(**{t.name: t.value(u)})
        assert t.value(0.0) == pytest.approx(t.lo) and t.value(1.0) == pytest.approx(t.hi)
        assert t.unit(t.value(0.3)) == pytest.approx(0.3)
    corner = tuning.params_at(base, tuning.TUNABLES[algorithm], [1.0] * len(tuning.TUNABLES[algorithm]))
    assert isinstance(corner, CueingParams)


def test_a_value_outside_a_tunables_range_is_not_a_valid_parameter_somewhere():
    # the table is no wider than CueingParams: pushing past a validated end is refused there
    t = tuning.TUNABLES["classical"][0]
    with pytest.raises(ParamsError):
        CueingParams(**{t.name: _RANGES[t.name][1] * 2})


# --- the TOML ------------------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["classical", "mpc"])
def test_the_tuned_toml_reads_back_through_config_as_the_same_parameters(tmp_path, algorithm):
    table = tuning.TUNABLES[algorithm]
    rig = CueingParams(algorithm=algorithm, pitch_bound_rad=math.radians(25.0), mpc_preview_s=1.0)
    tuned = tuning.params_at(rig, table, np.linspace(0.1, 0.9, len(table)) + 1e-9 / 3)
    path = tmp_path / "tuned.toml"
    path.write_text(params_toml(tuned, [t.name for t in table], ["a comment"]))
    args = argparse.Namespace(config=str(path), algorithm=None, preview=None, preview_default_s=1.0)
    assert params_from_args(args) == tuned
    live = argparse.Namespace(config=str(path), algorithm=None, preview=None, preview_default_s=None)
    assert params_from_args(live).mpc_preview_s == 0.0  # a live command takes the file too


# --- the tune itself -----------------------------------------------------------------------------


def test_a_tiny_tune_is_reproducible_and_resumes_without_reevaluating():
    fit = _tiny_flights()[:1]
    scored = _scored(fit)
    base = CueingParams(algorithm="classical")
    calls_a: list = []
    a = tuning.tune(base, fit, scored, evaluate_batch=_counting_evaluator(fit, calls_a), budget=10, seed=3)
    assert len(calls_a) == 10 and len(a.evaluations) == 10
    # interrupted after k = 4 points: what was kept is replayed, the rest is evaluated
    kept: dict = {}
    calls_b: list = []

    def interrupting(params_list):
        if len(calls_b) + len(params_list) > 4:
            raise KeyboardInterrupt
        return _counting_evaluator(fit, calls_b)(params_list)

    with pytest.raises(KeyboardInterrupt):
        tuning.tune(base, fit, scored, evaluate_batch=interrupting, budget=10, seed=3, on_evaluated=lambda e, k: kept.__setitem__(k, e.errors))
    assert 1 <= len(kept) <= 4
    calls_c: list = []
    c = tuning.tune(base, fit, scored, evaluate_batch=_counting_evaluator(fit, calls_c), budget=10, seed=3, cache=kept)
    assert c.best == a.best and c.best_score == a.best_score
    assert len(calls_c) == 10 - len(kept) and c.replayed == len(kept)
    kept_keys = set(kept)
    assert not any(tuning.point_key(tuning.values_of(p, tuning.TUNABLES["classical"])) in kept_keys for p in calls_c)
    other = tuning.tune(base, fit, scored, evaluate_batch=_counting_evaluator(fit, []), budget=10, seed=4)
    assert [e.values for e in other.evaluations][1:] != [e.values for e in a.evaluations][1:]


@pytest.mark.parametrize("optimiser", tuning.OPTIMISERS)
def test_the_tuned_parameters_never_score_worse_than_the_start_on_the_fitting_set(optimiser):
    fit = _tiny_flights()
    scored = _scored(fit)
    base = CueingParams(algorithm="classical")
    r = tuning.tune(base, fit, scored, evaluate_batch=lambda ps: tuning.evaluate_flights(ps, fit), optimiser=optimiser, budget=9, seed=1)
    assert len(r.evaluations) == 9 and r.best_score <= r.start_score
    # the reported scores are what the runs give, recomputed from scratch
    start_errors = np.array([tuning.flight_errors(r.start, f.samples)[0] for f in fit])
    best_errors = np.array([tuning.flight_errors(r.best, f.samples)[0] for f in fit])
    assert float(tuning.objective(start_errors, scored)) == pytest.approx(r.start_score, rel=1e-12)
    assert float(tuning.objective(best_errors, scored)) == pytest.approx(r.best_compare_score, rel=1e-12)
    assert float(tuning.guarded_objective(best_errors, scored, start_errors)) == pytest.approx(r.best_score, rel=1e-12)
    assert r.start == base


@pytest.mark.parametrize("algorithm", ["roma", "mpc"])
def test_every_algorithm_tunes_within_its_table(algorithm):
    fit = _tiny_flights()[:1]
    base = CueingParams(algorithm=algorithm, mpc_preview_s=1.0)
    r = tuning.tune(base, fit, _scored(fit), evaluate_batch=lambda ps: tuning.evaluate_flights(ps, fit), budget=3, seed=0)
    assert r.best_score <= r.start_score and len(r.evaluations) == 3
    untouched = {f for f in base.to_dict() if f not in {t.name for t in tuning.TUNABLES[algorithm]}}
    assert all(getattr(r.best, f) == getattr(base, f) for f in untouched)  # only the table's fields move


def test_the_objective_is_the_geometric_mean_of_the_scored_entries_only():
    e = np.array([[[4.0, 100.0, 1.0, 9.0, 0.0]]])
    m = np.array([[True, False, True, True, False]])
    assert tuning.objective(e, m)[0] == pytest.approx((4.0 * 1.0 * 9.0) ** (1 / 3))
    assert tuning.objective(np.zeros((1, 1, 5)), m)[0] == pytest.approx(1e-3)  # the metrics' floor


def test_the_guard_refuses_a_score_bought_by_shrinking_one_axis_of_a_pair():
    # a surge flight scoring fx and q: the start has fx 5, q 0.6; the candidate has a cab that
    # barely tilts: q ten times smaller, fx twice as large. compare's geometric mean prefers it
    m = np.array([[True, False, False, True, False]])
    start = np.array([[5.0, 0.0, 0.0, 0.6, 0.0]])
    shrunk = np.array([[10.0, 0.0, 0.0, 0.06, 0.0]])
    assert tuning.objective(shrunk, m) < 0.5 * tuning.objective(start, m)
    assert tuning.guarded_objective(shrunk, m, start) > 10 * tuning.objective(start, m)
    assert tuning.guarded_objective(start, m, start) == pytest.approx(tuning.objective(start, m))
    # within the tolerance, and for axes the flight does not score, the guard costs nothing
    within = np.array([[5.0 * 1.19, 50.0, 0.0, 0.3, 0.0]])
    assert tuning.guarded_objective(within, m, start) == pytest.approx(tuning.objective(within, m))
    assert tuning.guarded_objective(within, m, start, tolerance=0.1) > tuning.objective(within, m)
    assert tuning.guarded_objective(shrunk, m, start, tolerance=math.inf) == pytest.approx(tuning.objective(shrunk, m))


def test_a_guarded_tune_keeps_every_fitting_axis_near_the_start_where_the_plain_one_trades():
    fit = [tuning.Flight(n, "onset", tuple(s), False) for n, s in onset_suite().items() if n in ("surge-step", "sway-step")]
    scored = _scored(fit)
    base = CueingParams(algorithm="classical")
    ev = lambda ps: tuning.evaluate_flights(ps, fit)  # noqa: E731
    plain = tuning.tune(base, fit, scored, evaluate_batch=ev, budget=40, seed=0, tolerance=None)
    guarded = tuning.tune(base, fit, scored, evaluate_batch=ev, budget=40, seed=0)
    e0 = plain.evaluations[0].errors
    worst = lambda r: float(np.max(np.where(scored, min(r.evaluations, key=lambda e: e.score).errors, 0.0) / np.where(scored, e0, 1.0)))  # noqa: E731
    assert worst(plain) > 1.5  # the plain score buys its gain with one axis much worse
    assert worst(guarded) <= 1.0 + tuning.AXIS_TOLERANCE + 1e-9
    assert guarded.best_compare_score < guarded.start_score


def test_the_split_holds_out_every_third_flight_by_name_and_keeps_the_builtin_marks():
    mk = lambda n, h=None: tuning.Flight(n, "k", (), h)  # noqa: E731
    fit, held = tuning.split_flights([mk(n) for n in "fedcba"])
    assert [f.name for f in held] == ["c", "f"] and [f.name for f in fit] == ["a", "b", "d", "e"]
    fit, held = tuning.split_flights([mk("b"), mk("a")])
    assert [f.name for f in fit] == ["a"] and [f.name for f in held] == ["b"]
    fit, held = tuning.split_flights([mk("x", True), mk("y", False), mk("z", True)])
    assert [f.name for f in held] == ["x", "z"] and [f.name for f in fit] == ["y"]
    names = {f.name: f.held_out for f in tuning.builtin_flights(duration_scale=0.1)}
    assert {n for n, h in names.items() if h} == set(tuning.BUILTIN_HELD_OUT) == {"aerobatic", "random"}
    assert names["turns"] is False  # the sustained cues are fitted: a tune that stops tilting pays for it


# --- the command ---------------------------------------------------------------------------------


def _tune_cli(flights_dir, out, *extra) -> int:
    return main(["-q", "tune", "--algorithm", "classical", "--flights", str(flights_dir), "-o", str(out), "--evaluations", "6", "--seed", "2", *extra])


def _points(out) -> list[dict]:
    return [json.loads(line) for line in evals_path(out).read_text().splitlines() if '"point"' in line]


def test_the_command_writes_a_config_and_resumes_from_its_evaluated_points(tmp_path, flights_dir, capsys):
    out = tmp_path / "tuned.toml"
    assert _tune_cli(flights_dir, out, "--workers", "1") == 0
    summary = capsys.readouterr().out
    report = (tmp_path / "tuned.toml.report.md").read_text()
    assert "held-out" in report and "sway" in report and "| surge |" in report
    # the terminal gets the headline and the per-set table; the report file has it all
    assert len(summary.splitlines()) <= 8 and all(line in report for line in summary.splitlines())
    first = out.read_text()
    points = _points(out)
    assert len(points) == 6
    # the TOML is a config every command takes
    assert main(["-q", "cue", str(flights_dir / "surge.csv"), "--config", str(out), "-o", str(tmp_path / "cue.csv")]) == 0
    # interrupted after k = 2 points: the file holds the header, the limits and 2 points
    lines = evals_path(out).read_text().splitlines()
    keep, n = [], 0
    for line in lines:
        if '"point"' in line:
            n += 1
            if n > 2:
                continue
        keep.append(line)
    evals_path(out).write_text("\n".join(keep) + "\n" + lines[-1][:20])  # and a torn line
    out.unlink()
    assert _tune_cli(flights_dir, out, "--workers", "1") == 0
    assert out.read_text() == first
    again = _points(out)
    assert [p["point"] for p in again] == [p["point"] for p in points]  # only the 4 missing were added
    assert "2 replayed" in (tmp_path / "tuned.toml.report.md").read_text()
    # the existing output is refused without --force; another seed is refused on this file
    assert _tune_cli(flights_dir, out, "--workers", "1") == 2
    assert _tune_cli(flights_dir, out, "--workers", "1", "--force", "--seed", "5") == 2
    assert "another tune" in capsys.readouterr().err


def test_the_evaluators_progress_counts_the_finished_tasks_weights(flights_dir):
    flights = load_flights([str(flights_dir)])
    seen: list = []
    with Evaluator(flights, workers=1) as ev:
        got = ev.run(lambda p, i: i * 10, [(None, 0), (None, 0), (None, 0)], on_done=seen.append, weights=[8.0, 2.0, 30.0])
        assert got == [0, 0, 0] and seen == [8.0, 10.0, 40.0]
        seen.clear()
        ev.run(lambda p, i: i, [(None, 0), (None, 0)], on_done=seen.append)
        assert seen == [1.0, 2.0]  # unweighted: the count


def test_a_tune_on_a_local_dask_cluster_equals_the_local_process_tune(tmp_path, flights_dir):
    distributed = pytest.importorskip("distributed")
    local = tmp_path / "local.toml"
    assert _tune_cli(flights_dir, local, "--workers", "2") == 0
    # in-process workers (inproc transport): no socket is opened at all
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        dask_out = tmp_path / "dask.toml"
        assert _tune_cli(flights_dir, dask_out, "--scheduler", cluster.scheduler_address) == 0
    assert dask_out.read_text() == local.read_text()
    assert [p["errors"] for p in _points(dask_out)] == [p["errors"] for p in _points(local)]


def test_bad_tune_arguments_are_one_line(tmp_path, flights_dir, capsys):
    out = tmp_path / "t.toml"
    assert main(["tune", "--algorithm", "classical", "--flights", str(tmp_path / "nowhere"), "-o", str(out)]) == 2
    assert _tune_cli(flights_dir, out, "--evaluations", "0") == 2
    assert _tune_cli(flights_dir, out, "--workers", "0") == 2
    assert _tune_cli(flights_dir, out, "--axis-tolerance", "-0.1") == 2
    assert _tune_cli(flights_dir, out, "--axis-tolerance", "nan") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5 and all(line.startswith("polarstar tune: ") for line in err)


def test_a_quick_tune_flies_less_skips_the_limit_and_prints_a_summary(tmp_path, capsys):
    """``--quick`` on the built-in suite (about 25 s of CPU on two workers: the slowest test here)."""
    from app.commands.tune import QUICK_DURATION_SCALE, QUICK_EVALUATIONS
    from app.commands.tune_run import quick_flights

    flights = quick_flights(QUICK_DURATION_SCALE)
    assert "aerobatic" not in [f.name for f in flights] and sum(f.duration_s for f in flights) < 100
    out = tmp_path / "quick.toml"
    assert main(["-q", "tune", "--algorithm", "classical", "--quick", "-o", str(out)]) == 0
    summary = capsys.readouterr().out
    report = (tmp_path / "quick.toml.report.md").read_text()
    assert "not computed (--quick)" in summary and len(summary.splitlines()) <= 8
    assert f"{QUICK_EVALUATIONS['classical']} points of {QUICK_EVALUATIONS['classical']}" in report and "nan" not in report.lower()
    assert len(_points(out)) == QUICK_EVALUATIONS["classical"]


def test_a_latency_budgets_limit_is_the_causal_bound_not_the_optimum_delayed():
    # a cab S late depends on the aircraft up to the present only: its limit rests until the onset
    from cueing.evaluation.optimum import causal_bound

    params, flight = CueingParams(), onset_suite()["surge-step"]
    late = tuning.flight_limit(params, flight, 0.05)
    now = tuning.flight_limit(params, flight, 0.0)
    bound = causal_bound(params, flight, rate_weights=(1.0,)).errors[0]
    assert late.errors == tuple(bound[a] for a in tuning.AXES) and late.scored == now.scored
    fx, q = tuning.AXES.index("fx"), tuning.AXES.index("q")
    assert late.errors[fx] ** 2 + late.errors[q] ** 2 > 1.5 * (now.errors[fx] ** 2 + now.errors[q] ** 2)
