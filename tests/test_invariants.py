"""Invariants across algorithms for any input: bounds, continuity, finiteness, symmetry, faults.

Inputs are generated signals (steps, chirps, noise, saturating values) with garbage mixed in
(NaN, Inf, absurd magnitudes, time going backwards, time jumps): the garbage is rejected at the
boundary (``MotionSample`` validation, counted) and the cab keeps every bound.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import Pipeline, simulate, tick_times
from cueing.types import MotionSample
from cueing.limits import limit_axis
from kinematics import G_MPS2
from bounds import assert_within_bounds

ALGORITHMS = ["classical", "roma"]

signal = st.one_of(
    st.builds(lambda a, t0: ("step", a, t0), st.floats(-60, 60), st.floats(0, 4)),
    st.builds(lambda a, w0, w1: ("chirp", a, (w0, w1)), st.floats(-30, 30), st.floats(0.05, 2), st.floats(2, 60)),
    st.builds(lambda a, seed: ("noise", a, seed), st.floats(0, 80), st.integers(0, 2**16)),
    st.builds(lambda a: ("saturate", a, None), st.floats(-290, 290)),
)


def render(sig, t):
    kind, a, x = sig
    if kind == "step":
        return np.where(t >= x, a, 0.0)
    if kind == "chirp":
        w0, w1 = x
        return a * np.sin(w0 * t + 0.5 * (w1 - w0) / t[-1] * t * t)
    if kind == "noise":
        return a * np.random.default_rng(x).normal(size=t.size)
    return np.full_like(t, a)


garbage = st.lists(
    st.tuples(st.integers(0, 179), st.sampled_from(["nan", "inf", "-inf", "huge", "back", "jump"])),
    max_size=12,
)


def build_samples(sigs, garbage_list, hz=30.0, n=180):
    """Raw rows as a source would see them, through the MotionSample boundary (counting rejects)."""
    t = np.arange(n) / hz
    cols = [render(s, t) for s in sigs]
    fx, fy = cols[0], cols[1]
    p, q, r = (np.clip(c * 0.1, -40, 40) for c in cols[2:])
    bad = dict(garbage_list)
    out, rejected = [], 0
    offset = 0.0
    for k in range(n):
        tk, vals = t[k] + offset, [fx[k], fy[k], -G_MPS2, p[k], q[k], r[k]]
        kind = bad.get(k)
        if kind in ("nan", "inf", "-inf"):
            vals[k % 6] = float(kind)
        elif kind == "huge":
            vals[k % 6] = 1e12
        elif kind == "back":
            tk -= 0.5
        elif kind == "jump":
            offset += 3.0  # a gap in the source clock (stale, then a new epoch)
            tk += 3.0
        try:
            out.append(MotionSample(tk, vals[:3], vals[3:]))
        except ValueError:
            rejected += 1
    return out, rejected


def check_frames(params, frames):
    """The commanded cab (with the drive limits off, the frames' attitude is the command) within
    every bound, the motors continuous."""
    assert_within_bounds(params, frames, rate_from_angles=False)
    motors = np.array([f.motors_rad for f in frames])
    # motors continuous: no 2*pi or branch jumps beyond what a near-home azimuth swing needs
    dm = np.abs(np.diff(motors, axis=0))
    assert np.all(dm[:, 0] < math.radians(10))  # motor 1 (yaw + spin) never jumps
    # nothing jumps by a branch flip or a wrap; leaving exact level, the azimuth (motors 2, 3) may
    # swing to the new tilt direction, at most a quarter turn thanks to the branch choice
    assert np.all(dm < math.pi / 2 + params.dt_s * max(params.rate_bounds_radps))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(sigs=st.tuples(signal, signal, signal, signal, signal), junk=garbage, algorithm=st.sampled_from(ALGORITHMS))
def test_for_any_input_with_garbage_mixed_in_the_cab_keeps_every_bound_and_stays_finite(sigs, junk, algorithm):
    # the drive limits on (the default): the commanded pose keeps the platform's bounds, the motors their limits
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    samples, _ = build_samples(sigs, junk)
    check_frames(params, _run_live(params, samples))


def _run_live(params, samples):
    pipe = Pipeline(params)
    frames = []
    t0 = samples[0].t_s if samples else 0.0
    # deliver each sample at the tick after it "arrives" (arrival order, not time order)
    arrivals = {}
    for i, s in enumerate(samples):
        arrivals.setdefault(round(i / 30.0 / params.dt_s), []).append(s)
    for k, t in enumerate(tick_times(t0, t0 + 7.0, params.dt_s)):
        frames.append(pipe.step(t, arrivals.get(k, [])))
    return frames


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(sigs=st.tuples(signal, signal, signal, signal, signal), junk=garbage, algorithm=st.sampled_from(ALGORITHMS))
def test_for_any_input_no_motor_ever_exceeds_its_speed_or_acceleration_limit(sigs, junk, algorithm):
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    samples, _ = build_samples(sigs, junk)
    frames = _run_live(params, samples)
    off = _run_live(params.replace(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0), samples)
    T = params.dt_s
    m = np.array([f.motors_rad for f in frames])
    v = np.diff(np.vstack([np.zeros(3), m]), axis=0) / T
    a = np.diff(np.vstack([np.zeros(3), v]), axis=0) / T
    assert np.all(np.isfinite(m))
    assert np.max(np.abs(v)) <= params.motor_speed_limit_radps * (1 + 1e-9)
    assert np.max(np.abs(a)) <= params.motor_accel_limit_radps2 * (1 + 1e-9)
    assert np.allclose([f.motor_speed_radps for f in frames], v, atol=1e-9)
    # motor_error is the rotation angle between the realised pose (cab columns) and the commanded one
    err = np.array([f.motor_attitude_error_rad for f in frames])
    angle = np.array([_rotation_angle(f.cab_rad, f.cab_cmd_rad) for f in frames])
    np.testing.assert_allclose(err, angle, atol=1e-6)
    # limits off: the command is realised exactly, every tick
    assert all(f.cab_rad == f.cab_cmd_rad and f.motor_attitude_error_rad == 0.0 for f in off)


def _xyz(yaw, pitch, roll):
    cz, sz, cy, sy, cx, sx = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def _rotation_angle(a, b) -> float:
    """The angle of the rotation between two XYZ poses (from the quaternion-free axis-angle form)."""
    d = _xyz(*a).T @ _xyz(*b)
    skew = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    return float(np.arctan2(np.linalg.norm(skew), np.trace(d) - 1.0))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_mirroring_the_lateral_input_mirrors_roll_and_yaw_and_leaves_pitch(algorithm):
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    t = np.arange(0, 12, 1 / 30)
    fx, fy = 1.5 * np.sin(0.7 * t), 2.0 * (t > 1) - 1.0 * np.sin(1.9 * t)
    p, q, r = 0.3 * np.sin(1.1 * t), 0.1 * np.cos(0.5 * t), 0.25 * (t > 2)
    a = [MotionSample(t[k], (fx[k], fy[k], -G_MPS2), (p[k], q[k], r[k])) for k in range(t.size)]
    b = [MotionSample(t[k], (fx[k], -fy[k], -G_MPS2), (-p[k], q[k], -r[k])) for k in range(t.size)]
    _, fa = simulate(params, a)
    _, fb = simulate(params, b)
    # the commanded pose mirrors exactly
    ya, pa, ra = np.array([f.cab_cmd_rad for f in fa]).T
    yb, pb, rb = np.array([f.cab_cmd_rad for f in fb]).T
    np.testing.assert_allclose(yb, -ya, atol=1e-12)
    np.testing.assert_allclose(rb, -ra, atol=1e-12)
    np.testing.assert_allclose(pb, pa, atol=1e-12)
    # the realised one within what the drives' own asymmetry allows (motor 3 = azimuth + tilt on
    # one branch, azimuth - tilt on the mirrored one: the two may meet a motor limit on different
    # ticks for a few ticks after the azimuth gate opens)
    ya, pa, ra = np.array([f.cab_rad for f in fa]).T
    yb, pb, rb = np.array([f.cab_rad for f in fb]).T
    np.testing.assert_allclose(yb, -ya, atol=1e-4)
    np.testing.assert_allclose(rb, -ra, atol=1e-4)
    np.testing.assert_allclose(pb, pa, atol=1e-4)
    fya = np.array([f.cab_specific_force_mps2[1] for f in fa])
    fyb = np.array([f.cab_specific_force_mps2[1] for f in fb])
    np.testing.assert_allclose(fyb, -fya, atol=0.017)  # a tenth of the 0.17 m/s^2 threshold


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_surge_step_washes_out_to_the_tilt_it_needs_and_nothing_more(algorithm):
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    t = np.arange(0, 40, 1 / 30)
    samples = [MotionSample(tk, (1.0 if tk > 1 else 0.0, 0.0, -G_MPS2), (0.0, 0.0, 0.0)) for tk in t]
    _, frames = simulate(params, samples)
    ang = np.array([f.cab_rad for f in frames])
    need = math.asin(params.tilt_scale * 1.0 / G_MPS2)
    assert ang[-1, 1] == pytest.approx(need, rel=1e-6)
    assert abs(ang[-1, 0]) < 1e-12 and abs(ang[-1, 2]) < 1e-12
    late = np.array([f.t_s for f in frames]) > 30
    assert np.max(np.abs(ang[late, 1] - need)) < 1e-6  # settled: no drift, no overshoot left


def test_a_feed_that_stops_brings_the_cab_home_and_says_why():
    params = DEFAULT_PARAMS
    t = np.arange(0, 10, 1 / 30)
    samples = [MotionSample(tk, (3.0, 2.0, -G_MPS2), (0.0, 0.0, 0.1)) for tk in t]
    _, frames = simulate(params, samples, t_end_s=60.0)  # the log ends at 10 s, the loop goes on
    ang = np.array([f.cab_rad for f in frames])
    tt = np.array([f.t_s for f in frames])
    assert np.max(np.abs(ang[tt > 50])) < 1e-9  # home
    assert all(f.stale for f in frames if f.t_s > 10.6)
    rate = np.array([f.cab_rate_radps for f in frames])
    fading = tt > 10.6
    assert np.max(np.abs(rate[fading, 1:])) <= params.tilt_rate_limit_radps + 1e-9
    assert np.max(np.abs(rate[fading, 0])) <= params.yaw_indifference_radps + 1e-9


@settings(max_examples=300, deadline=None)
@example(target=0.0, x=-0.5625, v=1.0, rate=1.0, accel=0.25)  # outside -B, too fast for +B
@example(target=0.3, x=0.0, v=2.5, rate=1.0, accel=1.0)  # faster than the rate bound only
@given(
    target=st.floats(-1.0, 1.0), x=st.floats(-0.6, 0.6), v=st.floats(-3.0, 3.0),
    rate=st.floats(0.01, 2.0), accel=st.floats(0.1, 10.0),
)
def test_the_platform_limiter_is_the_same_either_way_even_from_beyond_its_rate_bound(target, x, v, rate, accel):
    # mirrored input, mirrored output: also from a state faster than the rate bound (a bound
    # lowered under the cab, a tilt channel's shrinking share), which slows down at A either way
    dt = 0.01
    x1, v1, a1, why = limit_axis(target, x, v, 0.5, rate, accel, dt)
    y1, w1, b1, why_b = limit_axis(-target, -x, -v, 0.5, rate, accel, dt)
    assert (y1, w1, b1, why_b) == (-x1, -v1, -a1, why)
    if abs(v) > rate + accel * dt and abs(x) < 0.3:  # far from the angle bound: only the rate bound
        assert abs(v1 - v) <= accel * dt * (1 + 1e-12)
