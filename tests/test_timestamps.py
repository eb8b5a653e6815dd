"""aircraft.timestamps: the one trustworthy-clock stage of every reader (pure, no clocks)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aircraft import timestamps as ts

P = ts.DEFAULT_CLOCK


def run(stamps, params=P):
    state, verdicts = ts.ClockState(), []
    for t in stamps:
        state, v = ts.step(params, state, t)
        verdicts.append(v)
    return state, verdicts


def grid(n, dt=0.02, t0=0.0):
    return [t0 + i * dt for i in range(n)]


def test_a_steady_stream_is_accepted_and_its_period_learnt():
    state, verdicts = run(grid(200))
    assert all(v.reason == ts.ACCEPT for v in verdicts)
    assert state.period_s == pytest.approx(0.02)
    assert ts.jump_bound_s(P, state) == pytest.approx(P.min_jump_s)


def test_one_stamp_an_hour_ahead_is_rejected_and_the_stream_goes_on():
    stamps = grid(100)
    stamps[50] += 3600.0
    state, verdicts = run(stamps)
    assert verdicts[50].reason == ts.PENDING_JUMP and not verdicts[50].accepted
    assert all(v.accepted for i, v in enumerate(verdicts) if i != 50)
    assert state.last_s == pytest.approx(stamps[-1])
    assert state.count(ts.PENDING_JUMP) == 1 and state.outliers == 1


def test_a_genuine_gap_is_confirmed_by_the_samples_that_follow():
    stamps = grid(100) + grid(100, t0=60.0)
    state, verdicts = run(stamps)
    reasons = [v.reason for v in verdicts[100:]]
    assert reasons[: P.confirm_n - 1] == [ts.PENDING_JUMP] * (P.confirm_n - 1)
    # confirmed once confirm_n samples span confirm_s
    k = next(i for i, r in enumerate(reasons) if r == ts.GAP)
    assert (k) * 0.02 >= P.confirm_s - 1e-9 and k + 1 >= P.confirm_n
    assert all(r == ts.ACCEPT for r in reasons[k + 1 :])
    assert state.last_s == pytest.approx(stamps[-1])


def test_a_reboot_is_a_new_epoch_only_once_confirmed():
    stamps = grid(200, t0=100.0) + grid(100, t0=0.5)
    _, verdicts = run(stamps)
    reasons = [v.reason for v in verdicts[200:]]
    assert ts.EPOCH in reasons
    k = reasons.index(ts.EPOCH)
    assert set(reasons[:k]) == {ts.PENDING_BACK}
    assert k * 0.02 >= P.confirm_s - 1e-9


def test_a_block_of_late_messages_interleaved_with_the_live_line_never_takes_over():
    stamps = []
    for i in range(300):  # a second sender with a clock 50 s behind, interleaved
        stamps += [10.0 + 0.02 * i, -40.0 + 0.02 * i]
    state, verdicts = run(stamps)
    assert all(v.accepted for v in verdicts[0::2])
    assert not any(v.accepted for v in verdicts[1::2])
    assert state.last_s == pytest.approx(stamps[-2])


def test_a_second_clock_ahead_interleaved_never_takes_over():
    stamps = []
    for i in range(300):
        stamps += [10.0 + 0.02 * i, 3610.0 + 0.02 * i]
    _, verdicts = run(stamps)
    assert all(v.accepted for v in verdicts[0::2])
    assert {v.reason for v in verdicts[1::2]} == {ts.PENDING_JUMP}


def test_a_first_outlier_is_replaced_by_the_stream_that_follows():
    stamps = [10.0] + grid(499, t0=0.02)
    _, verdicts = run(stamps)
    replace = [i for i, v in enumerate(verdicts) if v.reason == ts.REPLACE]
    assert len(replace) == 1
    v = verdicts[replace[0]]
    assert v.retract == 1 and v.adopt == P.confirm_n - 1
    clean = ts.clean_times(stamps)
    assert clean.keep[0] is False and all(clean.keep[1:])
    assert clean.t_out_s[1:] == tuple(stamps[1:])
    assert clean.rejected == 1 and clean.outliers == 1 and clean.epochs == 1


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 1e308, -1e308, 1e12])
def test_non_finite_and_absurd_stamps_are_rejected_without_overflow(bad):
    stamps = grid(50)
    stamps[20] = bad
    state, verdicts = run(stamps)
    assert verdicts[20].reason in (ts.NONFINITE, ts.ABSURD)
    assert all(v.accepted for i, v in enumerate(verdicts) if i != 20)
    assert state.period_s == pytest.approx(0.02, rel=0.05)  # the step over the hole counts once


def test_clean_times_shifts_a_reboot_so_output_time_keeps_increasing_and_keeps_the_held_samples():
    stamps = grid(100, t0=100.0) + grid(100, t0=0.0)
    clean = ts.clean_times(stamps)
    assert all(clean.keep)  # the samples held while the reboot was unconfirmed are adopted
    out = clean.t_out_s
    assert all(b > a for a, b in zip(out, out[1:]))
    assert clean.epochs == 2
    assert out[100] - out[99] == pytest.approx(0.02)


def test_a_young_line_keeps_its_samples_that_come_before_the_line_replacing_its_outlier():
    # 4 Hz: a stamp 5 s ahead is within the jump bound before the rate is known, so it is
    # accepted; the stream going on from before it replaces it, not the two good samples before
    stamps = [5.0, 5.25, 10.5] + grid(20, dt=0.25, t0=5.75)
    clean = ts.clean_times(stamps)
    assert clean.keep == (True, True, False) + (True,) * 20


def test_the_clock_parameters_are_validated():
    with pytest.raises(ValueError, match="confirm_n"):
        ts.ClockParams(confirm_n=2.5)
    with pytest.raises(ValueError, match="min_jump_s"):
        ts.ClockParams(min_jump_s=math.nan)
    with pytest.raises(ValueError, match="confirm_s"):
        ts.ClockParams(confirm_s=-1.0)


def test_the_stage_is_pure_the_same_input_state_gives_the_same_output():
    s0, _ = run(grid(30))
    a = ts.step(P, s0, 123.0)
    b = ts.step(P, s0, 123.0)
    assert a == b
    with pytest.raises(Exception):
        s0.last_s = 1.0  # frozen


# ---------------------------------------------------------------------------------------------
# generated spikes
# ---------------------------------------------------------------------------------------------
spike_values = st.one_of(
    st.floats(min_value=30.0, max_value=1e9),  # ahead by more than 100 periods, up to decades
    st.floats(min_value=-1e9, max_value=-30.0),  # behind
    st.sampled_from([math.inf, -math.inf, math.nan, 1e308, -1e308, 5.04403158313e11]),
)


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(60, 400),
    dt=st.sampled_from([0.004, 0.01, 0.02, 0.25]),
    spikes=st.lists(st.tuples(st.integers(0, 10_000), spike_values), min_size=1, max_size=4),
)
def test_isolated_spikes_anywhere_are_the_only_rejections_and_the_span_is_the_real_one(n, dt, spikes):
    stamps = grid(n, dt=dt, t0=5.0)
    hit = set()
    for pos, d in spikes:
        i = pos % n
        if any(abs(i - j) < 2 for j in hit):
            continue  # isolated spikes (a run of confirm_n of them is a genuine jump)
        hit.add(i)
        stamps[i] = stamps[i] + d if math.isfinite(d) and abs(d) < 1e12 else d
    clean = ts.clean_times(stamps)
    dropped = {i for i, k in enumerate(clean.keep) if not k}
    assert dropped == hit
    kept = [t for t, k in zip(clean.t_out_s, clean.keep) if k]
    assert all(b > a for a, b in zip(kept, kept[1:]))
    assert kept[-1] - kept[0] <= (n - 1) * dt + 1e-6


@settings(max_examples=100, deadline=None)
@given(first=st.floats(min_value=3.0, max_value=1e7), n=st.integers(20, 300))
def test_a_first_outlier_ahead_of_any_size_loses_only_itself(first, n):
    stamps = [first] + grid(n, dt=0.02, t0=0.02)
    clean = ts.clean_times(stamps)
    assert clean.keep == (False,) + (True,) * n


#: a stamp step: on time (jittered), a duplicate, late, a spike ahead, a reboot, a gap
_STEPS = st.one_of(
    st.floats(0.005, 0.05), st.floats(0.005, 0.05), st.floats(0.005, 0.05), st.floats(0.005, 0.05),
    st.just(0.0), st.floats(-0.5, -0.001), st.floats(3.0, 1e6), st.floats(-1e4, -2.0), st.floats(1.9, 2.1),
)


@st.composite
def _stamp_columns(draw):
    n = draw(st.integers(1, 300))
    t, out = draw(st.floats(-1e3, 1e6)), []
    for step in draw(st.lists(_STEPS, min_size=n, max_size=n)):
        t += step
        spike = draw(st.sampled_from((0.0,) * 12 + (1e7, -50.0, 3.0)))  # one stamp off the line, the next back on it
        out.append(t + spike)
    return out


@settings(max_examples=300, deadline=None)
@given(stamps=_stamp_columns(), run_len=st.sampled_from((1, 3, 64, 1000)))
def test_runs_pushed_at_once_give_the_per_stamp_verdicts_state_and_output_times(stamps, run_len):
    import numpy as np

    one = ts.TimeCleaner()
    want = [pair for i, t in enumerate(stamps) for pair in one.push(i, t)] + one.finish()
    cleaner, got, i = ts.TimeCleaner(), [], 0
    arr = np.array(stamps)
    while i < len(stamps):
        out = cleaner.push_run(arr[i:i + run_len])
        if len(out):
            got += list(zip(range(i, i + len(out)), out.tolist()))
            i += len(out)
            continue
        got += cleaner.push(i, stamps[i])
        i += 1
    got += cleaner.finish()
    assert cleaner.state == one.state and cleaner.reasons == one.reasons and cleaner.epochs == one.epochs
    assert got == want


def test_a_settled_line_takes_a_run_at_once_and_stops_at_the_first_stamp_off_it():
    import numpy as np

    cleaner = ts.TimeCleaner()
    for i, t in enumerate(grid(10)):
        cleaner.push(i, t)
    assert cleaner.settled
    stamps = np.array(grid(20, t0=0.2) + [0.2 + 19 * 0.02] + grid(5, t0=0.7))  # a duplicate after 20
    assert cleaner.push_run(stamps).tolist() == grid(20, t0=0.2)
    assert len(cleaner.push_run(stamps[20:])) == 0  # the duplicate: push it on its own
