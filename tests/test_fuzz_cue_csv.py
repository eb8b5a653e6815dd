"""The cue CSV reader fuzzed with random and truncated bytes: a clear error or counted
rejections, never another exception or a hang."""

import random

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


def test_a_file_starting_with_a_utf8_byte_order_mark_reads_every_row(tmp_path):
    """Spreadsheet exports begin with EF BB BF: the first header name is still ``t``."""
    out = read_or_error(tmp_path, b"\xef\xbb\xbf" + GOOD)
    assert out is not None and len(out.samples) == 60 and out.rejected == 0
