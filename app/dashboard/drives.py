"""The dashboard's drives flag: where the motion the rig makes departs from what the cueing
proposed, and why, in plain words for the run line."""

from __future__ import annotations

import math

#: a realised pose this far (rad) or more from the commanded one counts as the drives behind
DRIVES_BEHIND_RAD = math.radians(0.5)


def drives_text(frame) -> str:
    """The run line's flag for one frame: empty while the cab moves as proposed; **DRIVES
    BEHIND** where the motors could not follow the command (``motor_error`` of
    :data:`DRIVES_BEHIND_RAD` or more); **AZIMUTH** where the command was kept on the tilt line
    the azimuth motor reaches (``limit_pitch``/``limit_roll`` read ``azimuth``)."""
    err = getattr(frame, "motor_attitude_error_rad", 0.0)
    if err >= DRIVES_BEHIND_RAD:  # (NaN: no flag)
        return f" · **DRIVES BEHIND**: the cab is {math.degrees(err):.1f} deg from the command (motors at their limits)"
    limits = getattr(frame, "limit_active", ("", "", ""))
    if "azimuth" in limits[1:]:
        return " · **AZIMUTH**: the tilt waits for the azimuth motor's line (the cab keeps its bounds)"
    return ""
