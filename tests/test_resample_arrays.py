"""The array form of the resampler (cueing/resample_arrays.py) and the offline feed over arrays
(cueing/offline_feed.py) equal the resampler (cueing/resample.py) and ``feed_step``
(cueing/pipeline.py) bit for bit, on generated streams: jittered and bursty arrivals, duplicates,
times going back, gaps longer than the stale timeout and than RESYNC_GAP_S, reboots; compiled
and as plain Python."""

from __future__ import annotations

import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cueing import offline
from cueing import resample as rs
from cueing import resample_arrays as ra
from cueing.params import CueingParams
from cueing.pipeline import feed_step, initial_state
from cueing.resample import MotionRow
from cueing.types import MotionSample, SampleColumns
from kinematics import G_MPS2

try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

LOOPS = [pytest.param(None, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(False, id="python")]

#: a source time step: on time (jittered), a duplicate, back a little, a gap past the stale
#: timeout, one past RESYNC_GAP_S, a reboot (far back)
STEPS = st.one_of(
    st.floats(0.02, 0.05),
    st.floats(0.02, 0.05),
    st.floats(0.02, 0.05),
    st.just(0.0),
    st.floats(-0.3, -0.001),
    st.floats(0.6, 1.5),
    st.floats(2.01, 4.0),
    st.floats(-8.0, -2.5),
)
#: the loop time from one arrival to the next: together (a burst), a tick or two, a stall
ARRIVALS = st.one_of(st.just(0.0), st.just(0.0), st.sampled_from((0.01, 0.02, 0.03)), st.floats(0.0, 0.1), st.floats(0.4, 3.0))

PARAMS = st.builds(
    lambda mode, playout_max, window, quantile, shrink: CueingParams(resampler=mode, playout_max_s=playout_max, playout_window_s=window,
                                                                     playout_quantile=quantile, playout_shrink_per_s=shrink),
    st.sampled_from(ra.MODES), st.sampled_from((0.0, 0.5, 0.1, 2.0)), st.sampled_from((2.0, 0.3, 5.0)), st.sampled_from((0.95, 0.5, 1.0)),
    st.sampled_from((0.02, 0.5)),
)


@st.composite
def streams(draw):
    """``(arrival tick, row)`` pairs in arrival order, the ticks on the 10 ms grid."""
    n = draw(st.integers(1, 120))
    steps = draw(st.lists(STEPS, min_size=n, max_size=n))
    arrivals = draw(st.lists(ARRIVALS, min_size=n, max_size=n))
    values = draw(st.lists(st.tuples(*[st.floats(-50.0, 50.0)] * 6), min_size=n, max_size=n))
    t_src, t_tick, out = draw(st.floats(-5.0, 100.0)), 0.0, []
    for step, arrive, v in zip(steps, arrivals, values):
        t_src += step
        t_tick = round((t_tick + arrive) / 0.01) * 0.01
        out.append((t_tick, MotionRow(t_src, *v)))
    return out


def _same_reading(a: MotionRow | None, arr: np.ndarray, has: bool) -> None:
    assert (a is not None) == has
    if has:
        assert tuple(arr.tolist()) == tuple(a)


@settings(max_examples=150, deadline=None)
@given(stream=streams(), params=PARAMS)
def test_the_array_resampler_pushes_and_reads_as_the_resampler_does_bit_for_bit(stream, params):
    p = ra.read_params(params)
    state = rs.ResamplerState()
    arrays = ra.of_state(state, observed_capacity=8)
    out = np.empty(7)
    for t_tick, row in stream:
        if not ra.room(arrays, 1):
            arrays = ra.grown(arrays, 1)
        before = state.rejected
        state = rs.push(state, t_tick, row, params)
        assert ra.push(p, arrays, t_tick, np.array(row)) == (state.rejected == before)
        assert ra.to_state(arrays) == state
        for later in (0.0, 0.01, 0.37):
            _, want = rs.read(state, t_tick + later, params.resampler, params)
            _same_reading(want, out, ra.read(p, arrays, t_tick + later, out))
            assert ra.playout_delay(p, arrays, t_tick + later) == rs.playout_delay(state, t_tick + later, params)


def test_the_state_goes_to_arrays_and_back_unchanged():
    params = CueingParams()
    state = rs.ResamplerState()
    for k in range(200):
        state = rs.push(state, 0.01 * (k + 1 + (k % 7 == 0) * 3), MotionRow(k / 30.0, 1.0, 2.0, -9.8, 0.1, 0.2, 0.3), params)
    assert state.observed and len(state.rows) > 4
    assert ra.to_state(ra.of_state(state)) == state
    assert ra.to_state(ra.of_state(rs.ResamplerState())) == rs.ResamplerState()


def test_an_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="unknown resampler mode"):
        ra.read_params(types.SimpleNamespace(resampler="cubic"))


@st.composite
def sample_streams(draw):
    """Samples in input order (times jittered, repeated, going back, gapped, rebooted)."""
    n = draw(st.integers(1, 150))
    steps = draw(st.lists(STEPS, min_size=n, max_size=n))
    t, out = draw(st.floats(-3.0, 50.0)), []
    for k, step in enumerate(steps):
        t += step
        out.append(MotionSample(t, (0.1 * k, -0.2, -9.8 + 0.01 * k), (0.01, -0.02 * (k % 5), 0.03)))
    return out


def _reference_feed(params, samples, t0_s: float, n_ticks: int, arrival_offset_s: float):
    """``feed_step`` tick by tick (each sample at the first tick at or after its time less the
    offset): per tick (t, ref, stale, rejected, playout delay, latest sample)."""
    st_ = initial_state(params)
    resampler, latest = st_.resampler, None
    t0_ns, dt_ns = round(t0_s * 1e9), round(params.dt_s * 1e9)
    i, out = 0, []
    for k in range(n_ticks):
        t = (t0_ns + k * dt_ns) / 1e9
        j = i
        while j < len(samples) and samples[j].t_s - arrival_offset_s <= t + 1e-9:
            j += 1
        resampler, latest, ref, stale = feed_step(params, resampler, latest, t, samples[i:j])
        i = j
        if ref is None:
            ref = MotionRow(t, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
        out.append((t, tuple(ref)[1:], stale, resampler.rejected, rs.playout_delay(resampler, t, params), latest))
    return out, resampler


@pytest.mark.parametrize("compiled", LOOPS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=sample_streams(), params=PARAMS, offset=st.sampled_from((0.0, 0.013, -1.0, 7.5)), block=st.sampled_from((1, 5, 64, 4096)),
       columns=st.booleans(), extra=st.integers(0, 80))
def test_the_compiled_feed_gives_feed_steps_ticks_bit_for_bit(compiled, samples, params, offset, block, columns, extra):
    t0 = samples[0].t_s - offset
    n_ticks = int((max(s.t_s for s in samples) - offset - t0) / params.dt_s) + extra + 1
    want, resampler = _reference_feed(params, samples, t0, n_ticks, offset)
    given_samples = iter([SampleColumns.of_samples(samples[a:a + 7]) for a in range(0, len(samples), 7)]) if columns else iter(samples)
    run = offline.run_blocks(params, given_samples, t_start_s=t0, n_ticks=n_ticks, arrival_offset_s=offset, block_ticks=block, compiled=compiled)
    got = []
    for b in run:
        got += list(zip(b.t.tolist(), map(tuple, b.ref.tolist()), b.stale.tolist(), b.rejected.tolist(), b.playout.tolist(), b.latest))
    assert got == want
    assert run.state.resampler == resampler


@pytest.mark.parametrize("compiled", LOOPS)
def test_a_fast_source_grows_the_playout_window_and_gives_feed_steps_ticks(compiled):
    """1000 Hz for 3 s: the 2 s window holds more offsets than the array's first length."""
    params = CueingParams()
    samples = [MotionSample(k / 1000.0, (0.001 * k, 0.0, -9.8), (0.0, 0.01, 0.0)) for k in range(3000)]
    n_ticks = 300
    want, resampler = _reference_feed(params, samples, 0.0, n_ticks, 0.0)
    run = offline.run_blocks(params, iter(samples), t_start_s=0.0, n_ticks=n_ticks, compiled=compiled)
    got = [row for b in run for row in zip(b.t.tolist(), map(tuple, b.ref.tolist()), b.stale.tolist(), b.rejected.tolist(), b.playout.tolist(), b.latest)]
    assert got == want
    assert run.state.resampler == resampler and len(resampler.observed) > ra.OBSERVED_CAPACITY // 2


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.sampled_from((0.0, 0.01, 0.02, -0.01, 0.013, 0.5)) | st.floats(-1.0, 1.0), min_size=1, max_size=80),
       window=st.integers(1, 40), q=st.sampled_from((0.5, 0.9, 0.95, 0.99, 1.0)) | st.floats(0.5, 1.0))
def test_the_array_window_kept_in_order_gives_the_resamplers_quantile_as_it_slides(values, window, q):
    # values arrive one by one and leave ``window`` later (with repeats): the ranked window is the
    # sliding window sorted, and its quantile the resampler's
    ranked = np.zeros(len(values) + 1)
    for i, v in enumerate(values):
        n = min(i, window)
        if i >= window:
            ra._unrank(ranked, n, values[i - window])
            n -= 1
        ra._rank(ranked, n, v)
        live = values[max(0, i + 1 - window):i + 1]
        assert ranked[:len(live)].tolist() == sorted(live)
        assert ra._quantile(ranked, len(live), q) == rs._quantile(tuple(sorted(live)), q)


def _compiled(func):
    from cueing.compiled import compile_chain_function

    return compile_chain_function(func)


AHEAD = [pytest.param(_compiled, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(lambda f: f, id="python")]


@pytest.mark.parametrize("how", AHEAD)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=streams(), params=PARAMS, window=st.sampled_from((0.05, 0.3, 1.07)), n_ticks=st.sampled_from((1, 30, 100)))
def test_reading_ahead_on_the_arrays_gives_presented_aheads_rows_bit_for_bit(how, stream, params, window, n_ticks):
    presented_ahead, copy_into = how(ra.presented_ahead), how(ra.copy_into)
    p = ra.read_params(params)
    state = rs.ResamplerState()
    arrays = ra.of_state(state)
    dt_ns = round(params.dt_s * 1e9)
    out = np.empty((n_ticks, 7))
    for at, (t_tick, row) in enumerate(stream):
        state = rs.push(state, t_tick, row, params)
        ra.push(p, arrays, t_tick, np.array(row))
        future = [r for _, r in stream[at + 1:] if r.t_s <= row.t_s + window]
        want = rs.presented_ahead(state, t_tick, params.dt_s, n_ticks, future, params.resampler, params)
        scratch = ra.of_state(rs.ResamplerState(), 4 * (len(state.observed) + len(future)) + 2)
        copy_into(ra.of_state(state) if at % 2 else arrays, scratch)  # the state converted, or the arrays pushed along
        rows = np.array(future, dtype=float).reshape(len(future), 7)
        k = presented_ahead(p, scratch, round(t_tick * 1e9), dt_ns, n_ticks, rows, out)
        assert [tuple(r) for r in out[:k].tolist()] == [tuple(r) for r in want]
    assert ra.to_state(arrays) == state


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=sample_streams(), params=PARAMS, window=st.integers(0, 40), handed=st.lists(st.sampled_from(("slice", "slice", "slice", "copies", "tuple", "skip")), min_size=1, max_size=400))
def test_the_ahead_arrays_follow_the_feeds_state_and_give_each_previews_rows(samples, params, window, handed):
    # each tick: the feed takes the samples due, and the rest of the next `window` are handed
    # ahead: as a slice of the same objects (as the sources hand them), as equal copies, as a
    # tuple, or not at all (a causal or stale tick: the arrays then no longer follow the state)
    ahead = ra.AheadArrays(100)
    p = ra.read_params(params)
    resampler, latest = rs.ResamplerState(), None
    t0 = samples[0].t_s
    i = 0
    for k in range(len(handed)):
        t = t0 + k * params.dt_s
        j = i
        while j < len(samples) and samples[j].t_s <= t + 1e-9:
            j += 1
        before = resampler
        resampler, latest, _, _ = feed_step(params, resampler, latest, t, samples[i:j])
        how = handed[k]
        preview = samples[j:j + window]
        preview = {"slice": preview, "copies": [MotionSample(s.t_s, s.specific_force_body_mps2, s.omega_body_radps) for s in preview], "tuple": tuple(preview)}.get(how)
        if preview is not None:
            arrived, followed = ahead.follow(before, samples[i:j], resampler)
            assert followed or k == 0 or handed[k - 1] == "skip"  # the arrays follow from tick to tick
            rows = ahead.rows(preview)
            for row in arrived:
                ra.push(p, ahead.arrays, t, row)
            assert ra.to_state(ahead.arrays) == resampler
            assert [tuple(r) for r in rows.tolist()] == [tuple(MotionRow.of(s)) for s in preview]
            scratch, memo = ahead.scratch(len(preview))
            assert scratch.observed.shape[0] >= 2 * (len(resampler.observed) + len(preview)) + 2 and memo.rows.shape[0] >= len(preview)
        i = j
