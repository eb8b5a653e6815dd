"""Value types shared by every stage: source samples in, per-tick frames out.

SI units, body FRD axes (x forward, y right, z down). Angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from kinematics import G_MPS2

Vec3 = tuple[float, float, float]

#: Magnitudes beyond these are not aircraft motion but garbage (rejected, counted).
MAX_ABS_SPECIFIC_FORCE_MPS2 = 30.0 * G_MPS2  # 30 g
MAX_ABS_RATE_RADPS = 50.0  # ~2900 deg/s


def _vec3(name: str, v, limit: float | None) -> Vec3:
    if type(v) is tuple and len(v) == 3:  # three floats within the limit (a source's usual sample): as they are
        x, y, z = v
        if type(x) is float and type(y) is float and type(z) is float and x - x == 0.0 and y - y == 0.0 and z - z == 0.0:  # finite
            if limit is None or (-limit <= x <= limit and -limit <= y <= limit and -limit <= z <= limit):
                return v
    try:
        x, y, z = (float(c) for c in v)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be three numbers, got {v!r}") from exc
    for c in (x, y, z):
        if not math.isfinite(c):
            raise ValueError(f"{name} must be finite, got {(x, y, z)!r}")
        if limit is not None and abs(c) > limit:
            raise ValueError(f"{name} component {c!r} exceeds {limit:g} in magnitude")
    return (x, y, z)


@dataclass(frozen=True, slots=True)
class MotionSample:
    """One sample of aircraft motion from a source, stamped with the source's own clock.

    - ``t_s``: source time (sim time, autopilot boot time or log time), seconds; never arrival time.
    - ``specific_force_body_mps2``: specific force at the pilot, body FRD (level flight ~ (0, 0, -9.81)).
    - ``omega_body_radps``: body rates (p, q, r), FRD.
    - ``attitude_rad``: optional aircraft attitude ``(yaw psi, pitch theta, roll phi)``, rad (for the
      view): the same order as the cab's ``(yaw, pitch, roll)``, ``R_ned_body = Rz(psi) Ry(theta) Rx(phi)``.
      Every source converts to it once (a log's or a message's roll, pitch, yaw fields).
    - ``position_ned_m`` / ``velocity_ned_mps``: optional, for the view (trail of the path).

    Construction validates (finite, sane magnitudes) and raises ``ValueError`` naming the field:
    sources catch it and count the rejection.
    """

    t_s: float
    specific_force_body_mps2: Vec3
    omega_body_radps: Vec3
    attitude_rad: Vec3 | None = None
    position_ned_m: Vec3 | None = None
    velocity_ned_mps: Vec3 | None = None

    def __post_init__(self) -> None:
        t = float(self.t_s)
        if not math.isfinite(t):
            raise ValueError(f"t_s must be finite, got {self.t_s!r}")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(
            self, "specific_force_body_mps2", _vec3("specific_force_body_mps2", self.specific_force_body_mps2, MAX_ABS_SPECIFIC_FORCE_MPS2)
        )
        object.__setattr__(self, "omega_body_radps", _vec3("omega_body_radps", self.omega_body_radps, MAX_ABS_RATE_RADPS))
        for name in ("attitude_rad", "position_ned_m", "velocity_ned_mps"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _vec3(name, v, None))


@dataclass(frozen=True, slots=True)
class CueFrame:
    """Everything one 10 ms tick produced. Angles (yaw, pitch, roll) are XYZ fixed angles (as the aircraft's).

    - ``t_s``: tick time (s) on the loop's grid.
    - ``ref_specific_force_mps2`` / ``ref_omega_radps``: the aircraft cues after resampling.
    - ``cab_rad`` / ``cab_rate_radps`` / ``cab_accel_radps2``: the cab pose the motors realise and its
      derivatives (what the head cues, the motors and the views show).
    - ``motors_rad`` / ``motor_speed_radps``: continuous motor angles (what a drive follows).
    - ``cab_specific_force_mps2`` / ``cab_omega_radps``: what the pilot feels at the head (physics).
    - ``kkt_case``: active KKT case per axis (yaw, pitch, roll): 1 interior, 2 angle bound, 3 rate bound
      (classical: the case its clipping would be).
    - ``limit_active``: per axis, which platform limit shaped the command: "" (none), "angle",
      "rate", "accel", "brake" (stoppability), "awf".
    - ``stale``: the source gave no sample for longer than the stale timeout; the cab is fading home.
    - ``rejected_samples``: running count of samples the pipeline rejected (time going backwards...).
    - ``aircraft``: the latest source sample (for the view), or None before the first.
    - ``motor_attitude_error_rad``: the rotation angle between the realised pose ``cab_rad`` and the
      commanded one ``cab_cmd_rad`` (non-zero only while a motor is held to its limits).
    - ``cab_cmd_rad`` / ``cab_cmd_rate_radps`` / ``cab_cmd_accel_radps2``: the pose the cueing
      commanded (the platform limiter's output, within its angle, rate and acceleration bounds) and
      its derivatives; not given (None): the command was realised exactly, so they are the cab's.
    """

    t_s: float
    ref_specific_force_mps2: Vec3
    ref_omega_radps: Vec3
    cab_rad: Vec3
    cab_rate_radps: Vec3
    cab_accel_radps2: Vec3
    motors_rad: Vec3
    motor_speed_radps: Vec3
    cab_specific_force_mps2: Vec3
    cab_omega_radps: Vec3
    kkt_case: tuple[int, int, int]
    limit_active: tuple[str, str, str]
    stale: bool
    rejected_samples: int
    aircraft: MotionSample | None = None
    #: angle (rad) between the pose the motors realise (``cab_rad``) and the commanded one
    motor_attitude_error_rad: float = 0.0
    #: the resampler's playout delay (s): how long reading waits behind the least-delayed arrival for a bursty link;
    #: a live run with a latency budget adds the budget (the cab is that much later: app.runtime.LiveRuntime)
    playout_delay_s: float = 0.0
    cab_cmd_rad: Vec3 | None = None
    cab_cmd_rate_radps: Vec3 | None = None
    cab_cmd_accel_radps2: Vec3 | None = None

    def __post_init__(self) -> None:
        if self.cab_cmd_rad is None:  # realised as commanded
            object.__setattr__(self, "cab_cmd_rad", self.cab_rad)
        if self.cab_cmd_rate_radps is None:
            object.__setattr__(self, "cab_cmd_rate_radps", self.cab_rate_radps)
        if self.cab_cmd_accel_radps2 is None:
            object.__setattr__(self, "cab_cmd_accel_radps2", self.cab_accel_radps2)


class SampleColumns(NamedTuple):
    """A block of source samples as columns (what a columnar reader hands an offline run):
    ``rows`` (n, 7): ``t_s``, the specific force x y z and the body rates p q r (the fields of
    :class:`cueing.resample.MotionRow`), already valid (finite, within the magnitudes); ``attitude_rad``
    (n, 3, yaw pitch roll) or None; ``samples``: the :class:`MotionSample` objects when they exist,
    else :meth:`sample` makes one when asked."""

    rows: np.ndarray
    attitude_rad: np.ndarray | None = None
    samples: Sequence[MotionSample] | None = None

    @classmethod
    def of_samples(cls, samples: Sequence[MotionSample]) -> "SampleColumns":
        """The columns of a list of samples (which it keeps)."""
        rows = np.array([(s.t_s, *s.specific_force_body_mps2, *s.omega_body_radps) for s in samples], dtype=float).reshape(len(samples), 7)
        return cls(rows, None, samples)

    @property
    def n(self) -> int:
        """How many samples."""
        return self.rows.shape[0]

    def sample(self, i: int) -> MotionSample:
        """The ``i``-th sample as a :class:`MotionSample`."""
        if self.samples is not None:
            return self.samples[i]
        t, fx, fy, fz, p, q, r = self.rows[i].tolist()
        att = None if self.attitude_rad is None else tuple(self.attitude_rad[i].tolist())
        return MotionSample(t, (fx, fy, fz), (p, q, r), attitude_rad=att)
