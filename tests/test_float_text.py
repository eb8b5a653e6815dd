"""The compiled ``repr`` of the cue CSV's numbers (app/float_text.py) writes what Python's ``repr``
writes, for every kind of double; its tables of floats, integers and names are the lines the
msgspec and plain-``repr`` paths write; and a cue CSV block formatted by it is the same bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import cuecsv, float_text

numba = pytest.importorskip("numba")

TABLE = float_text.compiled()
if TABLE is None:  # numba is installed: it must compile this code
    raise AssertionError("the compiled formatter did not compile")

#: doubles whose text is easy to get wrong: signed zeros, the notation's edges (1e-4, 1e16), the
#: subnormals, the largest double, exact powers, halfway cases of the shortest digits
AWKWARD = [0.0, -0.0, 1e-4, 9.999999999999999e-05, 1e-5, 1.5e-5, -2.5e-7, 5e-324, -5e-324, 1e-310, 2.2250738585072014e-308,
           2.225073858507201e-308, 1e15, 999999999999999.9, 1e16, 9999999999999998.0, 1.2345678901234567e17, 1.7976931348623157e308,
           math.inf, -math.inf, math.nan, 0.1, 0.3, 1 / 3, 2 / 3, 123456.789, -1e-100, 2.0 ** 52, 2.0 ** 53, 2.0 ** 53 + 2, 2.0 ** 60,
           1e22, 1e23, 5e-310, 9007199254740993.0, 0.000123, 12.0, -7.0, 100.0, 1e100, 4.35e-6, 8.41e21, 5.0e-324 * 3]


def _reprs(values) -> list[str]:
    """The compiled text of each value, one per line (a one-column float table)."""
    x = np.ascontiguousarray(values, dtype=float).reshape(-1, 1)
    text = TABLE(x, np.array([float_text.KIND_FLOAT], dtype=np.int8), np.array([45], dtype=np.uint8), np.array([1], dtype=np.int64),
                 float_text.POW5, float_text.POW5_INV).tobytes().decode()
    return text.split("\n")[:-1]


def test_compiled_repr_is_reprs_text_on_the_awkward_doubles_and_every_power_of_two_and_ten():
    values = AWKWARD + [10.0 ** k for k in range(-323, 309)] + [2.0 ** k for k in range(-1074, 1024)]
    values += [-v for v in values] + [math.nextafter(v, math.inf) for v in values if math.isfinite(v)]
    assert _reprs(values) == [repr(float(v)) for v in values]


def test_compiled_repr_is_reprs_text_on_random_bit_patterns_of_every_exponent():
    rng = np.random.default_rng(11)
    bits = rng.integers(0, 2**64, size=400_000, dtype=np.uint64, endpoint=False).view(np.float64)
    assert _reprs(bits) == [repr(v) for v in bits.tolist()]


def test_compiled_repr_is_reprs_text_on_numbers_of_a_cue_run_scale():
    rng = np.random.default_rng(12)
    values = rng.normal(size=100_000) * 10.0 ** rng.integers(-9, 19, size=100_000)
    values[::7] = np.round(values[::7], 3)  # short decimals too
    assert _reprs(values) == [repr(v) for v in values.tolist()]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), min_size=1, max_size=50))
def test_compiled_repr_is_reprs_text_for_any_float(values):
    assert _reprs(values) == [repr(float(v)) for v in values]


def test_two_digits_by_a_multiply_are_exact_for_every_eight_digit_number():
    # the claim _put_8 rests on, checked for each v below 10^8 in numpy's uint64 arithmetic
    f48 = np.uint64((1 << 48) - 1)
    for first in range(0, 10**8, 10**7):
        v = np.arange(first, first + 10**7, dtype=np.uint64)
        y = v * np.uint64(281474977)
        got = np.zeros_like(v)
        for _ in range(4):
            got = got * np.uint64(100) + (y >> np.uint64(48))
            y = (y & f48) * np.uint64(100)
        assert np.array_equal(got, v), first


def test_a_table_of_floats_integers_and_names_is_the_csv_text_repr_and_str_write():
    names = ("", "rate", "azimuth")
    rng = np.random.default_rng(13)
    rows = [[float(rng.normal()), int(rng.integers(-10**12, 10**12)), names[k % 3], AWKWARD[k % len(AWKWARD)], k] for k in range(300)]
    kinds = np.array([float_text.KIND_FLOAT, float_text.KIND_INT, float_text.KIND_NAME, float_text.KIND_FLOAT, float_text.KIND_INT], dtype=np.int8)
    numbers = np.array([[r[0], r[1], names.index(r[2]), r[3], r[4]] for r in rows], dtype=float)
    name_bytes = np.frombuffer(b"".join(n.encode() for n in names), dtype=np.uint8).copy()
    ends = np.cumsum([len(n) for n in names]).astype(np.int64)
    text = TABLE(numbers, kinds, name_bytes, ends, float_text.POW5, float_text.POW5_INV).tobytes().decode()
    assert text == "".join(f"{r[0]!r},{r[1]},{r[2]},{r[3]!r},{r[4]}\n" for r in rows)


@given(st.lists(st.tuples(st.floats(), st.floats(), st.sampled_from([0, 1, 2]), st.booleans()), min_size=1, max_size=40))
@settings(max_examples=300, deadline=None)
def test_a_column_repeating_another_is_written_as_repr_writes_it_where_it_does_and_where_it_does_not(rows):
    """Columns 2 and 4 repeat column 0 or 1 on some rows only (0.0 against -0.0, a NaN, an int
    column between): each number is still its own ``repr``."""
    table = []
    for a, b, pick, int_between in rows:
        c = (a, b, -a if a == 0.0 else a + 1.0)[pick]
        table.append([a, b, c, float(int_between), b if pick else c])
    kinds = np.array([float_text.KIND_FLOAT, float_text.KIND_FLOAT, float_text.KIND_FLOAT, float_text.KIND_INT, float_text.KIND_FLOAT],
                     dtype=np.int8)
    numbers = np.array(table, dtype=float)
    text = TABLE(numbers, kinds, np.array([97], dtype=np.uint8), np.array([1], dtype=np.int64), float_text.POW5, float_text.POW5_INV)
    assert text.tobytes().decode() == "".join(f"{a!r},{b!r},{c!r},{int(i)},{e!r}\n" for a, b, c, i, e in numbers.tolist())


def test_the_columns_looked_at_first_are_earlier_float_columns_with_the_same_non_zero_bits_in_the_middle_row():
    numbers = np.array([[1.0, 2.0, 2.0, 2.0, 0.0, 0.0, -0.0], [5.0, 2.0, 7.0, 2.0, 0.0, 0.0, -0.0], [9.0, 9.0, 9.0, 9.0, 0.0, 0.0, -0.0]])
    kinds = np.array([0, 0, 1, 0, 0, 0, 0], dtype=np.int8)
    assert float_text.same_columns(numbers.view(np.uint64), kinds).tolist() == [-1, -1, -1, 1, -1, -1, -1]


def test_a_name_code_outside_the_table_is_refused_not_read_past_the_table():
    numbers = np.array([[1.0, 3.0]])
    kinds = np.array([float_text.KIND_FLOAT, float_text.KIND_NAME], dtype=np.int8)
    with pytest.raises(ValueError, match="outside the table"):
        TABLE(numbers, kinds, np.array([97, 98], dtype=np.uint8), np.array([1, 2], dtype=np.int64), float_text.POW5, float_text.POW5_INV)


def test_cue_csv_blocks_are_the_same_bytes_formatted_compiled_or_not():
    from cueing import offline
    from cueing.params import CueingParams
    from cueing.types import MotionSample

    samples = [MotionSample(k / 30, (3.0 * math.sin(k / 20), 2.0 * (k % 300 > 150), -9.8), (0.4 * math.sin(k / 9), 0.02, 0.3 * (k > 40)))
               for k in range(3000)]
    samples[1000:1030] = []  # a gap: stale ticks, a fade
    assert cuecsv.load_compiled_numbers()
    run = offline.run_blocks(CueingParams(algorithm="roma"), samples, compiled=False)
    blocks = list(run)
    assert sum(len(b.t) for b in blocks) > 8000
    limits = np.concatenate([b.limits for b in blocks])
    assert (limits > 0).any() and np.concatenate([b.stale for b in blocks]).any()  # names and the stale flag are written
    for block in blocks:
        assert cuecsv.format_block_bytes(block, compiled=True) == cuecsv.format_block_bytes(block)


def test_the_plain_python_functions_numba_compiles_write_reprs_text_too():
    out = np.zeros(32, dtype=np.uint8)
    rng = np.random.default_rng(14)
    values = AWKWARD + rng.integers(0, 2**64, size=200, dtype=np.uint64).view(np.float64).tolist()
    for v in values:
        with np.errstate(over="ignore"):  # the 64-bit words wrap around by design, as compiled
            end = float_text.put_repr(out, 0, v, float_text.POW5, float_text.POW5_INV)
        assert out[:end].tobytes().decode() == repr(float(v))
    for v in (0, 7, -7, 10**18, -(10**18), 2**63 - 1):
        end = float_text.put_int(out, 0, v)
        assert out[:end].tobytes().decode() == str(v)


def _writer_blocks(algorithm: str, n_samples: int = 3000, **run_options) -> list:
    """A turning flight's blocks (:func:`cueing.offline.run_blocks`, plain Python), as the writers take them."""
    from cueing import offline
    from cueing.params import CueingParams
    from cueing.types import MotionSample

    samples = [MotionSample(k / 30, (3.0 * math.sin(k / 20), 0.5, -9.8), (0.4 * math.sin(k / 9), 0.02, 0.3)) for k in range(n_samples)]
    return list(offline.run_blocks(CueingParams(algorithm=algorithm), samples, compiled=False, **run_options))


def _assert_parallel_writes_as_in_process(tmp_path, blocks):
    """The parallel writer (compiled numbers asked for) writes ``blocks`` as the in-process writer
    does, byte for byte; returns it, closed."""
    from app import cuecsv

    with cuecsv.ParallelFrameCsvWriter(tmp_path / "parallel.csv", compiled_numbers=True) as parallel:
        for b in blocks:
            parallel.write_block(b)
    with cuecsv.FrameCsvWriter(tmp_path / "plain.csv") as w:
        for b in blocks:
            w.write_block(b)
    assert (tmp_path / "parallel.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()
    return parallel


def test_the_parallel_writer_sends_tables_that_its_process_writes_as_the_in_process_writer_does(tmp_path):
    assert _assert_parallel_writes_as_in_process(tmp_path, _writer_blocks("roma"))._compiled is True


@pytest.mark.parametrize("block_ticks", [1000, 10000])
def test_the_parallel_writers_shared_tables_are_reused_and_a_longer_block_goes_in_pieces(tmp_path, block_ticks):
    # 1000-tick blocks: many more blocks than shared tables, so each table is written, given back
    # and filled again; 10000-tick blocks: each longer than a table (4096 rows), sent in pieces
    from app.cuecsv import ParallelFrameCsvWriter
    from cueing import offline

    blocks = _writer_blocks("classical", 6000, block_ticks=block_ticks)
    assert len(blocks) > 3 * ParallelFrameCsvWriter.TABLES if block_ticks == 1000 else max(len(b.t) for b in blocks) > offline.BLOCK_TICKS
    _assert_parallel_writes_as_in_process(tmp_path, blocks)


def test_a_writer_process_without_the_compiled_formatter_writes_the_same_text(tmp_path, monkeypatch):
    # the writer process loads the formatter itself (the fork inherits this stand-in for a numba
    # that cannot load it); it says so, and the blocks go to it as arrays, formatted as without it
    from app import cuecsv

    blocks = _writer_blocks("roma")
    monkeypatch.setattr(cuecsv, "load_compiled_numbers", lambda: False)
    assert _assert_parallel_writes_as_in_process(tmp_path, blocks)._compiled is False


def test_a_parallel_writer_of_tables_on_a_full_disk_says_so_and_does_not_hang():
    import os

    from app.cuecsv import ParallelFrameCsvWriter
    from aircraft.cue_csv import CueCsvError

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    blocks = _writer_blocks("classical")
    with pytest.raises(CueCsvError, match="cannot write .No space left on device"):
        with ParallelFrameCsvWriter("/dev/full", compiled_numbers=True) as w:
            for _ in range(30):  # far more than the pipe holds: the writer must drain what follows its failure
                for b in blocks:
                    w.write_block(b)
