"""The MPC on the offline run's blocks (cueing/offline_mpc.py) gives the frames of
cueing.pipeline.iter_ticks (the plain-Python MPC) within 1e-9 (its compiled tick solves the QPs
with DAQP's C routine, the Python MPC with daqp.solve), causal or handed a preview, across stale
stretches, whatever the blocks' length, and run in chunks as simulate runs them; ``polarstar cue``
takes it for a run long enough (offline.COMPILE_MIN_TICKS), and a shorter one stays on the
plain-Python path."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cueing import offline
from cueing.evaluation.scenarios import aerobatic
from cueing.params import CueingParams
from cueing.pipeline import iter_ticks, simulate
from kinematics import G_MPS2
from test_live_compiled import MPC_TOL, _assert_same_mpc_states
from test_offline import HAVE_NUMBA, _offline_frames, _with_gaps, assert_same_frames, flights

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")

#: a short horizon, as the MPC's other tests take it (the frames' agreement does not hang on it)
SHORT = dict(algorithm="mpc", mpc_horizon_s=0.5, mpc_moves=10)


def _assert_same_states(got, want) -> None:
    """The run's state after its last tick: the resampler's and the feed's the same, the chain's
    and the MPC's within the tolerance."""
    assert (got.resampler, got.washout_primed, got.stale, got.latest, got.ticks) == (want.resampler, want.washout_primed, want.stale, want.latest, want.ticks)
    np.testing.assert_allclose(np.array(_floats(got.chain)), np.array(_floats(want.chain)), rtol=0, atol=MPC_TOL)
    assert (got.mpc is None) == (want.mpc is None)
    if got.mpc is not None:
        _assert_same_mpc_states(got.mpc, want.mpc)


def _floats(v) -> list[float]:
    if isinstance(v, tuple):
        return [x for part in v for x in _floats(part)]
    return [float(v)]


@pytest.mark.parametrize("preview_s", [0.0, 0.3, 1.0])
def test_the_mpcs_blocks_give_iter_ticks_frames_across_a_stale_second_with_and_without_a_preview(preview_s):
    params = CueingParams(algorithm="mpc", mpc_preview_s=preview_s)
    flight = [s for s in aerobatic() if s.t_s < 50.0 and not 40.0 <= s.t_s < 41.0]  # a stale second: the fade, then the MPC afresh
    want_state, want = simulate(params, flight)
    run, got = _offline_frames(params, flight, block_ticks=1500)
    assert sum(f.stale for f in got) > 50
    assert_same_frames(got, want, MPC_TOL)
    _assert_same_states(run.state, want_state)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(flight=flights(), preview_s=st.sampled_from((0.0, 0.05, 0.5)), block=st.sampled_from((1, 7, 64, 4096)), lazy=st.booleans())
def test_the_mpcs_blocks_give_iter_ticks_frames_on_generated_flights_whatever_the_blocks_length(flight, preview_s, block, lazy):
    params = CueingParams(**SHORT, mpc_preview_s=preview_s)
    want = [f for _, f in iter_ticks(params, flight)]
    run, got = _offline_frames(params, iter(flight) if lazy else flight, block_ticks=block)
    assert_same_frames(got, want, MPC_TOL)
    assert run.ticks == len(want) == run.state.ticks


def test_a_run_in_short_blocks_gives_a_run_in_one_blocks_frames_to_the_bit():
    params = CueingParams(algorithm="mpc", mpc_preview_s=1.0)
    flight = _with_gaps([s for s in aerobatic() if s.t_s < 20.0], [(8.0, 0.7)])
    one, whole = _offline_frames(params, flight)
    short, chunked = _offline_frames(params, iter(flight), block_ticks=37)
    assert_same_frames(chunked, whole, 0.0)
    assert short.state.chain == one.state.chain and short.state.mpc == one.state.mpc


def test_a_run_in_chunks_of_samples_gives_simulates_chunked_frames_and_states():
    params = CueingParams(**SHORT, mpc_preview_s=0.5)
    flight = _with_gaps([s for s in aerobatic() if s.t_s < 12.0], [(3.0, 0.8)])
    cut = next(i for i, s in enumerate(flight) if s.t_s > 6.0)
    first, second = flight[:cut], flight[cut:]
    t_end = first[-1].t_s
    s1, want1 = simulate(params, first, t_end_s=t_end)
    s2, want2 = simulate(params, second, state=s1, t_start_s=want1[-1].t_s + params.dt_s)
    run1, got1 = _offline_frames(params, first, t_end_s=t_end, block_ticks=200)
    _assert_same_states(run1.state, s1)
    run2, got2 = _offline_frames(params, second, state=run1.state, t_start_s=got1[-1].t_s + params.dt_s, block_ticks=200)
    assert_same_frames(got1 + got2, want1 + want2, MPC_TOL)
    _assert_same_states(run2.state, s2)


def test_offline_simulate_runs_a_long_mpc_run_in_blocks_and_a_short_one_in_python(monkeypatch):
    params = CueingParams(**SHORT, mpc_preview_s=0.5)
    flight = [s for s in aerobatic() if s.t_s < 5.0]
    _, want = simulate(params, flight)
    calls = []
    real = offline.run_blocks
    monkeypatch.setattr(offline, "run_blocks", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    _, short = offline.simulate(params, flight)
    assert calls == [] and short == want  # below COMPILE_MIN_TICKS: iter_ticks itself, to the bit
    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", 0)
    _, long = offline.simulate(params, flight)
    assert calls == [1]
    assert_same_frames(long, want, MPC_TOL)


def _cue_input(path) -> None:
    t = np.arange(0.0, 40.0, 1 / 30.0)
    t = t[(t < 12.0) | (t > 13.0)]  # a stale stretch
    rows = np.column_stack([t, 0.2 * np.sin(0.9 * t), 0.1 * np.sin(1.7 * t), 0.3 * np.sin(0.5 * t), 2 * np.sin(1.1 * t), np.sin(0.7 * t), -G_MPS2 + 0.2 * np.sin(3 * t)])
    path.write_text("t,p,q,r,fx,fy,fz\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))


def _read(path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_polarstar_cue_writes_the_mpcs_blocks_within_the_tolerance_of_the_python_path_and_a_short_run_on_it(tmp_path, monkeypatch):
    from app.cli import main

    src = tmp_path / "in.csv"
    _cue_input(src)
    slow = tmp_path / "slow.csv"
    assert main(["cue", str(src), "-o", str(slow), "--algorithm", "mpc", "-q"]) == 0  # 40 s: below COMPILE_MIN_TICKS, plain Python
    with monkeypatch.context() as m:
        m.setattr(offline, "covers", lambda params, n_ticks=None: False)  # iter_ticks, frame by frame
        python = tmp_path / "python.csv"
        assert main(["cue", str(src), "-o", str(python), "--algorithm", "mpc", "-q"]) == 0
    assert slow.read_bytes() == python.read_bytes()
    calls = []
    real = offline.run_blocks
    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", 0)
    monkeypatch.setattr(offline, "run_blocks", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    fast = tmp_path / "fast.csv"
    assert main(["cue", str(src), "-o", str(fast), "--algorithm", "mpc", "-q"]) == 0
    assert calls == [1]
    (head, got), (head_want, want) = _read(fast), _read(slow)
    assert head == head_want and len(got) == len(want)
    text = [i for i, name in enumerate(head) if name.startswith("limit_")]
    assert [[r[i] for i in text] for r in got] == [[r[i] for i in text] for r in want]
    numbers = [i for i in range(len(head)) if i not in text]
    a, b = (np.array([[float(r[i]) for i in numbers] for r in rows]) for rows in (got, want))
    np.testing.assert_allclose(a, b, rtol=0, atol=MPC_TOL)
    assert any(r[head.index("stale")] == "1" for r in got)


def test_cues_tally_of_the_mpcs_blocks_keeps_the_ticks_the_peaks_and_the_state_and_an_interrupt_keeps_what_was_written():
    from app.commands.cue import _Tally
    from cueing.pipeline import initial_state

    params = CueingParams(algorithm="mpc", mpc_preview_s=1.0)
    flight = [s for s in aerobatic() if s.t_s < 40.0 and not 20.0 <= s.t_s < 21.0]  # a stale second: the fade, then the preview afresh
    want_state, want = simulate(params, flight)

    class Writer:
        def __init__(self, stop_after: int | None = None):
            self.frames, self.stop_after = [], stop_after

        def write_block(self, block):
            if self.stop_after is not None and len(self.frames) >= self.stop_after:
                raise KeyboardInterrupt
            self.frames += offline.frames(block)

    writer, done = Writer(), []
    tally = _Tally(initial_state(params), flight[0].t_s)
    tally.blocks(offline.run_blocks(params, iter(flight), block_ticks=1000), writer, done.append)
    assert_same_frames(writer.frames, want, MPC_TOL)
    assert tally.ticks == len(want) and tally.state.ticks == len(want) and len(done) == 4
    assert tally.peak == pytest.approx([max(abs(f.cab_rad[a]) for f in want) for a in range(3)], abs=MPC_TOL)
    _assert_same_states(tally.state, want_state)
    writer, tally = Writer(stop_after=2000), _Tally(initial_state(params), flight[0].t_s)
    with pytest.raises(KeyboardInterrupt):
        tally.blocks(offline.run_blocks(params, iter(flight), block_ticks=1000), writer, None)
    assert tally.ticks == len(writer.frames) == 2000 and tally.state.ticks >= 2000


@pytest.mark.jsbsim
@pytest.mark.parametrize("preview_s", [0.0, 1.0])
def test_a_headless_mpc_flight_in_blocks_gives_fly_headless_frames(preview_s, monkeypatch):
    from aircraft.manoeuvres import make_manoeuvre_source
    from app.commands.fly import fly_headless, fly_headless_blocks

    params = CueingParams(algorithm="mpc", mpc_preview_s=preview_s)
    monkeypatch.setattr(offline, "COMPILE_MIN_TICKS", 0)
    want: list = []
    with make_manoeuvre_source("pull-up", duration_s=4.0) as src:
        fly_headless(src, params, on_frame=want.append)
    got: list = []
    with make_manoeuvre_source("pull-up", duration_s=4.0) as src:
        assert offline.covers(params, src.duration_s / params.dt_s)
        assert fly_headless_blocks(src, params, on_block=lambda block: got.extend(offline.frames(block))) == len(want)
    assert_same_frames(got, want, MPC_TOL)
