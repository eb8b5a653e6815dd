"""The array form of :mod:`cueing.resample`: the same resampler (playout buffer, resyncs,
rejections, period estimate, the offset's drift creep), its state in flat arrays, so that a
loop over many ticks compiles (numba: :mod:`cueing.offline` runs it so) and runs without one
Python object per sample.

:class:`ResamplerArrays` holds the state: ``rows`` (the buffered samples, :class:`MotionRow`'s
seven fields a row, at most :data:`~cueing.resample.MAX_ROWS` + 1 of them, a window that slides
along an array of twice that), ``observed`` (the playout window's observed offsets and their
arrival ticks, a window that slides likewise; :func:`room` says when it must grow) and
``scalars`` (the rest, at the ``S_*`` indices; NaN stands for None). :func:`push` and
:func:`read` are :func:`cueing.resample.push` and :func:`~cueing.resample.read` step for step,
writing the state in place, and :func:`presented_ahead` is
:func:`cueing.resample.presented_ahead` (on a copy: :func:`copied`, or :func:`copy_into` an
array already there); :func:`of_state` and :func:`to_state` convert from and to
:class:`~cueing.resample.ResamplerState`. ``tests/test_resample_arrays.py`` holds the two forms
equal, bit for bit, on generated streams. :class:`AheadArrays` keeps what a live tick's
reading ahead runs on (the live loop's MPC preview, :mod:`cueing.live`) from tick to tick at the
cost of what changed.

``min`` and ``max`` are spelled out (:func:`_min`, :func:`_max`) as Python's are (the first
argument unless the second is strictly beyond it), so compiled code picks the same zero's sign.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np

from .resample import DEFAULT_PERIOD_S, DRIFT_PER_S, MAX_ROWS, PLAYOUT_GROW_PER_S, PLAYOUT_SLACK_S, RESYNC_GAP_S, MotionRow, ResamplerState

#: the indices into :attr:`ResamplerArrays.scalars` (NaN: None)
S_ROWS_HEAD, S_ROWS_N, S_OFFSET, S_PERIOD, S_LAST_ARRIVAL, S_REJECTED, S_RESYNCS = 0, 1, 2, 3, 4, 5, 6
S_OBS_HEAD, S_OBS_N, S_PLAYOUT, S_TARGET, S_BACKLOG = 7, 8, 9, 10, 11
N_SCALARS = 12
#: the rows array's length: the most rows a push holds (MAX_ROWS + 1), twice (the window slides)
ROWS_CAPACITY = 2 * (MAX_ROWS + 1)
#: the observed window's first length (it grows when a run needs more: :func:`room`)
OBSERVED_CAPACITY = 1024

#: the resampler modes, by code (:attr:`ReadParams.mode`)
MODES = ("hold", "linear", "extrapolate")
HOLD, LINEAR, EXTRAPOLATE = 0, 1, 2


class ReadParams(NamedTuple):
    """The parameters :func:`push` and :func:`read` use (of a :class:`~cueing.params.CueingParams`):
    ``playout`` whether the playout buffer is on (``playout_max_s > 0``), the mode's code
    (:data:`MODES`)."""

    playout: bool
    mode: int
    dt_s: float
    stale_timeout_s: float
    playout_window_s: float
    playout_quantile: float
    playout_max_s: float
    playout_shrink_per_s: float


def read_params(params) -> ReadParams:
    """The :class:`ReadParams` of a :class:`~cueing.params.CueingParams`."""
    if params.resampler not in MODES:
        raise ValueError(f"unknown resampler mode {params.resampler!r}")
    return ReadParams(params.playout_max_s > 0.0, MODES.index(params.resampler), float(params.dt_s), float(params.stale_timeout_s),
                      float(params.playout_window_s), float(params.playout_quantile), float(params.playout_max_s), float(params.playout_shrink_per_s))


class ResamplerArrays(NamedTuple):
    """The resampler's state as arrays (module doc): written in place by :func:`push`."""

    rows: np.ndarray  # (ROWS_CAPACITY, 7)
    observed: np.ndarray  # (capacity, 2): observed offset t_tick - t_source, arrival tick
    scalars: np.ndarray  # (N_SCALARS,)
    ranked: np.ndarray  # (capacity,): the window's observed offsets in ascending order, the first S_OBS_N


def _none(v) -> float:
    return math.nan if v is None else float(v)


def _some(v: float):
    return None if v != v else v


def of_state(state: ResamplerState, observed_capacity: int = OBSERVED_CAPACITY) -> ResamplerArrays:
    """The arrays of a :class:`~cueing.resample.ResamplerState`."""
    n, n_obs = len(state.rows), len(state.observed)
    rows = np.zeros((ROWS_CAPACITY, 7))
    if n:  # (np.fromiter: numpy's reading of nested sequences costs ten times as much)
        rows[:n] = np.fromiter(itertools.chain.from_iterable(state.rows), float, 7 * n).reshape(n, 7)
    observed = np.zeros((max(observed_capacity, 2 * n_obs + 2), 2))
    if n_obs:
        observed[:n_obs] = np.fromiter(itertools.chain(state.observed, state.observed_ticks), float, 2 * n_obs).reshape(2, n_obs).T
    s = np.zeros(N_SCALARS)
    s[S_ROWS_N] = len(state.rows)
    s[S_OFFSET], s[S_PERIOD], s[S_LAST_ARRIVAL] = _none(state.offset_s), state.period_s, _none(state.last_arrival_tick_s)
    s[S_REJECTED], s[S_RESYNCS], s[S_OBS_N] = state.rejected, state.resyncs, n_obs
    s[S_PLAYOUT], s[S_TARGET], s[S_BACKLOG] = state.playout_s, state.playout_target_s, _none(state.backlog_tick_s)
    ranked = np.zeros(observed.shape[0])
    ranked[:n_obs] = np.sort(np.asarray(state.observed, dtype=float))
    return ResamplerArrays(rows, observed, s, ranked)


def to_state(st: ResamplerArrays) -> ResamplerState:
    """The :class:`~cueing.resample.ResamplerState` of the arrays (equal to the one
    :func:`cueing.resample.push` would have made)."""
    s = st.scalars.tolist()
    h, n = int(s[S_ROWS_HEAD]), int(s[S_ROWS_N])
    oh, on = int(s[S_OBS_HEAD]), int(s[S_OBS_N])
    new = tuple.__new__
    rows = tuple(new(MotionRow, r) for r in st.rows[h:h + n].tolist())
    obs = st.observed[oh:oh + on]
    return ResamplerState(rows, _some(s[S_OFFSET]), s[S_PERIOD], _some(s[S_LAST_ARRIVAL]), int(s[S_REJECTED]), int(s[S_RESYNCS]),
                          tuple(obs[:, 0].tolist()), tuple(obs[:, 1].tolist()), s[S_PLAYOUT], s[S_TARGET], _some(s[S_BACKLOG]),
                          tuple(st.ranked[:on].tolist()))


def copied(st: ResamplerArrays) -> ResamplerArrays:
    """An independent copy (to push rows known ahead of their arrival, as a preview does)."""
    return ResamplerArrays(st.rows.copy(), st.observed.copy(), st.scalars.copy(), st.ranked.copy())


def copy_into(src: ResamplerArrays, dst: ResamplerArrays) -> None:
    """``dst`` takes ``src``'s state (in place, nothing allocated: what compiled code copies a
    state with for a reading ahead), its windows at the start of its arrays; they must hold the
    windows (``dst`` of :data:`ROWS_CAPACITY` rows takes any state's rows)."""
    s, d = src.scalars, dst.scalars
    h, n = int(s[S_ROWS_HEAD]), int(s[S_ROWS_N])
    dst.rows[:n] = src.rows[h:h + n]
    oh, on = int(s[S_OBS_HEAD]), int(s[S_OBS_N])
    dst.observed[:on] = src.observed[oh:oh + on]
    dst.ranked[:on] = src.ranked[:on]
    d[:] = s
    d[S_ROWS_HEAD], d[S_OBS_HEAD] = 0.0, 0.0


def room(st: ResamplerArrays, n: int) -> bool:
    """Whether ``n`` more pushes fit the observed window's array (else grow it: :func:`grown`)."""
    return st.scalars[S_OBS_N] + n <= st.observed.shape[0] // 2


def grown(st: ResamplerArrays, n: int) -> ResamplerArrays:
    """The state with an observed window's array that takes ``n`` more pushes (:func:`room`)."""
    s = st.scalars
    h, k = int(s[S_OBS_HEAD]), int(s[S_OBS_N])
    observed = np.zeros((4 * (k + n) + 2, 2))
    observed[:k] = st.observed[h:h + k]
    ranked = np.zeros(observed.shape[0])
    ranked[:k] = st.ranked[:k]
    s[S_OBS_HEAD] = 0
    return ResamplerArrays(st.rows, observed, s, ranked)


def _min(a: float, b: float) -> float:
    return b if b < a else a


def _max(a: float, b: float) -> float:
    return b if b > a else a


def _bisect_right(a: np.ndarray, col: int, lo: int, hi: int, x: float) -> int:
    """The first index in ``[lo, hi)`` whose ``a[i, col]`` is beyond ``x`` (``hi`` if none), as an
    offset from ``lo`` (``bisect.bisect_right`` of the window)."""
    start = lo
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid, col]:
            hi = mid
        else:
            lo = mid + 1
    return lo - start


def playout_delay(p: ReadParams, st: ResamplerArrays, t_tick_s: float) -> float:
    """:func:`cueing.resample.playout_delay` (with the parameters)."""
    s = st.scalars
    d, target = s[S_PLAYOUT], s[S_TARGET]
    if d == target:
        return d
    since = t_tick_s - s[S_LAST_ARRIVAL]
    if target > d:
        return _min(target, d + PLAYOUT_GROW_PER_S * since)
    return _max(target, d - p.playout_shrink_per_s * since)


def _quantile(ranked: np.ndarray, n: int, q: float) -> float:
    """:func:`cueing.resample._quantile` of the window's offsets, read off the window kept in
    order (:func:`_rank`, :func:`_unrank`): the same order statistic without a sort per push (a
    1000 Hz source holds 2000 offsets in its window)."""
    return ranked[max(0, math.ceil(q * n) - 1)]


def _rank(ranked: np.ndarray, n: int, v: float) -> None:
    """Insert ``v`` into the ``n`` ordered values of ``ranked`` (after any equal to it)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if ranked[mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    ranked[lo + 1:n + 1] = ranked[lo:n]
    ranked[lo] = v


def _unrank(ranked: np.ndarray, n: int, v: float) -> None:
    """Remove one value equal to ``v`` from the ``n`` ordered values of ``ranked``."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if ranked[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    if lo < n and ranked[lo] == v:
        ranked[lo:n - 1] = ranked[lo + 1:n]


def _slot(a: np.ndarray, s: np.ndarray, head_at: int, n_at: int) -> int:
    """The index of a new last row of a sliding window of ``a`` (the window moved to the array's
    start when it reaches the end), counted in."""
    h, n = int(s[head_at]), int(s[n_at])
    if h + n == a.shape[0]:
        a[:n] = a[h:h + n].copy()
        h = 0
        s[head_at] = 0.0
    s[n_at] = n + 1
    return h + n


def push(p: ReadParams, st: ResamplerArrays, t_tick_s: float, row: np.ndarray) -> bool:
    """:func:`cueing.resample.push` of ``row`` (7 floats: :class:`MotionRow`'s fields) at tick
    ``t_tick_s``, in place; False when the row is rejected (its time does not advance)."""
    rows, obs, s, ranked = st.rows, st.observed, st.scalars, st.ranked
    t_row = row[0]
    period = s[S_PERIOD]
    offset_reset = False
    n = int(s[S_ROWS_N])
    offset = s[S_OFFSET]
    if n:
        last_t = rows[int(s[S_ROWS_HEAD]) + n - 1, 0]
        reset = False
        if t_row <= last_t:
            if t_row < last_t - RESYNC_GAP_S:
                reset = True  # source clock restarted (reboot): new epoch
            else:
                s[S_REJECTED] += 1.0
                return False
        elif t_row - last_t > RESYNC_GAP_S:
            reset = True
        else:
            gap = t_row - last_t
            period = gap if n == 1 and period == DEFAULT_PERIOD_S else period + 0.1 * (gap - period)
        if reset:
            s[S_ROWS_HEAD], s[S_ROWS_N], s[S_OBS_HEAD], s[S_OBS_N] = 0.0, 0.0, 0.0, 0.0
            offset = math.nan
            s[S_RESYNCS] += 1.0
            offset_reset = True
    observed = t_tick_s - t_row
    last_arrival = s[S_LAST_ARRIVAL]
    if offset == offset and last_arrival == last_arrival:
        offset += DRIFT_PER_S * (t_tick_s - last_arrival)  # the creep since the last arrival
    if offset != offset or observed < offset:
        offset = observed
    rows[_slot(rows, s, S_ROWS_HEAD, S_ROWS_N)] = row
    playout = target = 0.0
    backlog = s[S_BACKLOG]
    if p.playout:
        playout = playout_delay(p, st, t_tick_s) if last_arrival == last_arrival else 0.0
        if last_arrival != last_arrival or t_tick_s - last_arrival > p.stale_timeout_s or offset_reset:
            backlog = t_tick_s  # what queued up while nothing came (a start, a stall) is not jitter
        oh, on = int(s[S_OBS_HEAD]), int(s[S_OBS_N])
        cut = _bisect_right(obs, 1, oh, oh + on, t_tick_s - p.playout_window_s)  # older than the window
        if cut:
            for c in range(cut):
                _unrank(ranked, on - c, obs[oh + c, 0])
            s[S_OBS_HEAD], s[S_OBS_N] = oh + cut, on - cut
        if t_tick_s != backlog:
            _rank(ranked, int(s[S_OBS_N]), observed)
            i = _slot(obs, s, S_OBS_HEAD, S_OBS_N)
            obs[i, 0], obs[i, 1] = observed, t_tick_s
        on = int(s[S_OBS_N])
        lateness = _quantile(ranked, on, p.playout_quantile) - offset if on else 0.0
        target = _min(p.playout_max_s, _max(0.0, lateness - p.dt_s - PLAYOUT_SLACK_S))
        reach = t_tick_s - offset - playout - 3.0 * period
        h, n = int(s[S_ROWS_HEAD]), int(s[S_ROWS_N])
        keep = _bisect_right(rows, 0, h, h + n, reach) - 1
        start = max(0, min(keep, n - 4), n - MAX_ROWS)
        if start:
            s[S_ROWS_HEAD], s[S_ROWS_N] = h + start, n - start
    else:
        n = int(s[S_ROWS_N])
        if n > 4:
            s[S_ROWS_HEAD], s[S_ROWS_N] = s[S_ROWS_HEAD] + (n - 4), 4.0
    s[S_OFFSET], s[S_PERIOD], s[S_LAST_ARRIVAL] = offset, period, t_tick_s
    s[S_PLAYOUT], s[S_TARGET], s[S_BACKLOG] = playout, target, backlog
    return True


def _lerp(a: np.ndarray, b: np.ndarray, tau: float, out: np.ndarray) -> None:
    span = b[0] - a[0]
    w = (tau - a[0]) / span
    out[0] = tau
    for i in range(1, 7):
        out[i] = a[i] + w * (b[i] - a[i])


def read(p: ReadParams, st: ResamplerArrays, t_tick_s: float, out: np.ndarray) -> bool:
    """:func:`cueing.resample.read` at tick ``t_tick_s``: the reference into ``out`` (7 floats);
    False (``out`` untouched) before the first sample. The state is not changed."""
    rows, s = st.rows, st.scalars
    n = int(s[S_ROWS_N])
    if not n:
        return False
    h = int(s[S_ROWS_HEAD])
    # the offset estimate creeps up since the last arrival (clock drift); reading changes no state
    offset = s[S_OFFSET] + DRIFT_PER_S * _max(0.0, t_tick_s - s[S_LAST_ARRIVAL])
    newest = rows[h + n - 1]
    if n == 1:
        out[:] = newest
        return True
    period = s[S_PERIOD]
    delay = playout_delay(p, st, t_tick_s) if s[S_PLAYOUT] or s[S_TARGET] else 0.0
    if delay:
        _read_delayed(p.mode, rows, h, n, t_tick_s - offset - delay, period, out)
        return True
    if n > 4:  # no delay: read as a four-row buffer always has
        h, n = h + n - 4, 4
    if p.mode == HOLD:
        out[:] = newest
        return True
    tau = t_tick_s - offset
    if p.mode == LINEAR:
        tau -= period
        if tau >= newest[0]:
            out[:] = newest
            return True
        if tau <= rows[h, 0]:
            out[:] = rows[h]
            return True
        for i in range(n - 1, 0, -1):
            if rows[h + i - 1, 0] <= tau:
                _lerp(rows[h + i - 1], rows[h + i], tau, out)
                return True
        out[:] = rows[h]
        return True
    _lerp(rows[h + n - 2], newest, _min(tau, newest[0] + period), out)
    return True


def _read_delayed(mode: int, rows: np.ndarray, h: int, n: int, tau: float, period: float, out: np.ndarray) -> None:
    """:func:`cueing.resample._read_delayed` over the window ``rows[h:h + n]``."""
    if mode == LINEAR:
        tau -= period
    newest = rows[h + n - 1]
    i = _bisect_right(rows, 0, h, h + n, tau)  # rows[i - 1].t_s <= tau < rows[i].t_s
    if i == 0:
        out[:] = rows[h]
    elif mode == HOLD:
        out[:] = rows[h + i - 1]
    elif i == n:
        if mode == LINEAR:
            out[:] = newest
        else:
            _lerp(rows[h + n - 2], newest, _min(tau, newest[0] + period), out)
    else:
        _lerp(rows[h + i - 1], rows[h + i], tau, out)


def presented_ahead(p: ReadParams, st: ResamplerArrays, t_ns: int, dt_ns: int, n_ticks: int, future: np.ndarray, out: np.ndarray) -> int:
    """:func:`cueing.resample.presented_ahead` on the arrays: the reference the resampler will
    present at the ticks ``(t_ns + k dt_ns) / 1e9``, k = 1 .. ``n_ticks``, given the rows known
    ahead of their arrival (``future``, one row of :class:`MotionRow`'s fields each, in time
    order), each taken to arrive as that function takes it. ``st`` (a copy: :func:`copied`,
    :func:`copy_into`) is pushed in place, and must have room (:func:`room`) for every row of
    ``future``; the reading at tick k goes into ``out[k - 1]``. Returns how many ticks were read
    (0: the state has no offset yet, or nothing is known ahead)."""
    offset = _offset_ahead(st)
    if offset != offset or future.shape[0] == 0:
        return 0
    return _read_ahead(p, st, t_ns, dt_ns, 1, n_ticks, future, 0, offset, out, np.empty(n_ticks + 1, dtype=np.int64))


def _offset_ahead(st: ResamplerArrays) -> float:
    """The arrival offset :func:`cueing.resample.presented_ahead` takes the known rows to arrive
    by: the state's, or the least lateness of the playout window where it is smaller (NaN: none yet)."""
    s = st.scalars
    offset = s[S_OFFSET]
    if s[S_OBS_N] and offset == offset:
        offset = _min(offset, st.ranked[0])  # the window's least (the first of equal ones, as a scan finds it)
    return offset


def _read_ahead(p: ReadParams, st: ResamplerArrays, t_ns: int, dt_ns: int, start: int, n_ticks: int, future: np.ndarray, i: int, offset: float,
                out: np.ndarray, pushed: np.ndarray) -> int:
    """:func:`presented_ahead`'s ticks from ``start`` on, ``st`` the state after tick ``start - 1``
    (``future[:i]`` pushed); per tick k, how many rows of ``future`` have arrived by it into
    ``pushed[k]``. Returns the last tick read (``start - 1``: none)."""
    m = future.shape[0]
    last_arrival = future[m - 1, 0] + offset
    count = start - 1
    for k in range(start, n_ticks + 1):
        t = (t_ns + k * dt_ns) / 1e9
        if t > last_arrival + 1e-9:
            break
        while i < m and future[i, 0] + offset <= t + 1e-9:
            push(p, st, t, future[i])
            i += 1
        if not read(p, st, t, out[k - 1]):
            break
        pushed[k] = i
        count = k
    return count


class AheadMemo(NamedTuple):
    """What :func:`presented_ahead_step` keeps of a tick's prediction for the next (the arrays'
    form of :class:`cueing.resample.AheadMemo`; its rows are the readings it wrote, its last state
    the copy it pushed into): ``ints`` (the tick's ``t_ns``; how many ticks it read, ``K``, -1:
    nothing to reuse; then per tick k = 1 .. K how many known rows had arrived by it), ``offset``
    (one float: the arrival offset it took) and ``rows`` (the known rows it pushed, in order: at
    least as many rows as a tick is handed)."""

    ints: np.ndarray
    offset: np.ndarray
    rows: np.ndarray


def _same_rows(a: np.ndarray, a0: int, b: np.ndarray, b0: int, n: int) -> bool:
    for r in range(n):
        for c in range(7):
            if a[a0 + r, c] != b[b0 + r, c]:
                return False
    return True


def presented_ahead_step(p: ReadParams, st: ResamplerArrays, scratch: ResamplerArrays, memo: AheadMemo, t_s: float, t_ns: int, dt_ns: int,
                         n_ticks: int, arrived: np.ndarray, followed: bool, future: np.ndarray, out: np.ndarray) -> int:
    """:func:`presented_ahead` of ``st`` (not changed) at the tick ``t_s`` (``t_ns``) as a stage,
    as :func:`cueing.resample.presented_ahead_step` is: where the last tick's prediction (``memo``,
    its readings in ``out``, its last state in ``scratch``) still holds, it is kept, shifted by a
    tick, and only the ticks beyond it are run. It holds when ``st`` is the state it predicted for
    this tick (``followed``: ``st`` is the last tick's state with this tick's ``arrived`` rows
    pushed at ``t_s``; those are the rows it took to arrive at this tick, and when there are any,
    ``t_s`` is its time for the tick), the arrival offset is its, and the rest of the rows it
    pushed are ``future``'s first, the next arriving after its last tick. ``scratch`` must have
    room for ``future``'s pushes after a copy of ``st``; ``memo.rows`` as many rows as
    ``future``. Returns how many ticks were read, their readings as :func:`presented_ahead`'s."""
    ints, kept, known = memo
    m = future.shape[0]
    offset = _offset_ahead(st)
    if offset != offset or m == 0:
        ints[1] = -1
        return 0
    K, start, i = ints[1], 1, 0
    if followed and K >= 1 and t_ns == ints[0] + dt_ns and offset == kept[0]:
        a1, total = ints[3], ints[2 + K]
        last_t = (t_ns + (K - 1) * dt_ns) / 1e9  # its last tick
        rest = total - a1
        if (arrived.shape[0] == a1 and (a1 == 0 or t_s == t_ns / 1e9) and rest <= m and _same_rows(arrived, 0, known, 0, a1) and _same_rows(future, 0, known, a1, rest)
                and (rest == m or future[rest, 0] + offset > last_t + 1e-9) and last_t <= future[m - 1, 0] + offset + 1e-9
                and scratch.scalars[S_OBS_N] + (m - rest) + 1 < scratch.observed.shape[0]):
            for k in range(1, K):
                for c in range(7):  # (element by element: a row's view costs more than its copy)
                    out[k - 1, c] = out[k, c]
                ints[2 + k] = ints[3 + k] - a1
            start, i = K, rest
    if start == 1:
        copy_into(st, scratch)
    count = _read_ahead(p, scratch, t_ns, dt_ns, start, n_ticks, future, i, offset, out, ints[2:])
    ints[0], ints[1], kept[0] = t_ns, count, offset
    if count:
        n = ints[2 + count]
        known[:n] = future[:n]
    return count


class AheadArrays:
    """What compiled code reads ahead on (:func:`presented_ahead_step`) for ``n_ticks`` ticks,
    tick after tick, each kept at the cost of what changed: the resampler's state as arrays
    (``arrays``), following a :class:`~cueing.resample.ResamplerState` (:meth:`follow`); the
    samples handed ahead of their arrival as rows (:meth:`rows`, each converted once); the copy of
    the state the reading ahead pushes into and its memo (:meth:`scratch`)."""

    def __init__(self, n_ticks: int):
        self.state = ResamplerState()  # the state the arrays stand for
        self.arrays = of_state(self.state)
        self._scratch = of_state(self.state)
        self._memo = AheadMemo(np.full(n_ticks + 3, -1, dtype=np.int64), np.zeros(1), np.zeros((64, 7)))
        self._samples: list = []  # the samples whose rows are self._rows[self._head:]
        self._rows = np.zeros((64, 7))
        self._head = 0

    def follow(self, before: ResamplerState, samples, after: ResamplerState) -> tuple[np.ndarray, bool]:
        """Make the arrays stand for ``after``, the state a tick's feed made of ``before`` with the
        ``samples`` that arrived (:class:`~cueing.types.MotionSample`'s). Returns ``(rows,
        followed)``: the rows the caller pushes into :attr:`arrays` at that tick (as the feed
        pushed them; their push is :func:`cueing.resample.push`, bit for bit), and whether the
        arrays stood for ``before`` (else they are converted, :func:`of_state`, and no rows are to
        be pushed). The rows of samples the last :meth:`rows` began with are its own (a view it
        writes past)."""
        arrived, followed = self._rows[:0], True
        if after is not self.state:
            if before is self.state:
                k = len(samples)
                if self._samples[:k] == (samples if type(samples) is list else list(samples)):  # (the same objects as a rule: a list compares those by identity)
                    arrived = self._rows[self._head:self._head + k]
                else:
                    arrived = np.array([MotionRow.of(s) for s in samples], dtype=float).reshape(k, 7)
                if not room(self.arrays, k):
                    self.arrays = grown(self.arrays, k)
            else:
                self.arrays, followed = of_state(after), False
            self.state = after
        return arrived, followed

    def rows(self, samples) -> np.ndarray:
        """The ``samples`` (not yet arrived) as rows of :class:`MotionRow`'s fields (a view): a
        tick's are the last one's (the same objects) less those that arrived, plus the newest, so
        only those are converted."""
        held, n = self._samples, len(samples)
        m = len(held)
        j = 0
        if n:
            first = samples[0]
            while j < m and held[j] is not first:  # where these begin among the samples held
                j += 1
        keep = min(m - j, n)
        if keep:
            seen = samples[:keep]
            if held[j:j + keep] != (seen if type(seen) is list else list(seen)):  # (by identity, or equal samples)
                j, keep = m, 0
        del held[:j]
        del held[keep:]
        rows, h = self._rows, self._head + j
        if n > keep:
            if h + n > rows.shape[0]:  # the rows to a new array's start (a longer one when they need it)
                moved = np.zeros((max(rows.shape[0], 2 * n), 7))
                moved[:keep] = rows[h:h + keep]
                self._rows, rows, h = moved, moved, 0
            rows[h + keep:h + n] = [MotionRow.of(s) for s in samples[keep:]]
            held.extend(samples[keep:])
        self._head = h
        return rows[h:h + n]

    def scratch(self, handed: int) -> tuple[ResamplerArrays, AheadMemo]:
        """The arrays a reading ahead copies the state into (:func:`copy_into`) and pushes
        ``handed`` rows known ahead into, and its memo (new ones when these are too short: the
        memo then holds nothing to reuse)."""
        return self.sized(len(self.state.observed), handed)  # (the state's window: the arrays' once followed)

    def sized(self, window: int, handed: int) -> tuple[ResamplerArrays, AheadMemo]:
        """:meth:`scratch` for a state whose playout window holds up to ``window`` offsets."""
        need = window + handed
        memo = self._memo
        if 2 * need + 2 > self._scratch.observed.shape[0]:
            self._scratch = of_state(ResamplerState(), 4 * need + 2)
            memo.ints[1] = -1
        if handed > memo.rows.shape[0]:
            self._memo = memo = AheadMemo(memo.ints, memo.offset, np.zeros((2 * handed, 7)))
            memo.ints[1] = -1
        return self._scratch, memo
