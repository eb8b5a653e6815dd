"""Receding-horizon cueing (cueing/mpc.py) and the full-preview optimum (cueing/evaluation/optimum.py):
bounds for any input, physics of the cues it chooses, determinism, counted fallbacks, and its
error against the classical washout and the physical limit."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from cueing import mpc
from cueing.evaluation import metrics
from cueing.evaluation.optimum import SCORED_AXES, _errors_of_frames, compare_to_limit, geomean, manoeuvre_suite, mpc_preview_run, optimum
from cueing.params import CueingParams, ParamsError
from cueing.pipeline import initial_state, simulate
from cueing.resample import MotionRow
from cueing.types import MotionSample
from kinematics import G_MPS2
from bounds import assert_within_bounds as assert_bounds_hold
from signals import samples_from_signals, signal_strategy

D = math.radians
# the optimiser itself: equal force and rate weights, no guard (the defaults add both for causal
# ticks: tests/test_mpc_guard.py)
# the mechanisms' tests run at equal weights, no washout, effort or terminal weight and the tight
# false-cue limit (the setting they were written for; the defaults are measured in docs/mpc.md)
P_MPC = CueingParams(
    algorithm="mpc", mpc_guard_window_s=0.0, mpc_weight_rate=1.0, mpc_preview_weight_rate=1.0,
    mpc_weight_angle=0.0, mpc_weight_accel=0.0, mpc_weight_jerk=0.01, mpc_terminal_s=0.0, mpc_false_cue_mps2=0.17,
)
P_CLASSICAL = CueingParams(algorithm="classical")


def samples_of(fx=lambda t: 0.0, fy=lambda t: 0.0, p=lambda t: 0.0, q=lambda t: 0.0, r=lambda t: 0.0, seconds=6.0, hz=30.0):
    n = int(seconds * hz)
    return [MotionSample(k / hz, (fx(k / hz), fy(k / hz), -G_MPS2), (p(k / hz), q(k / hz), r(k / hz))) for k in range(n)]


def arr(frames, attr, i):
    return np.array([getattr(f, attr)[i] for f in frames])


# ------------------------------------------------------------------------------ design ----


def test_move_blocks_start_with_one_tick_and_cover_the_horizon():
    for n_ticks, moves in ((100, 20), (100, 100), (50, 7), (5, 20)):
        lengths = mpc.block_lengths(n_ticks, moves)
        assert lengths[0] == 1 and sum(lengths) == n_ticks and min(lengths) >= 1
        assert len(lengths) == min(moves, n_ticks)


def test_the_qp_is_built_once_per_parameter_set():
    same = CueingParams(algorithm="mpc", mpc_weight_rate=1.0).replace(**{k: getattr(P_MPC, k) for k in ("mpc_weight_angle", "mpc_weight_accel", "mpc_weight_jerk", "mpc_terminal_s", "mpc_false_cue_mps2")})
    assert mpc.axis_design(P_MPC, "pitch") is mpc.axis_design(same, "pitch")  # equal parameters, built apart
    other = mpc.axis_design(P_MPC.replace(mpc_weight_rate=2.0), "pitch")
    assert other is not mpc.axis_design(P_MPC, "pitch")
    assert np.all(np.linalg.eigvalsh(other.H) > 0)


def test_mpc_parameters_are_validated_by_name():
    with pytest.raises(ParamsError, match="mpc_horizon_s"):
        CueingParams(mpc_horizon_s=10.0)
    with pytest.raises(ParamsError, match="mpc_weight_rate"):
        CueingParams(mpc_weight_rate=-1.0)


def test_the_condensed_model_predicts_what_the_limiter_and_head_cues_produce():
    # the QP's residual map (with the force weight alone) is the error of the head specific
    # force the double integrator of cueing/limits.py produces, linearised at the current pose
    p = P_MPC.replace(mpc_weight_rate=0.0, mpc_weight_jerk=0.0, mpc_weight_angle=0.0, mpc_weight_accel=0.0)
    d = mpc.axis_design(p, "pitch")
    n = d.H.shape[0]
    u = np.random.default_rng(1).normal(size=n)
    x0, v0 = 0.01, 0.02
    s = mpc._param_vector(x0, v0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    r = (d.M @ u + d.P @ s)[: d.n_ticks] * math.sqrt(d.n_ticks) * 0.17  # force rows, m/s^2
    a = d.expand @ u
    x, v, f = x0, v0, []
    for k in range(d.n_ticks):
        v = v + p.dt_s * a[k]
        x = x + p.dt_s * v
        f.append(G_MPS2 * x - p.head_offset_m * a[k])
    np.testing.assert_allclose(r, f, atol=1e-9)


# ------------------------------------------------------------------------------ physics ----


def test_zero_input_keeps_the_cab_at_home():
    _, frames = simulate(P_MPC, samples_of(seconds=3))
    assert np.max(np.abs(np.array([f.cab_rad for f in frames]))) == 0.0
    assert all(f.kkt_case == (1, 1, 1) for f in frames)


def test_sustained_surge_becomes_nose_up_tilt_and_sway_becomes_roll_left():
    _, frames = simulate(P_MPC, samples_of(fx=lambda t: 1.5 if t > 0.5 else 0.0, fy=lambda t: 1.0 if t > 0.5 else 0.0, seconds=8))
    end = frames[-1]
    assert end.cab_rad[1] == pytest.approx(math.asin(1.5 / G_MPS2), rel=0.02)  # pitch up
    assert end.cab_rad[2] == pytest.approx(-math.asin(1.0 / (G_MPS2 * math.cos(end.cab_rad[1]))), rel=0.02)  # roll left
    assert end.cab_specific_force_mps2[0] == pytest.approx(1.5, abs=0.02)
    assert end.cab_specific_force_mps2[1] == pytest.approx(1.0, abs=0.02)


def test_a_surge_onset_reaches_the_full_sustained_force_faster_than_the_classical_tilt():
    # the classical tilt creeps at the tilt-rate threshold to tilt_scale of the force; the MPC
    # tilts as fast as the rate error it costs is worth, to the whole force
    samples = samples_of(fx=lambda t: 2.0 if t >= 1.0 else 0.0, seconds=6)
    _, m = simulate(P_MPC, samples)
    _, c = simulate(P_CLASSICAL, samples)
    t_half = lambda frames: next(f.t_s for f in frames if f.cab_specific_force_mps2[0] > 1.0)  # noqa: E731
    assert t_half(m) < t_half(c) - 0.5
    assert m[-1].cab_specific_force_mps2[0] == pytest.approx(2.0, abs=0.05)
    assert c[-1].cab_specific_force_mps2[0] < 1.9


def test_a_force_beyond_the_workspace_reports_the_angle_bound_case():
    _, frames = simulate(P_MPC, samples_of(fx=lambda t: 8.0 if t > 0.3 else 0.0, seconds=8))
    assert frames[-1].kkt_case[1] == 2
    x_max = P_MPC.mpc_bound_margin * P_MPC.software_bound_fraction * P_MPC.pitch_bound_rad
    assert frames[-1].cab_cmd_rad[1] == pytest.approx(x_max, rel=1e-6)
    assert max(abs(f.cab_cmd_rad[1]) for f in frames) <= x_max + 1e-6  # never into the AWF band


signals = signal_strategy(step_amp=60.0, step_t_max=2.0, sine_amp=30.0, noise_amp=60.0)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sx=signals, sy=signals, sp=signals, sq=signals, sr=signals)
def test_any_finite_input_keeps_every_angle_rate_and_acceleration_bound(sx, sy, sp, sq, sr):
    st_, frames = simulate(P_MPC, samples_from_signals(sx, sy, sp, sq, sr, 90, 30.0))
    assert_bounds_hold(P_MPC, frames)
    assert all(c in (1, 2, 3) for f in frames for c in f.kkt_case)
    assert np.all(np.isfinite(np.array([f.motors_rad for f in frames])))
    assert st_.mpc.solves == sum(not f.stale for f in frames)


# ------------------------------------------------------------------------- determinism ----


def test_a_chunked_run_equals_one_run_bit_for_bit():
    samples = samples_of(fx=lambda t: 2 * math.sin(0.9 * t), fy=lambda t: math.cos(1.3 * t), p=lambda t: 0.2 * math.sin(2 * t), r=lambda t: 0.1, seconds=8)
    _, whole = simulate(P_MPC, samples)
    cut = 3.0
    st1, first = simulate(P_MPC, [s for s in samples if s.t_s <= cut], t_end_s=cut)
    _, second = simulate(P_MPC, [s for s in samples if s.t_s > cut], state=st1, t_start_s=cut + P_MPC.dt_s, t_end_s=whole[-1].t_s)
    assert first + second == whole


def test_interleaved_runs_sharing_the_cached_solver_do_not_disturb_each_other():
    a = samples_of(fx=lambda t: 3.0 if t > 0.5 else 0.0, seconds=3)
    b = samples_of(fy=lambda t: -4.0 * math.sin(3 * t), q=lambda t: 0.3, seconds=3)
    _, alone = simulate(P_MPC, a)
    # run b tick by tick between a's ticks: same cached designs and DAQP workspaces
    from cueing.pipeline import iter_ticks

    got = []
    for (_, fa), _ in zip(iter_ticks(P_MPC, a), iter_ticks(P_MPC, b)):
        got.append(fa)
    assert got == alone


def test_stale_source_resets_the_mpc_and_fades_home():
    samples = samples_of(fx=lambda t: 2.0, seconds=3)
    st_, frames = simulate(P_MPC, samples, t_end_s=samples[-1].t_s + 20.0)
    assert frames[-1].stale and st_.mpc is None
    assert abs(frames[-1].cab_rad[1]) < D(0.1)
    assert_bounds_hold(P_MPC, frames)


# ---------------------------------------------------------------------------- fallbacks ----


def test_a_failing_solver_falls_back_safely_and_is_counted(monkeypatch):
    samples = samples_of(fx=lambda t: 3.0 if t > 0.5 else 0.0, fy=lambda t: -2.0 * math.sin(2 * t), seconds=4)
    st_ok, _ = simulate(P_MPC, samples[:45])  # a good plan first, then the solver breaks
    n_ticks_ok = st_ok.ticks

    def broken(self, f, bu, bl, sense, iter_limit):
        return np.full(self.n, np.nan), -1, iter_limit, np.zeros(self.m)

    monkeypatch.setattr(mpc._DaqpAxis, "solve", broken)
    st_, frames = simulate(P_MPC, samples[45:], state=st_ok, t_start_s=(n_ticks_ok * P_MPC.dt_s))
    assert st_.mpc.fallbacks == 2 * len(frames) == sum(st_.mpc.fallbacks_by_axis)
    assert st_.mpc.last_status[0].startswith("fallback")
    assert_bounds_hold(P_MPC, frames)
    # with no plan left the fallback brakes: the cab comes to rest, it does not run away
    assert abs(frames[-1].cab_cmd_rate_radps[1]) < 1e-9 and abs(frames[-1].cab_cmd_rate_radps[2]) < 1e-9


def test_an_iteration_budget_of_one_is_counted_not_crashed():
    p = P_MPC.replace(mpc_max_iterations=1)
    st_, frames = simulate(p, samples_of(fx=lambda t: 9.0 if t > 0.3 else -9.0, fy=lambda t: 6.0 * math.sin(4 * t), seconds=4))
    assert st_.mpc.fallbacks > 0
    assert_bounds_hold(p, frames)


def test_a_cab_left_outside_the_mpc_bound_is_brought_back_inside():
    # another algorithm (or a bound change) left the cab at 95 % of the pitch bound: the QP is
    # infeasible for a few ticks (counted), the limiter keeps the bounds, the cab returns inside
    x = 0.95 * P_MPC.pitch_bound_rad
    s0 = initial_state(P_MPC)
    s0 = s0._replace(chain=s0.chain._replace(angles=(0.0, x, 0.0), prev_angles=(0.0, x, 0.0)))
    st_, frames = simulate(P_MPC, samples_of(fx=lambda t: G_MPS2 * math.sin(x), seconds=4), state=s0)
    assert_bounds_hold(P_MPC, frames)
    x_max = P_MPC.mpc_bound_margin * P_MPC.software_bound_fraction * P_MPC.pitch_bound_rad
    assert frames[-1].cab_cmd_rad[1] <= x_max + 1e-6  # (DAQP primal tolerance)
    assert st_.mpc.fallbacks >= 1


# ------------------------------------------------------------ against the classical and the limit ----


@pytest.fixture(scope="module")
def suite_rows():
    return compare_to_limit(manoeuvre_suite(), {"classical": P_CLASSICAL, "mpc": P_MPC})


def _combined(rows, alg):
    return geomean(math.sqrt(sum(r[a] ** 2 for a in SCORED_AXES) / len(SCORED_AXES)) for r in rows if r["algorithm"] == alg and r["manoeuvre"] != "all")


def test_mpc_has_less_combined_error_than_the_classical_washout_and_the_optimum_less_than_both(suite_rows):
    # combined = RMS over fx, fy, p, q of the threshold-normalised errors, geometric mean over the
    # manoeuvres (measured: mpc 0.84x classical, optimum 0.39x; docs/mpc.md)
    rows = suite_rows
    c, m, o = (_combined(rows, a) for a in ("classical", "mpc", "optimum"))
    assert m <= 0.9 * c
    assert o <= m  # nothing causal beats the full-preview optimum on its own objective
    assert all(r["bounds_held"] for r in rows)


def test_the_optimum_is_at_least_as_good_as_every_algorithm_on_every_manoeuvre(suite_rows):
    by = {}
    for r in suite_rows:
        by.setdefault(r["manoeuvre"], {})[r["algorithm"]] = sum(r[a] ** 2 for a in SCORED_AXES) if r["manoeuvre"] != "all" else None
    for man, algs in by.items():
        if man == "all":
            continue
        assert algs["optimum"] <= min(algs["classical"], algs["mpc"]) * 1.001


def test_the_optimum_keeps_the_platform_bounds_and_converges_in_three_passes():
    samples = samples_of(fx=lambda t: 4.0 if 1.0 < t < 4.0 else 0.0, fy=lambda t: -3.0 * math.sin(1.5 * t), p=lambda t: 0.3 * math.sin(t), seconds=6)
    sol = optimum(P_MPC, samples)
    assert sol.status == ("Solved", "Solved")
    assert np.all(np.abs(sol.angles_rad[:, 1:]) <= np.array(P_MPC.angle_bounds_rad[1:]) + 1e-6)
    assert np.all(np.abs(sol.rates_radps[:, 1:]) <= np.array(P_MPC.rate_bounds_radps[1:]) + 1e-6)
    assert np.all(np.abs(sol.accels_radps2[:, 1:]) <= np.array(P_MPC.accel_bounds_radps2[1:]) + 1e-6)
    h = sol.cost_history
    assert abs(h[-1] - h[-2]) <= 0.01 * h[-1]


def test_with_a_preview_of_its_horizon_the_mpc_reaches_0_6x_the_classical_error_and_the_limit():
    # the distance to the limit is causality (the right-half-plane zero of g x - l x'' at
    # sqrt(g/l) = 4.2 rad/s): the same MPC, told the next second of the reference, scores at most
    # 0.6x the classical washout's geometric-mean error and lands near the full-preview optimum;
    # without preview it scores clearly worse (measured in docs/mpc.md: 0.5 s already gives 0.59x)
    suite = manoeuvre_suite(duration_scale=0.5)
    cl, pv, none, opt = [], [], [], []
    for s in suite.values():
        _, fr = simulate(P_CLASSICAL, s)
        e = _errors_of_frames(fr)
        cl += [e[a] for a in SCORED_AXES]
        e = mpc_preview_run(P_MPC, s, 1.0)
        pv += [e[a] for a in SCORED_AXES]
        e = mpc_preview_run(P_MPC, s, 0.0)
        none += [e[a] for a in SCORED_AXES]
        o = optimum(P_MPC, s)
        e = metrics.normalised_rms_error(o.ref_f_mps2, o.ref_omega_radps, o.cab_f_mps2, o.cab_omega_radps)
        opt += [e[a] for a in SCORED_AXES]
    assert geomean(pv) <= 0.6 * geomean(cl)
    assert geomean(pv) <= 1.2 * geomean(opt)
    assert geomean(pv) < 0.7 * geomean(none)


def test_a_preview_equal_to_the_hold_prediction_changes_nothing():
    d = mpc.axis_design(P_MPC, "pitch")
    s = mpc._param_vector(0.05, 0.1, 0.01, 0.0, 1.3, 1.3, 0.2, 0.5, 0.0, 0.0)
    a = mpc.solve_axis(d, s, None, None, 200)
    b = mpc.solve_axis(d, s, None, None, 200, (np.array([1.3]), np.array([0.2])))
    assert b.accel_radps2 == pytest.approx(a.accel_radps2, abs=1e-6)


def test_runs_on_two_threads_give_the_same_frames_as_one_after_the_other():
    import threading

    a = samples_of(fx=lambda t: 3.0 if t > 0.5 else 0.0, fy=lambda t: math.sin(2 * t), seconds=3)
    b = samples_of(fy=lambda t: -4.0 * math.sin(3 * t), q=lambda t: 0.3, seconds=3)
    expected = [simulate(P_MPC, a)[1], simulate(P_MPC, b)[1]]
    got = [None, None]

    def run(i, s):
        got[i] = simulate(P_MPC, s)[1]

    threads = [threading.Thread(target=run, args=(i, s)) for i, s in enumerate((a, b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == expected


def test_a_preview_is_interpolated_onto_the_ticks_from_rows_ahead():
    ref = MotionRow(1.0, 0.0, 0.0, -G_MPS2, 0.0, 0.0, 0.0)
    rows = [MotionRow(1.1, 1.0, -1.0, -G_MPS2, 0.1, 0.2, 0.0), MotionRow(0.9, 5.0, 5.0, -G_MPS2, 5.0, 5.0, 0.0)]
    fx, fy, p, q = mpc.preview_from_rows(P_MPC, ref, rows)
    assert fx.size == 11  # this tick and ten ticks of 10 ms to the last row
    assert fx[0] == 0.0 and fx[-1] == pytest.approx(1.0) and fx[5] == pytest.approx(0.5)
    assert fy[-1] == pytest.approx(-1.0) and p[-1] == pytest.approx(0.1) and q[-1] == pytest.approx(0.2)
    assert mpc.preview_from_rows(P_MPC, ref, rows[1:]) is None  # nothing ahead


def test_a_hard_surge_step_gives_no_wrong_way_onset_cue_above_the_threshold():
    # tilting nose-up needs nose-up acceleration, which the head feels as -l alpha < 0: the
    # false-cue limit keeps that dip under mpc_false_cue_mps2 (0.17 m/s^2, the threshold)
    samples = samples_of(fx=lambda t: 2.0 if t >= 1.0 else 0.0, seconds=5)
    _, limited = simulate(P_MPC, samples)
    _, free = simulate(P_MPC.replace(mpc_false_cue_mps2=0.0), samples)
    fx = np.array([f.cab_specific_force_mps2[0] for f in limited])
    assert fx.min() >= -P_MPC.mpc_false_cue_mps2 - 1e-6
    assert min(f.cab_specific_force_mps2[0] for f in free) < -0.5  # what it prevents
    assert fx[-1] == pytest.approx(2.0, abs=0.05)
