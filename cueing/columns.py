"""The per-tick record's columns: which :class:`~cueing.types.CueFrame` field fills each column.

One table (:data:`FRAME_FIELDS`) for everything that turns frames into columns: the cue CSV writer
and reader (``app.cuecsv``), the metrics (``columns_from_frames``) and the views (``row_of_frame``:
the dashboard's plot history). Column names are
those of the cue CSV; the order is the CSV's.
"""

from __future__ import annotations

from operator import attrgetter
from typing import Callable, Iterable, Sequence

import numpy as np

from .types import CueFrame

REF_F_COLUMNS = ("ref_fx", "ref_fy", "ref_fz")
REF_OMEGA_COLUMNS = ("ref_p", "ref_q", "ref_r")
CAB_F_COLUMNS = ("cab_fx", "cab_fy", "cab_fz")
CAB_OMEGA_COLUMNS = ("cab_p", "cab_q", "cab_r")
CAB_ANGLE_COLUMNS = ("yaw", "pitch", "roll")
LIMIT_COLUMNS = ("limit_yaw", "limit_pitch", "limit_roll")
#: the commanded cab pose (the limiter's output) beside the realised one (``yaw``, ``pitch``, ``roll``)
CAB_CMD_ANGLE_COLUMNS = ("cab_cmd_yaw", "cab_cmd_pitch", "cab_cmd_roll")
CAB_CMD_RATE_COLUMNS = ("cab_cmd_yaw_rate", "cab_cmd_pitch_rate", "cab_cmd_roll_rate")
CAB_CMD_ACCEL_COLUMNS = ("cab_cmd_yaw_accel", "cab_cmd_pitch_accel", "cab_cmd_roll_accel")

#: (CueFrame field, the columns it fills), in the cue CSV's order: the time, the 3-vectors, then
#: the scalars after them (``stale`` is written 0/1)
FRAME_FIELDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("t_s", ("t",)),
    ("cab_rad", CAB_ANGLE_COLUMNS),
    ("motors_rad", ("m1", "m2", "m3")),
    ("ref_specific_force_mps2", REF_F_COLUMNS),
    ("ref_omega_radps", REF_OMEGA_COLUMNS),
    ("cab_specific_force_mps2", CAB_F_COLUMNS),
    ("cab_omega_radps", CAB_OMEGA_COLUMNS),
    ("kkt_case", ("case_yaw", "case_pitch", "case_roll")),
    ("cab_rate_radps", ("yaw_rate", "pitch_rate", "roll_rate")),
    ("cab_accel_radps2", ("yaw_accel", "pitch_accel", "roll_accel")),
    ("motor_speed_radps", ("m1_speed", "m2_speed", "m3_speed")),
    ("cab_cmd_rad", CAB_CMD_ANGLE_COLUMNS),
    ("cab_cmd_rate_radps", CAB_CMD_RATE_COLUMNS),
    ("cab_cmd_accel_radps2", CAB_CMD_ACCEL_COLUMNS),
    ("limit_active", LIMIT_COLUMNS),
    ("stale", ("stale",)),
    ("rejected_samples", ("rejected",)),
    ("motor_attitude_error_rad", ("motor_error",)),
    ("playout_delay_s", ("playout_delay",)),
)

#: the cue CSV's output columns, one row per tick
OUTPUT_COLUMNS: tuple[str, ...] = tuple(c for _, cols in FRAME_FIELDS for c in cols)
#: the columns holding text (the limit names); every other column is a number
TEXT_COLUMNS: frozenset[str] = frozenset(LIMIT_COLUMNS)

_VECTOR_FIELDS = tuple(f for f, cols in FRAME_FIELDS if len(cols) == 3)
_vectors = attrgetter(*_VECTOR_FIELDS)  # frame_values spells out the scalars around them (tested against the table)

#: the columns the cue metrics use (paper eq. 2 and the workspace)
CUE_COLUMNS: tuple[str, ...] = ("t", *REF_F_COLUMNS, *REF_OMEGA_COLUMNS, *CAB_F_COLUMNS, *CAB_OMEGA_COLUMNS, *CAB_ANGLE_COLUMNS)

_FIELD_OF: dict[str, tuple[str, int | None]] = {
    c: (f, None if len(cols) == 1 else i) for f, cols in FRAME_FIELDS for i, c in enumerate(cols)
}


def frame_values(f: CueFrame) -> tuple:
    """One frame's values in :data:`OUTPUT_COLUMNS` order."""
    return sum(_vectors(f), (f.t_s,)) + (int(f.stale), f.rejected_samples, f.motor_attitude_error_rad, f.playout_delay_s)


def columns_from_frames(frames: Iterable[CueFrame], names: Sequence[str] = CUE_COLUMNS) -> dict[str, np.ndarray]:
    """Columns ``names`` (default :data:`CUE_COLUMNS`) of a sequence of frames, as float arrays
    (text columns as lists of strings)."""
    frames = list(frames)
    out: dict = {}
    arrays: dict[str, np.ndarray] = {}
    for name in names:
        field, i = _FIELD_OF[name]
        if name in TEXT_COLUMNS:
            out[name] = [getattr(fr, field)[i] for fr in frames]
            continue
        if i is None:
            out[name] = np.array([getattr(fr, field) for fr in frames], dtype=float)
            continue
        if field not in arrays:
            arrays[field] = np.array([getattr(fr, field) for fr in frames], dtype=float).reshape(len(frames), 3)
        out[name] = arrays[field][:, i]
    return out


def row_of_frame(names: Sequence[str]) -> Callable[[CueFrame], list[float]]:
    """A function giving one frame's numeric columns ``names``, in that order, as floats (``stale``
    0/1): a view's row, built once per view. ValueError for a text column or a name not in the table."""
    bad = [n for n in names if n not in _FIELD_OF or n in TEXT_COLUMNS]
    if bad:
        raise ValueError(f"not numeric cue columns: {', '.join(map(repr, bad))}")
    fields = tuple(dict.fromkeys(_FIELD_OF[n][0] for n in names))
    get = attrgetter(*fields)
    where = tuple((fields.index(_FIELD_OF[n][0]), _FIELD_OF[n][1]) for n in names)
    single = len(fields) == 1

    def row(frame: CueFrame) -> list[float]:
        values = (get(frame),) if single else get(frame)
        return [float(values[k] if i is None else values[k][i]) for k, i in where]

    return row
