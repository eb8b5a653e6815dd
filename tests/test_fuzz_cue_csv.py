"""The cue CSV reader fuzzed with random and truncated bytes: a clear error or counted
rejections, never another exception or a hang."""

import random

import pytest

from hypothesis import given, settings
from hypothesis import strategies as st

from aircraft.cue_csv import CueCsvError, read_cue_csv

GOOD = b"t,p,q,r,fx,fy,fz,phi,theta,psi\n" + b"".join(
    f"{k / 30!r},0.01,0.02,0.03,{0.1 * k!r},-0.5,-9.80665,0.0,0.05,1.0\n".encode() for k in range(60)
)


def read_or_error(tmp_path, data: bytes):
    f = tmp_path / "fuzz.csv"
    f.write_bytes(data)
    try:
        out = read_cue_csv(f)
    except CueCsvError as exc:
        assert str(exc).startswith(str(f))  # names the file, one line
        assert "\n" not in str(exc)
        return None
    assert out.rows_read >= len(out.samples)
    assert out.rejected == out.rows_read - len(out.samples)
    for s in out.samples:
        assert all(abs(v) < 1e6 for v in s.specific_force_body_mps2 + s.omega_body_radps)
    ts = [s.t_s for s in out.samples]
    assert ts == sorted(ts) and len(set(ts)) == len(ts)
    return out


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=2000))
def test_random_bytes_give_a_clear_error_or_counted_rejections(tmp_path_factory, data):
    read_or_error(tmp_path_factory.mktemp("f"), data)


@settings(max_examples=100, deadline=None)
@given(cut=st.integers(0, len(GOOD)), flips=st.lists(st.tuples(st.integers(0, len(GOOD) - 1), st.integers(0, 255)), max_size=20))
def test_truncated_and_corrupted_logs_never_crash(tmp_path_factory, cut, flips):
    data = bytearray(GOOD[:cut])
    for i, b in flips:
        if i < len(data):
            data[i] = b
    read_or_error(tmp_path_factory.mktemp("f"), bytes(data))


def test_an_intact_file_reads_every_row(tmp_path):
    out = read_or_error(tmp_path, GOOD)
    assert out is not None and len(out.samples) == 60 and out.rejected == 0
    assert out.samples[3].attitude_rad == (1.0, 0.05, 0.0)  # phi theta psi columns -> (yaw, pitch, roll)


def test_a_large_garbage_line_is_rejected_not_a_hang(tmp_path):
    rnd = random.Random(1)
    junk = bytes(rnd.randrange(32, 127) for _ in range(200_000))
    read_or_error(tmp_path, GOOD + junk + b"\n" + GOOD.split(b"\n", 1)[1])


# ---------------------------------------------------------------------------------------------
# The time column: one bad stamp never takes the run over (aircraft.timestamps)
# ---------------------------------------------------------------------------------------------
def rows(times) -> bytes:
    return b"t,p,q,r,fx,fy,fz\n" + b"".join(f"{t!r},0,0,0,0.5,0,-9.80665\n".encode() for t in times)


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(30, 200),
    spikes=st.lists(
        st.tuples(st.integers(0, 10_000), st.sampled_from(["1e9", "1e308", "-1e308", "inf", "nan", "3600.5", "-500"])),
        min_size=1, max_size=4,
    ),
)
def test_generated_time_spikes_cost_only_their_rows(tmp_path_factory, n, spikes):
    times = [repr(0.02 * k) for k in range(1, n + 1)]
    hit = set()
    for pos, bad in spikes:
        i = pos % n
        if any(abs(i - j) < 2 for j in hit):
            continue
        hit.add(i)
        times[i] = bad
    data = b"t,p,q,r,fx,fy,fz\n" + b"".join(f"{t},0,0,0,0.5,0,-9.80665\n".encode() for t in times)
    out = read_or_error(tmp_path_factory.mktemp("t"), data)
    assert out is not None
    assert [s.t_s for s in out.samples] == [0.02 * (k + 1) for k in range(n) if k not in hit]
    assert out.rejected == len(hit)
    # a spike repeating the very same stamp as an earlier one is a duplicate (time not advancing)
    assert "bad time" in out.reasons and set(out.reasons) <= {"bad time", "time not advancing"}


def test_a_first_row_at_t_10_before_rows_from_0_02_s_loses_only_itself(tmp_path):
    out = read_or_error(tmp_path, rows([10.0] + [0.02 * k for k in range(1, 500)]))
    assert len(out.samples) == 499 and out.rejected == 1
    assert out.samples[0].t_s == 0.02 and out.samples[-1].t_s == pytest.approx(9.98)


def test_a_row_at_t_1e308_neither_hangs_nor_overflows_the_run(tmp_path):
    from cueing.params import DEFAULT_PARAMS
    from cueing.pipeline import simulate

    out = read_or_error(tmp_path, rows([0.02 * k for k in range(1, 100)] + [1e308] + [2.0 + 0.02 * k for k in range(50)]))
    assert out.rejected == 1 and out.samples[-1].t_s == pytest.approx(2.98)
    _, frames = simulate(DEFAULT_PARAMS, out.samples)
    assert len(frames) == pytest.approx(296, abs=3)


def test_a_file_starting_with_a_utf8_byte_order_mark_reads_every_row(tmp_path):
    """Spreadsheet exports begin with EF BB BF: the first header name is still ``t``."""
    out = read_or_error(tmp_path, b"\xef\xbb\xbf" + GOOD)
    assert out is not None and len(out.samples) == 60 and out.rejected == 0
