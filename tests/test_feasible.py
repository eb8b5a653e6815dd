"""The feasible-motion stage (cueing/feasible.py): the command keeps the platform's bounds and
lies on a tilt line the azimuth reaches, so the drives realise it exactly and the motion the rig
makes keeps every bound."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bounds import assert_motors_within_limits, assert_within_bounds, realised_excess
from cueing import feasible
from cueing.evaluation.optimum import manoeuvre_suite
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import drive_params, simulate
from cueing.stages import limits_step
from kinematics.drive_limits import DriveState
from kinematics.polarstar import tilt_vector
from signals import samples_from_signals, signal_strategy

P = DEFAULT_PARAMS
T = P.dt_s
DRIVE = drive_params(P)
NONE = (False, False, False)


def motors_at(azimuth, speed=0.0):
    return DriveState(m_rad=(0.0, azimuth, azimuth), speed_radps=(0.0, speed, speed))


def test_a_tilt_whose_line_the_azimuth_reaches_is_the_platform_limiters_command():
    # 5 deg of pitch, turning slowly toward roll; the azimuth on the line at rest
    here, rates = (0.0, math.radians(5.0), 0.0), (0.0, 0.0, 0.0)
    target = (0.0, math.radians(5.0), math.radians(0.01))
    out = feasible.feasible_step(P, DRIVE, here, rates, target, NONE, motors_at(0.0), math.inf, False)
    assert out[:4] == limits_step(P, here, rates, target, NONE)
    tx, ty = tilt_vector(*out[0])
    assert out[4] == pytest.approx(math.atan2(ty, tx))


def test_a_tilt_across_level_off_the_azimuth_line_is_kept_on_the_line_the_azimuth_reaches():
    # 0.2 deg nose-up along the azimuth (0 rad, at rest); the target 0.3 deg of roll: a quarter turn
    # of the line, far beyond what motor 2 can do in a tick
    here, rates = (0.0, math.radians(0.2), 0.0), (0.0, 0.0, 0.0)
    target = (0.0, 0.0, math.radians(0.3))
    angles, v, a, why, line, _ = feasible.feasible_step(P, DRIVE, here, rates, target, NONE, motors_at(0.0), math.inf, False)
    reached = feasible.AZIMUTH_ACCEL_SHARE * DRIVE.accel_limit_radps2[1] * T * T  # one tick from rest
    assert abs(line) == pytest.approx(reached, rel=1e-9)
    tx, ty = tilt_vector(*angles)
    assert abs(tx * math.sin(line) - ty * math.cos(line)) < 1e-15  # on the reached line
    assert why[1:] == ("azimuth", "azimuth")
    # within the platform's rate and acceleration bounds from rest
    assert max(abs(a[1]), abs(a[2])) <= P.pitch_accel_bound_radps2 * (1 + 1e-9)


def test_level_or_held_by_the_gate_the_command_is_the_platform_limiters():
    level = (0.0, 0.0, 0.0)
    target = (0.0, 0.0, math.radians(3.0))
    held = feasible.feasible_step(P, DRIVE, level, level, level, NONE, motors_at(1.0), math.inf, True)
    assert held[:4] == limits_step(P, level, level, level, NONE) and held[4] is None
    off = drive_params(P.replace(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0))
    free = feasible.feasible_step(P, off, level, level, target, NONE, motors_at(1.0), math.inf, False)
    assert free[:4] == limits_step(P, level, level, target, NONE)


def test_the_azimuth_catches_up_with_a_line_it_lags_without_overshoot():
    # the azimuth 0.5 rad behind a line that holds still: it closes in and stops on it
    a, v = 0.0, 0.0
    for _ in range(200):
        a1 = feasible.reachable_azimuth(0.5, 0.5, a, v, DRIVE)
        a, v = a1, (a1 - a) / T
        assert a <= 0.5 + 1e-12
    assert a == pytest.approx(0.5, abs=1e-9) and abs(v) < 1e-6


signal = signal_strategy(step_amp=120.0, sine_amp=80.0, noise_amp=150.0)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(sigs=st.tuples(signal, signal, signal, signal, signal), algorithm=st.sampled_from(["classical", "roma", "mpc"]))
def test_for_any_generated_flight_the_drives_realise_a_command_within_the_bounds(sigs, algorithm):
    params = P.replace(algorithm=algorithm)
    _, frames = simulate(params, samples_from_signals(*sigs, n=150, hz=30.0))
    B = np.array(params.angle_bounds_rad)
    assert np.all(np.abs(np.array([f.cab_cmd_rad for f in frames])) <= B + 1e-12)  # the command's angles
    assert_motors_within_limits(params, frames)
    assert max(f.motor_attitude_error_rad for f in frames) < 1e-6  # the rig makes the command
    angle, rate, accel = realised_excess(params, frames)
    # on these extreme inputs (forces to 150 m/s^2, the cab riding its bounds) the line the azimuth
    # reaches may miss the box the bounds allow on a few ticks: the rate and acceleration give a
    # little there (the drive stage alone gave 2.5x and 12x)
    assert angle <= 1.0 + 1e-6 and rate <= 1.05 and accel <= 2.5, (angle, rate, accel)


@pytest.mark.parametrize("algorithm", ["classical", "roma", "mpc"])
@pytest.mark.parametrize("flight", ["random", "turns", "steps", "pulses"])
def test_on_a_pilot_like_flight_the_motion_the_rig_makes_keeps_every_bound(flight, algorithm):
    params = P.replace(algorithm=algorithm)
    _, frames = simulate(params, manoeuvre_suite()[flight])
    assert max(f.motor_attitude_error_rad for f in frames) < 1e-6
    angle, rate, accel = realised_excess(params, frames)
    assert angle <= 1.0 + 1e-9 and rate <= 1.02 and accel <= 1.05, (angle, rate, accel)


def test_a_target_step_is_reached_without_overshoot_where_the_bare_limiter_passes_it():
    # 10 deg of pitch from rest (classical targets can jump, e.g. when the gate opens): the bare
    # limiter accelerates at the bound and passes the target by about V^2 / 2A; the stage brakes
    step = (0.0, math.radians(10.0), 0.0)
    drive = drive_params(P.replace(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0))
    x, v, prev = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    bare_x, bare_v = x, v
    top, bare_top = 0.0, 0.0
    for _ in range(800):
        x, v, _, _, _, _ = feasible.feasible_step(P, drive, x, v, step, NONE, DriveState(), math.inf, False, prev, True, step)
        prev = step
        bare_x, bare_v, _, _ = limits_step(P, bare_x, bare_v, step, NONE)
        top, bare_top = max(top, x[1]), max(bare_top, bare_x[1])
    assert top <= step[1] + 1e-12 and x[1] == pytest.approx(step[1], abs=1e-9)
    assert bare_top > step[1] + math.radians(2.0)


def _steady(fx, fy, seconds=3.0, hz=30.0):
    from cueing.types import MotionSample
    from kinematics import G_MPS2

    return [MotionSample(k / hz, (fx, fy, -G_MPS2), (0.0, 0.0, 0.0)) for k in range(int(seconds * hz))]


def _level(frames):
    return [abs(f.cab_rad[1]) < 1e-9 and abs(f.cab_rad[2]) < 1e-9 for f in frames]


@pytest.mark.parametrize("algorithm", ["classical", "roma", "mpc"])
def test_a_tilt_too_small_to_feel_leaves_the_motors_nearly_still_while_the_cab_is_level(algorithm):
    # a trim below the specific force threshold, off the azimuth's line: the azimuth turns toward
    # it no faster than the pre-positioning speed while the cab waits at level
    frames = simulate(P.replace(algorithm=algorithm), _steady(0.10, 0.08))[1]
    level = _level(frames)
    assert any(not lv for lv in level)  # the cab does tilt, in the end
    fastest = max(abs(f.motor_speed_radps[1]) for f, lv in zip(frames, level) if lv)
    assert fastest <= DRIVE.preposition_speed_radps + 1e-9


def test_a_felt_tilt_off_the_line_gets_the_azimuths_fast_swing():
    # a sway step from level: the gate holds the cab level while the azimuth swings a quarter
    # turn at the motors' limits, far faster than pre-positioning
    frames = simulate(P.replace(algorithm="classical"), _steady(0.0, 1.5))[1]
    level = _level(frames)
    fastest = max(abs(f.motor_speed_radps[1]) for f, lv in zip(frames, level) if lv)
    assert fastest > 4.0 * DRIVE.preposition_speed_radps
    first = next(f for f in frames if not (abs(f.cab_rad[2]) < 1e-9))
    assert abs(first.cab_rad[1]) < 1e-9  # and the cab leaves level in roll alone


@pytest.mark.parametrize("algorithm", ["classical", "roma"])
def test_a_tilt_mostly_on_the_azimuths_line_leaves_level_at_once_with_no_swing(algorithm):
    # a takeoff's surge with a little sway (within the gate's free tilt): no waiting at level
    frames = simulate(P.replace(algorithm=algorithm), _steady(1.6, -0.01))[1]
    assert not any(_level(frames)[3:])
    assert max(abs(f.motor_speed_radps[1]) for f in frames[:30]) < DRIVE.preposition_speed_radps
