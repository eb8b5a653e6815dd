"""Parameter validation that knows the physics: every algorithm at the corners of every range.

The false-cue threshold is twice the specific-force perception threshold of cueing/metrics.py
(0.17 m/s^2): on a gentle 0.5 m/s^2 surge step no corner may give a cue the pilot clearly feels
that is not in the input: an opposite-sign surge cue while the input is above threshold, a surge
cue before the input starts, or any sway cue (the input has none).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cueing.evaluation.metrics import PERCEPTION_THRESHOLDS, peak_false_cue
from cueing.mpc import block_lengths
from cueing.params import _RANGES, ALGORITHMS, CueingParams, ParamsError, min_mpc_moves, params_from_mapping
from cueing.pipeline import simulate
from cueing.types import MotionSample

from kinematics import G_MPS2 as G
THRESHOLD_MPS2 = PERCEPTION_THRESHOLDS["fx"]
FALSE_CUE_LIMIT_MPS2 = 2.0 * THRESHOLD_MPS2
ONSET_S = 0.3


def gentle_surge(duration_s: float = 3.0, dt_s: float = 0.01, fx_mps2: float = 0.5) -> list[MotionSample]:
    """Level flight, then a 0.5 m/s^2 surge ramped in over 0.3 s (a gentle throttle-up)."""
    out = []
    for k in range(int(round(duration_s / dt_s)) + 1):
        t = k * dt_s
        a = fx_mps2 * min(1.0, max(0.0, (t - ONSET_S) / 0.3))
        out.append(MotionSample(t, (a, 0.0, -G), (0.0, 0.0, 0.0), attitude_rad=(0.0, 0.0, 0.0)))
    return out


GENTLE = gentle_surge()


def worst_false_cue(frames) -> float:
    t = np.array([f.t_s for f in frames])
    ref = np.array([f.ref_specific_force_mps2 for f in frames])
    cab = np.array([f.cab_specific_force_mps2 for f in frames])
    opposite = peak_false_cue(ref[:, 0], cab[:, 0], THRESHOLD_MPS2)
    early = float(np.abs(cab[t < ONSET_S, 0]).max())
    sway = float(np.abs(cab[:, 1]).max())
    return max(opposite, early, sway)


CORNERS = [(alg, name, end) for alg in ALGORITHMS for name in _RANGES for end in (0, 1)]


@pytest.mark.parametrize("alg,name,end", CORNERS, ids=[f"{a}-{n}-{'lo' if e == 0 else 'hi'}" for a, n, e in CORNERS])
def test_every_algorithm_at_every_range_corner_gives_no_false_cue_on_a_gentle_input(alg, name, end):
    value = _RANGES[name][end]
    try:
        params = CueingParams(algorithm=alg).replace(**{name: value})
    except ParamsError as exc:  # a corner another field's bound excludes: refused by name, cleanly
        assert str(exc).split(":")[0] in {name, "mpc_moves", "mpc_horizon_s", "stale_timeout_s"}, exc
        return
    _, frames = simulate(params, GENTLE)
    assert len(frames) >= int(round(3.0 / params.dt_s))  # the whole input, at its own tick
    assert worst_false_cue(frames) <= FALSE_CUE_LIMIT_MPS2


def test_the_defaults_cue_the_gentle_surge_without_a_false_cue_above_the_threshold_itself():
    for alg in ALGORITHMS:
        _, frames = simulate(CueingParams(algorithm=alg), GENTLE)
        assert worst_false_cue(frames) <= THRESHOLD_MPS2, alg


def test_a_short_mpc_horizon_is_refused_with_the_physics_bound_in_the_message():
    with pytest.raises(ParamsError, match=r"^mpc_horizon_s: 0.05 is out of range \[0.2, 3\]"):
        CueingParams(algorithm="mpc", mpc_horizon_s=0.05)  # 2 sqrt(l / g) at the shortest arm, 0.2 m
    for h in (0.2, 0.3, 0.4):
        with pytest.raises(ParamsError, match=r"^mpc_horizon_s: .*2 sqrt\(head_offset_m / g\) = 0\.474 s"):
            CueingParams(algorithm="mpc", mpc_horizon_s=h)
    # the bound follows the head offset: 0.3 s is enough for a 0.2 m arm, not for 0.55 m
    assert CueingParams(algorithm="mpc", head_offset_m=0.2, mpc_horizon_s=0.3).mpc_horizon_s == 0.3
    with pytest.raises(ParamsError, match="mpc_horizon_s"):
        CueingParams(head_offset_m=2.0, mpc_horizon_s=0.8)  # 2 sqrt(2 / g) = 0.90 s


def test_what_the_short_horizon_did_before_it_was_refused_is_a_large_false_cue():
    # below the bound the MPC pins the cab (the reason for the bound): build it past validation
    # (the optimiser itself: equal weights and no guard, which would hand the cab back to the
    # classical washout)
    p = CueingParams(algorithm="mpc", mpc_weight_rate=1.0, mpc_guard_window_s=0.0)
    object.__setattr__(p, "mpc_horizon_s", 0.2)
    _, frames = simulate(p, GENTLE)
    assert worst_false_cue(frames) > 10 * THRESHOLD_MPS2


@pytest.mark.parametrize("value", [20.5, 1.5, "20", True, math.nan, math.inf])
def test_mpc_moves_must_be_an_integer_and_the_message_names_the_field(value):
    with pytest.raises(ParamsError, match=r"^mpc_moves: "):
        CueingParams(algorithm="mpc", mpc_moves=value)


def test_integer_fields_are_stored_as_integers_and_an_integral_float_is_taken():
    p = CueingParams(mpc_moves=20.0, mpc_max_iterations=50)
    assert p.mpc_moves == 20 and type(p.mpc_moves) is int
    assert type(p.mpc_max_iterations) is int
    with pytest.raises(ParamsError, match=r"^mpc_max_iterations: must be an integer, got 2.5"):
        CueingParams(mpc_max_iterations=2.5)
    assert params_from_mapping({"mpc_moves": 30}).mpc_moves == 30


@pytest.mark.parametrize("moves", [1, 2, 3, 8])
def test_too_few_move_blocks_are_refused_cleanly_never_an_assertion(moves):
    with pytest.raises(ParamsError, match=r"^mpc_moves: ") as exc:
        CueingParams(algorithm="mpc", mpc_moves=moves)
    assert "AssertionError" not in str(exc.value)
    p = CueingParams(algorithm="mpc", mpc_moves=9)  # the least for the default 100-tick horizon
    _, frames = simulate(p, GENTLE[:50])
    assert len(frames) > 40


@settings(max_examples=200, deadline=None)
@given(n_ticks=st.integers(2, 3000), extra=st.integers(0, 100))
def test_every_accepted_move_count_builds_its_blocks(n_ticks, extra):
    least = min_mpc_moves(n_ticks)
    lengths = block_lengths(n_ticks, least + extra)  # no AssertionError at or above the least
    assert lengths[0] == 1 and sum(lengths) == n_ticks
    if least > 1:
        with pytest.raises(AssertionError):
            block_lengths(n_ticks, least - 1)  # the least is the least


def test_a_fine_tick_asks_for_more_move_blocks_for_the_mpc_only():
    with pytest.raises(ParamsError, match=r"^mpc_moves: 20 .* 1000-tick horizon .* at least 26"):
        CueingParams(algorithm="mpc", dt_s=0.001)
    assert CueingParams(algorithm="roma", dt_s=0.001).dt_s == 0.001
    assert CueingParams(algorithm="mpc", dt_s=0.001, mpc_moves=26).mpc_moves == 26
