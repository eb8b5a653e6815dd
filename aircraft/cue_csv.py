"""The cue CSV as a source: input samples of ``polarstar cue`` (and of ``polarstar replay``).

Columns: ``t p q r fx fy fz`` (s, rad/s, m/s^2; body FRD, specific force at the pilot), optional
``phi theta psi`` (roll, pitch, yaw in rad; the samples carry them as ``(yaw, pitch, roll)``).
Header names are matched, so the columns may come in any order and others may be present.

The per-tick output CSV (``app.cuecsv``'s: what ``fly -o``, ``replay -o`` and ``cue -o`` write) is
an input too: a file without ``p q r fx fy fz`` but with ``ref_p ref_q ref_r ref_fx ref_fy ref_fz``
(the reference the run cued) is read from ``t`` and those, so a recorded run can be cued again.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from aircraft.timestamps import OUTLIERS, TimeCleaner
from cueing.types import MAX_ABS_RATE_RADPS, MAX_ABS_SPECIFIC_FORCE_MPS2, MotionSample, SampleColumns

INPUT_REQUIRED = ("t", "p", "q", "r", "fx", "fy", "fz")
INPUT_OPTIONAL = ("phi", "theta", "psi")
#: the same quantities in a per-tick output CSV (``cueing.columns``: the reference a run cued)
OUTPUT_AS_INPUT = ("t", "ref_p", "ref_q", "ref_r", "ref_fx", "ref_fy", "ref_fz")


class CueCsvError(ValueError):
    """The file cannot be read as a cue CSV (missing, empty, not CSV, missing a column)."""


def input_columns(names: list[str]) -> tuple[tuple[str, ...] | None, tuple[str, ...]]:
    """``(columns, optional)``: the header names holding ``t p q r fx fy fz`` (an input CSV's own,
    else a cue output's :data:`OUTPUT_AS_INPUT`; None: neither) and the attitude's (``phi theta
    psi``, of an input CSV only; empty when absent)."""
    if all(c in names for c in INPUT_REQUIRED):
        return INPUT_REQUIRED, INPUT_OPTIONAL if all(c in names for c in INPUT_OPTIONAL) else ()
    if all(c in names for c in OUTPUT_AS_INPUT):
        return OUTPUT_AS_INPUT, ()
    return None, ()


class _Counts:
    rows_read: int
    rejected: int
    reasons: dict[str, int]

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def summary(self) -> str:
        if not self.rejected:
            return f"{self.rows_read} rows read, none rejected"
        why = ", ".join(f"{n} {r}" for r, n in sorted(self.reasons.items()))
        return f"{self.rows_read} rows read, {self.rejected} rejected ({why})"


@dataclass
class CueCsvInput(_Counts):
    samples: list[MotionSample]
    rows_read: int = 0
    rejected: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class CueCsvStream(_Counts):
    """The samples of a cue CSV, read lazily (bounded memory whatever the file's length).

    The header is checked when the stream is opened (a file that is not a cue CSV raises
    :class:`CueCsvError` there); iterating yields the good rows' samples, counting the rejects
    (``rows_read``, ``rejected``, ``reasons``, :meth:`summary`) as it goes. A file without one
    usable row raises :class:`CueCsvError` at its end. Iterate once; :meth:`close` (or the
    end of the file) closes it. ``bytes_read`` / ``size_bytes``: how far it got, for a progress bar."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        self.path = path
        self.rows_read = 0
        self.rejected = 0
        self.reasons = {}
        self.samples_yielded = 0
        self.last_t_s = math.nan  # the time of the last sample yielded
        if not path.exists():
            raise CueCsvError(f"{path}: no such file")
        if path.is_dir():
            raise CueCsvError(f"{path}: is a directory, not a CSV file")
        try:
            fh = path.open("r", newline="", encoding="utf-8-sig")  # -sig: a byte-order mark is skipped
            self.size_bytes = os.fstat(fh.fileno()).st_size
        except OSError as exc:
            raise CueCsvError(f"{path}: cannot open ({exc.strerror})") from None
        self._fh = fh
        try:
            self._reader = csv.reader(fh)
            try:
                header = next(self._reader, None)
            except (UnicodeDecodeError, csv.Error):
                raise CueCsvError(f"{path}: not a CSV text file") from None
            if header is None or not any(h.strip() for h in header):
                raise CueCsvError(f"{path}: empty file (no header row)")
            names = [h.strip() for h in header]
            columns, optional = input_columns(names)
            if columns is None:
                missing = [c for c in INPUT_REQUIRED if c not in names]
                raise CueCsvError(f"{path}: missing column(s) {', '.join(missing)} (need {' '.join(INPUT_REQUIRED)}, "
                                  f"or a cue output's {' '.join(OUTPUT_AS_INPUT)})")
        except BaseException:
            fh.close()
            raise
        self.columns = columns  # the header names read, in INPUT_REQUIRED's order
        self._idx = [names.index(c) for c in columns]
        self._opt = [names.index(c) for c in optional] if optional else None
        self._usecols = self._idx + (list(reversed(self._opt)) if self._opt else [])  # t p q r fx fy fz [psi theta phi]

    @property
    def bytes_read(self) -> int:
        try:
            return self._fh.buffer.tell()
        except (OSError, ValueError):
            return self.size_bytes

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> "CueCsvStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[MotionSample]:
        for block in self.blocks():
            for i in range(block.n):
                yield block.sample(i)

    def blocks(self) -> Iterator[SampleColumns]:
        """The good rows' samples as blocks of columns (:class:`~cueing.types.SampleColumns`), in
        file order, the same samples iterating gives. The file is read in blocks of lines; a
        block of plain numeric rows is parsed by numpy at once (:data:`BLOCK_BYTES`) and its time
        column cleaned at once where the time line is settled (:meth:`TimeCleaner.push_run`); a
        block numpy does not parse, and each odd row (not finite, too large, a time off the line),
        takes the row-by-row path, so every rejection is counted as it would be row by row."""
        # the time column through the one trustworthy-clock stage (aircraft.timestamps): a far-off
        # stamp (t = 1e9 among rows 10 ms apart, a first row at t = 10 before rows from 0.02 s) is a
        # rejected row, not the run's new length; duplicates and times going back are rejected. It
        # holds back at most a few rows (a young time line, a candidate one) until they are final.
        cleaner = TimeCleaner()
        counted: dict[str, int] = {}
        lines = _Lines(self._fh)
        reader = csv.reader(lines)
        with self._fh:
            try:
                while True:
                    block = self._fh.readlines(BLOCK_BYTES)
                    if not block:
                        break
                    out = _Out(self._opt is not None)
                    values = self._parsed(block)
                    if values is None:  # not plain numbers: the csv module, row by row
                        lines.queue.extend(block)
                        for row in reader:
                            self._row(row, cleaner, out)
                            if not lines.queue:
                                break
                    else:
                        self._clean(values, cleaner, out)
                    yield from self._final(out, cleaner, counted)
                out = _Out(self._opt is not None)
                out.pairs(cleaner.finish())
                yield from self._final(out, cleaner, counted)
            except (UnicodeDecodeError, csv.Error) as exc:
                raise CueCsvError(f"{self.path}: not a CSV text file ({exc})") from None
        if not self.samples_yielded:
            raise CueCsvError(f"{self.path}: no usable rows ({self.summary()})")

    def _final(self, out: "_Out", cleaner: TimeCleaner, counted: dict[str, int]) -> Iterator[SampleColumns]:
        """The rejections the cleaner made final counted, and the samples released (if any) as a block."""
        for reason, n in cleaner.reasons.items():
            k = n - counted.get(reason, 0)
            if k:
                why = "bad time" if reason in OUTLIERS else "time not advancing"
                self.rejected += k
                self.reasons[why] = self.reasons.get(why, 0) + k
            counted[reason] = n
        block = out.block()
        if block is not None:
            self.samples_yielded += block.n
            self.last_t_s = float(block.rows[-1, 0])
            yield block

    def _parsed(self, block: list[str]) -> np.ndarray | None:
        """A block of lines parsed by numpy: an (n, 7 or 10) array of its rows' columns (t p q r
        fx fy fz [psi theta phi]), or None when it is not plain numbers in every row (quotes, text,
        missing fields: the csv module reads it row by row)."""
        rows = [line for line in block if not line.isspace()] if any(map(str.isspace, block)) else block  # blank lines are skipped, not rows
        if not rows:
            return np.zeros((0, len(self._usecols)))
        text = "".join(rows)
        if '"' in text:
            return None
        values = _numbers_as_json(text, self._usecols)
        if values is None:
            try:
                values = np.loadtxt(rows, delimiter=",", usecols=self._usecols, comments=None, dtype=float, ndmin=2, encoding=None)
            except ValueError:
                return None
        return values if values.shape == (len(rows), len(self._usecols)) else None

    def _clean(self, values: np.ndarray, cleaner: TimeCleaner, out: "_Out") -> None:
        """A parsed block's rows through the checks and the time cleaner: runs of good rows on a
        settled time line at once, the others row by row."""
        self.rows_read += values.shape[0]
        t = values[:, 0]
        rows = values[:, _ROW_ORDER]  # t fx fy fz p q r
        att = values[:, 7:10] if values.shape[1] > 7 else None
        with np.errstate(invalid="ignore"):
            good = np.isfinite(t) & (np.abs(rows[:, 1:4]) <= MAX_ABS_SPECIFIC_FORCE_MPS2).all(axis=1) & (np.abs(rows[:, 4:7]) <= MAX_ABS_RATE_RADPS).all(axis=1)
            if att is not None:
                good &= np.isfinite(att).all(axis=1)
        bad_at = np.flatnonzero(~good).tolist() + [len(t)]
        i, b, span = 0, 0, 64
        while i < len(t):
            while bad_at[b] < i:
                b += 1
            if bad_at[b] > i:  # a good row: a run of them at once, if the time line takes them
                e = min(bad_at[b], i + span)
                out_t = cleaner.push_run(t[i:e])
                m = len(out_t)
                if m:
                    out.rows(rows[i:i + m], out_t, None if att is None else att[i:i + m])
                    span = span * 2 if m == e - i else 64  # a longer run next time, while they are whole
                    i += m
                    continue
                span = 64
            self._checked(rows[i].tolist(), None if att is None else tuple(att[i].tolist()), cleaner, out)
            i += 1

    def _row(self, row: list[str], cleaner: TimeCleaner, out: "_Out") -> None:
        """One row read by the csv module."""
        if not row or all(not c.strip() for c in row):
            return
        self.rows_read += 1
        try:
            vals = [float(row[i]) for i in self._idx]
            att = tuple(float(row[i]) for i in reversed(self._opt)) if self._opt else None  # psi, theta, phi: yaw, pitch, roll
        except (ValueError, IndexError):
            self.reject("not numbers")
            return
        t, p, q, r, fx, fy, fz = vals
        self._checked([t, fx, fy, fz, p, q, r], att, cleaner, out)

    def _checked(self, vals: list[float], att, cleaner: TimeCleaner, out: "_Out") -> None:
        """One row's numbers (t fx fy fz p q r, the attitude or None): checked, then to the time cleaner."""
        t, fx, fy, fz, p, q, r = vals
        if not math.isfinite(t):
            self.reject("bad time")
            return
        try:
            MotionSample(t, (fx, fy, fz), (p, q, r), attitude_rad=att)
        except ValueError as exc:
            self.reject("NaN/Inf" if ("finite" in str(exc)) else "absurd magnitude")
            return
        out.pairs(cleaner.push((vals, att), t))


_JSON: dict = {}
#: an integer minus zero (JSON's is the integer 0, numpy's and float()'s -0.0), or an exponent -0
#: (no look-behind for the "e": the search would take 50 times as long)
_INTEGER_MINUS_ZERO = re.compile(r"-0(?![.\deE])")


def _numbers_as_json(text: str, usecols: list[int]) -> np.ndarray | None:
    """The columns ``usecols`` of the lines ``text`` (no blank line among them) read by msgspec as
    one JSON array of rows, twice as fast as numpy's loadtxt; None unless every line is numbers
    in JSON's syntax (a narrower one than loadtxt's: no ``+1``, ``.5``, ``nan`` or ``1e999``)
    and every row as long. Where it reads them, loadtxt reads the same doubles (both round
    correctly), but for an integer ``-0``, which is left to loadtxt (with an exponent ``e-0``)."""
    if "[" in text or "]" in text or _INTEGER_MINUS_ZERO.search(text):
        return None
    decode = _JSON.get("decode")
    if decode is None:
        try:
            import msgspec
        except ImportError:
            return None
        decode = _JSON["decode"] = msgspec.json.Decoder(list[list[float]]).decode
        _JSON["errors"] = (msgspec.DecodeError, msgspec.ValidationError)
    try:
        rows = decode("[[" + text.rstrip().replace("\n", "],[") + "]]")
        values = np.array(rows, dtype=float)  # ValueError: rows of unequal lengths
    except (ValueError, *_JSON["errors"]):
        return None
    return values[:, usecols] if values.ndim == 2 and values.shape[1] > max(usecols) else None


#: a block of lines read at once (about 15 000 rows of seven full-precision numbers)
BLOCK_BYTES = 1 << 20
#: the parsed columns (t p q r fx fy fz ...) in a sample row's order (t fx fy fz p q r)
_ROW_ORDER = [0, 4, 5, 6, 1, 2, 3]


class _Lines:
    """The lines the csv module reads: those queued (a block that was not plain numbers), then
    the file's own (a quoted field may go on past the block)."""

    def __init__(self, fh) -> None:
        self.queue: deque[str] = deque()
        self._fh = fh

    def __iter__(self) -> "_Lines":
        return self

    def __next__(self) -> str:
        if self.queue:
            return self.queue.popleft()
        line = self._fh.readline()
        if not line:
            raise StopIteration
        return line


class _Out:
    """The samples a block released, in order: runs of rows (arrays) and single rows, then one
    :class:`~cueing.types.SampleColumns`."""

    def __init__(self, attitude: bool) -> None:
        self._parts: list[tuple[np.ndarray, np.ndarray | None]] = []
        self._singles: list[list[float]] = []
        self._single_att: list = []
        self._attitude = attitude

    def _flush(self) -> None:
        if self._singles:
            self._parts.append((np.array(self._singles, dtype=float).reshape(-1, 7), np.array(self._single_att, dtype=float).reshape(-1, 3) if self._attitude else None))
            self._singles, self._single_att = [], []

    def rows(self, rows: np.ndarray, t: np.ndarray, att: np.ndarray | None) -> None:
        self._flush()
        rows = rows.copy()
        rows[:, 0] = t
        self._parts.append((rows, None if att is None else att.copy()))

    def pairs(self, pairs) -> None:
        for (vals, att), t in pairs:
            self._singles.append([t, *vals[1:]])
            self._single_att.append(att)

    def block(self) -> SampleColumns | None:
        self._flush()
        if not self._parts:
            return None
        rows = np.concatenate([r for r, _ in self._parts]) if len(self._parts) > 1 else self._parts[0][0]
        att = (np.concatenate([a for _, a in self._parts]) if len(self._parts) > 1 else self._parts[0][1]) if self._attitude else None
        return SampleColumns(rows, att)


def read_cue_csv(path: str | Path) -> CueCsvInput:
    """Read input samples into memory (:class:`CueCsvStream` streams them). Bad rows (non-numbers,
    NaN/Inf, absurd magnitudes, time not advancing) are rejected and counted; a file that is not a
    cue CSV raises :class:`CueCsvError`."""
    stream = CueCsvStream(path)
    samples = list(stream)
    return CueCsvInput(samples=samples, rows_read=stream.rows_read, rejected=stream.rejected, reasons=dict(stream.reasons))
