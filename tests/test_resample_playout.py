"""The resampler's playout buffer on synthetic arrival sequences (deterministic: the loop's tick
times and each sample's arrival tick are given, nothing runs in real time)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cueing import resample as rs
from cueing.params import DEFAULT_PARAMS, ParamsError
from cueing.pipeline import simulate
from cueing.resample import MotionRow
from cueing.types import MotionSample

DT = DEFAULT_PARAMS.dt_s


def drive(params, mode, times, arrivals, t_end):
    """Tick every 10 ms from 0 to ``t_end``; each sample (source time ``times[i]``, value
    sin(times[i])) is pushed at the first tick at or after ``arrivals[i]``. Per tick: (tick time,
    playout delay, source time of the reference read, its value)."""
    state = rs.ResamplerState()
    out = []
    i, n = 0, len(times)
    for k in range(int(round(t_end / DT)) + 1):
        t = k * DT
        while i < n and arrivals[i] <= t + 1e-9:
            state = rs.push(state, t, MotionRow(times[i], math.sin(times[i]), 0.0, -9.8, 0.0, 0.0, 0.0), params)
            i += 1
        _, row = rs.read(state, t, mode, params)
        out.append((t, rs.playout_delay(state, t, params), None if row is None else row.t_s, None if row is None else row.fx_mps2))
    return out


def bursty_arrivals(times, burst_s, transport_s=0.001):
    return [math.ceil(t / burst_s - 1e-9) * burst_s + transport_s for t in times]


@settings(max_examples=25, deadline=None)
@given(rate_hz=st.sampled_from([30.0, 50.0, 100.0]), seed=st.integers(0, 2**31 - 1), transport_ms=st.floats(0.5, 5.0))
def test_a_smooth_link_adds_no_playout_delay(rate_hz, seed, transport_ms):
    rng = np.random.default_rng(seed)
    times = list(np.arange(0.0, 6.0, 1.0 / rate_hz))
    arrivals = [t + transport_ms * 1e-3 + rng.uniform(0.0, 0.001) for t in times]  # 1 ms of jitter
    out = drive(DEFAULT_PARAMS, "linear", times, arrivals, 6.0)
    assert max(d for _, d, _, _ in out) == 0.0


@settings(max_examples=20, deadline=None)
@given(burst_s=st.floats(0.1, 0.45), rate_hz=st.sampled_from([30.0, 50.0]), mode=st.sampled_from(["hold", "linear", "extrapolate"]))
def test_a_bursty_link_waits_for_its_bursts_so_the_reference_moves_on_every_tick_between_them(burst_s, rate_hz, mode):
    times = list(np.arange(0.0, 12.0, 1.0 / rate_hz))
    out = drive(DEFAULT_PARAMS, mode, times, bursty_arrivals(times, burst_s), 12.0)
    settled = [o for o in out if o[0] >= 6.0]
    delays = [d for _, d, _, _ in settled]
    # the delay covers the burst's lateness (its 95th percentile: within a sample or two) less the
    # tick grid's own, and is no more than that
    assert burst_s - 2.0 / rate_hz - 2 * DT <= min(delays) <= max(delays) <= burst_s + DT
    ref_t = np.array([r for _, _, r, _ in settled])
    steps = np.diff(ref_t)
    assert steps.min() >= -1e-12  # source time never runs back
    # at a burst's edge a wait of a sample or two (the lateness beyond the 95th percentile), never a burst's
    assert steps.max() <= 2.0 / rate_hz + 2 * DT + 1e-9
    if mode != "hold":  # and otherwise moving on every tick (hold: the source's own staircase)
        assert np.mean(steps > 0) >= 0.95


def test_without_the_buffer_the_same_bursty_link_leaves_the_reference_standing_between_bursts():
    times = list(np.arange(0.0, 12.0, 1.0 / 50.0))
    out = drive(DEFAULT_PARAMS.replace(playout_max_s=0.0), "linear", times, bursty_arrivals(times, 0.4), 12.0)
    steps = np.diff([r for t, _, r, _ in out if t >= 6.0])
    assert np.mean(steps == 0) > 0.5  # the staircase the buffer removes


@settings(max_examples=15, deadline=None)
@given(bound_s=st.floats(0.05, 0.4), burst_s=st.floats(0.2, 1.0))
def test_the_delay_never_exceeds_playout_max_s(bound_s, burst_s):
    params = DEFAULT_PARAMS.replace(playout_max_s=bound_s, stale_timeout_s=2.0)
    times = list(np.arange(0.0, 10.0, 0.02))
    out = drive(params, "linear", times, bursty_arrivals(times, burst_s), 10.0)
    assert max(d for _, d, _, _ in out) <= bound_s + 1e-12


def test_a_step_in_jitter_grows_the_delay_fast_and_shrinks_it_slowly():
    params = DEFAULT_PARAMS
    times = list(np.arange(0.0, 30.0, 0.02))
    # smooth until 4 s, bursts of 0.3 s until 10 s, smooth again
    arrivals = [t + 0.001 if (t < 4.0 or t >= 10.0) else math.ceil(t / 0.3 - 1e-9) * 0.3 + 0.001 for t in times]
    out = drive(params, "linear", times, arrivals, 30.0)
    t = np.array([o[0] for o in out])
    d = np.array([o[1] for o in out])
    assert d[t < 4.0].max() == 0.0
    rate = np.diff(d) / DT
    assert rate.max() <= rs.PLAYOUT_GROW_PER_S + 1e-9  # never a jump (a jump back would replay cues)
    grown = t[np.argmax(d >= 0.2)]
    assert 4.0 < grown < 5.0  # about 0.2 s / 0.5 s/s after the first late burst
    assert d[(t >= 10.0) & (t < 10.0 + params.playout_window_s)].min() >= 0.2  # the window still remembers
    assert rate.min() >= -params.playout_shrink_per_s - 1e-9  # shrinking slowly
    assert d[t >= 12.5].max() < d[t >= 12.0].max()  # ...but shrinking
    assert d[-1] < 0.05


def test_the_reference_time_never_runs_back_while_the_delay_grows():
    times = list(np.arange(0.0, 8.0, 0.02))
    arrivals = [t + 0.001 if t < 3.0 else math.ceil(t / 0.4 - 1e-9) * 0.4 + 0.001 for t in times]
    for mode in ("hold", "linear", "extrapolate"):
        ref_t = [r for _, _, r, _ in drive(DEFAULT_PARAMS, mode, times, arrivals, 8.0) if r is not None]
        assert min(np.diff(ref_t)) >= -1e-12, mode


def test_a_backlog_at_start_or_after_a_stall_is_not_jitter():
    times = list(np.arange(0.0, 6.0, 0.02))
    # the first second queued up and handed over at once, then a smooth link; a 1 s stall at 3 s
    arrivals = [1.0 if t < 1.0 else (4.0 if 3.0 <= t < 4.0 else t + 0.001) for t in times]
    out = drive(DEFAULT_PARAMS, "linear", times, arrivals, 6.0)
    assert max(d for _, d, _, _ in out) == 0.0


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rate_hz=st.floats(10.0, 120.0))
def test_an_offline_run_adds_no_playout_delay_and_equals_a_run_without_the_buffer(seed, rate_hz):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 8.0, int(8 * rate_hz)))
    samples = [MotionSample(float(x), (float(np.sin(3 * x)), 0.1, -9.8), (0.0, 0.02 * float(np.cos(x)), 0.0)) for x in t]
    _, with_buffer = simulate(DEFAULT_PARAMS, samples)
    _, without = simulate(DEFAULT_PARAMS.replace(playout_max_s=0.0), samples)
    assert all(f.playout_delay_s == 0.0 for f in with_buffer)
    assert with_buffer == without


def test_the_pipeline_frames_carry_the_playout_delay_of_a_bursty_feed():
    from cueing.pipeline import Pipeline

    pipe = Pipeline(DEFAULT_PARAMS)
    times = list(np.arange(0.0, 6.0, 0.02))
    arrivals = bursty_arrivals(times, 0.4)
    i = 0
    frames = []
    for k in range(600):
        tick = k * DT
        batch = []
        while i < len(times) and arrivals[i] <= tick + 1e-9:
            batch.append(MotionSample(times[i], (math.sin(times[i]), 0.0, -9.8), (0.0, 0.0, 0.0)))
            i += 1
        frames.append(pipe.step(tick, batch))
    assert 0.3 <= frames[-1].playout_delay_s <= 0.4


@pytest.mark.parametrize("field,value", [("playout_max_s", -0.1), ("playout_max_s", 5.0), ("playout_quantile", 0.2), ("playout_window_s", 0.0), ("playout_shrink_per_s", 0.0)])
def test_playout_parameters_out_of_range_are_refused_naming_the_field(field, value):
    with pytest.raises(ParamsError, match=field):
        DEFAULT_PARAMS.replace(**{field: value})


@settings(max_examples=30, deadline=None)
@given(rate_hz=st.sampled_from([30.0, 250.0, 1000.0]), seed=st.integers(0, 2**31 - 1), jitter_ms=st.floats(0.0, 40.0), window_s=st.floats(0.1, 3.0))
def test_the_playout_window_is_kept_in_order_as_it_slides(rate_hz, seed, jitter_ms, window_s):
    # the quantile is read off the window kept in order (no sort per push): after every push the
    # ranked offsets are the window's, sorted, as the window slides and repeats values
    params = DEFAULT_PARAMS.replace(playout_window_s=window_s)
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 4.0, 1.0 / rate_hz)
    arrivals = times + rng.uniform(0.0, jitter_ms * 1e-3, times.size).round(3)  # rounded: equal offsets recur
    state, i = rs.ResamplerState(), 0
    for k in range(int(4.0 / DT) + 5):
        t = k * DT
        while i < times.size and arrivals[i] <= t + 1e-9:
            state = rs.push(state, t, MotionRow(float(times[i]), 0.0, 0.0, -9.8, 0.0, 0.0, 0.0), params)
            i += 1
            assert state.observed_ranked == tuple(sorted(state.observed))
    assert len(state.observed) > 0
