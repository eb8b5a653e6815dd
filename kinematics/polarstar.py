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
``atan2(r32, -r31)``); :func:`continuous_inverse_step` picks, tick by tick, the branch and the
2*pi wrap nearest the previous motor angles, which is what a real drive must follow.

Every function takes floats or numpy arrays (broadcasting) unless it says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi

#: Below this tilt (rad) the azimuth alpha' is treated as undefined (A.5-A.7).
SINGULAR_TILT_RAD = 1e-12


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
# Continuous inverse for a real drive, one 10 ms tick at a time (pure floats: it runs per tick)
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
    ``singular`` is True when the tilt was below ``SINGULAR_TILT_RAD`` and the azimuth was held.
    """

    state: MotorState
    branch: int
    singular: bool


_SURE_COST = (math.pi / 4) ** 2  # below this summed squared move, a branch is surely the nearest


def _nearest(angle: float, ref: float) -> float:
    """``angle + 2 pi n`` nearest to ``ref``."""
    return angle + TWO_PI * round((ref - angle) / TWO_PI)


def continuous_inverse_step(
    prev: MotorState, yaw: float, pitch: float, roll: float, dt_s: float
) -> MotorSolution:
    """Motor angles for the next pose, continuous with ``prev`` (scalars only).

    Of the two Z-Y-Z branches, each unwrapped by 2*pi to lie nearest the previous motor angles,
    take the one with the smaller motor move. At the singularity (level cab) the azimuth
    ``alpha'`` (motor 2) is held at its previous value and only ``alpha' + gamma'`` is defined.
    Motor speeds are the backward difference over ``dt_s``.

    Near level, a turning tilt direction asks motor 2 (the azimuth) for a speed that grows as
    1/tilt: this is the exact inverse, unlimited; motors a real drive can follow (every motor's
    speed and acceleration limits) are :mod:`kinematics.drive_limits`.
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    r13 = cy * sp * cr + sy * sr
    r23 = sy * sp * cr - cy * sr
    r31 = -sp
    r32 = cp * sr
    r33 = cp * cr
    p1, p2, p3 = prev.m_rad
    s = math.hypot(r31, r32)
    if s <= SINGULAR_TILT_RAD:
        # R = Rz(alpha' + gamma'): hold the azimuth, keep the sum.
        r11 = cy * cp
        r21 = sy * cp
        total = math.atan2(r21, r11)
        a = p2
        m1 = _nearest(total, p1)
        m = (m1, a, a + 0.0)
        branch, singular = 1, True
    else:
        beta = math.atan2(s, r33)
        alpha = math.atan2(r23, r13)
        gamma = math.atan2(r32, -r31)
        branches = ((1, alpha, gamma), (-1, alpha + math.pi, gamma + math.pi))
        if p3 - p2 < 0.0:  # the previous pose was on the mirrored branch: try it first
            branches = branches[::-1]
        best = None
        for sign, a0, g0 in branches:
            b = sign * beta
            a = _nearest(a0, p2)
            g = _nearest(g0, p1 - a)
            cand = (a + g, a, a + b)
            d1, d2, d3 = cand[0] - p1, cand[1] - p2, cand[2] - p3
            cost = d1 * d1 + d2 * d2 + d3 * d3
            if best is None or cost < best[0]:
                best = (cost, cand, sign)
            if cost < _SURE_COST:
                # every motor moved less than pi/4: the other branch moves motor 2 by more than
                # 3 pi/4 (its azimuth is pi away), so it cannot be nearer
                break
        _, m, branch = best
        singular = False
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
