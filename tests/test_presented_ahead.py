"""The MPC's preview is the reference the resampler will present at the coming ticks
(:func:`cueing.resample.presented_ahead`). Its stage form (:func:`presented_ahead_step`) reuses
the last tick's prediction where it still holds; these tests hold the two equal on generated
streams, and check that the reuse happens on an ordinary offline stream."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cueing import resample as rs
from cueing.params import DEFAULT_PARAMS
from cueing.resample import MotionRow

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


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    periods=st.lists(st.floats(0.02, 0.05), min_size=20, max_size=60),
    late=st.lists(st.floats(0.0, 0.06), min_size=60, max_size=60),
    gap_at=st.integers(0, 59),
    gap_s=st.sampled_from([0.0, 0.3, 2.5]),
    window_s=st.sampled_from([0.05, 0.3, 1.07]),
)
def test_the_reused_prediction_is_exactly_the_direct_one_on_jittered_streams(periods, late, gap_at, gap_s, window_s):
    times, t = [], 0.013
    for j, p in enumerate(periods):
        t += p + (gap_s if j == gap_at else 0.0)
        times.append(t)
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
