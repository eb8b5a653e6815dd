"""Resampling of source samples (about 30 Hz, any timestamps) onto the 10 ms tick grid.

A tick happens at loop time ``t_tick``; samples carry the source's clock. On each arrival the
offset ``t_tick - t_source`` is observed; the resampler keeps its minimum (the least-delayed
arrival), allowed to creep up by ``DRIFT_PER_S`` to follow clock drift. The source time a tick
stands for is ``tau = t_tick - offset - playout - delay``, and the reference is read there:

- ``hold``: the latest sample at or before ``tau`` (``delay`` 0). Half a source period late on
  average (a staircase: 33 ms steps at 30 Hz).
- ``linear``: interpolation between the two samples around ``tau`` with ``delay`` = one source
  period (estimated from the timestamps): smooth, exactly one period late (33 ms at 30 Hz).
- ``extrapolate``: interpolation inside the buffer, the line through the last two samples past
  it (``delay`` 0), capped at one period ahead: no lag on ramps, overshoot on steps and noise.

The playout buffer (``playout``): a link that delivers in bursts leaves the least-delayed
arrival (a burst's newest sample) far ahead of the others, so between bursts a tick would read
past the newest sample and the reference would stand still. The resampler keeps the observed
offsets of the last ``playout_window_s`` and waits behind the least-delayed arrival by their
``playout_quantile`` (how much later than the least-delayed one most samples come), less one tick
and ``PLAYOUT_SLACK_S`` (a sample is seen at the tick after it arrives: the grid's own lateness,
which every run has, offline ones included), at most ``playout_max_s``. The delay grows at
``PLAYOUT_GROW_PER_S`` (the reference slows down, never runs back) and shrinks at
``playout_shrink_per_s`` once the window has forgotten the late samples. What queued up while
nothing came (the first arrival tick after a start, a silence longer than ``stale_timeout_s`` or
a new epoch) is a backlog, not jitter, and is not counted. An offline run or a scripted flight
delivers each sample at its own time: the delay stays exactly 0, and the readings are those of a
resampler without the buffer, bit for bit (tested). It is pure state, deterministic given the
arrival ticks: :func:`push` sets it, :func:`read` and :func:`playout_delay` are pure.

``python benchmarks/bench_core.py --skip-cue`` measures delay, cue error and roughness of each
mode over offline, smooth and bursty links, with and without the buffer (docs/cueing.md).

Samples whose time does not advance (duplicates, time going backwards) are rejected and counted;
a jump of more than ``RESYNC_GAP_S`` restarts the buffer (a new epoch, e.g. an autopilot reboot).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass
from typing import NamedTuple

#: offset creep allowed per second of loop time (clock drift, 500 ppm)
DRIFT_PER_S = 5e-4
#: a forward jump in source time beyond this restarts the buffer
RESYNC_GAP_S = 2.0
#: period assumed before two samples have been seen
DEFAULT_PERIOD_S = 1.0 / 30.0
#: how fast the playout delay grows toward a larger target: the reference runs at half speed
#: meanwhile (never backwards: a jump would replay motion already cued)
PLAYOUT_GROW_PER_S = 0.5
#: lateness up to one tick plus this is the tick grid's own and adds no playout delay
PLAYOUT_SLACK_S = 0.001
#: the buffer never holds more rows than this (a fast source behind a long delay)
MAX_ROWS = 1024


#: a NamedTuple built from its fields without the keyword-handling ``__new__`` (the 10 ms path)
_new = tuple.__new__


class MotionRow(NamedTuple):
    """One sample as the chain uses it: source time, specific force and body rates (SI, FRD)."""

    t_s: float
    fx_mps2: float
    fy_mps2: float
    fz_mps2: float
    p_radps: float
    q_radps: float
    r_radps: float

    @classmethod
    def of(cls, s) -> "MotionRow":
        """The row of a :class:`~cueing.types.MotionSample`."""
        return _new(cls, (s.t_s, *s.specific_force_body_mps2, *s.omega_body_radps))



@dataclass(frozen=True, slots=True)
class ResamplerState:
    rows: tuple[MotionRow, ...] = ()  # newest last: at least 4, and as far back as a reading can reach
    offset_s: float | None = None  # t_tick - t_source estimate, as of the last arrival
    period_s: float = DEFAULT_PERIOD_S
    last_arrival_tick_s: float | None = None
    rejected: int = 0
    resyncs: int = 0
    # the playout buffer (module doc): the observed offsets t_tick - t_source in the window, and their arrival ticks
    observed: tuple[float, ...] = ()
    observed_ticks: tuple[float, ...] = ()
    playout_s: float = 0.0  # the playout delay at the last arrival
    playout_target_s: float = 0.0  # where it was heading then (the window's quantile, bounded)
    backlog_tick_s: float | None = None  # the first arrival tick after a silence: a backlog, not jitter
    observed_ranked: tuple[float, ...] = ()  # ``observed`` in ascending order (its quantile without a sort per push)


def _quantile(ranked: tuple[float, ...], q: float) -> float:
    """The ``q`` quantile of values in ascending order (the smallest value with at least a
    fraction ``q`` at or below it)."""
    return ranked[max(0, math.ceil(q * len(ranked)) - 1)]


def _ranked_without(ranked: tuple[float, ...], gone: tuple[float, ...]) -> tuple[float, ...]:
    """``ranked`` (ascending) with one value equal to each of ``gone`` taken out."""
    out = list(ranked)
    for v in gone:
        i = bisect_left(out, v)
        if i < len(out) and out[i] == v:
            del out[i]
    return tuple(out)


def playout_delay(state: ResamplerState, t_tick_s: float, params=None) -> float:
    """The playout delay (s) at tick ``t_tick_s``: from its value at the last arrival toward the
    target, at :data:`PLAYOUT_GROW_PER_S` up, ``params.playout_shrink_per_s`` down. 0 without
    ``params`` (or with ``playout_max_s = 0``)."""
    d, target = state.playout_s, state.playout_target_s
    if d == target or params is None:
        return d
    since = t_tick_s - state.last_arrival_tick_s
    if target > d:
        return min(target, d + PLAYOUT_GROW_PER_S * since)
    return max(target, d - params.playout_shrink_per_s * since)


def push(state: ResamplerState, t_tick_s: float, row: MotionRow, params=None) -> ResamplerState:
    """Take one sample that arrived by tick ``t_tick_s``. ``params`` (a
    :class:`~cueing.params.CueingParams`) sets the playout buffer; without it there is none."""
    rows = state.rows
    offset = state.offset_s
    period = state.period_s
    resyncs = state.resyncs
    observed_window, observed_ticks, ranked = state.observed, state.observed_ticks, state.observed_ranked
    backlog = state.backlog_tick_s
    offset_reset = False
    if rows:
        last_t = rows[-1].t_s
        if row.t_s <= last_t:
            if row.t_s < last_t - RESYNC_GAP_S:
                # source clock restarted (reboot): new epoch
                rows, offset, resyncs, observed_window, observed_ticks, ranked, offset_reset = (), None, resyncs + 1, (), (), (), True
            else:
                return _replace(state, rejected=state.rejected + 1)
        elif row.t_s - last_t > RESYNC_GAP_S:
            rows, offset, resyncs, observed_window, observed_ticks, ranked, offset_reset = (), None, resyncs + 1, (), (), (), True
        else:
            gap = row.t_s - last_t
            period = gap if len(rows) == 1 and state.period_s == DEFAULT_PERIOD_S else period + 0.1 * (gap - period)
    observed = t_tick_s - row.t_s
    if offset is not None and state.last_arrival_tick_s is not None:
        offset += DRIFT_PER_S * (t_tick_s - state.last_arrival_tick_s)  # the creep since the last arrival
    if offset is None or observed < offset:
        offset = observed
    rows = rows + (row,)
    playout = target = 0.0
    if params is not None and params.playout_max_s > 0.0:
        playout = playout_delay(state, t_tick_s, params) if state.last_arrival_tick_s is not None else 0.0
        last = state.last_arrival_tick_s
        if last is None or t_tick_s - last > params.stale_timeout_s or offset_reset:
            backlog = t_tick_s  # what queued up while nothing came (a start, a stall) is not jitter
        cut = bisect_right(observed_ticks, t_tick_s - params.playout_window_s)  # older than the window
        if cut:
            ranked = _ranked_without(ranked, observed_window[:cut])
            observed_window, observed_ticks = observed_window[cut:], observed_ticks[cut:]
        if t_tick_s != backlog:
            observed_window, observed_ticks = observed_window + (observed,), observed_ticks + (t_tick_s,)
            i = bisect_right(ranked, observed)
            ranked = ranked[:i] + (observed,) + ranked[i:]
        lateness = _quantile(ranked, params.playout_quantile) - offset if observed_window else 0.0
        # lateness within a tick and a millisecond is the tick grid's own (a sample is seen at the
        # tick after it arrives; offline runs see exactly that): no delay for it
        target = min(params.playout_max_s, max(0.0, lateness - params.dt_s - PLAYOUT_SLACK_S))
        # the earliest source time a reading can reach from here on (tau never goes back: the
        # delay grows slower than time), less a period for the interpolation and one for margin
        reach = t_tick_s - offset - playout - 3.0 * period
        keep = bisect_right(rows, reach, key=_time) - 1
        start = max(0, min(keep, len(rows) - 4), len(rows) - MAX_ROWS)
        if start:
            rows = rows[start:]
    else:
        rows = rows[-4:]
    return ResamplerState(rows, offset, period, t_tick_s, state.rejected, resyncs, observed_window, observed_ticks, playout, target, backlog, ranked)


def _replace(state: ResamplerState, **kw) -> ResamplerState:
    d = {f: getattr(state, f) for f in ResamplerState.__slots__}
    d.update(kw)
    return ResamplerState(**d)


def read(state: ResamplerState, t_tick_s: float, mode: str, params=None) -> tuple[ResamplerState, MotionRow | None]:
    """The reference at tick ``t_tick_s`` (``None`` before the first sample); the state comes back
    unchanged (reading is pure; it is returned for the ``state -> state`` shape of every stage).
    ``params``: as for :func:`push` (the playout buffer)."""
    rows = state.rows
    if not rows:
        return state, None
    # the offset estimate creeps up since the last arrival (clock drift); reading changes no state
    offset = state.offset_s + DRIFT_PER_S * max(0.0, t_tick_s - state.last_arrival_tick_s)
    newest = rows[-1]
    if len(rows) == 1:
        return state, newest
    delay = playout_delay(state, t_tick_s, params) if state.playout_s or state.playout_target_s else 0.0
    if delay:
        return state, _read_delayed(rows, t_tick_s - offset - delay, state.period_s, mode)
    if len(rows) > 4:  # no delay: read as a four-row buffer always has (offline runs stay as they were)
        rows = rows[-4:]
    if mode == "hold":
        return state, newest
    tau = t_tick_s - offset
    if mode == "linear":
        tau -= state.period_s
        if tau >= newest.t_s:
            return state, newest
        if tau <= rows[0].t_s:
            return state, rows[0]
        for i in range(len(rows) - 1, 0, -1):
            a = rows[i - 1]
            if a.t_s <= tau:
                return state, _lerp(a, rows[i], tau)
        return state, rows[0]
    if mode == "extrapolate":
        a = rows[-2]
        tau = min(tau, newest.t_s + state.period_s)
        return state, _lerp(a, newest, tau)
    raise ValueError(f"unknown resampler mode {mode!r}")


def _read_delayed(rows: tuple[MotionRow, ...], tau: float, period: float, mode: str) -> MotionRow:
    """A reading behind the playout delay: source time ``tau``, as each mode reads it (hold: the
    latest row at or before it; linear: interpolated one period earlier; extrapolate:
    interpolated inside the buffer, continued past its newest row)."""
    if mode == "linear":
        tau -= period
    elif mode not in ("hold", "extrapolate"):
        raise ValueError(f"unknown resampler mode {mode!r}")
    newest = rows[-1]
    i = bisect_right(rows, tau, key=_time)  # rows[i - 1].t_s <= tau < rows[i].t_s
    if i == 0:
        return rows[0]
    if mode == "hold":
        return rows[i - 1]
    if i == len(rows):
        if mode == "linear":
            return newest
        return _lerp(rows[-2], newest, min(tau, newest.t_s + period))
    return _lerp(rows[i - 1], rows[i], tau)


def _time(row: MotionRow) -> float:
    return row.t_s


def _lerp(a: MotionRow, b: MotionRow, tau: float) -> MotionRow:
    span = b.t_s - a.t_s
    w = (tau - a.t_s) / span
    return _new(
        MotionRow,
        (
            tau,
            a.fx_mps2 + w * (b.fx_mps2 - a.fx_mps2),
            a.fy_mps2 + w * (b.fy_mps2 - a.fy_mps2),
            a.fz_mps2 + w * (b.fz_mps2 - a.fz_mps2),
            a.p_radps + w * (b.p_radps - a.p_radps),
            a.q_radps + w * (b.q_radps - a.q_radps),
            a.r_radps + w * (b.r_radps - a.r_radps),
        ),
    )


class AheadMemo(NamedTuple):
    """What :func:`presented_ahead_step` predicted at one tick, for the next tick to reuse:
    the tick (``t_ns``, the grid step ``dt_ns``), the parameters, mode and arrival offset it
    predicted with, the known rows it was handed (``base``: how many rows before its first had
    been handed to earlier ticks, counting from the first memo of the chain; ``last_t_s``: the
    last row's time), and per predicted tick ``k = 1..`` the resampler's state after it
    (``states``), its reading (``rows``) and how many known rows had arrived by then, counted as
    ``base`` is (``arrived``), of ``consumed`` (the known rows pushed, in order)."""

    t_ns: int
    dt_ns: int
    params: object
    mode: str
    offset_s: float
    base: int
    last_t_s: float
    states: tuple
    rows: tuple
    arrived: tuple
    consumed: tuple


def presented_ahead(
    state: ResamplerState, t_tick_s: float, dt_s: float, n_ticks: int, future: "list[MotionRow] | tuple[MotionRow, ...]", mode: str, params=None
) -> list[MotionRow]:
    """The reference this resampler will present at the next ``n_ticks`` ticks (``t_tick_s + k
    dt_s``, k = 1.., on the nanosecond grid of the tick), given rows known ahead of their arrival
    (``future``, in time order: a log or a scripted flight knows them). Each row is taken to
    arrive at the first tick at or after its source time plus the least offset known: the
    state's, or the least lateness of the playout window where that is smaller (the state's
    creeps up between arrivals to follow clock drift, and would take a row due on a tick to
    come a tick late). The rows are so on time, and a playout delay can only shrink. The
    readings are this module's own :func:`push` and :func:`read` on a copy of the state, so they
    are exactly what the chain will see if the rows arrive so. Stops at the tick a row beyond ``future`` could have arrived by (the last known
    row's arrival), so nothing is extrapolated; may return fewer than ``n_ticks`` rows.
    :func:`presented_ahead_step` gives the same rows, reusing the last tick's prediction."""
    return presented_ahead_step(None, state, t_tick_s, dt_s, n_ticks, future, mode, params)[1]


def presented_ahead_step(
    memo: AheadMemo | None, state: ResamplerState, t_tick_s: float, dt_s: float, n_ticks: int, future, mode: str, params=None
) -> tuple[AheadMemo | None, list[MotionRow]]:
    """:func:`presented_ahead` as a stage: ``memo`` is what it returned at the tick before (None:
    nothing to reuse). Where this tick's state is the one the last tick predicted for it, and the
    rows it took to arrive at each later tick arrive then by this tick's offset too, those
    predictions are this tick's own (the same pure :func:`push` and :func:`read` of the same state
    at the same tick times): they are kept, and only the ticks beyond them are run. Returns
    ``(memo, rows)``; the rows are exactly :func:`presented_ahead`'s."""
    if state.offset_s is None or not future:
        return None, []
    offset = min(state.offset_s, state.observed_ranked[0]) if state.observed else state.offset_s
    last_arrival = future[-1].t_s + offset
    t_ns, dt_ns = round(t_tick_s * 1e9), round(dt_s * 1e9)
    n = len(future)
    states: list[ResamplerState] = []
    rows: list[MotionRow] = []
    arrived: list[int] = []  # counted from base
    st, i, k, base = state, 0, 1, 0
    if memo is not None and memo.t_ns + memo.dt_ns == t_ns and memo.dt_ns == dt_ns and memo.params is params and memo.mode == mode and memo.states and memo.states[0] == state:
        base = memo.arrived[0]  # the rows the last tick took to arrive by now have (the states agree)
        later = memo.consumed[base - memo.base:]  # the rows it took to arrive at the ticks after
        if tuple(future[:len(later)]) == later:
            states, rows, arrived = _reused(memo, future, later, offset, t_ns, dt_ns, n_ticks, last_arrival)
            i = arrived[-1] - base if arrived else 0
            k = len(rows) + 1
            if rows:
                st = states[-1]
    for k in range(k, n_ticks + 1):
        t = (t_ns + k * dt_ns) / 1e9
        if t > last_arrival + 1e-9:
            break
        while i < n and future[i].t_s + offset <= t + 1e-9:
            st = push(st, t, future[i], params)
            i += 1
        _, row = read(st, t, mode, params)
        if row is None:
            break
        states.append(st)
        rows.append(row)
        arrived.append(base + i)
    consumed = tuple(future[:arrived[-1] - base]) if arrived else ()
    return AheadMemo(t_ns, dt_ns, params, mode, offset, base, future[-1].t_s, tuple(states), tuple(rows), tuple(arrived), consumed), rows


def _reused(memo: AheadMemo, future, later: tuple, offset: float, t_ns: int, dt_ns: int, n_ticks: int, last_arrival: float):
    """The part of ``memo`` (the last tick's prediction, its state this tick's) that is this
    tick's own: its predicted ticks from the second on, as long as each known row arrives at the
    same one of them by this tick's ``offset``. Returns ``(states, rows, arrived)`` as lists."""
    m = min(len(memo.states) - 1, n_ticks)  # the last tick's prediction j + 1 is this one's j
    n, kept = len(future), len(later)
    if offset == memo.offset_s and future[-1].t_s >= memo.last_t_s:
        # the same rows arrive at the same ticks (the same offset and tick times), and the rows
        # after them not before the last reused tick: nothing to check tick by tick
        if m <= 0 or kept >= n or future[kept].t_s + offset > (t_ns + m * dt_ns) / 1e9 + 1e-9:
            return list(memo.states[1:m + 1]), list(memo.rows[1:m + 1]), list(memo.arrived[1:m + 1])
    states: list = []
    rows: list = []
    arrived: list = []
    base, i = memo.arrived[0], 0
    for j in range(1, m + 1):
        t = (t_ns + j * dt_ns) / 1e9
        if t > last_arrival + 1e-9:
            break
        while i < n and future[i].t_s + offset <= t + 1e-9:
            i += 1
        if base + i != memo.arrived[j]:  # a row arrives at another tick by this offset
            break
        states.append(memo.states[j])
        rows.append(memo.rows[j])
        arrived.append(base + i)
    return states, rows, arrived
