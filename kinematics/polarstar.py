"""Inverse and forward kinematics of the polar-star mechanism (paper, Appendix A).

Cab attitude is given as XYZ fixed angles ``(yaw, pitch, roll)`` in radians, i.e.
``R_world_cab = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (A.1). The mechanism realises it as Z-Y-Z
Euler angles ``(alpha', beta', gamma')``:

- ``alpha'``: azimuth of the tilt (the direction the cab's z axis leans to),
- ``beta'``:  the tilt itself (angle between the cab z axis and the vertical; the cone limit),
- ``gamma'``: the spin about the tilted axis,

and the motors follow (A.8): ``m1 = alpha' + gamma'``, ``m2 = alpha'``, ``m3 = alpha' + beta'``.

Home (cab level) is the singularity ``beta' = 0``: ``alpha'`` is undefined there and
``(alpha', beta', gamma')`` and ``(alpha' + pi, -beta', gamma' + pi)`` are the same attitude.
:func:`inverse` returns the paper's branch (``beta' >= 0``, A.2-A.7 with A.4 corrected to
``atan2(r32, -r31)``); :func:`continuous_inverse_step` picks, tick by tick, the branch whose
azimuth is nearest the previous one (modulo pi) and the 2*pi wraps nearest the previous motor
angles, which is what a real drive must follow.

The functions above the per-tick core take floats or numpy arrays (broadcasting). The per-tick
core (:func:`cab_matrix`, :func:`motor_matrix`, :func:`xyz_of_matrix`, :func:`tilt_vector`,
:func:`closest_azimuth_rate`, :func:`nearest_motors`, ...) takes floats and tuples only: the drive
stage (:mod:`kinematics.drive_limits`) and the cueing's azimuth gate and MPC call it, and the
batch evaluation compiles it with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi

#: Below this tilt (``sin beta'``, rad) the paper's branch treats the azimuth alpha' as undefined
#: (A.5-A.7) and sets it to 0.
SINGULAR_TILT_RAD = 1e-12

#: At or below this tilt (``sin beta'``, rad) the continuous inverse holds the azimuth (motor 2)
#: where it is and the drive stage does not steer it: it has nothing to point at (the attitude
#: then realised is off by at most this tilt).
AZIMUTH_HOLD_TILT_RAD = 1e-9


def _scalar_or_array(x):
    x = np.asarray(x, dtype=float)
    return x[()] if x.ndim == 0 else x


def rotation_xyz(yaw, pitch, roll):
    """``R_world_cab`` of XYZ fixed angles (A.1), shape ``(..., 3, 3)``."""
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (yaw, pitch, roll)))
    ca, sa = np.cos(yaw), np.sin(yaw)
    cb, sb = np.cos(pitch), np.sin(pitch)
    cg, sg = np.cos(roll), np.sin(roll)
    R = np.empty(yaw.shape + (3, 3))
    R[..., 0, 0] = ca * cb
    R[..., 0, 1] = ca * sb * sg - sa * cg
    R[..., 0, 2] = ca * sb * cg + sa * sg
    R[..., 1, 0] = sa * cb
    R[..., 1, 1] = sa * sb * sg + ca * cg
    R[..., 1, 2] = sa * sb * cg - ca * sg
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sg
    R[..., 2, 2] = cb * cg
    return R


def rotation_zyz(alpha, beta, gamma):
    """``R_world_cab`` of Z-Y-Z Euler angles (A.1, right-hand matrix), shape ``(..., 3, 3)``."""
    alpha, beta, gamma = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, beta, gamma)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb = np.cos(beta), np.sin(beta)
    cg, sg = np.cos(gamma), np.sin(gamma)
    R = np.empty(alpha.shape + (3, 3))
    R[..., 0, 0] = ca * cb * cg - sa * sg
    R[..., 0, 1] = -ca * cb * sg - sa * cg
    R[..., 0, 2] = ca * sb
    R[..., 1, 0] = sa * cb * cg + ca * sg
    R[..., 1, 1] = -sa * cb * sg + ca * cg
    R[..., 1, 2] = sa * sb
    R[..., 2, 0] = -sb * cg
    R[..., 2, 1] = sb * sg
    R[..., 2, 2] = cb
    return R


def xyz_from_matrix(R):
    """XYZ fixed angles ``(yaw, pitch, roll)`` of a rotation matrix (pitch in [-pi/2, pi/2])."""
    R = np.asarray(R, dtype=float)
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 0, 0], R[..., 1, 0]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return _scalar_or_array(yaw), _scalar_or_array(pitch), _scalar_or_array(roll)


def zyz_from_matrix(R):
    """Z-Y-Z angles ``(alpha', beta', gamma')`` with ``beta' >= 0`` (A.2-A.7, A.4 corrected)."""
    R = np.asarray(R, dtype=float)
    r31, r32, r33 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    s = np.hypot(r31, r32)
    beta = np.arctan2(s, r33)  # (A.2), in [0, pi]
    singular = s <= SINGULAR_TILT_RAD
    alpha = np.where(singular, 0.0, np.arctan2(R[..., 1, 2], R[..., 0, 2]))  # (A.3) / (A.6)
    gamma = np.where(
        singular,
        np.arctan2(-R[..., 0, 1], R[..., 0, 0]),  # (A.7)
        np.arctan2(r32, -r31),  # (A.4), sign corrected (Craig)
    )
    beta = np.where(singular, 0.0, beta)  # (A.5)
    return _scalar_or_array(alpha), _scalar_or_array(beta), _scalar_or_array(gamma)


def motors_from_zyz(alpha, beta, gamma):
    """(A.8): ``m1 = alpha' + gamma'``, ``m2 = alpha'``, ``m3 = alpha' + beta'``."""
    alpha, beta, gamma = (np.asarray(v, dtype=float) for v in (alpha, beta, gamma))
    return _scalar_or_array(alpha + gamma), _scalar_or_array(alpha + 0.0), _scalar_or_array(alpha + beta)


def zyz_from_motors(m1, m2, m3):
    """(A.9): ``alpha' = m2``, ``beta' = m3 - m2``, ``gamma' = m1 - m2``."""
    m1, m2, m3 = (np.asarray(v, dtype=float) for v in (m1, m2, m3))
    return _scalar_or_array(m2 + 0.0), _scalar_or_array(m3 - m2), _scalar_or_array(m1 - m2)


def inverse(yaw, pitch, roll):
    """Motor angles ``(m1, m2, m3)`` (rad) for a cab attitude in XYZ fixed angles (rad).

    The paper's branch: ``beta' >= 0``, principal values of atan2 (no continuity with any
    previous pose; a drive should use :func:`continuous_inverse_step`).
    """
    return motors_from_zyz(*zyz_from_matrix(rotation_xyz(yaw, pitch, roll)))


def forward(m1, m2, m3):
    """Cab attitude ``(yaw, pitch, roll)`` (rad, XYZ fixed angles) of motor angles (A.9, A.1)."""
    return xyz_from_matrix(rotation_zyz(*zyz_from_motors(m1, m2, m3)))


def tilt(yaw, pitch, roll):
    """The tilt ``beta' >= 0`` of a pose (rad): the cone angle the mechanism actually limits.

    ``cos(beta') = r33 = cos(pitch) cos(roll)``, independent of yaw.
    """
    pitch, roll = np.asarray(pitch, dtype=float), np.asarray(roll, dtype=float)
    c = np.clip(np.cos(pitch) * np.cos(roll), -1.0, 1.0)
    return _scalar_or_array(np.arccos(c) + 0.0 * np.asarray(yaw, dtype=float))


# --------------------------------------------------------------------------------------------
# The per-tick core: scalars and tuples only (a matrix is a tuple of three rows), so that the
# drive stage that calls it compiles with numba (cueing.evaluation.batch)
# --------------------------------------------------------------------------------------------

Matrix = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
Vec3 = tuple[float, float, float]


def nearest_angle(angle: float, ref: float, period: float = TWO_PI) -> float:
    """``angle + period * n`` nearest to ``ref``."""
    return angle + period * round((ref - angle) / period)


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into ``[-pi, pi]``."""
    return angle - TWO_PI * round(angle / TWO_PI)


def cab_matrix(yaw: float, pitch: float, roll: float) -> Matrix:
    """``R_world_cab`` of XYZ fixed angles (A.1), scalars: :func:`rotation_xyz` of one pose."""
    ca, sa = math.cos(yaw), math.sin(yaw)
    cb, sb = math.cos(pitch), math.sin(pitch)
    cg, sg = math.cos(roll), math.sin(roll)
    return (
        (ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg),
        (sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg),
        (-sb, cb * sg, cb * cg),
    )


def motor_matrix(m: Vec3) -> Matrix:
    """``R_world_cab`` the motors ``(m1, m2, m3)`` realise (A.9, then Z-Y-Z A.1), scalars."""
    a, b, g = m[1], m[2] - m[1], m[0] - m[1]
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cg, sg = math.cos(g), math.sin(g)
    return (
        (ca * cb * cg - sa * sg, -ca * cb * sg - sa * cg, ca * sb),
        (sa * cb * cg + ca * sg, -sa * cb * sg + ca * cg, sa * sb),
        (-sb * cg, sb * sg, cb),
    )


def xyz_of_matrix(R: Matrix) -> Vec3:
    """XYZ fixed angles ``(yaw, pitch, roll)`` of ``R`` (scalars: :func:`xyz_from_matrix`)."""
    yaw = math.atan2(R[1][0], R[0][0])
    pitch = math.atan2(-R[2][0], math.hypot(R[0][0], R[1][0]))
    roll = math.atan2(R[2][1], R[2][2])
    return (yaw, pitch, roll)


def angle_between(A: Matrix, B: Matrix) -> float:
    """Rotation angle of ``A^T B`` (rad), accurate for small angles: ``2 asin(|A - B|_F / sqrt 8)``."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            d = A[i][j] - B[i][j]
            s += d * d
    return 2.0 * math.asin(min(1.0, math.sqrt(s / 8.0)))


def tilt_vector(yaw: float, pitch: float, roll: float) -> tuple[float, float]:
    """The cab's tilt in the world, ``t = (r13, r23)`` of ``R_world_cab`` (XYZ angles): the
    horizontal part of the cab's z axis, ``|t| = sin beta'``, pointing along the azimuth
    ``alpha'`` (modulo pi: the mirrored branch points the other way)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    sp = math.sin(pitch)
    sr, cr = math.sin(roll), math.cos(roll)
    return cy * sp * cr + sy * sr, sy * sp * cr - cy * sr


def closest_azimuth_rate(t, tdot, horizon_s: float) -> tuple[float, float]:
    """The azimuth rate a tilt ``t`` moving at ``tdot`` asks for at its closest approach to level
    within ``horizon_s`` (extrapolated with that velocity): ``|t x tdot| / d^2``, returned as the
    pair ``(|t x tdot|, d^2)`` (``d`` may be 0); ``(0, 0)`` for a tilt not turning, and for one
    within ``AZIMUTH_HOLD_TILT_RAD`` of level (the inverse holds the azimuth there: a rounding
    residue of 1e-19 rad points nowhere, as level itself does not)."""
    tx, ty = t
    dx, dy = tdot
    dd = dx * dx + dy * dy
    if dd > 0.0 and tx * tx + ty * ty > AZIMUTH_HOLD_TILT_RAD * AZIMUTH_HOLD_TILT_RAD:
        cross = abs(tx * dy - ty * dx)
        if cross > 0.0:
            s = -(tx * dx + ty * dy) / dd
            s = 0.0 if s < 0.0 else (horizon_s if s > horizon_s else s)
            cx, cy = tx + dx * s, ty + dy * s
            return cross, cx * cx + cy * cy
    return 0.0, 0.0


def nearest_motors(R: Matrix, prev_m: Vec3) -> tuple[Vec3, int, bool]:
    """The continuous inverse of ``R`` next to the motors ``prev_m``: ``(motors, branch, singular)``.

    The one branch rule: the azimuth ``alpha'`` (motor 2) modulo pi nearest motor 2, an odd
    multiple of pi away being the mirrored branch (``beta' < 0``, ``branch`` -1); tilt and spin
    follow from it, each unwrapped by 2 pi nearest the previous motors. At the singularity (a tilt
    ``sin beta'`` at most ``AZIMUTH_HOLD_TILT_RAD``, ``singular`` True) the azimuth holds and motor 1
    takes the whole ``alpha' + gamma'``."""
    p1, p2, p3 = prev_m
    r31, r32, r33 = R[2]
    s = math.hypot(r31, r32)
    if s <= AZIMUTH_HOLD_TILT_RAD:
        return (nearest_angle(math.atan2(R[1][0], R[0][0]), p1), p2, p2), 1, True
    alpha = math.atan2(R[1][2], R[0][2])
    k = round((p2 - alpha) / math.pi)
    e2 = alpha + k * math.pi
    if k & 1:
        e3 = nearest_angle(e2 - math.atan2(s, r33), p3)
        e1 = nearest_angle(e2 + math.atan2(r32, -r31) + math.pi, p1)
        return (e1, e2, e3), -1, False
    e3 = nearest_angle(e2 + math.atan2(s, r33), p3)
    e1 = nearest_angle(e2 + math.atan2(r32, -r31), p1)
    return (e1, e2, e3), 1, False


# --------------------------------------------------------------------------------------------
# The continuous inverse one tick at a time (the exact inverse, no drive limits)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MotorState:
    """Last commanded motor angles (rad, continuous) and their speeds (rad/s)."""

    m_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class MotorSolution:
    """Result of one continuous-inverse step.

    ``branch`` is +1 for the paper's ``beta' >= 0`` branch, -1 for the mirrored one;
    ``singular`` is True when the tilt was at most ``AZIMUTH_HOLD_TILT_RAD`` and the azimuth was held.
    """

    state: MotorState
    branch: int
    singular: bool


def continuous_inverse_step(
    prev: MotorState, yaw: float, pitch: float, roll: float, dt_s: float
) -> MotorSolution:
    """Motor angles for the next pose, continuous with ``prev`` (scalars only).

    :func:`nearest_motors` of the pose: the Z-Y-Z branch whose azimuth (motor 2) is nearest the
    previous one modulo pi, every angle unwrapped by 2 pi nearest the previous motors (the drive
    stage's exact tick is this). At the singularity (level cab) the azimuth ``alpha'`` is held and
    only ``alpha' + gamma'`` is defined. Motor speeds are the backward difference over ``dt_s``.

    Near level, a turning tilt direction asks motor 2 (the azimuth) for a speed that grows as
    1/tilt: this is the exact inverse, unlimited; motors a real drive can follow (every motor's
    speed and acceleration limits) are :mod:`kinematics.drive_limits`.
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    p1, p2, p3 = prev.m_rad
    m, branch, singular = nearest_motors(cab_matrix(yaw, pitch, roll), prev.m_rad)
    speed = ((m[0] - p1) / dt_s, (m[1] - p2) / dt_s, (m[2] - p3) / dt_s)
    return MotorSolution(MotorState(m, speed), branch, singular)


def continuous_inverse(yaw, pitch, roll, dt_s: float, initial: MotorState | None = None):
    """Continuous motor angles and speeds for a whole pose history (1-D arrays).

    Returns ``(motors, speeds)``, each of shape ``(n, 3)``. A convenience loop over
    :func:`continuous_inverse_step`; the first pose is solved against ``initial`` (home).
    """
    yaw, pitch, roll = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (yaw, pitch, roll))
    state = initial or MotorState()
    motors = np.empty((yaw.size, 3))
    speeds = np.empty((yaw.size, 3))
    for i in range(yaw.size):
        state = continuous_inverse_step(state, float(yaw[i]), float(pitch[i]), float(roll[i]), dt_s).state
        motors[i] = state.m_rad
        speeds[i] = state.speed_radps
    return motors, speeds
