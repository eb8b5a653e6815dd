"""The cue CSV as a source: input samples of ``polarstar cue`` (and of ``polarstar replay``).

Columns: ``t p q r fx fy fz`` (s, rad/s, m/s^2; body FRD, specific force at the pilot), optional
``phi theta psi`` (roll, pitch, yaw in rad; the samples carry them as ``(yaw, pitch, roll)``).
Header names are matched, so the columns may come in any order and others may be present. The
per-tick output CSV is ``app.cuecsv``'s.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from aircraft.timestamps import OUTLIERS, clean_times
from cueing.types import MotionSample

INPUT_REQUIRED = ("t", "p", "q", "r", "fx", "fy", "fz")
INPUT_OPTIONAL = ("phi", "theta", "psi")


class CueCsvError(ValueError):
    """The file cannot be read as a cue CSV (missing, empty, not CSV, missing a column)."""


@dataclass
class CueCsvInput:
    samples: list[MotionSample]
    rows_read: int = 0
    rejected: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def summary(self) -> str:
        if not self.rejected:
            return f"{self.rows_read} rows read, none rejected"
        why = ", ".join(f"{n} {r}" for r, n in sorted(self.reasons.items()))
        return f"{self.rows_read} rows read, {self.rejected} rejected ({why})"


def read_cue_csv(path: str | Path) -> CueCsvInput:
    """Read input samples. Bad rows (non-numbers, NaN/Inf, absurd magnitudes, time not advancing)
    are rejected and counted; a file that is not a cue CSV raises :class:`CueCsvError`."""
    path = Path(path)
    if not path.exists():
        raise CueCsvError(f"{path}: no such file")
    if path.is_dir():
        raise CueCsvError(f"{path}: is a directory, not a CSV file")
    try:
        fh = path.open("r", newline="", encoding="utf-8")
    except OSError as exc:
        raise CueCsvError(f"{path}: cannot open ({exc.strerror})") from None
    with fh:
        try:
            reader = csv.reader(fh)
            header = next(reader, None)
        except (UnicodeDecodeError, csv.Error):
            raise CueCsvError(f"{path}: not a CSV text file") from None
        if header is None or not any(h.strip() for h in header):
            raise CueCsvError(f"{path}: empty file (no header row)")
        names = [h.strip() for h in header]
        missing = [c for c in INPUT_REQUIRED if c not in names]
        if missing:
            raise CueCsvError(f"{path}: missing column(s) {', '.join(missing)} (need {' '.join(INPUT_REQUIRED)})")
        idx = [names.index(c) for c in INPUT_REQUIRED]
        opt = [names.index(c) for c in INPUT_OPTIONAL] if all(c in names for c in INPUT_OPTIONAL) else None
        out = CueCsvInput(samples=[])
        try:
            for row in reader:
                if not row or all(not c.strip() for c in row):
                    continue
                out.rows_read += 1
                try:
                    vals = [float(row[i]) for i in idx]
                    att = tuple(float(row[i]) for i in reversed(opt)) if opt else None  # psi, theta, phi: yaw, pitch, roll
                except (ValueError, IndexError):
                    out.reject("not numbers")
                    continue
                t, p, q, r, fx, fy, fz = vals
                if not math.isfinite(t):
                    out.reject("bad time")
                    continue
                try:
                    s = MotionSample(t, (fx, fy, fz), (p, q, r), attitude_rad=att)
                except ValueError as exc:
                    out.reject("NaN/Inf" if ("finite" in str(exc)) else "absurd magnitude")
                    continue
                out.samples.append(s)
        except (UnicodeDecodeError, csv.Error) as exc:
            raise CueCsvError(f"{path}: not a CSV text file ({exc})") from None
    _clean_time_column(out)
    if not out.samples:
        raise CueCsvError(f"{path}: no usable rows ({out.summary()})")
    return out


def _clean_time_column(out: CueCsvInput) -> None:
    """The rows' time column through the one trustworthy-clock stage (aircraft.timestamps): a
    far-off stamp (t = 1e9 among rows 10 ms apart, a first row at t = 10 before rows from 0.02 s)
    is a rejected row, not the run's new length; duplicates and times going back are rejected."""
    clean = clean_times([s.t_s for s in out.samples])
    for reason, n in clean.reasons.items():
        for _ in range(n):
            out.reject("bad time" if reason in OUTLIERS else "time not advancing")
    out.samples = [s if s.t_s == t else replace(s, t_s=t) for s, k, t in zip(out.samples, clean.keep, clean.t_out_s) if k]
