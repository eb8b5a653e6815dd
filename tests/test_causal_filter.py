"""The least-squares causal tilt filter (cueing/evaluation/causal_filter.py): it finds the filter
where the best one is known, its cost is the optimum's model's, and its constraints hold."""

import math

import numpy as np
import pytest

from cueing.evaluation.causal_filter import PITCH, ROLL, CausalFilter, fit_causal_filter, linear_cues, pair_cost, run_filter
from cueing.params import DEFAULT_PARAMS
from kinematics import G_MPS2

P = DEFAULT_PARAMS
T, L = P.dt_s, P.head_offset_m


def _smooth(rng, n, amplitude):
    """A smooth random signal from rest (noise through three first-order low-passes of 0.3 s)."""
    x = rng.normal(size=n)
    a = math.exp(-T / 0.3)
    for _ in range(3):
        y = np.empty(n)
        s = 0.0
        for k in range(n):
            s = a * s + (1 - a) * x[k]
            y[k] = s
        x = y
    x *= np.clip(np.arange(n) * T / 0.5, 0.0, 1.0)
    return amplitude * x / np.max(np.abs(x))


@pytest.mark.parametrize("axis", [PITCH, ROLL])
def test_a_reference_a_cab_can_present_exactly_is_presented_exactly(axis):
    # the reference of a tilt history x on the linear model: f = sign (g x - l D^2 x), rate = D x.
    # The causal filter x = sign f / g + (l / g) D rate presents it at zero cost (taps h_force =
    # [sign / g], h_rate = [l / (g T), -l / (g T)]; not the only one: the two inputs are tied), and
    # a zero cost pins the angle (its rate from rest is the reference's): the fit must find x
    rng = np.random.default_rng(7)
    xs = [_smooth(rng, 1500, 0.05) for _ in range(3)]
    refs = [linear_cues(axis, x, T, L) for x in xs]
    known = CausalFilter(axis, T, np.array([axis.sign / G_MPS2]), (L / (G_MPS2 * T)) * np.array([1.0, -1.0]))
    flt = fit_causal_filter(P, axis, refs, taps=40, bounds=False)
    for x, (f, r) in zip(xs, refs):
        assert np.allclose(known.angle(f, r), x, atol=1e-12)
        assert pair_cost(axis, flt.angle(f, r), f, r, T, L) < 1e-8 * pair_cost(axis, 0 * x, f, r, T, L)
        assert np.allclose(flt.angle(f, r), x, atol=2e-5)
    # a filter a tick late is far off
    late = CausalFilter(axis, T, np.r_[0.0, known.h_force_radpmps2], np.r_[0.0, known.h_rate_rad])
    assert pair_cost(axis, late.angle(*refs[0]), *refs[0], T, L) > 1e3 * pair_cost(axis, flt.angle(*refs[0]), *refs[0], T, L)


def test_the_fit_beats_every_other_filter_on_its_own_cost_and_reports_it():
    # a surge step and a pulse: no filter presents them exactly (the head's right-half-plane zero)
    t = np.arange(0.0, 8.0, T)
    step = 2.0 * np.clip((t - 1.0) / 0.1, 0.0, 1.0)
    pulse = 3.0 * ((t > 1.0) & (t < 1.3))
    refs = [(step, np.zeros_like(t)), (pulse, np.zeros_like(t))]
    flt = fit_causal_filter(P, PITCH, refs, taps=200, bounds=False)
    cost = lambda f: sum(pair_cost(PITCH, f.angle(a, b), a, b, T, L) / a.size for a, b in refs)  # noqa: E731
    assert cost(flt) == pytest.approx(flt.cost, rel=1e-6)
    rng = np.random.default_rng(3)
    for _ in range(20):
        other = CausalFilter(PITCH, T, flt.h_force_radpmps2 + 1e-3 * rng.normal(size=200) / 200, flt.h_rate_rad)
        assert cost(other) > cost(flt)
    # the classical-like gravity tilt (a first-order low-pass of 1 s to 1/g) and rest both do worse
    a = math.exp(-T / 1.0)
    lowpass = CausalFilter(PITCH, T, (1 - a) * a ** np.arange(200) / G_MPS2, np.zeros(200))
    rest = CausalFilter(PITCH, T, np.zeros(200), np.zeros(200))
    assert cost(flt) < 0.9 * min(cost(lowpass), cost(rest))


def test_the_bounds_and_the_worst_ratio_hold_on_the_training_flights():
    t = np.arange(0.0, 6.0, T)
    big = 8.0 * np.clip((t - 1.0) / 0.1, 0.0, 1.0)  # a step beyond the 30 deg tilt's 4.9 m/s^2
    pulse = 3.0 * ((t > 1.0) & (t < 1.3))
    refs = [(big, np.zeros_like(t)), (pulse, np.zeros_like(t))]
    free = fit_causal_filter(P, PITCH, refs, taps=150, bounds=False)
    assert np.max(np.abs(free.angle(big, 0 * t))) > P.pitch_bound_rad
    held = fit_causal_filter(P, PITCH, refs, taps=150)
    assert held.constraint_rows > 0
    for f, r in refs:
        x = held.angle(f, r)
        v = np.diff(x, prepend=0.0) / T
        acc = np.diff(v, prepend=0.0) / T
        assert np.max(np.abs(x)) <= P.pitch_bound_rad * (1 + 1e-5)
        assert np.max(np.abs(v)) <= P.pitch_rate_bound_radps * (1 + 1e-5)
        assert np.max(np.abs(acc)) <= P.pitch_accel_bound_radps2 * (1 + 1e-5)
    # the cab at rest scores 1 on every case: the plain fit gives the pulse up for the step (1.05
    # x rest); held to no case worse than rest, it is not (and the step pays for it)
    scales = [math.sqrt(pair_cost(PITCH, 0 * t, f, r, T, L) / t.size) for f, r in refs]
    ratios = lambda flt: [math.sqrt(pair_cost(PITCH, flt.angle(f, r), f, r, T, L) / t.size) / s for (f, r), s in zip(refs, scales)]  # noqa: E731
    plain = ratios(fit_causal_filter(P, PITCH, refs, taps=150, scales=scales))
    tied = ratios(fit_causal_filter(P, PITCH, refs, taps=150, scales=scales, worst_ratio=1.0))
    assert plain[1] > 1.02
    assert max(tied) <= 1.0 + 1e-6
    assert tied[0] > plain[0]
    with pytest.raises(RuntimeError):  # no causal filter is 0.9 x rest on both
        fit_causal_filter(P, PITCH, refs, taps=150, scales=scales, bounds=False, worst_ratio=0.9)


def test_a_run_inside_the_bounds_is_the_filter_itself_and_only_depends_on_the_past():
    t = np.arange(0.0, 5.0, T)
    ref_f = np.zeros((t.size, 3))
    ref_f[:, 2] = -G_MPS2
    ref_f[:, 0] = 1.5 * np.clip((t - 1.0) / 0.2, 0.0, 1.0)
    ref_w = np.zeros((t.size, 3))
    flt = fit_causal_filter(P, PITCH, [(ref_f[:, 0], ref_w[:, 1])], taps=100)
    yaw = np.zeros(t.size)
    limited = run_filter(P, [flt], ref_f, ref_w, yaw)
    raw = run_filter(P, [flt], ref_f, ref_w, yaw, limiter=False)
    assert limited.limited_ticks["pitch"] == 0
    assert np.allclose(limited.angles_rad, raw.angles_rad, atol=1e-12)
    assert limited.errors["fx"] == pytest.approx(raw.errors["fx"], rel=1e-9)
    later = ref_f.copy()
    later[300:, 0] += 1.0  # a change from tick 300 leaves the cab before it as it was
    run = run_filter(P, [flt], later, ref_w, yaw)
    assert np.array_equal(run.angles_rad[:300], limited.angles_rad[:300])


def _step_samples(axis, amplitude, duration_s=8.0):
    """A specific-force step on the axis's pair at 1 s (0.1 s ramp), at 100 Hz, from trim."""
    from cueing.types import MotionSample
    out = []
    for k in range(int(duration_s * 100) + 1):
        t = k * 0.01
        f = amplitude * min(max((t - 1.0) / 0.1, 0.0), 1.0)
        fx, fy = (f, 0.0) if axis is PITCH else (0.0, f)
        out.append(MotionSample(t, (fx, fy, -G_MPS2), (0.0, 0.0, 0.0)))
    return out


def test_through_the_chain_a_surge_step_moves_the_cab_as_the_filter_does_on_its_own():
    # surge tilts in pitch only: no azimuth swing, and a small step stays inside every bound, so
    # the whole chain's cab is the filter's angle of the reference (the feasible stage closes on
    # it exactly); the roll filter, fed nothing, keeps the cab level in roll
    from cueing.evaluation.causal_filter import simulate_through_chain
    from cueing.evaluation.metrics import columns_from_frames
    t = np.arange(0.0, 8.0, T)
    step = 0.5 * np.clip((t - 1.0) / 0.1, 0.0, 1.0)
    flt = fit_causal_filter(P, PITCH, [(step, np.zeros_like(t))], taps=150, bounds=False)
    roll = fit_causal_filter(P, ROLL, [(0.3 * step, np.zeros_like(t))], taps=150, bounds=False)
    cols = columns_from_frames(simulate_through_chain(P, [flt, roll], _step_samples(PITCH, 0.5)))
    ref = np.column_stack([cols["ref_fx"], cols["ref_fy"], cols["ref_fz"]])
    own = flt.angle(ref[:, 0], np.asarray(cols["ref_q"]))
    assert np.max(np.abs(own)) > math.radians(1.0)
    assert np.allclose(cols["pitch"], own, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(cols["roll"])) < 1e-12


def test_through_the_chain_the_cab_never_leaves_its_bounds_whatever_the_filter_asks():
    # a filter with ten times the gravity tilt asks for far more than the platform can give: the
    # chain's AWF and limiter hold the cab inside its angle bound and the realised rates inside
    # the rate bounds
    from cueing.evaluation.causal_filter import simulate_through_chain
    from cueing.evaluation.metrics import columns_from_frames
    greedy = CausalFilter(ROLL, T, np.array([-10.0 / G_MPS2]), np.zeros(1))
    cols = columns_from_frames(simulate_through_chain(P, [greedy], _step_samples(ROLL, 3.0)))
    roll = np.asarray(cols["roll"])
    assert np.max(np.abs(roll)) > 0.5 * P.roll_bound_rad
    assert np.max(np.abs(roll)) <= P.roll_bound_rad + 1e-9
    assert np.max(np.abs(np.diff(roll))) / T <= P.rate_bounds_radps[2] * (1 + 1e-6)
