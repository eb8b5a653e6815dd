"""One notion of a trustworthy source clock, for every reader (logs, cue CSV, live MAVLink).

A pure, clock-free stage: :func:`step` ``(params, state, t_src_s) -> (state, verdict)`` with a
frozen :class:`ClockState`, no I/O. It follows one time line per stream:

- a stamp that advances by at most the *jump bound* is accepted. The bound is derived from the
  stream's observed rate: ``max(min_jump_s, jump_periods * period)``, ``period`` a running mean of
  the accepted steps (``min_jump_s`` alone before two samples);
- a stamp equal to the newest is a duplicate; one behind it by at most ``reorder_s`` is a late
  (reordered) message: both dropped, as before;
- a stamp further ahead than the bound, or further behind than ``reorder_s``, is not a new epoch:
  it is *pending* (dropped, counted). It starts (or extends) a candidate time line (a few are
  followed at once, so a spike among a candidate's first samples does not end it); one wins only if
  the samples that follow confirm it: at least ``confirm_n`` samples on it, spanning at least
  ``confirm_s`` of source time, each step within the jump bound, and no sample of the old time line
  in between (one of those drops the candidate, once the old line is confirmed itself). A confirmed backward line is a new epoch (an
  autopilot reboot: readers shift it so their output time keeps increasing); a confirmed forward
  line is a genuine gap (time simply goes on from there, as before);
- while the current time line is young (fewer than ``confirm_n`` samples) a candidate needs only
  ``confirm_n`` samples, and when it wins it *replaces* that line: the young line's samples were
  the outliers (``verdict.retract`` of them), the candidate's held samples are good
  (``verdict.adopt`` of them). So a first row at t = 10 s followed by a stream from 0.02 s keeps
  the stream and rejects the one row;
- non-finite stamps and stamps beyond ``max_abs_s`` in magnitude are rejected at once, without
  arithmetic on them (no overflow at 1e308).

:func:`clean_times` runs the stage over a whole column of stamps (a log or a cue CSV) and returns
which ones to keep and their output times (increasing, epochs shifted), honouring retract/adopt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable

import numpy as np

#: verdict reasons
ACCEPT = "accept"  # on the time line
GAP = "gap"  # a confirmed forward jump (a genuine gap in the stream); accepted
EPOCH = "epoch"  # a confirmed backward jump (a reboot): accepted, a new epoch starts here
REPLACE = "replace"  # a confirmed line replacing a young one (whose samples were outliers); accepted
DUPLICATE = "duplicate"
REORDERED = "reordered"
PENDING_JUMP = "pending-jump"  # too far ahead: held as a candidate time line, dropped for now
PENDING_BACK = "pending-back"  # too far behind: the same, backwards
NONFINITE = "nonfinite"
ABSURD = "absurd"

ACCEPTED = frozenset({ACCEPT, GAP, EPOCH, REPLACE})
PENDING = frozenset({PENDING_JUMP, PENDING_BACK})
#: candidate time lines followed at once (the one with the fewest stamps gives way to a new one)
MAX_CANDIDATES = 4
#: reasons that are time-stamp outliers (as opposed to ordinary duplicates and late messages)
OUTLIERS = frozenset({PENDING_JUMP, PENDING_BACK, NONFINITE, ABSURD})


@dataclass(frozen=True, slots=True)
class ClockParams:
    """Bounds of a trustworthy clock (see the module doc). Defaults suit 1-1000 Hz streams."""

    min_jump_s: float = 2.0
    jump_periods: float = 100.0
    reorder_s: float = 1.0
    confirm_n: int = 5
    confirm_s: float = 0.5
    max_abs_s: float = 1e11  # about 3000 years: covers boot clocks and Unix time alike

    def __post_init__(self) -> None:
        for name in ("min_jump_s", "jump_periods", "reorder_s", "max_abs_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.confirm_s, (int, float)) and math.isfinite(self.confirm_s) and self.confirm_s >= 0):
            raise ValueError(f"confirm_s must be a finite number >= 0, got {self.confirm_s!r}")
        if isinstance(self.confirm_n, bool) or not isinstance(self.confirm_n, int) or self.confirm_n < 1:
            raise ValueError(f"confirm_n must be an integer >= 1, got {self.confirm_n!r}")


DEFAULT_CLOCK = ClockParams()


@dataclass(frozen=True, slots=True)
class ClockState:
    """One stream's time line: the newest accepted stamp, how many, the mean step; candidates."""

    last_s: float | None = None
    n: int = 0  # samples on the current line
    period_s: float | None = None  # running mean of accepted steps
    # candidate time lines of pending stamps, (first stamp, last stamp, count) each, at most
    # MAX_CANDIDATES (a spike among the first samples of a candidate starts one of its own)
    cands: tuple[tuple[float, float, int], ...] = ()
    counts: tuple[tuple[str, int], ...] = field(default=())  # reason -> count, sorted

    def count(self, reason: str) -> int:
        return dict(self.counts).get(reason, 0)

    @property
    def outliers(self) -> int:
        """Stamps refused as outliers so far (pending ones included)."""
        d = dict(self.counts)
        return sum(d.get(r, 0) for r in OUTLIERS)


@dataclass(frozen=True, slots=True)
class Verdict:
    """What to do with one stamp: keep it or not, why, and what it did to the time line.

    ``retract``: a young line was replaced: how many samples it had (a reader holding them
    withdraws those not within a jump bound before the new line's first stamp: the outliers);
    ``adopt``: how many of the candidate's pending samples (the line ``line_s``) become good,
    just before this one.
    """

    reason: str
    retract: int = 0
    adopt: int = 0
    line_s: float | None = None  # pending / confirmed: the first stamp of the candidate line

    @property
    def accepted(self) -> bool:
        return self.reason in ACCEPTED


_ACCEPTED = Verdict(ACCEPT)  # the common verdict, shared (it is immutable)


def _bump(counts: tuple[tuple[str, int], ...], reason: str, by: int = 1) -> tuple[tuple[str, int], ...]:
    for i, (r, n) in enumerate(counts):  # a reason seen before: its count, in place (the order stays sorted)
        if r == reason:
            return counts[:i] + ((r, n + by),) + counts[i + 1:]
    return tuple(sorted(counts + ((reason, by),)))


def jump_bound_s(params: ClockParams, state: ClockState) -> float:
    """How far ahead of the newest stamp a sample may be and still be on the time line."""
    if state.period_s is None:
        return params.min_jump_s
    return max(params.min_jump_s, params.jump_periods * state.period_s)


def step(params: ClockParams, state: ClockState, t_src_s: float) -> tuple[ClockState, Verdict]:
    """Judge one source time stamp (seconds); see the module doc."""
    try:
        t = float(t_src_s)
    except (TypeError, ValueError, OverflowError):
        t = math.nan
    if not math.isfinite(t):
        return replace(state, counts=_bump(state.counts, NONFINITE)), Verdict(NONFINITE)
    if abs(t) > params.max_abs_s:
        return replace(state, counts=_bump(state.counts, ABSURD)), Verdict(ABSURD)
    last = state.last_s
    if last is None:
        return replace(state, last_s=t, n=1, counts=_bump(state.counts, ACCEPT)), Verdict(ACCEPT)
    d = t - last
    bound = jump_bound_s(params, state)
    if d == 0:
        return replace(state, counts=_bump(state.counts, DUPLICATE)), Verdict(DUPLICATE)
    if 0 < d <= bound:
        period = d if state.period_s is None else state.period_s + (d - state.period_s) / min(state.n, 50)
        # a young line does not yet outweigh a candidate
        cands = state.cands if state.n + 1 < params.confirm_n else ()
        return ClockState(t, state.n + 1, period, cands, _bump(state.counts, ACCEPT)), _ACCEPTED

    if -params.reorder_s <= d < 0:
        return replace(state, counts=_bump(state.counts, REORDERED)), Verdict(REORDERED)
    # off the time line: a candidate of its own
    forward = d > 0
    cands = list(state.cands)
    k = next((i for i, c in enumerate(cands) if 0 <= t - c[1] <= bound), None)
    if k is not None and t == cands[k][1]:
        return replace(state, counts=_bump(state.counts, DUPLICATE)), Verdict(DUPLICATE)
    if k is None:
        if len(cands) >= MAX_CANDIDATES:
            cands.pop(min(range(len(cands)), key=lambda i: cands[i][2]))
        cands.append((t, t, 1))
        k = len(cands) - 1
    else:
        cands[k] = (cands[k][0], t, cands[k][2] + 1)
    cf, cl, cn = cands[k]
    young = state.n < params.confirm_n
    confirmed = cn >= params.confirm_n and (young or cl - cf >= params.confirm_s)
    if not confirmed:
        reason = PENDING_JUMP if forward else PENDING_BACK
        new = replace(state, cands=tuple(cands), counts=_bump(state.counts, reason))
        return new, Verdict(reason, line_s=cf)
    period = (cl - cf) / (cn - 1) if cn >= 2 and cl > cf else state.period_s
    if young:
        verdict = Verdict(REPLACE, retract=state.n, adopt=cn - 1, line_s=cf)
    else:
        verdict = Verdict(GAP if forward else EPOCH, adopt=cn - 1, line_s=cf)
    new = ClockState(last_s=t, n=cn, period_s=period, counts=_bump(state.counts, verdict.reason))
    return new, verdict


@dataclass(frozen=True, slots=True)
class CleanTimes:
    """The result of :func:`clean_times`: which stamps to keep, their output times, what was dropped."""

    keep: tuple[bool, ...]
    t_out_s: tuple[float, ...]  # output time of each kept stamp (nan for dropped ones)
    reasons: dict[str, int]  # why stamps were dropped, by reason
    epochs: int  # time lines joined (1 + backward restarts), 0 if nothing was kept

    @property
    def rejected(self) -> int:
        return len(self.keep) - sum(self.keep)

    @property
    def outliers(self) -> int:
        """Dropped as time-stamp outliers (not counting duplicates and late messages)."""
        return sum(n for r, n in self.reasons.items() if r in OUTLIERS)


class TimeCleaner:
    """:func:`step` over a stream of stamped items, releasing each item once its verdict is final.

    ``push(item, t)`` returns the items now final, in order, each with its output time; ``finish()``
    the rest at the end. An item is held back only while it could still be undone: the samples of a
    young time line (fewer than ``confirm_n``, which a confirmed candidate replaces: ``retract``) and
    those held on a candidate line (kept when it is confirmed: ``adopt``). So at most
    ``confirm_n * (1 + MAX_CANDIDATES)`` items are held, whatever the stream's length. Kept stamps
    get increasing output times: a line that starts behind the previous output (a reboot) is shifted
    to follow it by ``epoch_gap_s`` (default: the stream's mean step so far, else 1 ms).
    ``reasons`` counts the dropped items by reason.
    """

    def __init__(self, params: ClockParams = DEFAULT_CLOCK, *, epoch_gap_s: float | None = None) -> None:
        self.params = params
        self.state = ClockState()
        self.reasons: dict[str, int] = {}
        self.epochs = 0
        self._gap = epoch_gap_s
        self._pending: dict[float, list[tuple[object, float, str]]] = {}  # candidate line -> held items
        self._young: list[tuple[object, float]] = []  # accepted on a line that a candidate may still replace
        self._last_out: float | None = None
        self._offset = 0.0

    def _drop(self, reason: str, n: int = 1) -> None:
        if n:
            self.reasons[reason] = self.reasons.get(reason, 0) + n

    def _release(self, pairs) -> list[tuple[object, float]]:
        out = []
        for item, t in pairs:
            if self._last_out is None:
                self.epochs = 1
            elif t + self._offset <= self._last_out:
                gap = self._gap if self._gap is not None else (self.state.period_s or 1e-3)
                self._offset = self._last_out + gap - t
                self.epochs += 1
            self._last_out = t + self._offset
            out.append((item, self._last_out))
        return out

    def push(self, item, t_src_s: float) -> list[tuple[object, float]]:
        st, v = step(self.params, self.state, t_src_s)
        self.state = st
        if v.reason in PENDING:
            if len(self._pending) > MAX_CANDIDATES:  # forget evicted candidates
                alive = {c[0] for c in st.cands}
                for first in [f for f in self._pending if f not in alive]:
                    for _, _, why in self._pending.pop(first):
                        self._drop(why)
            self._pending.setdefault(v.line_s, []).append((item, float(t_src_s), v.reason))
            return []
        if not v.accepted:
            self._drop(v.reason)
            return []
        t = float(t_src_s)
        if v.reason == ACCEPT:
            self._young.append((item, t))
            if st.n < self.params.confirm_n:
                return []
            young, self._young = self._young, []
            return self._release(young)
        held = self._pending.pop(v.line_s, [])
        adopted = held[-v.adopt:] if v.adopt else []
        for _, _, why in held[: len(held) - len(adopted)]:
            self._drop(why)
        for rest in self._pending.values():
            for _, _, why in rest:
                self._drop(why)
        self._pending = {}
        kept = self._young
        if v.retract:
            first_new = adopted[0][1] if adopted else t
            bound = jump_bound_s(self.params, st)
            cut = len(kept) - min(v.retract, len(kept))
            tail = [(i, tj) for i, tj in kept[cut:] if 0 < first_new - tj <= bound]  # just before the new line: kept
            self._drop(PENDING_JUMP, len(kept) - cut - len(tail))
            kept = kept[:cut] + tail
        self._young = []
        return self._release(kept + [(i, tj) for i, tj, _ in adopted] + [(item, t)])

    @property
    def settled(self) -> bool:
        """Whether the time line is confirmed with nothing held: no young line, no candidate."""
        st = self.state
        return (st.last_s is not None and st.n >= self.params.confirm_n and not st.cands and not self._pending and not self._young
                and self._last_out is not None)

    def push_run(self, ts: np.ndarray) -> np.ndarray:
        """:meth:`push` of the longest leading run of the stamps ``ts`` whose verdicts are all
        ACCEPT, each released at once: their output times (empty: none such; push the next one
        by :meth:`push`). The items are the caller's (the stamps' rows).

        Why every verdict of the run is ACCEPT: on a :attr:`settled` line (confirmed: ``n >=
        confirm_n``; no candidates), a finite stamp within ``max_abs_s`` that is ahead of the
        newest by ``d`` with ``0 < d <= min_jump_s`` is within the jump bound (which is at least
        ``min_jump_s``), so :func:`step` accepts it, keeps the line confirmed (``n`` grows) and
        its candidates empty; :meth:`push` appends it to the young list and, the line being
        confirmed, releases that list at once: this one item. Its output time ``t + offset`` is
        past the last one's unless rounding makes them equal (then :meth:`_release` would start an
        epoch), so the run also stops there. The state after is :func:`step`'s: the newest stamp,
        the count, the period's running mean (each step in turn, as :func:`step` takes it) and
        the ACCEPT count."""
        st = self.state
        if not self.settled or not len(ts):
            return ts[:0]
        p = self.params
        d = np.diff(ts, prepend=st.last_s)
        ok = (d > 0.0) & (d <= p.min_jump_s) & (np.abs(ts) <= p.max_abs_s)
        out = ts + self._offset
        ok[0] &= out[0] > self._last_out
        ok[1:] &= out[1:] > out[:-1]
        m = len(ts) if ok.all() else int(np.argmin(ok))
        if not m:
            return ts[:0]
        period, n = _running_period(st.period_s, st.n, d[:m].tolist())
        self.state = ClockState(float(ts[m - 1]), n, period, (), _bump(st.counts, ACCEPT, m))
        self._last_out = float(out[m - 1])
        return out[:m]

    def finish(self) -> list[tuple[object, float]]:
        """The end of the stream: the young line is kept, candidates never confirmed are dropped."""
        for rest in self._pending.values():
            for _, _, why in rest:
                self._drop(why)
        self._pending = {}
        young, self._young = self._young, []
        return self._release(young)


def _running_period(period: float | None, n: int, steps: list[float]) -> tuple[float | None, int]:
    """:func:`step`'s running mean of the period and its count after accepting ``steps`` (the
    stamps' differences) in turn from ``period`` and ``n``: the same operations in the same order
    (a divisor of ``n`` up to 50, then 50), in two plain loops."""
    k = 0
    if period is None and steps:
        period, k, n = steps[0], 1, n + 1
    while k < len(steps) and n < 50:
        period = period + (steps[k] - period) / n
        n, k = n + 1, k + 1
    for dk in steps[k:]:
        period = period + (dk - period) / 50
    return period, n + len(steps) - k


def clean_times(ts: Iterable[float], params: ClockParams = DEFAULT_CLOCK, *, epoch_gap_s: float | None = None) -> CleanTimes:
    """Run :class:`TimeCleaner` over a whole column of stamps (a log's records, a cue CSV's ``t``):
    which to keep, their output times, and why the others were dropped."""
    ts = list(ts)
    cleaner = TimeCleaner(params, epoch_gap_s=epoch_gap_s)
    keep = [False] * len(ts)
    t_out = [math.nan] * len(ts)
    for i, t in enumerate(ts):
        for j, tj in cleaner.push(i, t):
            keep[j], t_out[j] = True, tj
    for j, tj in cleaner.finish():
        keep[j], t_out[j] = True, tj
    return CleanTimes(tuple(keep), tuple(t_out), dict(cleaner.reasons), cleaner.epochs)


__all__ = [
    "ABSURD", "ACCEPT", "ACCEPTED", "DEFAULT_CLOCK", "DUPLICATE", "EPOCH", "GAP", "NONFINITE", "OUTLIERS",
    "PENDING_BACK", "PENDING_JUMP", "REORDERED", "REPLACE",
    "ClockParams", "ClockState", "CleanTimes", "TimeCleaner", "Verdict", "clean_times", "jump_bound_s", "step",
]
