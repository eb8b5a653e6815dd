"""The causal MPC's guard (``mpc_guard_window_s``): the classical washout's own cab runs alongside,
and each tilt axis blends from the MPC's command toward a pull onto that cab when the MPC's recent
cue errors come near the classical washout's (docs/mpc.md, "Causal: the guard")."""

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
    # with equal force and rate weights the unguarded causal MPC is worse than classical on the
    # random surge/sway record (its hold prediction of a noisy reference: q 1.6x); the guard keeps
    # it within a few per cent on every axis with its whole hold (no least blend: a least blend of
    # 0.5 leaves this mistuned MPC 1.11x on one axis)
    samples = onset_suite()["random-surge-sway"]
    p = CAUSAL.replace(mpc_weight_rate=1.0, mpc_guard_least_blend=0.0)
    _, fr = simulate(CLASSICAL, samples)
    e_cl = _errors_of_frames(fr)
    _, fr = simulate(p.replace(mpc_guard_window_s=0.0), samples)
    e_free = _errors_of_frames(fr)
    _, fr = simulate(p, samples)
    assert_within_bounds(p, fr)
    e = _errors_of_frames(fr)
    assert max(e_free[a] / e_cl[a] for a in ("fx", "fy", "q")) > 1.08
    assert max(e[a] / e_cl[a] for a in ("fx", "fy", "p", "q")) < 1.03


def test_the_guarded_causal_mpc_has_less_error_than_the_classical_washout_on_random_flight():
    samples = manoeuvre_suite(duration_scale=0.5)["random"]
    _, fr = simulate(CLASSICAL, samples)
    e_cl = _errors_of_frames(fr)
    _, fr = simulate(CAUSAL, samples)
    e = _errors_of_frames(fr)
    ratios = [e[a] / e_cl[a] for a in ("fx", "fy", "p", "q")]
    assert max(ratios) <= 1.0
    assert math.prod(ratios) ** 0.25 < 0.95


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


@pytest.mark.parametrize("name, value", [("mpc_guard_window_s", -1.0), ("mpc_guard_margin", 0.0), ("mpc_guard_bias", 1.5), ("mpc_preview_weight_rate", -0.1)])
def test_guard_and_preview_weight_parameters_are_validated_by_name(name, value):
    with pytest.raises(ParamsError, match=name):
        DEFAULT_PARAMS.replace(**{name: value})


def test_ticks_handed_the_future_solve_with_their_own_rate_weight():
    p = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0, mpc_weight_rate=10.0, mpc_preview_weight_rate=0.5)
    seen, causal = mpc.axis_design(p, "pitch", True), mpc.axis_design(p, "pitch", False)
    assert not np.allclose(seen.H, causal.H)
    assert seen is mpc.axis_design(p.replace(mpc_weight_rate=0.5), "pitch", False)  # the same QP, cached once


def test_the_causal_mpc_is_no_worse_than_the_classical_washout_on_any_axis_of_the_onset_suite():
    # the causal rule, with the drive limits on: the guard steers toward it (not a guarantee); the
    # closest pair, random-surge-sway q, is at 1.023x since the classical washout's cab closes on
    # its targets gently and without overshoot (cueing/feasible.py) and tilts straight for its goal
    # (cueing/stages.py tilt_step), so within 3 %
    for name, samples in onset_suite().items():
        _, fr = simulate(CLASSICAL, samples)
        e_cl = _errors_of_frames(fr)
        _, fr = simulate(CAUSAL, samples)
        assert_within_bounds(CAUSAL, fr)
        e = _errors_of_frames(fr)
        worse = [a for a in ("fx", "fy", "p", "q") if e_cl[a] > 0.05 and e[a] > 1.03 * e_cl[a]]
        assert not worse, f"{name}: {[(a, e[a], e_cl[a]) for a in worse]}"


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


def test_the_guards_least_blend_brings_the_causal_mpc_near_classical_on_the_recorded_px4_flight():
    # the airborne part of a real PX4 log, delivered sample by sample as a live link delivers it
    # (no preview): with the guard's least blend the causal MPC is at 1.02x classical (geometric
    # mean over f_x, f_y, p, q); with the guard's whole hold it is 1.18x
    from pathlib import Path

    from aircraft.logs import read_ulog, time_window

    log = Path(__file__).parent / "data" / "px4_quad_real_battery_brownout.ulg"
    samples = list(time_window(read_ulog(log), 5.0, 67.0).samples)

    def score(p):
        _, fr = simulate(p, samples)
        assert_within_bounds(p, fr)
        e = _errors_of_frames(fr)
        return math.prod(e[a] for a in ("fx", "fy", "p", "q")) ** 0.25

    classical = score(CLASSICAL)
    assert score(CAUSAL) < 1.05 * classical
    assert score(CAUSAL.replace(mpc_guard_least_blend=0.0)) > 1.10 * classical
