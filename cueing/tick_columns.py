"""A tick's output (:class:`cueing.chain.TickOutput`) as a row of numbers: what the compiled loops
write per tick (:mod:`cueing.offline`, :mod:`cueing.offline_mpc`, :mod:`cueing.live`) and what
:class:`cueing.offline.Block` holds.

:data:`CHAIN_FIELDS` says which columns of the row hold which :class:`~cueing.types.CueFrame`
field, :data:`LIMIT_NAMES` which limit name each code stands for; :func:`store` writes one
tick's output into its row and its limit codes.
"""

from __future__ import annotations

import numpy as np

from .limits import LIMIT_ACCEL, LIMIT_ANGLE, LIMIT_BRAKE, LIMIT_NONE, LIMIT_RATE, LIMIT_RECOVER
from .stages import LIMIT_AWF, LIMIT_AZIMUTH

#: the limit names a tick can report, by code (the compiled loops write codes; -1: a name not here)
LIMIT_NAMES = (LIMIT_NONE, LIMIT_ANGLE, LIMIT_RATE, LIMIT_ACCEL, LIMIT_BRAKE, LIMIT_RECOVER, LIMIT_AWF, LIMIT_AZIMUTH)

#: the chain's columns per tick: (field of the frame, first column)
CHAIN_FIELDS = (
    ("cab_rad", 0), ("motors_rad", 3), ("cab_specific_force_mps2", 6), ("cab_omega_radps", 9), ("kkt_case", 12),
    ("cab_rate_radps", 15), ("cab_accel_radps2", 18), ("motor_speed_radps", 21), ("cab_cmd_rad", 24),
    ("cab_cmd_rate_radps", 27), ("cab_cmd_accel_radps2", 30), ("motor_attitude_error_rad", 33),
)
#: how many columns a tick's row has
N_CHAIN = 34


def limit_code(name) -> int:
    """The code of a limit name (-1: not one of :data:`LIMIT_NAMES`)."""
    for i in range(len(LIMIT_NAMES)):
        if LIMIT_NAMES[i] == name:
            return i
    return -1


def store(out, limits, o) -> None:
    """One tick's :class:`~cueing.chain.TickOutput` into its row of the chain's columns (``out``)
    and its limit codes (``limits``)."""
    drive, (cmd, cmd_rates, cmd_accels), (f_cab, w_cab) = o.drive, o.command, o.cues
    out[0], out[1], out[2] = drive.attitude_rad
    out[3], out[4], out[5] = drive.motors_rad
    out[6], out[7], out[8] = f_cab
    out[9], out[10], out[11] = w_cab
    out[12], out[13], out[14] = o.kkt_case
    out[15], out[16], out[17] = drive.attitude_rate_radps
    out[18], out[19], out[20] = drive.attitude_accel_radps2
    out[21], out[22], out[23] = drive.motor_speed_radps
    out[24], out[25], out[26] = cmd
    out[27], out[28], out[29] = cmd_rates
    out[30], out[31], out[32] = cmd_accels
    out[33] = drive.attitude_error_rad
    limits[0] = limit_code(o.limit_active[0])
    limits[1] = limit_code(o.limit_active[1])
    limits[2] = limit_code(o.limit_active[2])


def check_limits(limits: np.ndarray) -> None:
    """ValueError when a row's limit code is -1 (a limit name :data:`LIMIT_NAMES` does not know)."""
    if limits.size and int(limits.min()) < 0:
        raise ValueError("the chain reported a limit name cueing.tick_columns.LIMIT_NAMES does not know")
