"""The cueing chain: washout physics, limits for any input, determinism and chunking."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import signal

from cueing.filters import bilinear, biquad_filter, biquad_steady_state, biquad_step, design_highpass1, design_highpass2, design_lowpass2
from cueing.limits import limit_axis
from cueing.params import CueingParams
from cueing.pipeline import Pipeline, simulate
from cueing.types import MotionSample
from bounds import assert_motors_within_limits, assert_within_bounds
from signals import samples_from_signals, signal_strategy
from kinematics import G_MPS2

D = math.radians
P_ROMA = CueingParams(algorithm="roma")
P_CLASSICAL = CueingParams(algorithm="classical")
ALL = [P_CLASSICAL, P_ROMA, CueingParams(algorithm="roma", onset_mode="paper")]


def samples_of(fx=lambda t: 0.0, fy=lambda t: 0.0, p=lambda t: 0.0, q=lambda t: 0.0, r=lambda t: 0.0, seconds=20.0, hz=30.0):
    n = int(seconds * hz)
    return [MotionSample(k / hz, (fx(k / hz), fy(k / hz), -G_MPS2), (p(k / hz), q(k / hz), r(k / hz))) for k in range(n)]


def arr(frames, attr, i):
    return np.array([getattr(f, attr)[i] for f in frames])


# ------------------------------------------------------------------------------ filters ----


@pytest.mark.parametrize(
    "design",
    [lambda: design_highpass2(2.5, 1.0, 0.01), lambda: design_lowpass2(5.0, 1.0, 0.01), lambda: design_highpass1(1.0, 0.01)],
)
def test_stepping_a_filter_sample_by_sample_equals_scipy_lfilter(design):
    c = design()
    x = np.random.default_rng(0).normal(size=500)
    y_batch, zf = biquad_filter(c, x)
    z = (0.0, 0.0)
    ys = []
    for v in x:
        y, z = biquad_step(c, z, float(v))
        ys.append(y)
    np.testing.assert_allclose(ys, y_batch, atol=1e-12)
    assert z == pytest.approx(zf)


@settings(max_examples=300, deadline=None)
@given(w=st.floats(1e-2, 1e2), zeta=st.floats(0.1, 2.0), fs=st.floats(1.0, 1e3), order=st.sampled_from(("hp2", "lp2", "hp1")))
def test_the_bilinear_transform_is_scipys_bit_for_bit(w, zeta, fs, order):
    num, den = {"hp2": ([1.0, 0.0, 0.0], [1.0, 2 * zeta * w, w * w]), "lp2": ([w * w], [1.0, 2 * zeta * w, w * w]), "hp1": ([1.0, 0.0], [1.0, w])}[order]
    b, a = bilinear(num, den, fs)
    b_scipy, a_scipy = signal.bilinear(num, den, fs=fs)
    np.testing.assert_array_equal(b, np.atleast_1d(b_scipy))
    np.testing.assert_array_equal(a, a_scipy)


def test_filters_have_the_designed_response_at_the_cutoff():
    c = design_highpass2(2.5, 1.0, 0.01)
    b, a = c.ba
    _, h = signal.freqz(b, a, worN=[2.5 * 0.01])
    assert abs(h[0]) == pytest.approx(0.5, rel=1e-6)  # s^2/(s+w)^2 at s = jw: |.| = 1/2
    c = design_lowpass2(5.0, 1.0, 0.01)
    assert (c.b0 + c.b1 + c.b2) / (1 + c.a1 + c.a2) == pytest.approx(1.0)


def test_a_steady_state_start_gives_no_transient():
    c = design_highpass2(2.5, 1.0, 0.01)
    z = biquad_steady_state(c, 3.0)
    for _ in range(10):
        y, z = biquad_step(c, z, 3.0)
        assert abs(y) < 1e-12


# ------------------------------------------------------------------------------- physics ----


@pytest.mark.parametrize("params", ALL, ids=["classical", "roma", "roma-paper"])
def test_zero_input_stays_home(params):
    _, frames = simulate(params, samples_of())
    for f in frames:
        assert f.cab_rad == (0.0, 0.0, 0.0)
        assert f.motors_rad == (0.0, 0.0, 0.0)
        assert f.cab_specific_force_mps2 == pytest.approx((0.0, 0.0, -G_MPS2))


@pytest.mark.parametrize("params", ALL, ids=["classical", "roma", "roma-paper"])
def test_sustained_surge_becomes_nose_up_tilt_within_the_tilt_rate_limit(params):
    _, frames = simulate(params, samples_of(fx=lambda t: 2.0 if t >= 1.0 else 0.0, seconds=25))
    pitch = arr(frames, "cab_rad", 1)
    fx = arr(frames, "cab_specific_force_mps2", 0)
    t = np.array([f.t_s for f in frames])
    late = t > 20
    want = math.asin(params.tilt_scale * 2.0 / G_MPS2)
    assert np.all(pitch[late] > 0)
    assert pitch[late][-1] == pytest.approx(want, rel=1e-3)
    assert np.all(fx[late] > 0) and fx[-1] == pytest.approx(params.tilt_scale * 2.0, rel=1e-3)
    # the tilt builds no faster than the tilt-rate threshold once the onset has washed out
    rate = arr(frames, "cab_rate_radps", 1)
    assert np.max(np.abs(rate[t > 8])) <= params.tilt_rate_limit_radps + 1e-9


@pytest.mark.parametrize("params", ALL, ids=["classical", "roma", "roma-paper"])
def test_sustained_sway_right_rolls_the_cab_left(params):
    _, frames = simulate(params, samples_of(fy=lambda t: 1.5 if t >= 1.0 else 0.0, seconds=20))
    roll = arr(frames, "cab_rad", 2)
    fy = arr(frames, "cab_specific_force_mps2", 1)
    assert roll[-1] < 0 and roll[-1] == pytest.approx(-math.asin(params.tilt_scale * 1.5 / G_MPS2), rel=1e-3)
    assert fy[-1] == pytest.approx(params.tilt_scale * 1.5, rel=1e-3)


def test_a_roll_rate_pulse_rolls_the_cab_the_same_way_then_washes_out():
    samples = samples_of(p=lambda t: 0.5 if 1.0 <= t < 1.5 else 0.0, seconds=15)
    # the drive limits off: the roll starts with the pulse
    _, frames = simulate(P_CLASSICAL.replace(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0), samples)
    roll = arr(frames, "cab_rad", 2)
    t = np.array([f.t_s for f in frames])
    assert roll[np.argmin(np.abs(t - 1.5))] > D(5)
    assert abs(roll[-1]) < D(0.5)
    cab_p = arr(frames, "cab_omega_radps", 0)
    assert np.max(cab_p[(t > 1.0) & (t < 1.5)]) > 0.2  # the pilot feels the roll rate
    # on (the default): from level the azimuth first swings onto the roll line (0.36 s), the cab
    # held level meanwhile; then the same way, felt, and no false pitch on the way
    _, frames = simulate(P_CLASSICAL, samples)
    roll = arr(frames, "cab_rad", 2)
    assert np.all(np.abs(roll[t < 1.0 + 0.36]) < 1e-9)
    assert np.max(roll[t < 1.7]) > D(2.5)
    assert abs(roll[-1]) < D(0.5)
    assert np.max(arr(frames, "cab_omega_radps", 0)[(t > 1.0) & (t < 1.5)]) > 0.2
    assert np.max(np.abs(arr(frames, "cab_specific_force_mps2", 0))) < 1e-9


def test_a_yaw_rate_step_yaws_the_cab_then_the_ywf_brings_it_home_at_the_indifference_rate():
    _, frames = simulate(P_ROMA, samples_of(r=lambda t: 0.3 if t >= 1.0 else 0.0, seconds=40))
    yaw = arr(frames, "cab_rad", 0)
    yaw_rate = arr(frames, "cab_rate_radps", 0)
    t = np.array([f.t_s for f in frames])
    assert np.max(yaw) > D(5)
    washing = (t > 10) & (np.abs(yaw) > D(0.5))
    assert np.all(yaw_rate[washing] <= 0)
    assert np.max(np.abs(yaw_rate[washing])) <= P_ROMA.yaw_indifference_radps + 1e-9
    assert abs(yaw[-1]) < abs(np.max(yaw))


def _onset_scores(params, fx):
    """The paper's onset measure: tangential cue -l * alpha at the head against the high-passed
    reference (RMSE and correlation), and the RMSE of the whole f_x at the head (gravity included)."""
    _, frames = simulate(params, samples_of(fx=fx, seconds=8))
    c = design_highpass2(params.sf_highpass_radps, params.sf_highpass_damping, params.dt_s)
    ref = arr(frames, "ref_specific_force_mps2", 0)
    hp, _ = biquad_filter(c, ref - ref[0])
    tang = -params.head_offset_m * arr(frames, "cab_accel_radps2", 1)
    whole = arr(frames, "cab_specific_force_mps2", 0)
    return np.sqrt(np.mean((tang - hp) ** 2)), np.corrcoef(tang, hp)[0, 1], np.sqrt(np.mean((whole - ref) ** 2))


@pytest.mark.parametrize("pulse", [lambda t: 2.0 if t >= 1.0 else 0.0, lambda t: 3.0 if 1.0 <= t < 1.3 else 0.0], ids=["step", "short-pulse"])
def test_roma_gives_the_onset_cue_that_classical_cannot_by_the_papers_measure(pulse):
    e_cl, r_cl, _ = _onset_scores(P_CLASSICAL, pulse)
    e_ro, r_ro, _ = _onset_scores(P_ROMA, pulse)
    assert e_ro < 0.9 * e_cl
    assert r_ro > 0.35 and r_cl < 0  # classical's only tangential cue is its tilt's, of the wrong sign


def test_the_literal_paper_onset_is_an_undamped_spring_that_does_worse_than_classical():
    # eqs. (14)/(20) built from the actual last two angles: documented, kept selectable, not the default
    paper = CueingParams(algorithm="roma", onset_mode="paper")
    e_cl, _, _ = _onset_scores(P_CLASSICAL, lambda t: 2.0 if t >= 1.0 else 0.0)
    e_pa, _, _ = _onset_scores(paper, lambda t: 2.0 if t >= 1.0 else 0.0)
    assert e_pa > e_cl


# ------------------------------------------------------------------------------- limits ----


signals = signal_strategy()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sx=signals,
    sy=signals,
    sp=signals,
    sq=signals,
    sr=signals,
    algo=st.sampled_from(["classical", "roma", "roma-paper"]),
)
def test_any_finite_input_keeps_every_angle_rate_and_acceleration_bound(sx, sy, sp, sq, sr, algo):
    params = {"classical": P_CLASSICAL, "roma": P_ROMA, "roma-paper": ALL[2]}[algo]
    # the drive limits on (the default): the commanded pose within the platform's bounds, every motor within its limits
    _, frames = simulate(params, samples_from_signals(sx, sy, sp, sq, sr, 240, 30.0))
    assert_within_bounds(params, frames)


def test_the_limiter_brakes_in_time_instead_of_hitting_the_bound():
    B, V, A, T = D(30), D(60), D(300), 0.01
    x = v = 0.0
    whys = set()
    for _ in range(400):
        x, v, a, why = limit_axis(10.0, x, v, B, V, A, T)
        whys.add(why)
        assert x <= B and abs(a) <= A * (1 + 1e-12)
    assert x == pytest.approx(B, abs=1e-3) and abs(v) < 1e-6
    assert {"rate", "accel", "brake"} <= whys


def test_a_cab_riding_its_rate_bound_is_reported_limited_only_where_the_limit_really_cut_the_command():
    # riding the bound, the command asks for the bound give or take the last bits of a float: the
    # limiter moves the cab the same either way, and its report must not flip with those bits
    V, A, T = D(60), D(300), 0.01
    x, v = 0.1, V
    for ulps in (-2, -1, 0, 1, 2):
        want = v
        for _ in range(abs(ulps)):
            want = math.nextafter(want, math.copysign(math.inf, ulps))
        x1, v1, _, why = limit_axis(x + want * T, x, v, D(30), V, A, T)
        assert why == "" and v1 == pytest.approx(V, rel=1e-12)
    x1, v1, _, why = limit_axis(x + (V + 1e-4) * T, x, v, D(30), V, A, T)
    assert why == "rate" and v1 == V
    x1, v1, _, why = limit_axis(x - (V + 1e-4) * T, x, -V, D(30), V, A, T)
    assert why == "rate" and v1 == -V


def test_a_lowered_bound_under_the_cab_brings_it_back_without_exceeding_the_rate_and_acceleration_bounds():
    V, A, T = D(60), D(300), 0.01
    x, v = D(29), 0.0
    lowered = D(10)
    for _ in range(300):
        x1, v1, a, why = limit_axis(x, x, v, lowered, V, A, T)
        assert abs(v1) <= V + 1e-12 and abs(a) <= A * (1 + 1e-12)
        assert x1 <= x + 1e-12  # only ever moves back in
        x, v = x1, v1
    assert x <= lowered + 1e-9


# ------------------------------------------------------------------------ determinism ----


def test_a_chunked_run_equals_one_run_bit_for_bit():
    samples = samples_of(fx=lambda t: 2 * math.sin(0.9 * t), fy=lambda t: math.cos(1.3 * t), p=lambda t: 0.2 * math.sin(2 * t), r=lambda t: 0.1, seconds=12)
    _, whole = simulate(P_ROMA, samples)
    cut = 5.0
    a = [s for s in samples if s.t_s <= cut]
    b = [s for s in samples if s.t_s > cut]
    st1, first = simulate(P_ROMA, a, t_end_s=cut)
    _, second = simulate(P_ROMA, b, state=st1, t_start_s=cut + P_ROMA.dt_s, t_end_s=whole[-1].t_s)
    assert len(first) + len(second) == len(whole)
    assert first + second == whole


# ------------------------------------------------------------------------------ staleness ----


def test_a_stalled_source_fades_the_cab_home_at_the_indifference_rate_and_reengages_without_a_jolt():
    hz = 30.0
    on = samples_of(fx=lambda t: 3.0, fy=lambda t: -2.0, seconds=20)
    # feed stops at 20 s and returns at 40 s
    back = [MotionSample(40 + k / hz, (3.0, -2.0, -G_MPS2), (0.0, 0.0, 0.0)) for k in range(int(20 * hz))]
    _, frames = simulate(P_ROMA, on + back)
    t = np.array([f.t_s for f in frames])
    stale = np.array([f.stale for f in frames])
    pitch = arr(frames, "cab_cmd_rad", 1)  # the commanded pose: the fade's and re-engagement's promise
    prate = arr(frames, "cab_cmd_rate_radps", 1)
    acc = arr(frames, "cab_cmd_accel_radps2", 1)
    assert_motors_within_limits(P_ROMA, frames)
    assert not stale[(t > 1) & (t < 20)].any()
    assert stale[(t > 20.6) & (t < 40)].all()
    fading = (t > 20.6) & (t < 40)
    assert np.max(np.abs(prate[fading])) <= P_ROMA.tilt_rate_limit_radps + 1e-9
    assert pitch[np.argmin(np.abs(t - 39.9))] < pitch[np.argmin(np.abs(t - 20.5))]
    # back on: the onset filters restart in steady state, so no tangential jolt at the head
    after = (t >= 40) & (t < 41)
    assert not stale[after][5:].any()
    assert np.max(np.abs(acc[after])) < D(20)
    assert np.max(np.abs(prate[t >= 40])) <= P_ROMA.tilt_rate_limit_radps + 1e-9


def test_samples_with_time_going_backwards_are_rejected_and_counted():
    s = samples_of(seconds=2)
    s = s[:30] + [MotionSample(0.5, (0, 0, -G_MPS2), (0, 0, 0))] + s[30:]
    pipe = Pipeline(P_ROMA)
    for k, smp in enumerate(s):
        f = pipe.step(k / 30.0 + 0.001, [smp])
    assert f.rejected_samples == 1


def test_a_sustained_pitch_rate_as_in_a_turn_leaves_no_sustained_tilt():
    # a coordinated turn's constant q must not hold the cab nose-up (a false surge cue)
    _, frames = simulate(P_CLASSICAL, samples_of(q=lambda t: 0.05 if t >= 1.0 else 0.0, seconds=30))
    pitch = arr(frames, "cab_rad", 1)
    fx = arr(frames, "cab_specific_force_mps2", 0)
    t = np.array([f.t_s for f in frames])
    assert np.max(pitch) > D(0.5)  # the onset of the pitch rate is shown...
    assert abs(pitch[-1]) < D(0.05) and abs(fx[-1]) < 0.01  # ...and washed out
    literal = P_CLASSICAL.replace(rot_angle_washout_radps=0.0)
    _, frames0 = simulate(literal, samples_of(q=lambda t: 0.05 if t >= 1.0 else 0.0, seconds=30))
    assert arr(frames0, "cab_rad", 1)[-1] == pytest.approx(0.05 / literal.rot_highpass_pitch_roll_radps, rel=0.02)
    assert np.all(np.abs(arr(frames, "cab_rate_radps", 1)[t > 10]) < D(3))  # the washout itself is below threshold


def test_a_cab_yawing_with_the_aircraft_passes_through_home_without_a_stop():
    # a yaw-rate doublet swings the cab through zero yaw: the anti-hunting rule (56) is for the
    # washout only and must not hold the cab at zero for a tick (a rate jolt)
    _, frames = simulate(P_CLASSICAL, samples_of(r=lambda t: 0.4 * math.sin(2.0 * (t - 1)) if t > 1 else 0.0, seconds=8))
    yaw = arr(frames, "cab_rad", 0)
    rate = arr(frames, "cab_rate_radps", 0)
    crossings = np.where(np.sign(yaw[1:]) * np.sign(yaw[:-1]) < 0)[0]
    assert len(crossings) >= 3
    for k in crossings:
        assert abs(rate[k + 1]) > 0.05  # still moving right through zero, no stop
        assert np.sign(rate[k + 1]) == np.sign(rate[k])


@pytest.mark.parametrize("fx, fy", [(1.0, 0.5), (-0.3, 1.2), (0.8, -0.8)])
def test_tilt_coordination_heads_straight_for_its_goal(fx, fy):
    # from rest toward a sustained surge and sway: the tilt keeps its direction all the way (the
    # axis with less way to go moves in proportion), so its line needs no turning of the azimuth
    from cueing.stages import TiltState, tilt_step

    params = CueingParams()
    state, path = TiltState(), []
    for _ in range(1500):
        state, (pitch, roll) = tilt_step(params, state, (fx, fy))
        path.append((pitch, roll))
    goal_p, goal_r = path[-1]
    assert goal_p == pytest.approx(math.asin(params.tilt_scale * fx / G_MPS2), rel=1e-6)
    for pitch, roll in path[1:]:
        assert pitch * goal_r == pytest.approx(roll * goal_p, abs=1e-3 * abs(goal_p * goal_r))  # on the line (to 0.03 deg)
