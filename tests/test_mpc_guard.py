"""The causal MPC's guard (``mpc_guard_window_s``): the classical washout's own cab runs alongside,
and each tilt axis blends from the MPC's command toward a pull onto that cab when the MPC's recent
cue errors of the axis's pair (pitch: f_x, q; roll: f_y, p) come near the classical washout's
(docs/mpc.md, "Causal: the guard")."""

import math

import numpy as np
import pytest

from bounds import assert_within_bounds
from cueing import mpc
from cueing.evaluation.optimum import _errors_of_frames, manoeuvre_suite
from cueing.evaluation.scenarios import onset_suite
from cueing.params import DEFAULT_PARAMS, ParamsError
from cueing.pipeline import simulate

CLASSICAL = DEFAULT_PARAMS.replace(algorithm="classical")
CAUSAL = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=0.0)


def cab(frames):
    return np.array([f.cab_rad for f in frames])


def test_with_no_blend_toward_the_mpc_the_guarded_cab_moves_exactly_as_the_classical_washout():
    # bias 0, equal errors and no least blend: the blend weight is 0, so the cab follows the
    # classical washout's own cab (zero correction is the classical result), however hard the MPC
    # would push
    samples = onset_suite()["surge-step"]
    p = CAUSAL.replace(mpc_guard_bias=0.0, mpc_guard_margin=10.0, mpc_guard_least_blend=0.0)
    _, guarded = simulate(p, samples)
    _, classical = simulate(CLASSICAL, samples)
    np.testing.assert_allclose(cab(guarded), cab(classical), atol=1e-9)
    _, free = simulate(p.replace(mpc_guard_window_s=0.0), samples)
    assert np.max(np.abs(cab(free) - cab(classical))) > math.radians(1.0)


def test_the_guard_blends_back_toward_the_classical_washout_where_the_mpc_does_worse():
    # unguarded, the causal MPC is worse than classical on the random surge/sway record (its hold
    # prediction of a noisy reference: 1.17x and 1.22x on the two pairs); the guard keeps both
    # pairs within 1 % of classical with its whole hold, and below it with the default least blend
    samples = onset_suite()["random-surge-sway"]
    e_cl = pair_errors(_errors_of_frames(simulate(CLASSICAL, samples)[1]))
    e_free = pair_errors(_errors_of_frames(simulate(CAUSAL.replace(mpc_guard_window_s=0.0), samples)[1]))
    assert min(a / b for a, b in zip(e_free, e_cl)) > 1.1
    for p, most in ((CAUSAL.replace(mpc_guard_least_blend=0.0), 1.01), (CAUSAL, 1.0)):
        _, fr = simulate(p, samples)
        assert_within_bounds(p, fr)
        assert max(a / b for a, b in zip(pair_errors(_errors_of_frames(fr)), e_cl)) < most


def pair_errors(e: dict) -> tuple[float, float]:
    """A flight's two cases: the root sum of squares of the longitudinal pair (f_x, q) and of the
    lateral pair (f_y, p), in thresholds RMS (how bench_latency.py scores a case)."""
    return math.hypot(e["fx"], e["q"]), math.hypot(e["fy"], e["p"])


def test_the_guarded_causal_mpc_has_less_error_than_the_classical_washout_on_random_flight():
    samples = manoeuvre_suite(duration_scale=0.5)["random"]
    _, fr = simulate(CLASSICAL, samples)
    e_cl = pair_errors(_errors_of_frames(fr))
    _, fr = simulate(CAUSAL, samples)
    e = pair_errors(_errors_of_frames(fr))
    ratios = [a / b for a, b in zip(e, e_cl)]
    assert max(ratios) < 0.95


def test_the_guard_judges_a_pair_by_its_whole_cue_not_by_its_worse_axis():
    # a cab that gives up a little rate cue (q: 1 -> 2 thresholds^2 s) for much force cue (f_x:
    # 4 -> 1) has the smaller pair error: the guard leaves it the MPC's whole command; the reverse
    # trade is pulled onto the classical washout's cab
    p = CAUSAL
    gains = (1.0, 0.0, 0.0, 2.0)  # windowed squared errors (f_x, f_y, p, q)
    loses = (4.0, 0.0, 0.0, 1.0)
    assert mpc._blend_wanted(p, gains, loses, 0, 3) == 1.0
    assert mpc._blend_wanted(p, loses, gains, 0, 3) == 0.0
    # equal pair errors: the bias
    assert mpc._blend_wanted(p, (2.0, 0.0, 0.0, 3.0), (4.0, 0.0, 0.0, 1.0), 0, 3) == pytest.approx(p.mpc_guard_bias)


def test_ticks_handed_a_full_preview_do_not_run_the_guard():
    samples = onset_suite()["surge-pulse-1s"]
    seen = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0)
    _, a = simulate(seen, samples)
    _, b = simulate(seen.replace(mpc_guard_window_s=0.0), samples)
    # the last ticks see less than mpc.PREVIEW_FULL_S ahead: they are partly causal, and the guard starts
    n_short = int(mpc.PREVIEW_FULL_S / seen.dt_s) + 5
    assert a[:-n_short] == b[:-n_short]
    assert a[-1] != b[-1]


def test_the_guard_state_reports_its_blend_weights_and_both_cabs_errors():
    samples = onset_suite()["surge-step"]
    st, _ = simulate(CAUSAL, samples)
    g = st.mpc
    assert all(0.0 <= w <= 1.0 for w in g.blend)
    assert g.error_classical[0] > 0.0 and g.error_cab[0] > 0.0  # fx accumulated on both cabs
    assert g.shadow is not None


@pytest.mark.parametrize("name, value", [("mpc_guard_window_s", -1.0), ("mpc_guard_margin", 0.0), ("mpc_guard_bias", 1.5), ("mpc_preview_weight_rate", -0.1),
                                         ("mpc_guard_pull_max_radps2", 0.0)])
def test_guard_and_preview_weight_parameters_are_validated_by_name(name, value):
    with pytest.raises(ParamsError, match=name):
        DEFAULT_PARAMS.replace(**{name: value})


def test_ticks_handed_the_future_solve_with_their_own_rate_weight():
    p = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0, mpc_weight_rate=10.0, mpc_preview_weight_rate=0.5)
    seen, causal = mpc.axis_design(p, "pitch", True), mpc.axis_design(p, "pitch", False)
    assert not np.allclose(seen.H, causal.H)
    assert seen is mpc.axis_design(p.replace(mpc_weight_rate=0.5), "pitch", False)  # the same QP, cached once


def test_the_causal_mpc_is_no_worse_than_the_classical_washout_on_any_case_of_the_onset_suite():
    # the causal rule, with the drive limits on, a case a flight's excited pair: the guard steers
    # toward it (not a guarantee); the closest, the 0.3 s surge pulse, is at 0.9997x
    for name, samples in onset_suite().items():
        _, fr = simulate(CLASSICAL, samples)
        e_cl = pair_errors(_errors_of_frames(fr))
        _, fr = simulate(CAUSAL, samples)
        assert_within_bounds(CAUSAL, fr)
        e = pair_errors(_errors_of_frames(fr))
        worse = [(k, a, b) for k, a, b in zip(("long", "lat"), e, e_cl) if b > 0.05 and a > b]
        assert not worse, f"{name}: {worse}"


def test_the_least_blend_moves_the_guarded_cab_from_the_classical_washouts_to_the_free_mpcs():
    # the blend weight the guard wants is 0 here (as above): least blend 0 is the classical
    # washout's cab, 1 the unguarded MPC's, and the cab departs further from classical as it grows
    samples = onset_suite()["surge-step"]
    p = CAUSAL.replace(mpc_guard_bias=0.0, mpc_guard_margin=10.0)
    classical = cab(simulate(CLASSICAL, samples)[1])
    free = cab(simulate(p.replace(mpc_guard_window_s=0.0), samples)[1])
    apart = [np.max(np.abs(cab(simulate(p.replace(mpc_guard_least_blend=w), samples)[1]) - classical)) for w in (0.0, 0.25, 0.5, 1.0)]
    assert apart[0] < 1e-9
    assert apart[0] < apart[1] < apart[2] < apart[3]
    assert apart[3] == pytest.approx(np.max(np.abs(free - classical)), abs=1e-9)


def test_on_the_recorded_px4_flight_the_guard_leaves_the_causal_mpc_its_gain_on_both_pairs():
    # the airborne part of a real PX4 log, delivered sample by sample as a live link delivers it
    # (no preview): the causal MPC gives far more of the specific force for a little more rate cue,
    # 0.41x and 0.68x the classical washout's pair errors; judged by the pair's whole cue the guard
    # never pulls it back, so the guarded run is the unguarded one (judged by the worse axis it
    # was pulled toward classical, to 0.73x and 1.10x)
    from pathlib import Path

    from aircraft.logs import read_ulog, time_window

    log = Path(__file__).parent / "data" / "px4_quad_real_battery_brownout.ulg"
    samples = list(time_window(read_ulog(log), 5.0, 67.0).samples)
    e_cl = pair_errors(_errors_of_frames(simulate(CLASSICAL, samples)[1]))
    _, guarded = simulate(CAUSAL, samples)
    assert_within_bounds(CAUSAL, guarded)
    e = pair_errors(_errors_of_frames(guarded))
    assert e[0] < 0.5 * e_cl[0] and e[1] < 0.75 * e_cl[1]
    _, free = simulate(CAUSAL.replace(mpc_guard_window_s=0.0), samples)
    np.testing.assert_allclose(cab(guarded), cab(free), atol=1e-9)


def test_the_pull_onto_the_shadow_adds_at_most_its_cap_to_the_shadows_acceleration():
    # a cab 0.2 rad and 1 rad/s away from the shadow: the critically damped pull at 10 rad/s
    # would ask 20 + 20 rad/s^2; the guard adds at most the cap, and an uncapped one all of it
    p = CAUSAL
    memory = mpc.GuardMemory((0.2, -0.1, 1.0, -0.5, 0.0, 0.0), (0.0, 0.0), 0.0, (0.0,) * 4, (1.0,) * 4, (1.0,) * 4, (1.0, 1.0))
    for cap in (1.5, 1000.0):
        q = p.replace(mpc_guard_pull_max_radps2=cap)
        shadow, _, _, _, _, track, _ = mpc.guard_step(q, memory, True, False, False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0)
        pull = (track[0] - shadow[4], track[1] - shadow[5])
        if cap < 1000.0:
            assert pull == (pytest.approx(cap), pytest.approx(-cap))
        else:
            assert abs(pull[0]) > 30.0 and abs(pull[1]) > 15.0


def test_on_the_recorded_4_hz_ardupilot_flight_the_capped_pull_keeps_the_causal_mpc_below_classical():
    # a slow feed (MAVProxy at 4 Hz): the MPC's cab and the classical washout's lie far apart, and
    # each time the blend weight dips an uncapped pull swings the cab over (1.03x and 1.04x the
    # classical washout's pair errors); capped, the causal MPC is at 0.80x and 0.77x
    from pathlib import Path

    from aircraft.logs import read_log

    samples = list(read_log(Path(__file__).parent / "data" / "ardupilot_quadplane_sitl_vtol.tlog").samples)
    e_cl = pair_errors(_errors_of_frames(simulate(CLASSICAL, samples)[1]))
    _, capped = simulate(CAUSAL, samples)
    assert_within_bounds(CAUSAL, capped)
    e = pair_errors(_errors_of_frames(capped))
    assert e[0] < 0.85 * e_cl[0] and e[1] < 0.85 * e_cl[1]
    e_free = pair_errors(_errors_of_frames(simulate(CAUSAL.replace(mpc_guard_pull_max_radps2=1000.0), samples)[1]))
    assert e_free[0] > e_cl[0] and e_free[1] > e_cl[1]
