"""The offline feed over arrays: :func:`cueing.pipeline.feed_step` tick after tick, as
:mod:`cueing.offline` delivers the samples (each at the first tick at or after its time, less an
arrival offset), in one loop that compiles.

:func:`feed_ticks` runs the tick grid (:func:`cueing.pipeline.tick_times`' nanosecond grid), the
delivery and the end of a run as :func:`cueing.pipeline.iter_ticks` finds them, the resampler in
its array form (:mod:`cueing.resample_arrays`) and the staleness rule, over a window of samples
given as an (m, 7) array (:class:`~cueing.resample.MotionRow`'s fields), writing each tick's time,
reference, staleness, rejected count, playout delay, latest sample and next sample to deliver
(indices) into arrays. It
stops when the arrays are full, the run ends, it needs samples beyond the window (the caller
reads more) or the playout window's array must grow; each of these before the tick it concerns,
so calling again goes on exactly where it stopped. :class:`_Samples` is the caller's side: the
window over a stream of :class:`~cueing.types.SampleColumns` (or of samples, put into columns).
``tests/test_offline.py`` holds it equal to ``feed_step``.
"""

from __future__ import annotations

import math
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from kinematics import G_MPS2

from .resample_arrays import S_LAST_ARRIVAL, S_REJECTED, ReadParams, ResamplerArrays, playout_delay, push, read, room
from .types import MotionSample, SampleColumns

#: why :func:`feed_ticks` stopped
FULL, END, MORE, GROW = 0, 1, 2, 3
#: :data:`FeedPosition` indices: the next sample to deliver, how many samples the run has read
#: (``iter_ticks``' reading, which decides where a lazy input's run ends), the latest one taken
#: (-1: none yet in this run); all counted over the whole input
P_NEXT, P_READ, P_LATEST = 0, 1, 2


class Grid(NamedTuple):
    """The run's ticks: the first's time ``t0_s`` (and in ns), the tick (and in ns), how many
    (``n_fixed``; -1: until the input ends, as ``iter_ticks`` ends a lazy input) and the arrival
    offset (a sample arrives at its time less this)."""

    t0_s: float
    dt_s: float
    t0_ns: int
    dt_ns: int
    n_fixed: int
    arrival_offset_s: float


def n_ticks_to(grid: Grid, t_end_s: float) -> int:
    """The ticks from the first to ``t_end_s`` (as :func:`cueing.pipeline.tick_times` counts them)."""
    return int(math.floor((t_end_s - grid.t0_s) / grid.dt_s + 1e-9)) + 1


def _read_to(grid: Grid, k: int, t: float, rows: np.ndarray, base: int, n_read: int) -> int:
    """How many samples ``iter_ticks`` has n_read once it knows whether tick ``k`` runs (it reads on
    while the last sample n_read is not past the tick, or its tick count does not pass ``k``); -1:
    the window ends first."""
    m = rows.shape[0]
    while n_read == 0 or rows[n_read - 1 - base, 0] <= t + 1e-9 or k >= n_ticks_to(grid, rows[n_read - 1 - base, 0]):
        if n_read - base == m:
            return -1
        n_read += 1
    return n_read


def feed_ticks(p: ReadParams, st: ResamplerArrays, grid: Grid, rows: np.ndarray, base: int, done: bool, pos: np.ndarray, k: int,
               out_t: np.ndarray, out_ref: np.ndarray, out_stale: np.ndarray, out_rejected: np.ndarray, out_playout: np.ndarray,
               out_latest: np.ndarray, out_next: np.ndarray, n: int) -> tuple[int, int, int]:
    """The feed from tick ``k`` on, into the outputs from index ``n``: ``rows`` the samples
    ``base`` on (``done``: the input ends with them), ``pos`` (:data:`P_NEXT` ...) updated in
    place; ``out_next`` takes, per tick, the index of the first sample not delivered by it (a
    tick's samples are those from the last tick's on). Returns ``(why, k, n)``: why it stopped (:data:`FULL` ...), the next tick, the outputs written."""
    m = rows.shape[0]
    offset = grid.arrival_offset_s
    while n < out_t.shape[0]:
        t = (grid.t0_ns + k * grid.dt_ns) / 1e9
        n_read = pos[P_READ]
        if grid.n_fixed < 0:
            r = _read_to(grid, k, t, rows, base, n_read)
            if r < 0:
                if not done:
                    pos[P_READ] = base + m
                    return MORE, k, n
                r = base + m
            n_read = r
            if k >= n_ticks_to(grid, rows[n_read - 1 - base, 0] if n_read else grid.t0_s):
                pos[P_READ] = n_read
                return END, k, n
        elif k >= grid.n_fixed:
            return END, k, n
        i = j = pos[P_NEXT]
        while True:  # the samples due by this tick (reading one past them)
            if j >= n_read:
                if j - base < m:
                    n_read = j + 1
                elif not done:
                    pos[P_READ] = n_read
                    return MORE, k, n
                else:
                    break
            tj = rows[j - base, 0] - offset if offset else rows[j - base, 0]
            if tj > t + 1e-9:
                break
            j += 1
        pos[P_READ] = n_read
        if not room(st, j - i):
            return GROW, k, n
        latest = pos[P_LATEST]
        for q in range(i, j):
            if push(p, st, t, rows[q - base]):
                latest = q
        pos[P_NEXT], pos[P_LATEST] = j, latest
        ref = out_ref[n]
        if not read(p, st, t, ref):
            ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6] = t, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0
            out_stale[n] = True
        else:
            last = st.scalars[S_LAST_ARRIVAL]
            out_stale[n] = last != last or (t - last) > p.stale_timeout_s
        out_t[n] = t
        out_rejected[n] = int(st.scalars[S_REJECTED])
        out_playout[n] = playout_delay(p, st, t)
        out_latest[n] = latest
        out_next[n] = j
        k += 1
        n += 1
    return FULL, k, n


class _Samples:
    """The input as a window of columns for :func:`feed_ticks`: ``rows`` (the samples from
    ``base`` on: from the next one to deliver, and the latest one taken, to the last one read),
    ``done`` when the input has no more; :meth:`more` reads the next block, :meth:`sample` gives the
    sample of an index. ``samples``: MotionSample objects and :class:`SampleColumns` blocks, in
    any mix (a run of samples is put into columns as it comes)."""

    BATCH = 1024

    def __init__(self, samples: Iterable):
        self._it = iter(samples)
        self.rows = np.zeros((0, 7))
        self.base = 0
        self.done = False
        self._blocks: list[tuple[int, SampleColumns]] = []  # (first index, block): those the window and the latest reach
        self._end = 0  # the index after the last sample read

    def _read(self) -> None:
        """The next block of the input into the list (two when samples came before a block)."""
        pending: list[MotionSample] = []
        for item in self._it:
            if isinstance(item, SampleColumns):
                if pending:
                    self._add(SampleColumns.of_samples(pending))
                    pending = []
                if item.n:
                    self._add(item)
                    return
                continue
            pending.append(item)
            if len(pending) >= self.BATCH:
                self._add(SampleColumns.of_samples(pending))
                return
        self.done = True
        if pending:
            self._add(SampleColumns.of_samples(pending))

    def _add(self, block: SampleColumns) -> None:
        self._blocks.append((self._end, block))
        self._end += block.n

    def more(self, keep_from: int) -> bool:
        """Read the next block into the window, dropping the samples before ``keep_from``; False
        when the input has ended."""
        start = len(self._blocks)
        self._read()
        new = [b.rows for _, b in self._blocks[start:]]
        if not new:
            return False
        keep_from = min(max(keep_from, self.base), self.base + self.rows.shape[0])
        self.rows = np.concatenate([self.rows[keep_from - self.base:], *new])
        self.base = keep_from
        return True

    def forget_before(self, index: int) -> None:
        """Drop the blocks wholly before sample ``index`` (nothing reaches them any more)."""
        blocks = self._blocks
        while len(blocks) > 1 and blocks[1][0] <= index:
            blocks.pop(0)

    def sample(self, i: int) -> MotionSample:
        """The sample of index ``i`` (one the run still reaches)."""
        for start, block in reversed(self._blocks):
            if i >= start:
                return block.sample(i - start)
        raise IndexError(i)

    def blocks_from(self, index: int) -> list[tuple[int, SampleColumns]]:
        """The blocks holding the samples from ``index`` to the last read (a run's block keeps them)."""
        return [(s, b) for s, b in self._blocks if s + b.n > index]

    def empty_first(self) -> bool:
        """Read until the first sample; True when the input has none."""
        while self.rows.shape[0] == 0 and not self.done:
            self.more(0)
        return self.rows.shape[0] == 0


class LatestSamples(Sequence):
    """The latest source sample at each tick of a block (``Block.latest``): an index per tick into
    the run's samples, each made into a :class:`MotionSample` only when asked (-1: ``before``,
    the state's latest at the run's start)."""

    def __init__(self, index: np.ndarray, blocks: list[tuple[int, SampleColumns]], before: MotionSample | None):
        self.index, self._blocks, self._before = index, blocks, before

    def __len__(self) -> int:
        return self.index.shape[0]

    def sample(self, i: int) -> MotionSample | None:
        """The sample of index ``i`` of the run (-1: ``before``)."""
        if i < 0:
            return self._before
        for start, block in reversed(self._blocks):
            if i >= start:
                return block.sample(i - start)
        raise IndexError(i)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self.sample(i) for i in self.index[k].tolist()]
        return self.sample(int(self.index[k]))

    def __iter__(self):
        last, s = None, None
        for i in self.index.tolist():
            if i != last:
                last, s = i, self.sample(i)
            yield s
