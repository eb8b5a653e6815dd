"""The cue CSV read in blocks (numpy parses plain numeric blocks, the time cleaner takes runs of
stamps at once) gives the samples, counts and reasons of the row-by-row path, on generated files
with odd rows of every kind mixed in, blocks of any size, with and without the attitude columns."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import aircraft.cue_csv as cue_csv
from aircraft.cue_csv import CueCsvError, CueCsvStream

#: a row's kind: good (most), then the odd ones the reader must reject or skip as before
KINDS = st.sampled_from(("good",) * 120 + ("nan", "inf", "absurd", "blank", "dup", "back", "spike", "reboot", "gap") * 2 + ("text", "short", "commas", "quoted"))


@st.composite
def files(draw):
    attitude = draw(st.booleans())
    extra = draw(st.booleans())  # a column the reader ignores, sometimes text
    header = ["t", "p", "q", "r", "fx", "fy", "fz"] + (["phi", "theta", "psi"] if attitude else []) + (["note"] if extra else [])
    n = draw(st.integers(1, 600))
    kinds = draw(st.lists(KINDS, min_size=n, max_size=n))
    lines, t = [",".join(header)], draw(st.floats(0.0, 1e5))
    for k, kind in enumerate(kinds):
        t += 1 / 30
        stamp = {"dup": t - 1 / 30, "back": t - 0.5, "spike": t + 1e6, "reboot": t - 1e3, "gap": t + 2.5}.get(kind, t)
        if kind == "reboot":
            t = stamp
        if kind == "gap":
            t = stamp
        vals = [repr(stamp), repr(0.01 * k), "-0.02", "0.3", repr(1.5 + 0.001 * k), "0.0", "-9.80665"]
        if kind == "nan":
            vals[4] = "nan"
        elif kind == "inf":
            vals[2] = "-inf"
        elif kind == "absurd":
            vals[5] = "1e9"
        if attitude:
            vals += ["0.1", "-0.2", repr(0.003 * k)]
        if extra:
            vals.append("x" if k % 3 == 0 else "1")
        if kind == "text":
            vals[3] = "abc"
        elif kind == "short":
            vals = vals[:4]
        elif kind == "quoted":
            vals[1] = '"' + vals[1] + '"'
        line = {"blank": "", "commas": ",,,"}.get(kind, ",".join(vals))
        lines.append(line)
    return "\n".join(lines) + draw(st.sampled_from(("\n", "", "\n\n")))


def _read(path):
    stream = CueCsvStream(path)
    try:
        samples = list(stream)
    except CueCsvError as exc:
        return str(exc)
    return samples, stream.rows_read, stream.rejected, stream.reasons, stream.samples_yielded, stream.last_t_s


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=files(), block_bytes=st.sampled_from((64, 700, 5000, 1 << 20)), crlf=st.booleans())
def test_blocks_give_the_row_by_row_samples_counts_and_reasons(tmp_path, monkeypatch, text, block_bytes, crlf):
    path = tmp_path / "in.csv"
    path.write_bytes(text.replace("\n", "\r\n" if crlf else "\n").encode())
    with monkeypatch.context() as m:  # per example (the fixture is the test's)
        m.setattr(cue_csv, "BLOCK_BYTES", block_bytes)
        got = _read(path)
        m.setattr(CueCsvStream, "_parsed", lambda self, block: None)  # every block through the csv module
        want = _read(path)
    assert got == want


def test_a_quoted_field_over_two_lines_at_a_block_boundary_is_read_as_the_csv_module_reads_it(tmp_path, monkeypatch):
    path = tmp_path / "in.csv"
    rows = [f"{k / 30!r},0,0,0,1,0,-9.8,a" for k in range(40)]
    rows[20] = f'{20 / 30!r},0,0,0,1,0,-9.8,"two\nlines"'
    path.write_text("t,p,q,r,fx,fy,fz,note\n" + "\n".join(rows) + "\n")
    monkeypatch.setattr(cue_csv, "BLOCK_BYTES", 600)
    stream = CueCsvStream(path)
    assert [s.t_s for s in stream] == [k / 30 for k in range(40)]
    assert stream.rows_read == 40 and stream.rejected == 0


@pytest.mark.parametrize("attitude", [False, True])
def test_the_blocks_are_the_samples_iterating_gives(tmp_path, attitude):
    path = tmp_path / "in.csv"
    extra = ",0.1,0.2,0.3" if attitude else ""
    path.write_text("t,p,q,r,fx,fy,fz" + (",phi,theta,psi" if attitude else "") + "\n" + "".join(f"{k / 30!r},0.1,0.2,0.3,1.0,2.0,-9.8{extra}\n" for k in range(5000)))
    blocks = list(CueCsvStream(path).blocks())
    samples = list(CueCsvStream(path))
    assert [b.sample(i) for b in blocks for i in range(b.n)] == samples
    assert samples[7].attitude_rad == ((0.3, 0.2, 0.1) if attitude else None)


#: number fields in many spellings: JSON's and the wider ones loadtxt takes (signs, bare points,
#: nan, overflow, leading zeros, an integer minus zero, padding), and fields neither takes
FIELDS = st.one_of(
    st.floats(allow_nan=False).map(repr),
    st.floats(width=32).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["-0", "0", "-0.0", "-0e5", "1e-0", "+1", ".5", "1.", "00", "nan", "-inf", "1e999", "-1e-999", " 2 ", "\t3",
                     "7e+2", "4E-3", "", "x", "[1", "1]", "1],[2", "null", "true", "1 2"]),
)


@given(st.lists(st.lists(FIELDS, min_size=7, max_size=7), min_size=1, max_size=12), st.booleans())
@settings(max_examples=400, deadline=None)
def test_a_block_read_as_json_is_the_doubles_loadtxt_reads_or_left_to_it(rows, ragged):
    import numpy as np

    lines = [",".join(r) + "\n" for r in rows]
    if ragged:
        lines[-1] = lines[-1].rstrip("\n") + ",1\n"
    usecols = [0, 1, 2, 3, 4, 5, 6]
    got = cue_csv._numbers_as_json("".join(lines), usecols)
    if got is None:
        return
    want = np.loadtxt(lines, delimiter=",", usecols=usecols, comments=None, dtype=float, ndmin=2, encoding=None)
    assert got.shape == want.shape and np.array_equal(got.view(np.uint64), want.view(np.uint64))


def test_json_leaves_to_loadtxt_what_it_reads_otherwise_or_could_misread():
    for text in ("-0,1\n", "1,-0\n", "1,2\n3,-0", "1],[2\n", "[1,2]\n", "+1,2\n", "1e999,2\n", "1,2\n3\n"):
        assert cue_csv._numbers_as_json(text, [0, 1]) is None, text
    assert cue_csv._numbers_as_json("-0.0,1e-5\n-0e5,7\n", [1, 0]).tolist() == [[1e-5, -0.0], [7.0, -0.0]]
