"""The per-tick cue CSV every run writes (columns: ``cueing.columns.OUTPUT_COLUMNS``; docs/conventions.md).

Floats are written with ``repr``, so they read back exactly. The input cue CSV is read by
:mod:`aircraft.cue_csv`; its :class:`~aircraft.cue_csv.CueCsvError` is this module's error too.
"""

from __future__ import annotations

import csv
import mmap
import os
from pathlib import Path
from typing import Iterable, NamedTuple

import numpy as np

from aircraft.cue_csv import CueCsvError
from cueing.columns import OUTPUT_COLUMNS, TEXT_COLUMNS, frame_values
from cueing.compiled import interrupts_deferred
from cueing.types import CueFrame

#: the values of one output row (numbers, then the limit names, flags and counters)
row_values = frame_values

_N_NUMERIC = OUTPUT_COLUMNS.index("limit_yaw")  # the numbers before the limit names


def format_values(v: tuple) -> str:
    """One CSV line of :func:`row_values` (floats by ``repr``: they read back exactly)."""
    n = _N_NUMERIC
    return f"{','.join(map(repr, v[:n]))},{v[n]},{v[n + 1]},{v[n + 2]},{v[n + 3]},{v[n + 4]},{v[n + 5]!r},{v[n + 6]!r}\n"


def _awkward(v) -> bool:
    """A float whose ``repr`` msgspec writes otherwise (below 1e-4 or from 1e16 in magnitude: repr's
    exponent notation, not NaN or an infinity)."""
    return type(v) is float and (v != v or (v != 0.0 and not 1e-4 <= abs(v) < 1e16))


def _fast_encoder():
    """msgspec's JSON encoder when it writes every number of a set of awkward ones as ``repr``
    does (else None: :func:`format_rows` formats with ``repr``). Its numbers are the shortest
    digits that read back, as ``repr``'s, in the same notation for magnitudes from 1e-4 to 1e16;
    the others (:func:`_awkward`) are handed to it as their ``repr``."""
    try:
        import msgspec
    except ImportError:
        return None
    encode = msgspec.json.Encoder().encode
    probe = [0.0, -0.0, 1.0, 0.1, 1e-4, 9.99e-5, 1e-5, 1.5e-5, 1e-6, 2.5e-7, 5e-324, 1e-310, 1e15, 1e16, 1.2345678901234567e17,
             9999999999999998.0, 1.7976931348623157e308, -123.456, 1 / 3, 2.0 ** 52, 2.0 ** 53 + 2, 0.000123, 12, -7, 0, "", "rate"]
    try:
        if _encode_rows(encode, [[repr(v) if _awkward(v) else v for v in probe]]) != ",".join(map(str, probe)) + "\n":
            return None
    except Exception:  # a msgspec release that does not take these
        return None
    return encode


def _encode_rows(encode, rows: list) -> str | None:
    """``rows`` (floats in msgspec's range, ints, plain strings) as CSV lines through msgspec
    (``encode``), or None when a value was not one of those (a name with a quote or a backslash)."""
    b = encode(rows)
    if b"\\" in b or b"null" in b or b"true" in b or b"false" in b:
        return None
    return b[2:-2].replace(b"],[", b"\n").replace(b'"', b"").decode() + "\n"


_ENCODE = _fast_encoder()


def format_rows(rows: list) -> str:
    """CSV lines of many :func:`row_values` (lists or tuples), the same text as
    :func:`format_values` of each, made in one block (msgspec's number formatting, about six
    times faster than ``repr``, where it is installed and agrees)."""
    if not rows:
        return ""
    if _ENCODE is not None:
        try:
            text = _encode_rows(_ENCODE, [[repr(v) if _awkward(v) else v for v in r] for r in rows])
        except (TypeError, ValueError, OverflowError):  # a value msgspec does not take
            text = None
        if text is not None:
            return text
    return "".join(map(format_values, rows))


def format_table(values: np.ndarray, numbers: np.ndarray) -> str:
    """CSV lines of a table of :func:`row_values` (``values``: an (n, columns) object array) whose
    numbers are also in ``numbers`` (the same shape, floats; anything at the text columns): the
    text of :func:`format_rows`, with the awkward numbers found by numpy."""
    if values.shape[0] == 0:
        return ""
    if _ENCODE is not None:
        values = values.copy()
        values[:, _TEXT_AT] = _objects([_raw(v) for v in values[:, _TEXT_AT].ravel().tolist()]).reshape(-1, len(_TEXT_AT))
        text = _table_bytes(values, numbers)
        if text is not None:
            return text.decode()
    return "".join(map(format_values, values.tolist()))


def _objects(items: list) -> np.ndarray:
    """A 1-d object array of ``items`` as they are (numpy would unpack a ``msgspec.Raw``)."""
    out = np.empty(len(items), dtype=object)
    for i, v in enumerate(items):
        out[i] = v
    return out


def _raw(v):
    """A text column's value as msgspec writes it unquoted (a string's own characters)."""
    import msgspec

    return msgspec.Raw(v.encode()) if isinstance(v, str) else v


def _table_bytes(values: np.ndarray, numbers: np.ndarray) -> bytes | None:
    """:func:`format_table`'s lines as bytes, through msgspec, for a table whose text columns hold
    ``msgspec.Raw`` (written as they are, as :func:`format_values` writes them); the awkward
    numbers go in as their ``repr`` (Raw too). None when msgspec did not take a value."""
    import msgspec

    with np.errstate(invalid="ignore"):
        a = np.abs(numbers)
        awkward = ~((a >= 1e-4) & (a < 1e16)) & (numbers != 0.0)
    awkward[:, _TEXT_AT] = False
    if awkward.any():
        values[awkward] = _objects([msgspec.Raw(repr(v).encode()) for v in values[awkward].tolist()])
    try:
        b = _ENCODE(values.tolist())
    except (TypeError, ValueError, OverflowError):
        return None
    if b"null" in b or b"true" in b or b"false" in b or b'"' in b:  # a value not a number, an int or a name
        return None
    return b[2:-2].replace(b"],[", b"\n") + b"\n"


def format_block_bytes(block, compiled: bool = False) -> bytes:
    """The cue CSV lines of a :class:`cueing.offline.Block` (the text of :func:`format_rows` of its
    frames' values), encoded: what the writers write. ``compiled``: by numba's copy of ``repr``
    (:mod:`app.float_text`, loaded by :func:`load_compiled_numbers`) where it loaded."""
    from cueing.offline import LIMIT_NAMES, table_arrays

    if compiled and _COMPILED_NUMBERS.get("table") is not None:
        return _table_text(*_block_table(block)).tobytes()
    if _ENCODE is not None:
        values, numbers = table_arrays(block, tuple(map(_raw, LIMIT_NAMES)))
        text = _table_bytes(values, numbers)
        if text is not None:
            return text
    return "".join(map(format_values, table_arrays(block, LIMIT_NAMES)[0].tolist())).encode()


def _block_table(block, out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A block's rows as :func:`app.float_text.table_bytes` takes them: the numbers (the limit
    names as their codes; in ``out`` if given, an (n, columns) float array) and each column's kind."""
    from app import float_text
    from cueing.offline import table_numbers

    numbers, integer = table_numbers(block, out)
    kinds = np.where(integer, float_text.KIND_INT, float_text.KIND_FLOAT).astype(np.int8)
    kinds[_TEXT_AT] = float_text.KIND_NAME
    return numbers, kinds


def _table_text(numbers: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """The CSV lines of :func:`_block_table`'s table, by the compiled formatter (loaded): their
    bytes as a uint8 array (a file writes it as it is, without a copy as ``bytes``)."""
    from app import float_text

    return _COMPILED_NUMBERS["table"](numbers, kinds, *_COMPILED_NUMBERS["names"], float_text.POW5, float_text.POW5_INV)


_COMPILED_NUMBERS: dict = {}


def load_compiled_numbers() -> bool:
    """Load numba's compiled ``repr`` of the blocks' numbers (:func:`app.float_text.compiled`: from
    numba's cache, or compiled into it, a few seconds once) for :func:`format_block_bytes`; False
    where it is not to be had (the writers then format as without it: the same text)."""
    if "table" not in _COMPILED_NUMBERS:
        from app import float_text

        _COMPILED_NUMBERS["names"] = _name_table()
        _COMPILED_NUMBERS["table"] = float_text.compiled()
    return _COMPILED_NUMBERS["table"] is not None


def _name_table() -> tuple[np.ndarray, np.ndarray]:
    """The limit names (:data:`cueing.offline.LIMIT_NAMES`) as :func:`app.float_text.table_bytes`
    takes them: their bytes end to end, and where each ends."""
    from cueing.offline import LIMIT_NAMES

    encoded = [name.encode() for name in LIMIT_NAMES]
    return np.frombuffer(b"".join(encoded) or b"\0", dtype=np.uint8).copy(), np.cumsum([len(e) for e in encoded]).astype(np.int64)


_TEXT_AT = [i for i, c in enumerate(OUTPUT_COLUMNS) if c in TEXT_COLUMNS]




def format_row(f: CueFrame) -> str:
    """One CSV line of a frame."""
    return format_rows([row_values(f)])


class FrameCsvWriter:
    """Streams frames to a cue CSV (header first). Use as a context manager."""

    def __init__(self, path: str | Path, *, exclusive: bool = False, compiled_numbers: bool = False):
        """``exclusive``: create the file; one that exists is refused (never overwritten).
        ``compiled_numbers``: blocks are formatted by numba's copy of ``repr``
        (:func:`load_compiled_numbers`; for a long run: the same text, faster)."""
        self.path = Path(path)
        self._compiled = compiled_numbers and load_compiled_numbers()
        try:
            self._fh = self.path.open("x" if exclusive else "w", newline="", encoding="utf-8")
        except OSError as exc:
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._fh.write(",".join(OUTPUT_COLUMNS) + "\n")
        self.rows = 0

    def write(self, f: CueFrame) -> None:
        try:
            self._fh.write(format_row(f))
        except OSError as exc:  # disk full: one line, not a traceback
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self.rows += 1

    def write_many(self, frames: Iterable[CueFrame]) -> None:
        for f in frames:
            self.write(f)

    def write_block(self, block) -> None:
        """A :class:`cueing.offline.Block` of ticks, formatted as one (:func:`format_rows`)."""
        try:
            self._fh.write(format_block_bytes(block, self._compiled).decode())
        except OSError as exc:
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self.rows += len(block.t)

    def close(self) -> None:
        if not self._fh.closed:
            try:
                self._fh.close()
            except OSError as exc:
                raise CueCsvError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def __enter__(self) -> "FrameCsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

def read_output_csv(path: str | Path) -> dict[str, "list"]:
    """Read an output cue CSV back as columns (floats; the text columns, limit_*, as strings)."""

    with Path(path).open("r", newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        cols: dict[str, list] = {h: [] for h in header}
        for row in reader:
            for h, v in zip(header, row):
                cols[h].append(v)
    out: dict = {}
    for h, v in cols.items():
        if h in TEXT_COLUMNS:
            out[h] = v
        else:
            out[h] = np.array([float(x) for x in v])
    return out


class ParallelFrameCsvWriter:
    """A :class:`FrameCsvWriter` whose text formatting (``repr`` of ~30 floats a row, half the cost
    of an offline run) happens in a second process, on the second core. Rows go over a pipe in
    batches, as plain tuples; the file is byte for byte what :class:`FrameCsvWriter` writes.
    Falls back to writing in-process where ``fork`` is not available.

    The writer never outlives its parent: each process closes the pipe end it does not use, so the
    parent's death (even by SIGKILL) is an end of file for the writer, which then exits; on Linux
    the writer also asks the kernel for SIGKILL when its parent dies (``PR_SET_PDEATHSIG``). It
    ignores SIGINT and SIGTERM (Ctrl-C reaches the whole process group): the parent decides when
    the file ends. The pipe holds at most a few batches, so memory stays bounded."""

    BATCH = 2048
    #: the parent formats every this many-th block itself and sends the text: an offline run
    #: makes its blocks in about half the time their formatting takes, and would wait otherwise
    #: (with the compiled formatter the writer formats them all: see :attr:`TABLES`)
    FORMAT_HERE_EVERY = 3
    #: with the compiled formatter, blocks go to the writer as tables of numbers in memory the two
    #: processes share (an anonymous shared mapping, made before the fork), this many tables of a
    #: block's rows: the parent fills a free one and sends its number; the writer formats it and
    #: sends the number back (the pipe carries no numbers, and the tables bound what is in flight)
    TABLES = 3

    def __init__(self, path: str | Path, *, compiled_numbers: bool = False):
        """``compiled_numbers``: as :class:`FrameCsvWriter`'s. The writer process loads the
        compiled formatter itself, while this one goes on (it says at the first block whether it
        has it; without it, it formats as without it: the same text)."""
        import multiprocessing as mp

        self.path = Path(path)
        self.rows = 0
        self._blocks = 0
        self._batch: list[tuple] = []
        try:
            ctx = mp.get_context("fork")
        except ValueError:
            ctx = None
        if ctx is None:
            self._compiled = compiled_numbers and load_compiled_numbers()
            self._inline: FrameCsvWriter | None = FrameCsvWriter(path, compiled_numbers=self._compiled)
            return
        self._inline = None
        try:
            self.path.open("w").close()  # fail here, in the caller, on an unwritable path
        except OSError as exc:
            raise CueCsvError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._compiled: bool | None = None if compiled_numbers else False  # None: until the writer says
        self._tables: np.ndarray | None = None
        self._free: list[int] = []
        if compiled_numbers:
            from cueing.offline import BLOCK_TICKS

            shape = (self.TABLES, BLOCK_TICKS, len(OUTPUT_COLUMNS))
            self._tables = np.frombuffer(mmap.mmap(-1, int(np.prod(shape)) * 8), dtype=np.float64).reshape(shape)
            self._free = list(range(self.TABLES))
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_writer_main, args=(str(self.path), child, self._conn, os.getpid(), self._tables), daemon=True)
        # a Ctrl-C in the fork would run its handler in an at-fork handler (logging's), which only
        # prints the KeyboardInterrupt: the handlers note it until the writer is started, then it
        # interrupts the run as anywhere else (a thread's signal mask would not do: the signal goes
        # to any thread that does not block it, and the main thread still runs the handler)
        try:
            with interrupts_deferred():
                self._proc.start()
        except BaseException:
            if self._proc.pid is not None:  # interrupted before the caller holds the writer: none is left behind
                self._proc.kill()
                self._proc.join()
            raise
        finally:
            child.close()

    @property
    def pid(self) -> int | None:
        """The writer process's pid (None when writing in-process)."""
        return None if self._inline is not None else self._proc.pid

    def _send(self, batch) -> None:
        """``batch`` to the writer (pickled)."""
        # a message cut in half by Ctrl-C would garble the pipe: the handlers note the signals until
        # it is sent (as for the fork in __init__: a thread's mask would not hold them)
        with interrupts_deferred():
            try:
                self._conn.send(batch)
            except OSError:  # the writer is gone: its reason comes with close()
                pass

    def _receive(self, wait: bool = False) -> None:
        """The writer's messages so far (``wait``: at least one): whether it has the compiled
        formatter, the tables it has written (free again); a failure it reports (disk full) raises."""
        while wait or self._conn.poll():
            wait = False
            try:
                msg = self._conn.recv()
            except (EOFError, OSError):
                msg = "the writer process ended early"
            if isinstance(msg, _Ready):
                self._compiled = msg.compiled
            elif isinstance(msg, _Written):
                self._free.append(msg.table)
            else:
                self._fail(msg)

    def write(self, f: CueFrame) -> None:
        if self._inline is not None:
            self._inline.write(f)
            self.rows += 1
            return
        self._batch.append(row_values(f))
        self.rows += 1
        if len(self._batch) >= self.BATCH:
            self._receive()  # a failure the writer reported early (disk full) stops the run now
            self._send(self._batch)
            self._batch = []

    def write_block(self, block) -> None:
        """A :class:`cueing.offline.Block` of ticks: its arrays go to the writer, which formats
        them (:func:`format_block_bytes`); every :attr:`FORMAT_HERE_EVERY`-th block is formatted
        here and goes as its text."""
        if self._inline is not None:
            self._inline.write_block(block)
            self.rows += len(block.t)
            return
        if self._batch:
            self._send(self._batch)
            self._batch = []
        self._receive()
        while self._compiled is None:  # the writer has not yet said whether it loaded the formatter
            self._receive(wait=True)
        self._blocks += 1
        if self._compiled:
            self._send_tables(block)
        elif self._blocks % self.FORMAT_HERE_EVERY == 0:
            self._send(format_block_bytes(block))
        else:
            self._send(block._replace(latest=[]))  # the arrays only (the samples are not written)
        self.rows += len(block.t)

    def _send_tables(self, block) -> None:
        """The block's table of numbers into free shared tables (filled in place; a block longer
        than a table goes in pieces), each then named to the writer."""
        n, rows = len(block.t), self._tables.shape[1]
        whole = None if n <= rows else _block_table(block)
        for a in range(0, n, rows):
            while not self._free:
                self._receive(wait=True)
            table = self._free.pop()
            m = min(rows, n - a)
            if whole is None:
                kinds = _block_table(block, self._tables[table, :m])[1]
            else:
                self._tables[table, :m], kinds = whole[0][a:a + m], whole[1]
            self._send(_Table(table, m, kinds.tobytes()))

    def _fail(self, error: str) -> None:
        self._conn.close()
        self._proc.join(timeout=30)
        raise CueCsvError(f"{self.path}: cannot write ({error})")

    def close(self) -> None:
        if self._inline is not None:
            self._inline.close()
            return
        if self._conn.closed:
            return
        if self._batch:
            self._send(self._batch)
            self._batch = []
        self._send(None)
        error = None
        while not isinstance(error, str):  # the writer says when the file is complete (after the tables it wrote)
            try:
                error = self._conn.recv()
            except (EOFError, OSError):
                error = "the writer process ended early"
        self._conn.close()
        self._proc.join(timeout=30)
        if error:
            raise CueCsvError(f"{self.path}: cannot write ({error})")

    def __enter__(self) -> "ParallelFrameCsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Table(NamedTuple):
    """To the writer: its shared table ``table`` holds ``rows`` rows of a block's numbers
    (:func:`_block_table`; ``kinds``: the columns' kinds, as bytes), to be written."""

    table: int
    rows: int
    kinds: bytes


class _Ready(NamedTuple):
    """From the writer, first: whether it loaded the compiled formatter (the parent sends tables if so)."""

    compiled: bool


class _Written(NamedTuple):
    """From the writer: its shared table ``table`` is written (free again)."""

    table: int


def _die_with_parent(parent_pid: int) -> None:
    """Linux: SIGKILL this process when its parent dies (the pipe's end of file is the other way)."""
    import signal
    import sys

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _writer_main(path: str, conn, parent_end, parent_pid: int, tables: np.ndarray | None) -> None:
    import gc
    import signal

    gc.freeze()  # the parent's objects, inherited: never traversed by the collector here (nor their pages copied)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent_end.close()  # only the parent holds it now: its death is our end of file
    _die_with_parent(parent_pid)
    error = ""
    try:
        if tables is not None:  # the parent waits for this at its first block, not before
            conn.send(_Ready(load_compiled_numbers()))
        with open(path, "wb") as fh:
            fh.write((",".join(OUTPUT_COLUMNS) + "\n").encode())
            while True:
                batch = conn.recv()
                if batch is None:
                    break
                if isinstance(batch, bytes):  # formatted by the parent
                    fh.write(batch)
                elif isinstance(batch, _Table):  # rows of a block's numbers in a shared table
                    fh.write(_table_text(tables[batch.table, :batch.rows], np.frombuffer(batch.kinds, dtype=np.int8).copy()))
                    conn.send(_Written(batch.table))
                else:
                    fh.write(format_rows(batch).encode() if isinstance(batch, list) else format_block_bytes(batch))
    except EOFError:  # the parent died: what was written stays, as a partial file
        os._exit(1)
    except Exception as exc:  # disk full (OSError), a garbled pipe
        error = (getattr(exc, "strerror", None) or str(exc))[:500]  # short: a long one would fill the pipe
        try:
            conn.send(error)  # early: the parent stops at its next batch
        except OSError:
            os._exit(1)
        while True:  # drain, so the sender never blocks on a full pipe
            try:
                if conn.recv() is None:
                    break
            except Exception:  # noqa: BLE001 - the pipe is beyond reading: gone, the parent sees its end
                os._exit(1)
    conn.send(error)
    conn.close()
