"""``polarstar cue`` streams: the reader yields lazily, the pipeline reads only as far as a tick
needs, and a lazy input gives the same frames as the whole list."""

from __future__ import annotations

import itertools
import math

import pytest

from aircraft.cue_csv import CueCsvError, CueCsvStream
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import iter_ticks, simulate
from cueing.types import MotionSample


def _samples(n: int, hz: float = 30.0) -> list[MotionSample]:
    return [MotionSample(k / hz, (2.0 * math.sin(0.7 * k / hz), 0.3, -9.81), (0.2 * math.sin(k / hz), 0.0, 0.05)) for k in range(n)]


@pytest.mark.parametrize("algorithm", ["roma", "classical", "mpc"])
def test_a_lazy_input_gives_the_same_frames_as_the_list(algorithm):
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    samples = _samples(600)
    _, whole = simulate(params, samples)
    lazy = [f for _, f in iter_ticks(params, iter(samples))]
    assert lazy == whole


class _Counting:
    """An iterator that counts what was taken from it."""

    def __init__(self, samples):
        self._it = iter(samples)
        self.taken = 0

    def __iter__(self):
        return self

    def __next__(self):
        s = next(self._it)
        self.taken += 1
        return s


@pytest.mark.parametrize("algorithm", ["roma", "mpc"])
def test_the_pipeline_reads_only_as_far_as_the_tick_needs(algorithm):
    params = DEFAULT_PARAMS.replace(algorithm=algorithm)
    src = _Counting(_samples(30 * 3600))  # an hour at 30 Hz
    ticks = iter_ticks(params, src)
    for _ in range(100):  # one second of ticks
        next(ticks)
    look_s = params.mpc_preview_s + 0.1 if algorithm == "mpc" else 0.0
    assert src.taken <= 30 * (1.0 + look_s) + 3  # never the whole hour


def test_the_reader_yields_lazily_a_block_at_a_time_and_counts_rejects_as_it_goes(tmp_path):
    f = tmp_path / "in.csv"
    rows = ["t,p,q,r,fx,fy,fz"] + [f"{k / 100},0,0,0,0,0,-9.81" if k % 10 else "x,0,0,0,0,0,0" for k in range(1, 100_001)]
    f.write_text("\n".join(rows) + "\n")
    stream = CueCsvStream(f)
    first = list(itertools.islice(iter(stream), 5))
    assert [s.t_s for s in first] == [0.01, 0.02, 0.03, 0.04, 0.05]
    assert 5 <= stream.rows_read < 100_000 and stream.rejected == stream.rows_read // 10  # one block of lines read, not the file
    stream.close()
    whole = CueCsvStream(f)
    n = sum(1 for _ in whole)
    assert n == 90_000 and whole.rejected == 10_000 and whole.reasons == {"not numbers": 10_000}


def test_a_stream_without_a_usable_row_fails_at_its_end(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("t,p,q,r,fx,fy,fz\nx,1,2,3,4,5,6\n")
    with pytest.raises(CueCsvError, match="no usable rows"):
        list(CueCsvStream(f))
