"""Each stage of the chain (cueing/stages.py) against its equation, on constructed cases."""

import math

import numpy as np
import pytest
from scipy import signal

from cueing import stages as sg
from cueing.params import CueingParams
from cueing.pipeline import design
from cueing.resample import MotionRow
from cueing.types import MotionSample
from kinematics import G_MPS2

P = CueingParams()
T = P.dt_s
D = math.radians


def rows_of(n=400, seed=1):
    x = np.random.default_rng(seed).normal(size=(n, 5))
    return [MotionRow(k * T, *x[k, :2], -G_MPS2, *x[k, 2:]) for k in range(n)]


# --- the classical split ------------------------------------------------------------------------------


def test_every_washout_channel_is_its_designed_filter_as_scipy_lfilter_runs_it():
    c = design(P)
    rows = rows_of()
    state, outs = sg.WashoutState(), []
    for row in rows:
        state, y = sg.washout_step(c, state, row)
        outs.append(y)
    outs = np.array(outs)
    x = np.array(rows)
    channels = [
        (c.highpass_force, 1, 0, state.highpass_fx),
        (c.highpass_force, 2, 1, state.highpass_fy),
        (c.lowpass_force, 1, 2, state.lowpass_fx),
        (c.lowpass_force, 2, 3, state.lowpass_fy),
        (c.highpass_pitch_roll, 4, 4, state.highpass_p),
        (c.highpass_pitch_roll, 5, 5, state.highpass_q),
        (c.highpass_yaw, 6, 6, state.highpass_r),
    ]
    for biquad, col_in, col_out, z_final in channels:
        b, a = biquad.ba
        want, zf = signal.lfilter(b, a, x[:, col_in], zi=np.zeros(2))
        np.testing.assert_allclose(outs[:, col_out], want, rtol=0, atol=1e-12)
        assert z_final == pytest.approx(tuple(zf), abs=1e-12)


def test_a_washout_started_in_steady_state_passes_a_constant_without_a_transient():
    c = design(P)
    row = MotionRow(0.0, 2.0, -1.0, -G_MPS2, 0.1, 0.2, 0.3)
    state = sg.washout_steady_state(c, row)
    for _ in range(50):
        state, (hp_fx, hp_fy, lp_fx, lp_fy, hp_p, hp_q, hp_r) = sg.washout_step(c, state, row)
        assert (lp_fx, lp_fy) == pytest.approx((2.0, -1.0), abs=1e-12)
        assert (hp_fx, hp_fy, hp_p, hp_q, hp_r) == pytest.approx((0.0,) * 5, abs=1e-12)


def test_a_motion_row_carries_a_samples_time_force_and_rates_by_name():
    row = MotionRow.of(MotionSample(1.5, (1.0, 2.0, -9.0), (0.1, 0.2, 0.3)))
    assert row == (1.5, 1.0, 2.0, -9.0, 0.1, 0.2, 0.3)
    assert (row.t_s, row.fy_mps2, row.q_radps) == (1.5, 2.0, 0.2)


# --- tilt coordination and the rotational channel -------------------------------------------------------


def test_tilt_coordination_settles_on_asin_of_the_scaled_sustained_force_over_g():
    fx, fy = 1.5, -1.0
    state = sg.TiltState()
    for _ in range(3000):
        state, (pitch, roll) = sg.tilt_step(P, state, (fx, fy))
    assert pitch == pytest.approx(math.asin(P.tilt_scale * fx / G_MPS2), abs=1e-9)
    assert roll == pytest.approx(-math.asin(P.tilt_scale * fy / G_MPS2), abs=1e-9)  # sway right rolls left (FRD)


def test_tilt_coordination_moves_at_no_more_than_the_tilt_rate_threshold_and_does_not_overshoot():
    want = math.asin(P.tilt_scale * 2.0 / G_MPS2)
    state, pitches = sg.TiltState(), []
    for _ in range(1500):
        state, (pitch, _) = sg.tilt_step(P, state, (2.0, 0.0))
        pitches.append(pitch)
    rates = np.diff([0.0, *pitches]) / T
    assert rates.max() <= P.tilt_rate_limit_radps * (1 + 1e-9)
    assert rates.max() >= 0.99 * P.tilt_rate_limit_radps  # the limit, not something slower
    assert np.abs(np.diff(rates)).max() / T <= P.tilt_accel_limit_radps2 * (1 + 1e-6)
    assert max(pitches) <= want + 1e-12


def test_tilt_coordination_stops_at_the_software_tilt_bound_for_any_force():
    state = sg.TiltState()
    for _ in range(6000):
        state, (pitch, roll) = sg.tilt_step(P, state, (50.0, 50.0))
    bound = sg.tilt_bound_rad(P)
    assert pitch == pytest.approx(bound, abs=1e-9) and roll == pytest.approx(-bound, abs=1e-9)


def test_the_rotational_channel_is_a_leaky_integral_of_the_high_passed_rates():
    state = sg.RotationalState(0.1, -0.2)
    state, (pitch, roll) = sg.rotational_step(P, state, (0.3, 0.4))  # (p_hp, q_hp)
    leak = 1.0 - P.rot_angle_washout_radps * T
    assert pitch == pytest.approx(0.1 * leak + 0.4 * T, abs=1e-15)  # pitch integrates q
    assert roll == pytest.approx(-0.2 * leak + 0.3 * T, abs=1e-15)  # roll integrates p
    for _ in range(5000):
        state, (pitch, roll) = sg.rotational_step(P, state, (0.3, 0.4))
    assert (pitch, roll) == pytest.approx((0.4 / P.rot_angle_washout_radps, 0.3 / P.rot_angle_washout_radps), rel=1e-6)


def test_a_high_passed_rate_step_rolls_the_cab_then_the_channel_washes_it_out():
    c = design(P)
    washout = sg.washout_steady_state(c, MotionRow(0.0, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0))
    rot = sg.RotationalState()
    rolls = []
    for k in range(2000):
        washout, y = sg.washout_step(c, washout, MotionRow(k * T, 0.0, 0.0, -G_MPS2, 0.5, 0.0, 0.0))
        rot, (_, roll) = sg.rotational_step(P, rot, (y[4], y[5]))
        rolls.append(roll)
    assert max(rolls) > 0.1 and abs(rolls[-1]) < 0.01 * max(rolls)


# --- YWF, eq. (54) ------------------------------------------------------------------------------------


def test_ywf_follows_the_high_passed_yaw_rate_above_the_indifference_threshold():
    hp_r = 2.0 * P.yaw_indifference_radps
    assert sg.ywf_step(P, 0.3, 0.1, hp_r) == 0.3 + hp_r * T


@pytest.mark.parametrize("yaw", [0.4, -0.4])
def test_ywf_below_the_threshold_returns_home_at_the_indifference_rate_as_eq_54(yaw):
    ind = P.yaw_indifference_radps
    home_rate = -math.copysign(ind, yaw)  # omega_k+1 = -sign(theta_k) omega_indiff
    target = sg.ywf_step(P, yaw, home_rate, 0.5 * ind)
    assert target == pytest.approx(yaw - math.copysign(ind * T, yaw), abs=1e-15)  # theta_k+1 = theta_k - sign(theta_k) omega_indiff T


def test_ywf_at_home_stays_home_instead_of_hunting_about_it():
    assert sg.ywf_step(P, 0.0, 0.0, 0.0) == 0.0


# --- ROMA ---------------------------------------------------------------------------------------------


def test_the_damped_onset_is_a_semi_implicit_euler_step_of_its_spring_and_settles_on_minus_f_over_l_w2():
    l, wn, zt = P.head_offset_m, P.onset_washout_radps, P.onset_washout_damping
    state = sg.OnsetState(0.01, 0.02, -0.03, 0.04)
    new, (e_p, e_r), _ = sg.onset_step(P, state, (1.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    de_p = 0.02 + T * (-1.0 / l - 2 * zt * wn * 0.02 - wn * wn * 0.01)
    de_r = 0.04 + T * (2.0 / l - 2 * zt * wn * 0.04 - wn * wn * -0.03)
    assert (new.pitch_rate_radps, new.roll_rate_radps) == pytest.approx((de_p, de_r), abs=1e-15)
    assert (e_p, e_r) == pytest.approx((0.01 + T * de_p, -0.03 + T * de_r), abs=1e-15)
    _, (c_p, c_r), _ = sg.onset_step(P, state, (1.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.2, -0.1))
    assert (c_p, c_r) == pytest.approx((0.2 + e_p, -0.1 + e_r), abs=1e-15)  # c = b + e
    for _ in range(3000):
        state, (e_p, e_r), _ = sg.onset_step(P, state, (1.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert e_p == pytest.approx(-1.0 / (l * wn * wn), rel=1e-6)  # pitch nose down: the tangential cue is f_x = -l alpha
    assert e_r == pytest.approx(2.0 / (l * wn * wn), rel=1e-6)


def test_roma_weight_settles_on_kp_f_exp_minus_ke_theta_and_is_largest_at_home():
    state = sg.OnsetState()
    angles = (0.0, 0.1, -0.2)
    for _ in range(2000):
        state, _, (w_pitch, w_roll) = sg.onset_step(P, state, (1.5, -0.5), angles, (0.0, 0.0, 0.0))
    kp, ke = P.onset_gain_kp, P.onset_decay_ke
    assert w_pitch == pytest.approx(kp * 1.5 * math.exp(-ke * 0.1), rel=1e-6)
    assert w_roll == pytest.approx(kp * 0.5 * math.exp(-ke * 0.2), rel=1e-6)
    _, _, (w_home, _) = sg.onset_step(P, state, (1.5, -0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert w_home > w_pitch


def test_roma_weight_rises_smoothly_instead_of_jumping_with_the_onset():
    state, _, (w_first, _) = sg.onset_step(P, sg.OnsetState(), (2.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert 0.0 < w_first < 0.01 * P.onset_gain_kp * 2.0  # one tick of a critically damped rise


def test_roma_weight_holds_the_onset_envelope_and_lets_it_decay_over_the_envelope_time():
    state, _, _ = sg.onset_step(P, sg.OnsetState(), (2.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n = int(round(P.onset_envelope_s / T))
    for _ in range(n):
        state, _, _ = sg.onset_step(P, state, (0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert state.envelope_x_mps2 == pytest.approx(2.0 * math.exp(-1.0), rel=1e-9)


def test_the_paper_onset_is_eqs_14_and_20_with_the_instantaneous_weight():
    (c_p, c_r), (w_p, w_r) = sg.paper_onset(P, (0.0, 0.1, -0.05), (0.0, 0.09, -0.04), (1.0, -2.0))
    l = P.head_offset_m
    assert c_p == pytest.approx(2 * 0.1 - 0.09 - T * T / l * 1.0, abs=1e-15)
    assert c_r == pytest.approx(2 * -0.05 + 0.04 + T * T / l * -2.0, abs=1e-15)
    assert w_p == pytest.approx(P.onset_gain_kp * 1.0 * math.exp(-P.onset_decay_ke * 0.1))
    assert w_r == pytest.approx(P.onset_gain_kp * 2.0 * math.exp(-P.onset_decay_ke * 0.05))


def test_kkt_step_blends_b_and_c_by_the_weight_and_clips_to_one_rate_step():
    angles = (0.0, 0.0, 0.0)
    (yaw, pitch, roll), cases = sg.kkt_step(P, angles, (0.0001, 0.0002, 0.0003), (0.0005, 0.0006), (1.0, 3.0))
    assert (yaw, pitch, roll) == pytest.approx((0.0001, (0.0002 + 0.0005) / 2, (0.0003 + 3 * 0.0006) / 4), abs=1e-15)
    assert cases == (1, 1, 1)
    (_, pitch, _), cases = sg.kkt_step(P, angles, (0.0, 1.0, 0.0), (1.0, 0.0), (0.0, 0.0))
    assert pitch == pytest.approx(P.pitch_rate_bound_radps * T) and cases[1] == 3


# --- AWF, eqs. (55)-(58) ----------------------------------------------------------------------------


def test_awf_leaves_targets_alone_inside_the_software_bounds():
    targets = (0.3, 0.2, -0.2)
    assert sg.awf(P, (0.1, 0.1, -0.1), targets) == (targets, (False, False, False))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_awf_steps_yaw_beyond_its_software_bound_home_at_the_indifference_rate_eq_55(sign):
    yaw = sign * 0.95 * P.yaw_bound_rad
    (tgt_yaw, _, _), active = sg.awf(P, (yaw, 0.0, 0.0), (sign * P.yaw_bound_rad, 0.0, 0.0))
    assert tgt_yaw == pytest.approx(yaw - sign * P.yaw_indifference_radps * T, abs=1e-15)
    assert active == (True, False, False)


def test_awf_sets_yaw_home_within_epsilon_or_across_home_eq_56():
    near = CueingParams(yaw_bound_rad=D(1), software_bound_fraction=0.5, awf_epsilon_rad=D(1))
    (tgt_yaw, _, _), _ = sg.awf(near, (D(0.6), 0.0, 0.0), (D(1), 0.0, 0.0))
    assert tgt_yaw == 0.0  # |theta_k+1| <= epsilon
    across = CueingParams(yaw_bound_rad=D(1), software_bound_fraction=0.5, awf_epsilon_rad=0.0, yaw_indifference_radps=D(20), dt_s=0.1)
    (tgt_yaw, _, _), _ = sg.awf(across, (D(0.6), 0.0, 0.0), (D(1), 0.0, 0.0))
    assert tgt_yaw == 0.0  # theta_k theta_k+1 < 0


@pytest.mark.parametrize("axis, bound", [(1, P.pitch_bound_rad), (2, P.roll_bound_rad)])
def test_awf_holds_pitch_and_roll_beyond_their_software_bounds_but_lets_them_return_eqs_57_58(axis, bound):
    angles = [0.0, 0.0, 0.0]
    angles[axis] = -0.95 * bound
    outward = [0.0, 0.0, 0.0]
    outward[axis] = -bound
    targets, active = sg.awf(P, tuple(angles), tuple(outward))
    assert targets[axis] == angles[axis] and active[axis]  # theta_k+1 = theta_k
    inward = [0.0, 0.0, 0.0]
    inward[axis] = -0.5 * bound
    targets, active = sg.awf(P, tuple(angles), tuple(inward))
    assert targets[axis] == -0.5 * bound and not active[axis]


# --- the stale fade and the limits ----------------------------------------------------------------------


def test_the_fade_brings_a_tilted_yawed_cab_home_at_the_indifference_rates_without_overshoot():
    angles, rates = (0.3, 0.2, -0.1), (0.0, 0.0, 0.0)
    tilt = sg.tilt_from_cab(angles, rates)
    yaws, pitches = [], []
    for _ in range(30000):
        tilt, targets = sg.fade_step(P, tilt, angles, rates)
        new, rates, _, _ = sg.limits_step(P, angles, rates, targets, (False, False, False))
        angles = new
        yaws.append(angles[0])
        pitches.append(angles[1])
    assert angles == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert min(yaws) >= -1e-12 and min(pitches) >= -1e-12  # no overshoot through home
    assert np.abs(np.diff(yaws)).max() / T <= P.yaw_indifference_radps * (1 + 1e-9)
    assert np.abs(np.diff(pitches)).max() / T <= P.tilt_rate_limit_radps * (1 + 1e-9)


def test_the_limits_name_the_awf_when_it_alone_shaped_an_axis():
    angles, rates = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    new, new_rates, accels, limits = sg.limits_step(P, angles, rates, (0.0, 0.0, 1.0), (True, True, False))
    assert limits == ("awf", "awf", "accel")
    assert new[2] == pytest.approx(P.roll_accel_bound_radps2 * T * T) and accels[2] == pytest.approx(P.roll_accel_bound_radps2)
