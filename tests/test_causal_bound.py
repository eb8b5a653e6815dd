"""The causal bound (cueing/evaluation/optimum.py, causal_bound): the full-preview optimum held at
rest until the reference leaves trim, the least error a causal or budgeted controller can reach."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cueing.evaluation.optimum import _errors_of_frames, causal_bound, cue_cost, geomean, onset_tick, optimum
from cueing.evaluation.scenarios import onset_suite
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate
from kinematics import G_MPS2
from kinematics.head import head_cues

P = DEFAULT_PARAMS
TRIM_F, TRIM_W = (0.0, 0.0, -G_MPS2), (0.0, 0.0, 0.0)


def _trim(n):
    return np.tile(TRIM_F, (n, 1)), np.tile(TRIM_W, (n, 1))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 199), st.integers(0, 5), st.floats(1e-6, 5.0), st.sampled_from([-1.0, 1.0]))
def test_the_onset_is_the_first_tick_any_channel_leaves_trim(k, channel, amplitude, sign):
    ref_f, ref_w = _trim(200)
    target = ref_f if channel < 3 else ref_w
    target[k:, channel % 3] += sign * amplitude
    assert onset_tick(ref_f, ref_w) == k


def test_a_record_that_never_leaves_trim_has_its_onset_past_the_end_and_one_not_at_trim_at_tick_0():
    ref_f, ref_w = _trim(50)
    assert onset_tick(ref_f, ref_w) == 50
    ref_f[:, 0] = 0.5  # a sustained surge from the first tick: the cab need not rest
    assert onset_tick(ref_f, ref_w) == 0


def test_the_onset_of_a_step_is_the_tick_its_first_moved_sample_arrives():
    samples = onset_suite()["surge-step"]
    first = next(s.t_s for s in samples if s.specific_force_body_mps2[0] != 0.0)
    bound = causal_bound(P, samples, rate_weights=(1.0,))
    assert bound.onset_tick == math.ceil(first / P.dt_s - 1e-9) > 0


def test_the_bound_rests_at_home_before_the_onset_and_moves_after_it():
    bound = causal_bound(P, onset_suite()["surge-step"], rate_weights=(0.1, 1.0, 10.0))
    k0 = bound.onset_tick
    for s in bound.solutions:
        for hist in (s.angles_rad, s.rates_radps, s.accels_radps2):
            assert np.max(np.abs(hist[:k0, 1:])) < 1e-9
        assert np.max(np.abs(s.angles_rad[k0:, 1])) > 1e-3


def _model_cues(frames, yaw_rad, dt_s, l):
    """The cues of a run's commanded pitch and roll on the optimum's model (its yaw differenced
    as the optimum differences it)."""
    dyaw = np.diff(np.concatenate([[0.0], yaw_rad])) / dt_s
    ddyaw = np.diff(np.concatenate([[0.0], dyaw])) / dt_s
    f, w = [], []
    for k, fr in enumerate(frames):
        fk, wk = head_cues((yaw_rad[k], *fr.cab_cmd_rad[1:]), (dyaw[k], *fr.cab_cmd_rate_radps[1:]), (ddyaw[k], *fr.cab_cmd_accel_radps2[1:]), l)
        f.append(fk)
        w.append(wk)
    return np.array(f), np.array(w)


def test_the_bounds_cost_lies_between_the_full_preview_optimums_and_the_classical_cabs():
    for name in ("surge-step", "sway-pulse-0.3s"):
        samples = onset_suite()[name]
        bound = causal_bound(P, samples, rate_weights=(1.0,))
        b, opt = bound.solutions[0], optimum(P, samples)
        _, frames = simulate(P.replace(algorithm="classical"), samples)
        # the classical cab is a feasible point of the bound's problem: at rest before the onset, within the bounds
        cmd = np.array([fr.cab_cmd_rad for fr in frames])
        assert np.all(cmd[: bound.onset_tick] == 0.0)
        assert np.all(np.abs(cmd) <= np.array(P.angle_bounds_rad) + 1e-9)
        cl_f, cl_w = _model_cues(frames, b.angles_rad[:, 0], P.dt_s, P.head_offset_m)
        cost = lambda f, w: cue_cost(b.ref_f_mps2, b.ref_omega_radps, f, w)  # noqa: E731
        assert cost(opt.cab_f_mps2, opt.cab_omega_radps) < cost(b.cab_f_mps2, b.cab_omega_radps) < cost(cl_f, cl_w)


def test_with_no_quiet_start_the_bound_is_the_full_preview_optimum():
    samples = onset_suite()["random-surge-sway"]
    bound, opt = causal_bound(P, samples, rate_weights=(1.0,)), optimum(P, samples)
    assert bound.onset_tick == 0
    assert np.allclose(bound.solutions[0].angles_rad, opt.angles_rad, atol=1e-9)


def test_a_heavier_rate_weight_trades_force_error_for_rate_error():
    bound = causal_bound(P, onset_suite()["surge-pulse-0.3s"], rate_weights=(0.1, 1.0, 10.0))
    fx = [e["fx"] for e in bound.errors]
    q = [e["q"] for e in bound.errors]
    assert fx[0] < fx[1] < fx[2] and q[0] > q[1] > q[2]
    assert bound.pair_errors(("fx", "q")) in bound.errors
    assert bound.pair_score(("fx", "q")) == min(geomean((e["fx"], e["q"])) for e in bound.errors)


def test_the_causal_mpc_scores_no_better_than_the_bound_on_surge_step():
    samples = onset_suite()["surge-step"]
    _, frames = simulate(P.replace(algorithm="mpc", mpc_preview_s=0.0), samples)
    e = _errors_of_frames(frames)
    assert causal_bound(P, samples).pair_score(("fx", "q")) <= geomean((e["fx"], e["q"]))
