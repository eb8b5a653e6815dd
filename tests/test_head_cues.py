"""What the pilot feels at the head: physics facts about specific force and rates in cab axes."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics import G_MPS2, head_cues, head_cues_from_history

L = 0.55
DT = 0.01


def hist(yaw, pitch, roll):
    return head_cues_from_history(yaw, pitch, roll, DT, L)


def test_a_level_cab_at_rest_reads_minus_g_on_z():
    z = np.zeros(50)
    f, w = hist(z, z, z)
    np.testing.assert_allclose(f, np.tile([0.0, 0.0, -G_MPS2], (50, 1)), atol=1e-12)
    np.testing.assert_allclose(w, 0.0, atol=1e-12)
    fe, we = head_cues((0, 0, 0), (0, 0, 0), (0, 0, 0), L)
    assert fe == pytest.approx((0.0, 0.0, -G_MPS2))


@pytest.mark.parametrize("theta_deg", [2.0, 10.0, 30.0])
def test_a_cab_held_pitched_up_reads_g_sin_theta_forward(theta_deg):
    th = math.radians(theta_deg)
    z = np.zeros(20)
    f, _ = hist(z, z + th, z)
    np.testing.assert_allclose(f[:, 0], G_MPS2 * math.sin(th), atol=1e-9)
    np.testing.assert_allclose(f[:, 2], -G_MPS2 * math.cos(th), atol=1e-9)


@pytest.mark.parametrize("phi_deg", [2.0, 15.0])
def test_a_cab_held_rolled_right_reads_minus_g_sin_phi_sideways(phi_deg):
    ph = math.radians(phi_deg)
    z = np.zeros(20)
    f, _ = hist(z, z, z + ph)
    np.testing.assert_allclose(f[:, 1], -G_MPS2 * math.sin(ph), atol=1e-9)


def test_a_pitch_angular_acceleration_pushes_the_head_by_minus_l_alpha():
    # constant alpha from rest at level: at t = 0 only the tangential term acts
    alpha = 3.0
    t = np.arange(0, 0.2, DT)
    pitch = 0.5 * alpha * t**2
    f, w = hist(0 * t, pitch, 0 * t)
    assert f[0, 0] == pytest.approx(-L * alpha, rel=1e-6)
    # later, gravity and the centripetal term join: f_x = g sin(th) - l alpha cos-terms
    k = 10
    expected = G_MPS2 * math.sin(pitch[k]) - L * alpha
    assert f[k, 0] == pytest.approx(expected, abs=1e-3)
    # the centripetal term pulls the head toward the pivot: +l q^2 on z (down, toward the pivot)
    q = alpha * t[k]
    assert f[k, 2] == pytest.approx(-G_MPS2 * math.cos(pitch[k]) + L * q * q, abs=1e-3)
    np.testing.assert_allclose(w[:, 1], alpha * t, atol=1e-5)


def test_a_roll_angular_acceleration_pushes_the_head_by_plus_l_alpha_sideways():
    alpha = 2.0
    t = np.arange(0, 0.1, DT)
    f, _ = hist(0 * t, 0 * t, 0.5 * alpha * t**2)
    assert f[0, 1] == pytest.approx(L * alpha, rel=1e-6)


def test_a_constant_yaw_rate_about_the_vertical_gives_no_lateral_force_at_a_head_on_the_axis():
    r = 1.3
    t = np.arange(0, 2, DT)
    f, w = hist(r * t, 0 * t, 0 * t)
    np.testing.assert_allclose(f[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(w[:, 2], r, rtol=1e-4)


def test_yaw_rate_of_a_pitched_cab_shows_up_as_body_p_and_r():
    # yawing with the cab pitched: omega_body = (-r sin th, 0, r cos th)
    r, th = 0.8, math.radians(20)
    t = np.arange(0, 1, DT)
    _, w = hist(r * t, 0 * t + th, 0 * t)
    np.testing.assert_allclose(w[:, 0], -r * math.sin(th), atol=1e-4)
    np.testing.assert_allclose(w[:, 2], r * math.cos(th), atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(
    amps=st.tuples(*[st.floats(0.0, 0.5)] * 3),
    freqs=st.tuples(*[st.floats(0.1, 3.0)] * 3),
    phases=st.tuples(*[st.floats(0.0, 6.28)] * 3),
)
def test_the_exact_per_tick_evaluator_agrees_with_finite_differences_of_the_attitude(amps, freqs, phases):
    t = np.arange(0, 3, DT)
    ang = [a * np.sin(w * t + p) for a, w, p in zip(amps, freqs, phases)]
    rate = [a * w * np.cos(w * t + p) for a, w, p in zip(amps, freqs, phases)]
    acc = [-a * w * w * np.sin(w * t + p) for a, w, p in zip(amps, freqs, phases)]
    f_h, w_h = hist(*ang)
    f_e = np.array([head_cues(tuple(a[k] for a in ang), tuple(v[k] for v in rate), tuple(c[k] for c in acc), L)[0] for k in range(t.size)])
    w_e = np.array([head_cues(tuple(a[k] for a in ang), tuple(v[k] for v in rate), tuple(c[k] for c in acc), L)[1] for k in range(t.size)])
    # interior points: second-order central differences
    np.testing.assert_allclose(f_h[1:-1], f_e[1:-1], atol=2e-3)
    np.testing.assert_allclose(w_h[1:-1], w_e[1:-1], atol=2e-3)


def test_history_needs_enough_samples_and_a_positive_dt():
    with pytest.raises(ValueError):
        head_cues_from_history([0, 0], [0, 0], [0, 0], DT, L)
    with pytest.raises(ValueError):
        head_cues_from_history(np.zeros(5), np.zeros(5), np.zeros(5), 0.0, L)
