"""Faults end to end through the live runtime (no clock): a diverging JSBSim model, a log that
ends, a feed that returns. The cab comes home at the indifference rates and the status says why."""

import math

import numpy as np
import pytest

from aircraft.autopilot import ControlCommands
from bounds import assert_motors_within_limits
from aircraft.jsbsim_source import JSBSimSource
from app.runtime import LiveRuntime
from app.sources import IteratorSource
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample
from kinematics import G_MPS2


def run_runtime(factory, params, n_ticks):
    rt = LiveRuntime(factory, params)
    try:
        frames = [rt.step(k) for k in range(n_ticks)]
        status = rt.status()
    finally:
        rt.close()
    return [f for f in frames if f is not None], status


@pytest.mark.jsbsim
def test_a_jsbsim_model_diverging_to_nan_brings_the_cab_home_and_says_why():
    def pilot(flight, dt_s):
        # full right stick and nose up for 3 s (the cab tilts), then NaN commands: the model diverges
        if flight.t_s > 3.0:
            return ControlCommands(math.nan, math.nan, 0.0, 0.5)
        return ControlCommands(1.0, -0.6, 0.0, 1.0)

    params = DEFAULT_PARAMS
    frames, status = run_runtime(lambda: JSBSimSource.aircraft("c172x", pilot=pilot, duration_s=30.0), params, 3000)
    t = np.array([f.t_s for f in frames])
    ang = np.array([f.cab_cmd_rad for f in frames])  # the commanded pose: the fade's promise
    rate = np.array([f.cab_cmd_rate_radps for f in frames])
    assert_motors_within_limits(params, frames)
    assert np.max(np.abs(ang[t < 3.5])) > math.radians(2)  # it was cueing
    assert all(f.stale for f in frames if f.t_s > 4.0)
    settled = t > 5.0  # after braking the cab's own motion (at the tilt channel's acceleration limit)
    assert np.max(np.abs(rate[settled, 1:])) <= params.tilt_rate_limit_radps + 1e-9
    assert np.max(np.abs(rate[settled, 0])) <= params.yaw_indifference_radps + 1e-9
    assert np.max(np.abs(ang[-1])) < np.max(np.abs(ang[t < 4.0]))  # on its way home
    assert "diverged" in status.source.detail and status.stale


def test_a_log_that_ends_fades_home_and_a_feed_that_returns_reengages_without_a_jolt():
    hz = 30.0
    first = [MotionSample(k / hz, (2.5, -1.5, -G_MPS2), (0.0, 0.0, 0.0)) for k in range(int(15 * hz))]
    later = [MotionSample(30.0 + k / hz, (2.5, -1.5, -G_MPS2), (0.0, 0.0, 0.0)) for k in range(int(15 * hz))]
    params = DEFAULT_PARAMS
    frames, _ = run_runtime(lambda: IteratorSource(first + later, speed=1.0), params, 4500)
    t = np.array([f.t_s for f in frames])
    stale = np.array([f.stale for f in frames])
    acc = np.array([f.cab_cmd_accel_radps2 for f in frames])  # the commanded pose: the re-engagement's promise
    pitch = np.array([f.cab_cmd_rad[1] for f in frames])
    assert_motors_within_limits(params, frames)
    assert stale[(t > 15.6) & (t < 30)].all() and not stale[(t > 31) & (t < 45)].any()
    assert pitch[np.argmin(np.abs(t - 29.9))] < pitch[np.argmin(np.abs(t - 15.0))]
    back = (t >= 30) & (t < 35)
    # re-engaging: the tilt comes back at its own rate and acceleration limits, no jolt at the head
    assert np.max(np.abs(acc[back, 1:])) <= params.tilt_accel_limit_radps2 + 1e-9
    assert params.head_offset_m * np.max(np.abs(acc[back, 1:])) <= 0.17 + 1e-9  # at most the specific-force threshold
