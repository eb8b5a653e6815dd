"""ROMA's one-axis problem: every KKT case, against a brute-force optimum, and broadcasting."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cueing.roma import CASE_ANGLE_BOUND, CASE_INTERIOR, CASE_RATE_BOUND, adaptive_weight, solve_axis, solve_axis_scalar

B = math.radians(30)
V = math.radians(60)
DT = 0.01
STEP = V * DT


def test_case_1_interior_is_the_weighted_mean_of_b_and_c():
    s = solve_axis(0.01, 0.02, 3.0, 0.012, B, V, DT, with_status=True)
    assert s.x == pytest.approx((0.01 + 3 * 0.02) / 4)
    assert s.case == CASE_INTERIOR and s.mu_angle == 0 and s.mu_rate == 0


def test_case_2_angle_bound_holds_the_cab_at_the_bound():
    s = solve_axis(B + 0.2, B + 0.3, 1.0, B - 0.5 * STEP, B, V, DT, with_status=True)
    assert s.x == pytest.approx(B)
    assert s.case == CASE_ANGLE_BOUND and s.mu_angle > 0 and s.mu_rate == 0
    s = solve_axis(-B - 0.2, -B, 0.0, -B + 0.1 * STEP, B, V, DT, with_status=True)
    assert s.x == pytest.approx(-B) and s.case == CASE_ANGLE_BOUND


def test_case_3_rate_bound_moves_one_rate_step():
    s = solve_axis(0.3, 0.3, 0.0, 0.0, B, V, DT, with_status=True)
    assert s.x == pytest.approx(STEP)
    assert s.case == CASE_RATE_BOUND and s.mu_rate > 0 and s.mu_angle == 0
    s = solve_axis(-0.3, 0.0, 0.5, 0.1, B, V, DT, with_status=True)
    assert s.x == pytest.approx(0.1 - STEP) and s.case == CASE_RATE_BOUND


def test_an_empty_feasible_set_moves_back_toward_the_bound_at_the_rate_limit():
    s = solve_axis(0.0, 0.0, 0.0, B + 0.2, B, V, DT, with_status=True)
    assert not s.feasible
    assert s.x == pytest.approx(B + 0.2 - STEP)
    s = solve_axis(1.0, 1.0, 0.0, -B - 0.2, B, V, DT, with_status=True)
    assert s.x == pytest.approx(-B - 0.2 + STEP)


def test_weight_zero_is_the_classical_clip_of_b():
    assert solve_axis(0.01, 123.0, 0.0, 0.01, B, V, DT) == pytest.approx(0.01)


def test_arrays_broadcast_and_match_the_scalar_path():
    b = np.linspace(-1, 1, 41)
    x = solve_axis(b, 0.0, 0.5, 0.0, B, V, DT)
    assert x.shape == (41,)
    for bi, xi in zip(b, x):
        assert xi == pytest.approx(solve_axis_scalar(bi, 0.0, 0.5, 0.0, B, V, DT)[0])


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError):
        solve_axis(0, 0, -1.0, 0, B, V, DT)
    with pytest.raises(ValueError):
        solve_axis(0, 0, 1.0, 0, 0.0, V, DT)


@settings(max_examples=400, deadline=None)
@given(
    b=st.floats(-1.5, 1.5),
    c=st.floats(-1.5, 1.5),
    w=st.floats(0, 50),
    prev=st.floats(-B, B),
)
def test_the_kkt_solution_is_the_brute_force_optimum(b, c, w, prev):
    x, case, feasible = solve_axis_scalar(b, c, w, prev, B, V, DT)
    assert feasible
    lo, hi = max(-B, prev - STEP), min(B, prev + STEP)
    assert lo - 1e-15 <= x <= hi + 1e-15
    grid = np.linspace(lo, hi, 2001)
    cost = (grid - b) ** 2 + w * (grid - c) ** 2
    best = grid[np.argmin(cost)]
    f = lambda v: (v - b) ** 2 + w * (v - c) ** 2
    assert f(x) <= f(best) + 1e-12
    # the reported case is the constraint that binds
    if case == CASE_INTERIOR:
        assert lo < x < hi or math.isclose(x, (b + w * c) / (1 + w))
    elif case == CASE_ANGLE_BOUND:
        assert abs(abs(x) - B) < 1e-15
    else:
        assert abs(abs(x - prev) - STEP) < 1e-12


def test_the_adaptive_weight_is_largest_at_home_and_grows_with_the_onset():
    assert adaptive_weight(2.0, 4.0, 1.0, 0.0) == pytest.approx(2.0)
    assert adaptive_weight(2.0, 4.0, 1.0, 0.3) < adaptive_weight(2.0, 4.0, 1.0, 0.1)
    assert adaptive_weight(2.0, 4.0, -2.0, 0.0) == pytest.approx(4.0)
