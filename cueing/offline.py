"""Offline runs on the compiled chain: ``polarstar cue``, ``compare``, ``replay --speed 0`` and
headless ``fly`` give the frames :func:`cueing.pipeline.iter_ticks` gives, in blocks of columns.

:func:`run_blocks` takes the samples as :class:`~cueing.types.MotionSample` objects or as blocks
of columns (:class:`~cueing.types.SampleColumns`: what ``CueCsvStream.blocks`` reads). Per block
of ticks, the feed (:func:`cueing.offline_feed.feed_ticks`: the delivery of each sample at the
first tick at or after its time as :func:`~cueing.pipeline.iter_ticks` delivers them, the
resampler in its array form, :mod:`cueing.resample_arrays`, and the staleness rule of
:func:`cueing.pipeline.feed_step`) runs as one compiled loop, then the chain,
:func:`cueing.chain.tick` with :func:`~cueing.chain.kkt_targets`, compiled over each stretch of
live ticks (:func:`_run_ticks`); a stale tick runs :func:`cueing.chain.fade_tick` in Python. Both
loops are compiled by numba through :func:`cueing.compiled.compile_chain_function` (the same
compiled stages as the batch evaluator, cached on disk). Without numba (or when it fails to
compile: a warning says so) the same loops run as plain Python, with the same numbers.
``algorithm = "mpc"`` runs its live ticks on the MPC's arrays (:mod:`cueing.offline_mpc`: the
live loop's compiled MPC tick and preview, a stretch of ticks at once), within 1e-9 of
``iter_ticks``; :func:`covers` says which runs go here, the others through ``iter_ticks``.

A :class:`Block` holds a stretch of ticks as arrays (the latest sample of each tick as an index,
made into a sample only when asked: :class:`~cueing.offline_feed.LatestSamples`); :func:`frames`
turns one into :class:`~cueing.types.CueFrame` s, :func:`table` into the cue CSV's columns
(:data:`cueing.columns.OUTPUT_COLUMNS`). ``tests/test_offline.py`` holds them equal to
``iter_ticks``' frames (``tests/test_offline_mpc.py`` the MPC's), ``tests/test_resample_arrays.py``
the feed to ``feed_step``'s ticks.
"""

from __future__ import annotations

import warnings
from typing import Iterable, Iterator, NamedTuple, Sequence

import numpy as np

from .chain import ChainState, algorithm_code, fade_tick, kkt_targets, tick
from .columns import FRAME_FIELDS, LIMIT_COLUMNS, OUTPUT_COLUMNS
from .compiled import call_loaded
from .params import CueingParams
from .offline_feed import END, FULL, MORE, P_LATEST, P_NEXT, P_READ, Grid, LatestSamples, _Samples, feed_ticks, n_ticks_to
from .pipeline import PipelineState, design, drive_params, initial_state, preview_window_s
from .resample import MotionRow
from .resample_arrays import grown, of_state, read_params, to_state
from .stages import washout_steady_state
from .tick_columns import CHAIN_FIELDS, LIMIT_NAMES, N_CHAIN
from .tick_columns import check_limits as _check_limits
from .tick_columns import store as _store
from .types import CueFrame, MotionSample, SampleColumns

_new = tuple.__new__

#: the ticks of one block (a bounded memory whatever the input's length)
BLOCK_TICKS = 4096
#: from how many ticks on the compiled chain pays for loading it (1-1.5 s with numba's
#: cache warm; the plain-Python loop runs some 5x slower per tick)
COMPILE_MIN_TICKS = 24_000


class Block(NamedTuple):
    """A stretch of ticks as columns: ``t`` (n,), ``ref`` (n, 6: fx fy fz p q r as presented),
    ``chain`` (n, 34: :data:`CHAIN_FIELDS`), ``limits`` (n, 3: codes into :data:`LIMIT_NAMES`),
    ``stale`` (n,), ``rejected`` (n,), ``playout`` (n,), ``latest`` (the latest source sample at
    each tick: a sequence, :class:`~cueing.offline_feed.LatestSamples`)."""

    t: np.ndarray
    ref: np.ndarray
    chain: np.ndarray
    limits: np.ndarray
    stale: np.ndarray
    rejected: np.ndarray
    playout: np.ndarray
    latest: Sequence


def compiled_for(n_ticks: float) -> bool | None:
    """``run_blocks``' ``compiled`` for a run of about ``n_ticks`` ticks: None (compiled where
    numba is installed) from :data:`COMPILE_MIN_TICKS` on, else False (plain Python: no numba
    to load). Both give the same numbers."""
    return None if n_ticks >= COMPILE_MIN_TICKS else False


def covers(params: CueingParams, n_ticks: float | None = None) -> bool:
    """Whether :func:`run_blocks` runs ``params`` for a run of about ``n_ticks`` ticks: classical
    and ROMA always; the MPC (:mod:`cueing.offline_mpc`, its preview as
    :func:`cueing.pipeline.deliveries` hands it) on a run long enough to pay for compiling it
    (:func:`compiled_for`) where numba and its disk cache are there, as the MPC's compiled loop
    gives ``iter_ticks``' frames within 1e-9, not bit for bit: other MPC runs (no ``n_ticks``
    given, a short run) go through ``iter_ticks``, whatever numba's cache holds."""
    if params.algorithm != "mpc":
        return preview_window_s(params) == 0.0
    if n_ticks is None or compiled_for(n_ticks) is False:
        return False
    import importlib.util

    from .compiled import cache_dir

    return importlib.util.find_spec("numba") is not None and cache_dir() is not None


# --- the loop that is compiled ----------------------------------------------------------------------


def _run_ticks(params, c, drive, algorithm, ref, state, out, limits):
    """:func:`cueing.chain.tick` with :func:`~cueing.chain.kkt_targets` (what
    :func:`cueing.pipeline.step` runs on a live feed) over the presented reference ``ref`` (n, 7:
    MotionRow's fields) from ``state``; writes each tick's outputs into ``out[k]`` and
    ``limits[k]`` (:func:`_store`); returns the chain's state after the last tick."""
    for k in range(len(ref)):
        r = ref[k]
        row = MotionRow(r[0], r[1], r[2], r[3], r[4], r[5], r[6])
        algorithm, state, o = tick(params, c, drive, state, row, kkt_targets, algorithm)
        _store(out[k], limits[k], o)
    return state


_LOOP: dict = {}


def _compiled_loop():
    if "loop" not in _LOOP:
        from .compiled import compile_chain_function

        _LOOP["loop"] = compile_chain_function(_run_ticks)
    return _LOOP["loop"]


class _Chain:
    """One run's chain: the parameters ready for the compiled loop (or the plain-Python one)."""

    def __init__(self, params: CueingParams, compiled: bool | None):
        from .compiled import coefficients_tuple, params_tuple

        self.params, self.coefficients, self.drive = params, design(params), drive_params(params)
        self.code = algorithm_code(params.algorithm, params.onset_mode)
        self.loop = _compiled_loop() if compiled is not False else None
        if compiled and self.loop is None:
            raise RuntimeError("numba is not installed: the compiled loop is not available")
        if self.loop is not None:
            self.args = (params_tuple(params), coefficients_tuple(self.coefficients), params_tuple(self.drive))

    def run(self, ref: np.ndarray, state: ChainState, out: np.ndarray, limits: np.ndarray) -> ChainState:
        if self.loop is not None:
            try:
                args = (*self.args, self.code, ref, state, out, limits)
                return _as_chain_state(call_loaded(self.loop, args))
            except Exception as exc:  # numba's compile errors (a numba release that cannot type a stage)
                if type(exc).__module__.split(".")[0] != "numba":
                    raise
                warnings.warn(f"the compiled chain failed to compile ({type(exc).__name__}); running it as plain Python", RuntimeWarning, stacklevel=2)
                self.loop = _LOOP["loop"] = None
        rows = [_new(MotionRow, r) for r in ref.tolist()]
        return _run_ticks(self.params, self.coefficients, self.drive, self.code, rows, state, out, limits)


def _as_chain_state(state) -> ChainState:
    """The compiled loop's state back as the chain's own types (numba returns them so already;
    this guards against a release that returns plain tuples)."""
    return state if type(state) is ChainState else ChainState(*state)


# --- the run ----------------------------------------------------------------------------------------


class _Buffers:
    """A block's ticks as they are run: what the feed writes (:func:`cueing.offline_feed.feed_ticks`)
    and the chain's outputs, in arrays."""

    def __init__(self, n: int):
        self.t = np.empty(n)
        self.ref = np.empty((n, 7))  # MotionRow's fields (the time too: the chain reads it)
        self.stale = np.empty(n, dtype=bool)
        self.rejected = np.empty(n, dtype=np.int64)
        self.playout = np.empty(n)
        self.latest = np.empty(n, dtype=np.int64)
        self.next = np.empty(n, dtype=np.int64)  # per tick, the first sample not delivered by it
        self.chain = np.empty((n, N_CHAIN))
        self.limits = np.empty((n, 3), dtype=np.int64)


_FEED: dict = {}


def _compiled_feed():
    if "feed" not in _FEED:
        from .compiled import compile_chain_function

        _FEED["feed"] = compile_chain_function(feed_ticks)
    return _FEED["feed"]


def _run_feed(loop, *args):
    """The feed loop, compiled (``loop``) or, without it or when it fails to compile, as plain Python."""
    if loop is not None:
        try:
            return call_loaded(loop, args), loop
        except Exception as exc:  # numba's compile errors
            if type(exc).__module__.split(".")[0] != "numba":
                raise
            warnings.warn(f"the compiled feed failed to compile ({type(exc).__name__}); running it as plain Python", RuntimeWarning, stacklevel=3)
            _FEED["feed"] = None
    return feed_ticks(*args), None


class Run:
    """:func:`run_blocks`' result: iterate (once) for the blocks; ``state`` is the pipeline's
    state after the last tick of the last block (as ``iter_ticks``' last), ``ticks`` how many
    ticks the blocks hold.

    Per block, the feed (:func:`cueing.offline_feed.feed_ticks`: the delivery, the resampler and
    the staleness rule of :func:`cueing.pipeline.step`) over the block's ticks, then the chain: a
    stretch of live ticks at once on the compiled chain, a stale tick by ``fade_tick``."""

    def __init__(self, params: CueingParams, samples, state: PipelineState | None, t_start_s, t_end_s, block_ticks: int, compiled, n_ticks=None, arrival_offset_s=0.0):
        self.params = params
        self._mpc = None  # the MPC's chain (cueing.offline_mpc.MpcChain), for algorithm = "mpc"
        self._chain = _Chain(params, compiled) if params.algorithm != "mpc" else None
        self._loop = _compiled_feed() if compiled is not False else None
        st = state or initial_state(params)
        self._state, self._state_ticks = st, 0
        self.ticks = 0
        self._src = src = _Samples(samples)
        self._ended = src.empty_first() and t_start_s is None
        self.t0_s = None if self._ended else (float(src.rows[0, 0]) if t_start_s is None else t_start_s)  # the first tick's time
        if self._ended:
            return
        t0, dt = self.t0_s, params.dt_s
        grid = Grid(t0, dt, 0, 0, -1, arrival_offset_s)
        if n_ticks is not None:
            n_fixed = n_ticks
        elif t_end_s is not None:
            n_fixed = n_ticks_to(grid, t_end_s)
        elif isinstance(samples, Sequence) and not (len(samples) and isinstance(samples[-1], SampleColumns)):
            n_fixed = n_ticks_to(grid, samples[-1].t_s if len(samples) else t0)
        else:
            n_fixed = -1
        self._grid = Grid(float(t0), float(dt), round(t0 * 1e9), round(dt * 1e9), int(n_fixed), float(arrival_offset_s))
        if abs(self._grid.t0_ns) > 2**62:  # beyond the compiled loop's integers: the nanosecond grid in Python's
            self._loop = None
        self._read_params = read_params(params)
        self._arrays = of_state(st.resampler)
        self._pos = np.array([0, min(1, src.rows.shape[0]), -1], dtype=np.int64)
        self._k = 0
        self._before = st.latest
        self._primed, self._chain_state, self._stale = st.washout_primed, st.chain, st.stale
        self._buf = _Buffers(block_ticks)
        self._mpc_restart = False  # whether a stale tick forgot the MPC's state (pipeline.step)
        if params.algorithm == "mpc":
            from .offline_mpc import MpcChain

            self._mpc = MpcChain(params, compiled, st.mpc, self._arrays, int(self._pos[P_NEXT]))

    @property
    def state(self) -> PipelineState:
        if self._state_ticks != self.ticks:
            st = self._state
            latest = self._pos[P_LATEST]
            sample = self._before if latest < 0 else self._src.sample(int(latest))
            mpc = self._mpc.state() if self._mpc is not None and not self._stale else None
            self._state = _new(PipelineState, (to_state(self._arrays), self._primed, self._chain_state, mpc, self._stale, sample, st.ticks + self.ticks - self._state_ticks))
            self._state_ticks = self.ticks
        return self._state

    def __iter__(self) -> Iterator[Block]:
        while not self._ended:
            n = self._fill()
            if n:
                yield self._block(n)

    def _fill(self) -> int:
        """The feed over the next block's ticks (fewer when the run ends): how many."""
        buf, src, pos, n = self._buf, self._src, self._pos, 0
        while True:
            (why, self._k, n), self._loop = _run_feed(self._loop, self._read_params, self._arrays, self._grid, src.rows, src.base, src.done, pos, self._k,
                                                     buf.t, buf.ref, buf.stale, buf.rejected, buf.playout, buf.latest, buf.next, n)
            if why == FULL:
                return n
            if why == END:
                self._ended = True
                return n
            if why == MORE:
                src.more(self._keep())
            else:  # GROW: room in the playout window for every sample in hand
                self._arrays = grown(self._arrays, src.base + src.rows.shape[0] - int(pos[P_NEXT]))

    def _keep(self) -> int:
        """The first sample the window must keep: the next to deliver, the last read (the end of
        a lazy input is found from it) and the MPC's next to follow."""
        keep = min(int(self._pos[P_NEXT]), max(0, int(self._pos[P_READ]) - 1))
        return min(keep, self._mpc.first_needed) if self._mpc is not None else keep

    def _reach(self, n: int) -> None:
        """Read on until the window holds the samples of the preview of the block's last tick (and one after)."""
        src, t_end = self._src, float(self._buf.t[n - 1]) + self._mpc.look
        while not src.done and (src.rows.shape[0] == 0 or src.rows[-1, 0] <= t_end):
            src.more(self._keep())

    def _run_chain(self, n: int) -> None:
        """The chain over the block's ``n`` ticks: stretches of live ticks compiled, stale ticks fading home."""
        params, buf, chain, mpc = self.params, self._buf, self._chain, self._mpc
        if mpc is not None:
            if mpc.look:
                self._reach(n)
            mpc.block(buf.t[:n], buf.ref[:n], buf.next[:n], self._src.rows, self._src.base, self._arrays, buf.chain[:n], buf.limits[:n])
        stale = buf.stale[:n]
        stale_at = np.flatnonzero(stale).tolist() + [n]
        k, s = 0, 0
        while k < n:
            if stale[k]:  # fade home; the filters restart in steady state on the first sample back
                self._chain_state, out = fade_tick(params, drive_params(params), self._chain_state, not self._stale)
                _store(buf.chain[k], buf.limits[k], out)
                _check_limits(buf.limits[k])
                self._primed, self._stale, self._mpc_restart = False, True, True
                k += 1
                continue
            while stale_at[s] < k:
                s += 1
            e = stale_at[s]
            if not self._primed:
                coefficients = (chain or mpc).coefficients
                self._chain_state, self._primed = self._chain_state._replace(washout=washout_steady_state(coefficients, _new(MotionRow, buf.ref[k].tolist()))), True
            if mpc is not None:
                if self._mpc_restart:  # the MPC starts afresh after a stale tick
                    mpc.start(None)
                    self._mpc_restart = False
                self._chain_state = mpc.run(self._chain_state, k, e)
            else:
                self._chain_state = chain.run(buf.ref[k:e], self._chain_state, buf.chain[k:e], buf.limits[k:e])
                _check_limits(buf.limits[k:e])
            self._stale = False
            k = e
        if mpc is not None:
            mpc.run(self._chain_state, n, n)  # the MPC's copy of the resampler's state follows the last stale ticks

    def _block(self, n: int) -> Block:
        self._run_chain(n)
        buf, src = self._buf, self._src
        latest = buf.latest[:n].copy()
        first = int(latest.min())
        block = Block(buf.t[:n].copy(), buf.ref[:n, 1:].copy(), buf.chain[:n].copy(), buf.limits[:n].copy(), buf.stale[:n].copy(),
                      buf.rejected[:n].copy(), buf.playout[:n].copy(), LatestSamples(latest, src.blocks_from(max(first, 0)), self._before))
        keep = min(int(self._pos[P_NEXT]), max(0, int(self._pos[P_READ]) - 1))
        if self._pos[P_LATEST] >= 0:
            keep = min(keep, int(self._pos[P_LATEST]))
        src.forget_before(keep)
        self.ticks += n
        return block


def run_blocks(
    params: CueingParams,
    samples: Iterable[MotionSample],
    state: PipelineState | None = None,
    t_start_s: float | None = None,
    t_end_s: float | None = None,
    *,
    block_ticks: int = BLOCK_TICKS,
    compiled: bool | None = None,
    n_ticks: int | None = None,
    arrival_offset_s: float = 0.0,
) -> Run:
    """The run :func:`cueing.pipeline.iter_ticks` makes of these arguments (the same ticks, the same
    numbers), as :class:`Block` s of at most ``block_ticks`` ticks. ``samples`` may be a lazy
    iterable (read as far as a tick needs). ``compiled``: None = the compiled chain when numba is
    installed, False = plain Python. ``n_ticks``: run exactly this many ticks from ``t_start_s``
    (a headless flight's count; the feed goes stale when the samples end before).
    ``arrival_offset_s``: each sample is delivered at the first tick at or after its time less
    this (a log replayed from run time 0, stamped with its own clock; not for the MPC, whose
    preview is ``iter_ticks``'). The MPC runs here whatever the run's length (:func:`covers` says
    when a caller should send it here); LookupError when its arrays are not available
    (:func:`cueing.mpc_arrays.arrays_for`)."""
    if params.algorithm == "mpc":
        if arrival_offset_s:
            raise ValueError("the MPC's blocks deliver each sample at its own time (no arrival offset): use cueing.pipeline.iter_ticks")
    elif not covers(params):
        raise ValueError(f"the compiled chain does not run {params.algorithm!r}: use cueing.pipeline.iter_ticks")
    return Run(params, samples, state, t_start_s, t_end_s, block_ticks, compiled, n_ticks, arrival_offset_s)


def simulate(params: CueingParams, samples: Sequence[MotionSample], **kw) -> tuple[PipelineState, list[CueFrame]]:
    """:func:`cueing.pipeline.simulate`'s result (the same keywords), on the compiled chain where
    it runs these parameters (:func:`covers`), else through ``simulate`` itself."""
    samples = list(samples)
    span_s = (samples[-1].t_s - samples[0].t_s) if samples else 0.0
    if not covers(params, span_s / params.dt_s):
        from .pipeline import simulate as simulate_live

        return simulate_live(params, samples, **kw)
    run = run_blocks(params, samples, kw.get("state"), kw.get("t_start_s"), kw.get("t_end_s"), compiled=compiled_for(span_s / params.dt_s))
    out: list[CueFrame] = []
    for block in run:
        out += frames(block)
    return run.state, out


# --- what a block gives -------------------------------------------------------------------------------


def frames(block: Block) -> list[CueFrame]:
    """The block's ticks as the frames ``iter_ticks`` gives (CueFrame objects)."""
    ch = block.chain.tolist()
    ref = block.ref.tolist()
    names = LIMIT_NAMES
    out = []
    for k, (t, r, c, lim, stale, rej, play, latest) in enumerate(zip(block.t.tolist(), ref, ch, block.limits.tolist(), block.stale.tolist(),
                                                                   block.rejected.tolist(), block.playout.tolist(), block.latest)):
        out.append(CueFrame(
            t_s=t,
            ref_specific_force_mps2=(r[0], r[1], r[2]),
            ref_omega_radps=(r[3], r[4], r[5]),
            cab_rad=(c[0], c[1], c[2]),
            cab_rate_radps=(c[15], c[16], c[17]),
            cab_accel_radps2=(c[18], c[19], c[20]),
            motors_rad=(c[3], c[4], c[5]),
            motor_speed_radps=(c[21], c[22], c[23]),
            cab_specific_force_mps2=(c[6], c[7], c[8]),
            cab_omega_radps=(c[9], c[10], c[11]),
            kkt_case=(int(c[12]), int(c[13]), int(c[14])),
            limit_active=(names[lim[0]], names[lim[1]], names[lim[2]]),
            stale=stale,
            rejected_samples=rej,
            aircraft=latest,
            motor_attitude_error_rad=c[33],
            cab_cmd_rad=(c[24], c[25], c[26]),
            cab_cmd_rate_radps=(c[27], c[28], c[29]),
            cab_cmd_accel_radps2=(c[30], c[31], c[32]),
            playout_delay_s=play,
        ))
    return out


def _field_columns(block: Block) -> dict[str, np.ndarray]:
    """Each frame field's values over the block but the limit names: (n,) or (n, 3) arrays."""
    cols: dict[str, np.ndarray] = {"t_s": block.t, "ref_specific_force_mps2": block.ref[:, 0:3], "ref_omega_radps": block.ref[:, 3:6]}
    for name, first in CHAIN_FIELDS:
        cols[name] = block.chain[:, first] if name == "motor_attitude_error_rad" else block.chain[:, first:first + 3]
    cols["kkt_case"] = cols["kkt_case"].astype(np.int64)
    cols["stale"] = block.stale.astype(np.int64)
    cols["rejected_samples"] = block.rejected
    cols["playout_delay_s"] = block.playout
    return cols


def table_numbers(block: Block, out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The block's rows of the cue CSV (:data:`cueing.columns.OUTPUT_COLUMNS`) as floats, an
    (n, columns) array: the numbers, the KKT cases, ``stale`` and ``rejected`` (integers, exact
    as floats), and each limit name's code into :data:`LIMIT_NAMES`; and per column whether it
    holds integers (a bool array: the codes too). ``out``: an (n, columns) float array to fill
    (every column is written) and return, in place of a new one."""
    cols = _field_columns(block)
    n = block.t.shape[0]
    numbers = np.zeros((n, len(OUTPUT_COLUMNS))) if out is None else out
    if numbers.shape != (n, len(OUTPUT_COLUMNS)):
        raise ValueError(f"table_numbers: out is {numbers.shape}, the block's table is {(n, len(OUTPUT_COLUMNS))}")
    integer = np.zeros(len(OUTPUT_COLUMNS), dtype=bool)
    at = 0
    for name, columns in FRAME_FIELDS:
        width = len(columns)
        v = block.limits if name == "limit_active" else cols[name].reshape(n, width)
        numbers[:, at:at + width] = v
        integer[at:at + width] = v.dtype != float
        at += width
    return numbers, integer


def table_arrays(block: Block, names: Sequence = LIMIT_NAMES) -> tuple[np.ndarray, np.ndarray]:
    """The block's rows of the cue CSV (:data:`cueing.columns.OUTPUT_COLUMNS`, as
    :func:`cueing.columns.frame_values` gives them: floats, the KKT cases, ``stale`` and
    ``rejected`` as ints, the limit names as strings) as an (n, columns) object array, and the
    same numbers as floats (0 at the limit names). ``names``: what stands for each limit name
    (by code; a writer may want them pre-encoded)."""
    numbers, integer = table_numbers(block)
    text_at = OUTPUT_COLUMNS.index(LIMIT_COLUMNS[0])
    numbers[:, text_at:text_at + 3] = 0.0
    obj = numbers.astype(object)  # numpy's floats become Python's
    obj[:, integer] = numbers[:, integer].astype(np.int64).astype(object)  # and its ints Python's ints
    lookup = np.empty(len(names), dtype=object)
    for i, name in enumerate(names):
        lookup[i] = name
    obj[:, text_at:text_at + 3] = lookup[block.limits]
    return obj, numbers


def table(block: Block) -> list[list]:
    """:func:`table_arrays`' rows, as lists."""
    return table_arrays(block)[0].tolist()
