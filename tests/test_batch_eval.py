"""The fast offline evaluation (cueing/evaluation/batch.py) gives the numbers simulate + metrics
give, for every algorithm it covers, compiled or not, on built-in and random flights with random
valid parameters; what it does not cover goes through simulate and is equal too."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from cueing.evaluation import batch
from cueing.evaluation.optimum import _bounds_held, manoeuvre_suite
from cueing.evaluation.scenarios import onset_suite
from cueing.params import _RANGES, CueingParams, ParamsError
from cueing.pipeline import simulate
from cueing.types import MotionSample
from kinematics import G_MPS2
from signals import render, signal_strategy

try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

#: the loops a run can take: the compiled one (numba installed) and the plain-Python one
LOOPS = [pytest.param(True, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(False, id="python")]

FLIGHTS = [*manoeuvre_suite(duration_scale=0.15).values(), *list(onset_suite().values())[:3]]
PARAM_SETS = [
    CueingParams(algorithm="classical"),
    CueingParams(algorithm="roma"),
    CueingParams(algorithm="roma", onset_mode="paper", resampler="hold"),
    CueingParams(algorithm="roma", resampler="extrapolate", onset_gain_kp=40.0, pitch_bound_rad=math.radians(12), tilt_scale=1.0, sf_highpass_radps=1.0),
    CueingParams(algorithm="classical", dt_s=0.02, stale_timeout_s=0.1, roll_accel_bound_radps2=math.radians(40)),
    # the drive stage off (the exact inverse), and the azimuth gate off with the drives on
    CueingParams(algorithm="roma", motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0),
    CueingParams(algorithm="classical", azimuth_gate_max_s=0.0),
    # drives slow enough to leave the exact inverse often, the gate held longer
    CueingParams(algorithm="roma", motor_speed_limit_radps=math.radians(60), motor_accel_limit_radps2=math.radians(300), azimuth_gate_max_s=1.5),
]


def _expected(params_list, flights, **kw):
    return np.array([[batch.evaluate_by_simulation(p, f, **kw) for f in flights] for p in params_list])


@pytest.mark.parametrize("compiled", LOOPS)
def test_fast_evaluation_equals_simulate_and_metrics_on_the_builtin_flights(compiled):
    got = batch.evaluate(PARAM_SETS, FLIGHTS, compiled=compiled)
    assert got.shape == (len(PARAM_SETS), len(FLIGHTS), 5)
    np.testing.assert_array_equal(got, _expected(PARAM_SETS, FLIGHTS))


@pytest.mark.parametrize("compiled", LOOPS)
def test_the_bounds_check_is_that_of_simulate_runs(compiled):
    got = batch.evaluate_scores(PARAM_SETS, FLIGHTS[:4], compiled=compiled)
    expected = [[batch.score_by_simulation(p, f) for f in FLIGHTS[:4]] for p in PARAM_SETS]
    np.testing.assert_array_equal(got.errors, np.array([[e for e, _ in row] for row in expected]))
    np.testing.assert_array_equal(got.bounds_held, np.array([[h for _, h in row] for row in expected]))


@pytest.mark.parametrize("field, axis, excess", [("cab_cmd_rad", 1, 1e-8), ("cab_cmd_rate_radps", 0, 1e-8), ("cab_cmd_accel_radps2", 2, 1e-5)])
def test_bounds_held_agrees_with_the_optimum_modules_check_on_a_run_that_breaks_a_bound(field, axis, excess):
    # both check the commanded pose (the limiter's promise), not the realised one (the drives')
    p = PARAM_SETS[1]
    _, frames = simulate(p, FLIGHTS[0])
    bound = {"cab_cmd_rad": p.angle_bounds_rad, "cab_cmd_rate_radps": p.rate_bounds_radps, "cab_cmd_accel_radps2": p.accel_bounds_radps2}[field][axis]
    for value, held in ((bound + excess, False), (-bound, True)):
        v = list(getattr(frames[5], field))
        v[axis] = value
        broken = [*frames[:5], dataclasses.replace(frames[5], **{field: tuple(v)}), *frames[6:]]
        arrays = [np.array([getattr(fr, name) for fr in broken]) for name in ("cab_cmd_rad", "cab_cmd_rate_radps", "cab_cmd_accel_radps2")]
        assert batch.bounds_held(p, *arrays) is held
        assert _bounds_held(p, broken) is held


@pytest.mark.parametrize("compiled", LOOPS)
def test_the_fast_loop_gives_the_realised_cab_and_the_commanded_one_as_the_frames_do(compiled):
    # slow drives: the realised cab leaves the commanded one, so a loop without the drive stage
    # (or scoring the commanded cab) differs; the gate holds the cab level at the start of a turn
    p = PARAM_SETS[-1]
    realised_off = 0.0
    for flight in FLIGHTS[:4]:
        _, frames = simulate(p, flight)
        cab = batch.cues_at_head(p, batch.presented_reference(p, flight), compiled=compiled)
        want = np.array([[*fr.cab_specific_force_mps2, *fr.cab_omega_radps, *fr.cab_rad, *fr.cab_rate_radps, *fr.cab_accel_radps2, *fr.cab_cmd_rad, *fr.cab_cmd_rate_radps, *fr.cab_cmd_accel_radps2] for fr in frames])
        np.testing.assert_array_equal(cab, want)
        realised_off = max(realised_off, float(np.max(np.abs(want[:, 6:9] - want[:, 15:18]))))
    assert realised_off > 1e-3  # the drives did shape these runs


@pytest.mark.parametrize("compiled", LOOPS)
def test_drives_with_a_speed_limit_and_no_acceleration_limit_score_as_simulate(compiled):
    # motor_accel_limit_radps2 = 0 is no limit: every motor may reach its goal in one tick (it
    # made the drive stage's braking speed inf * 0 = NaN, a crash, before)
    p = CueingParams(algorithm="classical", dt_s=0.0625, motor_accel_limit_radps2=0.0)
    flight = [MotionSample(t, (0.0, 1.0, -G_MPS2), (0.0, 0.0, 0.0)) for t in (0.0, 0.05)]
    got = batch.evaluate_scores([p], [flight, FLIGHTS[0]], compiled=compiled)
    expected = [batch.score_by_simulation(p, f) for f in (flight, FLIGHTS[0])]
    np.testing.assert_array_equal(got.errors[0], np.array([e for e, _ in expected]))
    assert np.all(np.isfinite(got.errors))


def test_the_drive_limits_and_the_azimuth_gate_change_the_scores_the_fast_loop_gives():
    # each switch matters on these flights, so the equality tests above hold them on and off
    base = CueingParams(algorithm="roma")
    variants = [base, dataclasses.replace(base, motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0), dataclasses.replace(base, azimuth_gate_max_s=0.0)]
    got = batch.evaluate(variants, FLIGHTS)
    assert not np.array_equal(got[0], got[1]) and not np.array_equal(got[0], got[2])
    np.testing.assert_array_equal(got, _expected(variants, FLIGHTS))


def test_classical_and_roma_run_on_the_fast_loop_not_through_simulate(monkeypatch):
    def refuse(*a, **kw):
        raise AssertionError("simulate was called for a run the fast path covers")

    expected = _expected(PARAM_SETS[:3], FLIGHTS[:2])
    monkeypatch.setattr(batch, "simulate", refuse)
    monkeypatch.setattr(batch, "_REFERENCE_CACHE", type(batch._REFERENCE_CACHE)())
    np.testing.assert_array_equal(batch.evaluate(PARAM_SETS[:3], FLIGHTS[:2]), expected)


def test_the_fast_loop_knows_every_parameter_of_the_chain():
    # a new field (a new stage, e.g. the drive limits) must be wired into batch._run_flight, or
    # listed in COVERED_FIELDS when it cannot change the cues; until then every run falls back
    unknown = {f.name for f in fields(CueingParams)} - batch.COVERED_FIELDS
    assert not unknown, f"batch.py does not cover {sorted(unknown)}"
    assert batch.fast_path_covers(CueingParams()) and not batch.fast_path_covers(CueingParams(algorithm="mpc"))


def test_mpc_is_scored_through_simulate_with_the_same_numbers():
    p = CueingParams(algorithm="mpc", mpc_horizon_s=0.5, mpc_moves=10)
    flights = [FLIGHTS[-1][:60]]
    np.testing.assert_array_equal(batch.evaluate([p], flights), _expected([p], flights))


def _stalling_flight():
    t = np.arange(0.0, 4.0, 1 / 30)
    t = np.where(t > 2.0, t + 1.0, t)  # a 1 s gap: the feed goes stale and the cab fades
    return [MotionSample(float(tk), (2.0 * math.sin(tk), 0.5, -G_MPS2), (0.0, 0.1 * math.cos(tk), 0.05)) for tk in t]


@pytest.mark.parametrize("compiled", LOOPS)
def test_a_flight_whose_feed_goes_stale_is_scored_through_simulate_with_the_same_numbers(compiled):
    flight = _stalling_flight()
    assert batch.presented_reference(CueingParams(), flight).any_stale
    got = batch.evaluate(PARAM_SETS[:2], [flight, FLIGHTS[0]], compiled=compiled)
    np.testing.assert_array_equal(got, _expected(PARAM_SETS[:2], [flight, FLIGHTS[0]]))


@pytest.mark.parametrize("compiled", LOOPS)
def test_start_and_end_times_per_flight_are_those_simulate_takes(compiled):
    flights = FLIGHTS[:3]
    starts, ends = [0.5, None, 0.03], [4.0, 2.5, None]
    got = batch.evaluate(PARAM_SETS[:2], flights, t_start_s=starts, t_end_s=ends, compiled=compiled)
    expected = np.array([[batch.evaluate_by_simulation(p, f, t_start_s=a, t_end_s=b) for f, a, b in zip(flights, starts, ends)] for p in PARAM_SETS[:2]])
    np.testing.assert_array_equal(got, expected)
    # ticks before the first sample are stale: simulate scores them, and so does evaluate
    np.testing.assert_array_equal(batch.evaluate(PARAM_SETS[:1], flights[:1], t_start_s=-0.2), _expected(PARAM_SETS[:1], flights[:1], t_start_s=-0.2))


def test_one_batch_equals_one_call_per_candidate_and_per_flight():
    whole = batch.evaluate(PARAM_SETS, FLIGHTS[:3])
    for i, p in enumerate(PARAM_SETS):
        for j, f in enumerate(FLIGHTS[:3]):
            np.testing.assert_array_equal(batch.evaluate([p], [f])[0, 0], whole[i, j])


def test_a_start_time_list_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match="t_start_s: 1 values for 2 flights"):
        batch.evaluate(PARAM_SETS[:1], FLIGHTS[:2], t_start_s=[0.0])


# --- random valid parameters on random signals -----------------------------------------------------

#: the fields the fast loop reads, drawn over their whole ranges (the MPC's are not read by it)
RANDOM_FIELDS = sorted(n for n in _RANGES if not n.startswith("mpc_"))


@st.composite
def random_params(draw):
    values = {n: draw(st.floats(*_RANGES[n])) for n in RANDOM_FIELDS if draw(st.booleans())}
    values["algorithm"] = draw(st.sampled_from(batch.FAST_ALGORITHMS))
    values["onset_mode"] = draw(st.sampled_from(("damped", "paper")))
    values["resampler"] = draw(st.sampled_from(("hold", "linear", "extrapolate")))
    if "dt_s" in values:
        values["dt_s"] = draw(st.floats(0.002, 0.1))  # the whole range but for the slowest ticks
    try:
        return CueingParams(**values)
    except ParamsError:
        assume(False)


@st.composite
def random_flight(draw):
    hz = draw(st.sampled_from((20.0, 30.0, 50.0, 100.0)))
    n = draw(st.integers(int(0.2 * hz) + 2, int(3.0 * hz)))  # at least 0.2 s: a flight with a scored tick (a shorter one has no score to compare)
    jitter = draw(st.floats(0.0, 0.45))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    t = np.arange(n) / hz + jitter / hz * rng.uniform(-1.0, 1.0, n)
    if draw(st.booleans()):
        t[rng.integers(0, n)] -= 0.5 / hz  # an out-of-order sample (rejected)
    sig = [render(draw(signal_strategy(step_amp=8.0, sine_amp=5.0, noise_amp=4.0)), n, hz) for _ in range(5)]
    return [MotionSample(float(t[k]), (sig[0][k], sig[1][k], -G_MPS2), (0.1 * sig[2][k], 0.1 * sig[3][k], 0.1 * sig[4][k])) for k in range(n)]


@pytest.mark.parametrize("compiled", LOOPS)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(params_list=st.lists(random_params(), min_size=1, max_size=3), flights=st.lists(random_flight(), min_size=1, max_size=3))
def test_fast_evaluation_equals_simulate_on_random_parameters_and_signals(compiled, params_list, flights):
    got = batch.evaluate_scores(params_list, flights, compiled=compiled)
    expected = [[batch.score_by_simulation(p, f) for f in flights] for p in params_list]
    np.testing.assert_allclose(got.errors, np.array([[e for e, _ in row] for row in expected]), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(got.bounds_held, np.array([[h for _, h in row] for row in expected]))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_a_loop_numba_cannot_compile_runs_as_plain_python_with_a_warning(monkeypatch):
    from numba.core.errors import TypingError

    def cannot_compile(*args):
        raise TypingError("a stage numba cannot type")

    monkeypatch.setitem(batch._FAST, "loop", cannot_compile)
    monkeypatch.setattr(batch, "_CANDIDATES", type(batch._CANDIDATES)())
    with pytest.warns(RuntimeWarning, match="failed to compile"):
        got = batch.evaluate(PARAM_SETS[:2], FLIGHTS[:2])
    np.testing.assert_array_equal(got, _expected(PARAM_SETS[:2], FLIGHTS[:2]))
    assert batch._FAST["loop"] is None  # not tried again in this process


def test_without_numba_the_same_loop_runs_as_plain_python(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.setattr(batch, "_FAST", {})
    monkeypatch.setattr(batch, "_CANDIDATES", type(batch._CANDIDATES)())
    np.testing.assert_array_equal(batch.evaluate(PARAM_SETS[:2], FLIGHTS[:2]), _expected(PARAM_SETS[:2], FLIGHTS[:2]))
    assert batch._FAST["loop"] is None
    with pytest.raises(RuntimeError, match="numba is not installed"):
        batch.evaluate(PARAM_SETS[:1], FLIGHTS[:1], compiled=True)


def _hypot_pairs(n: int):
    rng = np.random.default_rng(7)
    x = rng.uniform(-1.0, 1.0, n)
    y = np.concatenate([
        rng.uniform(-1.0, 1.0, n // 4),
        x[n // 4:n // 2] * (1.0 + rng.uniform(-1e-6, 1e-6, n // 4)),  # nearly equal legs
        x[n // 2:3 * n // 4] * 10.0 ** rng.uniform(-10.0, 0.0, n // 4),  # one leg far shorter
        np.ldexp(rng.uniform(0.5, 1.0, n - 3 * (n // 4)), rng.integers(-1074, 1000, n - 3 * (n // 4))),
    ])
    pairs = [(float(a), float(b)) for a, b in zip(x, y)]
    return pairs + [(0.0, 0.0), (0.0, -3.0), (5e-324, 5e-324), (1e-310, 3e-310), (math.inf, 1.0), (1.0, math.nan), (3.0, 4.0)]


def test_the_hypot_compiled_code_calls_rounds_as_pythons_math_hypot():
    # numba's math.hypot is the C library's, an ulp off CPython's now and then: enough to make
    # the drive stage's realised pitch differ from simulate in the last bit
    pairs = _hypot_pairs(40_000)
    got = [batch.hypot_rounded(a, b) for a, b in pairs]
    want = [math.hypot(a, b) for a, b in pairs]
    np.testing.assert_array_equal(np.array(got), np.array(want))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_the_hypot_still_rounds_as_pythons_and_the_c_librarys_does_not_always():
    import numba

    pairs = _hypot_pairs(200_000)
    a, b = np.array(pairs).T
    ours = numba.njit(lambda a, b, f: np.array([f(a[i], b[i]) for i in range(len(a))]))
    compiled = batch._compiled(batch.hypot_rounded, numba.njit, {})
    want = np.array([math.hypot(x, y) for x, y in pairs])
    np.testing.assert_array_equal(ours(a, b, compiled), want)
    libm = numba.njit(lambda a, b: np.array([math.hypot(a[i], b[i]) for i in range(len(a))]))(a, b)
    assert np.any(libm != want)  # else the swap would not be needed (and this test could not fail)
