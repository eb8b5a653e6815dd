"""The cue CSV of DESIGN.md: input samples of ``polarstar cue`` and the per-tick output of every run.

Input columns: ``t p q r fx fy fz`` (s, rad/s, m/s^2; body FRD, specific force at the pilot),
optional ``phi theta psi`` (rad). Output columns (one row per 10 ms tick) are :data:`OUTPUT_COLUMNS`.
Floats are written with ``repr``, so they read back exactly.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable

from cueing.types import CueFrame, MotionSample

INPUT_REQUIRED = ("t", "p", "q", "r", "fx", "fy", "fz")
INPUT_OPTIONAL = ("phi", "theta", "psi")

OUTPUT_COLUMNS = (
    "t",
    "yaw", "pitch", "roll",
    "m1", "m2", "m3",
    "ref_fx", "ref_fy", "ref_fz", "ref_p", "ref_q", "ref_r",
    "cab_fx", "cab_fy", "cab_fz", "cab_p", "cab_q", "cab_r",
    "case_yaw", "case_pitch", "case_roll",
    # more columns may follow (DESIGN.md)
    "yaw_rate", "pitch_rate", "roll_rate",
    "yaw_accel", "pitch_accel", "roll_accel",
    "m1_speed", "m2_speed", "m3_speed",
    "limit_yaw", "limit_pitch", "limit_roll",
    "stale", "rejected", "motor_error",
)  # fmt: skip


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
                    att = tuple(float(row[i]) for i in opt) if opt else None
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
    from aircraft.timestamps import OUTLIERS, clean_times

    clean = clean_times([s.t_s for s in out.samples])
    for reason, n in clean.reasons.items():
        for _ in range(n):
            out.reject("bad time" if reason in OUTLIERS else "time not advancing")
    out.samples = [s if s.t_s == t else replace(s, t_s=t) for s, k, t in zip(out.samples, clean.keep, clean.t_out_s) if k]


def _numeric(f: CueFrame) -> tuple:
    return (
        f.t_s,
        *f.cab_rad,
        *f.motors_rad,
        *f.ref_specific_force_mps2,
        *f.ref_omega_radps,
        *f.cab_specific_force_mps2,
        *f.cab_omega_radps,
        *f.kkt_case,
        *f.cab_rate_radps,
        *f.cab_accel_radps2,
        *f.motor_speed_radps,
    )


def row_values(f: CueFrame) -> tuple:
    """The values of one output row (numbers, then the limit names, flags and counters)."""
    return (*_numeric(f), *f.limit_active, int(f.stale), f.rejected_samples, f.motor_attitude_error_rad)


def format_values(v: tuple) -> str:
    """One CSV line of :func:`row_values` (floats by ``repr``: they read back exactly)."""
    n = _N_NUMERIC
    return f"{','.join(map(repr, v[:n]))},{v[n]},{v[n + 1]},{v[n + 2]},{v[n + 3]},{v[n + 4]},{v[n + 5]!r}\n"


def format_row(f: CueFrame) -> str:
    """One CSV line of a frame."""
    return format_values(row_values(f))


_N_NUMERIC = OUTPUT_COLUMNS.index("limit_yaw")  # the numbers before the limit names


class FrameCsvWriter:
    """Streams frames to a cue CSV (header first). Use as a context manager."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._fh = self.path.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._fh.write(",".join(OUTPUT_COLUMNS) + "\n")
        self.rows = 0

    def write(self, f: CueFrame) -> None:
        self._fh.write(format_row(f))
        self.rows += 1

    def write_many(self, frames: Iterable[CueFrame]) -> None:
        fh = self._fh
        n = 0
        for f in frames:
            fh.write(format_row(f))
            n += 1
        self.rows += n

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "FrameCsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_output_csv(path: str | Path) -> dict[str, "list"]:
    """Read an output cue CSV back as columns (floats; limit_* columns as strings)."""
    import numpy as np

    with Path(path).open("r", newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        cols: dict[str, list] = {h: [] for h in header}
        for row in reader:
            for h, v in zip(header, row):
                cols[h].append(v)
    out: dict = {}
    for h, v in cols.items():
        if h.startswith("limit_"):
            out[h] = v
        else:
            out[h] = np.array([float(x) for x in v])
    return out


class ParallelFrameCsvWriter:
    """A :class:`FrameCsvWriter` whose text formatting (``repr`` of ~30 floats a row, half the cost
    of an offline run) happens in a second process, on the second core. Rows go over a pipe in
    batches, as plain tuples; the file is byte for byte what :class:`FrameCsvWriter` writes.
    Falls back to writing in-process where ``fork`` is not available."""

    BATCH = 2048

    def __init__(self, path: str | Path):
        import multiprocessing as mp

        self.path = Path(path)
        self.rows = 0
        self._batch: list[tuple] = []
        try:
            ctx = mp.get_context("fork")
        except ValueError:
            ctx = None
        if ctx is None:
            self._inline: FrameCsvWriter | None = FrameCsvWriter(path)
            return
        self._inline = None
        try:
            self.path.open("w").close()  # fail here, in the caller, on an unwritable path
        except OSError as exc:
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_writer_main, args=(str(self.path), child), daemon=True)
        self._proc.start()
        child.close()

    def write(self, f: CueFrame) -> None:
        if self._inline is not None:
            self._inline.write(f)
            self.rows += 1
            return
        self._batch.append(row_values(f))
        self.rows += 1
        if len(self._batch) >= self.BATCH:
            self._conn.send(self._batch)
            self._batch = []

    def close(self) -> None:
        if self._inline is not None:
            self._inline.close()
            return
        if self._conn.closed:
            return
        if self._batch:
            self._conn.send(self._batch)
            self._batch = []
        self._conn.send(None)
        error = self._conn.recv()  # the writer says when the file is complete
        self._conn.close()
        self._proc.join(timeout=30)
        if error:
            raise CueCsvError(f"{self.path}: cannot write ({error})")

    def __enter__(self) -> "ParallelFrameCsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _writer_main(path: str, conn) -> None:
    error = ""
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(OUTPUT_COLUMNS) + "\n")
            while True:
                batch = conn.recv()
                if batch is None:
                    break
                fh.write("".join(map(format_values, batch)))
    except OSError as exc:
        error = exc.strerror or str(exc)
        while True:  # drain, so the sender never blocks on a full pipe
            try:
                if conn.recv() is None:
                    break
            except EOFError:
                break
    conn.send(error)
    conn.close()
