"""What the pilot actually feels: specific force and angular rate at the head, from cab motion.

The cab rotates about a fixed pivot; the head sits at ``r_head = (0, 0, -head_offset_m)`` in cab
axes (FRD, z down, so "above the pivot" is negative z). For a cab attitude history
``R_world_cab(t)``:

- specific force at the head, cab axes: ``f = R^T (d2/dt2 (R r_head) - g_world)`` with
  ``g_world = (0, 0, +9.80665)`` (world NED, z down);
- cab body rates ``omega`` from ``R^T dR/dt = [omega]x``.

Written in body terms this is ``f = alpha x r + omega x (omega x r) - R^T g_world``: a gravity
(tilt) term, a tangential term (``f_x = -l alpha_y``, ``f_y = +l alpha_x``) and a centripetal term.

Two evaluators, which agree to O(dt^2) on smooth motion (tested):

- :func:`head_cues_from_history`: model-free, from sampled attitudes by finite differences of
  the rotation matrices (what an observer of the cab would measure);
- :func:`head_cues`: exact for a pose known with its XYZ-angle rates and accelerations
  (what the platform limiter commands each tick), scalars, cheap enough for the 10 ms loop.
"""

from __future__ import annotations

import math

import numpy as np

from .constants import G_MPS2
from .polarstar import rotation_xyz


def body_rates(yaw, pitch, roll, yaw_rate, pitch_rate, roll_rate):
    """Cab body rates ``(p, q, r)`` (rad/s, cab FRD axes) from XYZ-angle rates (rad/s)."""
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    p = roll_rate - yaw_rate * sp
    q = pitch_rate * cr + yaw_rate * sr * cp
    r = -pitch_rate * sr + yaw_rate * cr * cp
    return p, q, r


def head_cues(
    angles_rad: tuple[float, float, float],
    rates_radps: tuple[float, float, float],
    accels_radps2: tuple[float, float, float],
    head_offset_m: float,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Specific force at the head and body rates, both in cab axes, for one pose (scalars).

    ``angles_rad = (yaw, pitch, roll)`` with their first and second time derivatives.
    Returns ``((fx, fy, fz) m/s^2, (p, q, r) rad/s)``.
    """
    yaw, pitch, roll = angles_rad
    dyaw, dpitch, droll = rates_radps
    ddyaw, ddpitch, ddroll = accels_radps2
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    p = droll - dyaw * sp
    q = dpitch * cr + dyaw * sr * cp
    r = -dpitch * sr + dyaw * cr * cp
    # time derivatives of the body rates (r' is not needed: the head lies on the z axis, so
    # alpha x r_head has no alpha_z term)
    dp = ddroll - ddyaw * sp - dyaw * dpitch * cp
    dq = ddpitch * cr - dpitch * droll * sr + ddyaw * sr * cp + dyaw * droll * cr * cp - dyaw * dpitch * sr * sp
    l = head_offset_m
    # r_head = (0, 0, -l): alpha x r = (-l dq, l dp, 0); omega x (omega x r) = omega (omega.r) - r |omega|^2
    w_dot_r = -l * r
    w2 = p * p + q * q + r * r
    ax = -l * dq + p * w_dot_r
    ay = l * dp + q * w_dot_r
    az = r * w_dot_r + l * w2
    # - R^T g_world = -g * (third row of R)
    fx = ax + G_MPS2 * sp
    fy = ay - G_MPS2 * cp * sr
    fz = az - G_MPS2 * cp * cr
    return (fx, fy, fz), (p, q, r)


def _vee(S):
    return np.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]], axis=-1) / 2.0


def head_cues_from_history(yaw, pitch, roll, dt_s: float, head_offset_m: float):
    """Specific force at the head (cab axes) and cab body rates for a sampled attitude history.

    ``yaw, pitch, roll``: 1-D arrays (rad) of XYZ fixed angles at ``dt_s`` spacing (>= 4 samples).
    Returns ``(f, omega)``, arrays of shape ``(n, 3)``. Central differences inside, second-order
    one-sided differences at both ends.
    """
    yaw, pitch, roll = (np.asarray(v, dtype=float) for v in (yaw, pitch, roll))
    n = yaw.size
    if n < 4:
        raise ValueError(f"need at least 4 attitudes, got {n}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    R = rotation_xyz(yaw, pitch, roll)
    pos = R @ np.array([0.0, 0.0, -head_offset_m])  # head position in world, (n, 3)
    acc = np.empty_like(pos)
    acc[1:-1] = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) / dt_s**2
    acc[0] = (2.0 * pos[0] - 5.0 * pos[1] + 4.0 * pos[2] - pos[3]) / dt_s**2
    acc[-1] = (2.0 * pos[-1] - 5.0 * pos[-2] + 4.0 * pos[-3] - pos[-4]) / dt_s**2
    g_world = np.array([0.0, 0.0, G_MPS2])
    f = np.einsum("nji,nj->ni", R, acc - g_world)
    dR = np.empty_like(R)
    dR[1:-1] = (R[2:] - R[:-2]) / (2.0 * dt_s)
    dR[0] = (-3.0 * R[0] + 4.0 * R[1] - R[2]) / (2.0 * dt_s)
    dR[-1] = (3.0 * R[-1] - 4.0 * R[-2] + R[-3]) / (2.0 * dt_s)
    omega = _vee(np.swapaxes(R, -1, -2) @ dR)
    return f, omega
