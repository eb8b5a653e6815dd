"""The MPC on the offline run's blocks (:mod:`cueing.offline`): its live ticks compiled, a stretch
of them at once, on the live loop's compiled pieces.

:func:`run_ticks` is, per tick, what :class:`cueing.live.LivePipeline` runs for the MPC: the
preview (:func:`cueing.mpc_arrays.preview_step`: the rows that arrived pushed into a copy of the
resampler's state that follows the feed, then the reference the resampler will present at the
coming ticks from the samples not yet delivered within :func:`cueing.pipeline.preview_window_s`
of the tick, as :func:`cueing.pipeline.deliveries` hands them) and :func:`cueing.chain.tick` with
:func:`cueing.mpc_arrays.mpc_array_targets` (the MPC's designs and state in the arrays of
:class:`cueing.mpc_arrays.MpcArrays`). :class:`MpcChain` is :mod:`cueing.offline`'s side of it:
the arrays, the copy of the resampler's state and the window of samples each block's ticks read.
The frames are :func:`cueing.pipeline.iter_ticks`' within 1e-9 (the arrays' QPs are solved by
DAQP's C routine, the Python MPC's by ``daqp.solve``: ``tests/test_offline_mpc.py``).
"""

from __future__ import annotations

import warnings

import numpy as np

from .chain import ChainState, tick
from .compiled import call_loaded
from .live import Preview
from .mpc_arrays import arrays_for, get_state, mpc_array_targets, preview_step, put_state
from .params import CueingParams
from .pipeline import design, drive_params, preview_window_s
from .resample import MotionRow
from .resample_arrays import ResamplerArrays, copied, grown, push
from .tick_columns import check_limits, store

#: :func:`run_ticks`' ``pos`` indices: the next sample to push into the copy of the resampler's
#: state, the end of the last tick's preview (both counted over the whole input), the block's
#: first tick not yet followed
F_NEXT, F_PREVIEW_END, F_TICK = 0, 1, 2


def run_ticks(params, c, drive, floats, ints, words, read, follow, scratch, memo, rows, base, t, t_ns, nexts, ref, out, limits, state,
              pos, k0, k1, look, n_ticks, dt_ns, presented, steps):
    """The MPC's ticks ``k0`` to ``k1 - 1`` of a block (all live) from the chain's ``state``,
    their outputs into ``out[k]`` and ``limits[k]`` (:func:`cueing.tick_columns.store`); returns
    the chain's state after the last. The block's ticks: their times ``t`` (and ``t_ns``, as the
    live loop rounds them), the feed's reference ``ref`` (n, 7) and, per tick, the first sample
    not delivered by it (``nexts``); ``rows`` the samples from ``base`` on, from the next to push
    to past the last tick's preview. With a preview (``n_ticks`` > 0), every tick from
    ``pos[F_TICK]`` on first pushes its arrivals into ``follow`` (the resampler's state as the
    feed had it), the ticks before ``k0`` (stale ones) nothing more; ``pos`` is updated in place."""
    context = (floats, ints, words, drive)
    for k in range(pos[F_TICK] if n_ticks else k0, k1):
        if n_ticks:
            t_s = t[k]
            i, j = pos[F_NEXT], nexts[k]
            e = max(pos[F_PREVIEW_END], j)  # the samples not yet delivered within look of the tick
            while e - base < rows.shape[0] and rows[e - base, 0] <= t_s + look:
                e += 1
            pos[F_NEXT], pos[F_PREVIEW_END], pos[F_TICK] = j, e, k + 1
            if k < k0:
                for q in range(i, j):
                    push(read, follow, t_s, rows[q - base])
                continue
            preview_step(read, follow, t_s, rows[i - base:j - base], True, scratch, memo, t_ns[k], dt_ns, n_ticks, rows[j - base:e - base], ref[k],
                         presented, steps, floats)
        r = ref[k]
        _, state, o = tick(params, c, drive, state, MotionRow(r[0], r[1], r[2], r[3], r[4], r[5], r[6]), mpc_array_targets, context)
        store(out[k], limits[k], o)
    return state


_LOOP: dict = {}


def _compiled_loop():
    if "loop" not in _LOOP:
        from .compiled import compile_chain_function

        _LOOP["loop"] = compile_chain_function(run_ticks, apart=("command_step",))
    return _LOOP["loop"]


class MpcChain:
    """One run's MPC for :class:`cueing.offline.Run`: the MPC's arrays (holding ``mpc``, the
    pipeline's MPC state at the run's start), what its preview runs on (:class:`cueing.live.Preview`,
    its copy of the resampler's state from ``resampler``, the feed's arrays at the run's start,
    and ``next_sample``, the feed's next sample to deliver), the loop compiled (``compiled`` not
    False) or plain Python. LookupError: no MPC arrays for this DAQP release."""

    def __init__(self, params: CueingParams, compiled: bool | None, mpc, resampler: ResamplerArrays, next_sample: int):
        from .compiled import coefficients_tuple, params_tuple

        self.params, self.coefficients, self.drive = params, design(params), drive_params(params)
        self.arrays = arrays_for(params, mpc)
        self.preview = Preview(params, self.arrays)
        self.preview.ahead.arrays = copied(resampler)
        self.look = preview_window_s(params)
        self.pos = np.array([next_sample, next_sample, 0], dtype=np.int64)
        self.loop = _compiled_loop() if compiled is not False else None
        if compiled and self.loop is None:
            raise RuntimeError("numba is not installed: the compiled loop is not available")
        self._tuples = (params_tuple(params), coefficients_tuple(self.coefficients), params_tuple(self.drive))
        self._block = None

    @property
    def first_needed(self) -> int:
        """The first sample the next ticks read (the window must keep it; without a preview the
        MPC reads none)."""
        return int(self.pos[F_NEXT]) if self.preview.n_ticks else 2**62

    def block(self, t: np.ndarray, ref: np.ndarray, nexts: np.ndarray, rows: np.ndarray, base: int, feed: ResamplerArrays, out: np.ndarray,
              limits: np.ndarray) -> None:
        """The next block's ticks (the feed's columns and the chain's outputs, all of the block's
        length), the window of samples (``rows`` from ``base`` on: from :attr:`first_needed` to past
        the block's last tick's preview) and the feed's arrays after the block (the copy of the
        resampler's state is given their room)."""
        pv = self.preview
        if pv.n_ticks:
            ahead = pv.ahead
            if ahead.arrays.observed.shape[0] < feed.observed.shape[0]:
                ahead.arrays = grown(ahead.arrays, feed.observed.shape[0])
            scratch, memo = ahead.sized(feed.observed.shape[0] // 2, rows.shape[0])
        else:
            scratch, memo = pv.ahead.sized(0, 0)
        t_ns = np.rint(t * 1e9).astype(np.int64)  # as the live loop rounds a tick's time
        self.pos[F_TICK] = 0
        self._block = (pv.read, pv.ahead.arrays, scratch, memo, rows, base, t, t_ns, nexts, ref, out, limits)

    def start(self, mpc) -> None:
        """The MPC's state (None: its first tick) into its arrays, for the next live tick."""
        put_state(self.arrays, mpc)

    def state(self):
        """The MPC's state its arrays hold (:class:`~cueing.mpc.MpcState`, None before its first tick)."""
        return get_state(self.arrays)

    def run(self, state: ChainState, k0: int, k1: int) -> ChainState:
        """The block's live ticks ``k0`` to ``k1 - 1`` (after following the stale ones before):
        the chain's state after them. ``k0 == k1``: only follow the feed to ``k1``."""
        pv, (read, follow, scratch, memo, rows, base, t, t_ns, nexts, ref, out, limits) = self.preview, self._block
        args = (*self._tuples, *self.arrays, read, follow, scratch, memo, rows, base, t, t_ns, nexts, ref, out, limits, state, self.pos, k0, k1,
                self.look, pv.n_ticks, pv.dt_ns, pv.presented, pv.steps)
        if self.loop is not None:
            try:
                state = call_loaded(self.loop, args)
                check_limits(limits[k0:k1])
                return state if type(state) is ChainState else ChainState(*state)
            except Exception as exc:  # numba's compile errors (a numba release that cannot type a stage)
                if type(exc).__module__.split(".")[0] != "numba":
                    raise
                warnings.warn(f"the compiled MPC failed to compile ({type(exc).__name__}); running it as plain Python", RuntimeWarning, stacklevel=2)
                self.loop = _LOOP["loop"] = None
        state = run_ticks(self.params, self.coefficients, self.drive, *args[3:])
        check_limits(limits[k0:k1])
        return state
