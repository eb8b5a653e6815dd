"""The MPC's tick on arrays (cueing/mpc_arrays.py), run as plain Python, gives the Python MPC
stage's targets, cases and azimuth aim tick by tick, causal or handed a preview; its state goes
into the arrays and back unchanged; a preview longer than its designs reach and a DAQP release
whose structures it does not know are refused."""

from __future__ import annotations

import numpy as np
import pytest

from cueing import mpc_arrays
from cueing import pipeline as pl
from cueing.evaluation.scenarios import aerobatic
from cueing.params import CueingParams

PARAMS = CueingParams(algorithm="mpc")


def _run(seconds: float, stage=None):
    """Pipeline states over the aerobatic flight's first ``seconds``; ``stage`` wraps the MPC's."""
    flight = [s for s in aerobatic() if s.t_s < seconds]
    st, c = pl.initial_state(PARAMS), pl.design(PARAMS)
    t0, i, states = flight[0].t_s, 0, []
    for k in range(int((flight[-1].t_s - t0) / PARAMS.dt_s)):
        t = t0 + k * PARAMS.dt_s
        j = i
        while j < len(flight) and flight[j].t_s <= t:
            j += 1
        st, _ = pl.step(PARAMS, st, t, flight[i:j], c)
        i = j
        states.append(st)
    return states


def _beside_the_python_stage(monkeypatch, params):
    """Make the pipeline's MPC stage run the array tick beside the Python one on every tick (the
    Python one's result goes on); returns the arrays and the list each tick appends to: (targets,
    cases, aim) of the array tick and of the Python stage, interleaved."""
    arrays = mpc_arrays.arrays_for(params)
    python_stage = pl.mpc_targets
    seen = []

    def both(params, context, state, ref, highpass, lowpass, classical):
        want = python_stage(params, context, state, ref, highpass, lowpass, classical)
        if context.mpc is None:
            mpc_arrays.put_state(arrays, None)
        if params.mpc_preview_s > 0.0:
            _, known = pl.mpc_preview(params, context.mpc.ahead if context.mpc is not None else None, context.resampler, context.t_s, ref, context.preview)
            mpc_arrays.put_preview(arrays, params, known)
        got = mpc_arrays.mpc_array_targets(params, (*arrays, pl.drive_params(params)), state, ref, highpass, lowpass, classical)
        seen.append((got[2], want[2], got[3], want[3], got[4], want[4]))
        return want

    monkeypatch.setattr(pl, "mpc_targets", both)
    return arrays, seen


def test_the_array_tick_gives_the_python_stages_targets_and_cases(monkeypatch):
    arrays, seen = _beside_the_python_stage(monkeypatch, PARAMS)
    states = _run(8.0)
    assert len(seen) > 500
    np.testing.assert_allclose([s[0] for s in seen], [s[1] for s in seen], rtol=0, atol=1e-12)
    assert [s[2] for s in seen] == [s[3] for s in seen]
    mine, theirs = mpc_arrays.get_state(arrays), states[-1].mpc
    assert (mine.solves, mine.fallbacks_by_axis, mine.max_iterations, mine.last_status, mine.sense_pitch, mine.sense_roll) == (
        theirs.solves, theirs.fallbacks_by_axis, theirs.max_iterations, theirs.last_status, theirs.sense_pitch, theirs.sense_roll)


@pytest.mark.parametrize("preview_s", [0.05, 0.3, 1.0])
def test_the_array_tick_handed_a_preview_gives_the_python_stages_targets_cases_and_aim(monkeypatch, preview_s):
    params = PARAMS.replace(mpc_preview_s=preview_s)
    arrays, seen = _beside_the_python_stage(monkeypatch, params)
    state, _ = pl.simulate(params, [s for s in aerobatic() if s.t_s < 6.0])
    assert len(seen) > 500
    np.testing.assert_allclose([s[0] for s in seen], [s[1] for s in seen], rtol=0, atol=1e-12)
    assert [s[2] for s in seen] == [s[3] for s in seen]
    aims = [(s[4], s[5]) for s in seen if s[5] is not None]
    assert aims and all(got is not None and abs(got - want) <= 1e-12 for got, want in aims)
    assert all(s[4] is None for s in seen if s[5] is None)
    mine, theirs = mpc_arrays.get_state(arrays), state.mpc
    assert (mine.solves, mine.fallbacks_by_axis, mine.last_status, mine.sense_pitch, mine.sense_roll) == (
        theirs.solves, theirs.fallbacks_by_axis, theirs.last_status, theirs.sense_pitch, theirs.sense_roll)


def test_the_arrays_hold_the_design_of_every_preview_step_their_parameters_reach():
    assert mpc_arrays.preview_steps(PARAMS) == 0
    assert mpc_arrays.preview_steps(PARAMS.replace(mpc_preview_s=0.3)) == 5  # 30 ticks of a full 50: 0.6, to 5 of 8 steps
    assert mpc_arrays.preview_steps(PARAMS.replace(mpc_preview_s=1.0)) == 8


def test_a_preview_longer_than_the_arrays_designs_reach_is_refused():
    params = PARAMS.replace(mpc_preview_s=0.1)
    arrays = mpc_arrays.arrays_for(params)
    ok = tuple(np.zeros(11) for _ in range(4))
    mpc_arrays.put_preview(arrays, params, ok)
    with pytest.raises(ValueError):
        mpc_arrays.put_preview(arrays, params, tuple(np.zeros(41) for _ in range(4)))


def test_the_mpc_state_comes_back_from_the_arrays_unchanged():
    arrays = mpc_arrays.arrays_for(PARAMS)
    states = [s.mpc for s in _run(3.0) if s.mpc is not None]
    for st in (states[0], states[len(states) // 2], states[-1]):
        mpc_arrays.put_state(arrays, st)
        assert mpc_arrays.get_state(arrays) == st
    for first in (None, states[-1].__class__()):  # the MPC's first tick (mpc_step takes None for a blank state)
        mpc_arrays.put_state(arrays, first)
        assert mpc_arrays.get_state(arrays) is None


def test_a_daqp_release_of_unknown_structures_is_refused(monkeypatch):
    from importlib import metadata

    monkeypatch.setattr(metadata, "version", lambda name: "0.0.1")
    with pytest.raises(LookupError):
        mpc_arrays.arrays_for(PARAMS)
