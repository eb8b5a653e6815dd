"""The drive stage (kinematics/drive_limits.py): every motor within its speed and acceleration
limit for any commanded attitude history, and the commanded pose whenever the drives can give it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics.drive_limits import DriveParams, DriveState, initial_state, run, step, track_moving
from kinematics.polarstar import MotorState, continuous_inverse, forward

P = DriveParams()
T = P.dt_s
V = np.array(P.speed_limit_radps)
A = np.array(P.accel_limit_radps2)
D = math.radians


def _diffs(motors, m0=(0.0, 0.0, 0.0), v0=(0.0, 0.0, 0.0)):
    v = np.diff(np.vstack([m0, motors]), axis=0) / T
    a = np.diff(np.vstack([v0, v]), axis=0) / T
    return v, a


def _assert_within_limits(motors, m0=(0.0, 0.0, 0.0), v0=(0.0, 0.0, 0.0)):
    v, a = _diffs(motors, m0, v0)
    assert np.all(np.isfinite(motors))
    assert np.all(np.abs(v) <= V * (1 + 1e-9)), f"speed {np.degrees(np.max(np.abs(v), axis=0))} deg/s"
    assert np.all(np.abs(a) <= A * (1 + 1e-9)), f"accel {np.degrees(np.max(np.abs(a), axis=0))} deg/s^2"


# --- attitude histories: steps, sines, noise and level passes inside the cab's workspace ---------

_axis = st.one_of(
    st.builds(lambda a, k0: ("step", a, k0), st.floats(-1.0, 1.0), st.integers(0, 100)),
    st.builds(lambda a, w, ph: ("sine", a, w, ph), st.floats(-1.0, 1.0), st.floats(0.1, 30.0), st.floats(0, 2 * math.pi)),
    st.builds(lambda a, seed: ("walk", a, seed), st.floats(0.0, 0.05), st.integers(0, 2**16)),
)


def _render(sig, n):
    k = np.arange(n)
    if sig[0] == "step":
        return np.where(k >= sig[2], sig[1], 0.0)
    if sig[0] == "sine":
        return sig[1] * np.sin(sig[2] * k * T + sig[3])
    return np.cumsum(np.random.default_rng(sig[2]).normal(scale=sig[1], size=n))


def _attitudes(sy, sp, sr, n):
    yaw = D(120) * np.clip(_render(sy, n), -1, 1)
    pitch = D(30) * np.clip(_render(sp, n), -1, 1)
    roll = D(30) * np.clip(_render(sr, n), -1, 1)
    return yaw, pitch, roll


@settings(max_examples=40, deadline=None)
@given(_axis, _axis, _axis)
def test_no_motor_ever_exceeds_its_speed_or_acceleration_limit(sy, sp, sr):
    yaw, pitch, roll = _attitudes(sy, sp, sr, 150)
    motors, speeds, accels, att, err = run(P, yaw, pitch, roll)
    _assert_within_limits(motors)
    # the speeds and accelerations reported are the motors' own differences
    v, a = _diffs(motors)
    assert np.allclose(speeds, v, atol=1e-6) and np.allclose(accels, a, atol=1e-3)
    # and the realised attitude is the forward kinematics of the motors
    fy, fp, fr = forward(motors[:, 0], motors[:, 1], motors[:, 2])
    assert np.allclose(np.angle(np.exp(1j * (att[:, 0] - fy))), 0.0, atol=1e-9)
    assert np.allclose(att[:, 1], fp, atol=1e-9) and np.allclose(att[:, 2], fr, atol=1e-9)
    assert np.all(err >= 0.0) and np.all(err <= math.pi)


@settings(max_examples=25, deadline=None)
@given(
    st.floats(D(10), D(25)),  # starting tilt (motor 3's swing below takes up to 5 deg off it)
    st.tuples(*(st.floats(-1.0, 1.0) for _ in range(3))),  # amplitudes (of the limit-safe size)
    st.tuples(*(st.floats(0.2, 3.0) for _ in range(3))),  # angular frequencies, rad/s
    st.floats(-math.pi, math.pi),  # starting azimuth
)
def test_a_command_the_drives_can_follow_is_followed_exactly(beta0, amps, omegas, alpha0):
    # motor trajectories at a third of the limits, tilt kept between 5 and 30 deg (off the singularity:
    # nearer level the look-ahead may rightly leave the exact inverse before the azimuth must run)
    n = 300
    k = np.arange(n + 1) * T
    m = np.empty((n + 1, 3))
    m[:, 1] = alpha0
    m[:, 2] = alpha0 + beta0
    m[:, 0] = alpha0
    for i, (a, w) in enumerate(zip(amps, omegas)):
        amp = a * min(0.3 * V[i] / w, 0.3 * A[i] / w**2)
        if i == 2:  # keep beta' = m3 - m2 inside [5, 25] deg whatever motor 2 does
            amp = a * min(abs(amp), D(2.5))
        if i == 1:
            amp = a * min(abs(amp), D(60))
        m[:, i] += amp * (1.0 - np.cos(w * k))
        if i == 1:
            m[:, 2] += amp * (1.0 - np.cos(w * k))  # the tilt turns with the azimuth
    yaw, pitch, roll = forward(m[:, 0], m[:, 1], m[:, 2])
    start = DriveState(
        m_rad=tuple(m[0]), goal_rad=tuple(m[0]), tilt_cmd=None, attitude_rad=(float(yaw[0]), float(pitch[0]), float(roll[0]))
    )
    motors, _, _, att, err = run(P, yaw[1:], pitch[1:], roll[1:], state=start)
    assert np.max(err) < 1e-9
    assert np.allclose(motors, m[1:], atol=1e-9)
    _assert_within_limits(motors, m[0])


def test_home_stays_home():
    z = np.zeros(200)
    motors, speeds, _, att, err = run(P, z, z, z)
    assert np.all(motors == 0.0) and np.all(speeds == 0.0) and np.all(att == 0.0) and np.all(err == 0.0)


def test_a_tilt_in_one_plane_never_turns_the_azimuth_and_its_mirror_gives_the_mirrored_motors():
    # pitch up from rest, then through level to pitch down (the mirrored branch takes over)
    k = np.arange(400) * T
    pitch = D(20) * (1.0 - np.cos(1.5 * k)) * np.cos(0.8 * k)
    yaw = np.zeros_like(k)
    roll = np.zeros_like(k)
    assert pitch.max() > D(10) and pitch.min() < -D(10)
    m_up, _, _, _, err_up = run(P, yaw, pitch, roll)
    m_dn, _, _, _, err_dn = run(P, yaw, -pitch, roll)
    assert np.max(err_up) < 1e-9 and np.max(err_dn) < 1e-9
    assert np.all(m_up[:, 1] == 0.0) and np.all(m_dn[:, 1] == 0.0)
    assert np.allclose(m_dn[:, 2], -m_up[:, 2], atol=1e-12)
    assert np.allclose(m_dn[:, 0], m_up[:, 0], atol=1e-12)


def test_turning_the_whole_command_about_the_vertical_turns_every_motor_by_the_same_angle():
    # a diagonal onset from level, a near-level pass and a turn: the stage has no preferred heading
    k = np.arange(300) * T
    pitch = D(8) * np.sin(1.5 * k) + D(0.5)
    roll = D(6) * np.sin(2.3 * k + 0.4)
    yaw = D(10) * np.sin(0.9 * k)
    c = 1.234
    m0, _, _, _, e0 = run(P, yaw, pitch, roll)
    m1, _, _, _, e1 = run(P, yaw + c, pitch, roll, state=DriveState(m_rad=(c, c, c), attitude_rad=(c, 0.0, 0.0)))
    assert np.allclose(m1 - c, m0, atol=1e-7)
    assert np.allclose(e1, e0, atol=1e-9)


def test_passing_near_level_keeps_the_limits_with_an_error_about_the_miss():
    # pitch +5 -> -5 deg at 10 deg/s, missing level by 1 deg of roll: the exact inverse swings
    # motor 2 half a turn in a second and runs it far above the drive's speed limit
    k = np.arange(150) * T
    pitch = D(5) - D(10) * k
    roll = np.full_like(k, D(1))
    yaw = np.zeros_like(k)
    pitch = np.concatenate([np.full(20, D(5)), pitch, np.full(60, pitch[-1])])  # then held
    roll = np.concatenate([np.linspace(0.0, D(1), 20), roll, np.full(60, D(1))])
    yaw = np.concatenate([np.zeros(20), yaw, np.zeros(60)])
    start = initial_state(0.0, D(5), 0.0)  # at rest on the first pose
    exact, exact_speed = continuous_inverse(yaw, pitch, roll, T, initial=MotorState(start.m_rad))
    assert np.max(np.abs(exact_speed[:, 1])) > V[1]
    motors, _, _, _, err = run(P, yaw, pitch, roll, state=start)
    _assert_within_limits(motors, start.m_rad)
    # holding the azimuth would leave the whole 1 deg miss at closest approach; turning it within
    # the limits leaves about that at worst and much less on average
    assert np.max(err) < 1.1 * D(1)
    assert np.sqrt(np.mean(err[:170] ** 2)) < 0.4 * D(1)
    assert np.all(err[-10:] < 1e-12)  # back on the commanded pose once the tilt rests past level


def test_leaving_level_sideways_costs_little_attitude_and_ends_exact():
    # a roll onset from level as tilt coordination makes it (18 deg/s^2 up to 3 deg/s): the
    # azimuth has to turn a quarter turn (from pitch to roll) while the roll grows
    n = 200
    rate = np.minimum(np.arange(n) * T * D(18), D(3))
    roll = np.cumsum(rate) * T
    z = np.zeros(n)
    motors, _, _, _, err = run(P, z, z, roll)
    exact, exact_speed = continuous_inverse(z, z, roll, T)
    assert np.max(np.abs(exact_speed)) > V[1]
    _assert_within_limits(motors)
    assert np.max(err) < D(0.3)
    assert np.all(err[100:] < 1e-9)


def test_a_tilt_heading_for_a_near_miss_of_level_leaves_the_exact_inverse_before_it_becomes_infeasible():
    # pitch +5 -> -5 deg at 10 deg/s, 1 deg of roll: the azimuth must start turning early
    k = np.arange(120) * T
    pitch = D(5) - D(10) * k
    roll = np.full_like(k, D(1))
    yaw = np.zeros_like(k)
    start = initial_state(0.0, float(pitch[0]), float(roll[0]))
    _, exact_speed = continuous_inverse(yaw[1:], pitch[1:], roll[1:], T, initial=MotorState(start.m_rad))
    k_need = int(np.argmax(np.abs(exact_speed[:, 1]) > V[1]))
    assert k_need > 0
    st, k_leave = start, None
    for i in range(1, k.size):
        st, out = step(P, st, float(yaw[i]), float(pitch[i]), float(roll[i]))
        if not out.exact:
            k_leave = i - 1
            break
    assert k_leave is not None and k_leave < k_need


def test_a_tilt_crossing_near_level_along_a_line_keeps_the_azimuth_on_that_line():
    # pitch +5 -> -5 deg at 10 deg/s, missing level by 0.3 deg of roll: the tilt's direction
    # turns half a turn, the line it moves along does not
    k = np.arange(100) * T
    pitch = np.concatenate([np.full(20, D(5)), D(5) - D(10) * k, np.full(40, D(-5))])
    roll = np.full_like(pitch, D(0.3))
    yaw = np.zeros_like(pitch)
    start = initial_state(0.0, D(5), D(0.3))
    chase = DriveParams(line_window_s=0.0, line_ahead_s=0.0)  # the instantaneous direction
    m_line, _, _, att_line, err_line = run(P, yaw, pitch, roll, state=start)
    m_chase, _, _, att_chase, err_chase = run(chase, yaw, pitch, roll, state=start)
    _assert_within_limits(m_line, start.m_rad)
    turn_line = np.max(np.abs(m_line[:, 1] - start.m_rad[1]))
    turn_chase = np.max(np.abs(m_chase[:, 1] - start.m_rad[1]))
    assert turn_chase > D(90) and turn_line < D(15)
    # the roll the line drops is at most the miss; chasing the direction swings the tilt sideways
    assert np.max(err_line) < D(0.35) < np.max(err_chase)
    roll_rate_line = np.max(np.abs(np.diff(att_line[:, 2]))) / T
    roll_rate_chase = np.max(np.abs(np.diff(att_chase[:, 2]))) / T
    assert roll_rate_line < 0.6 * roll_rate_chase


def _tilt(yaw, pitch, roll):
    """|(r13, r23)| of XYZ angles: the sine of the tilt."""
    r13 = np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll)
    r23 = np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll)
    return np.hypot(r13, r23)


@settings(max_examples=40, deadline=None)
@given(_axis, _axis, _axis)
def test_the_exact_inverse_is_reentered_without_a_jerk_and_the_tilt_closes_without_a_jolt(sy, sp, sr):
    yaw, pitch, roll = _attitudes(sy, sp, sr, 150)
    st, exact, speeds = DriveState(), [], []
    for i in range(yaw.size):
        st, out = step(P, st, float(yaw[i]), float(pitch[i]), float(roll[i]))
        exact.append(out.exact)
        speeds.append(out.motor_speed_radps)
    exact, v = np.array(exact), np.vstack([np.zeros(3), speeds])
    dv = np.diff(v, axis=0)  # per tick
    size = _tilt(yaw, pitch, roll)
    entering = np.flatnonzero(exact[1:] & ~exact[:-1]) + 1
    # re-entering, motor 2's speed jumps by at most entry_accel_radps2 / |t| per second
    assert np.all(np.abs(dv[entering, 1]) * size[entering] <= P.entry_accel_radps2 * T * (1 + 1e-9) + 1e-15)
    # off it, the tilt m3 - m2 changes its speed by at most its share of motor 3's acceleration
    # (unless the tilt's speed is at what motor 3 has left beside the azimuth, |v3 - v2| + |v2| = V3:
    # the azimuth speeding up then takes the tilt's room)
    room = np.abs(v[2:, 2] - v[2:, 1]) + np.abs(v[2:, 1]) < V[2] * (1 - 1e-12)
    tracked = np.flatnonzero(~exact[1:] & room) + 1
    assert np.all(np.abs(dv[tracked, 2] - dv[tracked, 1]) <= P.tilt_accel_share * A[2] * T * (1 + 1e-9))


@settings(max_examples=30, deadline=None)
@given(_axis, _axis, _axis)
def test_a_mirrored_command_gives_the_mirrored_motors(sy, sp, sr):
    # mirroring left for right (yaw and roll negated) mirrors the azimuth and the spin, and keeps
    # the tilt beta' = m3 - m2: motor 3 turns with the azimuth on one, against it on the other,
    # and the drive decides on both as on one
    yaw, pitch, roll = _attitudes(sy, sp, sr, 150)
    # (a small pitch keeps a pure roll off the exact perpendicular of the azimuth at home, where
    # turning either way is a tie that the two runs may break alike)
    pitch = pitch + D(0.5)
    ma, va, _, _, err_a = run(P, yaw, pitch, roll)
    mb, vb, _, _, err_b = run(P, -yaw, pitch, -roll)
    # (up to motor 3 reaching its speed limit on one of them: the azimuth then takes motor 3's
    # room on one side only)
    at_limit = np.flatnonzero((np.abs(va[:, 2]) >= V[2] * (1 - 1e-12)) | (np.abs(vb[:, 2]) >= V[2] * (1 - 1e-12)))
    n = at_limit[0] if at_limit.size else yaw.size
    np.testing.assert_allclose(mb[:n, 0], -ma[:n, 0], atol=1e-9)
    np.testing.assert_allclose(mb[:n, 1], -ma[:n, 1], atol=1e-9)
    np.testing.assert_allclose(mb[:n, 2] - mb[:n, 1], ma[:n, 2] - ma[:n, 1], atol=1e-9)
    np.testing.assert_allclose(err_b[:n], err_a[:n], atol=1e-9)


def test_heading_for_the_tilts_own_direction_keeps_the_limits_too():
    # no line window and no look-ahead: the azimuth chases the tilt's direction (modulo pi)
    k = np.arange(300) * T
    roll = D(6) * np.sin(3.0 * k)
    pitch = D(0.4) * np.cos(1.1 * k)
    motors, _, _, _, err = run(DriveParams(line_window_s=0.0, line_ahead_s=0.0), np.zeros_like(k), pitch, roll)
    _assert_within_limits(motors)
    assert np.max(err) < D(6)


def test_an_exact_tick_passes_the_commanded_rates_through():
    start = initial_state(0.1, D(10), D(5))
    st, out = step(P, start._replace(exact=True), 0.1, D(10.01), D(5), (0.0, D(1), 0.0), (0.0, 0.0, 0.0))
    assert out.exact and out.attitude_error_rad == 0.0
    assert out.attitude_rate_radps == (0.0, D(1), 0.0)
    assert out.attitude_rad == (0.1, D(10.01), D(5))


def test_a_motor_brakes_onto_a_still_goal_without_overshoot():
    x, v, goal = 0.0, 0.0, 1.0
    xs, vs = [], []
    for _ in range(200):
        v1 = track_moving(x, v, goal, goal, V[0], A[0], T)
        assert abs(v1 - v) <= A[0] * T * (1 + 1e-12) and abs(v1) <= V[0]
        x, v = x + v1 * T, v1
        xs.append(x)
        vs.append(v)
    assert max(xs) <= goal + 1e-12
    assert xs[-1] == pytest.approx(goal, abs=1e-12) and vs[-1] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"speed_limit_radps": (1.0, 0.0, 1.0)}, "speed_limit_radps"),
        ({"accel_limit_radps2": (1.0, 1.0)}, "accel_limit_radps2"),
        ({"azimuth_share": 1.5}, "azimuth_share"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"lookahead_s": float("nan")}, "lookahead_s"),
        ({"line_window_s": -0.1}, "line_window_s"),
        ({"line_ahead_s": float("inf")}, "line_ahead_s"),
        ({"entry_accel_radps2": 0.0}, "entry_accel_radps2"),
        ({"tilt_accel_share": 1.5}, "tilt_accel_share"),
    ],
)
def test_bad_drive_parameters_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DriveParams(**kwargs)


def test_a_non_finite_attitude_is_refused():
    with pytest.raises(ValueError, match="finite"):
        step(P, DriveState(), 0.0, float("nan"), 0.0)


# --- the azimuth gate (cueing.stages.azimuth_gate) and the rig table ---------------------------


def _sway_step(seconds: float = 4.0):
    from cueing.types import MotionSample
    from kinematics import G_MPS2

    return [MotionSample(k / 30.0, (0.0, 1.5 if k / 30.0 >= 1.0 else 0.0, -G_MPS2), (0.0, 0.0, 0.0)) for k in range(int(seconds * 30))]


def test_a_sway_onset_from_level_waits_for_the_azimuth_and_gives_no_false_surge():
    from cueing.params import DEFAULT_PARAMS
    from cueing.pipeline import simulate

    params = DEFAULT_PARAMS.replace(algorithm="classical")
    _, frames = simulate(params, _sway_step())
    held = [f for f in frames if f.limit_active[1] == "azimuth"]
    assert 0.3 <= len(held) * params.dt_s <= 0.4  # the quarter turn at 360 deg/s, 3600 deg/s^2
    assert all(f.cab_cmd_rad[1:] == (0.0, 0.0) for f in held)  # the commanded cab waits at level
    m2 = np.array([f.motors_rad[1] for f in frames])
    assert abs(m2[-1]) == pytest.approx(math.pi / 2, abs=1e-9)  # then it tilts along the roll line
    assert max(abs(f.cab_rad[2]) for f in frames) > math.radians(2)
    # no tilt along the swinging line: no surge, no pitch rate at the head, ever
    assert max(abs(f.cab_specific_force_mps2[0]) for f in frames) < 1e-9
    assert max(abs(f.cab_omega_radps[1]) for f in frames) < 1e-9
    assert max(f.motor_attitude_error_rad for f in frames) < 1e-9


def test_without_the_gate_the_same_onset_is_kept_on_the_swinging_line_and_leaks_a_surge():
    from cueing.params import DEFAULT_PARAMS
    from cueing.pipeline import simulate

    _, frames = simulate(DEFAULT_PARAMS.replace(algorithm="classical", azimuth_gate_max_s=0.0), _sway_step())
    # the feasible-motion stage keeps the tilt on the line the azimuth reaches (cueing/feasible.py)
    assert any(f.limit_active[1] == "azimuth" for f in frames)
    assert max(f.motor_attitude_error_rad for f in frames) < 1e-9
    assert max(abs(f.cab_specific_force_mps2[0]) for f in frames) > 0.01


def test_a_rig_table_sets_the_hardware_and_refuses_anything_else(tmp_path):
    from cueing.params import ParamsError, load_params

    good = tmp_path / "rig.toml"
    good.write_text('algorithm = "mpc"\n[rig]\nname = "lab rig"\nhead_offset_m = 0.6\nroll_bound_deg = 20\nmotor_speed_limit_degps = 300\nmotor_accel_limit_degps2 = 2000\n')
    p = load_params(good)
    assert (p.rig_name, p.head_offset_m, p.algorithm) == ("lab rig", 0.6, "mpc")
    assert p.roll_bound_rad == pytest.approx(math.radians(20))
    assert p.motor_speed_limit_radps == pytest.approx(math.radians(300))
    assert p.motor_accel_limit_radps2 == pytest.approx(math.radians(2000))
    bad = tmp_path / "bad.toml"
    bad.write_text("[rig]\ntilt_scale = 0.5\n")
    with pytest.raises(ParamsError, match="rig.tilt_scale: not a rig parameter"):
        load_params(bad)
    twice = tmp_path / "twice.toml"
    twice.write_text("head_offset_m = 0.5\n[rig]\nhead_offset_m = 0.6\n")
    with pytest.raises(ParamsError, match="given twice"):
        load_params(twice)


def test_every_drive_parameter_is_set_from_the_rig_table_and_reaches_the_chains_drive_stage(tmp_path):
    import dataclasses

    from cueing.params import DEFAULT_PARAMS, DRIVE_FIELDS, RIG_FIELDS, load_params
    from cueing.pipeline import drive_params

    # every DriveParams field comes from the configuration: the tick, the motor limits, drive_*
    names = {f.name for f in dataclasses.fields(DriveParams)}
    assert names == {"dt_s", "speed_limit_radps", "accel_limit_radps2"} | {n.removeprefix("drive_") for n in DRIVE_FIELDS}
    assert set(DRIVE_FIELDS) <= RIG_FIELDS
    given = {
        "drive_azimuth_share": 0.5,
        "drive_lookahead_s": 0.3,
        "drive_line_window_s": 0.0,
        "drive_line_ahead_s": 0.4,
        "drive_entry_accel_degps2": 30.0,  # the degree alias of drive_entry_accel_radps2
        "drive_tilt_accel_share": 0.0,
        "drive_preposition_speed_degps": 30.0,  # a degree alias
    }
    cfg = tmp_path / "rig.toml"
    cfg.write_text("dt_s = 0.02\n[rig]\nmotor_speed_limit_degps = 300\nmotor_accel_limit_degps2 = 2000\n" + "".join(f"{k} = {v}\n" for k, v in given.items()))
    default, loaded = drive_params(DEFAULT_PARAMS), drive_params(load_params(cfg))
    for name in names:  # each one changed
        assert getattr(loaded, name) != getattr(default, name), name
    assert loaded.dt_s == 0.02
    assert loaded.speed_limit_radps == (D(300),) * 3 and loaded.accel_limit_radps2 == (D(2000),) * 3
    assert (loaded.azimuth_share, loaded.lookahead_s, loaded.line_window_s, loaded.line_ahead_s) == (0.5, 0.3, 0.0, 0.4)
    assert loaded.entry_accel_radps2 == pytest.approx(D(30.0)) and loaded.tilt_accel_share == 0.0
    assert loaded.preposition_speed_radps == pytest.approx(D(30.0))
    assert drive_params(DEFAULT_PARAMS) == DriveParams()  # the chain's defaults are the stage's


@settings(max_examples=30, deadline=None)
@given(_axis, _axis, _axis)
def test_without_limits_the_drive_stage_is_the_continuous_inverse(sy, sp, sr):
    # one branch rule: the exact tick and kinematics.polarstar.continuous_inverse_step are the
    # same function of the same pose
    yaw, pitch, roll = _attitudes(sy, sp, sr, 150)
    unlimited = DriveParams(speed_limit_radps=(math.inf,) * 3, accel_limit_radps2=(math.inf,) * 3)
    motors, _, _, _, err = run(unlimited, yaw, pitch, roll)
    exact, _ = continuous_inverse(yaw, pitch, roll, T)
    np.testing.assert_array_equal(motors, exact)


def test_a_rounding_residue_of_tilt_moves_the_drives_as_level_does():
    # a tilt closing on level off the azimuth's line, then level: once exactly, once with a
    # residue of 3e-19 rad of roll (what a sum of rounding errors leaves); the inverse holds the
    # azimuth within AZIMUTH_HOLD_TILT_RAD of level, so the two runs give the same motors
    k = np.arange(60)
    pitch = np.concatenate([D(0.5) * 0.8 ** k, np.zeros(30)])
    roll = np.concatenate([D(-0.7) * 0.8 ** k, np.zeros(30)])
    yaw = np.zeros_like(pitch)
    residue = roll.copy()
    residue[60] = -3.15e-19
    start = initial_state(0.0, float(pitch[0]), float(roll[0]))
    level = run(P, yaw, pitch, roll, state=start)
    nearly = run(P, yaw, pitch, residue, state=start)
    assert np.max(np.abs(level[0] - nearly[0])) < 1e-12 and np.max(np.abs(level[1] - nearly[1])) < 1e-9
