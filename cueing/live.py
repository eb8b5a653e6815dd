"""The live loop's chain on numba's compiled copy of it: :class:`LivePipeline`.

:class:`LivePipeline` is a :class:`cueing.pipeline.Pipeline` (the same ``step``, the same frames,
within 1e-12: ``tests/test_live_compiled.py``) whose live ticks of the classical washout and ROMA
run :func:`cueing.chain.tick` with :func:`~cueing.chain.kkt_targets` compiled by numba
(:func:`cueing.compiled.compile_chain_function`, cached on disk: the same compiled stages as the
offline runs), and its MPC ticks with :func:`cueing.mpc_arrays.mpc_array_targets` (the MPC's
designs and state in the arrays of :class:`cueing.mpc_arrays.MpcArrays`). The MPC's preview (what
:func:`cueing.pipeline.mpc_preview` gives, the reference the resampler will present at the coming
ticks) is compiled too, into the arrays before the tick: :func:`cueing.mpc_arrays.preview_step`
runs :func:`cueing.resample_arrays.presented_ahead_step` on a copy of the resampler's state,
kept in arrays by pushing each tick's arrivals into them, with each preview sample converted once
and the last tick's prediction reused where it holds, all in
:class:`cueing.resample_arrays.AheadArrays` (the Python path's memo,
:attr:`cueing.mpc.MpcState.ahead`, stays None). Everything else is :func:`cueing.pipeline.step`'s
own code in Python: the feed (resampler, staleness), the fade home on a stale feed, the MPC
without the arrays (another daqp release).

Between ticks the chain's state stays in a float array, the form the compiled tick reads and
writes (:func:`load` generates the code that turns a :class:`~cueing.chain.ChainState` into the
array and back from the state's own shape): handing numba the nested NamedTuples themselves costs
some ten times the tick (numba types each argument and builds every NamedTuple back as a Python
object), arrays cost well under a microsecond. ``LivePipeline.state`` gives the state as the
Python path has it (read from the array on demand).

Compiling the chain takes about 50 s of CPU, loading a tick from numba's disk cache 0.5-1 s: the
live loop never does either on its 10 ms path. :func:`load` with ``compile=False`` gives the
compiled chain only when it is in the cache (:func:`ready`), ``None`` otherwise, with only the
tick of the run's algorithm loaded (each tick loaded costs resident memory); :func:`warm` loads
the other on a thread of the caller's (``app.runtime`` does when the algorithm changes mid-run,
the ticks going on in Python meanwhile, then :meth:`LivePipeline.retry_compiled`).
:func:`compile_ahead` compiles both into the cache (what ``app.runtime`` runs in a process of its
own, at low priority, while the first live run goes on the plain-Python chain).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import sys
from typing import NamedTuple, Sequence

import numpy as np

from kinematics import G_MPS2

from . import resample as rs
from .chain import ChainState, algorithm_code, at_home, fade_tick
from .compiled import cache_dir, coefficients_tuple, compile_chain_function, entry_point, params_tuple
from .params import CueingParams
from .pipeline import Pipeline, PipelineState, _frame, design, drive_params, feed_step, step
from .resample import MotionRow
from .resample_arrays import AheadArrays, read_params
from .stages import WashoutState, washout_steady_state
from .tick_columns import LIMIT_NAMES
from .types import CueFrame, MotionSample

_new = tuple.__new__

#: the compiled tick's output per tick: :data:`cueing.tick_columns.CHAIN_FIELDS` (34 floats)
_N_OUT = 34
#: the file, in numba's cache folder for this source (:func:`cueing.compiled.cache_dir`), that says
#: the compiled live tick is cached there (its text: the numba and Python versions it was compiled by)
READY_FILE = "live-ready"
#: the generated module of the live tick, in the same folder
GLUE_FILE = "live_glue.py"


# --- the state's array form, generated from its shape -------------------------------------------


def _shape_code(template: tuple, alias: str) -> tuple[str, list[str], list[str], int]:
    """Code for ``template``'s type (a NamedTuple of NamedTuples, tuples, floats, ints, bools and
    strings): the expression that builds it from the floats ``a[0] ...`` (its strings from
    ``t[0] ...``, :func:`_strings`), the statements that write an instance ``s``'s numbers into
    ``a``, the imports of its classes (named ``alias`` and a number), and how many floats it takes."""
    classes: dict[type, str] = {}
    pack: list[str] = []
    n = n_str = 0

    def build(v, path: str) -> str:
        nonlocal n, n_str
        if isinstance(v, tuple):
            parts = [build(x, f"{path}[{i}]") for i, x in enumerate(v)]
            if type(v) is tuple:
                return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
            name = classes.setdefault(type(v), f"{alias}{len(classes)}")
            return f"{name}({', '.join(parts)})"
        if isinstance(v, str):
            n_str += 1
            return f"t[{n_str - 1}]"
        i, n = n, n + 1
        if isinstance(v, bool):
            pack.append(f"    a[{i}] = 1.0 if {path} else 0.0")
            return f"a[{i}] != 0.0"
        if isinstance(v, int):
            pack.append(f"    a[{i}] = float({path})")
            return f"int(a[{i}])"
        if isinstance(v, float):
            pack.append(f"    a[{i}] = {path}")
            return f"a[{i}]"
        raise TypeError(f"the live tick's arguments hold a {type(v).__name__}: it keeps floats, ints, bools and strings only")

    expr = build(template, "s")
    imports = [f"from {cls.__module__} import {cls.__qualname__} as {name}" for cls, name in classes.items()]
    return expr, pack, imports, n


def _strings(v) -> tuple:
    """The strings of ``v`` (nested tuples) in order: the ``t`` of :func:`_shape_code`'s expression."""
    if isinstance(v, str):
        return (v,)
    if isinstance(v, tuple):
        return tuple(x for part in v for x in _strings(part))
    return ()


_GLUE = '''"""Generated by cueing.live from the shapes of cueing.chain.ChainState and of the chain's
parameters: the live tick that numba compiles (its state and parameters in float arrays)."""

from cueing.chain import kkt_targets, tick
from cueing.mpc_arrays import mpc_array_targets
from cueing.tick_columns import store as _store
{imports}

#: floats of the chain's state, of its parameters, of the washout's coefficients, of the drives' parameters
STATE_SIZE, PARAMS_SIZE, COEFFICIENTS_SIZE, DRIVE_SIZE = {sizes}


def unpack(a, t=()):
    """The chain's state from its floats ``a``."""
    return {unpack}


def pack(s, a):
    """The chain's state ``s`` into its floats ``a``."""
{pack}


def unpack_params(a, t):
    """The chain's parameters (cueing.compiled.params_tuple) from their numbers ``a`` and strings ``t``."""
    return {unpack_params}


def pack_params(s, a):
{pack_params}


def unpack_coefficients(a, t=()):
    return {unpack_coefficients}


def pack_coefficients(s, a):
{pack_coefficients}


def unpack_drive(a, t=()):
    return {unpack_drive}


def pack_drive(s, a):
{pack_drive}


def live_tick(params, strings, coefficients, drive, algorithm, row, state, out, limits):
    """cueing.chain.tick with kkt_targets on the state in ``state`` (updated in place), the
    parameters from their arrays; the tick's outputs into ``out`` and ``limits``
    (cueing.tick_columns.store)."""
    p, c, d = unpack_params(params, strings), unpack_coefficients(coefficients), unpack_drive(drive)
    _, s, o = tick(p, c, d, unpack(state), row, kkt_targets, algorithm)
    pack(s, state)
    _store(out, limits, o)


def live_mpc_tick(params, strings, coefficients, drive, floats, ints, words, row, state, out, limits):
    """live_tick with the MPC's targets stage on its arrays (cueing.mpc_arrays)."""
    p, c, d = unpack_params(params, strings), unpack_coefficients(coefficients), unpack_drive(drive)
    _, s, o = tick(p, c, d, unpack(state), row, mpc_array_targets, (floats, ints, words, d))
    pack(s, state)
    _store(out, limits, o)

'''


def _templates() -> tuple:
    """Instances of the live tick's state and parameters, whose shapes the generated code has."""
    from .params import DEFAULT_PARAMS

    return (at_home(WashoutState()), params_tuple(DEFAULT_PARAMS), coefficients_tuple(design(DEFAULT_PARAMS)), params_tuple(drive_params(DEFAULT_PARAMS)))


def glue_source() -> str:
    """The generated module's text for the chain's present state and parameters."""
    parts: dict[str, str] = {}
    imports: list[str] = []
    sizes: list[str] = []
    for name, alias, template in zip(("", "_params", "_coefficients", "_drive"), ("_S", "_P", "_C", "_D"), _templates()):
        expr, pack, more, n = _shape_code(template, alias)
        parts["unpack" + name], parts["pack" + name] = expr, "\n".join(pack) or "    pass"
        imports += more
        sizes.append(str(n))
    return _GLUE.format(imports="\n".join(imports), sizes=", ".join(sizes), **parts)


_LOADED: dict = {}


def _glue_module(where: str):
    """The generated module, written into ``where`` (only when its text changed: numba's cache
    of it is keyed by the file's time) and imported."""
    if "module" in _LOADED:
        return _LOADED["module"]
    path = os.path.join(where, GLUE_FILE)
    text = glue_source()
    try:
        with open(path, encoding="utf-8") as f:
            same = f.read() == text
    except OSError:
        same = False
    if not same:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location("cueing._live_glue", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # importable by name: numba's cache finds the compiled code's globals so
    spec.loader.exec_module(module)
    _LOADED["module"] = module
    return module


def _versions() -> str:
    import numba

    return f"numba {numba.__version__}, python {sys.version.split()[0]}"


def ready() -> bool:
    """Whether the compiled live tick is in numba's cache for this source (and these numba and
    Python versions): :func:`load` then loads it without compiling."""
    where = cache_dir()
    if where is None:
        return False
    try:
        with open(os.path.join(where, READY_FILE), encoding="utf-8") as f:
            said = f.read()
        return said == _versions()
    except (OSError, ImportError):
        return False


class LiveChain(NamedTuple):
    """The compiled live tick (``tick(params, c, drive, algorithm, row, state, out, limits)``, numba's
    dispatcher), the generated module (``unpack``, ``pack``, ``STATE_SIZE``), the MPC's
    compiled live tick (``mpc_tick(params, c, drive, floats, ints, words, row, state, out,
    limits)``, :func:`cueing.mpc_arrays.mpc_array_targets`) and its preview (``mpc_preview``,
    :func:`cueing.mpc_arrays.preview_step`); None: the MPC runs in Python."""

    tick: object
    glue: object
    mpc_tick: object = None
    mpc_preview: object = None


def load(params: CueingParams | None = None, compile: bool = False) -> LiveChain | None:
    """The compiled live ticks, with the one ``params`` run (the classical washout's and ROMA's, or
    the MPC's; None: the default parameters') loaded from numba's cache (0.5-1 s), or with
    ``compile`` both compiled into it when they are not there (about 50 s of CPU). None when numba is
    not installed, the cache is off (``POLARSTAR_NUMBA_CACHE=0``) or, without ``compile``, the
    ticks are not cached (:func:`ready`). The other tick loads when it is needed (:func:`warm`)."""
    chain = _LOADED.get("chain")
    if chain is None:
        where = cache_dir()
        if where is None:
            return None
        try:
            import numba  # noqa: F401
        except ImportError:
            return None
        if not compile and not ready():
            return None
        from . import mpc_arrays

        glue = _glue_module(where)
        chain = LiveChain(compile_chain_function(glue.live_tick), glue, compile_chain_function(glue.live_mpc_tick, apart=("command_step",)),
                          compile_chain_function(mpc_arrays.preview_step))
    if compile:
        from .params import DEFAULT_PARAMS

        for algorithm in ("roma", "mpc"):
            warm(chain, DEFAULT_PARAMS.replace(algorithm=algorithm), compile=True)
        where = cache_dir()
        tmp = os.path.join(where, f"{READY_FILE}.{os.getpid()}.tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(_versions())
        os.replace(tmp, os.path.join(where, READY_FILE))
    else:
        warm(chain, params, cache_only=False)
    _LOADED["chain"] = chain
    return chain


def warm(chain: LiveChain, params: CueingParams | None, compile: bool = False, cache_only: bool = True) -> bool:
    """Load into ``chain`` the compiled tick that ``params`` run (for the default parameters'
    types, the ones :func:`compile_ahead` caches), from numba's cache without the lowering
    registries a compile needs (:func:`cueing.compiled.load_cached`); with ``compile``, compiled when it is not
    cached; without ``cache_only``, through numba's own loading when that fails. A thread other
    than the loop's may run it (0.5-1 s, most of it outside the GIL) while the loop goes on.
    True when the tick is loaded; False when ``params`` have no compiled tick (the MPC without
    its arrays) or it is not in the cache. (The MPC's tick is the same with a preview or without:
    its arrays hold the preview.)"""
    from .params import DEFAULT_PARAMS

    algorithm = "mpc" if params is not None and params.algorithm == "mpc" else "roma"
    how = "compile" if compile else "cache" if cache_only else "load"
    try:
        _Ticker(chain, DEFAULT_PARAMS.replace(algorithm=algorithm, mpc_preview_s=0.0), load=how)
    except LookupError:  # not cached (cache_only), or the MPC's arrays are not available (cueing.mpc_arrays.arrays_for)
        return False
    return True


#: the file, in the same folder, that says a :func:`compile_ahead` is under way (it holds its pid)
COMPILING_FILE = "live-compiling"


def compiling() -> bool:
    """Whether a :func:`compile_ahead` is under way for this source (its process alive)."""
    where = cache_dir()
    if where is None:
        return False
    try:
        with open(os.path.join(where, COMPILING_FILE), encoding="utf-8") as f:
            pid = int(f.read().strip() or "0")
        if pid <= 0:
            return False
        os.kill(pid, 0)  # no signal: only whether it lives
    except (OSError, ValueError):  # no such file, no such process (a compile that died)
        return False
    return True


def compile_ahead() -> bool:
    """Compile the live tick into numba's cache (what ``app.runtime`` runs in a background
    process), unless it is there already or another process is compiling it
    (:data:`COMPILING_FILE`). True when it is in the cache after."""
    if ready():
        return True
    where = cache_dir()
    if where is None:
        return False
    lock = os.path.join(where, COMPILING_FILE)
    if compiling():
        return False
    try:
        os.unlink(lock)  # a stale one
    except OSError:
        pass
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except OSError:  # another process took it first
        return False
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return load(compile=True) is not None
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass


# --- one run's compiled tick --------------------------------------------------------------------------


class _Ticker:
    """The compiled tick for one set of parameters: the arrays it reads and writes (the state, the
    parameters, the outputs), and numba's entry point for these argument types
    (:func:`cueing.compiled.entry_point`); for the MPC, its arrays and its compiled preview (:class:`Preview`).
    LookupError: the tick is not loaded for these types. ``load`` (never on the loop's path):
    ``"cache"`` loads it from numba's cache (:func:`cueing.compiled.load_cached`), ``"load"`` by numba's own
    loading when that fails, ``"compile"`` compiles it too when it is not cached."""

    def __init__(self, chain: LiveChain, params: CueingParams, load: str = "", mpc=None):
        glue = self.glue = chain.glue
        p, c, d = params_tuple(params), coefficients_tuple(design(params)), params_tuple(drive_params(params))
        self.params, self.coefficients, self.drive = np.zeros(glue.PARAMS_SIZE), np.zeros(glue.COEFFICIENTS_SIZE), np.zeros(glue.DRIVE_SIZE)
        for pack, value, array in ((glue.pack_params, p, self.params), (glue.pack_coefficients, c, self.coefficients), (glue.pack_drive, d, self.drive)):
            buf = [0.0] * array.shape[0]
            pack(value, buf)
            array[:] = buf
        self.strings = _strings(p)
        self.algorithm = algorithm_code(params.algorithm, params.onset_mode)
        self.state = np.zeros(glue.STATE_SIZE)
        self.out = np.zeros(_N_OUT)
        self.limits = np.zeros(3, dtype=np.int64)
        self.mpc = None  # the MPC's arrays (cueing.mpc_arrays), for algorithm = "mpc"
        self.previews: Preview | None = None  # what the MPC's compiled preview runs on
        self.previewed = False  # whether the MPC's arrays hold a preview (else the last tick was causal)
        row = MotionRow(0.0, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
        if params.algorithm == "mpc":
            if chain.mpc_tick is None or chain.mpc_preview is None:
                raise LookupError("no compiled MPC tick")
            from . import mpc_arrays

            self.mpc = mpc_arrays.arrays_for(params)
            dispatcher = chain.mpc_tick
            head = (self.params, self.strings, self.coefficients, self.drive, *self.mpc)
            self.previews = Preview(params, self.mpc)
            none = rs.ResamplerState()
            self.previews.entry = entry_point(chain.mpc_preview, (*self.previews.arguments(0.0, none, (), none, (), row), self.mpc.floats), load)
        else:
            dispatcher = chain.tick
            head = (self.params, self.strings, self.coefficients, self.drive, self.algorithm)
        self._head = head
        self.put(at_home(WashoutState()), None)
        self.entry = entry_point(dispatcher, (*head, row, self.state, self.out, self.limits), load)
        self.put(at_home(WashoutState()), None)

    def put(self, chain: ChainState, mpc) -> None:
        """The chain's state and the MPC's (:class:`~cueing.mpc.MpcState` or None) into the arrays."""
        buf = [0.0] * self.state.shape[0]
        self.glue.pack(chain, buf)
        self.state[:] = buf
        if self.mpc is not None:
            from . import mpc_arrays

            mpc_arrays.put_state(self.mpc, mpc)

    def get(self) -> ChainState:
        """The chain's state from the array."""
        return self.glue.unpack(self.state.tolist())

    def get_mpc(self, mpc):
        """The MPC's state from its arrays (``mpc``, the state the pipeline holds, for other
        algorithms); its ``ahead`` None (the compiled preview's memo is in its arrays)."""
        if self.mpc is None:
            return mpc
        from . import mpc_arrays

        return mpc_arrays.get_state(self.mpc)

    def preview(self, params: CueingParams, before, samples: Sequence[MotionSample], resampler, t_s: float, ref: MotionRow, preview: Sequence[MotionSample]) -> None:
        """The MPC's preview of the tick at ``t_s`` (:func:`cueing.pipeline.mpc_preview`'s, from
        the samples not yet arrived) into its arrays, compiled (:class:`Preview`); ``before``
        the resampler's state before this tick's feed took ``samples``, ``resampler`` after."""
        previews = self.previews
        if preview and previews.on:
            self.previewed = previews.entry(*previews.arguments(t_s, before, samples, resampler, preview, ref), self.mpc.floats) > 0
        elif self.previewed:  # (a causal tick after a causal one: nothing to write)
            from . import mpc_arrays

            mpc_arrays.put_preview(self.mpc, params, None)
            self.previewed = False

    def run(self, row: MotionRow) -> None:
        """One tick on the arrays: the outputs in ``out`` and ``limits``."""
        self.entry(*self._head, row, self.state, self.out, self.limits)


class Preview:
    """What the compiled preview (:func:`cueing.mpc_arrays.preview_step`) runs on for one set of the
    MPC's parameters: the resampler's state and the samples not yet arrived as arrays
    (:class:`cueing.resample_arrays.AheadArrays`), the presented rows, and the preview step per
    count of ticks known. LookupError: ``arrays`` (the MPC's, :func:`cueing.mpc_arrays.arrays_for`)
    do not hold the designs the preview needs."""

    def __init__(self, params: CueingParams, arrays):
        from .mpc import PREVIEW_FRACTION_STEPS, preview_fraction, preview_ticks

        self.on = params.mpc_preview_s > 0.0
        self.read = read_params(params)
        self.n_ticks = preview_ticks(params) if self.on else 0
        self.dt_ns = round(params.dt_s * 1e9)
        steps = [int(round(preview_fraction(params, k) * PREVIEW_FRACTION_STEPS)) for k in range(self.n_ticks + 1)]
        if max(steps) > int(arrays.floats[4]):
            raise LookupError("the MPC's arrays do not hold the designs of its preview")
        self.steps = np.array(steps, dtype=np.int64)
        self.presented = np.zeros((self.n_ticks + 1, 7))
        self.ahead = AheadArrays(self.n_ticks)
        self.entry = None

    def arguments(self, t_s: float, before, samples: Sequence[MotionSample], resampler, preview: Sequence[MotionSample], ref: MotionRow) -> tuple:
        """``preview_step``'s arguments but the MPC's floats, for the tick at ``t_s``: the
        resampler's state ``before`` it took ``samples`` and after (``resampler``), the samples
        not yet arrived (``preview``), the tick's reference."""
        ahead = self.ahead
        arrived, followed = ahead.follow(before, samples, resampler)
        future = ahead.rows(preview)
        scratch, memo = ahead.scratch(future.shape[0])
        return (self.read, ahead.arrays, t_s, arrived, followed, scratch, memo, round(t_s * 1e9), self.dt_ns, self.n_ticks, future, ref, self.presented, self.steps)


class LivePipeline(Pipeline):
    """:class:`cueing.pipeline.Pipeline` whose live ticks run on ``chain`` (the compiled ticks,
    :func:`load`); without one (None), for the MPC without its arrays, or for
    parameters the compiled tick is not loaded for, it is ``Pipeline`` itself."""

    def __init__(self, params: CueingParams, state: PipelineState | None = None, chain: LiveChain | None = None):
        self._chain = chain
        self._ticker: _Ticker | None | bool = None  # None: not yet made for these parameters; False: none
        self._in_array = False  # True: the chain's state is the ticker's array, not self._st.chain
        super().__init__(params, state)

    @property
    def chain(self) -> LiveChain | None:
        """The compiled ticks this pipeline runs on (None: none)."""
        return self._chain

    @property
    def compiled(self) -> bool:
        """Whether the live ticks of the present parameters run compiled."""
        return self._ticker_for_params() is not False

    @property
    def state(self) -> PipelineState:
        st = self._st
        return st._replace(chain=self._ticker.get(), mpc=self._ticker.get_mpc(st.mpc)) if self._in_array else st

    @state.setter
    def state(self, value: PipelineState) -> None:
        self._st = value
        self._in_array = False

    def set_params(self, params: CueingParams) -> None:
        self._python_chain()
        super().set_params(params)
        self._ticker = None

    def retry_compiled(self) -> None:
        """Look again, at the next tick, for the present parameters' compiled tick (after
        :func:`warm` loaded it on another thread; until then the ticks ran on the Python chain,
        the same numbers)."""
        if self._ticker is False:
            self._ticker = None

    def _ticker_for_params(self):
        ticker = self._ticker
        if ticker is None:
            ticker = False
            if self._chain is not None:
                try:
                    ticker = _Ticker(self._chain, self._params)
                except LookupError:
                    pass
            self._ticker = ticker
        return ticker

    def _python_chain(self) -> ChainState:
        """The chain's state as a ChainState (read back from the array when it is there)."""
        if self._in_array:
            self._st = self._st._replace(chain=self._ticker.get(), mpc=self._ticker.get_mpc(self._st.mpc))
            self._in_array = False
        return self._st.chain

    def step(self, t_s: float, samples: Sequence[MotionSample] = (), preview: Sequence[MotionSample] = ()) -> CueFrame:
        p = self._params
        ticker = self._ticker if self._ticker is not None else self._ticker_for_params()
        if ticker is False:
            self._st, frame = step(p, self._st, t_s, samples, self._coefficients, preview)
            return frame
        st = self._st
        resampler, latest, ref, stale = feed_step(p, st.resampler, st.latest, t_s, samples)
        if stale:  # the fade home, in Python (as cueing.pipeline.step)
            if ref is None:
                ref = MotionRow(t_s, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
            chain, out = fade_tick(p, drive_params(p), self._python_chain(), not st.stale)
            self._st = _new(PipelineState, (resampler, False, chain, None, stale, latest, st.ticks + 1))
            return _frame(p, t_s, ref, resampler, out, stale, latest)
        primed = st.washout_primed
        if not (primed and self._in_array):
            chain = self._python_chain()
            if not primed:
                chain, primed = chain._replace(washout=washout_steady_state(self._coefficients, ref)), True
            ticker.put(chain, st.mpc)
            self._in_array = True
        if ticker.mpc is not None:
            ticker.preview(p, st.resampler, samples, resampler, t_s, ref, preview)
        ticker.run(ref)
        self._st = _new(PipelineState, (resampler, primed, st.chain, st.mpc, stale, latest, st.ticks + 1))
        return _frame_of(p, t_s, ref, resampler, ticker.out.tolist(), ticker.limits.tolist(), latest)


#: CueFrame's fields in the order :func:`_frame_of` gives them (positionally, when they are the class's
_FRAME_ORDER = (
    "t_s", "ref_specific_force_mps2", "ref_omega_radps", "cab_rad", "cab_rate_radps", "cab_accel_radps2", "motors_rad",
    "motor_speed_radps", "cab_specific_force_mps2", "cab_omega_radps", "kkt_case", "limit_active", "stale", "rejected_samples",
    "aircraft", "motor_attitude_error_rad", "playout_delay_s", "cab_cmd_rad", "cab_cmd_rate_radps", "cab_cmd_accel_radps2",
)
_POSITIONAL = _FRAME_ORDER == tuple(f.name for f in dataclasses.fields(CueFrame))


def _frame_of(params: CueingParams, t_s: float, ref: MotionRow, resampler, c: list, lim: list, latest) -> CueFrame:
    """The frame :func:`cueing.pipeline._frame` makes of a live tick, from the compiled tick's
    outputs (:func:`cueing.tick_columns.store`'s columns ``c`` and limit codes ``lim``)."""
    names = LIMIT_NAMES
    if lim[0] < 0 or lim[1] < 0 or lim[2] < 0:
        raise ValueError("the chain reported a limit name cueing.tick_columns.LIMIT_NAMES does not know")
    values = (
        t_s, (ref.fx_mps2, ref.fy_mps2, ref.fz_mps2), (ref.p_radps, ref.q_radps, ref.r_radps), (c[0], c[1], c[2]),
        (c[15], c[16], c[17]), (c[18], c[19], c[20]), (c[3], c[4], c[5]), (c[21], c[22], c[23]), (c[6], c[7], c[8]),
        (c[9], c[10], c[11]), (int(c[12]), int(c[13]), int(c[14])), (names[lim[0]], names[lim[1]], names[lim[2]]), False,
        resampler.rejected, latest, c[33], rs.playout_delay(resampler, t_s, params), (c[24], c[25], c[26]),
        (c[27], c[28], c[29]), (c[30], c[31], c[32]),
    )
    return CueFrame(*values) if _POSITIONAL else CueFrame(**dict(zip(_FRAME_ORDER, values)))
