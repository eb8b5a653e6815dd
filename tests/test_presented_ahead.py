"""The MPC's preview is the reference the resampler will present at the coming ticks
(:func:`cueing.resample.presented_ahead`). Its stage form (:func:`presented_ahead_step`) reuses
the last tick's prediction where it still holds, and so does the arrays' form the live loop runs
compiled (:func:`cueing.resample_arrays.presented_ahead_step`, on
:class:`~cueing.resample_arrays.AheadArrays`); these tests hold them equal to the direct
prediction on generated streams, and check that the reuse happens on an ordinary offline stream."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cueing import resample as rs
from cueing import resample_arrays as ra
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import feed_step
from cueing.resample import MotionRow
from cueing.resample_arrays import presented_ahead_step, push
from cueing.types import MotionSample

PARAMS = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0)
DT = PARAMS.dt_s
N_AHEAD = int(round(PARAMS.mpc_preview_s / DT))


def _rows(times):
    return [MotionRow(t, math.sin(t), 0.3 * math.cos(2 * t), -9.8 + 0.1 * math.sin(5 * t), 0.2 * t % 1, 0.0, -0.1) for t in times]


def _run(rows, lateness, ticks, window_s):
    """Tick by tick as the offline runs do it: each row arrives ``lateness[i]`` after its time (at
    the first tick at or after that); at every tick the rows not yet arrived within ``window_s``
    are the preview. Yields, per tick, the memoised rows, the direct ones and the memo."""
    state, memo, i = rs.ResamplerState(), None, 0
    arrival = [r.t_s + d for r, d in zip(rows, lateness)]
    for k in range(ticks):
        t = k * round(DT * 1e9) / 1e9  # the tick grid, in whole nanoseconds
        while i < len(rows) and arrival[i] <= t + 1e-9:
            state = rs.push(state, t, rows[i], PARAMS)
            i += 1
        future = [r for r in rows[i:] if r.t_s <= t + window_s]
        fresh = rs.presented_ahead(state, t, DT, N_AHEAD, future, PARAMS.resampler, PARAMS)
        memo, reused = rs.presented_ahead_step(memo, state, t, DT, N_AHEAD, future, PARAMS.resampler, PARAMS)
        yield reused, fresh, memo


#: a jittered stream: the sample periods, each sample's lateness, one gap (where, how long), and
#: how far ahead the rows are known
JITTERED_STREAMS = dict(
    periods=st.lists(st.floats(0.02, 0.05), min_size=20, max_size=60),
    late=st.lists(st.floats(0.0, 0.06), min_size=60, max_size=60),
    gap_at=st.integers(0, 59),
    gap_s=st.sampled_from([0.0, 0.3, 2.5]),
    window_s=st.sampled_from([0.05, 0.3, 1.07]),
)


def _jittered_times(periods, gap_at, gap_s) -> list[float]:
    """The sample times of a :data:`JITTERED_STREAMS` stream."""
    times, t = [], 0.013
    for j, p in enumerate(periods):
        t += p + (gap_s if j == gap_at else 0.0)
        times.append(t)
    return times


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**JITTERED_STREAMS)
def test_the_reused_prediction_is_exactly_the_direct_one_on_jittered_streams(periods, late, gap_at, gap_s, window_s):
    times = _jittered_times(periods, gap_at, gap_s)
    rows = _rows(times)
    for reused, fresh, _ in _run(rows, late, int(times[-1] / DT) + 5, window_s):
        assert reused == fresh


def test_an_offline_stream_reuses_the_last_ticks_prediction():
    # 30 Hz, each row delivered at its own time: a tick runs one new predicted tick, not 100 (with
    # the offset's drift allowance a row due on a tick was taken to come a tick late: every tenth
    # tick predicted afresh)
    rows = _rows([j / 30.0 for j in range(1, 200)])
    fresh_ticks = ticks = 0
    memo_before = None
    for reused, fresh, memo in _run(rows, [0.0] * len(rows), 500, PARAMS.mpc_preview_s + 2 / 30):
        assert reused == fresh
        if memo is not None and memo_before is not None and memo.states and memo_before.states[1:]:
            fresh_ticks += memo.states[0] is not memo_before.states[1]
            ticks += 1
        memo_before = memo
    assert ticks > 400 and fresh_ticks <= ticks / 100


# --- the arrays' stage (cueing.resample_arrays.presented_ahead_step, the live loop's compiled preview) ---


def _ahead_tick(p, st, t_s, arrived, followed, scratch, memo, t_ns, dt_ns, n_ticks, future, out):
    """A tick as the live loop's compiled preview runs it: the arrivals pushed, then the stage."""
    for i in range(arrived.shape[0]):
        push(p, st, t_s, arrived[i])
    return presented_ahead_step(p, st, scratch, memo, t_s, t_ns, dt_ns, n_ticks, arrived, followed, future, out)


def _compiled_tick():
    from cueing.compiled import compile_chain_function

    return compile_chain_function(_ahead_tick)


try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

TICKS = [pytest.param(_compiled_tick, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(lambda: _ahead_tick, id="python")]


def _run_arrays(tick, samples, lateness, ticks, window_s, skip=(), on_grid=True):
    """As :func:`_run`, the samples (MotionSample) through the feed, and at every tick not in
    ``skip`` (a causal tick) the arrays' stage (cueing.resample_arrays.AheadArrays, as the live
    loop runs it); the ticks on the nanosecond grid, or (``on_grid`` False) at ``0.01 + k dt``,
    a float off it now and then. Yields per tick the stage's rows and the direct ones."""
    ahead, p, dt_ns = ra.AheadArrays(N_AHEAD), ra.read_params(PARAMS), round(DT * 1e9)
    out = np.zeros((N_AHEAD, 7))
    state, latest, i = rs.ResamplerState(), None, 0
    arrival = [s.t_s + d for s, d in zip(samples, lateness)]
    for k in range(ticks):
        t = k * dt_ns / 1e9 if on_grid else 0.01 + k * DT
        j = i
        while j < len(samples) and arrival[j] <= t + 1e-9:
            j += 1
        before = state
        state, latest, _, _ = feed_step(PARAMS, state, latest, t, samples[i:j])
        future = [s for s in samples[j:] if s.t_s <= t + window_s]
        if k not in skip and future:
            arrived, followed = ahead.follow(before, samples[i:j], state)
            rows = ahead.rows(future)
            scratch, memo = ahead.scratch(rows.shape[0])
            n = tick(p, ahead.arrays, t, arrived, followed, scratch, memo, round(t * 1e9), dt_ns, N_AHEAD, rows, out)
            fresh = rs.presented_ahead(state, t, DT, N_AHEAD, [MotionRow.of(s) for s in future], PARAMS.resampler, PARAMS)
            yield [tuple(r) for r in out[:n].tolist()], [tuple(r) for r in fresh]
        i = j


def _samples(times):
    return [MotionSample(r.t_s, (r.fx_mps2, r.fy_mps2, r.fz_mps2), (r.p_radps, r.q_radps, r.r_radps)) for r in _rows(times)]


@pytest.mark.parametrize("how", TICKS)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**JITTERED_STREAMS, skip=st.sets(st.integers(0, 300), max_size=20), on_grid=st.booleans())
def test_the_arrays_stage_gives_the_direct_prediction_bit_for_bit_on_jittered_streams(how, periods, late, gap_at, gap_s, window_s, skip, on_grid):
    times = _jittered_times(periods, gap_at, gap_s)
    for got, want in _run_arrays(how(), _samples(times), late, int(times[-1] / DT) + 5, window_s, skip, on_grid):
        assert got == want


def test_the_arrays_stage_on_an_offline_stream_reuses_the_last_ticks_prediction(monkeypatch):
    copies, copy_into = [], ra.copy_into

    def counted(src, dst):  # a tick predicted afresh copies the state
        copies.append(1)
        copy_into(src, dst)

    monkeypatch.setattr(ra, "copy_into", counted)
    samples = _samples([j / 30.0 for j in range(1, 200)])
    ticks = 0
    for got, want in _run_arrays(_ahead_tick, samples, [0.0] * len(samples), 500, PARAMS.mpc_preview_s + 2 / 30):
        assert got == want
        ticks += 1
    assert ticks > 400 and len(copies) <= ticks / 100
