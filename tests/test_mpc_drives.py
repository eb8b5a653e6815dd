"""The MPC's command and the drives: the drives realise the previewing MPC's command (the
feasible-motion stage keeps it on a tilt line the azimuth reaches: tests/test_feasible.py), and
while the cab rests level the azimuth gate aims at the tilt the MPC plans next."""

import math

import pytest

from bounds import assert_within_bounds
from cueing import mpc
from cueing.evaluation.scenarios import onset_suite
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate
from cueing.stages import azimuth_gate


def test_with_the_drive_limits_on_the_drives_realise_the_previewing_mpcs_command():
    # random surge and sway: the previewing MPC's tilt passes near level with its line turning;
    # before the targets were put on a reachable line the realised attitude was up to 1.6 deg off;
    # with the line reached but the drives heading for a line of their own, 3 deg and a shaking cab
    params = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0)
    _, frames = simulate(params, onset_suite()["random-surge-sway"])
    assert_within_bounds(params, frames)
    assert max(f.motor_attitude_error_rad for f in frames) < math.radians(0.05)


def test_a_cab_at_rest_level_with_a_level_target_aims_the_azimuth_at_the_coming_tilt():
    level = (0.0, 0.0, 0.0)
    targets, aim, held, holding = azimuth_gate(DEFAULT_PARAMS, level, level, level, 0.0, 0.0, 0, 1.2)
    assert (targets, aim, held, holding) == (level, 1.2, 0, False)
    # without a known coming tilt the azimuth holds; a tilted target keeps the gate's own aim
    assert azimuth_gate(DEFAULT_PARAMS, level, level, level, 0.0, 0.0, 0)[1] is None
    rolled = (0.0, 0.0, 0.1)
    assert azimuth_gate(DEFAULT_PARAMS, level, level, rolled, 0.0, 0.0, 0, 1.2)[1] == pytest.approx(-math.pi / 2)


def test_the_planned_tilt_direction_is_that_of_the_first_planned_tick_off_level():
    n = 100
    st = mpc.MpcState(plan_pitch=(0.0,) * 10 + (1.0,) * (n - 10), plan_roll=(0.0,) * 10 + (1.0,) * (n - 10))
    # equal pitch and roll at yaw 0: r13 = sp cr, r23 = -sr: the direction -45 deg
    assert mpc.planned_tilt_direction(DEFAULT_PARAMS, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), st) == pytest.approx(-math.pi / 4, abs=1e-6)
    assert mpc.planned_tilt_direction(DEFAULT_PARAMS, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), mpc.MpcState(plan_pitch=(0.0,) * n, plan_roll=(0.0,) * n)) is None
