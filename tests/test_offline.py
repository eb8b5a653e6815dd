"""Offline runs on the compiled chain (cueing/offline.py) give the frames of the live Python path
(cueing.pipeline.iter_ticks, Pipeline.step tick by tick) on generated flights: with stale
stretches, lazy inputs, start and end times, chunks and blocks of any size; compiled, as plain
Python, without numba and when numba fails. The block CSV formatting (app/cuecsv.py) writes
the bytes repr writes; ``polarstar cue`` writes the same file on both paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.cuecsv import format_rows, format_table, format_values
from cueing import offline
from cueing.columns import OUTPUT_COLUMNS, TEXT_COLUMNS, frame_values
from cueing.params import CueingParams
from cueing.pipeline import iter_ticks, simulate
from cueing.types import MotionSample
from kinematics import G_MPS2
from signals import samples_from_signals, signal_strategy

try:
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False

LOOPS = [pytest.param(None, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(False, id="python")]
#: offline.COMPILE_MIN_TICKS for a command's run: always compiled, never
COMPILED_OR_NOT = [pytest.param(0, id="compiled", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")), pytest.param(10**9, id="python")]
PARAMS = {
    "classical": CueingParams(algorithm="classical"),
    "roma": CueingParams(algorithm="roma"),
    "roma-paper": CueingParams(algorithm="roma", onset_mode="paper"),
}
TOL = 1e-12


def _numbers(values) -> list[float]:
    return [float(v) for c, v in zip(OUTPUT_COLUMNS, values) if c not in TEXT_COLUMNS]


def assert_same_frames(got, want, tol: float = TOL) -> None:
    """The same ticks, the numbers within ``tol`` (1e-12: they are equal, the compiled stages
    round as Python does), the limit names, flags and counters equal."""
    assert len(got) == len(want)
    a = np.array([_numbers(frame_values(f)) for f in got]).reshape(len(got), -1)
    b = np.array([_numbers(frame_values(f)) for f in want]).reshape(len(want), -1)
    np.testing.assert_allclose(a, b, rtol=0, atol=tol)
    assert [f.limit_active for f in got] == [f.limit_active for f in want]
    assert [(f.stale, f.rejected_samples, f.kkt_case, f.aircraft) for f in got] == [(f.stale, f.rejected_samples, f.kkt_case, f.aircraft) for f in want]


def _offline_frames(params, samples, **kw):
    run = offline.run_blocks(params, samples, **kw)
    frames = [f for block in run for f in offline.frames(block)]
    return run, frames


def _with_gaps(samples: list[MotionSample], gaps: list[tuple[float, float]]) -> list[MotionSample]:
    """The samples less those inside the gaps (the feed goes stale there, then comes back)."""
    return [s for s in samples if not any(a <= s.t_s < a + d for a, d in gaps)]


@st.composite
def flights(draw):
    hz = draw(st.sampled_from((30.0, 50.0, 100.0)))
    n = draw(st.integers(int(0.5 * hz), int(3.0 * hz)))
    signals = [draw(signal_strategy(step_amp=8.0, step_t_max=1.0, sine_amp=5.0, noise_amp=4.0)) for _ in range(5)]
    samples = samples_from_signals(*signals, n, hz)
    gaps = draw(st.lists(st.tuples(st.floats(0.1, 2.5), st.floats(0.05, 0.8)), max_size=2))
    kept = _with_gaps(samples, gaps)
    return kept if len(kept) >= 2 else samples


@pytest.mark.parametrize("compiled", LOOPS)
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(flight=flights(), name=st.sampled_from(sorted(PARAMS)), block=st.sampled_from((1, 7, 64, 4096)), lazy=st.booleans())
def test_offline_runs_give_the_live_paths_frames_on_generated_flights_with_stale_stretches(compiled, flight, name, block, lazy):
    params = PARAMS[name]
    want = [f for _, f in iter_ticks(params, iter(flight) if lazy else flight)]
    run, got = _offline_frames(params, iter(flight) if lazy else flight, block_ticks=block, compiled=compiled)
    assert_same_frames(got, want)
    assert run.ticks == len(want) == run.state.ticks
    state, _ = simulate(params, flight)
    assert run.state == state


@pytest.mark.parametrize("compiled", LOOPS)
def test_start_and_end_times_and_chunks_are_those_of_simulate(compiled):
    params = PARAMS["roma"]
    flight = samples_from_signals(("sine", 3.0, 2.0), ("step", 2.0, 0.5), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 240, 50.0)
    for t_start, t_end in ((None, None), (-0.5, None), (0.3, 3.0), (1.0, 6.5)):
        _, want = simulate(params, flight, t_start_s=t_start, t_end_s=t_end)
        _, got = _offline_frames(params, flight, t_start_s=t_start, t_end_s=t_end, block_ticks=50, compiled=compiled)
        assert_same_frames(got, want)
    first, second = flight[:100], flight[100:]
    s1, _ = simulate(params, first, t_end_s=1.98)
    _, want = simulate(params, second, state=s1, t_start_s=1.99)
    run1, _ = _offline_frames(params, first, t_end_s=1.98, compiled=compiled)
    assert run1.state == s1
    _, got = _offline_frames(params, second, state=run1.state, t_start_s=1.99, compiled=compiled)
    assert_same_frames(got, want)


def test_an_empty_input_runs_no_tick_and_the_mpc_is_covered_only_on_a_run_long_enough_to_compile():
    run, frames = _offline_frames(PARAMS["classical"], [])
    assert frames == [] and run.ticks == 0
    mpc = CueingParams(algorithm="mpc")
    assert not offline.covers(mpc) and not offline.covers(mpc, offline.COMPILE_MIN_TICKS - 1)
    assert offline.covers(mpc, offline.COMPILE_MIN_TICKS) == HAVE_NUMBA
    run, frames = _offline_frames(mpc, [])
    assert frames == [] and run.ticks == 0
    with pytest.raises(ValueError, match="arrival offset"):
        offline.run_blocks(mpc, [], arrival_offset_s=1.0)


def test_the_blocks_table_is_the_frames_values():
    params = PARAMS["classical"]
    flight = _with_gaps(samples_from_signals(("sine", 6.0, 1.0), ("sine", 3.0, 2.0), ("noise", 1.0, 1), ("noise", 2.0, 2), ("sine", 1.0, 5.0), 300, 30.0), [(4.0, 1.0)])
    for block in offline.run_blocks(params, flight, block_ticks=200):
        rows = offline.table(block)
        assert rows == [list(frame_values(f)) for f in offline.frames(block)]
        assert any(r[OUTPUT_COLUMNS.index("stale")] == 1 for r in rows) or block.t[0] > 5.0 or block.t[-1] < 4.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_a_chain_numba_cannot_compile_runs_as_plain_python_with_a_warning(monkeypatch):
    from numba.core.errors import TypingError

    def cannot_compile(*args):
        raise TypingError("a stage numba cannot type")

    monkeypatch.setitem(offline._LOOP, "loop", cannot_compile)
    flight = samples_from_signals(("sine", 3.0, 2.0), ("sine", 1.0, 1.0), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 90, 30.0)
    with pytest.warns(RuntimeWarning, match="failed to compile"):
        _, got = _offline_frames(PARAMS["roma"], flight)
    assert_same_frames(got, [f for _, f in iter_ticks(PARAMS["roma"], flight)])
    assert offline._LOOP["loop"] is None  # not tried again in this process


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_a_feed_numba_cannot_compile_runs_as_plain_python_with_a_warning(monkeypatch):
    from numba.core.errors import TypingError

    def cannot_compile(*args):
        raise TypingError("a resampler numba cannot type")

    monkeypatch.setitem(offline._FEED, "feed", cannot_compile)
    flight = _with_gaps(samples_from_signals(("sine", 3.0, 2.0), ("sine", 1.0, 1.0), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 120, 30.0), [(1.5, 1.0)])
    with pytest.warns(RuntimeWarning, match="feed failed to compile"):
        _, got = _offline_frames(PARAMS["classical"], flight)
    assert_same_frames(got, [f for _, f in iter_ticks(PARAMS["classical"], flight)])
    assert offline._FEED["feed"] is None  # not tried again in this process


def test_without_numba_the_same_loop_runs_as_plain_python(monkeypatch):
    import sys

    from cueing import compiled

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.setattr(offline, "_LOOP", {})
    monkeypatch.setattr(offline, "_FEED", {})
    monkeypatch.setattr(compiled, "_CACHE", {})
    flight = samples_from_signals(("sine", 3.0, 2.0), ("sine", 1.0, 1.0), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 90, 30.0)
    _, got = _offline_frames(PARAMS["classical"], flight)
    assert_same_frames(got, [f for _, f in iter_ticks(PARAMS["classical"], flight)])
    with pytest.raises(RuntimeError, match="numba is not installed"):
        offline.run_blocks(PARAMS["classical"], flight, compiled=True)


# --- the CSV text -------------------------------------------------------------------------------------

AWKWARD = [0.0, -0.0, 1e-4, 9.999999999999999e-05, 1e-5, 1.5e-5, -2.5e-7, 5e-324, 1e-310, 1e16, 9999999999999998.0, 1.2345678901234567e17,
           1.7976931348623157e308, math.inf, -math.inf, math.nan, 0.1, 1 / 3, 123456.789, -1e-100, 2.0 ** 60]


def _row(numbers: list[float], names=("", "rate", "azimuth"), ints=(1, 2, 3)) -> list:
    """A cue CSV row of these numbers (repeated to fill the numeric columns), names and counters."""
    out, it = [], iter(numbers * 45)
    for c in OUTPUT_COLUMNS:
        if c in TEXT_COLUMNS:
            out.append(names[len([x for x in out if isinstance(x, str)]) % 3])
        elif c.startswith("case_") or c in ("stale", "rejected"):
            out.append(ints[0])
        else:
            out.append(next(it))
    return out


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=60))
def test_block_formatting_writes_what_repr_writes_for_any_float(numbers):
    rows = [_row(numbers[k:] + numbers[:k]) for k in range(min(3, len(numbers)))]
    want = "".join(map(format_values, rows))
    assert format_rows(rows) == want
    values = np.array(rows, dtype=object)
    table_numbers = np.array([[v if isinstance(v, (int, float)) else 0.0 for v in r] for r in rows], dtype=float)
    assert format_table(values, table_numbers) == want


def test_block_formatting_of_awkward_floats_and_of_random_bit_patterns_is_repr():
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 2**63, size=20_000, dtype=np.uint64).view(np.float64).tolist()
    for numbers in (AWKWARD, bits, (rng.normal(size=5000) * 10.0 ** rng.integers(-9, 19, size=5000)).tolist()):
        rows = [_row(numbers[k:k + 40]) for k in range(0, len(numbers), 40)]
        assert format_rows(rows) == "".join(map(format_values, rows))


@pytest.mark.parametrize("min_ticks", COMPILED_OR_NOT)
def test_polarstar_cue_writes_the_same_file_on_the_compiled_path_and_the_live_one(min_ticks, tmp_path, monkeypatch):
    from app.cli import main

    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", min_ticks)

    src = tmp_path / "in.csv"
    t = np.arange(0.0, 40.0, 1 / 30.0)
    t = t[(t < 12.0) | (t > 13.0)]  # a stale stretch
    rows = np.column_stack([t, 0.2 * np.sin(0.9 * t), 0.1 * np.sin(1.7 * t), 0.3 * np.sin(0.5 * t), 2 * np.sin(1.1 * t), np.sin(0.7 * t), -G_MPS2 + 0.2 * np.sin(3 * t)])
    src.write_text("t,p,q,r,fx,fy,fz\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))
    for algorithm in ("classical", "roma"):
        fast, slow = tmp_path / f"fast-{algorithm}.csv", tmp_path / f"slow-{algorithm}.csv"
        assert main(["cue", str(src), "-o", str(fast), "--algorithm", algorithm, "-q"]) == 0
        with monkeypatch.context() as m:
            m.setattr(offline, "covers", lambda params, n_ticks=None: False)  # the live path: iter_ticks, frame by frame
            assert main(["cue", str(src), "-o", str(slow), "--algorithm", algorithm, "-q"]) == 0
        assert fast.read_bytes() == slow.read_bytes()
        assert b",1,0," in fast.read_bytes()  # the stale stretch is there (stale 1, rejected 0)


# --- the commands' offline paths ------------------------------------------------------------------------

@pytest.mark.parametrize("min_ticks", COMPILED_OR_NOT)
@pytest.mark.parametrize("shift_s", [0.0, 12.345, 1e6 + 0.1234567])
def test_replay_on_the_compiled_chain_gives_the_live_runtimes_frames(min_ticks, shift_s, monkeypatch):
    import dataclasses

    from app.commands.replay import replay_blocks, replay_offline

    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", min_ticks)
    flight = samples_from_signals(("sine", 3.0, 2.0), ("step", 2.0, 0.5), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 300, 30.0)
    flight = [dataclasses.replace(s, t_s=s.t_s + shift_s) for s in _with_gaps(flight, [(4.0, 1.2)])]
    params = PARAMS["roma"]
    want: list = []
    replay_offline(flight, params, want.append)
    got: list = []
    assert replay_blocks(flight, params, lambda block: got.extend(offline.frames(block))) == len(want)
    assert_same_frames(got, want)


@pytest.mark.jsbsim
@pytest.mark.parametrize("min_ticks", COMPILED_OR_NOT)
def test_a_headless_flight_on_the_compiled_chain_gives_fly_headless_frames(min_ticks, monkeypatch):
    from aircraft.manoeuvres import make_manoeuvre_source
    from app.commands.fly import fly_headless, fly_headless_blocks

    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", min_ticks)
    want: list = []
    with make_manoeuvre_source("pull-up", duration_s=3.0) as src:
        fly_headless(src, PARAMS["classical"], on_frame=want.append)
    got: list = []
    with make_manoeuvre_source("pull-up", duration_s=3.0) as src:
        assert fly_headless_blocks(src, PARAMS["classical"], on_block=lambda block: got.extend(offline.frames(block))) == len(want)
    assert_same_frames(got, want)


def test_compares_simulate_is_simulate_for_every_algorithm():
    flight = samples_from_signals(("sine", 3.0, 2.0), ("step", 2.0, 0.5), ("sine", 1.0, 3.0), ("noise", 1.0, 4), ("sine", 2.0, 0.7), 60, 30.0)
    for params in (*PARAMS.values(), CueingParams(algorithm="mpc", mpc_preview_s=0.0, mpc_horizon_s=0.5, mpc_moves=10)):
        state, want = simulate(params, flight)
        got_state, got = offline.simulate(params, flight)
        assert_same_frames(got, want)
        assert got_state.chain == state.chain


def test_a_signal_while_compiled_code_runs_is_handled_after_the_call_not_inside_it():
    import signal

    from cueing.compiled import interrupts_deferred

    seen = []

    def handler(signum, _frame):
        seen.append("handled")
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupts_deferred():
                signal.raise_signal(signal.SIGTERM)  # numba would be unpickling here
                seen.append("the call went on")
        assert seen == ["the call went on", "handled"]
        assert signal.getsignal(signal.SIGTERM) is handler  # put back
    finally:
        signal.signal(signal.SIGTERM, old)


def test_off_the_main_thread_deferring_interrupts_changes_nothing():
    import signal
    import threading

    from cueing.compiled import interrupts_deferred

    before = signal.getsignal(signal.SIGINT)
    errors = []

    def work():
        try:
            with interrupts_deferred():
                pass
        except Exception as exc:  # noqa: BLE001 - what the test looks for
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert errors == [] and signal.getsignal(signal.SIGINT) is before
