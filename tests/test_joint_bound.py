"""The joint causal bound (cueing/evaluation/joint.py): one causal cab over a family of flights
that share their start and part later, the best one causal controller can do on that family."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cueing.evaluation.joint import causal_ties, joint_bound_least_geomean, joint_causal_bound, shared_ticks
from cueing.evaluation.optimum import _bounds_held, _errors_of_frames, causal_bound, cue_cost, geomean
from cueing.evaluation.scenarios import onset_family
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate
from kinematics.head import head_cues

P = DEFAULT_PARAMS
FAMILY = onset_family()
SURGE = {k: v for k, v in FAMILY.items() if k.startswith("surge")}


@pytest.fixture(scope="module")
def joint():
    return joint_causal_bound(P, FAMILY)


def _first_moved_tick(a, b) -> int:
    """The tick at which the first sample where two flights differ arrives."""
    t = next(s.t_s for s, r in zip(a, b) if s.specific_force_body_mps2 != r.specific_force_body_mps2)
    return math.ceil(t / P.dt_s - 1e-9)


def test_the_family_is_a_step_and_two_pulses_per_axis_equal_until_each_pulse_starts_to_end():
    assert set(FAMILY) == {f"{ax}-{s}" for ax in ("surge", "sway") for s in ("step", "pulse-0.3s", "pulse-1s")}
    for ax, i in (("surge", 0), ("sway", 1)):
        step = FAMILY[f"{ax}-step"]
        for name, dur in (("pulse-0.3s", 0.3), ("pulse-1s", 1.0)):
            pulse = FAMILY[f"{ax}-{name}"]
            end = 1.0 + dur - 0.1  # the pulse starts to end
            for s, r in zip(step, pulse):
                if abs(s.t_s - end) > 1e-9:
                    assert (s.specific_force_body_mps2 == r.specific_force_body_mps2) == (s.t_s < end)
            assert max(s.specific_force_body_mps2[i] for s in pulse) == pytest.approx(2.0)


def test_flights_share_the_ticks_up_to_the_arrival_of_their_first_different_sample(joint):
    for i, a in enumerate(joint.names):
        for j, b in enumerate(joint.names):
            expected = len(joint.solutions[i].t_s) if a == b else _first_moved_tick(FAMILY[a], FAMILY[b])
            assert joint.shared[i][j] == expected
    assert set(joint.onset_ticks) == {_first_moved_tick(FAMILY["surge-step"], FAMILY["sway-step"])}


def test_the_cabs_are_equal_on_the_shared_ticks_and_part_after(joint):
    for i in range(len(joint.names)):
        for j in range(i):
            d = joint.shared[i][j]
            si, sj = joint.solutions[i], joint.solutions[j]
            for hi, hj in ((si.angles_rad, sj.angles_rad), (si.rates_radps, sj.rates_radps), (si.accels_radps2, sj.accels_radps2)):
                assert np.max(np.abs(hi[:d] - hj[:d])) < 1e-9
            assert np.max(np.abs(si.angles_rad[d:] - sj.angles_rad[d:])) > 1e-3


def test_each_cab_rests_before_the_onset_and_holds_the_bounds(joint):
    for s, k0 in zip(joint.solutions, joint.onset_ticks):
        assert s.status == ("Solved", "Solved")
        assert np.max(np.abs(s.accels_radps2[:k0, 1:])) < 1e-9
        assert np.all(np.abs(s.angles_rad[:, 1:]) <= np.array(P.angle_bounds_rad[1:]) + 1e-6)
        assert np.all(np.abs(s.accels_radps2[:, 1:]) <= np.array(P.accel_bounds_radps2[1:]) + 1e-6)


def test_each_flights_joint_cost_is_at_least_its_own_causal_bounds(joint):
    own = {}
    for name, cost in zip(joint.names, joint.costs):
        b = causal_bound(P, FAMILY[name], rate_weights=(1.0,)).solutions[0]
        own[name] = cue_cost(b.ref_f_mps2, b.ref_omega_radps, b.cab_f_mps2, b.cab_omega_radps)
        assert cost >= own[name] * (1 - 1e-4)
    # every flight pays for the others it cannot be told apart from at first
    assert all(cost > 1.1 * own[name] for name, cost in zip(joint.names, joint.costs))


def _model_cost(frames, sol) -> float:
    """A run's cue cost on the optimum's model: its commanded pitch and roll, the bound's yaw."""
    yaw, T, l = sol.angles_rad[:, 0], P.dt_s, P.head_offset_m
    dyaw = np.diff(np.concatenate([[0.0], yaw])) / T
    ddyaw = np.diff(np.concatenate([[0.0], dyaw])) / T
    cues = [head_cues((yaw[k], *fr.cab_cmd_rad[1:]), (dyaw[k], *fr.cab_cmd_rate_radps[1:]), (ddyaw[k], *fr.cab_cmd_accel_radps2[1:]), l) for k, fr in enumerate(frames)]
    return cue_cost(sol.ref_f_mps2, sol.ref_omega_radps, np.array([c[0] for c in cues]), np.array([c[1] for c in cues]))


def test_the_causal_mpc_is_a_feasible_cab_of_the_family_and_costs_at_least_the_joint_bound(joint):
    p = P.replace(algorithm="mpc", mpc_preview_s=0.0)
    runs = {name: simulate(p, FAMILY[name])[1] for name in joint.names}
    cmd = {name: np.hstack([[fr.cab_cmd_rad for fr in f], [fr.cab_cmd_accel_radps2 for fr in f]]) for name, f in runs.items()}
    # feasible: causal (one cab on every shared tick), at rest before the onset, within the bounds
    for i, a in enumerate(joint.names):
        assert np.all(cmd[a][: joint.onset_ticks[i]] == 0.0)
        assert _bounds_held(p, runs[a])
        for j, b in enumerate(joint.names):
            assert np.array_equal(cmd[a][: joint.shared[i][j]], cmd[b][: joint.shared[i][j]])
    mpc_total = sum(_model_cost(runs[name], s) for name, s in zip(joint.names, joint.solutions))
    assert joint.total_cost <= mpc_total


def test_a_family_of_one_flight_gives_the_causal_bounds_own_result():
    name = "surge-pulse-1s"
    one = joint_causal_bound(P, {name: FAMILY[name]})
    b = causal_bound(P, FAMILY[name], rate_weights=(1.0,))
    assert one.onset_ticks == (b.onset_tick,)
    assert np.allclose(one.solutions[0].angles_rad, b.solutions[0].angles_rad, atol=1e-9)
    assert one.errors[0] == pytest.approx(b.errors[0], rel=1e-9, abs=1e-12)


def test_weighting_a_flight_more_lowers_its_cost_and_raises_the_others():
    pair = {k: SURGE[k] for k in ("surge-step", "surge-pulse-0.3s")}
    even = joint_causal_bound(P, pair)
    step_heavy = joint_causal_bound(P, pair, weights=(10.0, 1.0))
    assert step_heavy.costs[0] < even.costs[0] and step_heavy.costs[1] > even.costs[1]
    assert step_heavy.total_cost == pytest.approx(10.0 * step_heavy.costs[0] + step_heavy.costs[1])


def test_the_least_geomean_weighting_scores_a_geomean_no_worse_than_equal_weights():
    cl = [math.sqrt(sum(e**2 for e in (_errors_of_frames(simulate(P.replace(algorithm="classical"), s)[1])[a] for a in ("fx", "q")))) for s in SURGE.values()]

    def geomean_ratio(jb):
        return geomean(math.sqrt(e["fx"] ** 2 + e["q"] ** 2) / c for e, c in zip(jb.errors, cl))

    least = joint_bound_least_geomean(P, SURGE, cl, iterations=3)
    assert geomean_ratio(least) < geomean_ratio(joint_causal_bound(P, SURGE, weights=[1 / c**2 for c in cl])) - 1e-4


@st.composite
def _prefix_family(draw):
    """References of flights that each copy an earlier one up to a tick and differ after."""
    n, m = draw(st.integers(5, 40)), draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    onset = draw(st.integers(0, n))
    refs = []
    for j in range(m):
        f = np.tile((0.0, 0.0, -9.80665), (n, 1))
        f[onset:, 0] += rng.normal(size=n - onset) + 3.0
        if j:
            parent, d = draw(st.integers(0, j - 1)), draw(st.integers(0, n))
            f[:d] = refs[parent][:d]
        refs.append(f)
    return refs


@settings(max_examples=80, deadline=None)
@given(_prefix_family())
def test_the_ties_make_every_pair_of_flights_one_cab_on_every_tick_they_share_each_tick_tied_once(refs):
    w = np.zeros((refs[0].shape[0], 3))
    m = len(refs)
    shared = np.array([[shared_ticks(refs[i], w, refs[j], w) for j in range(m)] for i in range(m)])
    onsets = [int(np.argmax(np.any(r != r[0], axis=1))) if np.any(r != r[0]) else r.shape[0] for r in refs]
    ties = causal_ties(shared, onsets)
    for k in range(refs[0].shape[0]):
        group = list(range(m))  # union-find over the ties that hold on tick k

        def root(i):
            while group[i] != i:
                i = group[i]
            return i

        tied = [(j, i) for j, i, k0, k1 in ties if k0 <= k < k1]
        assert len({j for j, _ in tied}) == len(tied)
        for j, i in tied:
            group[root(j)] = root(i)
        for i in range(m):
            for j in range(m):
                if onsets[i] <= k < shared[i, j]:
                    assert root(i) == root(j)
