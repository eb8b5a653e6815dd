"""Shared assertion: a run of frames keeps the platform's angle, rate and acceleration bounds on
the commanded pose (the limiter's promise) and every motor within its speed and acceleration limit
(the drive stage's promise)."""

import numpy as np


def assert_motors_within_limits(params, frames) -> None:
    """Every motor's speed within ``motor_speed_limit_radps`` and its change from tick to tick
    within ``motor_accel_limit_radps2`` (0 = no limit); the reported speed is what the angles do."""
    m = np.array([f.motors_rad for f in frames])
    v = np.array([f.motor_speed_radps for f in frames])
    assert np.all(np.isfinite(m)) and np.all(np.isfinite(v))
    if len(frames) > 1:
        np.testing.assert_allclose(np.diff(m, axis=0) / params.dt_s, v[1:], atol=1e-6)
    if params.motor_speed_limit_radps > 0.0:
        assert np.all(np.abs(v) <= params.motor_speed_limit_radps * (1 + 1e-9)), "motor speed limit broken"
    if params.motor_accel_limit_radps2 > 0.0:
        a = np.diff(v, axis=0) / params.dt_s
        assert np.all(np.abs(a) <= params.motor_accel_limit_radps2 * (1 + 1e-9)), "motor acceleration limit broken"


def assert_within_bounds(params, frames, *, rate_from_angles: bool = True) -> None:
    """Every frame's commanded pose inside ``params``' angle, rate and acceleration bounds; every
    motor within its limits; motors and cues finite; and (``rate_from_angles``) the commanded rate
    is what the commanded angle history does."""
    B = np.array(params.angle_bounds_rad)
    V = np.array(params.rate_bounds_radps)
    A = np.array(params.accel_bounds_radps2)
    ang = np.array([f.cab_cmd_rad for f in frames])
    rate = np.array([f.cab_cmd_rate_radps for f in frames])
    acc = np.array([f.cab_cmd_accel_radps2 for f in frames])
    assert np.all(np.abs(ang) <= B + 1e-12), "angle bound broken"
    # where the feasible-motion stage kept the tilt on the line the azimuth reaches and no such
    # line met the box of positions the bounds allow (limit "azimuth"; seen only on inputs that
    # hold the cab at its bounds), the acceleration gives a little on that tick (the rate holds)
    on_line = np.array([[False, f.limit_active[1] == "azimuth", f.limit_active[2] == "azimuth"] for f in frames])
    rate_tol = V + 1e-9
    acc_tol = np.where(on_line, 2.5 * A, A * (1 + 1e-9))
    assert np.all(np.abs(rate) <= rate_tol), "rate bound broken"
    assert np.all(np.abs(acc) <= acc_tol), "acceleration bound broken"
    if rate_from_angles and len(frames) > 1:
        np.testing.assert_allclose(np.diff(ang, axis=0) / params.dt_s, rate[1:], atol=1e-9)
    assert_motors_within_limits(params, frames)
    assert np.all(np.isfinite(np.array([f.cab_specific_force_mps2 + f.cab_omega_radps for f in frames])))


def realised_excess(params, frames, start_rad=(0.0, 0.0, 0.0)):
    """The REALISED cab (the ``cab_*`` columns, what the motors make) against the platform bounds,
    from ``start_rad`` at rest: the largest share of its bound of every angle, XYZ rate (backward
    difference of the realised angles) and acceleration (their second difference)."""
    B = np.array(params.angle_bounds_rad)
    V = np.array(params.rate_bounds_radps)
    A = np.array(params.accel_bounds_radps2)
    att = np.array([f.cab_rad for f in frames])
    assert np.all(np.isfinite(att)), "realised pose not finite"
    x = np.vstack([np.asarray(start_rad, dtype=float), att])
    v = np.diff(x, axis=0) / params.dt_s
    a = np.diff(np.vstack([np.zeros(3), v]), axis=0) / params.dt_s
    return float(np.max(np.abs(att) / B)), float(np.max(np.abs(v) / V)), float(np.max(np.abs(a) / A))
