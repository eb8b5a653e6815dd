"""The chain's own functions compiled by numba, from their own code (no second copy of an
equation): what the batch evaluator (:mod:`cueing.evaluation.batch`) and the offline runs
(:mod:`cueing.offline`) run.

:func:`compile_chain_function` hands numba a loop over :func:`cueing.chain.tick` with every
function of ``cueing`` and ``kinematics`` it calls swapped for its compiled copy
(:func:`_compiled`: each function copied with its module globals, ``math.hypot`` swapped for
:func:`hypot_rounded`, which rounds as CPython's does, ``tuple.__new__`` for a compiled
constructor), cached on disk (:func:`cache_dir`). :func:`params_tuple` and
:func:`coefficients_tuple` give the parameters as the NamedTuples compiled code reads.
numba is imported only here, and only when a loop is compiled.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import math
import signal
import types
from dataclasses import fields
from typing import Callable, NamedTuple

#: modules whose functions are compiled along with the loop when it calls them
_OWN_PACKAGES = ("cueing", "kinematics")


_INF, _NAN = math.inf, math.nan
_frexp, _ldexp, _sqrt = math.frexp, math.ldexp, math.sqrt
_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's split of a double into two 26-bit halves


def _two_prod(a: float, b: float) -> tuple[float, float]:
    """``a * b`` as ``(p, e)`` with ``p + e`` exact (Dekker's product)."""
    p = a * b
    t = a * _SPLIT
    ah = t - (t - a)
    al = a - ah
    t = b * _SPLIT
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def hypot_rounded(x: float, y: float) -> float:
    """``sqrt(x^2 + y^2)`` correctly rounded: what compiled code calls for ``math.hypot``.

    CPython's ``math.hypot`` is its own (near) correctly rounded algorithm, not the C library's
    ``hypot``, which numba calls and which is off by an ulp now and then: enough to make a compiled
    run differ from ``simulate`` in the last bit (the drive stage's realised pitch). This one
    squares exactly (Dekker), takes the root and corrects it by the exact residual to the nearer
    double; ``tests/test_batch_eval.py`` holds it equal to ``math.hypot`` on random pairs."""
    x, y = abs(x), abs(y)
    if x < y:
        x, y = y, x
    if x == _INF:
        return _INF
    if x != x or y != y:
        return _NAN
    if y <= x * 2.0**-28:  # y^2 below half an ulp of x^2: the root rounds to x (y = 0, and 0 0, too)
        return x
    back = 1.0
    if x < 2.0**-900:  # near the subnormals: scale up by a power of two (exact), and back at the end
        x, y, back = x * 2.0**600, y * 2.0**600, 2.0**-600
    _, e = _frexp(x)
    scale = _ldexp(1.0, -e)
    a, b = x * scale, y * scale  # exact; a in [0.5, 1)
    a2, a2_lo = _two_prod(a, a)
    b2, b2_lo = _two_prod(b, b)
    s = a2 + b2
    s_lo = ((a2 - s) + b2) + (a2_lo + b2_lo)  # the sum's own error (exact: a2 >= b2) and the tails
    h = _sqrt(s)
    h2, h2_lo = _two_prod(h, h)
    residual = ((s - h2) - h2_lo) + s_lo  # s - h^2 (s - h2 is exact: they are a few ulps apart)
    m, eh = _frexp(h)
    up = _ldexp(1.0, eh - 53)  # the spacing above h, and below it (half that at a power of two)
    down = 0.5 * up if m == 0.5 else up
    d = residual / (2.0 * h)
    if d > 0.5 * up:
        h += up
    elif d < -0.5 * down:
        h -= down
    return h / scale * back


def _new_stub(cls, fields_tuple):  # pragma: no cover - replaced by its numba overload
    """Stands in, inside compiled code, for ``tuple.__new__(cls, fields)`` (the stages' ``_new``)."""
    raise NotImplementedError


_C3 = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)


def call_c3(address: int, a: int, b: int, c: int) -> None:
    """Call the C function ``void f(void *, void *, void *)`` at ``address`` with three addresses
    (ints); compiled code calls it directly (:func:`_call_c3_stub`'s overload), with the address
    read at run time, so the compiled code caches."""
    _C3(address)(a, b, c)


def _call_c3_stub(address, a, b, c):  # pragma: no cover - replaced by its numba overload
    """Stands in, inside compiled code, for :func:`call_c3`."""
    raise NotImplementedError


#: modules whose functions are inlined into their callers when compiled (``inline_jit``): the
#: chain's composition (cueing.chain), whose state and outputs, passed between calls that numba
#: does not inline, cost half as much time again as the stages themselves
_INLINED_MODULES = ("cueing.chain", "app.float_text")


def _compiled(func: Callable, jit: Callable, memo: dict, inline_jit: Callable | None = None, apart: tuple[str, ...] = ()) -> Callable:
    """``jit`` of a copy of ``func`` whose module globals have each function of this package (or
    of ``func``'s own module) that it calls swapped for its own compiled copy (recursively), and
    ``tuple.__new__`` (the stages' fast NamedTuple constructor) for a compiled one: the same code,
    compiled."""
    done = memo.get(func)
    if done is not None:
        return done
    g = dict(func.__globals__)
    for name in func.__code__.co_names:
        v = g.get(name)
        if v is tuple.__new__:
            g[name] = _new_stub
        elif v is call_c3:
            g[name] = _call_c3_stub
        elif v is math.hypot:
            g[name] = _compiled(hypot_rounded, jit, memo)
        elif v is math:
            g[name] = _math_for(jit, memo)
        elif isinstance(v, types.FunctionType) and (v.__module__.split(".")[0] in _OWN_PACKAGES or v.__module__ == func.__module__):
            g[name] = _compiled(v, jit, memo, inline_jit, apart)
    copy = types.FunctionType(func.__code__, g, func.__name__, func.__defaults__, func.__closure__)
    copy.__qualname__ = func.__qualname__
    inline = inline_jit is not None and func.__module__ in _INLINED_MODULES and func.__name__ not in apart
    memo[func] = done = (inline_jit if inline else jit)(copy)
    return done


def _math_for(jit: Callable, memo: dict) -> types.ModuleType:
    """The ``math`` module as compiled code sees it: the same, but ``hypot`` is
    :func:`hypot_rounded` (CPython's rounding, not the C library's)."""
    key = ("math", jit)
    shim = memo.get(key)
    if shim is None:
        shim = memo[key] = types.ModuleType("math")
        shim.__dict__.update(math.__dict__)
        shim.hypot = _compiled(hypot_rounded, jit, memo)
    return shim


_CACHE: dict = {}


def cache_dir() -> str | None:
    """Where numba keeps the compiled chain on disk between runs, or None (no cache: every process
    compiles afresh). The folder is named by a digest of the source of every module of
    :data:`_OWN_PACKAGES` (numba's own cache checks only the compiled function's file, not its
    callees'), under ``NUMBA_CACHE_DIR`` if set, else the user's cache folder
    (``$XDG_CACHE_HOME/polarstar/numba``, ``~/.cache/...``). ``POLARSTAR_NUMBA_CACHE=0``: none."""
    if "cache_dir" in _CACHE:
        return _CACHE["cache_dir"]
    import importlib
    import os
    from pathlib import Path

    path = None
    if os.environ.get("POLARSTAR_NUMBA_CACHE", "1") != "0":
        h = hashlib.blake2b(digest_size=8)
        for package in _OWN_PACKAGES:
            root = Path(importlib.import_module(package).__file__).parent
            for f in sorted(root.rglob("*.py")):
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
        base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "polarstar", "numba")
        candidate = os.path.join(base, h.hexdigest())
        try:
            os.makedirs(candidate, exist_ok=True)
            if os.access(candidate, os.W_OK):
                path = candidate
        except OSError:
            pass
    _CACHE["cache_dir"] = path
    return path


def compile_chain_function(func: Callable, apart: tuple[str, ...] = ()) -> Callable | None:
    """``func`` (a loop over :func:`cueing.chain.tick`, in this package, or any function of plain
    numeric code) compiled by numba with every function of this package or of its own module it
    calls (:func:`_compiled`), nogil, cached on disk in
    :func:`cache_dir` (a later process loads it in a fraction of a second); None when numba is not
    installed. Compiling happens at the first call (numba's errors surface there). ``apart``: names
    of the chain's functions (:data:`_INLINED_MODULES`) compiled on their own, not inlined: there a
    stage's None output (the MPC's ``goals``) is an argument, and numba drops the branches that test it."""
    try:
        import numba
        from numba.extending import overload
    except ImportError:
        return None

    if not getattr(_new_stub, "_overloaded", False):

        @overload(_new_stub)
        def _new_overload(cls, fields_tuple):
            def impl(cls, fields_tuple):
                return cls(*fields_tuple)

            return impl

        _new_stub._overloaded = True  # once per process (numba keeps the registration)
        _overload_call_c3()

    where = cache_dir()
    memo = _CACHE.setdefault(("memo", apart), {})  # one compiled copy of each callee, shared by the loops
    saved = numba.config.CACHE_DIR
    try:  # numba picks a function's cache folder when it is decorated
        if where is not None:
            numba.config.CACHE_DIR = where
        # nogil: threads of one process (a Dask worker's) run the loop side by side
        jit = numba.njit(nogil=True, cache=where is not None)
        return _compiled(func, jit, memo, numba.njit(nogil=True, inline="always", cache=where is not None), apart)
    finally:
        numba.config.CACHE_DIR = saved


def _overload_call_c3() -> None:
    """:func:`_call_c3_stub` as a direct call of the address (an int64) with three pointers."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload

    @intrinsic
    def _call(typingctx, address, a, b, c):
        def codegen(context, builder, signature, args):
            p = ir.IntType(8).as_pointer()
            fn = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [p, p, p]).as_pointer())
            builder.call(fn, [builder.inttoptr(x, p) for x in args[1:]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, types.int64), codegen

    @overload(_call_c3_stub)
    def _call_c3_overload(address, a, b, c):
        def impl(address, a, b, c):
            _call(address, a, b, c)

        return impl


class _Biquad(NamedTuple):
    b0: float
    b1: float
    b2: float
    a1: float
    a2: float


_PARAMS_TUPLE: dict = {}


def params_tuple(params):
    """A frozen dataclass's fields (the CueingParams, the drive stage's DriveParams) as a
    NamedTuple with the same attribute names: what compiled code reads."""
    kind = type(params)
    cls = _PARAMS_TUPLE.get(kind)
    if cls is None:
        cls = _PARAMS_TUPLE[kind] = NamedTuple(kind.__name__ + "Tuple", [(f.name, type(getattr(params, f.name))) for f in fields(kind)])
        cls.__module__, cls.__qualname__ = __name__, cls.__name__
        globals()[cls.__name__] = cls  # importable by name: numba's disk cache pickles the types of the arguments
    return cls(*(getattr(params, f.name) for f in fields(kind)))


def coefficients_tuple(c):
    """The designed washout (:func:`cueing.pipeline.design`) with its Biquads as NamedTuples."""
    return type(c)(*(_Biquad(b.b0, b.b1, b.b2, b.a1, b.a2) for b in c))


def load_cached(dispatcher, sig: tuple) -> bool:
    """Load ``dispatcher``'s code for the argument types ``sig`` from numba's disk cache as numba's
    own loading does, but without first installing its lowering registries (some 200 modules,
    scipy.linalg among them, and ~30 MB that only a compile uses): the same machine code. False
    when it is not cached, or this numba's internals differ."""
    try:
        from numba.core.compiler_lock import global_compiler_lock
        from numba.core.runtime import rtsys

        with global_compiler_lock:
            if sig in dispatcher.overloads:
                return True
            ctx = dispatcher.targetctx
            rtsys.initialize(ctx)  # the runtime the compiled code's array arguments use
            cres = dispatcher._cache._load_overload(sig, ctx)
            if cres is None:
                return False
            ctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            dispatcher.add_overload(cres)
            return True
    except (ImportError, AttributeError, TypeError):
        return False


def entry_point(dispatcher, args: tuple, load: str):
    """numba's entry point of ``dispatcher`` for the types of ``args`` (found once: the
    dispatcher's own typing of the arguments on every call costs more than a short call), loaded
    as ``load`` says: ``""`` only if loaded already, ``"cache"`` from numba's disk cache
    (:func:`load_cached`), ``"load"`` by numba's own loading when that fails, or its compile (which
    runs it on ``args``). LookupError: not loaded for these types. The entry point takes
    arguments of exactly these types."""
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    if load and sig not in dispatcher.overloads and not load_cached(dispatcher, sig) and load != "cache":
        dispatcher(*args)  # numba's own loading, or its compile
    found = dispatcher.overloads.get(sig)
    if found is None:
        raise LookupError("the compiled code is not loaded for these arguments' types")
    return found.entry_point


@contextlib.contextmanager
def interrupts_deferred():
    """Ctrl-C and SIGTERM held back while compiled code runs on the main thread, then handled as
    they would have been. numba builds what a call returns (the chain's NamedTuple state) by
    running Python code (it unpickles the classes); a signal handler that raises there (the CLI's
    KeyboardInterrupt) makes numba call a null object: a segfault, not an interrupt. Meanwhile
    the handlers only note the signal; after the call the noted ones go to the handlers that were
    in place (SIG_DFL: the signal sent again). Elsewhere than the main thread: nothing changes
    (only the main thread runs Python's signal handlers)."""
    noted: list[int] = []
    kept = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for s in kept:
            signal.signal(s, lambda signum, _frame: noted.append(signum))
    except ValueError:  # not the main thread: its handlers are not ours to change, nor run here
        yield
        return
    try:
        yield
    finally:
        for s, handler in kept.items():
            signal.signal(s, handler)
        for s in noted:
            handler = kept[s]
            if callable(handler):
                handler(s, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(s)


def call_loaded(dispatcher, args: tuple):
    """``dispatcher(*args)`` for a compiled loop called from Python: its code loaded from numba's
    disk cache first (:func:`preload`), the call run with interrupts deferred
    (:func:`interrupts_deferred`: a Ctrl-C while numba builds what the loop returns would crash
    it)."""
    preload(dispatcher, args)
    with interrupts_deferred():
        return dispatcher(*args)


def preload(dispatcher, args: tuple) -> None:
    """Load ``dispatcher``'s code for the types of ``args`` from numba's disk cache
    (:func:`load_cached`: without the lowering registries that numba's own loading installs first,
    half a second of a short run), when it is not loaded yet; a call with such arguments then finds
    it. Once it holds code for some types it is left to find (or load) its own: typing the
    arguments costs about a millisecond. (Not cached: the call compiles it, as ever; not a numba
    dispatcher: nothing to load.)"""
    typeof = getattr(dispatcher, "typeof_pyval", None)
    if typeof is not None and not dispatcher.overloads:
        load_cached(dispatcher, tuple(typeof(a) for a in args))
