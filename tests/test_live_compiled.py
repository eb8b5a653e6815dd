"""The live loop's compiled chain (cueing/live.py) gives the frames of the plain-Python pipeline
(cueing.pipeline.Pipeline, tick by tick), within 1e-12, on generated flights with stale stretches,
with parameters changed and the state read and replaced mid-run; the MPC's ticks within 1e-9
(its compiled tick, cueing/mpc_arrays.py), causal or handed a preview; parameters the compiled
tick is not loaded for run the Python chain. The chain's state goes into its array form
and back unchanged. A live runtime without the cached chain runs the Python chain and starts one
background compile."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app import runtime as runtime_module
from app.runtime import LiveRuntime
from app.sources import IteratorSource
from cueing import live
from cueing.chain import ChainState, at_home
from cueing.evaluation.scenarios import aerobatic
from cueing.params import CueingParams
from cueing.pipeline import Pipeline, preview_window_s
from cueing.stages import WashoutState
from test_offline import assert_same_frames, flights

try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")

PARAMS = {
    "classical": CueingParams(algorithm="classical"),
    "roma": CueingParams(algorithm="roma"),
    "roma-paper": CueingParams(algorithm="roma", onset_mode="paper"),
}


@pytest.fixture(scope="module")
def chain():
    """The compiled live tick (compiled into numba's cache the first time: 20-40 s)."""
    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    got = live.load(compile=True)
    if got is None:
        pytest.skip("numba's cache is off (POLARSTAR_NUMBA_CACHE=0)")
    return got


def _glue() -> dict:
    """The generated module's functions as plain Python."""
    namespace: dict = {"__name__": "glue"}
    exec(compile(live.glue_source(), "<glue>", "exec"), namespace)
    return namespace


def _fill(template, draw):
    """A value of ``template``'s shape, each float, int and bool drawn."""
    if isinstance(template, tuple):
        parts = [_fill(v, draw) for v in template]
        return tuple(parts) if type(template) is tuple else type(template)(*parts)
    if isinstance(template, bool):
        return draw(st.booleans())
    if isinstance(template, int):
        return draw(st.integers(-(2**52), 2**52))
    return draw(st.floats(allow_nan=False))


@st.composite
def chain_states(draw):
    return _fill(at_home(WashoutState()), draw)


@given(state=chain_states())
def test_the_chain_state_comes_back_from_its_array_unchanged(state):
    glue = _glue()
    buf = [0.0] * glue["STATE_SIZE"]
    glue["pack"](state, buf)
    back = glue["unpack"](buf)
    assert back == state
    assert type(back) is ChainState
    assert [type(v) for v in back] == [type(v) for v in state]
    assert type(back.motors.exact) is bool and type(back.gate_ticks) is int


def test_the_state_array_holds_every_field_of_the_chain_state():
    glue = _glue()
    buf = [None] * glue["STATE_SIZE"]
    glue["pack"](at_home(WashoutState()), buf)
    assert None not in buf


def _python_and_live(params, samples, chain, changes=None, swap_at=None):
    """Frames of Pipeline and LivePipeline stepped side by side over ``samples`` (each delivered at
    the first tick at or after its time, the later ones within the MPC's preview window handed to
    it as its preview, as a scripted flight's runtime hands them); ``changes`` applied to both at
    the middle tick; ``swap_at``: at that tick each pipeline's state is read and set back (as a
    runtime's re-engage does)."""
    python, compiled = Pipeline(params), live.LivePipeline(params, chain=chain)
    t0, dt = samples[0].t_s, params.dt_s
    n = int((samples[-1].t_s - t0) / dt) + 1
    got, want = [], []
    i = 0
    for k in range(n):
        t = t0 + k * dt
        j = i
        while j < len(samples) and samples[j].t_s <= t + 1e-9:
            j += 1
        if changes is not None and k == n // 2:
            python.set_params(params.replace(**changes))
            compiled.set_params(params.replace(**changes))
        if swap_at is not None and k == swap_at:
            python.state = python.state
            compiled.state = compiled.state
        look, ahead = preview_window_s(python.params), j
        while look > 0.0 and ahead < len(samples) and samples[ahead].t_s <= t + look:
            ahead += 1
        want.append(python.step(t, samples[i:j], samples[j:ahead]))
        got.append(compiled.step(t, samples[i:j], samples[j:ahead]))
        i = j
    return got, want, compiled, python


@pytest.mark.parametrize("name", sorted(PARAMS))
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(samples=flights())
def test_the_live_compiled_chain_gives_the_python_pipelines_frames(chain, name, samples):
    got, want, compiled, python = _python_and_live(PARAMS[name], samples, chain)
    assert compiled.compiled
    assert_same_frames(got, want)
    assert compiled.state.chain == python.state.chain


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_the_live_compiled_chain_gives_the_python_frames_over_a_whole_flight(chain, name):
    got, want, compiled, python = _python_and_live(PARAMS[name], aerobatic(), chain)
    assert_same_frames(got, want)
    assert compiled.state == python.state


def test_parameters_changed_and_the_state_replaced_mid_run_keep_the_frames_equal(chain):
    flight = [s for s in aerobatic() if not 40.0 <= s.t_s < 41.0]  # a stale second: the fade, then re-engaging
    got, want, compiled, python = _python_and_live(PARAMS["roma"], flight, chain, changes={"algorithm": "classical", "tilt_rate_limit_radps": 0.05}, swap_at=3000)
    assert compiled.compiled
    assert_same_frames(got, want)
    assert compiled.state == python.state


#: the MPC's compiled tick sums its QP's linear term in another order than numpy's product: its
#: frames agree with the Python pipeline's within this (the golden runs' tolerance), not to the bit
MPC_TOL = 1e-9


def _assert_same_mpc_states(mine, theirs):
    assert (mine.solves, mine.fallbacks_by_axis, mine.max_iterations, mine.last_status) == (theirs.solves, theirs.fallbacks_by_axis, theirs.max_iterations, theirs.last_status)
    assert (mine.sense_pitch, mine.sense_roll) == (theirs.sense_pitch, theirs.sense_roll)
    assert (mine.shadow is None) == (theirs.shadow is None)
    if mine.shadow is not None:
        np.testing.assert_allclose(mine.shadow, theirs.shadow, rtol=0, atol=MPC_TOL)
    np.testing.assert_allclose(mine.plan_pitch + mine.plan_roll + mine.blend, theirs.plan_pitch + theirs.plan_roll + theirs.blend, rtol=0, atol=MPC_TOL)
    assert mine.ahead is None  # the compiled preview's memo is in its arrays (the Python path's: cueing.resample.presented_ahead_step)


def test_the_mpc_runs_compiled_in_the_live_pipeline_with_the_python_frames(chain):
    flight = [s for s in aerobatic() if not 40.0 <= s.t_s < 41.0]  # a stale second: the fade, then the MPC afresh
    got, want, compiled, python = _python_and_live(CueingParams(algorithm="mpc"), flight, chain, swap_at=3000)
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)
    _assert_same_mpc_states(compiled.state.mpc, python.state.mpc)


@pytest.mark.parametrize("preview_s", [0.05, 0.3, 1.0])
def test_the_mpc_handed_a_preview_runs_compiled_in_the_live_pipeline_with_the_python_frames(chain, preview_s):
    flight = [s for s in aerobatic() if not 40.0 <= s.t_s < 41.0]  # a stale second: the fade, then the MPC and its preview afresh
    got, want, compiled, python = _python_and_live(CueingParams(algorithm="mpc", mpc_preview_s=preview_s), flight, chain, swap_at=3000)
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)
    _assert_same_mpc_states(compiled.state.mpc, python.state.mpc)


def test_the_previewing_state_goes_between_the_compiled_and_the_python_pipeline_with_the_same_frames(chain):
    # the compiled preview keeps its memo in its arrays, the Python pipeline its own in the state
    # (cueing.mpc.MpcState.ahead): each takes up the other's state, with the memo or without
    params = CueingParams(algorithm="mpc", mpc_preview_s=1.0)
    flight = aerobatic()
    python, compiled = Pipeline(params), live.LivePipeline(params, chain=chain)
    look, t0, i = preview_window_s(params), flight[0].t_s, 0
    got, want = [], []
    for k in range(900):  # 9 s of the flight, its next second handed as the preview
        t = t0 + k * params.dt_s
        j = i
        while flight[j].t_s <= t + 1e-9:
            j += 1
        ahead = [s for s in flight[j : j + 100] if s.t_s <= t + look]
        if k == 300:
            assert compiled.state.mpc.ahead is None and python.state.mpc.ahead is not None
            python.state, compiled.state = compiled.state, python.state
        if k == 600:
            python.state, compiled.state = compiled.state, python.state
        want.append(python.step(t, flight[i:j], ahead))
        got.append(compiled.step(t, flight[i:j], ahead))
        i = j
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)
    assert compiled.state.mpc.ahead is None and python.state.mpc.ahead is not None
    _assert_same_mpc_states(compiled.state.mpc, python.state.mpc)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(samples=flights())
def test_the_previewing_mpc_gives_the_python_frames_on_generated_flights(chain, samples):
    got, want, compiled, _ = _python_and_live(CueingParams(algorithm="mpc", mpc_preview_s=1.0), samples, chain)
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)


def test_the_previews_length_and_the_mpc_changed_mid_run_keep_the_frames_equal(chain):
    flight = [s for s in aerobatic() if s.t_s < 30.0]
    params = CueingParams(algorithm="mpc", mpc_preview_s=1.0)
    for changes in ({"mpc_preview_s": 0.3}, {"mpc_preview_s": 0.0}, {"mpc_preview_s": 0.05, "mpc_weight_rate": 2.0}):
        got, want, compiled, python = _python_and_live(params, flight, chain, changes=changes)
        assert compiled.compiled
        assert_same_frames(got, want, MPC_TOL)
        _assert_same_mpc_states(compiled.state.mpc, python.state.mpc)
    got, want, compiled, _ = _python_and_live(params.replace(mpc_preview_s=0.0), flight, chain, changes={"mpc_preview_s": 1.0})
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)


def test_switching_to_and_from_the_mpc_mid_run_keeps_the_frames_close(chain):
    flight = [s for s in aerobatic() if s.t_s < 20.0]
    got, want, compiled, _ = _python_and_live(PARAMS["roma"], flight, chain, changes={"algorithm": "mpc"})
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)
    got, want, compiled, _ = _python_and_live(CueingParams(algorithm="mpc"), flight, chain, changes={"algorithm": "classical"})
    assert_same_frames(got, want, MPC_TOL)
    got, want, compiled, _ = _python_and_live(PARAMS["roma"], flight, chain, changes={"algorithm": "mpc", "mpc_preview_s": 1.0})
    assert compiled.compiled
    assert_same_frames(got, want, MPC_TOL)


class _NothingLoaded:
    """A dispatcher with no compiled overload (as for parameters of other types than the loaded one)."""

    overloads: dict = {}

    def typeof_pyval(self, value):
        return type(value)

    def __call__(self, *args):
        pytest.fail("the live pipeline compiled on the loop's path")


def test_parameters_the_compiled_tick_is_not_loaded_for_run_the_python_chain(chain):
    params = PARAMS["roma"]
    flight = [s for s in aerobatic() if s.t_s < 3.0]
    got, want, compiled, _ = _python_and_live(params, flight, live.LiveChain(_NothingLoaded(), chain.glue))
    assert not compiled.compiled
    assert got == want


def test_without_a_compiled_chain_the_live_pipeline_is_the_python_pipeline():
    params = PARAMS["roma"]
    flight = [s for s in aerobatic() if s.t_s < 3.0]
    got, want, compiled, _ = _python_and_live(params, flight, None)
    assert not compiled.compiled
    assert got == want


def test_a_runtime_without_the_cached_chain_runs_python_and_compiles_it_in_the_background(monkeypatch):
    started = []
    monkeypatch.setattr(live, "load", lambda params=None, compile=False: None)
    monkeypatch.setattr(runtime_module, "compile_chain_in_background", lambda: started.append(True))
    rt = LiveRuntime(lambda: IteratorSource(aerobatic()[:30], name="synthetic"), PARAMS["roma"], compiled_chain=True)
    try:
        assert isinstance(rt.pipeline, live.LivePipeline) and not rt.pipeline.compiled
        assert started == [True]
        assert rt.step(0) is not None
    finally:
        rt.close()


def test_a_runtime_whose_compiled_chain_fails_to_load_runs_python(monkeypatch):
    def broken(params=None, compile=False):
        raise TypeError("the chain's state holds a NoneType")

    monkeypatch.setattr(live, "load", broken)
    monkeypatch.setattr(runtime_module, "compile_chain_in_background", lambda: pytest.fail("nothing to compile"))
    rt = LiveRuntime(lambda: IteratorSource(aerobatic()[:30], name="synthetic"), PARAMS["roma"], compiled_chain=True)
    try:
        assert not rt.pipeline.compiled
        assert rt.step(0) is not None
    finally:
        rt.close()


def test_a_runtime_with_the_cached_chain_runs_it(chain, monkeypatch):
    monkeypatch.setattr(runtime_module, "compile_chain_in_background", lambda: pytest.fail("nothing to compile"))
    rt = LiveRuntime(lambda: IteratorSource(aerobatic()[:30], name="synthetic"), PARAMS["roma"], compiled_chain=True)
    try:
        assert rt.pipeline.compiled
        frames = [rt.step(n) for n in range(50)]
        assert all(f is not None for f in frames)
    finally:
        rt.close()


def test_a_runtime_by_default_runs_the_python_pipeline():
    rt = LiveRuntime(lambda: IteratorSource(aerobatic()[:30], name="synthetic"), PARAMS["roma"])
    try:
        assert type(rt.pipeline) is Pipeline
    finally:
        rt.close()


class _Gate:
    """A dispatcher whose overloads appear when ``open`` (a tick that another thread loads)."""

    def __init__(self, dispatcher):
        self.dispatcher, self.open = dispatcher, False

    @property
    def overloads(self):
        return self.dispatcher.overloads if self.open else {}

    def typeof_pyval(self, value):
        return self.dispatcher.typeof_pyval(value)

    def __call__(self, *args):
        pytest.fail("the live pipeline compiled on the loop's path")


def test_a_runtime_switched_to_another_algorithm_runs_python_until_its_tick_loads_off_the_loop(chain, monkeypatch):
    import threading

    from app.bus import UpdateParams

    gate = _Gate(chain.mpc_tick)
    release, asked = threading.Event(), []

    def warm(chain_, params):
        asked.append((threading.current_thread().name, params.algorithm))
        release.wait(10.0)
        gate.open = True
        return True

    monkeypatch.setattr(live, "load", lambda params=None, compile=False: live.LiveChain(chain.tick, chain.glue, gate, chain.mpc_preview))
    monkeypatch.setattr(live, "warm", warm)
    flight = aerobatic()[:3000]
    rt = LiveRuntime(lambda: IteratorSource(flight, name="synthetic"), PARAMS["roma"], compiled_chain=True)
    python = LiveRuntime(lambda: IteratorSource(flight, name="synthetic"), PARAMS["roma"])
    try:
        assert rt.pipeline.compiled
        got, want = [], []
        for n in range(300):
            if n == 100:
                rt.post(UpdateParams({"algorithm": "mpc"}))
                python.post(UpdateParams({"algorithm": "mpc"}))
            if n == 150:
                assert asked == [("polarstar-tick-load", "mpc")]
                assert not rt.pipeline.compiled  # the MPC's tick is loading: its ticks run in Python
                release.set()
                rt._tick_loader.join(10.0)
            got.append(rt.step(n))
            want.append(python.step(n))
        assert rt.pipeline.compiled
        assert_same_frames([f for f in got if f is not None], [f for f in want if f is not None], MPC_TOL)
    finally:
        rt.close()
        python.close()


def test_a_live_run_loads_only_its_algorithms_tick_without_numbas_compiler_registries(chain):
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from cueing import live\n"
        "from cueing.params import CueingParams\n"
        "c = live.load(CueingParams(algorithm='mpc'))\n"
        "print(len(c.tick.overloads), len(c.mpc_tick.overloads), 'scipy.linalg' in sys.modules)\n"
        "print(live.warm(c, CueingParams(algorithm='classical')), len(c.tick.overloads))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120).stdout.split()
    assert out == ["0", "1", "False", "True", "1"]


def _compiler_pages_kb() -> dict:
    """The resident kB of the compiler's library (libllvmlite) in this process: all, and private."""
    out = {"Rss": 0, "Private_Clean": 0}
    path = ""
    with open("/proc/self/smaps") as fh:
        for line in fh:
            head = line.split()
            if head and "-" in head[0] and not head[0].endswith(":"):
                path = head[5] if len(head) > 5 else ""
            elif path.endswith("libllvmlite.so") and head and head[0][:-1] in out:
                out[head[0][:-1]] += int(head[1])
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the pages are given back on Linux only")
def test_the_compilers_pages_given_back_leave_the_chain_giving_the_same_frames(chain):
    before = _compiler_pages_kb()
    advised = runtime_module.release_compiler_pages()
    after = _compiler_pages_kb()
    if advised == 0:
        pytest.skip("this kernel has no MADV_PAGEOUT")
    # the pages only this process held are reclaimed (those other processes map stay)
    assert after["Private_Clean"] <= 0.2 * before["Private_Clean"] + 1024
    got, want, compiled, _ = _python_and_live(PARAMS["roma"], aerobatic()[:600], chain)
    assert compiled.compiled
    assert_same_frames(got, want)
