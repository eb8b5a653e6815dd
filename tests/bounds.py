"""Shared assertion: a run of frames keeps the platform's angle, rate and acceleration bounds."""

import numpy as np


def assert_within_bounds(params, frames, *, rate_from_angles: bool = True) -> None:
    """Every frame inside ``params``' angle, rate and acceleration bounds; motors and cues finite;
    and (``rate_from_angles``) the reported rate is what the angle history does."""
    B = np.array(params.angle_bounds_rad)
    V = np.array(params.rate_bounds_radps)
    A = np.array(params.accel_bounds_radps2)
    ang = np.array([f.cab_rad for f in frames])
    rate = np.array([f.cab_rate_radps for f in frames])
    acc = np.array([f.cab_accel_radps2 for f in frames])
    assert np.all(np.abs(ang) <= B + 1e-12), "angle bound broken"
    assert np.all(np.abs(rate) <= V + 1e-9), "rate bound broken"
    assert np.all(np.abs(acc) <= A * (1 + 1e-9)), "acceleration bound broken"
    if rate_from_angles and len(frames) > 1:
        np.testing.assert_allclose(np.diff(ang, axis=0) / params.dt_s, rate[1:], atol=1e-9)
    assert np.all(np.isfinite(np.array([f.motors_rad for f in frames])))
    assert np.all(np.isfinite(np.array([f.cab_specific_force_mps2 + f.cab_omega_radps for f in frames])))
